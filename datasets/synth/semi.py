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
   position, slerp in rotation, also across Tango dropouts).
"""

from __future__ import annotations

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


def semi_synthetic(
    magpie_dir: str | PathLike,
    *,
    seed: int = 0,
    camera_rate_hz: float = 20.0,
    pixel_noise: float = 1.5,
    reference: str = "imu1",
    max_offset_s: float = 10.0,
) -> Synthetic:
    """Real IMUs of the MagPIE drive ``magpie_dir`` with a camera rendered along its ground truth.

    reference: the IMU whose gyro is aligned with the ground truth. max_offset_s: the largest
    clock offset searched. The settings record the alignment (offset, rotation, quality) and a
    gravity check: the angle between world up and the reference IMU's mean specific force at
    rest, mapped through the aligned rotations (a few degrees at most when all is consistent).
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

    floor_z = float(np.median(gt.p_world_body[:, 2])) - ROBOT_HEIGHT
    world = room_world(gt.p_world_body[:, :2], floor_z, seed)
    camera = realsense_color_camera(camera_rate_hz)
    period = 1e9 / camera_rate_hz
    n = int((gt.t_ns[-1] - gt.t_ns[0]) // period) + 1
    t_cam = gt.t_ns[0] + np.round(np.arange(n) * period).astype(np.int64)
    at = gt.interpolate(t_cam)
    R_wb = at.rotations.as_matrix()
    R_wc = R_wb @ camera.R_body_cam
    p_wc = at.p_world_body + R_wb @ camera.p_body_cam
    frames = RenderedFrames(Renderer(world, camera, noise_sigma=pixel_noise, seed=seed), R_wc, p_wc)

    gravity_deg = None
    still = detect_static_window(imu)
    if still is not None:
        sel = (imu.t_ns >= still.start_ns) & (imu.t_ns <= still.stop_ns)
        t_body = np.clip(imu.t_ns[sel] + int(calib.time_offset_s * 1e9), gt.t_ns[0], gt.t_ns[-1])
        pose = gt.interpolate(t_body)
        f_world = pose.rotations.apply(imu.accel[sel] @ calib.R_imu_body)  # IMU → body → world
        up = f_world.mean(axis=0)
        gravity_deg = float(np.degrees(np.arccos(np.clip(up[2] / np.linalg.norm(up), -1.0, 1.0))))

    settings = {
        "mode": "semi-synthetic",
        "source": str(source),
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
        imus=real.imus,
        calibrations=real.calibrations,
        cameras={"cam0": CameraStream("cam0", t_cam, frames, camera, "/camera/color/image_raw")},
        ground_truth=gt,
        metadata={"generator": "vimu synth --imu-from", "source": str(source), "reader": "magpie"},
    )
    return Synthetic(seq, world, frames, settings, None)
