"""Run folders against one ground truth, end to end: read, evaluate, write the report.

What ``vimu eval`` and ``vimu demo`` do, as one library call::

    result = evaluate_runs("gt.tum", ["runs/imu3", "runs/virtual"], "report")
    print(result.table)
"""

from __future__ import annotations

import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike

from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.eval.metrics import DEFAULT_DELTAS_M, Evaluation, evaluate
from vimu.eval.report import ReportFiles, comparison_table, text_table, write_report
from vimu.eval.runs import load_runs, read_tum


@dataclass(frozen=True)
class Comparison:
    """The evaluations (in the order of the runs), the report's files and its table as text."""

    evaluations: list[Evaluation]
    files: ReportFiles
    table: str


def eval_command_line(
    gt: str | PathLike,
    runs: Sequence[str | PathLike],
    out: str | PathLike,
    *,
    align: str,
    max_diff_s: float,
    t_offset_s: float,
    deltas_m: Sequence[float],
) -> str:
    """The ``vimu eval`` command that reproduces a report (written into it)."""
    return shlex.join(
        [
            "vimu",
            "eval",
            "--gt",
            str(gt),
            *map(str, runs),
            "--out",
            str(out),
            "--align",
            align,
            "--max-diff",
            f"{max_diff_s:g}",
            "--t-offset",
            f"{t_offset_s:g}",
            "--delta",
            ",".join(f"{d:g}" for d in deltas_m),
        ]
    )


def evaluate_runs(
    gt: str | PathLike,
    runs: Sequence[str | PathLike],
    out: str | PathLike,
    *,
    align: str = "se3",
    max_diff_s: float = 0.01,
    t_offset_s: float = 0.0,
    deltas_m: Sequence[float] = DEFAULT_DELTAS_M,
) -> Comparison:
    """ATE/RPE of every run (a run folder or a TUM file) against the TUM ground truth ``gt``,
    aligned by ``align`` (se3, sim3, posyaw, none); the report goes to ``out``.

    max_diff_s: largest stamp difference for association, s; t_offset_s: t_gt = t_est + offset, s;
    deltas_m: RPE travelled distances, m.
    """
    if not max_diff_s > 0:
        raise VimuError(f"must be a positive number of seconds, got {max_diff_s}", field="--max-diff")
    deltas = [float(d) for d in deltas_m]
    truth = read_tum(gt, name="ground truth")
    loaded = load_runs(runs)
    evaluations = [
        evaluate(
            truth,
            r.trajectory,
            label=r.label,
            alignment=align,
            max_diff_s=max_diff_s,
            t_offset_est_gt_s=t_offset_s,
            deltas_m=deltas,
            gt_source=str(gt),
            est_source=str(r.trajectory_path),
        )
        for r in tqdm(loaded, desc="evaluating", unit="run", disable=len(loaded) < 2)
    ]
    command = eval_command_line(
        gt, runs, out, align=align, max_diff_s=max_diff_s, t_offset_s=t_offset_s, deltas_m=deltas
    )
    files = write_report(
        out,
        gt_source=gt,
        gt_xyz=truth.positions_xyz,
        evaluations=evaluations,
        deltas_m=deltas,
        gt_repairs=truth.meta.get("repairs"),
        command=command,
    )
    header, rows = comparison_table([e.metrics for e in evaluations], deltas)
    return Comparison(evaluations, files, text_table(header, rows))
