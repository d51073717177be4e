"""One VIO (or dead-reckoning) run over a ``Sequence`` with a chosen IMU source.

``run_vio``: initialization at the first camera frame after ``init_window_s`` of IMU data,
then every frame through the front end; keyframes (the front end's, or an IMU-only one after
``max_keyframe_interval_s`` without) go to the back end. Initialization (``RunResult.init``,
``method``):

- ``"stationary"``: the IMU is still *and* the window's frames show no feature motion
  (``backend.zupt_flow_px``): gravity and gyro bias from the window's means, velocity zero.
- ``"visual-inertial"``: moving, and ``vimu.vio.vialign.align`` over the frames of the last
  ``align_window_s`` before the first keyframe recovered velocity, gravity, scale and biases;
  the back end starts from them with the alignment's covariances.
- ``"moving-fallback"``: moving and the alignment failed (or is off): gravity from the mean
  specific force, zero biases and velocity under a loose prior; the warning says why.

``run_dead_reckoning``: the stationary initialization, then IMU-only integration (no camera).

Both return body poses (``T_world_body = T_world_src ∘ T_src_body``), because ground truth
is of the body frame; the source-frame trajectory is kept as well.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory, Sequence
from vimu.vio.backend import BackendParams, InitialPrior, KeyframeState, VioBackend
from vimu.vio.deadreckon import InitialState, dead_reckon, initial_state
from vimu.vio.frontend import FrameObservations, FrontEnd, FrontEndParams
from vimu.vio.imu_source import ImuSource
from vimu.vio.vialign import AlignmentFailed, AlignmentParams, align


@dataclass
class RunResult:
    """trajectory: body poses in world (what ``trajectory.tum`` holds); trajectory_src: the
    IMU source's poses; timing: per-module wall-clock seconds and the real-time factor;
    stats: counters from the front and back end; init: the initialization used."""

    trajectory: PoseTrajectory
    trajectory_src: PoseTrajectory
    timing: dict
    stats: dict = field(default_factory=dict)
    init: dict = field(default_factory=dict)
    mode: str = "vio"


def _to_body(traj_src: PoseTrajectory, source: ImuSource) -> PoseTrajectory:
    R_src_body = source.R_body_src.T
    p_src_body = -R_src_body @ source.p_body_src
    out = traj_src.then(R_src_body, p_src_body, "body")
    return out


def _trajectory(states: list[KeyframeState], frame: str) -> PoseTrajectory:
    t = np.array([s.t_ns for s in states], dtype=np.int64)
    p = np.array([s.p_world_src for s in states])
    q = Rotation.from_matrix(np.array([s.R_world_src for s in states])).as_quat()
    return PoseTrajectory(t, p, q, "world", frame)


def _process(fe: FrontEnd, cam, i: int, image_filter, timing: dict) -> FrameObservations:
    """Load frame ``i`` of ``cam`` (filtered) and run the front end on it; adds to ``timing``."""
    tic = time.perf_counter()
    image = cam.image(int(i))
    if image_filter is not None:
        image = image_filter(int(i), image)
    toc = time.perf_counter()
    obs = fe.process(int(cam.t_ns[i]), image)
    timing["image_load"] += toc - tic
    timing["frontend"] += time.perf_counter() - toc
    return obs


def _track(fe: FrontEnd, cam, frames: np.ndarray, image_filter, timing: dict) -> list[FrameObservations]:
    """Run the front end over ``frames`` (indices into ``cam``)."""
    return [_process(fe, cam, i, image_filter, timing) for i in frames]


def _flow(window: list[FrameObservations]) -> float | None:
    """80th percentile of feature motion across the window's frames, px.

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


def _span(
    seq_t: np.ndarray, source: ImuSource, init_window_s: float, start_s: float, duration_s: float | None
):
    imu_t = source.samples.t_ns
    t_first = max(int(imu_t[0] + init_window_s * 1e9), int(seq_t[0] + start_s * 1e9))
    t_last = int(imu_t[-1])
    if duration_s is not None:
        t_last = min(t_last, t_first + int(duration_s * 1e9))
    return t_first, t_last


def run_vio(
    seq: Sequence,
    source: ImuSource,
    camera: str = "cam0",
    *,
    frontend: FrontEndParams | None = None,
    backend: BackendParams | None = None,
    init_window_s: float = 1.0,
    start_s: float = 0.0,
    duration_s: float | None = None,
    max_keyframe_interval_s: float = 0.5,
    progress: bool = True,
    image_filter=None,
    align_window_s: float | None = 2.0,
    alignment_params: AlignmentParams | None = None,
) -> RunResult:
    """Monocular VIO over ``seq``'s ``camera`` with ``source``.

    image_filter: optional ``(index, image) -> image`` applied before the front end (tests use
    it to black out frames). align_window_s: s of frames before the first keyframe the
    visual–inertial alignment of a moving start uses (clipped to the IMU's start; None: no
    alignment, the moving fallback); alignment_params: its acceptance tests.
    """
    model = seq.require_camera_model(camera)
    cam = seq.cameras[camera]
    t_first, t_last = _span(cam.t_ns, source, init_window_s, start_s, duration_s)
    frames = np.flatnonzero((cam.t_ns >= t_first) & (cam.t_ns <= t_last))
    if frames.size < 2:
        raise VimuError("fewer than 2 camera frames inside the IMU source's span", source=camera)
    fe = FrontEnd(model, frontend)
    R_src_cam, p_src_cam = source.camera_in_source(model.R_body_cam, model.p_body_cam)
    be = VioBackend(source.samples, source.noise, fe.K_undistorted.K, R_src_cam, p_src_cam, backend)
    t0 = int(cam.t_ns[frames[0]])
    timing = {"image_load": 0.0, "frontend": 0.0, "backend": 0.0, "alignment": 0.0}
    init = initial_state(source.samples, t0, init_window_s, be.params.gravity)
    # At constant velocity the IMU is as quiet as at rest: the images of the window decide.
    pre = np.flatnonzero((cam.t_ns >= t0 - int(init_window_s * 1e9)) & (cam.t_ns < t0))
    window = _track(fe, cam, np.r_[pre, frames[0]], image_filter, timing)
    flow = _flow(window[:-1])
    if init.stationary and flow is not None and flow > be.params.zupt_flow_px:
        init = init.moving()
    state = KeyframeState(t0, init.R_world_src, np.zeros(3), np.zeros(3), init.accel_bias, init.gyro_bias)
    prior, method, alignment = None, "stationary", {}
    if not init.stationary:
        moving = f"{source.name}: the vehicle moves during initialization (image flow {_px(flow)})"
        if align_window_s is not None and align_window_s > init_window_s:
            # More frames than the stillness test tracked: track them afresh (a front end only
            # goes forward in time) and carry on with that front end.
            fe = FrontEnd(model, frontend)
            t_start = max(t0 - int(align_window_s * 1e9), int(source.samples.t_ns[0]))
            earlier = np.flatnonzero((cam.t_ns >= t_start) & (cam.t_ns <= t0))
            window = _track(fe, cam, earlier, image_filter, timing)
        tic = time.perf_counter()
        try:
            if align_window_s is None:
                raise AlignmentFailed("it is off (align_window_s=None)")
            al = align(
                [w for w in window if w.t_ns >= t0 - int(align_window_s * 1e9)],
                source.samples,
                be.noise_used,
                fe.K_undistorted.K,
                R_src_cam,
                p_src_cam,
                alignment_params,
                be.params.gravity,
            )
        except AlignmentFailed as err:
            method, alignment = "moving-fallback", {"failed": str(err)}
            warnings.warn(
                f"{moving} and the visual-inertial alignment failed: {err}. Velocity starts unknown "
                "under a loose prior and biases at zero; expect a worse start (docs/vio.md)",
                stacklevel=2,
            )
        else:
            method, alignment = "visual-inertial", al.as_dict()
            init = InitialState(
                al.R_world_src,
                al.gyro_bias,
                al.accel_bias,
                al.up_src,
                False,
                (int(al.t_window_ns[0]), t0),
            )
            state = KeyframeState(t0, al.R_world_src, np.zeros(3), al.v_world, al.accel_bias, al.gyro_bias)
            prior = InitialPrior(al.rotation_cov, al.velocity_cov, al.bias_sigma)
            warnings.warn(
                f"{moving}: initialized by visual-inertial alignment over {al.frames} frames, speed "
                f"{np.linalg.norm(al.v_world):.2f} ± {al.speed_sigma:.2f} m/s, gravity ± "
                f"{np.degrees(al.tilt_sigma):.1f}° (docs/vio.md)",
                stacklevel=2,
            )
        timing["alignment"] = time.perf_counter() - tic
    be.initialize(t0, state, stationary=init.stationary, prior=prior)
    last_kf = t0
    wall = time.perf_counter()
    # The first frame went through the front end with the initialization window: tracks start there.
    for i in tqdm(frames[1:], desc=f"vio {source.name}", unit="frame", disable=not progress):
        obs = _process(fe, cam, i, image_filter, timing)
        tac = time.perf_counter()
        t = int(cam.t_ns[i])
        if obs.is_keyframe or (t - last_kf) >= max_keyframe_interval_s * 1e9:
            be.add_keyframe(t, obs.track_ids, obs.uv)
            last_kf = t
        timing["backend"] += time.perf_counter() - tac
    total = time.perf_counter() - wall
    traj_src = _trajectory(be.states, source.frame)
    duration = (int(cam.t_ns[frames[-1]]) - t0) * 1e-9
    processing = timing["frontend"] + timing["backend"]
    timing.update({f"backend.{k}": v for k, v in be.timing.items()})
    timing.update(
        {
            "total_s": total,
            "sequence_s": duration,
            "frames": int(frames.size),
            "keyframes": be.stats["keyframes"],
            "realtime_factor_vio": duration / processing if processing > 0 else None,
            "realtime_factor_total": duration / total if total > 0 else None,
            "note": "realtime_factor_vio = sequence_s / (frontend + backend); _total adds image loading",
        }
    )
    stats = dict(be.stats)
    stats["noise_inflation"] = be.params.noise_inflation
    stats["noise_source"] = source.noise.__dict__
    stats["noise_used"] = be.noise_used.__dict__
    stats["final_gyro_bias"] = be.states[-1].gyro_bias.tolist()
    stats["final_accel_bias"] = be.states[-1].accel_bias.tolist()
    return RunResult(
        _to_body(traj_src, source),
        traj_src,
        timing,
        stats,
        {"method": method, **init.as_dict(), "window_image_flow_px": flow, "alignment": alignment},
        "vio",
    )


def run_dead_reckoning(
    seq_start_ns: int,
    source: ImuSource,
    *,
    init_window_s: float = 1.0,
    start_s: float = 0.0,
    duration_s: float | None = None,
    out_rate_hz: float = 20.0,
) -> RunResult:
    """IMU-only navigation from a stationary start (position 0, velocity 0, yaw 0)."""
    t_first, t_last = _span(np.array([seq_start_ns]), source, init_window_s, start_s, duration_s)
    wall = time.perf_counter()
    init = initial_state(source.samples, t_first, init_window_s)
    samples = source.samples.slice(source.samples.t_ns <= t_last)
    traj_src, _ = dead_reckon(
        samples,
        t_first,
        init.R_world_src,
        np.zeros(3),
        np.zeros(3),
        init.gyro_bias,
        init.accel_bias,
        out_rate_hz=out_rate_hz,
    )
    total = time.perf_counter() - wall
    timing = {
        "dead_reckoning": total,
        "total_s": total,
        "sequence_s": traj_src.duration_s,
        "realtime_factor_total": traj_src.duration_s / total if total > 0 else None,
    }
    return RunResult(_to_body(traj_src, source), traj_src, timing, {}, init.as_dict(), "dead_reckoning")
