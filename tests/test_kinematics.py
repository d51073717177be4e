"""Angular velocity from orientations, resampling and low-pass."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.fusion.kinematics import angular_velocity_body, lowpass, resample_linear, uniform_grid


def test_constant_twist_is_recovered_in_body_frame():
    rng = np.random.default_rng(1)
    omega_body = np.array([0.3, -1.2, 0.7])  # rad/s
    R0 = Rotation.random(rng=rng)
    t_ns = 5_000_000_000 + np.cumsum(rng.integers(3_000_000, 12_000_000, 200))  # jittered ~130 Hz
    dt = (t_ns - t_ns[0]) * 1e-9
    # Constant body twist: R(t) = R0 · exp(t ω_body).
    R = R0 * Rotation.from_rotvec(dt[:, None] * omega_body)
    t_mid, omega = angular_velocity_body(t_ns, R.as_quat())
    np.testing.assert_allclose(omega, np.broadcast_to(omega_body, omega.shape), atol=1e-9)
    assert t_mid.dtype == np.int64 and np.all((t_mid > t_ns[:-1]) & (t_mid < t_ns[1:]))
    # A world-frame twist would differ: the result must not equal R0 @ ω unless R0 is identity.
    assert not np.allclose(omega[0], R0.apply(omega_body), atol=1e-3)


def test_quaternion_sign_flips_do_not_matter():
    t_ns = np.arange(10) * 10_000_000
    R = Rotation.from_rotvec(np.outer(np.arange(10) * 0.01, [0, 0, 1.0]))
    q = R.as_quat()
    q[::2] *= -1
    _, omega = angular_velocity_body(t_ns, q)
    np.testing.assert_allclose(omega, [[0, 0, 1.0]] * 9, atol=1e-9)


def test_bad_stamps_raise():
    with pytest.raises(VimuError, match="strictly increasing"):
        angular_velocity_body(np.array([0, 10, 10]), Rotation.identity(3).as_quat())
    with pytest.raises(VimuError, match="at least two"):
        angular_velocity_body(np.array([0]), Rotation.identity(1).as_quat())


def test_resample_linear_masks_gaps_and_outside():
    t = np.array([0, 10, 20, 100, 110], dtype=np.int64)
    v = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    out = resample_linear(t, v, np.array([-5, 5, 15, 50, 105, 120, 20, 100]), max_gap_ns=30)
    np.testing.assert_allclose(out[[1, 2, 4]], [0.5, 1.5, 10.5])
    assert np.isnan(out[[0, 3, 5]]).all()
    # A stamp exactly on a sample is data even at the edge of a gap.
    np.testing.assert_allclose(out[[6, 7]], [2.0, 10.0])


def test_uniform_grid_and_lowpass_keep_phase():
    g = uniform_grid(0, 10_000_000_000, 100.0)
    assert g.shape == (1001,) and g[-1] == 10_000_000_000
    x = g * 1e-9
    slow = np.sin(2 * np.pi * 0.5 * x)
    noisy = slow + 0.5 * np.sin(2 * np.pi * 30 * x)
    filtered = lowpass(noisy, 100.0, 5.0)
    # Zero phase: the slow component passes unchanged and undelayed (away from the edges).
    np.testing.assert_allclose(filtered[100:-100], slow[100:-100], atol=5e-3)
    with pytest.raises(VimuError, match="cutoff"):
        lowpass(noisy, 100.0, 60.0)
