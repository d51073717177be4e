"""Basalt: ``calibration.json`` in the schema of Basalt's own calibration files
(``{"value0": {"T_imu_cam": [...], "intrinsics": [...], "resolution": [...], ...}}``).

Camera types: ``pinhole`` (no distortion), ``pinhole-radtan8`` (k1 k2 p1 p2 k3, k4..k6 = 0,
``rpmax`` 0: no validity radius) and ``kb4`` (equidistant k1..k4). Noise: continuous densities
(Basalt multiplies by √``imu_update_rate``). ``T_imu_cam`` maps camera points into the IMU.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vimu.datasets.export.common import TargetInput

CALIBRATION = "calibration.json"
_IDENTITY = {"px": 0.0, "py": 0.0, "pz": 0.0, "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0}


def _pose(R: np.ndarray, p: np.ndarray) -> dict:
    q = Rotation.from_matrix(R).as_quat()
    return {
        "px": float(p[0]), "py": float(p[1]), "pz": float(p[2]),
        "qx": float(q[0]), "qy": float(q[1]), "qz": float(q[2]), "qw": float(q[3]),
    }  # fmt: skip


def intrinsics(t: TargetInput) -> dict:
    m = t.camera
    base = {"fx": m.fx, "fy": m.fy, "cx": m.cx, "cy": m.cy}
    if m.distortion_model == "equidistant":
        return {
            "camera_type": "kb4",
            "intrinsics": {**base, **dict(zip(("k1", "k2", "k3", "k4"), m.distortion, strict=True))},
        }
    if m.distortion_model == "none":
        return {"camera_type": "pinhole", "intrinsics": base}
    d = list(m.distortion) + [0.0] * (5 - len(m.distortion))
    k1, k2, p1, p2, k3 = d
    terms = {"k1": k1, "k2": k2, "p1": p1, "p2": p2, "k3": k3, "k4": 0.0, "k5": 0.0, "k6": 0.0, "rpmax": 0.0}
    return {"camera_type": "pinhole-radtan8", "intrinsics": {**base, **terms}}


def calibration_doc(t: TargetInput) -> dict:
    n = t.noise
    return {
        "value0": {
            "T_imu_cam": [_pose(t.camera.R_body_cam, t.camera.p_body_cam)],
            "intrinsics": [intrinsics(t)],
            "resolution": [[int(t.camera.width), int(t.camera.height)]],
            "vignette": [],
            "calib_accel_bias": [0.0] * 9,
            "calib_gyro_bias": [0.0] * 12,
            "imu_update_rate": float(t.rate_hz),
            "accel_noise_std": float(n.accel_white),
            "gyro_noise_std": float(n.gyro_white),
            "accel_bias_std": float(n.accel_walk),
            "gyro_bias_std": float(n.gyro_walk),
            "T_mocap_world": dict(_IDENTITY),
            "T_imu_marker": dict(_IDENTITY),
            "mocap_time_offset_ns": 0,
            "mocap_to_imu_offset_ns": 0,
            "cam_time_offset_ns": 0,
        }
    }


def write(folder: Path, t: TargetInput) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / CALIBRATION).write_text(json.dumps(calibration_doc(t), indent=4) + "\n")
    return [folder / CALIBRATION]
