"""Motion models: analytic derivatives against finite differences, and the builders' promises."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.fusion.motion import (
    ConstantTwist,
    SampledMotion,
    Static,
    TimeLaw,
    ground_robot,
    hallway_loop,
    handheld,
)

H = 1e-4  # s, central-difference step: truncation ~H²·(third derivative) ≈ 1e-8


def _handheld():
    loop = hallway_loop()
    return handheld(np.column_stack([loop, 1.3 + 0.08 * np.sin(np.arange(len(loop)) * 1.1)]), speed=0.9)


MOTIONS = {
    "static": lambda: Static(Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix(), [1.0, 2.0, 3.0]),
    "twist": lambda: ConstantTwist(
        [0.2, -0.3, 0.5], [0.6, 0.1, -0.2], Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    ),
    "twist-tiny-rate": lambda: ConstantTwist([1e-11, 0.0, 2e-11], [0.5, 0.0, 0.0]),
    "ground": lambda: ground_robot(hallway_loop(), speed=0.8),
    "handheld": _handheld,
}


def _fd(motion, t):
    s, sp, sm = motion.state_s(t), motion.state_s(t + H), motion.state_s(t - H)
    v = (sp.p_world_body - sm.p_world_body) / (2 * H)
    a = (sp.v_world - sm.v_world) / (2 * H)
    # ω from the relative rotation across the step: Rᵀ(t−h) R(t+h) = Exp(2h ω) + O(h³).
    rel = np.einsum("nji,njk->nik", sm.R_world_body, sp.R_world_body)
    w = Rotation.from_matrix(rel).as_rotvec() / (2 * H)
    alpha = (sp.omega_body - sm.omega_body) / (2 * H)
    return s, v, a, w, alpha


@pytest.mark.parametrize("name", list(MOTIONS))
def test_derivatives_match_finite_differences(name):
    motion = MOTIONS[name]()
    t = np.linspace(0.3, (motion.duration_s or 45.0) + 1.0, 4001)  # ramps, cruise and the stop
    s, v, a, w, alpha = _fd(motion, t)
    np.testing.assert_allclose(v, s.v_world, atol=1e-7)
    np.testing.assert_allclose(a, s.a_world, atol=1e-6)
    np.testing.assert_allclose(w, s.omega_body, atol=1e-7)
    np.testing.assert_allclose(alpha, s.alpha_body, atol=1e-6)
    # The rotation stays a rotation.
    RtR = np.einsum("nji,njk->nik", s.R_world_body, s.R_world_body)
    np.testing.assert_allclose(RtR, np.broadcast_to(np.eye(3), RtR.shape), atol=1e-12)
    if name != "static":  # the test must see real motion, not zeros matching zeros
        assert np.abs(s.v_world).max() > 0.3


def test_constant_twist_drives_the_expected_circle():
    w, u = 0.4, 0.8  # rad/s, m/s -> radius 2 m, centred at (0, 2, 0)
    m = ConstantTwist([0.0, 0.0, w], [u, 0.0, 0.0])
    t = np.linspace(0.0, 2 * np.pi / w, 501)
    s = m.state_s(t)
    np.testing.assert_allclose(np.linalg.norm(s.p_world_body - [0.0, u / w, 0.0], axis=1), u / w, rtol=1e-12)
    np.testing.assert_allclose(s.p_world_body[-1], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(s.a_world, axis=1), u * w, rtol=1e-12)  # centripetal u²/r


def test_ground_robot_stands_still_then_drives_planar_with_heading_yaw():
    m = ground_robot(hallway_loop(), speed=0.6, still_start_s=2.0, ramp_s=2.0, still_end_s=1.0, height=0.2)
    still = m.state_s(np.linspace(0.0, 2.0, 201))
    for arr in (still.v_world, still.a_world, still.omega_body, still.alpha_body):
        assert np.all(arr == 0.0)
    np.testing.assert_array_equal(still.p_world_body, np.broadcast_to(still.p_world_body[0], (201, 3)))
    t = np.linspace(2.0, m.duration_s, 20001)
    s = m.state_s(t)
    np.testing.assert_allclose(s.p_world_body[:, 2], 0.2, atol=1e-12)
    np.testing.assert_allclose(s.R_world_body[:, 2, 2], 1.0, atol=1e-12)  # no roll or pitch
    moving = np.linalg.norm(s.v_world, axis=1) > 1e-3
    heading = s.v_world[moving, :2] / np.linalg.norm(s.v_world[moving, :2], axis=1)[:, None]
    np.testing.assert_allclose(s.R_world_body[moving, :2, 0], heading, atol=1e-9)  # body x along velocity
    cruise = (t > 4.5) & (t < m.duration_s - 3.5)
    speed = np.linalg.norm(s.v_world[cruise], axis=1)
    assert abs(np.median(speed) - 0.6) < 0.03 and speed.max() < 0.7
    # Closed loop: ends where it started, at rest.
    end = m.state_s(np.array([m.duration_s + 5.0]))
    np.testing.assert_allclose(end.p_world_body[0], still.p_world_body[0], atol=1e-9)
    assert np.all(end.v_world == 0.0)


def test_duration_is_honoured_and_the_ramps_are_smooth():
    m = ground_robot(hallway_loop(), speed=None, duration_s=60.0)
    assert m.duration_s == pytest.approx(60.0, abs=1e-9)
    law = m.law
    edges = [
        law.still_start_s,
        law.still_start_s + law.ramp_s,
        law.still_start_s + law.ramp_s + law.cruise_s,
        law.still_start_s + 2 * law.ramp_s + law.cruise_s,
    ]
    for te in edges:
        s = m.state_s(np.array([te - 1e-7, te + 1e-7]))
        np.testing.assert_allclose(s.a_world[0], s.a_world[1], atol=1e-6)  # continuous acceleration
        np.testing.assert_allclose(s.alpha_body[0], s.alpha_body[1], atol=1e-6)


def test_time_law_distance_is_the_integral_of_its_speed():
    law = TimeLaw.fit(30.0, speed=0.7, duration_s=None, still_start_s=2.0, ramp_s=2.5, still_end_s=1.0)
    t = np.linspace(0.0, law.duration_s, 200001)
    s, sd, sdd = law(t)
    np.testing.assert_allclose(s[-1], 30.0, rtol=1e-12)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (sd[1:] + sd[:-1]) * np.diff(t))])
    np.testing.assert_allclose(integral, s, atol=1e-6)
    np.testing.assert_allclose(np.gradient(sd, t)[1:-1], sdd[1:-1], atol=1e-4)


def test_int_stamps_and_float_seconds_agree():
    m = ground_robot(hallway_loop(), speed=0.8, t0_ns=1_700_000_000_000_000_000)
    t_ns = m.t0_ns + np.array([2_500_000_000, 10_123_456_789], dtype=np.int64)
    a = m.state(t_ns)
    b = m.state_s(np.array([2.5, 10.123456789]))
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    np.testing.assert_allclose(a.p_world_body, b.p_world_body, atol=1e-12)
    with pytest.raises(VimuError, match="int64 ns"):
        m.state(np.array([1.5]))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: ground_robot([[0, 0], [0, 0], [1, 0]]), "coincide"),
        (lambda: ground_robot([[0, 0, 0]]), "waypoints"),
        (lambda: ground_robot(hallway_loop(), speed=None, duration_s=4.0), "no time to move"),
        (lambda: ground_robot(hallway_loop(), speed=0.5, duration_s=30.0), "exactly one"),
        (lambda: ground_robot([[0, 0], [0.5, 0]], speed=1.0, ramp_s=2.0), "too short"),
        (lambda: handheld([[0, 0, 0], [0, 0, 1.0], [0, 0, 2.0]]), "heading is undefined"),
        (lambda: Static(np.diag([1.0, 1.0, -1.0])), "rotation"),
        (lambda: ConstantTwist([0.0, 1.0], [0.0, 0.0, 0.0]), "3 finite numbers"),
    ],
)
def test_bad_input_raises_clear_errors(call, match):
    with pytest.raises(VimuError, match=match):
        call()


def test_sampled_motion_reproduces_the_motion_it_was_sampled_from():
    """Poses of a handheld 6-DoF walk every 5 ms, splined back (no low-pass): position, velocity,
    acceleration, attitude and body rates between the samples match the analytic motion."""
    truth = _handheld()
    t_ns = np.arange(0, int(12e9), 5_000_000, dtype=np.int64)
    s = truth.state(t_ns)
    sampled = SampledMotion.from_poses(
        t_ns, Rotation.from_matrix(s.R_world_body), s.p_world_body, smooth_s=0.0
    )
    t = np.linspace(0.2e9, 11.8e9, 777).astype(np.int64) + 1_234_567  # between the samples
    a, b = truth.state(t), sampled.state(t)
    np.testing.assert_allclose(b.p_world_body, a.p_world_body, atol=1e-7)
    np.testing.assert_allclose(b.v_world, a.v_world, atol=1e-5)
    np.testing.assert_allclose(b.a_world, a.a_world, atol=2e-3)
    np.testing.assert_allclose(b.R_world_body, a.R_world_body, atol=1e-7)
    np.testing.assert_allclose(b.omega_body, a.omega_body, atol=1e-5)
    # The readings it implies are the truth's: an ideal accelerometer at the body origin.
    np.testing.assert_allclose(b.specific_force_body(), a.specific_force_body(), atol=2e-3)


def test_sampled_motion_refuses_too_few_or_unsorted_poses():
    R = Rotation.identity(8)
    p = np.zeros((8, 3))
    with pytest.raises(VimuError, match="increasing stamps"):
        SampledMotion.from_poses(np.array([0, 1, 2, 3, 5, 4, 6, 7]) * 10**7, R, p)
    with pytest.raises(VimuError, match="at least 6 poses"):
        SampledMotion.from_poses(np.arange(3) * 10**7, Rotation.identity(3), p[:3])


@pytest.mark.shared_data
def test_imu_simulated_along_a_recorded_truth_dead_reckons_back_to_it(magpie_dir):
    """Tango's truth of talbot_ugv_1 (first 20 s) as a SampledMotion; imu1's exact readings
    along it, dead-reckoned from the true state over 5 s windows, end within 5 mm of the truth.
    (Rates differenced from the raw poses at the IMU's stamps drift 6–40 cm there.)"""
    from vimu.datasets.magpie import read_magpie
    from vimu.fusion.correction import correct
    from vimu.fusion.simulate import simulate_array
    from vimu.vio.deadreckon import errors_along_motion

    real = read_magpie(magpie_dir / "talbot_ugv_1")
    gt = real.ground_truth.slice(real.ground_truth.t_ns <= real.ground_truth.t_ns[0] + 20_000_000_000)
    motion = SampledMotion.from_poses(gt.t_ns, gt.rotations, gt.p_world_body)
    calib = real.calibrations["imu1"]
    sim = simulate_array(
        motion, [calib], "mems", motion.duration_s, rate_hz=105.0, noise=False, truth_rate_hz=0
    )
    imu = correct(sim.imus["imu1"], sim.calibrations["imu1"])
    starts = motion.t0_ns + np.array([1, 6, 11]) * 1_000_000_000
    errors = errors_along_motion(imu, calib, motion, starts, 5.0)
    assert max(errors) < 0.005, errors  # measured 0.3–0.8 mm
    assert motion.duration_s == pytest.approx(20.0, abs=0.1)
