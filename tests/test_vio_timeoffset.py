"""Camera–IMU time offset from the camera's and the gyro's rotations (vimu.vio.timeoffset),
and the re-initialization policy's patience after a rebuild (vimu.vio.initializer)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.types import ImuSamples
from vimu.vio.backend import KeyframeState
from vimu.vio.initializer import ReinitPolicy
from vimu.vio.timeoffset import TimeOffsetEstimator, frame_rotation


def _attitude(t: np.ndarray) -> Rotation:
    """R_world_src(t), t (n,) s: a hand-held camera's pans, peaks near 1.4 rad/s."""
    return Rotation.from_rotvec(
        np.c_[0.45 * np.sin(2.1 * t), 0.4 * np.sin(1.3 * t + 1.0), 0.1 * np.sin(3.1 * t)]
    )


def _rate(t: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Body rate (n, 3) rad/s of ``_attitude`` (central difference)."""
    return (_attitude(t - h / 2).inv() * _attitude(t + h / 2)).as_rotvec() / h


def test_frame_rotation_is_exact_for_a_pure_rotation():
    rng = np.random.default_rng(0)
    rays = np.c_[rng.uniform(-0.8, 0.8, (200, 2)), np.ones(200)]
    R_a_b = Rotation.from_rotvec([0.02, -0.05, 0.01])
    in_b = rays @ R_a_b.as_matrix()  # rays of a seen from b: R_b_a r_a, row-wise
    rv, parallax = frame_rotation(rays[:, :2], in_b[:, :2] / in_b[:, 2:])
    np.testing.assert_allclose(rv, R_a_b.as_rotvec(), atol=1e-9)
    assert parallax < 1e-9


@pytest.mark.parametrize("true_offset_s", [-0.0139, 0.008])
def test_time_offset_recovered_from_pans(true_offset_s):
    """Images stamped ``true_offset_s`` off the IMU clock (t_imu = t_cam + td), a gyro with a
    0.01 rad/s bias and BMI055 white noise, a camera rotated 0.3° from the IMU's axes."""
    rng = np.random.default_rng(1)
    t_imu = np.arange(0.0, 12.0, 0.005)
    gyro = _rate(t_imu) + [0.01, -0.004, 0.002] + rng.normal(0.0, 1.7e-4 * np.sqrt(200), (len(t_imu), 3))
    imu = ImuSamples((t_imu * 1e9).astype(np.int64), gyro, np.zeros_like(gyro), "src", "imu0")
    R_src_cam = Rotation.from_rotvec(np.radians([0.2, -0.2, 0.1])).as_matrix()
    points = rng.normal(0.0, 1.0, (300, 3)) * [3, 3, 1] + [0, 0, 4]  # world, around the camera's view
    est = TimeOffsetEstimator(imu, R_src_cam)
    for t_cam in np.arange(0.5, 11.0, 0.05):
        R_world_cam = _attitude(np.array([t_cam + true_offset_s]))[0].as_matrix() @ R_src_cam
        pc = points @ R_world_cam  # world → camera (no translation: rotation only)
        xy = pc[:, :2] / pc[:, 2:]
        xy += rng.normal(0.0, 0.5 / 640, xy.shape)  # half a pixel at f = 640 px
        est.add_frame(int(t_cam * 1e9), np.arange(300), xy)
    assert est.history, "no estimate"
    assert est.offset_s == pytest.approx(true_offset_s, abs=1e-3)


def test_offset_sigma_matches_the_scatter_over_short_windows():
    """The σ a moving start's significance test uses (``offset_sigma_s``), over 40 windows of
    2 s pans (0.1 rad of rotation is enough to estimate): the errors scatter about as σ says
    (measured: their standard deviation is 1.31 σ; a σ off by √2 either way leaves the band)."""
    true_offset_s = -0.0139
    t_imu = np.arange(0.0, 12.0, 0.005)
    R_src_cam = Rotation.from_rotvec(np.radians([0.2, -0.2, 0.1])).as_matrix()
    z = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        gyro = _rate(t_imu) + [0.01, -0.004, 0.002] + rng.normal(0.0, 1.7e-4 * np.sqrt(200), (len(t_imu), 3))
        imu = ImuSamples((t_imu * 1e9).astype(np.int64), gyro, np.zeros_like(gyro), "src", "imu0")
        points = rng.normal(0.0, 1.0, (300, 3)) * [3, 3, 1] + [0, 0, 4]
        est = TimeOffsetEstimator(imu, R_src_cam, min_rotation_rad=0.1)
        start = rng.uniform(0.5, 9.0)
        for t_cam in np.arange(start, start + 2.0, 0.05):
            pc = points @ (_attitude(np.array([t_cam + true_offset_s]))[0].as_matrix() @ R_src_cam)
            xy = pc[:, :2] / pc[:, 2:] + rng.normal(0.0, 0.5 / 640, (300, 2))
            est.add_frame(int(t_cam * 1e9), np.arange(300), xy)
            if est.history:
                break
        assert est.history, f"no estimate in window {seed}"
        z.append((est.offset_s - true_offset_s) / est.offset_sigma_s)
    assert 1.0 < np.std(z) < 1.7 and abs(np.mean(z)) < 0.6, (np.mean(z), np.std(z))


def _state(speed: float = 0.5) -> KeyframeState:
    return KeyframeState(0, np.eye(3), np.zeros(3), np.array([speed, 0.0, 0.0]), np.zeros(3), np.zeros(3))


def test_reinit_waits_for_the_new_visual_part():
    policy = ReinitPolicy()
    # Right after a rebuild, or while its new landmarks have not come yet: no new trigger.
    assert not policy.may_trigger(0.5, new_landmarks=10)
    assert not policy.may_trigger(2.0, new_landmarks=0)
    # It had its chance: landmarks came (and went), or the retry time passed without any.
    assert policy.may_trigger(2.0, new_landmarks=10)
    assert policy.may_trigger(policy.retry_s, new_landmarks=0)
    assert policy.reason(1.5, True, _state()) == "no visual factors for 1.5 s"
    assert policy.reason(1.5, False, _state()) is None  # a still start has nothing to lose
    assert "implausible speed" in policy.reason(0.0, True, _state(speed=9.0))
