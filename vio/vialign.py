"""Visual–inertial alignment for a start in motion: velocity, gravity, metric scale, IMU biases.

When the initialization window is not stationary, the mean specific force is not gravity
(it is ``a − g``) and the velocity is unknown. ``align`` recovers both from the window's
front-end tracks and IMU samples, VINS-Mono's way (closed form, then a nonlinear
refinement), except that the structure from motion takes its rotations from the gyro.
Frames ``frame_interval_s`` apart (5 Hz by default) are used, as keyframes.

1. **Gyro bias.** Over 2 s the gyro's rotations are accurate but for its bias (a MEMS
   part's turn-on bias is ~1°/s; 0.01 rad/s tilts the last rays of a 2 s window by 1.1°,
   enough to turn the scale of step 3 negative). Pairs of frames half a window apart give
   the camera's rotation (essential matrix, OpenCV's USAC with local optimization); each pair
   gives a bias from ``Log(ΔR_gyro(0)ᵀ R_camera) ≈ J b`` (VINS-Mono's gyro-bias step), and
   their median is taken (a turn leaves some pairs few common tracks and a poor rotation).
2. **Up-to-scale SfM with known rotations (linear).** Feature ``f_j`` lies on its unit ray
   ``u`` (rotated by the gyro) from camera centre ``c_k``: ``(I − uuᵀ)(f_j − c_k) = 0``.
   With ``c_0 = 0`` and the features eliminated by their 3×3 blocks, the centres are the
   smallest eigenvector of a 3(n − 1) quadratic form (``|c| = 1``); a second pass weights
   every ray by its inverse depth so residuals are angles, not metres. Every track seen in
   ``min_track_frames`` frames is used: keeping only the longest left the frames of a turn
   tied to the rest by a few tracks, and the solution broke there (40 % centre errors).
3. **Linear alignment.** The IMU position ``p_k = s c_k − ΔR_0k p_src_cam`` must equal
   ``p_0 + v_0 t_k + ½ g_0 t_k² + ΔP_0k`` (GTSAM's preintegrated increments from the first
   frame, CONVENTIONS: ``MakeSharedU``): linear in the velocity ``v_0``, gravity ``g_0`` and
   the metric scale ``s``; ``|g_0| = g`` is imposed exactly (the secular equation of the
   constrained least squares). Increments from the first frame, not VINS-Mono's frame-to-
   frame ones: a frame-to-frame displacement is a few cm against mm of SfM error, and noise
   in the regressor biases ``s`` towards zero. Metric scale is observable only through
   acceleration: at constant velocity every ``(s, v_0 = s·ċ)`` fits.
4. **Refinement.** A small GTSAM batch problem over the window (``ImuFactor`` between
   frames, one constant bias with a zero-mean prior, ``GenericProjectionFactorCal3_S2`` with
   a Huber loss, the features as landmarks with a weak prior), initialized from 1–3, solved
   by Levenberg–Marquardt. ``Marginals`` give the covariance of the last frame's attitude and
   velocity and of the bias: the prior the back end starts from. On the hallway its result
   did not depend on the closed form's scale between 0.5× and 8× the truth: steps 1–3 only
   need to land in that basin, which is why they can stay linear and simple.

Why not VINS-Mono's SfM (relative pose of one frame pair, triangulation, PnP for the other
frames, visual bundle adjustment): more ways to fail (the pair's choice, the PnP chain) for
rotations the gyro already gives. Why not OpenVINS' linear system in the features, ``v_0``
and ``g_0`` together: its residuals are distances to the rays in metres, which shrink with
the scene, so least squares prefers a small scale; on the hallway it returned speeds
30–80 % low.

The result refers to the window's **last** frame (where the VIO starts), in a gravity-aligned
world with the yaw ``vimu.vio.deadreckon.initial_state`` uses (the smallest rotation that
levels the source frame). ``AlignmentFailed`` says why a window cannot be aligned: too few
frames or tracks, too little parallax, an unobservable scale (too little acceleration), or
a refinement GTSAM rejects.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, L, V, X
from scipy.optimize import brentq
from scipy.sparse import csr_array
from scipy.spatial.transform import Rotation

from vimu.core.constants import GRAVITY
from vimu.core.types import ImuSamples, NoiseDensities
from vimu.vio.backend import pose3
from vimu.vio.frontend import FrameObservations
from vimu.vio.preintegration import imu_params, preintegrate

_UP = np.array([0.0, 0.0, 1.0])
# rad/s: 6°/s, six times a MEMS gyro's turn-on spread; a larger estimate is not a bias.
_MAX_GYRO_BIAS = 0.1
# Every frame's centre must be pinned by tracks (an unconstrained one spoils the eigenvector).
_MIN_TRACKS_PER_FRAME = 8


class AlignmentFailed(Exception):
    """The window cannot be aligned; the message says why (the caller falls back).

    gyro_bias: (3,) rad/s when the failure came after step 1: the camera's rotations measured
    it, and they do not depend on the scale that could not be found (None otherwise)."""

    gyro_bias: np.ndarray | None = None


@dataclass(frozen=True)
class AlignmentParams:
    """Acceptance tests and the refinement's noise.

    frame_interval_s: the frames used are at least this far apart, counted back from the last
        (at 20 Hz consecutive frames share most of their tracking error, and a graph over every
        frame would count it many times). min_frames: such frames needed.
    min_track_frames: frames a track must be seen in; min_tracks: such tracks needed.
    min_parallax_px: the window needs translation: some pair of frames half a window apart
        (or the first and last) whose common tracks a homography (least squares, undistorted
        px) misses by more than this, median. Standing still, turning on the spot or a frozen
        image fit one; the gyro cannot tell, it only knows the rotation.
    min_parallax_deg: angle between a track's first and last ray, rotation removed by the
        gyro, below which the track is left out (its depth is unknown).
    max_speed_rel_sigma: the refined speed's σ over the speed above which the scale counts
        as unobservable. Relative, with no floor in m/s: on a real LSM6DSOX rolling at
        0.33 m/s, 1 s of near-constant speed gave 0.084 ± 0.017 m/s (the IMU's in-motion
        error is ~20× its static density, so the σ is too small); an absolute floor of
        0.02 m/s let that through (docs/vio.md).
    max_reproj_px: observations farther than this from the closed-form solution, and
        landmarks outside ``min_depth_m``..``max_depth_m`` in any camera, are left out.
    pixel_sigma: px, with a Huber loss at ``huber_k`` σ. landmark_prior_rel: a weak prior on
        every landmark at its closed-form position, σ this many times its distance from the
        first frame. Relative, because an absolute one holds the closed form's scale: with
        10 m σ on 125 landmarks, a window refined from the closed form at 0.127×, 0.3× and 1×
        its scale stayed at 0.33, 0.78 and 2.60 m/s (the truth 0.33).
    gyro_bias_sigma, accel_bias_sigma: the refinement's zero-mean bias prior (rad/s, m/s²);
        the gyro one is loose (turn-on biases of ~1°/s; the window observes it), the accel one
        an LSM6DSOX's ±20 mg zero-g offset with room: over a straight window at near-constant
        speed 0.1 m/s² let a simulated 0.20 m/s² vertical bias turn 0.33 m/s into 2.60 ±
        0.08 m/s (with 0.3 and the relative landmark prior: 0.35 ± 0.19, refused). Only the
        gyro bias σ passes to the back end.
    clock_min_rotation_rad, clock_min_sigmas: before aligning, the camera clock is estimated
        from the window's frames (``vimu.vio.timeoffset``) once its fast-turning frame pairs
        add up to this much rotation, and used, the frames aligned on the IMU clock, if it is
        this many of its σ from zero. On the hand-held ``realsense`` preset a camera clock
        written 13.9 ms off tilted the refined gravity 18–21° from the truth while the closed
        form was within 1°; with the window's estimate (−14.8 ms) 1.3°. The hallway's exact
        clock gave −2.8 ± 1.0 ms, refused; a ground robot's window rarely turns fast enough to
        estimate at all. None: never.
    """

    frame_interval_s: float = 0.2
    min_frames: int = 6
    min_track_frames: int = 3
    min_tracks: int = 20
    min_parallax_px: float = 1.0
    min_parallax_deg: float = 1.0
    max_speed_rel_sigma: float = 0.1
    max_reproj_px: float = 10.0
    min_depth_m: float = 0.2
    max_depth_m: float = 40.0
    pixel_sigma: float = 1.0
    huber_k: float = 1.345
    landmark_prior_rel: float = 10.0
    gyro_bias_sigma: float = 0.05
    accel_bias_sigma: float = 0.3
    clock_min_rotation_rad: float | None = 0.1
    clock_min_sigmas: float = 5.0


@dataclass(frozen=True)
class Alignment:
    """The aligned state at the window's last frame (``t_ns``) and its uncertainty.

    R_world_src: (3, 3), world Z up, yaw as ``initial_state`` chooses it. v_world: (3,) m/s.
    gyro_bias (3,) rad/s, accel_bias (3,) m/s², in ``src``. up_src: (3,) unit "up" in src.
    rotation_cov: (3, 3) rad², tangent of ``R_world_src`` in ``src`` (right perturbation, as
    GTSAM's ``Pose3``); velocity_cov: (3, 3) (m/s)², world; bias_sigma: (6,) accel m/s² then
    gyro rad/s (GTSAM's ``ConstantBias`` order). All from the refinement's marginals.
    t_window_ns: (n,) frame stamps; p_window: (n, 3) m, the source's positions at them in the
    same world, the last at the origin (their extent is the recovered metric scale).
    frames, tracks, observations: what the refinement used; reprojection_rms_px: after it.
    closed_form: steps 1–3's gyro bias [rad/s], speed [m/s] and gravity's angle to the
    refined one [deg].
    """

    t_ns: int
    R_world_src: np.ndarray
    v_world: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    up_src: np.ndarray
    rotation_cov: np.ndarray
    velocity_cov: np.ndarray
    bias_sigma: np.ndarray
    t_window_ns: np.ndarray
    p_window: np.ndarray
    frames: int
    tracks: int
    observations: int
    reprojection_rms_px: float
    closed_form: dict

    @property
    def speed_sigma(self) -> float:
        """m/s, σ of the speed (the velocity's σ along itself)."""
        d = self.v_world / max(float(np.linalg.norm(self.v_world)), 1e-9)
        return float(np.sqrt(d @ self.velocity_cov @ d))

    @property
    def tilt_sigma(self) -> float:
        """rad, the larger σ of the attitude about the two level axes (the gravity direction)."""
        P = np.eye(3) - np.outer(self.up_src, self.up_src)
        return float(np.sqrt(np.linalg.eigvalsh(P @ self.rotation_cov @ P).max()))

    def as_dict(self) -> dict:
        return {
            "window_s": (int(self.t_window_ns[-1]) - int(self.t_window_ns[0])) * 1e-9,
            "frames": self.frames,
            "tracks": self.tracks,
            "observations": self.observations,
            "speed_m_s": float(np.linalg.norm(self.v_world)),
            "speed_sigma_m_s": self.speed_sigma,
            "tilt_sigma_deg": float(np.degrees(self.tilt_sigma)),
            "window_path_m": float(np.linalg.norm(np.diff(self.p_window, axis=0), axis=1).sum()),
            "reprojection_rms_px": self.reprojection_rms_px,
            "closed_form": self.closed_form,
        }


@dataclass
class _Imu:
    """IMU increments from the first frame to each of the n frames (one bias):
    R0k (n, 3, 3), P0k (n, 3) m, V0k (n, 3) m/s (GTSAM's ΔR, ΔP, ΔV), and the n − 1
    per-interval ``PreintegratedImuMeasurements`` (the refinement's factors)."""

    R0k: np.ndarray
    P0k: np.ndarray
    V0k: np.ndarray
    pims: list


@dataclass
class _Tracks:
    """The kept observations (m of them): frame (m,) and track (m,) indices, xy (m, 2)
    normalized and uv (m, 2) px; n_tracks tracks over n_frames frames. by_track
    (n_tracks, m) and by_frame (n_frames, m): sparse 0/1 matrices that sum per track / frame."""

    frame: np.ndarray
    track: np.ndarray
    xy: np.ndarray
    uv: np.ndarray
    n_tracks: int
    n_frames: int
    by_track: csr_array = field(init=False)
    by_frame: csr_array = field(init=False)

    def __post_init__(self) -> None:
        m = np.arange(len(self.frame))
        ones = np.ones(len(self.frame))
        self.by_track = csr_array((ones, (self.track, m)), shape=(self.n_tracks, len(m)))
        self.by_frame = csr_array((ones, (self.frame, m)), shape=(self.n_frames, len(m)))


@dataclass(frozen=True)
class _ClosedForm:
    """Steps 1–3's solution, in the first frame's IMU frame ``I0``: frame stamps t_ns (n,),
    the IMU increments, the kept tracks, IMU positions pos (n, 3) m and velocities vel (n, 3)
    m/s, gravity g0 (3,) m/s², features (n_tracks, 3) m (metric), gyro_bias (3,) rad/s."""

    t_ns: np.ndarray
    inc: _Imu
    tracks: _Tracks
    pos: np.ndarray
    vel: np.ndarray
    g0: np.ndarray
    features: np.ndarray
    gyro_bias: np.ndarray

    def summary(self, gravity_refined_src: np.ndarray) -> dict:
        """Gyro bias [rad/s], last speed [m/s] and gravity's angle to the refined one [deg]."""
        return {
            "gyro_bias": self.gyro_bias.tolist(),
            "speed_m_s": float(np.linalg.norm(self.vel[-1])),
            "gravity_to_refined_deg": _angle_deg(-self.inc.R0k[-1].T @ self.g0, gravity_refined_src),
        }


@dataclass(frozen=True)
class _Rig:
    """The camera: K (3, 3) px pinhole of the tracks' uv, R_src_cam (3, 3), p_src_cam (3,) m."""

    K: np.ndarray
    R_src_cam: np.ndarray
    p_src_cam: np.ndarray


def align(
    frames: Sequence[FrameObservations],
    imu: ImuSamples,
    noise: NoiseDensities,
    K: np.ndarray,
    R_src_cam: np.ndarray,
    p_src_cam: np.ndarray,
    params: AlignmentParams | None = None,
    gravity: float = GRAVITY,
) -> Alignment:
    """Align the window ``frames`` (front-end output, time order) with ``imu`` (frame ``src``).

    noise: the densities the back end integrates with. K: (3, 3) px, the pinhole of ``uv``.
    R_src_cam, p_src_cam: the camera in ``src`` (m). Raises ``AlignmentFailed`` with the reason.
    """
    p = params or AlignmentParams()
    t_ns = np.array([f.t_ns for f in frames], dtype=np.int64)
    if np.any(np.diff(t_ns) <= 0):
        raise AlignmentFailed("frame stamps not increasing")
    used = _spaced(t_ns, p.frame_interval_s)
    frames, t_ns = [frames[k] for k in used], t_ns[used]
    if len(frames) < p.min_frames:
        raise AlignmentFailed(
            f"{len(frames)} frames {p.frame_interval_s:g} s apart in the window, fewer than {p.min_frames}"
        )
    if imu.t_ns[0] > t_ns[0] or imu.t_ns[-1] < t_ns[-1]:
        raise AlignmentFailed("the IMU does not cover the window's frames")
    t = (t_ns - t_ns[0]) * 1e-9
    pim_params = imu_params(noise, integration_sigma=1e-4, gravity=gravity)
    tracks = _tracks(frames, p)
    _check_translation(frames, p)

    gyro_bias = _gyro_bias(imu, t_ns, pim_params, frames, R_src_cam, p.min_tracks, p.pixel_sigma / K[0, 0])
    try:
        inc = _increments(imu, t_ns, pim_params, gyro_bias)
        rays, tracks = _with_parallax(_rays(inc.R0k, tracks, R_src_cam), tracks, p)
        centres, features = _sfm(rays, tracks)
        v0, g0, scale = _linear_alignment(t, inc, centres, p_src_cam, gravity)
        pos = scale * centres - inc.R0k @ p_src_cam
        vel = v0 + t[:, None] * g0 + inc.V0k
        closed = _ClosedForm(t_ns, inc, tracks, pos, vel, g0, scale * features, gyro_bias)
        return _refine(closed, _Rig(np.asarray(K, dtype=float), R_src_cam, p_src_cam), p)
    except AlignmentFailed as err:
        err.gyro_bias = gyro_bias
        raise


def _spaced(t_ns: np.ndarray, interval_s: float) -> np.ndarray:
    """Indices of the frames at least ``interval_s`` apart, counted back from the last one."""
    keep = [t_ns.size - 1]
    for k in range(t_ns.size - 2, -1, -1):
        if t_ns[keep[-1]] - t_ns[k] >= interval_s * 1e9 - 1e6:  # 1 ms of stamp jitter
            keep.append(k)
    return np.array(keep[::-1])


def _increments(imu: ImuSamples, t_ns: np.ndarray, pim_params, gyro_bias: np.ndarray) -> _Imu:
    n = t_ns.size
    R0k = np.tile(np.eye(3), (n, 1, 1))
    P0k, V0k, pims = np.zeros((n, 3)), np.zeros((n, 3)), []
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), gyro_bias)
    # One preintegration per frame interval, composed into increments from the first frame.
    for k in range(n - 1):
        pim = preintegrate(pim_params, imu, int(t_ns[k]), int(t_ns[k + 1]), bias)
        pims.append(pim)
        P0k[k + 1] = P0k[k] + V0k[k] * pim.deltaTij() + R0k[k] @ pim.deltaPij()
        V0k[k + 1] = V0k[k] + R0k[k] @ pim.deltaVij()
        R0k[k + 1] = R0k[k] @ pim.deltaRij().matrix()
    return _Imu(R0k, P0k, V0k, pims)


def _tracks(frames: Sequence[FrameObservations], p: AlignmentParams) -> _Tracks:
    ids = np.concatenate([f.track_ids for f in frames])
    frame = np.concatenate([np.full(len(f.track_ids), k) for k, f in enumerate(frames)])
    uniq, inverse, counts = np.unique(ids, return_inverse=True, return_counts=True)
    kept = counts >= p.min_track_frames
    if kept.sum() < p.min_tracks:
        raise AlignmentFailed(
            f"{kept.sum()} tracks seen in >= {p.min_track_frames} frames, fewer than {p.min_tracks}"
        )
    index = np.cumsum(kept) - 1
    sel = kept[inverse]
    xy = np.concatenate([f.xy for f in frames])[sel]
    uv = np.concatenate([f.uv for f in frames])[sel]
    return _Tracks(frame[sel], index[inverse[sel]], xy, uv, int(kept.sum()), len(frames))


def _pairs(n: int) -> list[tuple[int, int]]:
    """Frame pairs half a window apart, an eighth of a window from each other, and (first, last)."""
    half = n // 2
    return [(i, i + half) for i in range(0, n - half, max(n // 8, 1))] + [(0, n - 1)]


def _check_translation(frames: Sequence[FrameObservations], p: AlignmentParams) -> None:
    best = 0.0
    for i, j in _pairs(len(frames)):
        common, a, b = np.intersect1d(frames[i].track_ids, frames[j].track_ids, return_indices=True)
        if common.size < p.min_tracks:
            continue
        H, _ = cv2.findHomography(frames[i].uv[a], frames[j].uv[b], 0)
        if H is None:
            continue
        mapped = np.c_[frames[i].uv[a], np.ones(common.size)] @ H.T
        residual = np.linalg.norm(mapped[:, :2] / mapped[:, 2:] - frames[j].uv[b], axis=1)
        best = max(best, float(np.median(residual)))
    if best < p.min_parallax_px:
        raise AlignmentFailed(
            f"too little parallax: a homography explains the tracks to {best:.2f} px (median), below "
            f"{p.min_parallax_px:g} px (standing still or turning on the spot)"
        )


def _rays(R0k: np.ndarray, tr: _Tracks, R_src_cam: np.ndarray) -> np.ndarray:
    """(m, 3) unit rays of the observations in ``I0`` (the source frame at the first frame)."""
    b = np.c_[tr.xy, np.ones(len(tr.xy))]
    rays = np.einsum("mij,jk,mk->mi", R0k[tr.frame], R_src_cam, b)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def _with_parallax(rays: np.ndarray, tr: _Tracks, p: AlignmentParams) -> tuple[np.ndarray, _Tracks]:
    """The rays and tracks whose first and last rays differ by ``min_parallax_deg``: without it
    a feature's depth is unknown (standing still, turning on the spot, or far away)."""
    order = np.lexsort((tr.frame, tr.track))
    starts = np.r_[0, np.flatnonzero(np.diff(tr.track[order])) + 1]
    first, last = order[starts], order[np.r_[starts[1:] - 1, order.size - 1]]
    cos = np.clip(np.sum(rays[first] * rays[last], axis=1), -1.0, 1.0)
    good = np.degrees(np.arccos(cos)) >= p.min_parallax_deg  # per track (gyro rotation removed)
    if good.sum() < p.min_tracks:
        raise AlignmentFailed(
            f"too little parallax: {good.sum()} tracks whose rays differ by >= {p.min_parallax_deg:g}° "
            f"with the gyro's rotation removed, fewer than {p.min_tracks}"
        )
    index = np.cumsum(good) - 1
    keep = good[tr.track]
    per_frame = np.bincount(tr.frame[keep], minlength=tr.n_frames)
    if per_frame.min() < _MIN_TRACKS_PER_FRAME:
        raise AlignmentFailed(
            f"frame {int(per_frame.argmin())} of the window keeps {per_frame.min()} tracks with parallax, "
            f"fewer than {_MIN_TRACKS_PER_FRAME}"
        )
    sub = _Tracks(
        tr.frame[keep], index[tr.track[keep]], tr.xy[keep], tr.uv[keep], int(good.sum()), tr.n_frames
    )
    return rays[keep], sub


def _sfm_form(rays: np.ndarray, tr: _Tracks, weight: np.ndarray):
    """The SfM quadratic form in the centres ``c_1..c_n−1`` (features eliminated).

    Returns M (3(n − 1), 3(n − 1)) and, to recover the features from the centres c (3n,),
    ``f_j = F[j] @ c`` with F (n_tracks, 3, 3n).
    """
    n = tr.n_frames
    Q = weight[:, None, None] * (np.eye(3) - rays[:, :, None] * rays[:, None, :])  # (m, 3, 3)
    # A ridge keeps a track whose rays are all parallel (no depth) from making Hff singular.
    Hff = _sum_by(tr.by_track, Q) + 1e-9 * np.eye(3)
    Hff_inv = np.linalg.inv(Hff)
    G = np.zeros((tr.n_tracks, 3, n, 3))
    G[tr.track, :, tr.frame, :] = Q  # one observation per (track, frame)
    G = G.reshape(tr.n_tracks, 3, 3 * n)
    F = Hff_inv @ G
    D = _sum_by(tr.by_frame, Q)
    M = np.zeros((3 * n, 3 * n))
    idx = np.arange(3 * n).reshape(n, 3)
    M[idx[:, :, None], idx[:, None, :]] = D
    M -= G.reshape(-1, 3 * n).T @ F.reshape(-1, 3 * n)  # Σ_j G_jᵀ Hff_j⁻¹ G_j
    return M[3:, 3:], F  # c_0 = 0 fixes the origin


def _sfm(rays: np.ndarray, tr: _Tracks) -> tuple[np.ndarray, np.ndarray]:
    """Camera centres (n, 3) and features (n_tracks, 3) in ``I0``, up to one scale (step 2)."""
    weight = np.ones(len(rays))
    for _ in range(2):
        M, F = _sfm_form(rays, tr, weight)
        c = np.r_[np.zeros(3), np.linalg.eigh(M)[1][:, 0]]
        f = F @ c
        centres = c.reshape(-1, 3)
        depth = np.sum(rays * (f[tr.track] - centres[tr.frame]), axis=1)
        if np.median(depth) < 0:  # the eigenvector's sign: features in front of the cameras
            centres, f, depth = -centres, -f, -depth
        # Second pass: residual per unit depth ≈ angle.
        weight = 1.0 / np.maximum(np.abs(depth), 0.05 * np.median(np.abs(depth))) ** 2
    return centres, f


def _gyro_bias(
    imu: ImuSamples, t_ns: np.ndarray, pim_params, frames, R_src_cam, min_tracks: int, threshold: float
) -> np.ndarray:
    """Gyro bias (3,) rad/s from the camera's rotations between frame pairs (step 1).

    For each of ``_pairs`` the essential matrix (normalized coordinates, inlier ``threshold``,
    at least ``min_tracks`` inliers) gives the camera's rotation, ``Log(ΔR_gyro(0)ᵀ R_camera)
    = J b`` the pair's bias; the median over pairs is returned.
    """
    n = t_ns.size
    zero = _increments(imu, t_ns, pim_params, np.zeros(3)).R0k
    # J_ij by finite differences: the rotations are linear in a small bias to first order.
    step = 1e-3
    shifted = [_increments(imu, t_ns, pim_params, step * e).R0k for e in np.eye(3)]
    solutions = []
    for i, j in _pairs(n):
        common, a, b = np.intersect1d(frames[i].track_ids, frames[j].track_ids, return_indices=True)
        if common.size < min_tracks:
            continue
        xa, xb = frames[i].xy[a], frames[j].xy[b]
        E, mask = cv2.findEssentialMat(xa, xb, np.eye(3), cv2.USAC_ACCURATE, 0.999, threshold)
        if E is None or E.shape != (3, 3):
            continue
        inliers, R_cj_ci, _, _ = cv2.recoverPose(E, xa, xb, np.eye(3), mask=mask)
        if inliers < min_tracks:
            continue
        R_vis = R_src_cam @ R_cj_ci.T @ R_src_cam.T  # source frame i → j, from the camera
        R_gyro = zero[i].T @ zero[j]
        J = np.column_stack([_log(R_gyro.T @ R[i].T @ R[j]) / step for R in shifted])
        solutions.append(np.linalg.solve(J, _log(R_gyro.T @ R_vis)))
    if not solutions:
        return np.zeros(3)
    bias = np.median(solutions, axis=0)
    # Beyond any MEMS part's turn-on spread the pairs disagree with the gyro for another
    # reason (too little translation for the essential matrix): leave it to the refinement.
    return bias if np.abs(bias).max() <= _MAX_GYRO_BIAS else np.zeros(3)


def _log(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def _linear_alignment(t: np.ndarray, inc: _Imu, centres: np.ndarray, p_src_cam: np.ndarray, gravity: float):
    """v_0 (3,) m/s, g_0 (3,) m/s² (pointing down) in ``I0`` and the scale s (step 3)."""
    lever = inc.R0k @ p_src_cam
    tk = t[1:, None, None]
    A = np.concatenate([-tk * np.eye(3), -0.5 * tk**2 * np.eye(3), centres[1:, :, None]], axis=2)
    y = inc.P0k[1:] + lever[1:] - lever[0]
    A, y = A.reshape(-1, 7), y.reshape(-1)
    x = _lstsq_on_sphere(A.T @ A, A.T @ y, np.arange(3, 6), gravity)
    s = float(x[6])
    if not s > 0:
        raise AlignmentFailed(f"the linear alignment gave scale {s:.3g} (not positive)")
    return x[:3], x[3:6], s


def _sum_by(indicator: csr_array, values: np.ndarray) -> np.ndarray:
    """Sums of ``values`` (m, ...) per row of the 0/1 ``indicator`` (k, m) → (k, ...)."""
    return (indicator @ values.reshape(len(values), -1)).reshape(-1, *values.shape[1:])


def _lstsq_on_sphere(H: np.ndarray, b: np.ndarray, gi: np.ndarray, radius: float) -> np.ndarray:
    """Minimize ``xᵀHx − 2bᵀx`` subject to ``|x[gi]| = radius`` (gravity's magnitude).

    Eliminating the other unknowns leaves ``gᵀSg − 2sᵀg``; its minimum on the sphere solves
    ``(S − μI) g = s`` with μ below S's smallest eigenvalue, where ``|g(μ)|`` grows
    monotonically: one root (the secular equation of a trust-region step).
    """
    ri = np.setdiff1d(np.arange(H.shape[0]), gi)
    Hrr, Hrg, Hgg = H[np.ix_(ri, ri)], H[np.ix_(ri, gi)], H[np.ix_(gi, gi)]
    try:
        sol = np.linalg.solve(Hrr, np.c_[Hrg, b[ri]])
    except np.linalg.LinAlgError:
        raise AlignmentFailed("the linear alignment is singular (no motion in the window)") from None
    S = Hgg - Hrg.T @ sol[:, :-1]
    s = b[gi] - Hrg.T @ sol[:, -1]
    lam, Qe = np.linalg.eigh(S)
    c = Qe.T @ s

    def excess(mu: float) -> float:
        return float(np.linalg.norm(c / (lam - mu))) - radius

    hi = lam[0] - 1e-12 * max(abs(lam[-1]), 1.0)
    if excess(hi) <= 0:  # the "hard case": s has no component along the smallest eigenvector
        g = Qe[:, 1:] @ (c[1:] / (lam[1:] - lam[0]))
        g = g + Qe[:, 0] * np.sqrt(max(radius**2 - g @ g, 0.0))
    else:
        lo = lam[0] - np.linalg.norm(s) / radius - 1e-12
        g = Qe @ (c / (lam - brentq(excess, lo, hi, xtol=1e-15, maxiter=200)))
    x = np.empty(H.shape[0])
    x[gi] = g
    x[ri] = sol[:, -1] - sol[:, :-1] @ g
    return x


def _level(R_world_src: np.ndarray) -> np.ndarray:
    """The yaw-only rotation taking ``R_world_src`` to ``initial_state``'s levelling convention."""
    R, _ = Rotation.align_vectors([_UP], [R_world_src.T @ _UP])
    return R.as_matrix() @ R_world_src.T


def _refine(closed: _ClosedForm, rig: _Rig, p: AlignmentParams) -> Alignment:
    """Step 4 from the closed form; the aligned state at the last frame."""
    t_ns, inc, tr, g0, gyro_bias = closed.t_ns, closed.inc, closed.tracks, closed.g0, closed.gyro_bias
    K, R_src_cam, p_src_cam = rig.K, rig.R_src_cam, rig.p_src_cam
    pos, vel, features = closed.pos, closed.vel, closed.features
    n = t_ns.size
    # World of the refinement: gravity along −Z, the origin and yaw of I0.
    R_w0 = Rotation.align_vectors([_UP], [-g0])[0].as_matrix()
    pos, vel, f_world = pos @ R_w0.T, vel @ R_w0.T, features @ R_w0.T
    Rk = R_w0 @ inc.R0k

    # Only observations consistent with the closed form (depth range, reprojection).
    R_wc = Rk[tr.frame] @ R_src_cam
    p_wc = pos[tr.frame] + Rk[tr.frame] @ p_src_cam
    pc = np.einsum("mji,mj->mi", R_wc, f_world[tr.track] - p_wc)
    in_range = (pc[:, 2] > p.min_depth_m) & (pc[:, 2] < p.max_depth_m)
    err = K[0, 0] * np.linalg.norm(pc[:, :2] / np.where(in_range, pc[:, 2], 1.0)[:, None] - tr.xy, axis=1)
    bad_track = np.zeros(tr.n_tracks, bool)
    bad_track[tr.track[~in_range]] = True
    ok = ~bad_track[tr.track] & (err < p.max_reproj_px)
    n_obs = np.bincount(tr.track[ok], minlength=tr.n_tracks)
    ok &= n_obs[tr.track] >= 3
    landmarks = np.flatnonzero(n_obs >= 3)
    if landmarks.size < p.min_tracks:
        raise AlignmentFailed(
            f"{landmarks.size} tracks consistent with the closed-form solution, fewer than {p.min_tracks}"
        )

    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    cal = gtsam.Cal3_S2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2])
    src_P_cam = pose3(R_src_cam, p_src_cam)
    for k in range(n):
        values.insert(X(k), pose3(Rk[k], pos[k]))
        values.insert(V(k), vel[k])
        if k:
            graph.add(gtsam.ImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(0), inc.pims[k - 1]))
    zero = gtsam.imuBias.ConstantBias()
    values.insert(B(0), gtsam.imuBias.ConstantBias(np.zeros(3), gyro_bias))
    sigmas = np.r_[[p.accel_bias_sigma] * 3, [p.gyro_bias_sigma] * 3]
    graph.add(gtsam.PriorFactorConstantBias(B(0), zero, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    # Gauge: position and yaw of the first frame are fixed, roll and pitch are left free
    # (1 rad σ about the level axes, 1e-4 rad about up; the tangent is in the body frame).
    up = Rk[0].T @ _UP
    cov = np.zeros((6, 6))
    cov[:3, :3] = np.eye(3) - (1.0 - 1e-8) * np.outer(up, up)
    cov[3:, 3:] = 1e-6 * np.eye(3)
    graph.add(gtsam.PriorFactorPose3(X(0), pose3(Rk[0], pos[0]), gtsam.noiseModel.Gaussian.Covariance(cov)))
    pixel = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(p.huber_k),
        gtsam.noiseModel.Isotropic.Sigma(2, p.pixel_sigma),
    )
    # A weak prior keeps a landmark that Levenberg–Marquardt moves behind a camera (where the
    # projection's Jacobian is zero) from making the system indeterminate, as in the back end.
    reach = p.landmark_prior_rel * np.linalg.norm(f_world - (pos[0] + Rk[0] @ p_src_cam), axis=1)
    for j in landmarks:
        values.insert(L(int(j)), f_world[j])
        prior = gtsam.noiseModel.Isotropic.Sigma(3, float(reach[j]))
        graph.add(gtsam.PriorFactorPoint3(L(int(j)), f_world[j], prior))
    for k, j, z in zip(tr.frame[ok], tr.track[ok], tr.uv[ok], strict=True):
        graph.add(gtsam.GenericProjectionFactorCal3_S2(z, pixel, X(int(k)), L(int(j)), cal, src_P_cam))

    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(100)
    try:
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()
        marginals = gtsam.Marginals(graph, result)
        cov_x = marginals.marginalCovariance(X(n - 1))
        cov_v = marginals.marginalCovariance(V(n - 1))
        cov_b = marginals.marginalCovariance(B(0))
    except RuntimeError as err:
        raise AlignmentFailed(f"refinement failed ({' '.join(str(err).split())[:120]})") from None

    poses = [result.atPose3(X(k)) for k in range(n)]
    R_last = poses[-1].rotation().matrix()
    C = _level(R_last)
    bias = result.atConstantBias(B(0))
    residuals = np.array(
        [
            gtsam.PinholeCameraCal3_S2(poses[int(k)].compose(src_P_cam), cal).project(
                result.atPoint3(L(int(j)))
            )
            - z
            for k, j, z in zip(tr.frame[ok], tr.track[ok], tr.uv[ok], strict=True)
        ]
    )
    aligned = Alignment(
        t_ns=int(t_ns[-1]),
        R_world_src=C @ R_last,
        v_world=C @ result.atVector(V(n - 1)),
        gyro_bias=bias.gyroscope(),
        accel_bias=bias.accelerometer(),
        up_src=R_last.T @ _UP,
        rotation_cov=cov_x[:3, :3],
        velocity_cov=C @ cov_v @ C.T,
        bias_sigma=np.sqrt(np.diag(cov_b)),
        t_window_ns=t_ns,
        p_window=np.array([C @ (q.translation() - poses[-1].translation()) for q in poses]),
        frames=n,
        tracks=int(landmarks.size),
        observations=int(ok.sum()),
        reprojection_rms_px=float(np.sqrt(np.mean(np.sum(residuals**2, axis=1)))),
        closed_form=closed.summary(R_last.T @ _UP),
    )
    speed = float(np.linalg.norm(aligned.v_world))
    if aligned.speed_sigma > p.max_speed_rel_sigma * speed:
        raise AlignmentFailed(
            f"metric scale not observable: speed {speed:.2f} ± {aligned.speed_sigma:.2f} m/s "
            "(too little acceleration in the window)"
        )
    return aligned


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
