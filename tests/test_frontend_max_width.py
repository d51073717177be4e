"""Front end on wide frames: tracking on a downscaled copy (``max_width``), outputs in full-resolution px."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.vio.frontend import FrontEnd, FrontEndParams

FRAME_NS = 50_000_000


def texture(shape: tuple[int, int], seed: int = 0) -> np.ndarray:
    """Blurred random texture with corners at several scales (as tests/test_frontend.py)."""
    rng = np.random.default_rng(seed)
    img = np.zeros(shape)
    for sigma, weight in ((3.0, 1.0), (8.0, 2.0)):
        img += weight * cv2.GaussianBlur(rng.uniform(0, 1, shape), (0, 0), sigma)
    return ((img - img.min()) / np.ptp(img) * 255).astype(np.uint8)


def camera(width: int, height: int, distortion=()) -> CameraModel:
    model = "radtan" if distortion else "none"
    return CameraModel(900.0, 900.0, width / 2 - 0.5, height / 2 - 0.5, width, height, model, distortion)


def apply_h(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    return cv2.perspectiveTransform(uv.reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)


@pytest.mark.parametrize(
    ("width", "height", "max_width", "size"),
    [
        (1280, 720, 960, (640, 360)),
        (1280, 720, 640, (640, 360)),
        (1920, 1080, 960, (960, 540)),
        (1920, 1080, 640, (640, 360)),
        (752, 480, 960, (752, 480)),
        (1280, 720, 0, (1280, 720)),
    ],
)
def test_tracking_size_is_an_integer_downscale(width, height, max_width, size):
    fe = FrontEnd(camera(width, height), FrontEndParams(max_width=max_width))
    assert fe.track_size == size
    assert fe.scale == width / size[0]


@pytest.fixture(scope="module")
def homography_pair():
    """A 1280×720 view of a texture and the same view after a known homography (rotation,
    zoom, shift; ~25 px median motion), rendered independently from the texture."""
    tex = texture((1100, 1700))
    T0 = np.array([[1.0, 0, -200], [0, 1, -190], [0, 0, 1]])
    step = cv2.getRotationMatrix2D((640, 360), 1.0, 1.01)
    H = np.vstack([step, [2e-6, -1e-6, 1]]) @ np.array([[1.0, 0, 9.5], [0, 1, -6.25], [0, 0, 1]])
    warp = dict(dsize=(1280, 720), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return cv2.warpPerspective(tex, T0, **warp), cv2.warpPerspective(tex, H @ T0, **warp), H


@pytest.mark.parametrize("max_width", [640, 0])
def test_downscaled_tracks_land_on_full_resolution_pixels(homography_pair, max_width):
    img0, img1, H = homography_pair
    fe = FrontEnd(camera(1280, 720), FrontEndParams(max_width=max_width, verify_against_keyframe=False))
    first = fe.process(0, img0)
    second = fe.process(FRAME_NS, img1)
    assert second.n_inliers >= 150
    _, i0, i1 = np.intersect1d(first.track_ids, second.track_ids, return_indices=True)
    err = apply_h(H, first.uv_raw[i0]) - second.uv_raw[i1]
    dist = np.linalg.norm(err, axis=1)
    assert np.median(np.linalg.norm(second.uv_raw[i1] - first.uv_raw[i0], axis=1)) > 8.0
    # Within 0.5 px at full resolution (measured: median 0.06 px, p95 0.15 px at max_width 640,
    # 0.06 / 0.11 at full resolution), and no drift in one direction.
    assert np.median(dist) < 0.15 and np.percentile(dist, 95) < 0.5, np.percentile(dist, 95)
    assert np.all(np.abs(err.mean(axis=0)) < 0.05), err.mean(axis=0)
    # uv (undistorted, the back end's) and uv_raw agree without distortion; in full-res bounds.
    np.testing.assert_allclose(second.uv, second.uv_raw, atol=1e-9)
    assert second.uv_raw.max(axis=0).tolist() < [1280, 720]


@pytest.mark.parametrize("factor", [2, 3])
def test_tracking_pixels_map_to_full_resolution_pixel_centres(factor):
    # A constant offset cancels in frame-to-frame checks, so test the convention itself: a blob
    # centred at a sub-pixel position of the full frame, downscaled as the front end does, has
    # its centroid where ``_to_full`` says (a mapping u_full = s·u_track would miss by (s−1)/2 px).
    fe = FrontEnd(camera(1280, 720), FrontEndParams(max_width=1280 // factor))
    cols, rows = np.meshgrid(np.arange(1280.0), np.arange(720.0))
    centre = np.array([641.3, 358.7])
    blob = 250.0 * np.exp(-((cols - centre[0]) ** 2 + (rows - centre[1]) ** 2) / (2 * 6.0**2))
    small = cv2.resize(blob.astype(np.float32), fe.track_size, interpolation=cv2.INTER_AREA)
    r, c = np.mgrid[: small.shape[0], : small.shape[1]]
    centroid = np.array([(small * c).sum(), (small * r).sum()]) / small.sum()
    np.testing.assert_allclose(fe._to_full(centroid[None])[0], centre, atol=0.02)
    np.testing.assert_allclose(fe._to_track(fe._to_full(centroid[None])), centroid[None], atol=1e-12)


@pytest.mark.slow
def test_downscaled_tracking_through_a_lens_and_a_gyro_hint():
    # A radtan lens and a pure rotation with the gyro hint: positions go full → tracking px
    # and back through the distortion model; the rotation predicts them (K R K⁻¹, undistorted).
    D = (-0.12, 0.04, 0.0005, -0.0003)
    cam = camera(1280, 720, D)
    K = cam.K
    rng = np.random.default_rng(1)
    # A textured sphere of directions: a cube map is overkill, a far textured plane suffices.
    tex = texture((3000, 3000), seed=3)
    R = cv2.Rodrigues(np.array([0.004, -0.03, 0.01]))[0]  # ~27 px of motion

    def view(R_cam_world: np.ndarray) -> np.ndarray:
        # Pixel (u, v) of the distorted image sees ray K⁻¹[undistort(u, v)]; rotate it into the
        # plane z = 1 of the world and read the texture there (0.0008 per texel).
        cols, rows = np.meshgrid(np.arange(1280, dtype=np.float64), np.arange(720, dtype=np.float64))
        pts = np.stack([cols.ravel(), rows.ravel()], axis=1).reshape(-1, 1, 2)
        xy = cv2.undistortPoints(pts, K, np.array(D), criteria=(3, 30, 1e-12)).reshape(-1, 2)
        rays = np.c_[xy, np.ones(len(xy))] @ R_cam_world  # camera → world: Rᵀ·ray, row form
        plane = rays[:, :2] / rays[:, 2:] / 8e-4 + 1500.0
        mx = plane[:, 0].reshape(720, 1280).astype(np.float32)
        my = plane[:, 1].reshape(720, 1280).astype(np.float32)
        return cv2.remap(tex, mx, my, cv2.INTER_CUBIC)

    images = [view(np.eye(3)), view(R)]
    noise = [rng.normal(0, 1.0, images[0].shape) for _ in images]
    images = [np.clip(im + n, 0, 255).astype(np.uint8) for im, n in zip(images, noise, strict=True)]
    fe = FrontEnd(cam, FrontEndParams(max_width=640))
    a = fe.process(0, images[0])
    b = fe.process(FRAME_NS, images[1], R)
    assert b.n_inliers >= 150
    _, i0, i1 = np.intersect1d(a.track_ids, b.track_ids, return_indices=True)
    err = np.linalg.norm(apply_h(K @ R @ np.linalg.inv(K), a.uv[i0]) - b.uv[i1], axis=1)
    assert np.median(err) < 0.25 and np.percentile(err, 95) < 0.5, (np.median(err), np.percentile(err, 95))


def test_max_width_must_not_be_negative():
    with pytest.raises(VimuError) as bad:
        FrontEndParams(max_width=-1)
    assert bad.value.field == "max_width"
