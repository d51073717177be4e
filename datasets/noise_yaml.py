"""Kalibr ``imu.yaml`` from an Allan noise fit (and reading one back).

Kalibr's IMU file holds continuous-time densities (it discretizes them with ``update_rate``),
in the units CONVENTIONS names (rad/s/√Hz = rad/√s and so on; the comments use the √s form)::

    accelerometer_noise_density: m/s/√s    accelerometer_random_walk: m/s²/√s
    gyroscope_noise_density:     rad/√s    gyroscope_random_walk:     rad/s/√s
    rostopic: /imu0                        update_rate: Hz

The written densities are the fitted ones times the inflation factor; the fitted values and
the factor are written too (``vimu_*`` keys, ignored by Kalibr), so neither is ever lost. A
random walk that was not identified on the axis it comes from is its upper bound: the comment
and ``vimu_upper_bounds`` say so. ``update_rate`` is rounded to 6 significant digits (a rate
estimated from stamps is not known better, and 104.99999999999999 is 105).
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.core.types import NoiseDensities
from vimu.core.yamlfile import read_yaml_mapping
from vimu.datasets.kalibr import rounded_rate
from vimu.fusion.noise_fit import ImuNoise

_KEYS = {
    "accelerometer_noise_density": "accel_white",
    "accelerometer_random_walk": "accel_walk",
    "gyroscope_noise_density": "gyro_white",
    "gyroscope_random_walk": "gyro_walk",
}


def write_kalibr_imu_yaml(path: str | PathLike, noise: ImuNoise, *, rostopic: str = "/imu0") -> Path:
    """Write ``noise`` as a Kalibr IMU file at ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    used, fitted = noise.densities, noise.fitted
    bounds = noise.upper_bounds
    walk_note = []
    for sensor, flags in (
        ("gyroscope", noise.gyro_walk_identified),
        ("accelerometer", noise.accel_walk_identified),
    ):
        if not flags.all():
            axes = "".join("xyz"[i] for i in range(3) if not flags[i])
            walk_note.append(f"# {sensor}_random_walk: not identified on axis {axes}")

    def mark(quantity: str) -> str:
        return ", an UPPER BOUND (not identified)" if quantity in bounds else ""

    lines = [
        "# Kalibr IMU noise model written by vimu allan (continuous time, SI).",
        f"# Values = fitted (largest axis) x inflation {noise.inflation:g}; the fitted values are below.",
        *walk_note,
        "#Accelerometers",
        f"accelerometer_noise_density: {used.accel_white!r}   # m/s/sqrt(s)",
        f"accelerometer_random_walk: {used.accel_walk!r}   # m/s^2/sqrt(s){mark('accel_walk')}",
        "#Gyroscopes",
        f"gyroscope_noise_density: {used.gyro_white!r}   # rad/sqrt(s)",
        f"gyroscope_random_walk: {used.gyro_walk!r}   # rad/s/sqrt(s){mark('gyro_walk')}",
        f"rostopic: {rostopic}",
        f"update_rate: {rounded_rate(noise.rate_hz)!r}   # Hz",
        "# vimu provenance (not read by Kalibr)",
        f"vimu_upper_bounds: [{', '.join(bounds)}]",
        f"vimu_inflation: {noise.inflation!r}",
        "vimu_fitted:",
        *(f"  {key}: {getattr(fitted, attr)!r}" for key, attr in _KEYS.items()),
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def read_kalibr_imu_yaml(path: str | PathLike) -> tuple[NoiseDensities, float]:
    """The densities and ``update_rate`` (Hz) of a Kalibr IMU file."""
    path = Path(path)
    doc = read_yaml_mapping(path, "Kalibr IMU keys")
    values = {}
    for key in (*_KEYS, "update_rate"):
        if key not in doc:
            raise VimuError("missing key", source=path, field=key)
        try:
            values[key] = float(doc[key])
        except (TypeError, ValueError):
            raise VimuError(f"not a number: {doc[key]!r}", source=path, field=key) from None
    densities = NoiseDensities(**{attr: values[key] for key, attr in _KEYS.items()})
    return densities, values["update_rate"]
