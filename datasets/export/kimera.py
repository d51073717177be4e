"""Kimera-VIO: ``ImuParams.yaml`` and ``LeftCameraParams.yaml`` (EuRoC-style ``T_BS``: sensor →
body, the body being the IMU). Densities are continuous (Kimera hands their squares to GTSAM)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vimu.core.constants import GRAVITY
from vimu.datasets.export.common import TargetInput
from vimu.datasets.export.opencv_yaml import Comment, dumps

IMU = "ImuParams.yaml"
CAMERA = "LeftCameraParams.yaml"


def _T_BS(T: np.ndarray) -> dict:
    return {"cols": 4, "rows": 4, "data": [float(v) for v in np.asarray(T).ravel()]}


def imu_doc(t: TargetInput) -> dict:
    n = t.noise
    return {
        "note": Comment(f"written by vimu export; {t.provenance()}"),
        "sensor_type": "imu",
        "comment": f"vimu export of {t.source}",
        "T_BS": _T_BS(np.eye(4)),
        "rate_hz": float(t.rate_hz),
        "gyroscope_noise_density": n.gyro_white,
        "gyroscope_random_walk": n.gyro_walk,
        "accelerometer_noise_density": n.accel_white,
        "accelerometer_random_walk": n.accel_walk,
        "imu_preintegration_type": 1,
        "imu_integration_sigma": 1.0e-8,
        "imu_time_shift": 0.0,
        "n_gravity": [0.0, 0.0, -float(GRAVITY)],
    }


def camera_doc(t: TargetInput) -> dict:
    m = t.camera
    model = {"equidistant": "equidistant"}.get(m.distortion_model, "radial-tangential")
    coeffs = list(m.distortion) if m.distortion_model != "none" else [0.0, 0.0, 0.0, 0.0]
    return {
        "note": Comment(f"written by vimu export; {t.provenance()}"),
        "camera_id": "left_cam",
        "T_BS": _T_BS(t.T_imu_cam),
        "rate_hz": round(t.camera_rate_hz, 6),
        "resolution": [int(m.width), int(m.height)],
        "camera_model": "pinhole",
        "intrinsics": [m.fx, m.fy, m.cx, m.cy],
        "distortion_model": model,
        "distortion_coefficients": [float(c) for c in coeffs],
    }


def write(folder: Path, t: TargetInput) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / IMU).write_text(dumps(imu_doc(t)))
    (folder / CAMERA).write_text(dumps(camera_doc(t)))
    return [folder / IMU, folder / CAMERA]
