"""The ray-casting renderer: radtan consistent with OpenCV, geometry to sub-pixel, occlusion,
and enough trackable corners in the hallway world."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.datasets.synth.render import Renderer, distort, radtan_coefficients, undistort
from vimu.datasets.synth.sequence import build_motion, camera_poses
from vimu.datasets.synth.world import (
    PLANE_AXES,
    Rect,
    hallway_world,
    realsense_color_camera,
    world_from_tiles,
)

DENSITY = 128.0


def camera(distortion=(0.12, -0.25, 0.001, -0.0005), model="radtan") -> CameraModel:
    return CameraModel(615.3, 615.7, 321.4, 243.1, 640, 480, model, distortion)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """R_world_cam of a camera at ``eye`` looking at ``target`` (z forward, x right, y down)."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def project(points_world, R_world_cam, p_world_cam, cam: CameraModel) -> np.ndarray:
    """OpenCV's projection of world points (n, 3) → pixels (n, 2)."""
    R_cw = R_world_cam.T
    rvec, _ = cv2.Rodrigues(R_cw)
    tvec = -R_cw @ p_world_cam
    px, _ = cv2.projectPoints(points_world.reshape(-1, 1, 3), rvec, tvec, cam.K, np.array(cam.distortion))
    return px.reshape(-1, 2)


def dot_plane(axis: int, coord: float, lo, hi, rng):
    """A black rectangle with 3×3-texel white dots at random texels; returns (rect, tile, dots
    (n, 3) world positions of the dot centres)."""
    rect = Rect(axis, coord, tuple(lo), tuple(hi), "wall")
    su, sv = rect.size
    w, h = int(np.ceil(su * DENSITY)), int(np.ceil(sv * DENSITY))
    tile = np.zeros((h, w), np.uint8)
    cols = rng.integers(20, w - 23, size=25)
    rows = rng.integers(20, h - 23, size=25)
    a, b = PLANE_AXES[axis]
    dots = np.zeros((25, 3))
    for k, (c, r) in enumerate(zip(cols, rows, strict=True)):
        tile[r : r + 3, c : c + 3] = 255
        dots[k, axis] = coord
        dots[k, a] = lo[0] + (c + 1.5) / DENSITY  # texel c spans [c, c+1) / density
        dots[k, b] = lo[1] + (r + 1.5) / DENSITY
    return rect, tile, dots


def blob_centroids(img: np.ndarray, guesses: np.ndarray, half: int = 6) -> np.ndarray:
    """Intensity-weighted centroids of the bright blobs near each guess (n, 2) px."""
    out = np.full_like(guesses, np.nan)
    f = img.astype(float)
    for k, (u, v) in enumerate(guesses):
        c, r = int(round(u)), int(round(v))
        if not (half <= c < img.shape[1] - half and half <= r < img.shape[0] - half):
            continue
        win = f[r - half : r + half + 1, c - half : c + half + 1]
        yy, xx = np.mgrid[r - half : r + half + 1, c - half : c + half + 1]
        out[k] = (win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()
    return out


def test_distort_matches_opencv_projection():
    rng = np.random.default_rng(1)
    coeffs = np.array([0.12, -0.25, 0.001, -0.0005, 0.03])
    pts = np.column_stack([rng.uniform(-0.6, 0.6, (200, 2)), np.ones(200)])
    K = np.eye(3)
    px, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, coeffs)
    xd, yd = distort(pts[:, 0], pts[:, 1], coeffs)
    np.testing.assert_allclose(np.column_stack([xd, yd]), px.reshape(-1, 2), atol=1e-12)
    x, y, residual = undistort(xd, yd, coeffs)
    assert residual < 1e-12
    np.testing.assert_allclose(np.column_stack([x, y]), pts[:, :2], atol=1e-10)


def test_pixel_rays_reproject_onto_their_pixels_with_opencv():
    cam = camera()
    world = hallway_world(0)
    r = Renderer(world, cam, noise_sigma=0)
    rays = r.rays.reshape(3, cam.height, cam.width).astype(float)
    sel = (slice(None, None, 37), slice(None, None, 41))
    pts = np.stack([rays[0][sel], rays[1][sel], rays[2][sel]], -1).reshape(-1, 3)
    dist = np.array(cam.distortion)
    px, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, dist)
    rows, cols = np.mgrid[0 : cam.height, 0 : cam.width]
    want = np.column_stack([cols[sel].ravel(), rows[sel].ravel()])
    # float32 rays: 1e-7 relative on ~1 normalized unit, a few 1e-4 px at the corners
    assert np.abs(px.reshape(-1, 2) - want).max() < 2e-3


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rendered_dots_land_where_opencv_projects_them(axis):
    rng = np.random.default_rng(axis)
    a, b = PLANE_AXES[axis]
    rect, tile, dots = dot_plane(axis, 3.0, (-2.4, -1.8), (2.4, 1.8), rng)
    world = world_from_tiles([rect], [tile], np.zeros((0, 3)), DENSITY)
    cam = camera()
    eye = np.zeros(3)
    eye[a], eye[b] = 0.2, -0.1
    target = eye.copy()
    target[axis] = 3.0
    target[a] += 0.3
    up = np.eye(3)[b] if axis == 2 else np.array([0.0, 0.0, 1.0])
    R = look_at(eye, target, up) @ Rotation.from_rotvec([0.0, 0.0, 0.2]).as_matrix()  # rolled
    img = Renderer(world, cam, noise_sigma=0, falloff=0).render(R, eye)
    guess = project(dots, R, eye, cam)
    found = blob_centroids(img, guess)
    ok = np.isfinite(found[:, 0])
    assert ok.sum() >= 10  # most dots are in view, including near the distorted corners
    err = np.linalg.norm(found[ok] - guess[ok], axis=1)
    assert err.max() < 0.1, err  # measured: ≤ 0.035 px


def test_depth_is_exact_and_nearer_surfaces_hide_farther_ones():
    cam = camera()
    far = Rect(0, 5.0, (-10.0, -10.0), (10.0, 10.0), "wall")
    near = Rect(0, 2.0, (-0.5, -0.5), (0.5, 0.5), "box")
    tiles = [np.full((2560, 2560), 60, np.uint8), np.full((128, 128), 200, np.uint8)]
    world = world_from_tiles([far, near], tiles, np.zeros((0, 3)), DENSITY)
    r = Renderer(world, cam, noise_sigma=0, falloff=0)
    R = look_at(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    depth, *_ = r.cast(R, np.zeros(3))
    d = (R @ r.rays.astype(float)).reshape(3, cam.height, cam.width)  # world ray directions
    # Where each ray meets the near square's plane, computed independently of the renderer.
    at_near = d[1:] * (2.0 / d[0])
    edge = np.abs(at_near).max(axis=0)
    near_px, far_px = edge < 0.5 - 1e-4, edge > 0.5 + 1e-4
    hit_x = d[0] * depth  # camera at the origin: the hit's world x
    np.testing.assert_allclose(hit_x[near_px], 2.0, rtol=1e-5)
    np.testing.assert_allclose(hit_x[far_px], 5.0, rtol=1e-5)
    # the near square covers ±0.5 m at 2 m: about 2·0.25·615 px wide
    assert 290 < near_px[cam.height // 2].sum() < 325
    img = r.render(R, np.zeros(3))
    assert abs(float(np.median(img[near_px])) - 200) <= 2
    assert abs(float(np.median(img[far_px])) - 60) <= 2


@pytest.mark.slow
def test_same_seed_same_image_and_noise_varies_by_frame():
    world = hallway_world(3)
    cam = realsense_color_camera()
    r = Renderer(world, cam, noise_sigma=1.5, seed=3)
    R = look_at(np.array([2.0, 0.0, 0.45]), np.array([10.0, 0.0, 0.45]))
    p = np.array([2.0, 0.0, 0.45])
    a, b = r.render(R, p, frame=5), r.render(R, p, frame=5)
    assert np.array_equal(a, b)
    c = r.render(R, p, frame=6)
    diff = a.astype(int) - c
    assert 0.8 < diff.std() / np.sqrt(2) < 2.2  # pixel noise σ 1.5 grey levels (then rounding)
    other = Renderer(hallway_world(4), cam, noise_sigma=1.5, seed=3).render(R, p, frame=5)
    assert np.abs(other.astype(int) - a).mean() > 10  # another seed is another world


@pytest.mark.parametrize("preset", ["hallway", "handheld"])
def test_frames_along_the_trajectory_have_150_good_features(preset):
    world = hallway_world(0)
    cam = realsense_color_camera()
    motion = build_motion(preset, 60.0)
    t = motion.t0_ns + np.linspace(0, 60e9, 13).astype(np.int64)  # includes the turns
    R, p = camera_poses(motion, t, cam)
    r = Renderer(world, cam, seed=0)
    counts = []
    for k in range(len(t)):
        img = r.render(R[k], p[k], frame=k)
        corners = cv2.goodFeaturesToTrack(img, maxCorners=1000, qualityLevel=0.01, minDistance=7)
        counts.append(0 if corners is None else len(corners))
    assert min(counts) >= 150, counts


def test_unsupported_or_non_invertible_distortion_is_a_clear_error():
    world = world_from_tiles(
        [Rect(0, 3.0, (-1.0, -1.0), (1.0, 1.0), "wall")], [np.zeros((256, 256), np.uint8)], np.zeros((0, 3))
    )
    with pytest.raises(VimuError, match="radtan or none"):
        Renderer(world, camera((0.1, 0.0, 0.0, 0.0), "equidistant"))
    with pytest.raises(VimuError, match="cannot be inverted"):
        Renderer(world, camera((-2.0, 0.0, 0.0, 0.0)))
    with pytest.raises(VimuError, match="4 or 5 coefficients"):
        radtan_coefficients(camera((0.1, 0.0)))


def test_features_move_between_frames_as_the_ground_truth_predicts():
    # Back-project corners of frame k with the rendered depth, project them into frame k+1 with
    # the true pose, and compare with where KLT tracks them: renderer, poses and camera agree.
    world = hallway_world(0)
    cam = realsense_color_camera()
    motion = build_motion("hallway", 60.0)
    t = motion.t0_ns + np.array([20_000_000_000, 20_050_000_000, 47_000_000_000, 47_050_000_000])
    R, p = camera_poses(motion, t, cam)  # cruising at 20 s, in a turn at 47 s; 20 Hz steps
    r = Renderer(world, cam, noise_sigma=0)
    for k in (0, 2):
        a, b = r.render(R[k], p[k]), r.render(R[k + 1], p[k + 1])
        depth, *_ = r.cast(R[k], p[k])
        corners = cv2.goodFeaturesToTrack(a, maxCorners=300, qualityLevel=0.01, minDistance=7).reshape(-1, 2)
        col, row = np.round(corners).astype(int).T
        ray = r.rays.reshape(3, cam.height, cam.width)[:, row, col].T.astype(float)
        X = p[k] + (ray * depth[row, col][:, None].astype(float)) @ R[k].T
        predicted = project(X, R[k + 1], p[k + 1], cam)
        tracked, status, _ = cv2.calcOpticalFlowPyrLK(a, b, corners.astype(np.float32), None)
        err = np.linalg.norm(tracked.reshape(-1, 2) - predicted, axis=1)[status.ravel() == 1]
        assert len(err) > 150
        # measured: median 0.06-0.08 px, 80 % below 0.15 px; a 5 ms stamp error gives 0.17-0.2 px
        assert np.median(err) < 0.12 and np.quantile(err, 0.8) < 0.25, (np.median(err), np.quantile(err, 0.8))
