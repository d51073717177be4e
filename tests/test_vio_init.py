"""Initialization from a stationary window on real data (EuRoC V1_01: the first frames stand still)."""

from __future__ import annotations

import numpy as np
import pytest

from vimu.core.types import ImuSamples
from vimu.datasets.euroc import read_euroc
from vimu.vio.deadreckon import initial_state


@pytest.mark.shared_data
def test_euroc_gravity_direction_within_one_degree(euroc_dir):
    seq = read_euroc(euroc_dir)
    imu = seq.imus["imu0"]  # body = imu0 (T_BS identity)
    cam_t = seq.cameras["cam0"].t_ns
    window_s = (cam_t[-1] - cam_t[0]) * 1e-9
    init = initial_state(imu, int(cam_t[-1]), window_s)
    assert init.stationary
    gt = seq.ground_truth.interpolate(np.array([cam_t[-1]]))
    up_body_gt = gt.rotations.as_matrix()[0].T @ np.array([0.0, 0.0, 1.0])
    angle = np.degrees(np.arccos(np.clip(init.up_src @ up_body_gt, -1, 1)))
    assert angle < 1.0, angle
    # The initial attitude maps that direction to world up.
    np.testing.assert_allclose(init.R_world_src @ init.up_src, [0, 0, 1], atol=1e-9)


def test_moving_window_is_not_called_stationary():
    t = np.arange(0, 1.0, 0.005)
    gyro = np.column_stack([0.5 * np.sin(4 * t), np.zeros_like(t), np.zeros_like(t)])
    accel = np.tile([0.0, 0.0, 9.81], (t.size, 1))
    init = initial_state(ImuSamples((t * 1e9).astype(np.int64), gyro, accel), int(t[-1] * 1e9), 1.0)
    assert not init.stationary
    np.testing.assert_allclose(init.gyro_bias, 0.0)
