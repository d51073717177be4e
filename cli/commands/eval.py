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
            "--pairs_from_reference). Writes metrics.json, report.md, PNG plots and a "
            "self-contained report.html to REPORT_DIR."
        ),
    )
    p.add_argument("--gt", required=True, metavar="GT", help="ground truth, TUM file (t x y z qx qy qz qw)")
    p.add_argument(
        "run_dirs", nargs="+", metavar="RUN_DIR", help="run folder holding trajectory.tum (or a TUM file)"
    )
    p.add_argument("--out", required=True, metavar="REPORT_DIR", help="folder for the report")
    p.add_argument(
        "--align",
        choices=["se3", "sim3", "posyaw", "none"],
        default="se3",
        help="alignment to ground truth (default se3; posyaw = translation + yaw, for VIO)",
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
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from vimu.eval import evaluate_runs

    result = evaluate_runs(
        args.gt,
        args.run_dirs,
        args.out,
        align=args.align,
        max_diff_s=args.max_diff,
        t_offset_s=args.t_offset,
        deltas_m=args.delta,
    )
    print(result.table)
    print(f"report: {result.files.report_html}  (metrics: {result.files.metrics_json})")
    return 0
