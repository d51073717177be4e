"""Visual front end: KLT feature tracks for the GTSAM back end.

Interface (what ``vio/backend.py`` consumes)
--------------------------------------------
::

    from vimu.vio.frontend import FrontEnd, FrontEndParams, FrameObservations

    fe = FrontEnd(camera, FrontEndParams())      # camera: vimu.core.sequence.CameraModel or any
                                                 # object with fx, fy, cx, cy, width, height,
                                                 # distortion[, distortion_model]
    K = fe.K_undistorted                         # PinholeIntrinsics(fx, fy, cx, cy), no distortion
    backend = VioBackend(imu, noise, K.K, R_src_cam, p_src_cam)   # K.K: (3, 3) for gtsam.Cal3_S2
    for t_ns, image in frames:                   # strictly increasing int64 ns; (h, w) uint8
        obs = fe.process(t_ns, image)            # -> FrameObservations; optional third
                                                 # argument R_cur_prev: gyro rotation hint
        if obs.is_keyframe:
            backend.add_keyframe(obs.t_ns, obs.track_ids, obs.uv)

``FrameObservations`` of one frame (``k`` features alive after this frame):

- ``t_ns``: int, the frame stamp (ns, recording clock).
- ``track_ids``: (k,) int64, a feature's id, constant while it is tracked, never reused.
- ``uv``: (k, 2) float64 px in the *undistorted* pinhole image of ``FrontEnd.K_undistorted``.
- ``xy``: (k, 2) float64 normalized bearings ``(X/Z, Y/Z)`` in the camera frame
  (``uv = K_undistorted · [xy, 1]``).
- ``uv_raw``: (k, 2) float64 px in the raw (distorted) image, for drawing.
- ``ages``: (k,) int64 frames this track has been observed, this one included (1 = born now).
- ``lost_ids``: (m,) int64 tracks of the previous frame that ended here (failed KLT, the
  forward–backward check, left the image, or were RANSAC outliers): the back end can close
  their factors.
- ``is_keyframe``: bool; ``parallax_px``: median displacement (undistorted px) of the tracks
  shared with the previous keyframe.
- ``n_tracked``: tracks that survived KLT + forward–backward; ``n_inliers``: of those, RANSAC
  inliers; ``n_detected``: new features born in this frame. ``k = n_inliers + n_detected``.
- ``geometry``: the model the frame-to-frame RANSAC kept: ``"F"`` (fundamental), ``"H"``
  (homography: too little parallax for F, see below) or ``"none"`` (too few tracks to test);
  ``geometry_keyframe``: the same for the check against the last keyframe (``"none"`` also
  when that keyframe is the previous frame, already checked).
- ``timing``: ms per stage (``validate, resize, normalize, track, undistort, ransac, detect, keyframe,
  total``).

Pipeline per frame
------------------
Frames wider than ``max_width`` are first shrunk by an integer factor (``cv2.INTER_AREA``) and
everything below runs on that copy, in its pixels; positions are mapped back to
full-resolution pixels (``_to_full``) before undistortion, so every output is in the full
camera's pixels.

0. Photometric normalization (``photometric``): auto-exposure steps break KLT's brightness
   constancy, so each frame's mean/std is mapped to fixed values first.
1. Pyramidal KLT (``cv2.calcOpticalFlowPyrLK``) of the previous frame's points on the *raw*
   image, then tracked back; a track survives when both passes converge, it stays in the image
   and the round trip returns within ``fb_threshold_px`` (the forward–backward check).
2. Survivors are undistorted as points (``vimu.vio.camera.Undistorter``; why points and not
   images is explained there).
3. Geometric verification on undistorted pixels (below): previous frame → this frame, then
   last keyframe → this frame for the tracks they share (a track sliding slowly passes every
   frame-to-frame test but not the longer baseline; ``verify_against_keyframe``).
4. Top-up detection: Shi–Tomasi corners (``cv2.goodFeaturesToTrack``), masked around existing
   tracks and the border, bucketed on a ``grid_cols × grid_rows`` grid with at most
   ``max_per_cell`` per cell and filled round-robin over cells (every cell's best corner
   before any cell's second), so features spread over the image.
5. Keyframe selection: parallax against the last keyframe, fraction of its tracks still alive,
   fewer than ``kf_min_tracks`` of them left, or time since it (``kf_*`` parameters). With no
   features at all (camera blacked out) keyframes come every ``kf_max_interval_s``, so the back
   end keeps IMU-only keyframes at a bounded rate; the first frame with features again is one.

RANSAC: OpenCV, not pycolmap
----------------------------
Frame-to-frame verification runs 20 times a second on ~200 correspondences with a few px of
motion. Measured on this machine (``bench/frontend.py``, 200 points, 15 % outliers, ms per call):
``cv2.findFundamentalMat(FM_RANSAC)`` 0.2–0.4 and ``cv2.findHomography(RANSAC)`` 0.4, against
``cv2.findEssentialMat`` 2.5–3.7, ``pycolmap.estimate_fundamental_matrix`` 6–7,
``pycolmap.estimate_calibrated_two_view_geometry`` 5–9 and ``pycolmap.estimate_essential_matrix``
≈ 30 (pycolmap's LO-RANSAC with refinement is built for wide-baseline SfM
pairs). OpenCV also fits the data flow: float arrays in, an inlier mask out, pixel thresholds
on the undistorted image; pycolmap wants ``Camera`` objects and match-index arrays and returns
dicts. pycolmap's strength, its E/F/H model selection, is kept in the cheap form below.

At 20 Hz the motion between frames is often nearly a pure rotation or nothing at all (the
stationary EuRoC frames); the epipolar geometry is then degenerate and any F with an epipole
anywhere explains inliers *and* many outliers. So a homography is fitted too, and its inliers
are used when it explains at least ``homography_ratio`` of F's inlier count (a GRIC-like model
selection; ``geometry`` reports which). OpenCV returns the inliers of the best *minimal-sample*
F, whose epipolar lines noise tilts (~7 % of true inliers lost at 0.3 px noise), so F is refitted
on its inliers (8-point) and re-thresholded by Sampson distance. Errors along an epipolar line
cannot be detected by any two-view test; the forward–backward check and the back end's robust
loss handle those.

Fast turns: pass ``R_cur_prev`` (the camera rotation since the previous frame, from the gyro)
and KLT starts at the rotation-predicted positions instead of the old ones; without it the
pyramid alone tracks ~20 px of motion per frame well and loses a quarter of the tracks at 45 px.
Monocular only.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from vimu.core.errors import VimuError
from vimu.vio.camera import CameraLike, PinholeIntrinsics, Undistorter


@dataclass(frozen=True)
class FrontEndParams:
    """Front-end tuning. Defaults suit 640×480 and EuRoC 752×480 at 20 Hz (~200 features).

    Resolution: frames wider than ``max_width`` px (0: no limit) are tracked and searched on a
    copy downscaled by the smallest integer factor that makes it at most that wide
    (``cv2.INTER_AREA``); outputs stay in full-resolution pixels. Every other pixel parameter is
    in pixels of that tracking image, so a 1280×720 camera behaves like a 640×360 one.
    Photometric: ``photometric`` normalization of every frame before tracking and detection,
    ``"affine"`` (global mean/std), ``"clahe"`` or ``"none"``.
    Detection: ``max_features`` alive at most; ``grid_cols × grid_rows`` buckets with at most
    ``max_per_cell`` features each; ``min_distance_px`` between features (also the radius of the
    mask around existing tracks); ``quality_level`` (Shi–Tomasi, relative to the image's best
    corner); ``block_size`` px; ``border_px`` margin where nothing is detected;
    detection runs when at least ``detect_min_missing`` features are missing (or none is alive).
    Tracking: ``klt_window`` px (odd), ``klt_levels`` pyramid levels above the base,
    ``klt_max_iterations``/``klt_epsilon`` stopping rule, ``fb_threshold_px`` forward–backward
    round-trip tolerance.
    Geometry: ``ransac_threshold_px`` (distance to the epipolar line, undistorted px),
    ``homography_threshold_px`` (reprojection distance), ``ransac_confidence``,
    ``ransac_min_points`` (fewer tracks are passed through unchecked), ``homography_ratio``,
    ``verify_against_keyframe`` (also RANSAC the tracks shared with the last keyframe).
    Keyframes: a new keyframe when at least ``kf_min_interval_s`` after the last one and any of:
    median parallax ≥ ``kf_min_parallax_px``, fraction of the last keyframe's tracks alive
    < ``kf_min_tracked_ratio``, fewer than ``kf_min_tracks`` of them alive, or
    ≥ ``kf_max_interval_s`` elapsed.
    """

    photometric: str = "affine"
    max_width: int = 960
    max_features: int = 200
    grid_cols: int = 8
    grid_rows: int = 6
    max_per_cell: int = 8
    min_distance_px: float = 20.0
    quality_level: float = 0.001
    block_size: int = 5
    border_px: int = 10
    detect_min_missing: int = 10
    klt_window: int = 21
    klt_levels: int = 3
    klt_max_iterations: int = 30
    klt_epsilon: float = 0.01
    fb_threshold_px: float = 0.5
    ransac_threshold_px: float = 1.0
    homography_threshold_px: float = 2.0
    ransac_confidence: float = 0.99
    ransac_min_points: int = 15
    verify_against_keyframe: bool = True
    homography_ratio: float = 0.95
    kf_min_parallax_px: float = 10.0
    kf_min_tracked_ratio: float = 0.7
    kf_min_tracks: int = 50
    kf_min_interval_s: float = 0.0
    kf_max_interval_s: float = 0.5

    def __post_init__(self) -> None:
        positive = (
            "max_features grid_cols grid_rows max_per_cell klt_window klt_max_iterations klt_epsilon "
            "fb_threshold_px ransac_threshold_px homography_threshold_px quality_level block_size "
            "kf_max_interval_s"
        ).split()
        for name in positive:
            if not getattr(self, name) > 0:
                raise VimuError(f"must be > 0, got {getattr(self, name)}", source="front end", field=name)
        non_negative = (
            "max_width min_distance_px border_px detect_min_missing klt_levels ransac_min_points "
            "kf_min_parallax_px kf_min_tracks kf_min_interval_s"
        ).split()
        for name in non_negative:
            if not getattr(self, name) >= 0:
                raise VimuError(f"must be >= 0, got {getattr(self, name)}", source="front end", field=name)
        for name in ("ransac_confidence", "homography_ratio", "kf_min_tracked_ratio", "quality_level"):
            if not 0 < getattr(self, name) <= 1:
                raise VimuError(
                    f"must be in (0, 1], got {getattr(self, name)}", source="front end", field=name
                )
        if self.photometric not in ("affine", "clahe", "none"):
            raise VimuError(
                f"expected affine, clahe or none, got {self.photometric!r}",
                source="front end",
                field="photometric",
            )
        if self.klt_window % 2 != 1:
            raise VimuError(f"must be odd, got {self.klt_window}", source="front end", field="klt_window")


@dataclass
class FrameObservations:
    """The tracked features of one frame; see the module docstring for each field."""

    t_ns: int
    track_ids: np.ndarray
    uv: np.ndarray
    xy: np.ndarray
    uv_raw: np.ndarray
    ages: np.ndarray
    lost_ids: np.ndarray
    is_keyframe: bool
    parallax_px: float
    n_detected: int
    n_tracked: int
    n_inliers: int
    geometry: str
    geometry_keyframe: str
    timing: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.track_ids.shape[0])


@dataclass
class GeometryCheck:
    """Result of ``verify_two_view``: ``inliers`` (n,) bool, ``model`` kept (``"F"``, ``"H"``, ``"none"``)."""

    inliers: np.ndarray
    model: str


def verify_two_view(uv0: np.ndarray, uv1: np.ndarray, params: FrontEndParams) -> GeometryCheck:
    """RANSAC-verify correspondences ``uv0[i] ↔ uv1[i]`` ((n, 2) undistorted px of two frames).

    Fits F and H with OpenCV's RANSAC and keeps H's inliers when H explains at least
    ``homography_ratio`` of F's (degenerate epipolar geometry: no translation or pure rotation).
    Fewer than ``ransac_min_points`` (or 8) correspondences are returned unchecked (``"none"``).
    """
    n = uv0.shape[0]
    if n < max(8, params.ransac_min_points):
        return GeometryCheck(np.ones(n, dtype=bool), "none")
    a = np.ascontiguousarray(uv0, dtype=np.float64)
    b = np.ascontiguousarray(uv1, dtype=np.float64)
    _, mask_f = cv2.findFundamentalMat(
        a, b, cv2.FM_RANSAC, params.ransac_threshold_px, params.ransac_confidence, maxIters=1000
    )
    _, mask_h = cv2.findHomography(
        a, b, cv2.RANSAC, params.homography_threshold_px, maxIters=1000, confidence=params.ransac_confidence
    )
    in_f = np.zeros(n, dtype=bool) if mask_f is None or mask_f.shape[0] != n else mask_f.ravel().astype(bool)
    if in_f.sum() >= 8:
        # OpenCV scores the best minimal-sample F; noise in those 7 points tilts its epipolar
        # lines, so refit on all inliers and re-threshold (one local-optimization step).
        F_all, _ = cv2.findFundamentalMat(a[in_f], b[in_f], cv2.FM_8POINT)
        if F_all is not None and F_all.shape == (3, 3):
            in_f = sampson_distance(F_all, a, b) < params.ransac_threshold_px
    in_h = np.zeros(n, dtype=bool) if mask_h is None else mask_h.ravel().astype(bool)
    if not in_f.any() and not in_h.any():
        # Both fits failed (e.g. all points collinear): nothing to judge the tracks by.
        return GeometryCheck(np.ones(n, dtype=bool), "none")
    if in_h.sum() >= params.homography_ratio * in_f.sum():
        return GeometryCheck(in_h, "H")
    return GeometryCheck(in_f, "F")


def sampson_distance(F: np.ndarray, uv0: np.ndarray, uv1: np.ndarray) -> np.ndarray:
    """(n,) px first-order geometric error of ``uv1ᵀ F uv0 = 0`` for (n, 2) px correspondences."""
    x0, x1 = _homogeneous(uv0), _homogeneous(uv1)
    Fx0 = x0 @ F.T
    Ftx1 = x1 @ F
    num = np.sum(x1 * Fx0, axis=1)
    den = Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2 + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-300))


def _homogeneous(uv: np.ndarray) -> np.ndarray:
    """(n, 3) ``[u, v, 1]`` rows of (n, 2) px (``np.c_`` costs ~3.5× as much, twice per RANSAC check)."""
    x = np.ones((len(uv), 3))
    x[:, :2] = uv
    return x


class FrontEnd:
    """Tracks features over a monocular image stream; one ``process`` call per frame, in time order.

    camera: intrinsics and distortion (``vimu.core.sequence.CameraModel`` or duck-typed).
    params: ``FrontEndParams`` (defaults if omitted).
    """

    def __init__(self, camera: CameraLike, params: FrontEndParams | None = None):
        self.params = params or FrontEndParams()
        self.undistorter = Undistorter(camera)
        self.width = self.undistorter.width
        self.height = self.undistorter.height
        params = self.params
        # Tracking image: the frame, or a copy downscaled by the smallest integer factor that
        # brings it to max_width or less (INTER_AREA: a box filter, fast for integer factors;
        # a 1.6× one measured 20× slower than 2×).
        factor = -(-self.width // params.max_width) if params.max_width else 1
        self.track_size = (self.width // factor, self.height // factor)
        tw, th = self.track_size
        self._scaled = self.track_size != (self.width, self.height)
        # Full-resolution px per tracking px, per axis (x, y); ``scale``: px thresholds' factor.
        self._s = np.array([self.width / tw, self.height / th])
        self.scale = float(self.width / tw)
        self._klt_args = {
            "winSize": (params.klt_window, params.klt_window),
            "maxLevel": params.klt_levels,
            "criteria": (
                cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                params.klt_max_iterations,
                params.klt_epsilon,
            ),
        }
        self._cell_w = tw / params.grid_cols
        self._cell_h = th / params.grid_rows
        self._border_mask = np.zeros((th, tw), np.uint8)
        b = params.border_px
        self._border_mask[b : th - b, b : tw - b] = 255
        r = int(math.ceil(params.min_distance_px))
        self._track_kernel = np.ones((2 * r + 1, 2 * r + 1), np.uint8) if r > 0 else None
        self._clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8))
        self._next_id = 0
        self._t_prev: int | None = None
        self.reset()

    @property
    def K_undistorted(self) -> PinholeIntrinsics:
        """The ideal pinhole that ``FrameObservations.uv`` lives in (fx, fy, cx, cy px, no distortion)."""
        return self.undistorter.K_undistorted

    def reset(self) -> None:
        """Drop every track (e.g. after a camera outage); ids keep counting up, so none is reused."""
        self._prev_image: np.ndarray | None = None
        self._ids = np.zeros(0, np.int64)
        self._uv_track = np.zeros((0, 2), np.float32)  # tracking-image px (raw, distorted)
        self._uv = np.zeros((0, 2))
        self._ages = np.zeros(0, np.int64)
        self._kf_ids = np.zeros(0, np.int64)
        self._kf_uv = np.zeros((0, 2))
        self._kf_t: int | None = None

    # -- one frame -------------------------------------------------------------------------
    def process(
        self, t_ns: int, image: np.ndarray, R_cur_prev: np.ndarray | None = None
    ) -> FrameObservations:
        """Track, verify, top up features and select keyframes for the frame ``image`` at ``t_ns``.

        image: (height, width) uint8 grayscale (an (h, w, 3) uint8 RGB frame is converted).
        R_cur_prev: optional (3, 3) rotation from the previous frame's camera into this one's
            (e.g. integrated gyro, ``R_cam_imu · ΔR_imu_prev_cur^T · R_imu_cam``); KLT then starts
            at the rotation-predicted positions, so fast turns keep their tracks.
        """
        timing: dict[str, float] = {}
        tic = t0 = time.perf_counter()

        def lap(name: str) -> None:
            nonlocal tic
            now = time.perf_counter()
            timing[name] = (now - tic) * 1e3
            tic = now

        t_ns = int(t_ns)
        image = self._check_image(t_ns, image)
        R_cur_prev = self._check_rotation(R_cur_prev)
        lap("validate")
        if self._scaled:
            image = cv2.resize(image, self.track_size, interpolation=cv2.INTER_AREA)
        lap("resize")
        image = self._normalize(image)
        lap("normalize")

        prev_ids, prev_uv = self._ids, self._uv
        ok = self._track(image, R_cur_prev)
        n_tracked = int(ok.sum())
        lap("track")

        self._keep(ok)
        xy = self.undistorter.normalized(self._to_full(self._uv_track))
        self._uv = self.undistorter.to_pixels(xy)
        lap("undistort")

        # F and H survive a rescaling of the coordinates: test in tracking px, where the
        # thresholds are set (a scaled frame's tracks are as noisy as a native one's).
        check = verify_two_view(prev_uv[ok] / self.scale, self._uv / self.scale, self.params)
        self._keep(check.inliers)
        xy = xy[check.inliers]
        check_kf = self._verify_against_keyframe()
        self._keep(check_kf.inliers)
        xy = xy[check_kf.inliers]
        n_inliers = len(self._ids)
        lost_ids = np.setdiff1d(prev_ids, self._ids, assume_unique=True)
        lap("ransac")

        n_detected = 0
        missing = self.params.max_features - len(self._ids)
        if missing > 0 and (missing >= self.params.detect_min_missing or len(self._ids) == 0):
            new_raw = self._detect(image)
            n_detected = new_raw.shape[0]
            if n_detected:
                new_xy = self.undistorter.normalized(self._to_full(new_raw))
                new_ids = np.arange(self._next_id, self._next_id + n_detected, dtype=np.int64)
                self._next_id += n_detected
                self._ids = np.concatenate([self._ids, new_ids])
                self._uv_track = np.concatenate([self._uv_track, new_raw.astype(np.float32)])
                xy = np.concatenate([xy, new_xy])
                self._uv = np.concatenate([self._uv, self.undistorter.to_pixels(new_xy)])
                self._ages = np.concatenate([self._ages, np.zeros(n_detected, np.int64)])
        self._ages += 1
        lap("detect")

        is_kf, parallax = self._keyframe_decision(t_ns)
        lap("keyframe")

        if is_kf:
            self._kf_ids, self._kf_uv, self._kf_t = self._ids.copy(), self._uv.copy(), t_ns
        self._prev_image = image
        self._t_prev = t_ns
        timing["total"] = (time.perf_counter() - t0) * 1e3
        return FrameObservations(
            t_ns=t_ns,
            track_ids=self._ids.copy(),
            uv=self._uv.copy(),
            xy=xy,
            uv_raw=self._to_full(self._uv_track.astype(np.float64)),
            ages=self._ages.copy(),
            lost_ids=lost_ids,
            is_keyframe=is_kf,
            parallax_px=parallax,
            n_detected=n_detected,
            n_tracked=n_tracked,
            n_inliers=n_inliers,
            geometry=check.model,
            geometry_keyframe=check_kf.model,
            timing=timing,
        )

    # -- stages ----------------------------------------------------------------------------
    def _check_image(self, t_ns: int, image: np.ndarray) -> np.ndarray:
        if self._t_prev is not None and t_ns <= self._t_prev:
            raise VimuError(
                f"frame stamp {t_ns} ns is not after the previous frame's {self._t_prev} ns",
                source="front end",
                field="t_ns",
            )
        image = np.asarray(image)
        if image.dtype != np.uint8:
            raise VimuError(f"expected uint8 pixels, got {image.dtype}", source="front end", field="image")
        if image.ndim == 3 and image.shape[2] == 3:
            image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        if image.shape != (self.height, self.width):
            raise VimuError(
                f"expected a {self.height}x{self.width} grayscale image, got shape {image.shape}",
                source="front end",
                field="image",
            )
        return np.ascontiguousarray(image)

    def _normalize(self, image: np.ndarray) -> np.ndarray:
        """Photometric normalization, so exposure changes do not break KLT's brightness constancy.

        ``affine``: map the frame's mean/std to 128/48 through a 256-entry LUT (linear, so patch
        structure and sub-pixel accuracy are unchanged; a 3 % gain step otherwise costs ~15 % of
        the EuRoC tracks, a 10 % darkening half). The price: content entering the view also
        shifts the statistics, a ~1 % gain wobble (rendered hallway, constant exposure: 0.19 px
        instead of 0.17 px median error over 10 frames). ``clahe``: OpenCV's CLAHE (local,
        non-linear).
        """
        mode = self.params.photometric
        if mode == "clahe":
            return self._clahe.apply(image)
        if mode == "affine":
            mean, std = (float(v[0, 0]) for v in cv2.meanStdDev(image))
            if std < 1.0:  # a blank frame: nothing to normalize
                return image
            gain = 48.0 / std
            lut = np.clip(np.arange(256) * gain + (128.0 - gain * mean), 0, 255).astype(np.uint8)
            return cv2.LUT(image, lut)
        return image

    def _check_rotation(self, R: np.ndarray | None) -> np.ndarray | None:
        if R is None:
            return None
        R = np.asarray(R, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise VimuError(
                f"expected a finite (3, 3) rotation, got shape {R.shape}",
                source="front end",
                field="R_cur_prev",
            )
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise VimuError("is not a proper rotation matrix", source="front end", field="R_cur_prev")
        return R

    def _rotate_track(self, uv_track: np.ndarray, R: np.ndarray) -> np.ndarray:
        """(n, 2) tracking px seen after the camera turns by ``R`` (points at infinity); rays
        turning behind the camera keep their position (KLT then starts there, as without a
        prediction)."""
        uv_raw = self._to_full(np.asarray(uv_track, dtype=np.float64))
        rays = np.c_[self.undistorter.normalized(uv_raw), np.ones(len(uv_raw))] @ R.T
        ahead = rays[:, 2] > 1e-6
        out = uv_raw.copy()
        out[ahead] = self.undistorter.distort(rays[ahead, :2] / rays[ahead, 2:])
        return self._to_track(out).astype(np.float32)

    def _to_full(self, uv_track: np.ndarray) -> np.ndarray:
        """(n, 2) tracking-image px → full-resolution raw px (pixel centres: OpenCV's convention,
        under which ``cv2.resize`` maps the centre of tracking pixel i to (i + 0.5)·s − 0.5)."""
        return (uv_track + 0.5) * self._s - 0.5 if self._scaled else uv_track

    def _to_track(self, uv_raw: np.ndarray) -> np.ndarray:
        """(n, 2) full-resolution raw px → tracking-image px; inverse of ``_to_full``."""
        return (uv_raw + 0.5) / self._s - 0.5 if self._scaled else uv_raw

    def _track(self, image: np.ndarray, R_cur_prev: np.ndarray | None) -> np.ndarray:
        """KLT forward + backward from the previous frame; updates ``_uv_track``; (n,) bool survivors."""
        n = len(self._ids)
        if self._prev_image is None or n == 0:
            return np.zeros(n, dtype=bool)
        p0 = self._uv_track.reshape(-1, 1, 2)
        if R_cur_prev is None:
            p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev_image, image, p0, None, **self._klt_args)
            # The backward pass starts at p1, not at p0: seeded with the answer, a wrong track
            # could slide back to p0 and pass the check.
            p0b, st0, _ = cv2.calcOpticalFlowPyrLK(image, self._prev_image, p1, None, **self._klt_args)
        else:
            flags = cv2.OPTFLOW_USE_INITIAL_FLOW
            guess = self._rotate_track(self._uv_track, R_cur_prev).reshape(-1, 1, 2)
            p1, st1, _ = cv2.calcOpticalFlowPyrLK(
                self._prev_image, image, p0, guess, flags=flags, **self._klt_args
            )
            # Backward seed: p1 turned back, derived from p1 (not p0), so a wrong p1 stays wrong.
            back = self._rotate_track(p1.reshape(-1, 2), R_cur_prev.T).reshape(-1, 1, 2)
            p0b, st0, _ = cv2.calcOpticalFlowPyrLK(
                image, self._prev_image, p1, back, flags=flags, **self._klt_args
            )
        p1 = p1.reshape(-1, 2)
        fb = np.linalg.norm(p0b.reshape(-1, 2) - self._uv_track, axis=1)
        tw, th = self.track_size
        inside = (p1[:, 0] >= 0) & (p1[:, 0] <= tw - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= th - 1)
        ok = (st1.ravel() == 1) & (st0.ravel() == 1) & inside & (fb < self.params.fb_threshold_px)
        self._uv_track = p1.astype(np.float32)
        return ok

    def _keep(self, mask: np.ndarray) -> None:
        self._ids = self._ids[mask]
        self._uv_track = self._uv_track[mask]
        self._ages = self._ages[mask]
        self._uv = self._uv[mask]

    def _verify_against_keyframe(self) -> GeometryCheck:
        """RANSAC of the tracks shared with the last keyframe; (n,) bool over current tracks.

        Frame-to-frame steps hide a track that slides slowly (each step under threshold); over the
        longer keyframe baseline the accumulated error shows."""
        keep = np.ones(len(self._ids), dtype=bool)
        # The previous frame as keyframe: the frame-to-frame check has already done this one.
        if not self.params.verify_against_keyframe or self._kf_t is None or self._kf_t == self._t_prev:
            return GeometryCheck(keep, "none")
        _, i_kf, i_now = np.intersect1d(self._kf_ids, self._ids, assume_unique=True, return_indices=True)
        check = verify_two_view(self._kf_uv[i_kf] / self.scale, self._uv[i_now] / self.scale, self.params)
        keep[i_now[~check.inliers]] = False
        return GeometryCheck(keep, check.model)

    def _keyframe_decision(self, t_ns: int) -> tuple[bool, float]:
        """(is keyframe, median parallax in undistorted px against the last keyframe).

        Runs after detection; features born here are not in the last keyframe, so they count
        only when that keyframe had none (a camera outage ends: anchor the new tracks now)."""
        params = self.params
        if self._kf_t is None:
            return True, 0.0
        _, i_kf, i_now = np.intersect1d(self._kf_ids, self._ids, assume_unique=True, return_indices=True)
        parallax = (
            float(np.median(np.linalg.norm(self._uv[i_now] - self._kf_uv[i_kf], axis=1)))
            if i_kf.size
            else 0.0
        )
        dt = (t_ns - self._kf_t) * 1e-9
        if dt < params.kf_min_interval_s:
            return False, parallax
        if self._kf_ids.size:
            ratio = i_kf.size / self._kf_ids.size
        else:
            ratio = 0.0 if len(self._ids) else 1.0
        is_kf = (
            parallax >= params.kf_min_parallax_px * self.scale  # parallax: full-resolution px
            or ratio < params.kf_min_tracked_ratio
            # fewer than kf_min_tracks of the keyframe's tracks left, and some were lost
            or i_kf.size < min(params.kf_min_tracks, self._kf_ids.size)
            or dt >= params.kf_max_interval_s
        )
        return bool(is_kf), parallax

    def _detect(self, image: np.ndarray) -> np.ndarray:
        """New Shi–Tomasi corners away from existing tracks, bucketed; (m, 2) tracking px.

        One search over the whole tracking image: searching only the cells the fill can reach
        (strips of under-filled cells plus a margin) measured slower, 9.6 against 5.2 ms/frame
        at 640×480 (docs/frontend.md), because most cells are under-filled when detection runs
        and each strip is a call of its own."""
        params = self.params
        mask = self._border_mask
        if len(self._ids) and self._track_kernel is not None:
            occupied = np.zeros_like(mask)
            tw, th = self.track_size
            xi = np.clip(np.rint(self._uv_track[:, 0]).astype(int), 0, tw - 1)
            yi = np.clip(np.rint(self._uv_track[:, 1]).astype(int), 0, th - 1)
            occupied[yi, xi] = 255
            mask = np.where(cv2.dilate(occupied, self._track_kernel) > 0, 0, mask).astype(np.uint8)
        corners = cv2.goodFeaturesToTrack(
            image,
            maxCorners=4 * params.max_features,
            qualityLevel=params.quality_level,
            minDistance=params.min_distance_px,
            mask=mask,
            blockSize=params.block_size,
        )
        if corners is None:
            return np.zeros((0, 2))
        corners = corners.reshape(-1, 2).astype(np.float64)  # strongest first
        n_cells = params.grid_cols * params.grid_rows
        cell = self._cell_of(corners)
        existing = np.bincount(self._cell_of(self._uv_track), minlength=n_cells)
        # Rank of each corner within its cell (by strength), counting the cell's existing tracks.
        order = np.argsort(cell, kind="stable")
        first = np.searchsorted(cell[order], cell[order], side="left")
        rank = np.empty(cell.size, np.int64)
        rank[order] = np.arange(cell.size) - first
        rank += existing[cell]
        allowed = np.flatnonzero(rank < params.max_per_cell)
        # Round-robin over cells: all first-in-cell corners, then all second ones, each by strength.
        allowed = allowed[np.lexsort((allowed, rank[allowed]))]
        need = params.max_features - len(self._ids)
        return corners[allowed[:need]]

    def _cell_of(self, uv: np.ndarray) -> np.ndarray:
        params = self.params
        col = np.clip((uv[:, 0] / self._cell_w).astype(np.int64), 0, params.grid_cols - 1)
        row = np.clip((uv[:, 1] / self._cell_h).astype(np.int64), 0, params.grid_rows - 1)
        return row * params.grid_cols + col
