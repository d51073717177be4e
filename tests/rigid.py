"""Exact rigid-body IMU measurements for tests (virtual frame = body frame here)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.types import ImuCalibration


def random_calibs(
    rng: np.random.Generator, n: int, spread: float = 0.3, collinear: bool = False, intrinsics: bool = False
) -> list[ImuCalibration]:
    """n IMUs with random orientations and positions (m); optionally on one line, with Kalibr intrinsics."""
    R = Rotation.random(n, random_state=rng).as_matrix()
    if collinear:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        p = rng.uniform(-spread, spread, size=(n, 1)) * direction + rng.normal(scale=spread, size=3)
    else:
        p = rng.uniform(-spread, spread, size=(n, 3))
    calibs = []
    for i in range(n):
        extra = {}
        if intrinsics:
            extra = dict(
                accel_M=np.tril(np.eye(3) + rng.normal(scale=0.02, size=(3, 3))),
                gyro_M=np.tril(np.eye(3) * 0.87 + rng.normal(scale=0.01, size=(3, 3))),
                C_gyro_imu=Rotation.from_rotvec(rng.normal(scale=0.01, size=3)).as_matrix(),
                gyro_A=rng.normal(scale=2e-4, size=(3, 3)),
            )
        calibs.append(ImuCalibration(name=f"imu{i + 1}", R_imu_body=R[i], p_body_imu=p[i], **extra))
    return calibs


def rigid_measurements(calibs, omega, alpha, accel, raw: bool = False):
    """Per-IMU (n, N, 3) gyro and accel for body rate ω, angular acceleration α and specific force
    ``accel`` at the body origin ((n, 3) each, body frame). ``raw`` applies Kalibr's forward model."""
    gyros, accels = [], []
    for c in calibs:
        r = c.p_body_imu[None, :]
        f_body = accel + np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))
        a_i = f_body @ c.R_imu_body.T
        w_i = omega @ c.R_imu_body.T
        if raw:
            a_m = a_i @ c.accel_M.T
            w_m = w_i @ (c.gyro_M @ c.C_gyro_imu).T + a_i @ (c.gyro_A @ c.C_gyro_imu).T
            a_i, w_i = a_m, w_m
        gyros.append(w_i)
        accels.append(a_i)
    return np.stack(gyros, axis=1), np.stack(accels, axis=1)
