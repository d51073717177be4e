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
from pathlib import Path

from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.eval.frames import read_extrinsic, resolve_frames
from vimu.eval.metrics import DEFAULT_DELTAS_M, ConfigurationMetrics, Evaluation, evaluate
from vimu.eval.report import TERMINAL_WIDTH, ReportFiles, comparison_table, text_table, write_report
from vimu.eval.runs import load_runs, read_tum

#: ``vimu eval``'s alignment: VIO (and IMU dead reckoning) fixes roll and pitch by gravity, so
#: only position and yaw are unobservable and aligned (see docs/evaluation.md).
DEFAULT_ALIGNMENT = "posyaw"


@dataclass(frozen=True)
class Comparison:
    """The evaluations (in the order of the runs), the report's files and its table as text
    (the terminal's 100 columns; :func:`terminal_table` with ``wide=True`` for all)."""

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
    gt_frame: str | None = None,
    gt_extrinsic: str | PathLike | None = None,
) -> str:
    """The ``vimu eval`` command that reproduces a report (written into it)."""
    extra = []
    if gt_frame:
        extra += ["--gt-frame", gt_frame]
    if gt_extrinsic:
        extra += ["--gt-extrinsic", str(gt_extrinsic)]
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
            *extra,
        ]
    )


#: Where datasets keep their ground truth, relative to a folder given as ``--gt``.
_GT_CANDIDATES = (
    "gt.txt",
    "groundtruth.txt",
    "mav0/state_groundtruth_estimate0/groundtruth_tum.txt",
    "state_groundtruth_estimate0/groundtruth_tum.txt",
    "data/mav0/state_groundtruth_estimate0/groundtruth_tum.txt",
)


def check_ground_truth_path(gt: str | PathLike) -> None:
    """A folder given as ``--gt`` is refused with what it is and the file that was likely meant."""
    from vimu.runs import RUN_FILE, TRAJECTORY_FILE

    path = Path(gt)
    if not path.is_dir():
        return
    if (path / TRAJECTORY_FILE).is_file() or (path / RUN_FILE).is_file():
        raise VimuError(
            "is a run folder, not a ground truth: --gt takes the ground-truth TUM file and the run "
            "folders follow it: vimu eval --gt GT.tum RUN_DIR [RUN_DIR ...] --out REPORT_DIR",
            source=path,
            field="--gt",
        )
    found = [str(path / c) for c in _GT_CANDIDATES if (path / c).is_file()]
    hint = f"; this folder holds {found[0]}" if found else ""
    raise VimuError(
        f"is a folder: --gt takes a TUM file (t x y z qx qy qz qw){hint}", source=path, field="--gt"
    )


def evaluate_runs(
    gt: str | PathLike,
    runs: Sequence[str | PathLike],
    out: str | PathLike,
    *,
    align: str = DEFAULT_ALIGNMENT,
    max_diff_s: float = 0.01,
    t_offset_s: float = 0.0,
    deltas_m: Sequence[float] = DEFAULT_DELTAS_M,
    gt_frame: str | None = None,
    gt_extrinsic: str | PathLike | None = None,
    progress: bool = True,
) -> Comparison:
    """ATE/RPE of every run (a run folder or a TUM file) against the TUM ground truth ``gt``,
    aligned by ``align`` (posyaw, se3, sim3, origin, none); the report goes to ``out``.

    max_diff_s: largest stamp difference for association, s; t_offset_s: t_gt = t_est + offset, s;
    deltas_m: RPE travelled distances, m; gt_frame: the ground truth's frame when the file does
    not say (:mod:`vimu.eval.frames`); gt_extrinsic: a YAML giving ``R_body_gt``
    (:func:`vimu.eval.frames.read_extrinsic`), applied to estimates of another frame.
    """
    if not max_diff_s > 0:
        raise VimuError(f"must be a positive number of seconds, got {max_diff_s}", field="--max-diff")
    check_ground_truth_path(gt)
    deltas = [float(d) for d in deltas_m]
    truth = read_tum(gt, name="ground truth")
    extrinsic = read_extrinsic(gt_extrinsic) if gt_extrinsic else None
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
            frames=resolve_frames(gt, r.folder.run, gt_frame=gt_frame, extrinsic=extrinsic),
        )
        for r in tqdm(loaded, desc="evaluating", unit="run", disable=not progress or len(loaded) < 2)
    ]
    command = eval_command_line(
        gt,
        runs,
        out,
        align=align,
        max_diff_s=max_diff_s,
        t_offset_s=t_offset_s,
        deltas_m=deltas,
        gt_frame=gt_frame,
        gt_extrinsic=gt_extrinsic,
    )
    files = write_report(
        out,
        gt_source=gt,
        gt_xyz=truth.positions_xyz,
        evaluations=evaluations,
        deltas_m=deltas,
        gt_repairs=truth.meta.get("repairs"),
        command=command,
        runs=[r.folder for r in loaded],
    )
    return Comparison(evaluations, files, terminal_table([e.metrics for e in evaluations], deltas))


def terminal_table(
    metrics: Sequence[ConfigurationMetrics], deltas_m: Sequence[float], *, wide: bool = False
) -> str:
    """The comparison table for a terminal: at most :data:`TERMINAL_WIDTH` columns unless ``wide``."""
    header, rows, notes = comparison_table(metrics, deltas_m, compact=not wide)
    return text_table(header, rows, notes, max_width=None if wide else TERMINAL_WIDTH)
