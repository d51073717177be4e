"""Semi-synthetic sequences: a real recording's IMU streams, images rendered along its ground truth.

VIO can then be evaluated on real IMU noise, real clock jitter and gaps, with a camera whose
images are exactly consistent with the ground truth. For a MagPIE drive:

1. the raw IMUs and the Kalibr chain are kept as recorded (``imu1``..``imu5``, body = ``imu0``);
2. ``vimu.fusion.extrinsics.align_gt_imu`` on the reference IMU's corrected gyro gives the
   Tango clock offset (``t_imu = t_gt + offset``) and the rotation device → IMU ``R_imu_gt``,
   hence ``R_device_body = R_imu_gtᵀ R_imu_body`` (Kalibr's ``C_i_b`` for the second factor);
3. the ground truth becomes ``T_area_body(t) = T_area_device(t − offset) ∘ T_device_body`` on the
   body clock; the device → body lever arm is not observable from rates and is taken as zero
   (the README gives ~0.1 m), so positions carry that offset;
4. the building is unknown, so the images show a textured hall enclosing the path (walls 2.5 m
   beyond it, pillars and boxes kept 1 m off it, floor ``ROBOT_HEIGHT`` below the median body
   height), rendered at 20 Hz at ``T_area_body ∘ T_body_cam`` (poses interpolated: linear in
   position, slerp in rotation, across Tango dropouts of at most ``max_gap_s``);
5. only where the ground truth holds: a longer hole ends a segment, and each segment (at least
   ``min_segment_s`` long, within the span every IMU covers) is its own sequence with the real
   IMU samples of that span, untouched.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraStream, Sequence
from vimu.datasets.synth.render import Renderer
from vimu.datasets.synth.sequence import RenderedFrames, Synthetic
from vimu.datasets.synth.world import ROBOT_HEIGHT, realsense_color_camera, room_world
from vimu.fusion.correction import correct, detect_static_window
from vimu.fusion.extrinsics import align_gt_imu
from vimu.fusion.motion import SampledMotion


@dataclass(frozen=True)
class GtSegments:
    """Where a ground truth holds: spans without a hole longer than ``max_gap_s``.

    segments: [(start_ns, stop_ns)] kept (each ≥ ``min_length_s``, within the IMUs' span);
    holes: [(start_ns, length_s)] gaps longer than ``max_gap_s``; short: [(start_ns, stop_ns)]
    spans between holes left out for being shorter than ``min_length_s``."""

    segments: list[tuple[int, int]]
    holes: list[tuple[int, float]]
    short: list[tuple[int, int]]
    max_gap_s: float
    min_length_s: float


def gt_segments(
    t_ns: np.ndarray, *, max_gap_s: float, min_length_s: float, span: tuple[int, int] | None = None
) -> GtSegments:
    """Split stamps ``t_ns`` (n,) int64 at every gap longer than ``max_gap_s``; clip the pieces to
    ``span`` (e.g. where every IMU has data) and keep those at least ``min_length_s`` long."""
    t = np.asarray(t_ns, dtype=np.int64)
    step = np.diff(t)
    cut = np.flatnonzero(step > max_gap_s * 1e9)
    holes = [(int(t[i]), float(step[i]) * 1e-9) for i in cut]
    starts = np.concatenate([[0], cut + 1])
    stops = np.concatenate([cut, [t.size - 1]])
    keep, short = [], []
    for a, b in zip(starts, stops, strict=True):
        lo, hi = int(t[a]), int(t[b])
        if span is not None:
            lo, hi = max(lo, int(span[0])), min(hi, int(span[1]))
        if hi <= lo:
            continue
        (keep if (hi - lo) * 1e-9 >= min_length_s else short).append((lo, hi))
    return GtSegments(keep, holes, short, float(max_gap_s), float(min_length_s))


def semi_synthetic(
    magpie_dir: str | PathLike,
    *,
    seed: int = 0,
    camera_rate_hz: float = 20.0,
    pixel_noise: float = 1.5,
    reference: str = "imu1",
    max_offset_s: float = 10.0,
    max_gap_s: float = 0.5,
    min_segment_s: float = 10.0,
) -> list[Synthetic]:
    """Real IMUs of the MagPIE drive ``magpie_dir`` with a camera rendered along its ground truth,
    one ``Synthetic`` per segment where the ground truth holds.

    reference: the IMU whose gyro is aligned with the ground truth. max_offset_s: the largest
    clock offset searched. max_gap_s: a ground-truth hole longer than this (default 0.5 s, ten
    frames at 20 Hz: a ground robot moves < 0.3 m, and slerp bridges it within millimetres)
    ends a segment; no frame is rendered across it. min_segment_s: shorter segments are left
    out. Each segment keeps the real IMU samples of its span as recorded (vibration, jitter,
    gaps, clocks) and the ground truth of its span only. The settings record the alignment
    (offset, rotation, quality), the segments and holes, and a gravity check: the angle between
    world up and the reference IMU's mean specific force at rest, mapped through the aligned
    rotations (a few degrees at most when all is consistent).
    """
    from vimu.datasets.magpie import read_magpie

    source = Path(magpie_dir)
    real = read_magpie(source)
    if real.ground_truth is None:
        raise VimuError("no ground truth (Tango CSVs or gt.txt) to render along", source=source)
    if reference not in real.imus:
        raise VimuError(f"no IMU {reference!r}; IMUs present: {', '.join(real.imus)}", source=source)
    calib = real.calibrations[reference]
    imu = correct(real.imus[reference], calib)
    alignment = align_gt_imu(real.ground_truth, imu, max_offset_s=max_offset_s)
    R_device_body = alignment.R_imu_gt.T @ calib.R_imu_body
    # Tango clock → reference IMU clock → body clock (t_body = t_imu + time_offset_s).
    shift_ns = int(round((alignment.offset_gt_imu_s + calib.time_offset_s) * 1e9))
    gt = real.ground_truth.then(R_device_body, np.zeros(3), "body").shifted(shift_ns)

    # Body-clock span where every IMU has data.
    body_t = {n: s.t_ns + int(round(real.calibrations[n].time_offset_s * 1e9)) for n, s in real.imus.items()}
    span = (max(int(t[0]) for t in body_t.values()), min(int(t[-1]) for t in body_t.values()))
    parts = gt_segments(gt.t_ns, max_gap_s=max_gap_s, min_length_s=min_segment_s, span=span)
    if not parts.segments:
        raise VimuError(
            f"no stretch of ground truth of at least {min_segment_s:g} s without a hole longer than "
            f"{max_gap_s:g} s",
            source=source,
            field="ground_truth",
        )

    floor_z = float(np.median(gt.p_world_body[:, 2])) - ROBOT_HEIGHT
    world = room_world(gt.p_world_body[:, :2], floor_z, seed)
    camera = realsense_color_camera(camera_rate_hz)
    renderer = Renderer(world, camera, noise_sigma=pixel_noise, seed=seed)
    gravity_deg = _gravity_check(imu, calib, gt)
    t_origin = int(gt.t_ns[0])

    def rel(t_ns: int) -> float:
        return round((t_ns - t_origin) * 1e-9, 3)

    report = {
        "max_gap_s": parts.max_gap_s,
        "min_segment_s": parts.min_length_s,
        "holes": [{"start_s": rel(t), "length_s": round(length, 3)} for t, length in parts.holes],
        "left_out": [{"start_s": rel(a), "length_s": round((b - a) * 1e-9, 3)} for a, b in parts.short],
        "segments": [{"start_s": rel(a), "length_s": round((b - a) * 1e-9, 3)} for a, b in parts.segments],
        "time_origin": "first ground-truth pose, on the body clock",
    }
    out = []
    period = 1e9 / camera_rate_hz
    for k, (lo, hi) in enumerate(parts.segments):
        # Snap to ground-truth poses: frames, IMU and truth then share one span.
        lo = int(gt.t_ns[np.searchsorted(gt.t_ns, lo, side="left")])
        hi = int(gt.t_ns[np.searchsorted(gt.t_ns, hi, side="right") - 1])
        n = int((hi - lo) // period) + 1
        t_cam = lo + np.round(np.arange(n) * period).astype(np.int64)
        at = gt.interpolate(t_cam)
        R_wb = at.rotations.as_matrix()
        R_wc = R_wb @ camera.R_body_cam
        p_wc = at.p_world_body + R_wb @ camera.p_body_cam
        frames = RenderedFrames(renderer, R_wc, p_wc)
        imus = {name: s.slice((body_t[name] >= lo) & (body_t[name] <= hi)) for name, s in real.imus.items()}
        settings = {
            "mode": "semi-synthetic",
            "source": str(source),
            "segment": {"index": k, "of": len(parts.segments), **report["segments"][k]},
            "segmentation": report,
            "seed": seed,
            "camera_rate_hz": camera_rate_hz,
            "pixel_noise": pixel_noise,
            "reference_imu": reference,
            "alignment": alignment.to_dict(),
            "R_device_body": R_device_body.tolist(),
            "device_body_lever_arm_m": "not observable from rates; taken as 0",
            "ground_truth_shift_ns": shift_ns,
            "floor_z_m": floor_z,
            "gravity_check_deg": gravity_deg,
        }
        seq = Sequence(
            imus=imus,
            calibrations=real.calibrations,
            cameras={"cam0": CameraStream("cam0", t_cam, frames, camera, "/camera/color/image_raw")},
            ground_truth=gt.slice((gt.t_ns >= lo) & (gt.t_ns <= hi)),
            metadata={
                "generator": "vimu synth --imu-from",
                "source": str(source),
                "reader": "magpie",
                "segment": settings["segment"],
            },
        )
        out.append(Synthetic(seq, world, frames, settings, None))
    return out


def _gravity_check(imu, calib, gt) -> float | None:
    """Angle (deg) between world up and the reference IMU's mean specific force over its still
    window, mapped IMU → body → world with the aligned ground truth (None: no still window)."""
    still = detect_static_window(imu)
    if still is None:
        return None
    sel = (imu.t_ns >= still.start_ns) & (imu.t_ns <= still.stop_ns)
    t_body = np.clip(imu.t_ns[sel] + int(calib.time_offset_s * 1e9), gt.t_ns[0], gt.t_ns[-1])
    pose = gt.interpolate(t_body)
    f_world = pose.rotations.apply(imu.accel[sel] @ calib.R_imu_body)  # IMU → body → world
    up = f_world.mean(axis=0)
    return float(np.degrees(np.arccos(np.clip(up[2] / np.linalg.norm(up), -1.0, 1.0))))


def simulated_along(
    syn: Synthetic,
    imus: str = "mems",
    *,
    smooth_s: float = 0.05,
    rate_hz: float = 105.0,
    seed: int = 0,
    motion: SampledMotion | None = None,
) -> Sequence:
    """The control for a ``semi_synthetic`` segment: its five-IMU column simulated along its truth.

    The truth becomes a :class:`vimu.fusion.motion.SampledMotion` (low-passed, σ ``smooth_s``
    s), ``imu1``..``imu5`` are simulated along it with the segment's Kalibr calibrations at
    ``rate_hz`` (the column's ~105 Hz; ``imus``: ``"exact"`` noise-free readings, ``"mems"`` the
    LSM6DSOX preset's noise and turn-on biases), and the frames are rendered along the same
    motion at the segment's camera stamps, in its world. The ground truth is the motion at
    100 Hz. Where the real IMUs fail and these do not, what they disagree with is the truth.
    motion: that SampledMotion if the caller already built it (then ``smooth_s`` is unused).
    """
    from vimu.datasets.synth.sequence import body_trajectory, camera_poses
    from vimu.fusion.simulate import simulate_array

    if imus not in ("exact", "mems"):
        raise VimuError(f"imus must be 'exact' or 'mems', not {imus!r}", field="imus")
    seq = syn.sequence
    gt = seq.ground_truth
    if motion is None:
        motion = SampledMotion.from_poses(gt.t_ns, gt.rotations, gt.p_world_body, smooth_s=smooth_s)
    calibs = [seq.calibrations[f"imu{k}"] for k in range(1, 6)]
    sim = simulate_array(
        motion,
        calibs,
        "mems",
        motion.duration_s,
        rate_hz=rate_hz,
        seed=seed,
        noise=imus == "mems",
        truth_rate_hz=0,
    )
    cam = seq.cameras["cam0"]
    end = motion.t0_ns + int(motion.duration_s * 1e9)
    t_cam = cam.t_ns[(cam.t_ns >= motion.t0_ns) & (cam.t_ns <= end)]
    frames = RenderedFrames(syn.frames.renderer, *camera_poses(motion, t_cam, cam.model))
    t_gt = motion.t0_ns + np.arange(0, end - motion.t0_ns, 10_000_000, dtype=np.int64)
    return Sequence(
        imus=dict(sim.imus),
        calibrations=dict(sim.calibrations),
        cameras={"cam0": CameraStream("cam0", t_cam, frames, cam.model, cam.topic)},
        ground_truth=body_trajectory(motion.state(t_gt)),
        metadata={**seq.metadata, "generator": f"simulated_along({imus})", "smooth_s": smooth_s},
    )
