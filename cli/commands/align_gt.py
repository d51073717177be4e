"""``vimu align-gt``: clock offset and rotation between a ground-truth body frame and one IMU."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from vimu.terminal import paragraph

if TYPE_CHECKING:
    import numpy as np

    from vimu.fusion.extrinsics import GtImuAlignment

# The readers, the alignment and the plot are imported where they run: `vimu align-gt --help`
# needs none of them (they bring numpy, scipy and OpenCV, ~0.7 s).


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


def imu_name(path: Path) -> str:
    """The IMU's name: the file stem, or for an ASL/EuRoC ``imu0/data.csv`` its folder's name."""
    if path.stem == "data" and path.parent.name:
        return path.parent.name
    return path.stem


def gt_holes(t_ns: np.ndarray, start_ns: int, stop_ns: int) -> list[tuple[float, float]]:
    """Intervals of the ground truth within [start, stop] longer than max(0.5 s, 10 median steps):
    (start s after the first ground-truth pose, length s)."""
    import numpy as np

    dt = np.diff(t_ns)
    if dt.size == 0:
        return []
    limit = max(0.5e9, 10 * float(np.median(dt)))
    rows = np.flatnonzero((dt > limit) & (t_ns[1:] > start_ns) & (t_ns[:-1] < stop_ns))
    return [(float((t_ns[i] - t_ns[0]) * 1e-9), float(dt[i] * 1e-9)) for i in rows]


def repairs_text(repairs: dict) -> str:
    """``{'start_duplicate_rows_dropped': 431}`` as ``start duplicate rows dropped: 431``."""
    return "; ".join(f"{str(k).replace('_', ' ')}: {v:g}" for k, v in repairs.items())


def format_result(r: GtImuAlignment) -> str:
    import numpy as np
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_matrix(r.R_imu_gt)
    rotvec_deg = np.degrees(rot.as_rotvec())
    ypr = rot.as_euler("ZYX", degrees=True)
    fmt = {"float_kind": lambda v: f"{v:.4f}"}

    def deg(values) -> str:
        return np.array2string(np.asarray(values), formatter={"float_kind": lambda v: f"{v:.2f}"})

    return "\n".join(
        [
            f"clock offset (t_imu = t_gt + offset): {r.offset_gt_imu_s:+.4f} s "
            f"(coarse {r.offset_coarse_s:+.4f} s)",
            f"  speed correlation {r.speed_correlation:.3f}, vector correlation {r.vector_correlation:.3f}",
            f"rotation {r.gt_frame} -> {r.imu_frame} (omega_imu = R omega_gt): "
            f"q_xyzw = {np.array2string(r.q_imu_gt_xyzw, formatter=fmt)}",
            f"  angle {r.rotation_angle_deg:.2f} deg, rotation vector {deg(rotvec_deg)} deg",
            f"  yaw-pitch-roll (ZYX) {deg(ypr)} deg",
            f"quality: residual angle RMS {r.residual_rms_deg:.2f} deg on turning epochs, "
            f"residual {r.residual_rms_rad_s:.4f} rad/s RMS,",
            f"  {r.outliers_rejected} outlier epochs of {r.samples_used + r.outliers_rejected} rejected, "
            f"overlap {r.overlap_s:.1f} s",
            f"excitation (RMS rate per principal axis) {np.array2string(r.excitation_rad_s, formatter=fmt)} "
            f"rad/s, condition {r.excitation_condition:.1f}",
            f"  rotation 1-sigma about those axes {deg(r.rotation_sigma_deg)} deg",
            f"gyro scale {r.gyro_scale:.3f} (least squares), speed ratio on turning epochs "
            f"{r.speed_ratio_turning:.3f}",
            f"  gyro bias {np.array2string(r.gyro_bias, formatter=fmt)} rad/s",
        ]
    )


def run(args) -> int:
    import yaml

    from vimu.core.errors import VimuError
    from vimu.datasets.ground_truth import read_ground_truth
    from vimu.datasets.imu_csv import read_imu_csv
    from vimu.fusion.extrinsics import align_gt_imu

    name = args.name or imu_name(args.imu)
    imu = read_imu_csv(args.imu, name=name)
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
        print(paragraph(f"ground truth repairs: {repairs_text(gt.repairs)}"))
    print(format_result(result))
    offset_ns = int(round(result.offset_gt_imu_s * 1e9))
    start = max(int(gt.t_ns[0]), int(imu.t_ns[0]) - offset_ns)
    stop = min(int(gt.t_ns[-1]), int(imu.t_ns[-1]) - offset_ns)
    holes = gt_holes(gt.t_ns, start, stop)
    if holes:
        listed = ", ".join(f"{d:.1f} s from {t:.1f} s" for t, d in holes[:3])
        more = f" and {len(holes) - 3} more" if len(holes) > 3 else ""
        text = (
            f"ground truth holes inside the overlap: {len(holes)}, {sum(d for _, d in holes):.1f} s "
            f"without poses ({listed}{more}; s after the first pose)"
        )
        print(paragraph(text))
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
            "ground_truth_holes": [{"start_s": t, "length_s": d} for t, d in holes],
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
