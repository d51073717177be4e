"""Exact rigid-body IMU measurements for tests (virtual frame = body frame here)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.constants import GRAVITY_WORLD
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


def _quat_mul(q, r):  # (w, x, y, z) Hamilton product
    w1, x1, y1, z1 = q
    w2, x2, y2, z2 = r
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def strapdown_rk4(gyro, accel, t_s, R0, v0, p0) -> np.ndarray:
    """Classic RK4 strapdown over sample pairs (k, k+1 = midpoint, k+2), independent of vimu's
    integrators: body rate (n, 3) rad/s and specific force (n, 3) m/s² at stamps ``t_s`` (n,) s,
    from attitude R0 (body → world), velocity v0 and position p0 (world, m/s and m). Returns the
    positions (m, 3) at samples 0, 2, 4, ..."""
    q = Rotation.from_matrix(R0).as_quat()[[3, 0, 1, 2]]
    v, p = np.array(v0, dtype=float), np.array(p0, dtype=float)
    out = [p.copy()]

    def deriv(q, v, w, f):
        R = Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix()
        return 0.5 * _quat_mul(q, np.concatenate([[0.0], w])), R @ f + GRAVITY_WORLD, v

    for k in range(0, len(t_s) - 2, 2):
        h = t_s[k + 2] - t_s[k]
        w0, wm, w1 = gyro[k], gyro[k + 1], gyro[k + 2]
        f0, fm, f1 = accel[k], accel[k + 1], accel[k + 2]
        k1 = deriv(q, v, w0, f0)
        k2 = deriv(q + h / 2 * k1[0], v + h / 2 * k1[1], wm, fm)
        k3 = deriv(q + h / 2 * k2[0], v + h / 2 * k2[1], wm, fm)
        k4 = deriv(q + h * k3[0], v + h * k3[1], w1, f1)
        p = p + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        q /= np.linalg.norm(q)
        out.append(p.copy())
    return np.array(out)
