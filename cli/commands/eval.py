"""``vimu eval``: compare run folders against ground truth (ATE/RPE with evo), write a report."""

from __future__ import annotations

import argparse


def _deltas(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated metres, e.g. 1,5,10; got {text!r}"
        ) from err
    if not values or any(not v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"RPE distances must be positive metres, got {text!r}")
    return values


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "eval",
        description=(
            "Associate each RUN_DIR/trajectory.tum with the ground truth, align it, and compute "
            "APE/ATE and RPE with evo (the same numbers as evo_ape/evo_rpe with --all_pairs "
            "--pairs_from_reference) and KITTI-style errors over 10-50 % of the path. Writes "
            "metrics.json, report.md, report.html (self-contained), PNG plots, table.csv, table.tex "
            "and the aligned trajectories (TUM) to REPORT_DIR."
        ),
    )
    p.add_argument("--gt", required=True, metavar="GT", help="ground truth, TUM file (t x y z qx qy qz qw)")
    p.add_argument(
        "--gt-frame",
        default=None,
        metavar="FRAME",
        help="the ground truth's frame (body, device, ...) when its dataset does not say it "
        "(default: from the dataset; MagPIE's Tango ground truth is 'device')",
    )
    p.add_argument(
        "--gt-extrinsic",
        default=None,
        metavar="YAML",
        help="rotation body -> ground-truth frame: a YAML with R_body_gt (and p_body_gt), or the "
        "output of `vimu align-gt --calib CHAIN --out YAML`; applied to estimates of another frame",
    )
    p.add_argument(
        "run_dirs", nargs="+", metavar="RUN_DIR", help="run folder holding trajectory.tum (or a TUM file)"
    )
    p.add_argument("--out", required=True, metavar="REPORT_DIR", help="folder for the report")
    p.add_argument(
        "--align",
        choices=["posyaw", "se3", "sim3", "origin", "none"],
        default="posyaw",
        help="alignment to ground truth: posyaw = translation + yaw, the 4 unobservable degrees of "
        "freedom of VIO (default); se3; sim3 (+ scale); origin = first pose onto the ground truth's "
        "(evo's --align_origin); none",
    )
    p.add_argument(
        "--max-diff",
        type=float,
        default=0.01,
        metavar="S",
        help="largest stamp difference for association, s (default 0.01, as evo)",
    )
    p.add_argument(
        "--t-offset",
        type=float,
        default=0.0,
        metavar="S",
        help="estimate clock offset, s: t_gt = t_est + S (evo's --t_offset; default 0)",
    )
    # Same as vimu.eval.metrics.DEFAULT_DELTAS_M, spelled out so `vimu --help` need not import evo.
    p.add_argument(
        "--delta",
        type=_deltas,
        default=[1.0, 5.0, 10.0],
        metavar="D[,D...]",
        help="RPE travelled distances, m (default 1,5,10)",
    )
    p.add_argument("--wide", action="store_true", help="print every column (default: fit 100 columns)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from vimu.eval.compare import evaluate_runs, terminal_table
    from vimu.runs import read_run, recorded_warnings, vision_summary
    from vimu.terminal import paragraph, print_warnings

    # Each warning's whole text (e.g. why an RPE distance was skipped) is in metrics.json.
    with recorded_warnings() as warned:
        result = evaluate_runs(
            args.gt,
            args.run_dirs,
            args.out,
            align=args.align,
            max_diff_s=args.max_diff,
            t_offset_s=args.t_offset,
            deltas_m=args.delta,
            gt_frame=args.gt_frame,
            gt_extrinsic=args.gt_extrinsic,
            progress=not args.no_progress,
        )
    print_warnings(warned, wide=args.wide, pointer="(see metrics.json)")
    if args.wide:
        print(terminal_table([e.metrics for e in result.evaluations], args.delta, wide=True))
    else:
        print(result.table)
    for run_dir in args.run_dirs:
        run = read_run(run_dir)
        print(paragraph(f"{run.label}: {vision_summary(run)}", wide=args.wide, indent="    "))
    # Paths on lines of their own: a long folder name must not widen the table's lines.
    print(f"report: {result.files.report_html}")
    print(f"metrics: {result.files.metrics_json}")
    return 0
