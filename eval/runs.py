"""Reading what is evaluated: TUM trajectories and run folders.

TUM files are parsed by :func:`vimu.datasets.tum.read_tum`, whose errors name the file, line
and field, and whose one documented repair (dropping rows that exactly repeat the previous
one, as Tango writes them) is reported as a warning and kept in ``traj.meta["repairs"]``.

Run folders are read and labelled by :mod:`vimu.runs` (the run-folder module). Labels that
collide get the folder name appended so no configuration hides another in the report.
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

from evo.core.trajectory import PoseTrajectory3D

from vimu.core.errors import VimuError
from vimu.datasets import tum
from vimu.eval.trajectory import to_evo
from vimu.runs import TRAJECTORY_FILE, RunFolder, read_run, run_label

__all__ = ["Run", "load_runs", "read_tum", "run_label"]


def read_tum(path: str | PathLike, name: str | None = None) -> PoseTrajectory3D:
    """Read a TUM trajectory (``t[s] x y z qx qy qz qw``) for evaluation.

    Raises :class:`VimuError` naming the file for a missing or empty file, a malformed row,
    NaN/inf values, stamps that do not strictly increase, or non-unit quaternions. Dropped
    duplicate rows are reported with a warning.
    """
    traj = tum.read_tum(path)
    for repair, count in traj.repairs.items():
        warnings.warn(f"{path}: {repair.replace('_', ' ')}: {count}", stacklevel=2)
    return to_evo(traj, name=name if name is not None else str(path))


@dataclass(frozen=True)
class Run:
    """One configuration's result: its label, folder, trajectory file, trajectory and the run
    folder's records (``run.json``, ``timing.json``, configuration; empty for a bare TUM file)."""

    label: str
    directory: Path
    trajectory_path: Path
    trajectory: PoseTrajectory3D
    folder: RunFolder


def load_runs(runs: Sequence[str | PathLike]) -> list[Run]:
    """Read every run's trajectory; raise :class:`VimuError` naming a missing file.

    Each entry is a run folder holding ``trajectory.tum`` or a TUM file itself; a file not
    named ``trajectory.tum`` is labelled by its stem.
    """
    folders = [read_run(r) for r in runs]
    counts = Counter(f.label for f in folders)
    out = []
    for f in folders:
        label = f.label
        if counts[label] > 1:
            path = f.trajectory_path
            label = f"{label} [{path.stem if path.name != TRAJECTORY_FILE else f.directory.resolve().name}]"
        out.append(Run(label, f.directory, f.trajectory_path, read_tum(f.trajectory_path, name=label), f))
    dupes = [label for label, n in Counter(r.label for r in out).items() if n > 1]
    if dupes:
        raise VimuError(f"two runs give the same configuration label {dupes[0]!r}", source="RUN_DIR")
    return out
