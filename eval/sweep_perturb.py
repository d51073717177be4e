"""Perturbations a sweep applies to a run: camera blackout, an IMU fault, calibration error.

All act on what the estimator is given, never on the ground truth:

- ``camera_blackout: {start_s, duration_s}``: frames from ``start_s`` after the first frame,
  for ``duration_s``, are replaced by black images (the front end loses every track).
- ``imu_fault: {imu, sensor: gyro|accel, kind: bias|stuck, value, start_s, duration_s}``: on
  one IMU's raw samples from ``start_s`` after its first sample (for ``duration_s``, default
  to the end): ``bias`` adds ``value`` (3 numbers, rad/s or m/s²), ``stuck`` repeats the
  sample at ``start_s``.
- ``calibration_error: {rotation_deg, translation_m, seed, imus}``: every listed IMU's
  extrinsic (``R_imu_body``, ``p_body_imu``) is moved by a random rotation of exactly
  ``rotation_deg`` and a random translation of exactly ``translation_m``, seeded, so the
  estimator fuses with a slightly wrong calibration.
- ``process_exit: CODE``: the run's process exits with CODE before doing anything (tests use
  it to check that a dying run is recorded failed and the sweep carries on).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import Sequence

_FIELDS = {
    "camera_blackout": {"start_s", "duration_s"},
    "imu_fault": {"imu", "sensor", "kind", "value", "start_s", "duration_s"},
    "calibration_error": {"rotation_deg", "translation_m", "seed", "imus"},
}


def _number(block: dict, key: str, source: str, where: str, *, default=None, positive=False) -> float | None:
    value = block.get(key, default)
    if value is None:
        return None
    if (
        not isinstance(value, int | float)
        or isinstance(value, bool)
        or (positive and value <= 0)
        or value < 0
    ):
        raise VimuError(
            "expected a non-negative number" if not positive else "expected a positive number",
            source=source,
            field=f"{where}.{key}",
        )
    return float(value)


def check_perturb(p: dict, source: str, where: str) -> None:
    """Validate a perturbation mapping; errors name ``where.key``."""
    for name, allowed in _FIELDS.items():
        if name not in p:
            continue
        block = p[name]
        if not isinstance(block, dict):
            raise VimuError("expected a mapping", source=source, field=f"{where}.{name}")
        unknown = sorted(set(block) - allowed)
        if unknown:
            raise VimuError(
                f"unknown key (expected one of {', '.join(sorted(allowed))})",
                source=source,
                field=f"{where}.{name}.{unknown[0]}",
            )
    if "camera_blackout" in p:
        b = p["camera_blackout"]
        _number(b, "start_s", source, f"{where}.camera_blackout", default=0.0)
        if _number(b, "duration_s", source, f"{where}.camera_blackout", positive=True) is None:
            raise VimuError("missing", source=source, field=f"{where}.camera_blackout.duration_s")
    if "imu_fault" in p:
        f = p["imu_fault"]
        w = f"{where}.imu_fault"
        if not isinstance(f.get("imu"), str):
            raise VimuError("expected an IMU name", source=source, field=f"{w}.imu")
        if f.get("sensor", "gyro") not in ("gyro", "accel"):
            raise VimuError("expected gyro or accel", source=source, field=f"{w}.sensor")
        if f.get("kind", "bias") not in ("bias", "stuck"):
            raise VimuError("expected bias or stuck", source=source, field=f"{w}.kind")
        if f.get("kind", "bias") == "bias":
            v = f.get("value")
            if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, int | float) for x in v)):
                raise VimuError("expected three numbers (rad/s or m/s²)", source=source, field=f"{w}.value")
        _number(f, "start_s", source, w, default=0.0)
        _number(f, "duration_s", source, w, positive=True)
    if "calibration_error" in p:
        c = p["calibration_error"]
        w = f"{where}.calibration_error"
        _number(c, "rotation_deg", source, w, default=0.0)
        _number(c, "translation_m", source, w, default=0.0)
        if not isinstance(c.get("seed", 0), int):
            raise VimuError("expected an integer", source=source, field=f"{w}.seed")
        imus = c.get("imus", "all")
        if imus != "all" and not (isinstance(imus, list) and all(isinstance(n, str) for n in imus)):
            raise VimuError("expected 'all' or a list of IMU names", source=source, field=f"{w}.imus")
    if "process_exit" in p and not isinstance(p["process_exit"], int):
        raise VimuError("expected an exit code", source=source, field=f"{where}.process_exit")


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def apply_to_sequence(seq: Sequence, p: dict) -> Sequence:
    """The IMU fault and calibration error of ``p`` applied to ``seq`` (in place; returned)."""
    if "imu_fault" in p:
        f = p["imu_fault"]
        name = f["imu"]
        if name not in seq.imus:
            raise VimuError(
                f"no IMU {name!r} (have {', '.join(seq.imus)})", source="perturb", field="imu_fault.imu"
            )
        s = seq.imus[name]
        t0 = int(s.t_ns[0]) + int(float(f.get("start_s", 0.0)) * 1e9)
        dur = f.get("duration_s")
        mask = s.t_ns >= t0
        if dur is not None:
            mask &= s.t_ns < t0 + int(float(dur) * 1e9)
        data = (s.gyro if f.get("sensor", "gyro") == "gyro" else s.accel).copy()
        if mask.any():
            if f.get("kind", "bias") == "bias":
                data[mask] += np.asarray(f["value"], dtype=float)
            else:
                data[mask] = data[np.flatnonzero(mask)[0]]
        sensor = "gyro" if f.get("sensor", "gyro") == "gyro" else "accel"
        seq.imus[name] = dataclasses.replace(s, **{sensor: data})
    if "calibration_error" in p:
        c = p["calibration_error"]
        rng = np.random.default_rng(int(c.get("seed", 0)))
        names = sorted(seq.calibrations) if c.get("imus", "all") == "all" else list(c["imus"])
        angle = np.deg2rad(float(c.get("rotation_deg", 0.0)))
        shift = float(c.get("translation_m", 0.0))
        for name in names:
            if name not in seq.calibrations:
                raise VimuError(
                    f"no calibration for {name!r}", source="perturb", field="calibration_error.imus"
                )
            cal = seq.calibrations[name]
            dR = Rotation.from_rotvec(angle * _random_unit(rng)).as_matrix()
            seq.calibrations[name] = dataclasses.replace(
                cal,
                R_imu_body=cal.R_imu_body @ dR,
                p_body_imu=np.asarray(cal.p_body_imu) + shift * _random_unit(rng),
            )
    return seq


def blackout_filter(seq: Sequence, camera: str, p: dict):
    """``(index, image) -> image`` blacking out the configured frames, or None."""
    if "camera_blackout" not in p or camera not in seq.cameras:
        return None
    b = p["camera_blackout"]
    t = seq.cameras[camera].t_ns
    t0 = int(t[0]) + int(float(b.get("start_s", 0.0)) * 1e9)
    dark = set(np.flatnonzero((t >= t0) & (t < t0 + int(float(b["duration_s"]) * 1e9))).tolist())

    def black(i: int, image: np.ndarray) -> np.ndarray:
        return np.zeros_like(image) if i in dark else image

    return black
