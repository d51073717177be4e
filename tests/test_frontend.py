"""Visual front end: real EuRoC frames, a rendered textured plane, undistortion and RANSAC."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import yaml

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.vio.camera import Undistorter
from vimu.vio.frontend import FrontEnd, FrontEndParams, verify_two_view

EUROC_DIST = (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05)
FRAME_NS = 50_000_000  # 20 Hz


def euroc_camera(cam_dir: Path) -> SimpleNamespace:
    # sensor.yaml starts with the OpenCV directive "%YAML:1.0", which PyYAML rejects.
    text = (cam_dir / "sensor.yaml").read_text().split("\n", 1)[1]
    cfg = yaml.safe_load(text)
    fx, fy, cx, cy = cfg["intrinsics"]
    w, h = cfg["resolution"]
    return SimpleNamespace(
        fx=fx, fy=fy, cx=cx, cy=cy, width=w, height=h, distortion=cfg["distortion_coefficients"]
    )


@pytest.fixture(scope="module")
def euroc_frames(euroc_dir: Path):
    cam_dir = euroc_dir / "mav0" / "cam0"
    rows = [
        line.split(",")
        for line in (cam_dir / "data.csv").read_text().splitlines()
        if not line.startswith("#")
    ]
    frames = [
        (int(t), cv2.imread(str(cam_dir / "data" / name.strip()), cv2.IMREAD_GRAYSCALE)) for t, name in rows
    ]
    return euroc_camera(cam_dir), frames


@pytest.fixture(scope="module")
def euroc_run(euroc_frames):
    camera, frames = euroc_frames
    fe = FrontEnd(camera)
    return camera, frames, fe, [fe.process(t, img) for t, img in frames]


def texture(shape: tuple[int, int], seed: int = 0) -> np.ndarray:
    """Blurred random texture: corners at several scales, smooth enough for sub-pixel KLT."""
    rng = np.random.default_rng(seed)
    img = np.zeros(shape)
    for sigma, weight in ((1.5, 1.0), (4.0, 2.0)):
        img += weight * cv2.GaussianBlur(rng.uniform(0, 1, shape), (0, 0), sigma)
    img = (img - img.min()) / np.ptp(img)
    return (img * 255).astype(np.uint8)


def pinhole(width: int = 640, height: int = 480) -> CameraModel:
    return CameraModel(
        fx=500.0, fy=500.0, cx=319.5, cy=239.5, width=width, height=height, distortion_model="none"
    )


def apply_h(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    return cv2.perspectiveTransform(uv.reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)


# --- real EuRoC frames -------------------------------------------------------------------------


@pytest.mark.shared_data
def test_euroc_tracks_at_least_100_features_every_frame(euroc_run):
    _, frames, _, obs = euroc_run
    assert len(obs) == len(frames) == 95
    assert obs[0].n_detected >= 150 and obs[0].is_keyframe
    inliers = np.array([o.n_inliers for o in obs[1:]])
    assert inliers.min() >= 100, f"frames with < 100 verified tracks: {np.flatnonzero(inliers < 100) + 1}"
    for o in obs:
        k = len(o)
        assert o.uv.shape == o.xy.shape == o.uv_raw.shape == (k, 2)
        assert o.track_ids.dtype == np.int64 and np.unique(o.track_ids).size == k
        assert k == o.n_inliers + o.n_detected
        assert {"track", "undistort", "ransac", "detect", "total"} <= set(o.timing)


@pytest.mark.shared_data
def test_euroc_track_ids_stable_and_drift_small(euroc_run):
    _, frames, _, obs = euroc_run
    first, last = obs[0], obs[-1]
    common, i0, i1 = np.intersect1d(first.track_ids, last.track_ids, return_indices=True)
    # A static scene: most first-frame tracks live through all 95 frames.
    assert common.size >= 0.8 * len(first), f"{common.size}/{len(first)} tracks survived"
    assert np.all(last.ages[i1] == len(frames))
    # The platform moves ~2 mm and ~0.2°: the chained tracks move ~2 px, coherently.
    moved = np.linalg.norm(last.uv[i1] - first.uv[i0], axis=1)
    assert np.median(moved) < 4.0
    # Drift of the frame-to-frame chain against one direct KLT from frame 0 to frame 94.
    p0 = first.uv_raw[i0].astype(np.float32).reshape(-1, 1, 2)
    direct, status, _ = cv2.calcOpticalFlowPyrLK(
        frames[0][1], frames[-1][1], p0, None, winSize=(21, 21), maxLevel=3
    )
    ok = status.ravel() == 1
    drift = np.linalg.norm(direct.reshape(-1, 2)[ok] - last.uv_raw[i1][ok], axis=1)
    assert np.median(drift) < 0.3, np.median(drift)
    # Nothing moves, so no keyframe is triggered by parallax: one every kf_max_interval_s (0.5 s).
    kf = np.flatnonzero([o.is_keyframe for o in obs])
    assert np.all(np.diff(kf) == 10), kf
    assert max(o.parallax_px for o in obs) < 3.0


@pytest.mark.shared_data
def test_euroc_through_the_dataset_reader(euroc_dir, euroc_frames):
    from vimu.datasets.euroc import read_euroc

    seq = read_euroc(euroc_dir)
    cam = seq.require_camera_model("cam0")
    stream = seq.cameras["cam0"]
    fe = FrontEnd(cam)
    obs = [fe.process(int(stream.t_ns[i]), stream.image(i)) for i in range(3)]
    assert obs[-1].n_inliers >= 100
    assert fe.K_undistorted.fx == pytest.approx(458.654) and fe.K_undistorted.cy == pytest.approx(248.375)
    # Same camera, same pixels as the direct read: the same tracks.
    ns, frames = euroc_frames
    direct = FrontEnd(ns)
    ref = [direct.process(t, img) for t, img in frames[:3]]
    np.testing.assert_allclose(obs[-1].uv, ref[-1].uv, atol=1e-9)


@pytest.mark.shared_data
@pytest.mark.parametrize("gain", [0.9, 1.05])
def test_euroc_exposure_step_keeps_tracks(euroc_frames, gain):
    camera, frames = euroc_frames
    # An auto-exposure step between two real frames (with the sensor's saturation).
    darker = np.clip(frames[1][1] * gain, 0, 255).astype(np.uint8)

    def tracked(photometric: str) -> int:
        fe = FrontEnd(camera, FrontEndParams(photometric=photometric))
        fe.process(frames[0][0], frames[0][1])
        return fe.process(frames[1][0], darker).n_inliers

    assert tracked("none") < 160  # brightness constancy broken: KLT loses tracks
    assert tracked("affine") >= 195
    assert tracked("clahe") > tracked("none")


# --- undistortion ------------------------------------------------------------------------------


def test_undistorted_points_round_trip_through_project_points():
    cam = CameraModel(458.654, 457.296, 367.215, 248.375, 752, 480, "radtan", EUROC_DIST)
    und = Undistorter(cam)
    u, v = np.meshgrid(np.linspace(0, 751, 40), np.linspace(0, 479, 30))
    uv_raw = np.c_[u.ravel(), v.ravel()]
    xy = und.normalized(uv_raw)
    back, _ = cv2.projectPoints(
        np.c_[xy, np.ones(len(xy))], np.zeros(3), np.zeros(3), cam.K, np.array(EUROC_DIST)
    )
    assert np.abs(back.reshape(-1, 2) - uv_raw).max() < 1e-6
    # The corners really are distorted (the test would pass trivially otherwise) ...
    assert np.abs(und.to_pixels(xy) - uv_raw).max() > 20.0
    # ... and OpenCV's default 5 iterations would be visibly wrong there.
    loose = cv2.undistortPoints(uv_raw.reshape(-1, 1, 2), cam.K, np.array(EUROC_DIST)).reshape(-1, 2)
    assert np.abs(loose - xy).max() * cam.fx > 0.05
    # Forward direction: known bearings → distorted pixels → recovered bearings.
    rng = np.random.default_rng(3)
    xy_true = rng.uniform([-0.7, -0.5], [0.7, 0.5], (500, 2))
    assert np.abs(und.normalized(und.distort(xy_true)) - xy_true).max() < 1e-9
    # uv lives in the pinhole K_undistorted: uv = K [xy, 1].
    K = und.K_undistorted.K
    uv = und.to_pixels(xy_true)
    hom = (K @ np.c_[xy_true, np.ones(len(xy_true))].T).T
    np.testing.assert_allclose(uv, hom[:, :2] / hom[:, 2:], atol=1e-9)


@pytest.mark.parametrize("coeffs", [(-0.01, 0.02, -0.005, 0.001), (0.0, 0.0, 0.0, 0.0)])
def test_equidistant_round_trip(coeffs):
    cam = CameraModel(380.0, 380.0, 320.0, 240.0, 640, 480, "equidistant", coeffs)
    und = Undistorter(cam)
    xy_true = np.random.default_rng(4).uniform(-0.8, 0.8, (300, 2))
    assert np.abs(und.normalized(und.distort(xy_true)) - xy_true).max() < 1e-7
    # Equidistant maps the angle, not its tangent: a ray at 45° lands at r = π/4 · f.
    uv = und.distort(np.array([[1.0, 0.0]]))
    theta_d = np.pi / 4 * (1 + sum(k * (np.pi / 4) ** (2 * i + 2) for i, k in enumerate(coeffs)))
    assert uv[0, 0] - 320.0 == pytest.approx(380.0 * theta_d, rel=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"fx": -1.0}, "intrinsics"),
        ({"distortion": (0.1, 0.2, 0.3)}, "distortion"),
        ({"distortion": (np.nan, 0, 0, 0)}, "distortion"),
        ({"distortion_model": "fov"}, "distortion_model"),
    ],
)
def test_bad_camera_is_a_clear_error(kwargs, field):
    cam = dict(fx=400.0, fy=400.0, cx=320.0, cy=240.0, width=640, height=480, distortion=(0.0,) * 4)
    cam.update(kwargs)
    with pytest.raises(VimuError) as err:
        Undistorter(SimpleNamespace(**cam))
    assert err.value.field == field


# --- RANSAC ------------------------------------------------------------------------------------


def two_view(rng, n: int, R: np.ndarray, t: np.ndarray, noise_px: float):
    """Points at 2–8 m seen by two pinholes (K of ``pinhole()``); returns uv0, uv1, F_true."""
    K = pinhole().K
    X = np.c_[rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(2, 8, n)]
    Y = X @ R.T + t
    uv0 = (X[:, :2] / X[:, 2:]) * 500.0 + [319.5, 239.5] + rng.normal(0, noise_px, (n, 2))
    uv1 = (Y[:, :2] / Y[:, 2:]) * 500.0 + [319.5, 239.5] + rng.normal(0, noise_px, (n, 2))
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Kinv = np.linalg.inv(K)
    return uv0, uv1, Kinv.T @ tx @ R @ Kinv


def epipolar_distance(F: np.ndarray, uv0: np.ndarray, uv1: np.ndarray) -> np.ndarray:
    lines = (F @ np.c_[uv0, np.ones(len(uv0))].T).T
    return np.abs(np.sum(lines * np.c_[uv1, np.ones(len(uv1))], axis=1)) / np.linalg.norm(
        lines[:, :2], axis=1
    )


def test_ransac_rejects_injected_outliers_general_motion():
    rng = np.random.default_rng(7)
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    uv0, uv1, F = two_view(rng, 250, R, np.array([0.12, 0.02, 0.05]), noise_px=0.2)
    bad = rng.choice(250, 40, replace=False)
    uv1[bad] += rng.uniform(5, 30, (40, 2)) * rng.choice([-1, 1], (40, 2))
    check = verify_two_view(uv0, uv1, FrontEndParams())
    assert check.model == "F"  # real parallax: the homography must not win
    truth = np.ones(250, bool)
    truth[bad] = False
    # Only an outlier off its true epipolar line can be detected by any two-view test.
    detectable = ~truth & (epipolar_distance(F, uv0, uv1) > 3.0)
    assert detectable.sum() >= 30
    assert not check.inliers[detectable].any()
    assert check.inliers[truth].mean() > 0.9


def test_ransac_rejects_outliers_without_motion():
    # Static camera: F is degenerate (every epipole fits); the homography test must take over.
    rng = np.random.default_rng(8)
    uv0 = rng.uniform([0, 0], [640, 480], (200, 2))
    uv1 = uv0 + rng.normal(0, 0.1, (200, 2))
    bad = rng.choice(200, 20, replace=False)
    uv1[bad] += rng.uniform(4, 20, (20, 2)) * rng.choice([-1, 1], (20, 2))
    check = verify_two_view(uv0, uv1, FrontEndParams())
    assert check.model == "H"
    assert not check.inliers[bad].any()
    assert np.delete(check.inliers, bad).mean() > 0.98


def test_ransac_passes_too_few_points_through():
    uv = np.random.default_rng(0).uniform(0, 100, (10, 2))
    check = verify_two_view(uv, uv + 50.0 * np.eye(10, 2), FrontEndParams())
    assert check.model == "none" and check.inliers.all()


# --- rendered textured plane -------------------------------------------------------------------


def render(tex: np.ndarray, H_img_tex: np.ndarray, size=(640, 480)) -> np.ndarray:
    return cv2.warpPerspective(tex, H_img_tex, size, flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def test_tracks_follow_a_known_homography():
    tex = texture((900, 1100))
    T0 = np.array([[1.0, 0, -200], [0, 1, -200], [0, 0, 1]])  # view of the texture in frame 0
    fe = FrontEnd(pinhole(), FrontEndParams(kf_max_interval_s=10.0))
    first = fe.process(0, render(tex, T0))
    H_total = np.eye(3)
    step = cv2.getRotationMatrix2D((320, 240), 0.6, 1.005)
    H_step = np.vstack([step, [1e-6, -2e-6, 1]]) @ np.array([[1.0, 0, 2.5], [0, 1, -1.5], [0, 0, 1]])
    for k in range(1, 6):
        H_total = H_step @ H_total  # frame 0 → frame k
        obs = fe.process(k * FRAME_NS, render(tex, H_total @ T0))
        assert obs.n_tracked >= 0.9 * len(first) - 5 * k
    common, i0, i1 = np.intersect1d(first.track_ids, obs.track_ids, return_indices=True)
    assert common.size >= 0.8 * len(first)
    err = np.linalg.norm(apply_h(H_total, first.uv[i0]) - obs.uv[i1], axis=1)
    moved = np.linalg.norm(obs.uv[i1] - first.uv[i0], axis=1)
    assert np.median(moved) > 8.0  # a real displacement was tracked
    assert np.median(err) < 0.15 and np.percentile(err, 95) < 0.5, (np.median(err), np.percentile(err, 95))


def test_forward_backward_check_drops_bad_tracks():
    tex = texture((480, 640), seed=1)
    img0 = tex
    img1 = np.roll(tex, (2, 3), axis=(0, 1))  # true motion: +3 px in u, +2 px in v
    patch = (slice(150, 300), slice(250, 430))
    img1[patch] = texture((480, 640), seed=2)[patch]  # an occluder with different texture
    no_ransac = {"ransac_min_points": 10**6}  # isolate the forward–backward check

    def survivors(fb_threshold_px: float):
        fe = FrontEnd(pinhole(), FrontEndParams(fb_threshold_px=fb_threshold_px, **no_ransac))
        first = fe.process(0, img0)
        obs = fe.process(FRAME_NS, img1)
        _, i0, i1 = np.intersect1d(first.track_ids, obs.track_ids, return_indices=True)
        err = np.linalg.norm(obs.uv_raw[i1] - (first.uv_raw[i0] + [3.0, 2.0]), axis=1)
        u0, v0 = first.uv_raw[:, 0], first.uv_raw[:, 1]
        in_patch = (u0 > 260) & (u0 < 420) & (v0 > 160) & (v0 < 290)
        return err, in_patch.sum(), obs

    err_fb, n_patch, obs = survivors(0.5)
    err_off, _, _ = survivors(1e9)
    assert n_patch >= 10
    assert (err_off > 1.0).sum() >= 3, "without the check, occluded tracks survive at wrong places"
    assert (err_fb > 1.0).sum() == 0 and np.median(err_fb) < 0.05
    assert obs.lost_ids.size >= 0.8 * n_patch


# --- detection, keyframes, bookkeeping ---------------------------------------------------------


def test_detection_is_bucketed_and_spaced():
    img = texture((480, 640), seed=5).astype(float)
    img[:, :320] = 128 + 0.15 * (img[:, :320] - 128)  # the left half has weak corners only
    img = img.astype(np.uint8)
    strongest = cv2.goodFeaturesToTrack(img, 150, 0.001, 20, blockSize=5).reshape(-1, 2)
    assert (strongest[:, 0] < 320).sum() < 10  # without bucketing the left half stays empty
    params = FrontEndParams(max_features=150, grid_cols=6, grid_rows=4, max_per_cell=10, min_distance_px=20.0)
    obs = FrontEnd(pinhole(), params).process(0, img)
    assert len(obs) == 150
    col = (obs.uv_raw[:, 0] // (640 / 6)).astype(int)
    row = (obs.uv_raw[:, 1] // (480 / 4)).astype(int)
    per_cell = np.bincount(row * 6 + col, minlength=24)
    assert per_cell.min() >= 5 and per_cell.max() <= 10  # round-robin over cells: ~150/24 each
    d = np.linalg.norm(obs.uv_raw[:, None] - obs.uv_raw[None], axis=2) + np.eye(len(obs)) * 1e9
    assert d.min() >= 19.0
    b = params.border_px
    assert np.all((obs.uv_raw >= b - 0.5) & (obs.uv_raw <= [640 - b, 480 - b]))
    # The per-cell cap binds: 24 cells × 3 < 150.
    capped = FrontEnd(pinhole(), FrontEndParams(max_features=150, grid_cols=6, grid_rows=4, max_per_cell=3))
    assert len(capped.process(0, img)) == 72


def test_keyframes_by_parallax_and_redetection_around_tracks():
    tex = texture((700, 1200), seed=6)
    params = FrontEndParams(kf_min_parallax_px=10.0, kf_max_interval_s=100.0, kf_min_tracked_ratio=0.1)
    fe = FrontEnd(pinhole(), params)
    obs = []
    for k in range(25):  # pan 1.5 px per frame: parallax reaches 10 px on the 7th frame after a keyframe
        obs.append(
            fe.process(
                k * FRAME_NS, render(tex, np.array([[1.0, 0, -100 - 1.5 * k], [0, 1, -100], [0, 0, 1]]))
            )
        )
    kf = np.flatnonzero([o.is_keyframe for o in obs])
    np.testing.assert_array_equal(kf, [0, 7, 14, 21])
    assert obs[7].parallax_px == pytest.approx(10.5, abs=0.1)
    # Features leave on the left; new ones are born, never on top of a live track.
    assert sum(o.n_detected for o in obs[1:]) > 0
    for o in obs:
        d = np.linalg.norm(o.uv_raw[:, None] - o.uv_raw[None], axis=2) + np.eye(len(o)) * 1e9
        assert d.min() > 0.5 * params.min_distance_px
        assert np.all(np.diff(o.track_ids) > 0)  # ids only grow, never reused


def test_camera_blackout_then_recovery():
    tex = texture((480, 640), seed=9)
    fe = FrontEnd(pinhole(), FrontEndParams(kf_max_interval_s=0.5))
    before = fe.process(0, tex)
    black = [fe.process(k * FRAME_NS, np.zeros_like(tex)) for k in range(1, 26)]  # 1.25 s dark
    assert all(len(o) == 0 and o.n_tracked == 0 and o.n_detected == 0 for o in black)
    np.testing.assert_array_equal(np.sort(black[0].lost_ids), before.track_ids)
    assert all(o.lost_ids.size == 0 for o in black[1:])
    # The outage starts a keyframe (all tracks lost); then only the time criterion fires.
    np.testing.assert_array_equal(np.flatnonzero([o.is_keyframe for o in black]) + 1, [1, 11, 21])
    after = fe.process(26 * FRAME_NS, tex)
    assert after.is_keyframe and after.n_detected == len(after) >= 150
    assert after.track_ids.min() > before.track_ids.max()
    again = fe.process(27 * FRAME_NS, tex)
    assert not again.is_keyframe and again.n_inliers == len(after)


def test_bad_frames_are_clear_errors():
    fe = FrontEnd(pinhole())
    img = texture((480, 640))
    fe.process(100, img)
    with pytest.raises(VimuError, match="not after"):
        fe.process(100, img)
    with pytest.raises(VimuError) as err:
        fe.process(200, img.astype(np.float32))
    assert err.value.field == "image"
    with pytest.raises(VimuError, match="480x640"):
        fe.process(300, img[:, :600])
    rgb = fe.process(400, np.dstack([img] * 3))  # RGB is converted, same pixels → all tracked
    assert rgb.n_inliers == rgb.n_tracked > 150


def test_params_are_validated():
    with pytest.raises(VimuError) as err:
        FrontEndParams(klt_window=20)
    assert err.value.field == "klt_window"


def test_slowly_sliding_tracks_are_caught_against_the_keyframe():
    # A static scene with one small object sliding 0.7 px per frame: each frame-to-frame step
    # is under the homography threshold, the drift since the keyframe is not.
    background = texture((480, 640), seed=10)
    obj = texture((480, 640), seed=11)
    inside = np.zeros((480, 640), np.uint8)
    inside[180:300, 260:380] = 255

    def frame(k: int) -> np.ndarray:
        M = np.array([[1.0, 0, 0.7 * k], [0, 1, 0]])
        moved = cv2.warpAffine(obj, M, (640, 480), flags=cv2.INTER_CUBIC)
        mask = cv2.warpAffine(inside, M, (640, 480), flags=cv2.INTER_NEAREST)
        return np.where(mask > 0, moved, background)

    def on_object_after(verify: bool) -> int:
        params = FrontEndParams(
            verify_against_keyframe=verify, kf_max_interval_s=10.0, detect_min_missing=10**6
        )
        fe = FrontEnd(pinhole(), params)
        first = fe.process(0, frame(0))
        on_obj = first.track_ids[inside[first.uv_raw[:, 1].astype(int), first.uv_raw[:, 0].astype(int)] > 0]
        for k in range(1, 9):
            obs = fe.process(k * FRAME_NS, frame(k))
            assert obs.geometry == "H"
        return int(np.isin(on_obj, obs.track_ids).sum()), on_obj.size

    kept_with, n_obj = on_object_after(True)
    kept_without, _ = on_object_after(False)
    assert n_obj >= 5
    assert kept_without >= 0.8 * n_obj  # frame to frame, the slide is invisible
    assert kept_with == 0


@pytest.fixture(scope="module")
def hallway():
    """The project's own ray-cast hallway through a radtan lens (camera, renderer)."""
    from vimu.datasets.synth.render import Renderer
    from vimu.datasets.synth.world import hallway_world

    cam = CameraModel(450.0, 450.0, 319.5, 239.5, 640, 480, "radtan", (-0.28, 0.07, 2e-4, 2e-5))
    return cam, Renderer(hallway_world(0), cam, noise_sigma=1.0)


@pytest.mark.slow
def test_rendered_hallway_under_rotation_follows_the_true_homography(hallway):
    # A pure camera rotation maps undistorted pixels by K R K⁻¹ whatever the depth, so this
    # checks KLT, the renderer's lens and this undistortion against each other.
    cam, renderer = hallway
    R_world_cam0 = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]]).astype(float)  # looking down +x
    p_world_cam = np.array([1.0, 0.1, 1.2])
    fe = FrontEnd(cam)
    rotations, obs = [], []
    for k in range(11):
        R = cv2.Rodrigues(np.array([0.0, 0.0, 0.004 * k]))[0] @ cv2.Rodrigues(np.array([0.002 * k, 0, 0]))[0]
        rotations.append(R @ R_world_cam0)
        obs.append(fe.process(k * FRAME_NS, renderer.render(rotations[-1], p_world_cam, k)))
    assert min(o.n_inliers for o in obs[1:]) >= 150
    common, i0, i1 = np.intersect1d(obs[0].track_ids, obs[-1].track_ids, return_indices=True)
    assert common.size >= 0.9 * len(obs[0])
    K = fe.K_undistorted.K
    H = K @ rotations[-1].T @ rotations[0] @ np.linalg.inv(K)
    err = np.linalg.norm(apply_h(H, obs[0].uv[i0]) - obs[-1].uv[i1], axis=1)
    moved = np.linalg.norm(obs[-1].uv[i1] - obs[0].uv[i0], axis=1)
    assert np.median(moved) > 15.0
    assert np.median(err) < 0.25 and np.percentile(err, 90) < 0.8, (np.median(err), np.percentile(err, 90))


def test_gyro_rotation_hint_keeps_tracks_through_fast_turns(hallway):
    cam, renderer = hallway
    R_world_cam0 = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]]).astype(float)
    turn = cv2.Rodrigues(np.array([0.0, 0.0, 0.2]))[0]  # 0.2 rad (11°, ~90 px) per frame: 4 rad/s
    R = [np.linalg.matrix_power(turn, k) @ R_world_cam0 for k in range(4)]
    images = [renderer.render(R[k], np.array([2.0, 0.0, 1.2]), k) for k in range(4)]

    def run(hint: bool) -> list:
        fe = FrontEnd(cam)
        out = [fe.process(0, images[0])]
        for k in range(1, 4):
            out.append(fe.process(k * FRAME_NS, images[k], R[k].T @ R[k - 1] if hint else None))
        return out

    plain, hinted = run(False), run(True)
    assert max(o.n_tracked for o in plain[1:]) < 80  # the pyramid alone loses most tracks
    assert min(o.n_inliers for o in hinted[1:]) >= 140  # ~14 % leave the view each frame
    # The kept tracks are right: pure rotation, so K R K⁻¹ predicts them (looser than for slow
    # turns: an 11° step reshapes the patches through this wide radtan lens).
    a, b = hinted[0], hinted[1]
    _, i0, i1 = np.intersect1d(a.track_ids, b.track_ids, return_indices=True)
    K = FrontEnd(cam).K_undistorted.K
    err = np.linalg.norm(apply_h(K @ R[1].T @ R[0] @ np.linalg.inv(K), a.uv[i0]) - b.uv[i1], axis=1)
    assert np.median(err) < 0.25 and np.percentile(err, 90) < 0.7, (np.median(err), np.percentile(err, 90))
    with pytest.raises(VimuError) as bad:
        FrontEnd(cam).process(0, images[0], 2.0 * np.eye(3))
    assert bad.value.field == "R_cur_prev"
