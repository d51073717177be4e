"""``vimu synth``: a rendered synthetic visual-inertial sequence (the embedded default dataset).

Writes an EuRoC/ASL folder (rendered camera, RealSense-like imu0 and the MagPIE IMU column,
exact ground truth in TUM), Kalibr ``kalibr_imu_chain.yaml`` and ``camchain.yaml``,
``synth.json`` (configuration, counts, features per frame), ``floorplan.png`` and, with
``--bag``/``--ros2``, ROS1/ROS2 bags with the RealSense-like topics. See docs/synthetic.md.
"""

from __future__ import annotations

import json
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.datasets.synth import PRESETS
from vimu.fusion.presets import PRESETS as IMU_PRESETS

# The generator and the plot are imported where they run: `vimu synth --help` needs neither.


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "synth",
        help="render a synthetic visual-inertial sequence (ASL + Kalibr YAMLs + TUM truth [+ ROS1 bag])",
        description=(
            "Render a camera (640x480, pinhole + radtan, like a RealSense D435i colour camera) by ray "
            "casting a textured hallway with rooms, along a ground-robot drive or a hand-held walk, and "
            "simulate the paper's five-IMU column (MagPIE geometry and Kalibr intrinsics, MEMS noise) "
            "plus a RealSense-like imu0; the IMU samples are exact derivatives of the ground truth."
        ),
    )
    p.add_argument(
        "--preset",
        choices=PRESETS,
        default="hallway",
        help="hallway (robot), handheld (6-DoF walk) or realsense (a hand-held D435i as it comes: "
        "1280x720 IR camera with blur, auto exposure, noise, vignetting, JPEG, slightly wrong "
        "calibration, BMI055 imu0; see docs/synthetic.md)",
    )
    p.add_argument(
        "--difficulty",
        type=float,
        default=1.0,
        metavar="D",
        help="realsense only: 0 (ideal pixels and calibration) .. 2; scales every degradation (default 1)",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds (default 60)")
    p.add_argument("--seed", type=int, default=0, metavar="K", help="seed of world, IMU and pixel noise")
    p.add_argument("--out", required=True, metavar="DIR", help="new (or empty) output folder")
    p.add_argument("--bag", action="store_true", help="also write DIR/sequence.bag (ROS1, RealSense topics)")
    p.add_argument("--ros2", action="store_true", help="also write DIR/sequence_ros2 (ROS2, mcap)")
    p.add_argument("--camera-rate", type=float, default=20.0, metavar="HZ", help="frame rate (default 20)")
    p.add_argument(
        "--imu-preset", choices=sorted(IMU_PRESETS), default="mems", help="noise of imu1..imu5 (default mems)"
    )
    p.add_argument("--imus", type=int, default=5, metavar="N", help="IMUs of the MagPIE column, 1..5")
    p.add_argument("--no-imu0", action="store_true", help="leave out the RealSense-like imu0")
    p.add_argument("--exact-imu", action="store_true", help="noise-free IMU readings")
    p.add_argument(
        "--ideal-clocks",
        action="store_true",
        help="sample imu1..imuN synchronously (default: own clocks with phase, ppm error and jitter)",
    )
    p.add_argument("--pixel-noise", type=float, default=1.5, metavar="SIGMA", help="grey levels")
    p.add_argument(
        "--imu-from",
        metavar="MAGPIE_DIR",
        help="semi-synthetic: keep this MagPIE drive's real IMUs and render along its ground truth "
        "(clock offset and device->IMU rotation estimated as align-gt does); --preset, --duration "
        "and the IMU options do not apply",
    )
    p.add_argument(
        "--max-gap",
        type=float,
        default=0.5,
        metavar="S",
        help="with --imu-from: a ground-truth hole longer than this splits the sequence (default 0.5 s)",
    )
    p.add_argument(
        "--min-segment",
        type=float,
        default=10.0,
        metavar="S",
        help="with --imu-from: shorter segments are left out (default 10 s)",
    )
    p.add_argument(
        "--reference-imu",
        default="imu1",
        metavar="NAME",
        help="IMU aligned to the ground truth",
    )
    p.set_defaults(run=run)


def run(args) -> int:
    if args.imu_from:
        if args.duration is not None:
            raise VimuError("--duration does not apply with --imu-from: the recording sets it")
        return _semi(args)
    else:
        from vimu.datasets.synth.sequence import SynthConfig, write_synthetic
        from vimu.eval.synth_plot import plot_floorplan

        config = SynthConfig(
            preset=args.preset,
            duration_s=60.0 if args.duration is None else args.duration,
            seed=args.seed,
            camera_rate_hz=args.camera_rate,
            imu_preset=args.imu_preset,
            n_imus=args.imus,
            with_imu0=not args.no_imu0,
            imu_noise=not args.exact_imu,
            pixel_noise=args.pixel_noise,
            ideal_clocks=args.ideal_clocks,
            difficulty=args.difficulty,
        )
        summary = write_synthetic(config, args.out, bag=args.bag, ros2=args.ros2, floorplan=plot_floorplan)
    _print_summary(args.out, summary)
    return 0


def _print_summary(out, summary: dict) -> None:
    f = summary["features_per_frame"]
    print(
        f"wrote {out}: {summary['frames']} frames, "
        + ", ".join(f"{k} {v['samples']}" for k, v in summary["imus"].items())
        + f" IMU samples, {summary['ground_truth']['poses']} truth poses,"
        + f" path {summary['path_length_m']:.1f} m"
    )
    print(f"features per frame: min {f['min']}, median {f['median']:g}, max {f['max']}")


def _semi(args) -> int:
    """``--imu-from``: one folder per segment where the ground truth holds (OUT itself when
    there is one segment, OUT/seg0, OUT/seg1, ... otherwise) and OUT/segments.json."""
    from vimu.datasets.synth.semi import semi_synthetic
    from vimu.datasets.synth.sequence import write_folder
    from vimu.eval.synth_plot import plot_floorplan

    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise VimuError("output folder exists and is not empty; choose a new one", source=out)
    segments = semi_synthetic(
        args.imu_from,
        seed=args.seed,
        camera_rate_hz=args.camera_rate,
        pixel_noise=args.pixel_noise,
        reference=args.reference_imu,
        max_gap_s=args.max_gap,
        min_segment_s=args.min_segment,
    )
    first = segments[0].settings
    a, g = first["alignment"], first["gravity_check_deg"]
    print(
        f"aligned {args.reference_imu} to the ground truth: offset {a['offset_gt_imu_s'] * 1e3:+.1f} ms, "
        f"rotation {a['rotation_angle_deg']:.2f} deg, residual {a['residual_rms_deg']:.2f} deg; "
        + ("gravity check: no still window" if g is None else f"gravity check {g:.2f} deg")
    )
    report = first["segmentation"]
    for hole in report["holes"]:
        print(
            f"ground-truth hole of {hole['length_s']:.2f} s at {hole['start_s']:.2f} s: "
            "no frames rendered across it"
        )
    for piece in report["left_out"]:
        print(
            f"left out {piece['length_s']:.2f} s from {piece['start_s']:.2f} s "
            f"(shorter than {args.min_segment:g} s)"
        )
    folders = []
    for syn in segments:
        seg = syn.settings["segment"]
        folder = out if len(segments) == 1 else out / f"seg{seg['index']}"
        print(f"segment {seg['index']}: {seg['length_s']:.2f} s from {seg['start_s']:.2f} s -> {folder}")
        summary = write_folder(syn, folder, bag=args.bag, ros2=args.ros2, floorplan=plot_floorplan)
        _print_summary(folder, summary)
        folders.append(str(folder.relative_to(out)) if folder != out else ".")
    out.mkdir(parents=True, exist_ok=True)
    doc = dict(report, folders=folders, source=first["source"])
    (out / "segments.json").write_text(json.dumps(doc, indent=2) + "\n")
    return 0
