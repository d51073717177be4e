"""The ``realsense`` preset: degradations measured in the pixels against a clean render, the
written calibration off the true one by the recorded amounts, imu0 as a factory BMI055, and
ground-truth segments for semi-synthetic sequences."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.datasets.synth.realsense import (
    AE_TARGET,
    EXPOSURE_MAX_S,
    Degrader,
    Photometric,
    auto_exposure,
    vignette,
)
from vimu.datasets.synth.render import Renderer
from vimu.datasets.synth.semi import gt_segments
from vimu.datasets.synth.sequence import SynthConfig, synthesize, write_synthetic
from vimu.datasets.synth.world import Rect, hallway_world, world_from_tiles
from vimu.fusion.presets import get_preset

W, H = 320, 240


def _wall_scene():
    """A textured wall 3 m in front of a 320×240 camera (looking along world +y)."""
    rng = np.random.default_rng(3)
    rect = Rect(1, 3.0, (-4.0, -3.0), (4.0, 3.0), "wall")
    h, w = int(np.ceil(6.0 * 128)), int(np.ceil(8.0 * 128))
    coarse = rng.uniform(40, 220, size=(h // 16 + 1, w // 16 + 1)).astype(np.float32)
    tile = cv2.resize(coarse, (w + 16, h + 16), interpolation=cv2.INTER_CUBIC)[:h, :w]
    for _ in range(200):  # sharp squares: edges that blur visibly
        x, y, s = int(rng.integers(0, w - 40)), int(rng.integers(0, h - 40)), int(rng.integers(6, 30))
        cv2.rectangle(tile, (x, y), (x + s, y + s), float(rng.uniform(0, 255)), -1)
    world = world_from_tiles([rect], [np.clip(tile, 0, 255).astype(np.uint8)], np.zeros((0, 3)))
    cam = CameraModel(280.0, 280.0, W / 2 - 0.5, H / 2 - 0.5, W, H, "radtan", (-0.03, 0.008, 0.0, 0.0))
    R_world_cam = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # z → +y, y → −z
    return Renderer(world, cam, noise_sigma=0.0), R_world_cam, np.zeros(3)


def _photometric(**kw) -> Photometric:
    base = dict(
        exposure_s=np.array([0.02]),
        gain=np.array([1.0]),
        brightness=np.array([1.0]),
        blur_fraction=0.0,
        vignetting=0.0,
        read_noise_dn=0.0,
        shot_noise=0.0,
        jpeg_quality=80,
    )
    return Photometric(**(base | kw))


def test_noise_gain_and_vignetting_in_the_pixels_match_the_model():
    renderer, R, p = _wall_scene()
    clean, _ = renderer.radiance(R, p)
    ph = _photometric(
        brightness=np.array([0.8]), gain=np.array([2.0]), vignetting=0.35, read_noise_dn=1.2, shot_noise=0.08
    )
    img = Degrader(renderer, ph, np.zeros((1, 3)), np.zeros((1, 3)), seed=1).image(R, p, 0).astype(float)
    expected = clean * vignette(renderer.camera, 0.35) * 0.8
    ok = (expected > 5) & (expected < 240)
    predicted_var = 0.08 * 2.0 * expected + (1.2 * 2.0) ** 2 + 1.0 / 12.0  # + quantization
    z = (img - expected)[ok] / np.sqrt(predicted_var[ok])
    assert abs(z.mean()) < 0.02  # unbiased: brightness and vignetting exactly as modelled
    assert z.std() == pytest.approx(1.0, abs=0.04)  # read + shot noise at that gain
    # vignetting: the corners lose 35 % × ρ² against the centre (ρ ≈ 0.95 in the corner crops)
    ratio = img / np.maximum(clean * 0.8, 1.0)
    assert np.median(ratio[100:140, 140:180]) == pytest.approx(1.0, abs=0.03)
    assert np.median(ratio[:12, :16]) == pytest.approx(1 - 0.35 * 0.93, abs=0.04)


def test_motion_blur_is_a_box_along_the_motion_field_of_the_right_length():
    renderer, R, p = _wall_scene()
    clean, _ = renderer.radiance(R, p)
    omega = np.array([[0.0, 1.2, 0.0]])  # turning about the camera's y: image motion along x
    ph = _photometric(exposure_s=np.array([0.03]), blur_fraction=1.0)
    blurred = Degrader(renderer, ph, omega, np.zeros((1, 3)), seed=1).image(R, p, 0).astype(float)
    length = 280.0 * 1.2 * 0.03  # fx·ω·t ≈ 10 px at the centre
    crop = (slice(90, 150), slice(120, 200))

    def err(ref):
        return float(np.sqrt(np.mean((blurred[crop] - ref[crop]) ** 2)))

    box = {n: cv2.blur(clean, (n, 1)) for n in (1, 5, int(round(length)), 20)}
    assert err(box[int(round(length))]) < 0.5 * min(err(box[1]), err(box[5]), err(box[20]))
    # along y (orthogonal to the motion) nothing is smeared
    dy_clean = np.abs(np.diff(clean[crop], axis=0)).mean()
    dy_blur = np.abs(np.diff(blurred[crop], axis=0)).mean()
    dx_clean = np.abs(np.diff(clean[crop], axis=1)).mean()
    dx_blur = np.abs(np.diff(blurred[crop], axis=1)).mean()
    assert dx_blur / dx_clean < 0.75 * dy_blur / dy_clean, (dx_blur / dx_clean, dy_blur / dy_clean)


def test_jpeg_quality_follows_the_difficulty():
    renderer, R, p = _wall_scene()
    deg = Degrader(renderer, _photometric(read_noise_dn=1.0), np.zeros((1, 3)), np.zeros((1, 3)), seed=1)
    raw = deg.image(R, p, 0)

    def psnr(quality: int) -> float:
        d = Degrader(renderer, _photometric(jpeg_quality=quality), np.zeros((1, 3)), np.zeros((1, 3)), 1)
        back = cv2.imdecode(np.frombuffer(d.jpeg(raw), np.uint8), cv2.IMREAD_GRAYSCALE).astype(float)
        return float(10 * np.log10(255.0**2 / np.mean((back - raw) ** 2)))

    assert 30.0 < psnr(80) < 45.0 < psnr(100)


def test_auto_exposure_lags_a_brightness_step_and_turns_to_gain_when_the_exposure_caps():
    scene = np.r_[np.full(30, 150.0), np.full(30, 40.0)]  # walking from a bright into a dim stretch
    ph = auto_exposure(scene, 1.0, np.random.default_rng(0))
    level = ph.brightness * scene
    assert np.median(level[:30]) == pytest.approx(AE_TARGET, rel=0.05)
    assert np.abs(level[:30] / AE_TARGET - 1).max() < 0.25  # hunting, not drifting
    assert level[30] < 0.5 * AE_TARGET  # the frame after the step is still exposed for the bright one
    assert np.median(level[40:]) == pytest.approx(AE_TARGET, rel=0.05)  # settled within ten frames
    assert ph.exposure_s.max() == pytest.approx(EXPOSURE_MAX_S) and ph.gain[40:].min() > 1.3
    np.testing.assert_allclose(ph.gain * 16, np.round(ph.gain * 16), atol=1e-9)  # 1/16 steps
    ideal = auto_exposure(scene, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(ideal.brightness, 1.0)
    assert ideal.blur_fraction == 0 and ideal.read_noise_dn == 0 and ideal.jpeg_quality == 100


@pytest.fixture(scope="module")
def world():
    return hallway_world(0)


@pytest.fixture(scope="module")
def realsense(world):
    return synthesize(SynthConfig(preset="realsense", duration_s=20.0, seed=2), world=world)


@pytest.mark.slow
def test_written_calibration_is_off_the_true_one_by_the_recorded_amounts(realsense):
    truth = realsense.settings["realism"]
    cam = truth["camera"]
    true, written, e = cam["true"], cam["written"], cam["errors"]
    assert (true["width"], true["height"]) == (1280, 720)
    for axis in ("x", "y"):
        rel = written[f"f{axis}"] / true[f"f{axis}"] - 1
        assert rel == pytest.approx(e[f"f{axis}_rel"], abs=1e-12) and 0.005 <= abs(rel) <= 0.010
        assert 1.0 <= abs(written[f"c{axis}"] - true[f"c{axis}"]) <= 3.0
    dR = Rotation.from_matrix(np.array(true["R_body_cam"]).T @ np.array(written["R_body_cam"]))
    assert np.degrees(dR.magnitude()) == pytest.approx(e["rotation_deg"], abs=1e-9)
    assert 0.3 <= e["rotation_deg"] <= 0.5
    assert 0.005 <= abs(e["time_offset_true_s"]) <= 0.015 and e["time_offset_written_s"] == 0.0
    # half of k1 and none of the rest is modelled: a few px at the edges, ~1 px on average
    np.testing.assert_allclose(written["distortion"][:1], 0.5 * np.array(true["distortion"][:1]))
    assert written["distortion"][1:] == [0.0, 0.0, 0.0]
    assert (
        0.5 < e["ray_error"]["distortion_only"]["median_px"] < e["ray_error"]["distortion_only"]["max_px"] < 8
    )
    # what the sequence hands to the VIO is the written model; the frames were rendered with
    # the true one at stamp + true offset
    seq = realsense.sequence
    model = seq.cameras["cam0"].model
    assert (model.fx, model.cy, model.distortion) == (
        written["fx"],
        written["cy"],
        tuple(written["distortion"]),
    )
    assert seq.cameras["cam0"].time_offset_s == 0.0
    t_true = seq.cameras["cam0"].t_ns + int(round(e["time_offset_true_s"] * 1e9))
    s = realsense.motion.state(t_true[::50])
    R_true = s.R_world_body @ np.array(true["R_body_cam"])
    np.testing.assert_allclose(realsense.frames.R_world_cam[::50], R_true, atol=1e-6)


@pytest.mark.slow
def test_imu0_is_a_factory_bmi055_with_jitter_and_near_duplicate_stamps(realsense):
    seq = realsense.sequence
    imu, calib = seq.imus["imu0"], seq.calibrations["imu0"]
    info = realsense.settings["realism"]["imu0"]
    bmi = get_preset("bmi055")
    assert calib.noise == bmi.densities()  # the written densities are the part's
    np.testing.assert_array_equal(calib.gyro_M, np.eye(3))  # ... and its intrinsics ideal,
    M = np.array(info["true"]["accel_M"])  # while the true ones are off by ~1 %
    assert 0.002 < np.abs(M - np.eye(3)).max() < 0.05
    step = np.diff(imu.t_ns)
    assert int((step < 5_000).sum()) == info["near_duplicates"] >= 1  # ~1 % repeated 1–3 µs later
    assert step.min() >= 1_000
    keep = np.concatenate([[True], step >= 5_000])
    t = imu.t_ns[keep]
    grid = t[0] + np.round((t - t[0]) / 5e6) * 5e6
    assert np.std(t - grid) * 1e-9 == pytest.approx(3e-4, rel=0.1)
    # the still start (2 s): white noise at the BMI055 densities, the mean at M·g + turn-on bias
    still = keep & (imu.t_ns < imu.t_ns[0] + int(1.9e9))
    f_body = realsense.motion.state(imu.t_ns[still][:1]).specific_force_body()[0]  # the rig held tilted
    for values, density, bias, ideal in (
        (imu.gyro[still], 1.7e-4, info["true"]["turn_on_bias_gyro_rad_s"], np.zeros(3)),
        (imu.accel[still], 2.0e-3, info["true"]["turn_on_bias_accel_m_s2"], M @ f_body),
    ):
        np.testing.assert_allclose(values.std(axis=0), density * np.sqrt(200.0), rtol=0.12)
        sigma_mean = density * np.sqrt(200.0) / np.sqrt(len(values))
        np.testing.assert_allclose(values.mean(axis=0), ideal + np.array(bias), atol=5 * sigma_mean + 2e-4)
    assert np.linalg.norm(info["true"]["turn_on_bias_gyro_rad_s"]) > 1e-3


def test_difficulty_zero_is_ideal_and_the_knob_scales_the_errors(world):
    ideal = synthesize(SynthConfig(preset="realsense", duration_s=5.0, seed=2, difficulty=0.0), world=world)
    e = ideal.settings["realism"]["camera"]["errors"]
    assert e["fx_rel"] == e["rotation_deg"] == e["time_offset_true_s"] == 0.0
    assert ideal.settings["realism"]["imu0"]["near_duplicates"] == 0
    cam = ideal.sequence.cameras["cam0"].model
    assert cam.distortion == tuple(ideal.settings["realism"]["camera"]["true"]["distortion"])
    half = synthesize(SynthConfig(preset="realsense", duration_s=5.0, seed=2, difficulty=0.5), world=world)
    h = half.settings["realism"]["camera"]["errors"]
    assert 0.0025 <= abs(h["fx_rel"]) <= 0.005 and 0.15 <= h["rotation_deg"] <= 0.25
    with pytest.raises(VimuError, match="difficulty"):
        SynthConfig(preset="realsense", difficulty=3.0)


@pytest.mark.slow
def test_written_sequence_holds_jpegs_and_the_written_calibration(tmp_path, world):
    from vimu.datasets.camchain import read_camchain
    from vimu.datasets.euroc import read_euroc

    config = SynthConfig(preset="realsense", duration_s=3.0, camera_rate_hz=2.0, seed=0)  # the fixture world
    out = tmp_path / "rs"
    write_synthetic(config, out, progress=False)
    truth = json.loads((out / "truth.json").read_text())
    assert truth["difficulty"] == 1.0
    files = sorted((out / "mav0" / "cam0" / "data").iterdir())
    assert files and all(f.suffix == ".jpg" for f in files)
    seq = read_euroc(out)
    cam = seq.cameras["cam0"]
    assert (cam.model.fx, cam.model.cx) == (
        truth["camera"]["written"]["fx"],
        truth["camera"]["written"]["cx"],
    )
    camchain = read_camchain(out / "camchain.yaml")["cam0"]
    assert camchain.model.fx == truth["camera"]["written"]["fx"] and camchain.offset_cam_imu_s == 0.0
    ref = synthesize(config, world=world)
    np.testing.assert_array_equal(cam.image(2), ref.sequence.cameras["cam0"].image(2))  # the JPEG, decoded


def test_gt_segments_split_at_long_holes_only():
    t = np.concatenate(
        [
            np.arange(0.0, 12.0, 0.01),  # 12 s
            np.arange(12.3, 25.0, 0.01),  # after a 0.3 s hole: bridged
            np.arange(42.0, 47.0, 0.01),  # after a 17 s hole: 5 s, too short
            np.arange(48.0, 70.0, 0.01),  # after a 1 s hole: 22 s
        ]
    )
    t_ns = np.round(t * 1e9).astype(np.int64)
    parts = gt_segments(t_ns, max_gap_s=0.5, min_length_s=10.0, span=(int(0.5e9), int(69e9)))
    seg = [((a * 1e-9), (b - a) * 1e-9) for a, b in parts.segments]
    np.testing.assert_allclose(seg, [(0.5, 24.49), (48.0, 21.0)], atol=1e-6)
    np.testing.assert_allclose([h for _, h in parts.holes], [17.01, 1.01], atol=1e-6)
    np.testing.assert_allclose([a * 1e-9 for a, _ in parts.short], [42.0])


@pytest.mark.slow
@pytest.mark.shared_data
def test_semi_synthetic_talbot_1_renders_two_segments_around_the_tango_hole(magpie_dir, tmp_path):
    from vimu.main import main

    out = tmp_path / "semi"
    assert (
        main(
            [
                "synth",
                "--imu-from",
                str(magpie_dir / "talbot_ugv_1"),
                "--camera-rate",
                "0.5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    doc = json.loads((out / "segments.json").read_text())
    assert [h["length_s"] for h in doc["holes"]] == [pytest.approx(17.35, abs=0.01)]
    assert doc["folders"] == ["seg0", "seg1"]
    (s0, s1) = doc["segments"]
    assert s0["length_s"] == pytest.approx(21.8, abs=0.3) and s1["start_s"] == pytest.approx(39.5, abs=0.1)
    assert s1["length_s"] >= 10.0
    from vimu.datasets.euroc import read_euroc
    from vimu.datasets.magpie import read_magpie

    real = read_magpie(magpie_dir / "talbot_ugv_1")
    seg1 = read_euroc(out / "seg1")
    gt = seg1.ground_truth
    assert np.diff(gt.t_ns).max() < 0.5e9  # no hole inside a segment
    cam = seg1.cameras["cam0"].t_ns
    assert gt.t_ns[0] <= cam[0] and cam[-1] <= gt.t_ns[-1]
    for name in ("imu1", "imu3"):  # real samples of the span, untouched
        got, raw = seg1.imus[name], real.imus[name]
        i0 = int(np.searchsorted(raw.t_ns, got.t_ns[0]))
        np.testing.assert_array_equal(raw.t_ns[i0 : i0 + len(got)], got.t_ns)
        np.testing.assert_array_equal(raw.gyro[i0 : i0 + len(got)], got.gyro)
