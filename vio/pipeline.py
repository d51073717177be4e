"""One VIO (or dead-reckoning) run over a ``Sequence`` with a chosen IMU source.

``run_vio``: initialization (``vimu.vio.initializer.initialize``: still, aligned, or the
moving fallback) at the first camera frame after ``init_window_s`` of IMU data, then every
frame through the front end; keyframes (the front end's, or an IMU-only one after
``max_keyframe_interval_s`` without) go to the back end. When the camera stops constraining
the back end (``ReinitPolicy``), the visual part is rebuilt from the recent frames
(``vimu.vio.initializer.reinitialize``), counted in ``RunResult.reinitializations``. The run's
``VisionHealth`` says how much of it the camera supported; a run that is not ``vio`` warns
(``VisionHealthWarning``).

``run_dead_reckoning``: the stationary initialization, then IMU-only integration (no camera).

Both return body poses (``T_world_body = T_world_src ∘ T_src_body``), because ground truth
is of the body frame; the source-frame trajectory is kept as well.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory, Sequence
from vimu.vio.backend import BackendParams, KeyframeState, VioBackend
from vimu.vio.deadreckon import dead_reckon, initial_state
from vimu.vio.frontend import FrameObservations, FrontEnd, FrontEndParams
from vimu.vio.health import HealthThresholds, VisionHealth, VisionHealthWarning
from vimu.vio.imu_source import ImuSource
from vimu.vio.initializer import Reinitialization, ReinitPolicy, Rig, initialize, reinitialize
from vimu.vio.prefetch import default_depth, prefetch
from vimu.vio.timeoffset import TimeOffsetEstimator
from vimu.vio.vialign import AlignmentParams

DEFAULT_REINIT = ReinitPolicy()


@dataclass
class RunResult:
    """trajectory: body poses in world (what ``trajectory.tum`` holds); trajectory_src: the
    IMU source's poses; timing: per-module wall-clock seconds and the real-time factor;
    stats: counters from the front and back end; init: the initialization used; vision: how
    much of the run the camera supported (None for dead reckoning, which has no camera);
    keyframes: the back end's per-keyframe records (``VioBackend.keyframe_records``)."""

    trajectory: PoseTrajectory
    trajectory_src: PoseTrajectory
    timing: dict
    stats: dict = field(default_factory=dict)
    init: dict = field(default_factory=dict)
    mode: str = "vio"
    vision: VisionHealth | None = None
    keyframes: dict = field(default_factory=dict)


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


def _frames(cam, frames: np.ndarray, timing: dict):
    """(index, image) for ``frames`` of ``cam``, decoded a few frames ahead on a second thread
    unless ``VIMU_DECODE_AHEAD`` is 0 (``vimu.vio.prefetch``); ``timing``: the main thread's
    wait, the decoder's own seconds and the look-ahead used."""
    timing["decode_ahead"] = depth = default_depth()
    stream = prefetch(cam.image, frames, depth=depth, source=cam.name)
    try:
        while True:
            tic = time.perf_counter()
            item = next(stream, None)
            timing["image_load"] += time.perf_counter() - tic
            if item is None:
                return
            timing["image_decode"] += item[2]
            yield item[0], item[1]
    finally:
        stream.close()


def _process(fe: FrontEnd, cam, i: int, image: np.ndarray, image_filter, timing: dict) -> FrameObservations:
    """Run the front end on frame ``i`` of ``cam`` (``image``, filtered); adds to ``timing``."""
    tic = time.perf_counter()
    if image_filter is not None:
        image = image_filter(int(i), image)
    toc = time.perf_counter()
    obs = fe.process(int(cam.t_ns[i]), image)
    timing["image_load"] += toc - tic
    timing["frontend"] += time.perf_counter() - toc
    return obs


def _track(fe: FrontEnd, cam, frames: np.ndarray, image_filter, timing: dict) -> list[FrameObservations]:
    """Run the front end over ``frames`` (indices into ``cam``)."""
    return [_process(fe, cam, i, image, image_filter, timing) for i, image in _frames(cam, frames, timing)]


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
    reinit: ReinitPolicy | None = DEFAULT_REINIT,
    health: HealthThresholds | None = None,
) -> RunResult:
    """Monocular VIO over ``seq``'s ``camera`` with ``source``.

    image_filter: optional ``(index, image) -> image`` applied before the front end (tests use
    it to black out frames). align_window_s: s of frames before the first keyframe the
    visual–inertial alignment of a moving start uses (clipped to the IMU's start; None: no
    alignment, the moving fallback); alignment_params: its acceptance tests. reinit: when the
    visual part is rebuilt (None: never). health: the vision-health thresholds.
    """
    model = seq.require_camera_model(camera)
    cam = seq.cameras[camera]
    if cam.time_offset_s:  # frame stamps onto the IMU (body) clock: t_body = t_cam + offset
        shift = np.int64(round(cam.time_offset_s * 1e9))
        cam = replace(cam, t_ns=cam.t_ns + shift, time_offset_s=0.0)
    t_first, t_last = _span(cam.t_ns, source, init_window_s, start_s, duration_s)
    frames = np.flatnonzero((cam.t_ns >= t_first) & (cam.t_ns <= t_last))
    if frames.size < 2:
        raise VimuError("fewer than 2 camera frames inside the IMU source's span", source=camera)
    fe = FrontEnd(model, frontend)
    R_src_cam, p_src_cam = source.camera_in_source(model.R_body_cam, model.p_body_cam)
    be = VioBackend(
        source.samples, source.noise, fe.K_undistorted.K, R_src_cam, p_src_cam, backend, source.noise_schedule
    )
    rig = Rig(fe.K_undistorted.K, R_src_cam, p_src_cam, source.samples, be.noise_used, be.params.gravity)
    t0 = int(cam.t_ns[frames[0]])
    timing = {"image_load": 0.0, "image_decode": 0.0, "frontend": 0.0, "backend": 0.0, "alignment": 0.0}
    pre = np.flatnonzero((cam.t_ns >= t0 - int(init_window_s * 1e9)) & (cam.t_ns < t0))
    window = _track(fe, cam, np.r_[pre, frames[0]], image_filter, timing)

    def track_from(t_start_ns: int) -> list[FrameObservations]:
        # A front end only goes forward in time: a fresh one, which the run then carries on with.
        nonlocal fe
        fe = FrontEnd(model, frontend)
        earlier = np.flatnonzero((cam.t_ns >= t_start_ns) & (cam.t_ns <= t0))
        return _track(fe, cam, earlier, image_filter, timing)

    tic, tracked = time.perf_counter(), timing["frontend"] + timing["image_load"]
    init = initialize(
        t0,
        window,
        rig,
        init_window_s=init_window_s,
        align_window_s=align_window_s,
        zupt_flow_px=be.params.zupt_flow_px,
        track_from=track_from,
        alignment_params=alignment_params,
        max_time_offset_s=be.params.max_time_offset_s if be.params.estimate_time_offset else None,
        name=source.name,
    )
    if init.method != "stationary":  # the alignment's own seconds, without its re-tracking
        retracked = timing["frontend"] + timing["image_load"] - tracked
        timing["alignment"] = time.perf_counter() - tic - retracked
    if init.message:
        warnings.warn(init.message, stacklevel=2)
    be.initialize(init.t_ns, init.state, stationary=init.stationary, prior=init.prior)
    # The camera's clock against the IMU's, from the camera's and the gyro's rotations.
    clock = None
    if be.params.estimate_time_offset:
        # A moving start may have estimated it from the alignment window already.
        offset_s = init.time_offset_s or 0.0
        clock = TimeOffsetEstimator(
            source.samples, R_src_cam, max_offset_s=be.params.max_time_offset_s, offset_s=offset_s
        )
    reinits: list[Reinitialization] = []
    resets, rebuilt_at, landmarks_at = 0, t0, 0
    last_kf = t0
    wall = time.perf_counter()
    # The first frame went through the front end with the initialization window: tracks start there.
    images = _frames(cam, frames[1:], timing)
    for i, image in tqdm(
        images, desc=f"vio {source.name}", unit="frame", total=frames.size - 1, disable=not progress
    ):
        obs = _process(fe, cam, i, image, image_filter, timing)
        tac = time.perf_counter()
        t = int(cam.t_ns[i])
        if clock is not None:
            clock.add_frame(t, obs.track_ids, obs.xy)
            if clock.history:  # the clock is known: the graph may calibrate the camera now
                be.free_calibration()
        if obs.is_keyframe or (t - last_kf) >= max_keyframe_interval_s * 1e9:
            # The keyframe on the IMU clock (never before the previous one: the estimate moves).
            t_imu = t if clock is None else max(t + clock.offset_ns, be.t_ns[-1] + 1_000_000)
            state = be.add_keyframe(t_imu, obs.track_ids, obs.uv)
            last_kf = t
            if be.stats["smoother_resets"] > resets:
                # The reset dropped the landmarks and anchored a new smoother: a rebuild already.
                resets, rebuilt_at, landmarks_at = be.stats["smoother_resets"], t, be.stats["landmarks"]
            # Rebuilding needs something to rebuild from: tracks in the current frame, and a
            # visual part that had its chance since the last rebuild.
            elif (
                reinit is not None
                and len(obs.track_ids) >= reinit.min_tracks
                and reinit.may_trigger((t - rebuilt_at) * 1e-9, be.stats["landmarks"] - landmarks_at)
            ):
                imu_only_s = min(be.imu_only_s, (t - rebuilt_at) * 1e-9)
                reason = reinit.reason(imu_only_s, be.stats["landmarks"] > 0, state)
                if reason is not None:
                    record = reinitialize(reason, state)
                    be.restart(record.state)
                    reinits.append(record)
                    rebuilt_at, landmarks_at = t, be.stats["landmarks"]
        timing["backend"] += time.perf_counter() - tac
    total = time.perf_counter() - wall
    duration = (int(cam.t_ns[frames[-1]]) - t0) * 1e-9
    _finish_timing(timing, be, total, duration, int(frames.size))
    stats = _stats(be, source, reinits, clock)
    records = be.keyframe_records()
    vision = VisionHealth.from_keyframes(
        **records,
        reinitializations=len(reinits),
        smoother_resets=be.stats["smoother_resets"],
        thresholds=health,
    )
    if vision.status != "vio":
        warnings.warn(
            f"{source.name}: {vision.summary()} — not a visual-inertial track throughout (docs/vio.md)",
            VisionHealthWarning,
            stacklevel=2,
        )
    traj_src = _trajectory(be.states, source.frame)
    body = _to_body(traj_src, source)
    return RunResult(body, traj_src, timing, stats, init.as_dict(), "vio", vision, records)


def _finish_timing(timing: dict, be: VioBackend, total_s: float, sequence_s: float, frames: int) -> None:
    """Add the back end's own seconds, the totals and the real-time factors to ``timing``."""
    processing = timing["frontend"] + timing["backend"]
    timing.update({f"backend.{k}": v for k, v in be.timing.items()})
    timing.update(
        {
            "total_s": total_s,
            "sequence_s": sequence_s,
            "frames": frames,
            "keyframes": be.stats["keyframes"],
            "realtime_factor_vio": sequence_s / processing if processing > 0 else None,
            "realtime_factor_total": sequence_s / total_s if total_s > 0 else None,
            "note": "realtime_factor_vio = sequence_s / (frontend + backend); _total adds waiting for "
            "images (image_load; decoded decode_ahead frames ahead on a second thread, or on the main "
            "thread when it is 0; image_decode s of it)",
        }
    )


def _stats(
    be: VioBackend,
    source: ImuSource,
    reinits: list[Reinitialization],
    clock: TimeOffsetEstimator | None,
) -> dict:
    """The run's counters (``run.json``'s ``stats``): the back end's, the re-initializations,
    the camera clock estimate, the noise used and the final biases."""
    stats = dict(be.stats)
    stats["reinitializations"] = [r.as_dict() for r in reinits]
    if clock is not None:
        stats["time_offset"] = {
            "estimated_s": clock.offset_s,
            "history": [{"t_ns": t, "offset_s": o} for t, o in clock.history],
        }
    stats["noise_inflation"] = be.params.noise_inflation
    stats["noise_source"] = source.noise.__dict__
    stats["noise_used"] = be.noise_used.__dict__
    stats["final_gyro_bias"] = be.states[-1].gyro_bias.tolist()
    stats["final_accel_bias"] = be.states[-1].accel_bias.tolist()
    return stats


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
