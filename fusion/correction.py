"""Intrinsic correction: invert Kalibr's scale-misalignment model, and static bias estimation.

Kalibr's model (``ImuCalibration``) with ``a_i``/``ω_i`` the true specific force and rate in the
IMU (accelerometer) frame::

    a_m = M_a a_i + b_a
    ω_m = M_g C_gyro ω_i + A (C_gyro a_i) + b_g

so ``a_i = M_a⁻¹ (a_m − b_a)`` and ``ω_i = (M_g C_gyro)⁻¹ (ω_m − A C_gyro a_i − b_g)``. The gyro
needs the *gyro* M and C_gyro (on the MagPIE LSM6DSOX units M_g ≈ 0.87: raw gyros read ~13% low);
the paper's code applied the accelerometer's M to the gyro.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from vimu.core.constants import GRAVITY
from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration, ImuSamples


def correct(samples: ImuSamples, calib: ImuCalibration) -> ImuSamples:
    """Raw measurements → rate (rad/s) and specific force (m/s²) in the IMU frame.

    Kalibr's chain file carries no biases: they stay in the output (see :func:`static_biases`).
    """
    # (M @ Xᵀ)ᵀ with 3×3 inverses: for (n, 3) data much faster than solve() or X @ Mᵀ.
    accel = (np.linalg.inv(calib.accel_M) @ samples.accel.T).T
    gyro_raw = samples.gyro - ((calib.gyro_A @ calib.C_gyro_imu) @ accel.T).T
    gyro = (np.linalg.inv(calib.gyro_M @ calib.C_gyro_imu) @ gyro_raw.T).T
    return replace(samples, gyro=gyro, accel=accel, frame=calib.name)


@dataclass(frozen=True)
class StaticWindow:
    """A stationary interval ``[start_ns, stop_ns]`` on the recording clock."""

    start_ns: int
    stop_ns: int

    @property
    def duration_s(self) -> float:
        return (self.stop_ns - self.start_ns) * 1e-9


def detect_static_window(
    samples: ImuSamples,
    *,
    min_duration_s: float = 1.0,
    gyro_std_max: float = 0.02,
    accel_std_max: float = 0.2,
) -> StaticWindow | None:
    """The first interval of at least ``min_duration_s`` where the stream stands still.

    Still means, over every sliding window of ``min_duration_s``: per-axis gyro standard
    deviation ≤ ``gyro_std_max`` rad/s and accel ≤ ``accel_std_max`` m/s². The window is then
    grown while it stays still. ``None`` if there is no such interval.
    """
    t = samples.t_ns
    if len(samples) < 3 or samples.duration_s < min_duration_s:
        return None
    x = np.hstack([samples.gyro, samples.accel])
    limits = np.array([gyro_std_max] * 3 + [accel_std_max] * 3)
    csum = np.vstack([np.zeros(6), np.cumsum(x, axis=0)])
    csq = np.vstack([np.zeros(6), np.cumsum(x**2, axis=0)])
    ends = np.searchsorted(t, t + int(min_duration_s * 1e9), side="right")  # exclusive end per start
    full = ends <= len(t)
    count = (ends - np.arange(len(t)))[:, None]
    mean = (csum[ends] - csum[: len(t)]) / count
    var = (csq[ends] - csq[: len(t)]) / count - mean**2
    ok = full & (t[np.minimum(ends, len(t)) - 1] - t >= int(0.9 * min_duration_s * 1e9))
    ok &= np.all(np.sqrt(np.maximum(var, 0)) <= limits, axis=1)
    if not ok.any():
        return None
    first = int(np.argmax(ok))
    run = ~ok[first:]
    last = first + (int(np.argmax(run)) - 1 if run.any() else len(run) - 1)
    return StaticWindow(int(t[first]), int(t[ends[last] - 1]))


def static_biases(
    samples: ImuSamples, window: StaticWindow, gravity_imu: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(gyro_bias, accel_bias) in the IMU frame from a stationary window of *corrected* samples.

    The gyro bias is the mean rate (Earth rate, 7e-5 rad/s, is below these sensors' bias).
    One still pose cannot tell an accelerometer bias from tilt: with ``gravity_imu`` ((3,) the
    specific force the IMU should read, e.g. from an array consensus) the bias is the difference
    to it; without, only the magnitude error along the mean direction is removed.
    """
    sel = (samples.t_ns >= window.start_ns) & (samples.t_ns <= window.stop_ns)
    if sel.sum() < 10:
        raise VimuError(
            f"the static window {window.start_ns}..{window.stop_ns} ns holds only {int(sel.sum())} samples",
            source=samples.name,
            field="static_window",
        )
    gyro_bias = samples.gyro[sel].mean(axis=0)
    mean_f = samples.accel[sel].mean(axis=0)
    if gravity_imu is None:
        gravity_imu = GRAVITY * mean_f / np.linalg.norm(mean_f)
    return gyro_bias, mean_f - np.asarray(gravity_imu, dtype=float)
