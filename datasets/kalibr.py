"""Kalibr IMU-chain YAML (``imu.yaml`` / ``imu-chain.yaml``) ⇄ :class:`ImuCalibration`.

Kalibr's ``T_i_b`` maps body → IMU: its rotation is ``R_imu_body`` and its translation
``t = −R_imu_body p_body_imu``, so the IMU's position in the body frame is ``−R_imu_bodyᵀ t``
(the paper's code used ``t`` itself, with the wrong sign and frame).

OpenVINS writes the same file with its own intrinsics keys (``Tw``, ``R_IMUtoGYRO``, ``Ta``,
``R_IMUtoACC``, ``Tg``) and OpenCV's ``%YAML:1.0`` first line. The line is skipped; the keys
are accepted when they are the identity (and ``Tg`` zero), i.e. say nothing beyond Kalibr's
defaults. Other values are refused, naming the Kalibr key to write them as (vimu does not
guess the conversion between the two models' definitions).
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from pathlib import Path

import numpy as np
import yaml

from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration, NoiseDensities
from vimu.core.yamlfile import read_yaml_mapping

_NOISE_KEYS = {
    "gyro_white": "gyroscope_noise_density",
    "gyro_walk": "gyroscope_random_walk",
    "accel_white": "accelerometer_noise_density",
    "accel_walk": "accelerometer_random_walk",
}


def _matrix(entry: Mapping, keys: tuple[str, ...], shape: tuple[int, int], *, source: Path, field: str):
    node = entry
    for key in keys:
        if not isinstance(node, Mapping) or key not in node:
            return None
        node = node[key]
    try:
        value = np.array(node, dtype=float)
    except (TypeError, ValueError):
        raise VimuError(
            f"expected a {shape[0]}x{shape[1]} matrix of numbers", source=source, field=field
        ) from None
    if value.shape != shape:
        raise VimuError(
            f"expected a {shape[0]}x{shape[1]} matrix, got shape {value.shape}", source=source, field=field
        )
    if not np.all(np.isfinite(value)):
        raise VimuError("contains NaN or inf", source=source, field=field)
    return value


def _number(entry: Mapping, key: str, *, source: Path, field: str, default=None):
    if key not in entry or entry[key] is None:
        return default
    try:
        value = float(entry[key])
    except (TypeError, ValueError):
        raise VimuError(f"expected a number, got {entry[key]!r}", source=source, field=field) from None
    if not np.isfinite(value):
        raise VimuError("is NaN or inf", source=source, field=field)
    return value


# OpenVINS's intrinsics keys, the value that means "no correction", and the Kalibr key to use.
_OPENVINS_KEYS = {
    "Tw": (np.eye(3), "gyroscopes.M"),
    "R_IMUtoGYRO": (np.eye(3), "gyroscopes.C_gyro_i"),
    "Ta": (np.eye(3), "accelerometers.M"),
    "R_IMUtoACC": (np.eye(3), "accelerometers.M"),
    "Tg": (np.zeros((3, 3)), "gyroscopes.A"),
}


def _check_openvins_keys(name: str, entry: Mapping, source: Path) -> None:
    for key, (neutral, kalibr_key) in _OPENVINS_KEYS.items():
        value = _matrix(entry, (key,), (3, 3), source=source, field=f"{name}.{key}")
        if value is not None and not np.allclose(value, neutral, atol=1e-12):
            raise VimuError(
                f"OpenVINS intrinsics other than {'zero' if key == 'Tg' else 'the identity'} are not "
                f"read; write the calibration as Kalibr's '{kalibr_key}'",
                source=source,
                field=f"{name}.{key}",
            )


def parse_imu_entry(name: str, entry: Mapping, *, source: Path) -> ImuCalibration:
    """One ``imuK:`` block of a Kalibr IMU-chain file (or OpenVINS's form of it)."""
    if not isinstance(entry, Mapping):
        raise VimuError("expected a mapping of calibration fields", source=source, field=name)
    _check_openvins_keys(name, entry, source)
    T = _matrix(entry, ("T_i_b",), (4, 4), source=source, field=f"{name}.T_i_b")
    if T is None:
        if name != "imu0":
            raise VimuError(
                "missing (the IMU's pose in the body frame)", source=source, field=f"{name}.T_i_b"
            )
        T = np.eye(4)  # Kalibr's reference IMU may omit it: it is the body frame.
    R_imu_body, t = T[:3, :3], T[:3, 3]
    model = str(entry.get("model", "calibrated"))
    accel_M = _matrix(entry, ("accelerometers", "M"), (3, 3), source=source, field=f"{name}.accelerometers.M")
    gyro_M = _matrix(entry, ("gyroscopes", "M"), (3, 3), source=source, field=f"{name}.gyroscopes.M")
    C_gyro = _matrix(
        entry, ("gyroscopes", "C_gyro_i"), (3, 3), source=source, field=f"{name}.gyroscopes.C_gyro_i"
    )
    A = _matrix(entry, ("gyroscopes", "A"), (3, 3), source=source, field=f"{name}.gyroscopes.A")
    if model.startswith("scale-misalignment"):
        absent = [
            label
            for label, value in (
                ("accelerometers.M", accel_M),
                ("gyroscopes.M", gyro_M),
                ("gyroscopes.C_gyro_i", C_gyro),
            )
            if value is None
        ]
        if absent:
            raise VimuError(
                f"missing, required by model '{model}'", source=source, field=f"{name}.{absent[0]}"
            )
    noise_values = {k: _number(entry, v, source=source, field=f"{name}.{v}") for k, v in _NOISE_KEYS.items()}
    noise = NoiseDensities(**noise_values) if all(v is not None for v in noise_values.values()) else None
    try:
        return ImuCalibration(
            name=name,
            R_imu_body=R_imu_body,
            p_body_imu=-R_imu_body.T @ t,
            accel_M=np.eye(3) if accel_M is None else accel_M,
            gyro_M=np.eye(3) if gyro_M is None else gyro_M,
            C_gyro_imu=np.eye(3) if C_gyro is None else C_gyro,
            gyro_A=np.zeros((3, 3)) if A is None else A,
            time_offset_s=_number(
                entry, "time_offset", source=source, field=f"{name}.time_offset", default=0.0
            ),
            noise=noise,
            rate_hz=_number(entry, "update_rate", source=source, field=f"{name}.update_rate"),
            topic=entry.get("rostopic"),
        )
    except VimuError as err:
        raise VimuError(err.message, source=source, field=f"{name}.{err.field}") from None


def read_imu_chain(path: str | PathLike) -> dict[str, ImuCalibration]:
    """All IMUs of a Kalibr IMU-chain YAML, keyed by name (``imu0``, ``imu1``, ...), in file order."""
    path = Path(path)
    doc = read_yaml_mapping(path, "IMU entries (imu0:, imu1:, ...)")
    return {str(name): parse_imu_entry(str(name), entry, source=path) for name, entry in doc.items()}


def rounded_rate(rate_hz: float) -> float:
    """A rate for a file: 6 significant digits (104.99999999999999 → 105.0); a rate measured from
    stamps is not known better than that."""
    return float(f"{rate_hz:.6g}")


def imu_entry(calib: ImuCalibration) -> dict:
    """The Kalibr YAML block for one IMU (inverse of :func:`parse_imu_entry`)."""
    T = np.eye(4)
    T[:3, :3] = calib.R_imu_body
    T[:3, 3] = -calib.R_imu_body @ calib.p_body_imu
    entry: dict = {"T_i_b": T.tolist()}
    if calib.noise is not None:
        for key, kalibr_key in _NOISE_KEYS.items():
            entry[kalibr_key] = float(getattr(calib.noise, key))
    entry["accelerometers"] = {"M": calib.accel_M.tolist()}
    entry["gyroscopes"] = {
        "A": calib.gyro_A.tolist(),
        "C_gyro_i": calib.C_gyro_imu.tolist(),
        "M": calib.gyro_M.tolist(),
    }
    entry["model"] = "scale-misalignment"
    if calib.topic:
        entry["rostopic"] = calib.topic
    entry["time_offset"] = float(calib.time_offset_s)
    if calib.rate_hz is not None:
        entry["update_rate"] = rounded_rate(calib.rate_hz)
    return entry


def write_imu_chain(path: str | PathLike, calibs: Mapping[str, ImuCalibration]) -> Path:
    """Write a Kalibr IMU-chain YAML that :func:`read_imu_chain` (and Kalibr) read back."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {name: imu_entry(calib) for name, calib in calibs.items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return path
