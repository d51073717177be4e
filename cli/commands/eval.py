"""``vimu eval``: compare run folders against ground truth (ATE/RPE with evo), write a report."""

from __future__ import annotations

import argparse
import shlex

from tqdm import tqdm

from vimu.core.errors import VimuError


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


def _vision(run_dir) -> str:
    """The run's vision-health line from its run.json (written by `vimu run`)."""
    import json
    from pathlib import Path

    from vimu.vio.health import VisionHealth

    path = Path(run_dir) / "run.json"
    if not path.is_file():
        return "vision: unknown (no run.json)"
    info = json.loads(path.read_text())
    if "vision" not in info:
        dead = info.get("mode") == "dead_reckoning"
        return "vision: imu_only (dead reckoning)" if dead else "vision: unknown (older run)"
    return VisionHealth.from_dict(info["vision"]).summary()


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "eval",
        help="ATE/RPE of run folders against ground truth, with plots and a report",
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
    from vimu.eval.metrics import evaluate
    from vimu.eval.report import comparison_table, text_table, write_report
    from vimu.eval.runs import load_runs, read_tum

    if not args.max_diff > 0:
        raise VimuError(f"must be a positive number of seconds, got {args.max_diff}", field="--max-diff")
    gt = read_tum(args.gt, name="ground truth")
    runs = load_runs(args.run_dirs)
    evaluations = [
        evaluate(
            gt,
            r.trajectory,
            label=r.label,
            alignment=args.align,
            max_diff_s=args.max_diff,
            t_offset_est_gt_s=args.t_offset,
            deltas_m=args.delta,
            gt_source=str(args.gt),
            est_source=str(r.trajectory_path),
        )
        for r in tqdm(runs, desc="evaluating", unit="run", disable=len(runs) < 2)
    ]
    command = shlex.join(
        [
            "vimu",
            "eval",
            "--gt",
            str(args.gt),
            *map(str, args.run_dirs),
            "--out",
            str(args.out),
            "--align",
            args.align,
            "--max-diff",
            f"{args.max_diff:g}",
            "--t-offset",
            f"{args.t_offset:g}",
            "--delta",
            ",".join(f"{d:g}" for d in args.delta),
        ]
    )
    files = write_report(
        args.out,
        gt_source=args.gt,
        gt_xyz=gt.positions_xyz,
        evaluations=evaluations,
        deltas_m=args.delta,
        gt_repairs=gt.meta.get("repairs"),
        command=command,
    )
    header, rows = comparison_table([e.metrics for e in evaluations], args.delta)
    print(text_table(header, rows))
    for r in runs:
        print(f"{r.label}: {_vision(r.directory)}")
    print(f"report: {files.report_html}  (metrics: {files.metrics_json})")
    return 0
