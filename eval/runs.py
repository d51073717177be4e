"""Reading what is evaluated: TUM trajectories and run folders.

TUM files are parsed by :func:`vimu.datasets.tum.read_tum`, whose errors name the file, line
and field, and whose one documented repair (dropping rows that exactly repeat the previous
one, as Tango writes them) is reported as a warning and kept in ``traj.meta["repairs"]``.

Run folders are as ``vimu run`` writes them: ``trajectory.tum`` plus ``config.resolved.yaml``.

The configuration's label is, in order: the config's top-level ``name``; its IMU source
(``single: imu3`` -> ``imu3``, ``virtual: [imu1, imu2]`` -> ``virtual(imu1+imu2)``); the
folder name. Labels that collide get the folder name appended so no configuration hides
another in the report.
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import yaml
from evo.core.trajectory import PoseTrajectory3D

from vimu.core.errors import VimuError
from vimu.datasets import tum
from vimu.eval.trajectory import to_evo

TRAJECTORY_FILE = "trajectory.tum"
CONFIG_FILE = "config.resolved.yaml"
# Keys under which a run config may name its IMU source.
_IMU_KEYS = ("imu_source", "imu")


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
    """One configuration's result: its label, folder, trajectory file and trajectory."""

    label: str
    directory: Path
    trajectory_path: Path
    trajectory: PoseTrajectory3D


def _imu_label(spec: object) -> str | None:
    if isinstance(spec, str):
        return spec
    if not isinstance(spec, dict):
        return None
    if isinstance(spec.get("single"), str):
        return spec["single"]
    members = spec.get("virtual")
    if isinstance(members, list | tuple) and members:
        return "virtual(" + "+".join(str(m) for m in members) + ")"
    return None


def run_label(run_dir: str | PathLike) -> str:
    """The configuration label of a run folder (see module docstring)."""
    run_dir = Path(run_dir)
    config_path = run_dir / CONFIG_FILE
    if config_path.is_file():
        try:
            config = yaml.safe_load(config_path.read_text())
        except yaml.YAMLError as err:
            raise VimuError(f"not valid YAML: {err}", source=config_path) from err
        if isinstance(config, dict):
            if isinstance(config.get("name"), str) and config["name"].strip():
                return config["name"].strip()
            for key in _IMU_KEYS:
                label = _imu_label(config.get(key))
                if label:
                    return label
    return run_dir.resolve().name


def _locate(run: Path) -> tuple[Path, Path]:
    """(folder, trajectory file) of a RUN_DIR argument; a TUM file itself is accepted too."""
    if run.is_file():
        return run.parent, run
    if not run.is_dir():
        raise VimuError("run folder not found", source=run)
    path = run / TRAJECTORY_FILE
    if not path.is_file():
        raise VimuError(f"run folder has no {TRAJECTORY_FILE}", source=path)
    return run, path


def load_runs(runs: Sequence[str | PathLike]) -> list[Run]:
    """Read every run's trajectory; raise :class:`VimuError` naming a missing file.

    Each entry is a run folder holding ``trajectory.tum`` or a TUM file itself; a file not
    named ``trajectory.tum`` is labelled by its stem.
    """
    located = [_locate(Path(r)) for r in runs]
    labels = [run_label(folder) if path.name == TRAJECTORY_FILE else path.stem for folder, path in located]
    counts = Counter(labels)
    out = []
    for (folder, path), label in zip(located, labels, strict=True):
        if counts[label] > 1:
            label = f"{label} [{path.stem if path.name != TRAJECTORY_FILE else folder.resolve().name}]"
        out.append(Run(label, folder, path, read_tum(path, name=label)))
    dupes = [label for label, n in Counter(r.label for r in out).items() if n > 1]
    if dupes:
        raise VimuError(f"two runs give the same configuration label {dupes[0]!r}", source="RUN_DIR")
    return out
