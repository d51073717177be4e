"""The whole virtual_imu pipeline: Kalibr inversion, clocks, gaps, biases, residual noise."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from rigid import random_calibs, rigid_measurements

from vimu.core.errors import VimuError
from vimu.core.types import ImuSamples
from vimu.fusion.array import UnobservableWarning
from vimu.fusion.correction import StaticWindow
from vimu.fusion.virtual import FusionConfig, virtual_imu

RATE = 100.0


def _smooth_motion(t_s):
    """Slow, analytic rate / angular acceleration / specific force at the body origin."""
    omega = np.stack([0.3 * np.sin(0.5 * t_s), 0.2 * np.cos(0.3 * t_s), 0.5 * np.sin(0.2 * t_s + 1)], axis=1)
    alpha = np.stack(
        [0.15 * np.cos(0.5 * t_s), -0.06 * np.sin(0.3 * t_s), 0.1 * np.cos(0.2 * t_s + 1)], axis=1
    )
    accel = np.stack([np.sin(0.4 * t_s), 0.5 * np.cos(0.7 * t_s), 9.81 + 0.2 * np.sin(t_s)], axis=1)
    return omega, alpha, accel


def _streams(calibs, rng, duration=20.0, jitter=False, noise=None, still_until=0.0):
    streams = {}
    for i, c in enumerate(calibs):
        t_s = np.arange(0, duration, 1 / RATE) + (rng.uniform(0, 1 / RATE) if jitter else 0.0)
        omega, alpha, accel = _smooth_motion(t_s)
        if still_until:
            still = t_s < still_until
            omega[still], alpha[still] = 0.0, 0.0
            accel[still] = [0.0, 0.0, 9.81]
        g, a = rigid_measurements([c], omega, alpha, accel, raw=True)
        g, a = g[:, 0], a[:, 0]
        if noise is not None:
            g = g + rng.normal(scale=noise[i][0], size=g.shape)
            a = a + rng.normal(scale=noise[i][1], size=a.shape)
        streams[c.name] = ImuSamples(np.round(t_s * 1e9).astype(np.int64) + 10**18, g, a, name=c.name)
    return streams


def _truth_at(samples, calib0):
    t_s = (samples.t_ns - 10**18) * 1e-9
    omega, alpha, accel = _smooth_motion(t_s)
    return omega, alpha, accel


def test_raw_kalibr_streams_fuse_exactly_when_synchronous():
    rng = np.random.default_rng(0)
    calibs = random_calibs(rng, 5, intrinsics=True)
    result = virtual_imu(_streams(calibs, rng), {c.name: c for c in calibs}, FusionConfig(reference="imu1"))
    omega, alpha, accel = _truth_at(result.samples, calibs[0])
    R, r = calibs[0].R_imu_body, calibs[0].p_body_imu
    np.testing.assert_allclose(result.samples.gyro, omega @ R.T, atol=1e-9)
    f = accel + np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))
    np.testing.assert_allclose(result.samples.accel, f @ R.T, atol=1e-9)
    assert result.summary.epochs_written == len(result.samples) == 2000


def test_asynchronous_streams_with_gaps_and_backwards_stamps():
    rng = np.random.default_rng(1)
    calibs = random_calibs(rng, 4)
    streams = _streams(calibs, rng, jitter=True)
    s = streams["imu2"]
    gap_start, gap_stop = s.t_ns[500], s.t_ns[520]
    s = s.slice((s.t_ns <= gap_start) | (s.t_ns >= gap_stop))  # a 0.2 s gap in imu2
    order = np.arange(len(s))
    order[[100, 101]] = order[[101, 100]]  # one backwards step
    s = s.slice(np.concatenate([order, [order[-1]]]))  # and one repeated stamp
    s.cleaning = None
    streams["imu2"] = s
    result = virtual_imu(streams, {c.name: c for c in calibs}, FusionConfig(reference="imu1"))
    out = result.samples
    assert np.all(np.diff(out.t_ns) > 0)
    rep = {r.name: r for r in result.summary.imus}["imu2"]
    assert rep.cleaning.n_duplicates == 1 and rep.cleaning.n_reordered == 1 and rep.gaps == 1
    in_gap = (out.t_ns > gap_start) & (out.t_ns < gap_stop)
    assert in_gap.sum() >= 18
    assert np.all(result.n_used[in_gap] == 3)  # fused from the IMUs that have data, not interpolated
    assert result.summary.epochs_reduced >= 18
    omega, alpha, accel = _truth_at(out, calibs[0])
    R = calibs[0].R_imu_body
    # linear interpolation of slow motion at 100 Hz: errors well below sensor noise
    np.testing.assert_allclose(out.gyro, omega @ R.T, atol=2e-5)


def test_epochs_with_too_few_imus_are_left_out_and_counted():
    rng = np.random.default_rng(2)
    calibs = random_calibs(rng, 2)
    streams = _streams(calibs, rng)
    s = streams["imu2"]
    streams["imu2"] = s.slice((s.t_ns <= s.t_ns[300]) | (s.t_ns >= s.t_ns[400]))  # 99 samples gone
    with pytest.warns(UnobservableWarning):  # two IMUs are always collinear
        result = virtual_imu(streams, {c.name: c for c in calibs}, FusionConfig(reference="imu1"))
    assert result.summary.epochs_dropped == 99
    assert len(result.samples) == 2000 - 99


def test_residuals_recover_each_imus_white_noise():
    rng = np.random.default_rng(3)
    calibs = random_calibs(rng, 5)
    truth = [(0.002 * (i + 1), 0.02 * (i + 1)) for i in range(5)]
    streams = _streams(calibs, rng, duration=60.0, jitter=True, noise=truth)
    result = virtual_imu(streams, {c.name: c for c in calibs}, FusionConfig(reference="centroid"))
    for rep, (sg, sa) in zip(result.summary.imus, truth, strict=True):
        np.testing.assert_allclose(rep.gyro_sigma, sg, rtol=0.1)
        np.testing.assert_allclose(rep.accel_sigma, sa, rtol=0.1)
    # equal weights, isotropic noise: virtual sigma (1/N)·√Σσ² on every axis
    expected = np.sqrt(np.sum(np.array(truth)[:, 0] ** 2)) / 5
    np.testing.assert_allclose(result.summary.virtual_gyro_sigma, expected, rtol=0.05)


def test_static_window_biases_are_removed_consistently():
    rng = np.random.default_rng(4)
    calibs = random_calibs(rng, 4)
    streams = _streams(calibs, rng, still_until=3.0)
    biases = rng.normal(size=(4, 2, 3)) * np.array([0.01, 0.1])[None, :, None]
    for s, (bg, ba) in zip(streams.values(), biases, strict=True):
        s.gyro = s.gyro + bg
        s.accel = s.accel + ba
    result = virtual_imu(
        streams, {c.name: c for c in calibs}, FusionConfig(reference="imu1", static_window="auto")
    )
    window = result.summary.static_window_s
    assert window[1] - window[0] > 2.0
    for rep, (bg, _) in zip(result.summary.imus, biases, strict=True):
        np.testing.assert_allclose(rep.gyro_bias, bg, atol=1e-12)
    still = result.samples.t_ns < 10**18 + 2_500_000_000
    np.testing.assert_allclose(np.linalg.norm(result.samples.accel[still], axis=1), 9.81, atol=1e-9)
    # relative accel biases are removed: the IMUs agree after the window
    assert np.abs(result.samples.gyro[still]).max() < 1e-12
    with pytest.raises(VimuError, match="static window"):
        virtual_imu(
            streams,
            {c.name: c for c in calibs},
            FusionConfig(reference="imu1", static_window=StaticWindow(0, 1)),
        )


def test_missing_calibration_entry_is_named():
    rng = np.random.default_rng(5)
    calibs = random_calibs(rng, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(VimuError, match="imu3"):
            virtual_imu(_streams(calibs, rng, duration=1.0), {c.name: c for c in calibs[:2]})
