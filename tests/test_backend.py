"""Back-end tests on an analytic scene: known trajectory, exact IMU, landmarks on hallway walls.

The scene is built here (not from the synthetic renderer) so the back end is tested against
exact truth: IMU rates and specific force come from analytic derivatives, observations are
exact projections plus known pixel noise.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.types import ImuSamples, NoiseDensities
from vimu.vio.backend import BackendParams, KeyframeState, VioBackend
from vimu.vio.preintegration import imu_intervals, imu_params, preintegrate

G = 9.81
# Forward-looking camera: cam z = body x, cam x = −body y, cam y = −body z.
R_BODY_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
P_BODY_CAM = np.array([0.05, 0.0, 0.02])
K = np.array([[200.0, 0.0, 160.0], [0.0, 200.0, 120.0], [0.0, 0.0, 1.0]])
WIDTH, HEIGHT = 320, 240
MEMS = NoiseDensities(gyro_white=4.5e-4, gyro_walk=1.8e-5, accel_white=9e-3, accel_walk=6.9e-4)


def _time_warp(t: np.ndarray, t_still: float, ramp: float):
    """τ(t), τ', τ'': still until t_still, smoothstep ramp to unit speed over ``ramp`` s."""
    u = np.clip((t - t_still) / ramp, 0.0, 1.0)
    tau = np.where(t < t_still + ramp, ramp * (u**3 - u**4 / 2), ramp / 2 + (t - t_still - ramp))
    d1 = 3 * u**2 - 2 * u**3
    d2 = np.where((u > 0) & (u < 1), (6 * u - 6 * u**2) / ramp, 0.0)
    return tau, d1, d2


def trajectory(t: np.ndarray, speed: float = 0.8, t_still: float = 2.0):
    """World-frame body motion (hallway weave) with analytic derivatives.

    Returns R_world_body (n,3,3), p (n,3) m, v (n,3) m/s, a (n,3) m/s², omega_body (n,3) rad/s.
    """
    tau, d1, d2 = _time_warp(t, t_still, 1.0)
    A, w = 0.3, 0.25  # lateral weave amplitude m, rad per m of path
    s = speed * tau
    ds, dds = speed * d1, speed * d2
    p = np.stack([s, A * np.sin(w * s), 1.0 + 0.05 * np.sin(0.5 * s)], axis=1)
    dp_ds = np.stack([np.ones_like(s), A * w * np.cos(w * s), 0.025 * np.cos(0.5 * s)], axis=1)
    d2p_ds2 = np.stack([np.zeros_like(s), -A * w * w * np.sin(w * s), -0.0125 * np.sin(0.5 * s)], axis=1)
    v = dp_ds * ds[:, None]
    a = d2p_ds2 * (ds**2)[:, None] + dp_ds * dds[:, None]
    # Heading follows the path; small roll/pitch oscillations excite the IMU.
    g = A * w * np.cos(w * s)
    yaw = np.arctan(g)
    dyaw = (-A * w * w * np.sin(w * s)) / (1 + g**2) * ds
    pitch = 0.03 * np.sin(0.7 * s)
    dpitch = 0.021 * np.cos(0.7 * s) * ds
    roll = 0.03 * np.sin(0.9 * s + 1.0)
    droll = 0.027 * np.cos(0.9 * s + 1.0) * ds
    R = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1)).as_matrix()
    omega = np.stack(
        [
            droll - dyaw * np.sin(pitch),
            dpitch * np.cos(roll) + dyaw * np.cos(pitch) * np.sin(roll),
            -dpitch * np.sin(roll) + dyaw * np.cos(pitch) * np.cos(roll),
        ],
        axis=1,
    )
    return R, p, v, a, omega


@dataclass
class Scene:
    imu_true: ImuSamples
    imu: ImuSamples
    frames_t_ns: np.ndarray
    observations: list[tuple[np.ndarray, np.ndarray]]  # per frame: track_ids (k,), uv (k, 2)
    R_world_body: np.ndarray
    p_world_body: np.ndarray
    v_world: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray


def make_scene(
    duration: float = 12.0,
    imu_rate: float = 200.0,
    cam_rate: float = 10.0,
    noise: NoiseDensities = MEMS,
    pixel_sigma: float = 0.5,
    seed: int = 0,
    blackout: tuple[float, float] | None = None,
) -> Scene:
    rng = np.random.default_rng(seed)
    t_imu = np.arange(0, duration + 1e-9, 1 / imu_rate)
    R, p, v, a, omega = trajectory(t_imu)
    f_body = np.einsum("nji,nj->ni", R, a + np.array([0.0, 0.0, G]))
    gyro_bias = np.array([0.004, -0.003, 0.002])
    accel_bias = np.array([0.05, -0.04, 0.03])
    n = t_imu.size
    t_ns = np.round(t_imu * 1e9).astype(np.int64) + 1_000_000_000
    true = ImuSamples(t_ns, omega, f_body, frame="body", name="truth")
    gyro = omega + gyro_bias + rng.normal(0, noise.gyro_white * np.sqrt(imu_rate), (n, 3))
    accel = f_body + accel_bias + rng.normal(0, noise.accel_white * np.sqrt(imu_rate), (n, 3))
    noisy = ImuSamples(t_ns, gyro, accel, frame="body", name="imu")

    # Hallway walls at y = ±1.5 m, floor z = 0, ceiling z = 2.5 m.
    m = int(12 * (0.8 * duration + 10))
    xs = rng.uniform(-2, 0.8 * duration + 8, m)
    side = rng.integers(0, 4, m)
    u = rng.uniform(-1, 1, m)
    lm = np.empty((m, 3))
    lm[:, 0] = xs
    lm[:, 1] = np.where(side == 0, 1.5, np.where(side == 1, -1.5, 1.5 * u))
    lm[:, 2] = np.where(side < 2, 1.25 + 1.25 * u, np.where(side == 2, 0.0, 2.5))

    frames = np.arange(0, duration + 1e-9, 1 / cam_rate)
    Rf, pf, *_ = trajectory(frames)
    observations = []
    for k in range(frames.size):
        if blackout and blackout[0] <= frames[k] < blackout[1]:
            observations.append((np.zeros(0, np.int64), np.zeros((0, 2))))
            continue
        R_wc = Rf[k] @ R_BODY_CAM
        p_wc = pf[k] + Rf[k] @ P_BODY_CAM
        pc = (lm - p_wc) @ R_wc
        ok = (pc[:, 2] > 0.3) & (pc[:, 2] < 12)
        uvh = pc @ K.T
        uv = uvh[:, :2] / np.where(ok, uvh[:, 2], 1.0)[:, None]
        ok &= (uv[:, 0] >= 0) & (uv[:, 0] < WIDTH) & (uv[:, 1] >= 0) & (uv[:, 1] < HEIGHT)
        ids = np.flatnonzero(ok)
        observations.append((ids, uv[ids] + rng.normal(0, pixel_sigma, (ids.size, 2))))
    f_ns = np.round(frames * 1e9).astype(np.int64) + 1_000_000_000
    return Scene(true, noisy, f_ns, observations, Rf, pf, trajectory(frames)[2], gyro_bias, accel_bias)


def start_backend(
    scene: Scene, params: BackendParams, imu: ImuSamples | None = None, noise=MEMS, K_written=K
) -> VioBackend:
    """A back end started at the true pose, gyro bias from the still first 1.5 s.
    ``K_written``: (3, 3) px, the intrinsics handed to the back end (the scene uses ``K``)."""
    imu = imu or scene.imu
    be = VioBackend(imu, noise, K_written, R_BODY_CAM, P_BODY_CAM, params)
    still = imu.t_ns < scene.frames_t_ns[0] + 1_500_000_000
    state0 = KeyframeState(
        int(scene.frames_t_ns[0]),
        scene.R_world_body[0],
        scene.p_world_body[0],
        np.zeros(3),
        np.zeros(3),
        imu.gyro[still].mean(axis=0),
    )
    be.initialize(int(scene.frames_t_ns[0]), state0, stationary=True)
    return be


def run_backend(scene: Scene, params: BackendParams, imu: ImuSamples | None = None, noise=MEMS, K_written=K):
    """:func:`start_backend`, then every frame a keyframe."""
    be = start_backend(scene, params, imu, noise, K_written)
    for t, (ids, uv) in zip(scene.frames_t_ns[1:], scene.observations[1:], strict=True):
        be.add_keyframe(int(t), ids, uv)
    return be


def ate_rmse(scene: Scene, be: VioBackend) -> tuple[float, float]:
    """SE(3)-aligned position RMSE (m) and path length (m) over the keyframes."""
    est = np.array([s.p_world_src for s in be.states])
    gt = scene.p_world_body
    mu_e, mu_g = est.mean(0), gt.mean(0)
    U, _, Vt = np.linalg.svd((gt - mu_g).T @ (est - mu_e))
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    err = gt - ((est - mu_e) @ R.T + mu_g)
    return float(np.sqrt((err**2).sum(1).mean())), float(np.linalg.norm(np.diff(gt, axis=0), axis=1).sum())


def test_imu_intervals_cover_span_exactly():
    t = np.array([0, 10, 20, 30, 40], dtype=np.int64)
    s = ImuSamples(t, np.arange(15.0).reshape(5, 3), np.arange(15.0).reshape(5, 3))
    gyro, _, dt = imu_intervals(s, 5, 32)
    assert dt.sum() == pytest.approx(27e-9)
    np.testing.assert_allclose(dt, [5e-9, 10e-9, 10e-9, 2e-9])
    # Each piece holds the signal at its midpoint, on the line between the samples around it.
    np.testing.assert_allclose(gyro[:, 0], [2.25, 4.5, 7.5, 9.3])


def test_a_steady_angular_acceleration_integrates_without_a_half_sample_lag():
    """A 105 Hz gyro turning ever faster about z: the midpoint hold integrates the rate exactly;
    holding the latest sample would come out late by half a period, ω̇·T·Δt/2 = 0.012 rad here."""
    rate_hz, alpha, omega0, T = 105.0, 5.0, 0.3, 0.5  # Hz, rad/s², rad/s, s
    t = np.round(np.arange(int(T * rate_hz) + 3) * 1e9 / rate_hz).astype(np.int64)
    omega = omega0 + alpha * t * 1e-9
    gyro = np.column_stack([np.zeros_like(omega), np.zeros_like(omega), omega])
    s = ImuSamples(t, gyro, np.tile([0.0, 0.0, 9.81], (len(t), 1)))
    t1 = int(T * 1e9)
    pim = preintegrate(imu_params(), s, 0, t1, gtsam.imuBias.ConstantBias())
    angle = pim.deltaRij().ypr()[0]
    truth = omega0 * T + 0.5 * alpha * T**2
    assert angle == pytest.approx(truth, abs=1e-9)
    # The latest sample held over [0, T] instead: the premise, that the lag matters here.
    on = t[:-1] < t1
    held = np.sum(omega[:-1][on] * (np.minimum(t[1:][on], t1) - t[:-1][on]) * 1e-9)
    assert truth - held == pytest.approx(alpha * T / rate_hz / 2, rel=0.1)


def test_noise_free_imu_only_prediction_is_exact():
    """Exact IMU, no images: the back end's IMU chain reproduces the true trajectory."""
    scene = make_scene(duration=6.0, noise=NoiseDensities(1e-5, 1e-6, 1e-4, 1e-5))
    exact = ImuSamples(scene.imu_true.t_ns, scene.imu_true.gyro, scene.imu_true.accel, "body", "exact")
    scene.observations = [(np.zeros(0, np.int64), np.zeros((0, 2)))] * len(scene.observations)
    be = run_backend(scene, BackendParams(zero_velocity=False), imu=exact)
    err = np.linalg.norm(np.array([s.p_world_src for s in be.states]) - scene.p_world_body, axis=1)
    assert err.max() < 0.003  # 4 s of motion at 200 Hz: 2.0 mm (3.9 mm holding the latest sample)
    assert be.stats["imu_only_keyframes"] == len(scene.frames_t_ns) - 1


@pytest.mark.slow
def test_vio_tracks_noisy_mems_trajectory():
    scene = make_scene(duration=12.0, seed=1)
    be = run_backend(scene, BackendParams())
    rmse, length = ate_rmse(scene, be)
    assert length > 7.0
    assert rmse < 0.005 * length, (rmse, length, be.stats)
    assert be.stats["landmarks"] > 100
    assert be.stats["smoother_resets"] == 0
    # Gyro bias is observable with vision: estimate close to the truth.
    np.testing.assert_allclose(be.states[-1].gyro_bias, scene.gyro_bias, atol=1e-3)


def test_zero_velocity_detected_only_while_still():
    scene = make_scene(duration=5.0, seed=2)
    be = run_backend(scene, BackendParams())
    # Still for the first 2 s at 10 Hz: keyframes 1..19 qualify, the moving ones must not.
    assert 10 <= be.stats["zero_velocity_keyframes"] <= 20
    assert np.linalg.norm(be.states[10].v_world) < 0.02


@pytest.mark.slow
def test_camera_blackout_recovers():
    clean = make_scene(duration=12.0, seed=3)
    dark = make_scene(duration=12.0, seed=3, blackout=(6.0, 8.0))
    # The IMU bridging the outage, with the calibration known: the graph's calibration variable
    # (on by default) lets the drifted poses after it pull at K on this seed (0.034 m against
    # 0.024 m; seeds 4-6 the same or better, docs/vio.md).
    params = BackendParams(calibrate_camera=False)
    be_clean = run_backend(clean, params)
    be_dark = run_backend(dark, params)
    rmse_clean, length = ate_rmse(clean, be_clean)
    rmse_dark, _ = ate_rmse(dark, be_dark)
    assert be_dark.stats["imu_only_keyframes"] >= 20
    assert rmse_dark <= max(2.0 * rmse_clean, 0.002 * length), (rmse_dark, rmse_clean)


@pytest.mark.slow
def test_wrong_intrinsics_refined_in_the_graph():
    """fx +1 %, fy −0.7 %, cx +3 px, cy −2 px handed to the back end: the calibration variable
    K(0) moves every one of them towards the truth, and the track stays within 0.5 % of the path."""
    scene = make_scene(duration=12.0, seed=1)
    written = K.copy()
    written[0, 0] *= 1.01
    written[1, 1] *= 0.993
    written[0, 2] += 3.0
    written[1, 2] -= 2.0
    # The clock known (no online estimate): K(0) is in the graph from the start.
    be = run_backend(
        scene, BackendParams(calibrate_camera=True, estimate_time_offset=False), K_written=written
    )
    cal = be.stats["camera_calibration"]
    est = np.array([cal["fx"], cal["fy"], cal["cx"], cal["cy"]])
    true = K[[0, 1, 0, 1], [0, 1, 2, 2]]
    before = written[[0, 1, 0, 1], [0, 1, 2, 2]]
    assert np.all(np.abs(est - true) < 0.8 * np.abs(before - true)), (est, before)
    rmse, length = ate_rmse(scene, be)
    assert rmse < 0.005 * length, (rmse, length)
    assert be.stats["smoother_resets"] == 0


def test_calibration_waits_for_the_camera_clock():
    """With the clock estimated online K(0) joins the graph only after ``free_calibration``."""
    scene = make_scene(duration=4.0, seed=1)
    be = start_backend(scene, BackendParams(calibrate_camera=True))
    frames = list(zip(scene.frames_t_ns[1:], scene.observations[1:], strict=True))
    for t, (ids, uv) in frames[:20]:
        be.add_keyframe(int(t), ids, uv)
    assert "camera_calibration" not in be.stats
    be.free_calibration()
    for t, (ids, uv) in frames[20:]:
        be.add_keyframe(int(t), ids, uv)
    assert "camera_calibration" in be.stats
    assert be.stats["smoother_resets"] == 0


def test_what_gtsam_prints_under_the_calibration_variable_is_counted_not_shown(capfd):
    """GeneralSFMFactor2 reports a landmark behind a camera on C++'s stdout (fd 1): collected
    around the update, counted in the stats, and only other output passed on."""
    report = b"CheiralityException: Landmark l3 moved behind camera c7\n"
    scene = make_scene(duration=3.0, seed=1)
    be = start_backend(scene, BackendParams(calibrate_camera=True, estimate_time_offset=False))
    assert "landmarks_behind_camera" not in be.stats
    for _ in range(2):
        with be._gtsam_output():
            os.write(1, report + b"something else\n")
    assert be.stats["landmarks_behind_camera"] == 2
    assert capfd.readouterr().out == "something else\nsomething else\n"
    # Without the calibration variable nothing is intercepted.
    plain = start_backend(scene, BackendParams(calibrate_camera=False))
    with plain._gtsam_output():
        os.write(1, report)
    assert capfd.readouterr().out == report.decode()
    assert "landmarks_behind_camera" not in plain.stats
