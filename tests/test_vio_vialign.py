"""Visual–inertial alignment of a start in motion (vio/vialign.py) on the rendered hallway.

The 20 s hallway stands still for 2 s and then accelerates to cruise speed over 2 s; windows
ending at 3.5 s start the VIO mid-motion while accelerating, where the mean specific force is
tilted away from gravity. Truth is the synthetic motion itself (the IMU source's origin).
The sequence and its virtual source are the session fixture ``hallway_20s`` (tests/conftest.py).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.eval.metrics import evaluate
from vimu.eval.trajectory import to_evo
from vimu.vio.frontend import FrontEnd
from vimu.vio.health import VisionHealthWarning
from vimu.vio.pipeline import run_vio
from vimu.vio.preintegration import noise_used
from vimu.vio.vialign import AlignmentFailed, AlignmentParams, align

START_S = 3.5  # accelerating: 1.5 s into the 2 s ramp


pytestmark = pytest.mark.acceptance


def _truth(syn, source, t_ns: np.ndarray):
    """The source origin at ``t_ns`` (n,): positions (n, 3) m in world; at the last stamp its
    velocity (3,) m/s and "up" (3,), both in src."""
    s = syn.motion.state(t_ns)
    r = source.p_body_src
    p = s.p_world_body + np.einsum("nij,j->ni", s.R_world_body, r)
    R_src_world = (s.R_world_body[-1] @ source.R_body_src).T
    v = s.v_world[-1] + s.R_world_body[-1] @ np.cross(s.omega_body[-1], r)
    return p, R_src_world @ v, R_src_world @ np.array([0.0, 0.0, 1.0])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_alignment_recovers_gravity_speed_and_scale_while_accelerating(hallway_20s):
    syn, source = hallway_20s
    seq = syn.sequence
    cam, model = seq.cameras["cam0"], seq.require_camera_model("cam0")
    t0 = cam.t_ns[0] + int(START_S * 1e9)
    window = np.flatnonzero((cam.t_ns >= t0 - 2_000_000_000) & (cam.t_ns <= t0))
    fe = FrontEnd(model)
    frames = [fe.process(int(cam.t_ns[i]), cam.image(int(i))) for i in window]
    R_src_cam, p_src_cam = source.camera_in_source(model.R_body_cam, model.p_body_cam)
    noise = noise_used(source.noise)
    al = align(frames, source.samples, noise, fe.K_undistorted.K, R_src_cam, p_src_cam)

    p_true, v_true, up_true = _truth(syn, source, al.t_window_ns)
    assert al.t_ns == int(cam.t_ns[window[-1]])
    # The mean specific force is tilted by the acceleration; the alignment is not.
    sel = (source.samples.t_ns >= cam.t_ns[window[0]]) & (source.samples.t_ns <= t0)
    assert _angle_deg(source.samples.accel[sel].mean(axis=0), up_true) > 2.0
    assert _angle_deg(al.up_src, up_true) < 2.0
    np.testing.assert_allclose(al.R_world_src @ al.up_src, [0, 0, 1], atol=1e-9)
    speed = np.linalg.norm(al.v_world)
    assert abs(speed / np.linalg.norm(v_true) - 1.0) < 0.1, (speed, v_true)
    # Compared in src (the world's yaw is a convention): the direction within a few degrees.
    assert _angle_deg(al.R_world_src.T @ al.v_world, v_true) < 5.0
    # Metric scale: the window's recovered displacement against the truth's.
    scale = np.linalg.norm(al.p_window[-1] - al.p_window[0]) / np.linalg.norm(p_true[-1] - p_true[0])
    assert abs(scale - 1.0) < 0.05, scale
    # A MEMS turn-on bias of ~1°/s per part: the alignment estimates it, σ reported.
    assert np.all(al.bias_sigma > 0) and al.speed_sigma < 0.1 * speed


def _ate(seq, result, from_ns: int) -> tuple[float, float]:
    traj = result.trajectory.slice(result.trajectory.t_ns >= from_ns)
    m = evaluate(to_evo(seq.ground_truth), to_evo(traj), label="run", alignment="se3").metrics
    return m.ape_trans_m.rmse, m.ate_rmse_pct_of_path


def test_vio_started_while_accelerating_matches_the_stationary_start(hallway_20s):
    syn, source = hallway_20s
    seq = syn.sequence
    from_ns = int(seq.cameras["cam0"].t_ns[0] + START_S * 1e9) - 1
    with pytest.warns(UserWarning, match="initialized by visual-inertial alignment"):
        moving = run_vio(seq, source, start_s=START_S, duration_s=12.0, progress=False)
    still = run_vio(seq, source, duration_s=START_S + 12.0, progress=False)
    assert moving.init["method"] == "visual-inertial" and still.init["method"] == "stationary"
    assert moving.init["time_offset_s"] is None  # the clock is exact; the window does not show it
    assert moving.timing["alignment"] > 0 and moving.stats["smoother_resets"] == 0
    ate_moving, pct_moving = _ate(seq, moving, from_ns)
    ate_still, _ = _ate(seq, still, from_ns)
    # The same stretch (from 3.5 s), SE(3)-aligned: started mid-motion it is as good as the
    # run that initialized standing still (measured 6.2 against 4.8 mm; 5.8 with the 0.1 m/s²
    # accelerometer-bias prior).
    assert ate_moving <= 1.5 * ate_still, (ate_moving, ate_still)
    assert pct_moving <= 1.0, pct_moving


def test_frozen_camera_falls_back_with_the_reason(hallway_20s):
    """The IMU accelerates but the window's images do not move: no parallax, no alignment."""
    syn, source = hallway_20s
    cam = syn.sequence.cameras["cam0"]
    i0 = int(np.searchsorted(cam.t_ns, cam.t_ns[0] + int(START_S * 1e9)))
    frozen = cam.image(i0 - 40)

    def freeze(i: int, image: np.ndarray) -> np.ndarray:
        return frozen if i <= i0 else image

    with (
        pytest.warns(UserWarning, match="alignment failed: too little parallax"),
        pytest.warns(VisionHealthWarning, match="imu_only"),
    ):
        result = run_vio(
            syn.sequence, source, start_s=START_S, duration_s=1.0, progress=False, image_filter=freeze
        )
    # A frozen image never parallaxes: the run says it is IMU-only, not VIO.
    assert result.vision.status == "imu_only"
    assert result.init["method"] == "moving-fallback"
    assert "too little parallax" in result.init["alignment"]["failed"]
    np.testing.assert_array_equal(result.init["gyro_bias"], 0.0)
    assert len(result.trajectory) > 2


def test_align_refuses_a_window_without_motion(hallway_20s):
    syn, source = hallway_20s
    seq = syn.sequence
    cam, model = seq.cameras["cam0"], seq.require_camera_model("cam0")
    still = np.flatnonzero(
        (cam.t_ns >= cam.t_ns[0] + 200_000_000) & (cam.t_ns <= cam.t_ns[0] + 1_900_000_000)
    )
    fe = FrontEnd(model)
    frames = [fe.process(int(cam.t_ns[i]), cam.image(int(i))) for i in still]
    R_src_cam, p_src_cam = source.camera_in_source(model.R_body_cam, model.p_body_cam)
    with pytest.raises(AlignmentFailed, match="too little parallax"):
        align(frames, source.samples, source.noise, fe.K_undistorted.K, R_src_cam, p_src_cam)


@pytest.mark.shared_data
def test_a_real_imu_at_constant_speed_cannot_set_the_scale(magpie_dir):
    """The second segment of talbot_ugv_1 starts rolling at ~0.33 m/s: over its 1 s window the
    real LSM6DSOX imu1 (0.16 m/s² of turn-on bias, vibration ~20× its Kalibr density) once
    "aligned" to 0.084 ± 0.017 m/s, passed by an absolute σ floor, and the run's scale stayed
    25–35 % short (6.05 % of the path; the fallback: 2.33 %). The scale is known to 20 % at
    best there, so the alignment must refuse it."""
    from vimu.datasets.synth.semi import semi_synthetic
    from vimu.vio.config import resolve
    from vimu.vio.imu_source import SingleImu

    seq = semi_synthetic(magpie_dir / "talbot_ugv_1")[1].sequence
    source = SingleImu.from_sequence(seq, "imu1", "calibration")
    config = resolve({"dataset": {"path": "synthetic"}, "imu_source": {"single": "imu1"}})
    with (
        pytest.warns(UserWarning, match="alignment failed: metric scale not observable"),
        pytest.warns(VisionHealthWarning),  # 0.5 s of VIO is too short for a landmark: IMU-only
    ):
        result = run_vio(seq, source, progress=False, **{**config.vio_kwargs(), "duration_s": 0.5})
    assert result.init["method"] == "moving-fallback"
    t0 = result.trajectory.t_ns[0]
    gt = seq.ground_truth.interpolate(np.array([t0 - 200_000_000, t0 + 200_000_000]))
    assert np.linalg.norm(np.diff(gt.p_world_body, axis=0)) / 0.4 > 0.25  # it does move: m/s
    # The fallback keeps the gyro bias the camera's rotations measured before the scale failed
    # (it used to start from 0): against the truth's, the mean gyro minus the mean rate of
    # Tango's attitude over the 5 s from the window's start, within 2.5 mrad/s per axis
    # (measured 0.2–1.8; the bias itself is 6–10 mrad/s).
    s = source.samples
    t = s.t_ns[(s.t_ns >= t0 - 1_000_000_000) & (s.t_ns <= t0 + 4_000_000_000)]
    R = seq.ground_truth.interpolate(t[[0, -1]]).rotations * Rotation.from_matrix(source.R_body_src)
    truth = s.gyro[np.isin(s.t_ns, t)].mean(axis=0) - (R[0].inv() * R[1]).as_rotvec() / (
        (t[-1] - t[0]) * 1e-9
    )
    np.testing.assert_allclose(result.init["gyro_bias"], truth, atol=2.5e-3)


@pytest.fixture(scope="module")
def control_rolling(magpie_dir):
    """talbot_ugv_1's second segment (it starts rolling at ~0.33 m/s) with the IMU column
    simulated along its truth: LSM6DSOX noise and turn-on biases, frames along the same motion."""
    from vimu.datasets.synth.semi import semi_synthetic, simulated_along
    from vimu.vio.imu_source import SingleImu

    seq = simulated_along(semi_synthetic(magpie_dir / "talbot_ugv_1")[1], "mems")
    return seq, SingleImu.from_sequence(seq, "imu1", "calibration")


@pytest.mark.shared_data
def test_simulated_mems_biases_at_constant_speed_set_no_wrong_scale(control_rolling):
    """The same window with the IMU column simulated along the truth (LSM6DSOX noise and turn-on
    biases: imu1's accel bias 0.20 m/s² vertical): the alignment once gave 2.60 ± 0.08 m/s
    against the truth's 0.33 and the run diverged (555 % of the path). A zero-mean 0.1 m/s²
    bias prior and 10 m priors on the landmarks at the closed form held the closed form's
    scale: refined from 0.127×, 0.3× and 1× it, the speed stayed at 0.33, 0.78 and 2.60 m/s.
    Now the scale is either refused or right."""
    seq, source = control_rolling
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the fallback's notice, 0.5 s of VIO is IMU-only
        result = run_vio(seq, source, progress=False, duration_s=0.5)
    t0 = result.trajectory.t_ns[0]
    gt = seq.ground_truth.interpolate(np.array([t0 - 100_000_000, t0 + 100_000_000]))
    truth = np.linalg.norm(np.diff(gt.p_world_body, axis=0)) / 0.2
    assert 0.25 < truth < 0.4  # m/s: it does roll
    aligned = result.init["alignment"]
    if result.init["method"] == "visual-inertial":
        assert abs(aligned["speed_m_s"] / truth - 1.0) < 0.1, (aligned, truth)
    else:
        assert "metric scale not observable" in aligned["failed"], aligned
        assert result.init["method"] == "moving-fallback"


@pytest.mark.shared_data
def test_the_moving_fallback_starts_without_a_smoother_reset(control_rolling):
    """The fallback's first keyframes (velocity known to 1 m/s, IMU factors of µrad σ) made
    iSAM2's Cholesky fail as indeterminate at the second keyframe: a smoother reset in every
    run of this segment. It starts on QR now, and moves to Cholesky before the first
    marginalization (QR's updates cost ~12× there)."""
    seq, source = control_rolling
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = run_vio(seq, source, progress=False, duration_s=6.0)
    assert result.init["method"] == "moving-fallback"
    assert result.vision.smoother_resets == 0
    assert result.vision.visual_fraction >= 0.8, result.vision  # landmarks from the 4th keyframe
    assert 2.0 < result.stats["qr_start_s"] <= 3.0  # the lag, 3 s


@pytest.fixture(scope="module")
def handheld_wrong_clock():
    """12 s of the `realsense` preset, seed 0: hand-held, its camera clock written 13.9 ms off
    the IMU's (one of the preset's calibration errors); 10 s in, the camera turns nearly on
    the spot (0.06 m/s)."""
    from conftest import render_frames_once

    from vimu.datasets.synth.sequence import SynthConfig, synthesize
    from vimu.vio.imu_source import VirtualImu

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the virtual IMU's unobservable-axis notice
        syn = synthesize(SynthConfig(preset="realsense", duration_s=12.0, seed=0))
        render_frames_once(syn.sequence)
        source = VirtualImu.from_sequence(syn.sequence, [f"imu{k}" for k in range(1, 6)], "calibration")
    return syn, source


def test_a_moving_start_estimates_the_camera_clock_before_aligning(handheld_wrong_clock):
    """Aligned on the written clock the refinement tilted gravity ~19° from the truth (the
    closed form was within 1°) and the run diverged; the window's own rotations give the clock."""
    syn, source = handheld_wrong_clock
    seq = syn.sequence
    true_td = syn.settings["realism"]["camera"]["errors"]["time_offset_true_s"]
    runs = {}
    for name, params in (
        ("window", AlignmentParams()),
        ("written", AlignmentParams(clock_min_rotation_rad=None)),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the alignment's notice; 0.1 s of VIO is short
            runs[name] = run_vio(
                seq, source, start_s=10.0, duration_s=0.1, progress=False, alignment_params=params
            )
    window, written = runs["window"], runs["written"]
    assert window.init["method"] == written.init["method"] == "visual-inertial"
    td = window.init["time_offset_s"]
    assert abs(td - true_td) < 1.5e-3, (td, true_td)
    assert written.init["time_offset_s"] is None
    # The first keyframe is on the IMU clock, as the pipeline puts every later one.
    assert window.trajectory.t_ns[0] - round(td * 1e9) in seq.cameras["cam0"].t_ns
    t0 = np.array([written.trajectory.t_ns[0]])
    up_true = (syn.motion.state(t0).R_world_body[-1] @ source.R_body_src).T @ np.array([0.0, 0.0, 1.0])
    assert _angle_deg(np.asarray(window.init["up_src"]), up_true) < 3.0
    assert _angle_deg(np.asarray(written.init["up_src"]), up_true) > 10.0  # what the written clock did
