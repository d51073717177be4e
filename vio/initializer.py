"""Where the VIO starts, and how it starts again: typed records, no side effects.

``initialize`` decides the first keyframe's state (``Initialization.method``):

- ``"stationary"``: the IMU is still *and* the window's frames show no feature motion
  (``backend.zupt_flow_px``): gravity and gyro bias from the window's means, velocity zero.
- ``"visual-inertial"``: moving, and ``vimu.vio.vialign.align`` over the frames of the last
  ``align_window_s`` recovered velocity, gravity, scale and biases; the back end starts from
  them with the alignment's covariances.
- ``"moving-fallback"``: moving and the alignment failed (or is off): gravity from the mean
  specific force, velocity under a loose prior, the accelerometer bias at zero and the gyro
  bias at zero or, when the alignment got that far, the one its camera rotations measured
  (under the back end's loose moving-start prior either way).

``ReinitPolicy`` and ``reinitialize`` are VINS-Mono's failure detection and recovery: when the
camera stopped constraining the back end (no visual factors for ``max_imu_only_s``, or a speed
or bias the vehicle cannot have), the visual part is rebuilt from the
current frames while the IMU state is kept: the back end restarts its smoother at the newest
keyframe with the old smoother's marginal covariances as priors (``VioBackend.restart``) and
drops every track and landmark, so new landmarks come only from frames after the failure,
with gates that still remember how long the pose went without a visual update. (Aligning the
recent frames with the IMU again, as the first initialization does, was tried: after such a
restart iSAM2 reported the next keyframes indeterminate — 2 smoother resets in 15 s of the
hallway, seed 0 — for a cause not found yet; keeping the IMU state has none.) A smoother
reset rebuilds the visual part by itself and is counted as a reset only. After any rebuild the
next one waits until the new visual part had its chance (``ReinitPolicy.may_trigger``).

Both return records (``Initialization``, ``Reinitialization``); the pipeline reports them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from vimu.core.types import ImuSamples, NoiseDensities
from vimu.vio.backend import InitialPrior, KeyframeState
from vimu.vio.deadreckon import InitialState, initial_state
from vimu.vio.frontend import FrameObservations
from vimu.vio.timeoffset import TimeOffsetEstimator
from vimu.vio.vialign import AlignmentFailed, AlignmentParams, align


@dataclass(frozen=True)
class Rig:
    """What the alignment needs of the camera and IMU: K (3, 3) px (undistorted pinhole),
    R_src_cam (3, 3), p_src_cam (3,) m, the IMU samples (frame ``src``), the densities the
    back end integrates with, and gravity [m/s²]."""

    K: np.ndarray
    R_src_cam: np.ndarray
    p_src_cam: np.ndarray
    imu: ImuSamples
    noise: NoiseDensities
    gravity: float


@dataclass(frozen=True)
class Initialization:
    """The first keyframe's state and how it was found.

    state: the state at ``t_ns`` (position 0). prior: the alignment's covariances (None: the
    back end's fixed sigmas). imu: the IMU window's stillness test and means. image_flow_px:
    80th percentile of the window's feature motion (None: too few tracks). alignment: the
    alignment's summary, or ``{"failed": reason}``. message: why the start is not a still one
    (None when it is), for the user. time_offset_s: the camera clock's offset (``t_imu = t_cam +
    td``) estimated from the alignment window, which ``t_ns`` and the aligned frames are on
    (None: not estimated, ``t_ns`` on the camera clock).
    """

    method: str
    t_ns: int
    state: KeyframeState
    stationary: bool
    prior: InitialPrior | None
    imu: InitialState
    image_flow_px: float | None
    alignment: dict = field(default_factory=dict)
    message: str | None = None
    time_offset_s: float | None = None

    def as_dict(self) -> dict:
        return {
            "method": self.method,
            **self.imu.as_dict(),
            "window_image_flow_px": self.image_flow_px,
            "alignment": self.alignment,
            "time_offset_s": self.time_offset_s,
        }


def image_flow(window: Sequence[FrameObservations]) -> float | None:
    """80th percentile of feature motion between the window's first and last frame, px.

    None when fewer than two frames or ten common tracks (then the IMU alone decides).
    """
    if len(window) < 2:
        return None
    first, last = window[0], window[-1]
    common, a, b = np.intersect1d(first.track_ids, last.track_ids, return_indices=True)
    if common.size < 10:
        return None
    return float(np.percentile(np.linalg.norm(last.uv[b] - first.uv[a], axis=1), 80))


def _px(flow: float | None) -> str:
    return "unknown" if flow is None else f"{flow:.1f} px"


def initialize(
    t0: int,
    window: Sequence[FrameObservations],
    rig: Rig,
    *,
    init_window_s: float,
    align_window_s: float | None,
    zupt_flow_px: float,
    track_from: Callable[[int], list[FrameObservations]],
    alignment_params: AlignmentParams | None = None,
    max_time_offset_s: float | None = None,
    name: str = "imu",
) -> Initialization:
    """The initialization at ``t0`` (the first keyframe).

    window: the front end's frames of ``[t0 − init_window_s, t0]``, ``t0`` last. track_from:
    ``t_start_ns → frames of [t_start_ns, t0]`` tracked afresh (a front end only goes forward,
    and the alignment wants more frames than the stillness test); the caller carries on with
    the front end it used. max_time_offset_s: the camera clock's search range ± for a moving
    start (None: the clock is not estimated; ``AlignmentParams.clock_min_rotation_rad``).
    """
    params = alignment_params or AlignmentParams()
    imu = initial_state(rig.imu, t0, init_window_s, rig.gravity)
    # At constant velocity the IMU is as quiet as at rest: the images of the window decide.
    flow = image_flow(window[:-1])
    if imu.stationary and flow is not None and flow > zupt_flow_px:
        imu = imu.moving()
    state = KeyframeState(t0, imu.R_world_src, np.zeros(3), np.zeros(3), imu.accel_bias, imu.gyro_bias)
    if imu.stationary:
        return Initialization("stationary", t0, state, True, None, imu, flow)
    moving = f"{name}: the vehicle moves during initialization (image flow {_px(flow)})"
    offset_s, shift_ns = None, 0  # the camera clock from the window, and as a stamp shift
    try:
        if align_window_s is None:
            raise AlignmentFailed("it is off (align_window_s=None)")
        frames = list(window)
        if align_window_s > init_window_s:
            frames = track_from(max(t0 - int(align_window_s * 1e9), int(rig.imu.t_ns[0])))
        frames = [w for w in frames if w.t_ns >= t0 - int(align_window_s * 1e9)]
        if max_time_offset_s is not None and params.clock_min_rotation_rad is not None:
            offset_s = _window_clock(frames, rig, max_time_offset_s, params)
        if offset_s is not None:
            shift_ns = round(offset_s * 1e9)
            frames = [replace(w, t_ns=w.t_ns + shift_ns) for w in frames]
        al = align(frames, rig.imu, rig.noise, rig.K, rig.R_src_cam, rig.p_src_cam, params, rig.gravity)
    except AlignmentFailed as err:
        biases = "biases at zero"
        state = replace(state, t_ns=t0 + shift_ns)  # on the IMU clock when it was estimated
        if err.gyro_bias is not None:  # measured from the camera's rotations before the failure
            imu = replace(imu, gyro_bias=np.asarray(err.gyro_bias, dtype=float))
            state = replace(state, gyro_bias=imu.gyro_bias)
            biases = "the gyro bias from the window's camera rotations, the accelerometer's at zero"
        return Initialization(
            "moving-fallback",
            state.t_ns,
            state,
            False,
            None,
            imu,
            flow,
            {"failed": str(err)},
            f"{moving} and the visual-inertial alignment failed: {err}. Velocity starts unknown "
            f"under a loose prior, {biases}; expect a worse start (docs/vio.md)",
            offset_s,
        )
    imu = InitialState(
        al.R_world_src, al.gyro_bias, al.accel_bias, al.up_src, False, (int(al.t_window_ns[0]), t0)
    )
    state = KeyframeState(al.t_ns, al.R_world_src, np.zeros(3), al.v_world, al.accel_bias, al.gyro_bias)
    return Initialization(
        "visual-inertial",
        al.t_ns,
        state,
        False,
        InitialPrior(al.rotation_cov, al.velocity_cov, al.bias_sigma[3:]),
        imu,
        flow,
        al.as_dict(),
        f"{moving}: initialized by visual-inertial alignment over {al.frames} frames, speed "
        f"{np.linalg.norm(al.v_world):.2f} ± {al.speed_sigma:.2f} m/s, gravity ± "
        f"{np.degrees(al.tilt_sigma):.1f}°{_clock_note(offset_s)} (docs/vio.md)",
        offset_s,
    )


def _window_clock(
    frames: Sequence[FrameObservations], rig: Rig, max_offset_s: float, params: AlignmentParams
) -> float | None:
    """The camera clock's offset [s] from the window's fast-turning frame pairs and the gyro,
    once they add up to ``clock_min_rotation_rad``, if it is ``clock_min_sigmas`` of its σ from
    zero; None otherwise (too little rotation, no minimum in range, not significant)."""
    # Only the window's samples (and the search range around it): the estimator integrates
    # every sample it is given, and the run builds its own over the whole record.
    reach = int((max_offset_s + 0.1) * 1e9)
    t = rig.imu.t_ns
    near = (t >= frames[0].t_ns - reach) & (t <= frames[-1].t_ns + reach)
    clock = TimeOffsetEstimator(
        rig.imu.slice(near), rig.R_src_cam, max_offset_s, min_rotation_rad=params.clock_min_rotation_rad
    )
    for w in frames:
        clock.add_frame(w.t_ns, w.track_ids, w.xy)
    if not clock.history or abs(clock.offset_s) < params.clock_min_sigmas * clock.offset_sigma_s:
        return None
    return clock.offset_s


def _clock_note(offset_s: float | None) -> str:
    return "" if offset_s is None else f", camera clock {1e3 * offset_s:+.1f} ms from the window"


@dataclass(frozen=True)
class ReinitPolicy:
    """When the visual part is rebuilt. max_imu_only_s: s without visual factors.
    max_speed_m_s: a speed above this is implausible for the vehicle. max_gyro_bias_rad_s,
    max_accel_bias_m_s2: estimated biases beyond these are implausible for a MEMS part.
    cooldown_s: s after a rebuild (a re-initialization or a smoother reset, which drops the
    landmarks too) before the next may trigger. retry_s: s after a rebuild whose new visual
    part created no landmark before another may trigger (new landmarks need a few keyframes of
    parallax; rebuilding again before that only throws them away). min_tracks: front-end
    tracks the current frame needs (in a blackout there is nothing to rebuild from)."""

    max_imu_only_s: float = 1.0
    max_speed_m_s: float = 5.0
    max_gyro_bias_rad_s: float = 0.1
    max_accel_bias_m_s2: float = 1.0
    cooldown_s: float = 1.0
    retry_s: float = 5.0
    min_tracks: int = 20

    def may_trigger(self, since_rebuild_s: float, new_landmarks: int) -> bool:
        """Whether the visual part rebuilt ``since_rebuild_s`` ago, which has created
        ``new_landmarks`` since, had its chance."""
        if since_rebuild_s < self.cooldown_s:
            return False
        return new_landmarks > 0 or since_rebuild_s >= self.retry_s

    def reason(self, imu_only_s: float, had_landmarks: bool, state: KeyframeState) -> str | None:
        """Why the visual part must be rebuilt now (None: it need not). ``imu_only_s``: s
        without visual factors (counted from the last rebuild at most). ``had_landmarks``:
        whether the run ever created one (a still start followed by slow motion has none to
        lose; its first landmarks only wait for parallax)."""
        if had_landmarks and imu_only_s > self.max_imu_only_s:
            return f"no visual factors for {imu_only_s:.1f} s"
        speed = float(np.linalg.norm(state.v_world))
        if speed > self.max_speed_m_s:
            return f"implausible speed {speed:.1f} m/s"
        if np.abs(state.gyro_bias).max() > self.max_gyro_bias_rad_s:
            return f"implausible gyro bias {np.abs(state.gyro_bias).max():.3f} rad/s"
        if np.abs(state.accel_bias).max() > self.max_accel_bias_m_s2:
            return f"implausible accelerometer bias {np.abs(state.accel_bias).max():.2f} m/s²"
        return None


@dataclass(frozen=True)
class Reinitialization:
    """One rebuild of the visual part at ``t_ns``: why, and the IMU state the back end keeps
    (its newest keyframe, with the old smoother's marginal covariances as priors)."""

    t_ns: int
    reason: str
    state: KeyframeState

    def as_dict(self) -> dict:
        return {
            "t_ns": self.t_ns,
            "reason": self.reason,
            "speed_m_s": float(np.linalg.norm(self.state.v_world)),
        }


def reinitialize(reason: str, current: KeyframeState) -> Reinitialization:
    """The record of a rebuild from ``current`` (the back end's newest keyframe)."""
    return Reinitialization(current.t_ns, reason, current)
