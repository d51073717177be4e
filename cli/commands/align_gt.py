"""``vimu align-gt``: clock offset and rotation between a ground-truth body frame and one IMU."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.datasets.ground_truth import read_ground_truth
from vimu.datasets.imu_csv import read_imu_csv
from vimu.fusion.extrinsics import GtImuAlignment, align_gt_imu


def register(sub) -> None:
    p = sub.add_parser(
        "align-gt",
        description="Cross-correlates angular speeds for the clock offset (t_imu = t_gt + offset), then "
        "solves Wahba's problem on the aligned angular velocities for the rotation gt body -> IMU. "
        "GT: a TUM file, an EuRoC ground-truth data.csv, a Tango CSV, or a MagPIE drive folder "
        "(tango_start.csv + tango_area.csv). IMU: a MagPIE or EuRoC IMU CSV.",
    )
    p.add_argument(
        "--imu", required=True, type=Path, help="IMU CSV (t,gx,gy,gz,ax,ay,az or EuRoC imu0/data.csv)"
    )
    p.add_argument(
        "--gt", required=True, type=Path, help="ground truth: TUM, EuRoC csv, Tango CSV or MagPIE folder"
    )
    p.add_argument(
        "--calib", type=Path, default=None, help="Kalibr IMU-chain YAML: correct the raw gyro first"
    )
    p.add_argument("--name", default=None, help="the IMU's Kalibr entry (default: the CSV's file stem)")
    p.add_argument(
        "--max-offset", type=float, default=10.0, help="largest clock offset tried, s (default 10)"
    )
    p.add_argument(
        "--lowpass", type=float, default=5.0, help="low-pass cutoff before correlating, Hz (default 5)"
    )
    p.add_argument("--rate", type=float, default=200.0, help="common lattice rate, Hz (default 200)")
    p.add_argument("--out", type=Path, default=None, help="write the result as YAML here")
    p.add_argument(
        "--plot", type=Path, default=None, help="write a PNG: correlation vs offset and aligned speeds"
    )
    p.set_defaults(run=run)


def format_result(r: GtImuAlignment) -> str:
    rot = Rotation.from_matrix(r.R_imu_gt)
    rotvec_deg = np.degrees(rot.as_rotvec())
    ypr = rot.as_euler("ZYX", degrees=True)
    fmt = {"float_kind": lambda v: f"{v:.4f}"}

    def deg(values) -> str:
        return np.array2string(np.asarray(values), formatter={"float_kind": lambda v: f"{v:.2f}"})

    return "\n".join(
        [
            f"clock offset (t_imu = t_gt + offset): {r.offset_gt_imu_s:+.4f} s  "
            f"(coarse {r.offset_coarse_s:+.4f} s; "
            f"speed correlation {r.speed_correlation:.3f}, vector correlation {r.vector_correlation:.3f})",
            f"rotation {r.gt_frame} -> {r.imu_frame} (omega_imu = R omega_gt): "
            f"q_xyzw = {np.array2string(r.q_imu_gt_xyzw, formatter=fmt)}",
            f"  angle {r.rotation_angle_deg:.2f} deg, rotation vector [deg] "
            f"{deg(rotvec_deg)}, "
            f"yaw-pitch-roll (ZYX) [deg] {deg(ypr)}",
            f"quality: residual angle RMS {r.residual_rms_deg:.2f} deg on turning epochs, residual "
            f"{r.residual_rms_rad_s:.4f} rad/s RMS, {r.outliers_rejected} outlier epochs of "
            f"{r.samples_used + r.outliers_rejected} rejected, overlap {r.overlap_s:.1f} s",
            "excitation (RMS rate per principal axis) [rad/s] "
            f"{np.array2string(r.excitation_rad_s, formatter=fmt)}, "
            f"condition {r.excitation_condition:.1f}; rotation 1-sigma about those axes [deg] "
            f"{deg(r.rotation_sigma_deg)}",
            f"gyro scale {r.gyro_scale:.3f} (least squares), speed ratio on turning epochs "
            f"{r.speed_ratio_turning:.3f}; gyro bias [rad/s] {np.array2string(r.gyro_bias, formatter=fmt)}",
        ]
    )


def run(args) -> int:
    imu = read_imu_csv(args.imu, name=args.name)
    name = args.name or args.imu.stem
    calibrated = False
    if args.calib is not None:
        from vimu.datasets.kalibr import read_imu_chain
        from vimu.fusion.correction import correct

        chain = read_imu_chain(args.calib)
        if name not in chain:
            raise VimuError(
                f"no entry '{name}' (entries: {', '.join(chain)}); pass --name", source=args.calib
            )
        imu = correct(imu, chain[name])
        calibrated = True
    gt = read_ground_truth(args.gt)
    result = align_gt_imu(gt, imu, max_offset_s=args.max_offset, rate_hz=args.rate, lowpass_hz=args.lowpass)
    if imu.cleaning is not None and (imu.cleaning.n_duplicates or imu.cleaning.n_reordered):
        print(f"IMU stamps: {imu.cleaning.describe()}")
    if gt.repairs:
        print(f"ground truth repairs: {gt.repairs}")
    print(format_result(result))
    if not calibrated:
        print(
            "note: gyro not calibrated (no --calib): rotation and offset are unaffected, "
            "the scale is the raw one"
        )
    if args.out is not None:
        doc = {
            "imu": str(args.imu),
            "imu_name": name,
            "gyro_calibrated": calibrated,
            "calibration": None if args.calib is None else str(args.calib),
            "ground_truth": str(args.gt),
            "ground_truth_repairs": dict(gt.repairs),
            "settings": {"max_offset_s": args.max_offset, "lowpass_hz": args.lowpass, "rate_hz": args.rate},
            **result.to_dict(),
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
        print(f"wrote {args.out}")
    if args.plot is not None:
        from vimu.eval.align_gt_plot import plot_gt_imu_alignment

        plot_gt_imu_alignment(args.plot, result, gt, imu)
        print(f"wrote {args.plot}")
    return 0
