"""Synthetic sequences: rig motion, IMU/truth consistency, and a written sequence that reads
back identical through the ASL, Kalibr, camchain and ROS1 readers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rigid import strapdown_rk4
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.datasets.synth.sequence import Mounted, SynthConfig, build_motion, synthesize, write_synthetic
from vimu.datasets.synth.world import PLANE_AXES, hallway_geometry, realsense_color_camera
from vimu.eval.synth_plot import plot_floorplan
from vimu.fusion.motion import ground_robot, hallway_loop
from vimu.main import main


def _wall_clearance(points: np.ndarray) -> float:
    """Smallest distance (m) from any point (n, 3) to any vertical rectangle of the hallway."""
    rects, _ = hallway_geometry(np.random.default_rng([0, 7919]))
    best = np.inf
    for r in rects:
        if r.axis == 2:
            continue
        a, b = PLANE_AXES[r.axis]
        da = np.maximum.reduce([r.lo[0] - points[:, a], np.zeros(len(points)), points[:, a] - r.hi[0]])
        db = np.maximum.reduce([r.lo[1] - points[:, b], np.zeros(len(points)), points[:, b] - r.hi[1]])
        best = min(best, float(np.sqrt((points[:, r.axis] - r.coord) ** 2 + da**2 + db**2).min()))
    return best


def test_mounted_motion_has_exact_derivatives():
    base = ground_robot(hallway_loop(6.0, 4.0, spacing=0.7), speed=0.8, still_start_s=0.5)
    R_m = Rotation.from_rotvec([0.3, -0.5, 0.9]).as_matrix()
    m = Mounted(base, R_m, np.array([0.1, -0.2, 0.3]))
    t = np.linspace(1.0, 15.0, 57)
    h = 1e-4
    s, sp, sm = m.state_s(t), m.state_s(t + h), m.state_s(t - h)
    np.testing.assert_allclose(s.v_world, (sp.p_world_body - sm.p_world_body) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(s.a_world, (sp.v_world - sm.v_world) / (2 * h), atol=1e-5)
    dR = np.einsum("nji,njk->nik", s.R_world_body, (sp.R_world_body - sm.R_world_body) / (2 * h))
    omega = np.stack([dR[:, 2, 1], dR[:, 0, 2], dR[:, 1, 0]], axis=1)  # Rᵀ Ṙ = [ω]×
    np.testing.assert_allclose(s.omega_body, omega, atol=1e-6)
    np.testing.assert_allclose(s.alpha_body, (sp.omega_body - sm.omega_body) / (2 * h), atol=1e-5)
    # the mount's offset really moves the body: it swings around the base while turning
    assert np.abs(s.p_world_body - base.state_s(t).p_world_body).max() > 0.05


def test_hallway_drive_covers_40m_in_60s_after_a_standstill_and_keeps_clear_of_walls():
    m = build_motion("hallway", 60.0)
    s = m.state_s(np.linspace(0.0, 60.0, 12001))
    length = np.linalg.norm(np.diff(s.p_world_body, axis=0), axis=1).sum()
    assert length >= 40.0
    still = np.linalg.norm(s.v_world, axis=1)[:400]  # first 2 s
    assert still.max() == 0.0
    v = s.v_world[np.linalg.norm(s.v_world, axis=1) > 0.1]
    heading_turn = np.ptp(np.unwrap(np.arctan2(v[:, 1], v[:, 0])))
    assert heading_turn > 1.5 * np.pi  # a loop with its four corners, not a straight line
    assert np.ptp(s.p_world_body[:, 2]) < 1e-12  # planar, at the robot height
    assert _wall_clearance(s.p_world_body) > 0.4


def test_handheld_walk_is_6dof_and_keeps_clear_of_walls():
    s = build_motion("handheld", 60.0).state_s(np.linspace(0.0, 60.0, 6001))
    assert np.ptp(s.p_world_body[:, 2]) > 0.05
    assert np.abs(s.omega_body).max(axis=0).min() > 0.2  # every axis rotates
    assert _wall_clearance(s.p_world_body) > 0.4


def test_exact_imu0_agrees_with_the_ground_truth_and_the_camera_looks_ahead():
    syn = synthesize(SynthConfig(duration_s=10.0, camera_rate_hz=2.0, imu_noise=False, ideal_clocks=True))
    seq = syn.sequence
    gt, imu0 = seq.ground_truth, seq.imus["imu0"]
    np.testing.assert_array_equal(gt.t_ns, imu0.t_ns)  # both at 200 Hz on the body clock
    # gyro = body rate: the rotation between consecutive truth poses, mid-interval average
    R = gt.rotations
    dt = np.diff(gt.t_ns) * 1e-9
    rates = (R[:-1].inv() * R[1:]).as_rotvec() / dt[:, None]
    np.testing.assert_allclose(rates, 0.5 * (imu0.gyro[1:] + imu0.gyro[:-1]), atol=2e-5)
    # at rest the RealSense IMU (y down) reads +9.81 m/s² up, i.e. −9.81 along its y
    np.testing.assert_allclose(imu0.accel[:100], np.tile([0.0, -9.81, 0.0], (100, 1)), atol=1e-9)
    # the camera's optical axis follows the direction of travel while cruising
    s = syn.motion.state(seq.cameras["cam0"].t_ns)
    cam = realsense_color_camera()
    z_world = (s.R_world_body @ cam.R_body_cam)[:, :, 2]
    moving = np.linalg.norm(s.v_world, axis=1) > 0.5
    heading = s.v_world[moving] / np.linalg.norm(s.v_world[moving], axis=1, keepdims=True)
    assert moving.sum() >= 5
    assert np.einsum("ni,ni->n", z_world[moving], heading).min() > 0.9


@pytest.mark.slow
def test_short_sequence_writes_and_reads_back_identical(tmp_path):
    from vimu.datasets.camchain import read_camchain
    from vimu.datasets.euroc import read_euroc
    from vimu.datasets.kalibr import read_imu_chain
    from vimu.datasets.rosbag import read_bag

    config = SynthConfig(duration_s=3.0, camera_rate_hz=4.0, seed=5)
    out = tmp_path / "seq"
    summary = write_synthetic(config, out, bag=True, ros2=True, progress=False, floorplan=plot_floorplan)
    ref = synthesize(config).sequence  # deterministic: the same config re-renders the same pixels
    cam = ref.cameras["cam0"]
    assert summary["frames"] == len(cam) == 13
    assert summary["features_per_frame"]["min"] >= 150
    assert json.loads((out / "synth.json").read_text())["config"]["seed"] == 5
    assert (out / "floorplan.png").stat().st_size > 1000

    for seq in (read_euroc(out), read_bag(out / "sequence.bag"), read_bag(out / "sequence_ros2")):
        got = seq.cameras["cam0"]
        np.testing.assert_array_equal(got.t_ns, cam.t_ns)
        for i in (0, 6, 12):
            np.testing.assert_array_equal(got.image(i), cam.image(i))
        assert sorted(seq.imus) == ["imu0", "imu1", "imu2", "imu3", "imu4", "imu5"]
        for name, imu in ref.imus.items():
            np.testing.assert_array_equal(seq.imus[name].t_ns, imu.t_ns)
            np.testing.assert_array_equal(seq.imus[name].gyro, imu.gyro)
            np.testing.assert_array_equal(seq.imus[name].accel, imu.accel)
        np.testing.assert_array_equal(seq.ground_truth.t_ns, ref.ground_truth.t_ns)
        np.testing.assert_allclose(seq.ground_truth.p_world_body, ref.ground_truth.p_world_body, atol=1e-9)
        m = got.model
        assert (m.fx, m.fy, m.cx, m.cy, m.distortion) == (cam.model.fx, cam.model.fy, cam.model.cx,
                                                         cam.model.cy, cam.model.distortion)  # fmt: skip

    chain = read_imu_chain(out / "kalibr_imu_chain.yaml")
    for name, calib in ref.calibrations.items():
        np.testing.assert_allclose(chain[name].p_body_imu, calib.p_body_imu, atol=1e-12)
        np.testing.assert_allclose(chain[name].gyro_M, calib.gyro_M, atol=1e-12)
        assert chain[name].noise == calib.noise
    camchain = read_camchain(out / "camchain.yaml")["cam0"].model
    np.testing.assert_allclose(camchain.R_body_cam, cam.model.R_body_cam, atol=1e-12)
    np.testing.assert_allclose(camchain.p_body_cam, cam.model.p_body_cam, atol=1e-12)


def test_bad_requests_are_one_line_errors(tmp_path, capsys):
    with pytest.raises(VimuError, match="duration"):
        SynthConfig(duration_s=1.0)
    with pytest.raises(VimuError, match="preset"):
        SynthConfig(preset="drone")
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("x")
    assert main(["synth", "--duration", "3", "--out", str(full)]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and len(err.strip().splitlines()) == 1
    assert main(["synth", "--duration", "1", "--out", str(tmp_path / "new")]) == 2
    assert "duration" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.shared_data
def test_semi_synthetic_renders_along_the_real_drive(magpie_dir):
    from vimu.datasets.synth.semi import semi_synthetic

    segments = semi_synthetic(magpie_dir / "talbot_ugv_1", camera_rate_hz=1.0)
    assert len(segments) == 2  # Tango's 17 s hole splits the drive
    syn = segments[0]
    s = syn.settings
    assert abs(s["alignment"]["offset_gt_imu_s"]) < 0.02  # the Talbot clocks agree within ~10 ms
    assert s["alignment"]["residual_rms_deg"] < 3.0
    assert s["gravity_check_deg"] < 3.0  # the aligned body frame puts the real gravity up
    seq = syn.sequence
    assert sorted(seq.imus) == ["imu1", "imu2", "imu3", "imu4", "imu5"]  # the real streams, untouched
    gt = seq.ground_truth
    assert (gt.world, gt.body) == ("area", "body")
    cam = seq.cameras["cam0"]
    assert gt.t_ns[0] <= cam.t_ns[0] and cam.t_ns[-1] <= gt.t_ns[-1]
    assert len(cam) >= 21  # the 21.8 s before the hole, at 1 Hz
    syn.frames.count_features = True
    for i in (0, len(cam) // 2, len(cam) - 1):
        cam.image(i)
        assert syn.frames.features[i] >= 150


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["hallway", "handheld"])
def test_integrating_exact_imu0_reproduces_the_written_truth_within_1mm_over_60s(preset):
    # End to end through the mount: the body's IMU, integrated, lands on the body's truth.
    syn = synthesize(SynthConfig(preset=preset, duration_s=60.0, imu_noise=False, camera_rate_hz=1.0))
    imu0, gt = syn.sequence.imus["imu0"], syn.sequence.ground_truth
    np.testing.assert_array_equal(imu0.t_ns, gt.t_ns)
    v0 = syn.motion.state(gt.t_ns[:1]).v_world[0]
    t_s = (imu0.t_ns - imu0.t_ns[0]) * 1e-9
    R0 = Rotation.from_quat(gt.q_world_body_xyzw[0]).as_matrix()
    p = strapdown_rk4(imu0.gyro, imu0.accel, t_s, R0, v0, gt.p_world_body[0])
    err = np.linalg.norm(p - gt.p_world_body[::2][: len(p)], axis=1)
    assert np.linalg.norm(np.diff(gt.p_world_body, axis=0), axis=1).sum() > 40.0
    assert err.max() < 1e-3, err.max()  # measured: 1.5e-8 m hallway, 1.2e-6 m handheld


def test_simulated_along_names_the_imu_kinds_it_knows():
    from vimu.datasets.synth.semi import simulated_along

    with pytest.raises(VimuError, match="field 'imus'.*'exact' or 'mems'"):
        simulated_along(None, "tactical")
