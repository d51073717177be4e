"""Virtual-IMU fusion against exact rigid-body truth (the paper's eqs. 6–9)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rigid import random_calibs, rigid_measurements

from vimu.core.errors import VimuError
from vimu.fusion.array import UnobservableWarning, build_array
from vimu.fusion.virtual import fuse_stacked


def _motion(rng, n=50):
    return (
        rng.normal(scale=2.0, size=(n, 3)),
        rng.normal(scale=5.0, size=(n, 3)),
        rng.normal(scale=5.0, size=(n, 3)) + [0, 0, 9.81],
    )


@settings(max_examples=60, deadline=None)
@given(n=st.integers(3, 18), seed=st.integers(0, 2**32 - 1))
def test_noise_free_fusion_is_exact_for_any_noncollinear_geometry(n, seed):
    rng = np.random.default_rng(seed)
    calibs = random_calibs(rng, n)
    array = build_array(calibs, "imu1")  # virtual = imu1's frame and origin
    omega, alpha, accel = _motion(rng)
    gyro_m, accel_m = rigid_measurements(calibs, omega, alpha, accel)
    maps = array.maps()
    if maps.rank < 3:  # a random draw this flat is not what this test is about
        return
    w, a, al = fuse_stacked(array, gyro_m, accel_m)
    R = calibs[0].R_imu_body
    r0 = calibs[0].p_body_imu
    truth_a = (accel + np.cross(alpha, r0) + np.cross(omega, np.cross(omega, r0))) @ R.T
    np.testing.assert_allclose(w, omega @ R.T, atol=1e-9)
    np.testing.assert_allclose(a, truth_a, atol=1e-9)
    np.testing.assert_allclose(al, alpha @ R.T, atol=1e-8)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 12), seed=st.integers(0, 2**32 - 1))
def test_collinear_array_warns_and_stays_exact(n, seed):
    rng = np.random.default_rng(seed)
    calibs = random_calibs(rng, n, collinear=True)
    array = build_array(calibs, "centroid")  # the centroid lies on the line
    with pytest.warns(UnobservableWarning, match="not observable"):
        maps = array.check_observability()
    assert maps.rank == 2 and maps.alpha is None
    axis = maps.unobservable_axes[0]
    line = array.p_virtual_imu[-1] - array.p_virtual_imu[0]
    assert abs(abs(axis @ line) / np.linalg.norm(line) - 1) < 1e-6  # the column axis
    omega, alpha, accel = _motion(rng)
    gyro_m, accel_m = rigid_measurements(calibs, omega, alpha, accel)
    w, a, al = fuse_stacked(array, gyro_m, accel_m)
    Rv = array.R_body_virtual
    r0 = array.p_body_virtual
    truth_a = (accel + np.cross(alpha, r0) + np.cross(omega, np.cross(omega, r0))) @ Rv
    np.testing.assert_allclose(w, omega @ Rv, atol=1e-9)
    np.testing.assert_allclose(a, truth_a, atol=1e-9)
    assert al is None


def test_nearly_collinear_rank_follows_the_tolerance():
    rng = np.random.default_rng(3)
    calibs = random_calibs(rng, 5, collinear=True)
    bumped = [
        calibs[0].__class__(
            name=c.name, R_imu_body=c.R_imu_body, p_body_imu=c.p_body_imu + rng.normal(scale=1e-3, size=3)
        )
        for c in calibs
    ]
    assert build_array(bumped, "centroid").maps().rank == 2
    assert build_array(bumped, "centroid", rank_tol=1e-6).maps().rank == 3


def test_gyro_gain_is_one_over_sqrt_n_and_gains_match_monte_carlo():
    rng = np.random.default_rng(7)
    for n in (2, 5, 18):
        gains = build_array(random_calibs(rng, n), "centroid").gains()
        np.testing.assert_allclose(gains["gyro"], 1 / np.sqrt(n), rtol=1e-12)
    array = build_array(random_calibs(rng, 6), "imu2")
    maps = array.maps()
    noise = rng.normal(size=(200_000, 18))
    empirical = (noise @ maps.accel.T).std(axis=0)
    np.testing.assert_allclose(empirical, array.gains()["accel"], rtol=0.01)


def test_weighted_gyro_is_inverse_variance_mean():
    rng = np.random.default_rng(11)
    calibs = random_calibs(rng, 4)
    sigma = np.array([1.0, 2.0, 0.5, 4.0])
    array = build_array(calibs, "centroid")
    cov = array.covariance(sigma, "gyro", array.maps(gyro_sigma=sigma))
    np.testing.assert_allclose(np.diag(cov), 1 / np.sum(1 / sigma**2), rtol=1e-12)
    # Weighting never makes the estimate worse than equal weights for the same noise.
    equal = array.covariance(sigma, "gyro")
    assert np.all(np.diag(cov) <= np.diag(equal) + 1e-15)


def test_reference_off_the_line_of_a_collinear_array_is_refused():
    rng = np.random.default_rng(5)
    calibs = random_calibs(rng, 4, collinear=True)
    off = calibs[0].__class__(
        name="off", R_imu_body=np.eye(3), p_body_imu=calibs[0].p_body_imu + [0.5, 0.5, 0.5]
    )
    array = build_array(calibs, "centroid")
    shifted = array.__class__(
        array.names,
        array.R_imu_virtual,
        array.p_virtual_imu - (off.p_body_imu - array.p_body_virtual),
        array.R_body_virtual,
        off.p_body_imu,
        "off",
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(VimuError, match="not observable"):
            shifted.maps()


def test_one_imu_is_not_an_array():
    rng = np.random.default_rng(1)
    with pytest.raises(VimuError, match="at least 2"):
        build_array(random_calibs(rng, 1), "centroid")
