"""The run folder: the one module that writes, reads and labels a run.

A run folder holds ``trajectory.tum`` (body poses in the VIO world frame, since ground truth
is of the body), ``trajectory_src.tum`` (the IMU source's own frame), ``timing.json``
(per-module seconds, real-time factor), ``run.json`` (label, IMU source, noise model, back-end
counters, initialization, ``vision`` health) and ``config.resolved.yaml`` (the configuration after
defaults and overrides: ``vimu run`` on it repeats the run).

A run's label is, in order: the configuration's ``name``; its IMU source's label
(:func:`vimu.vio.imu_source.source_label`: ``imu3``, ``virtual(imu1+imu2)``); the folder name.

:func:`run_configuration` is what ``vimu run`` does: dataset → IMU source → VIO (or IMU-only
dead reckoning) → run folder. It sits above ``vimu.vio`` and ``vimu.datasets`` because
``vimu.vio`` must not import ``vimu.datasets``.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory, Sequence
from vimu.core.yamlfile import load_yaml_text
from vimu.datasets import tum
from vimu.vio.imu_source import ImuSource, source_label

if TYPE_CHECKING:
    from vimu.vio.config import RunConfig
    from vimu.vio.pipeline import RunResult

TRAJECTORY_FILE = "trajectory.tum"
TRAJECTORY_SRC_FILE = "trajectory_src.tum"
TIMING_FILE = "timing.json"
RUN_FILE = "run.json"
CONFIG_FILE = "config.resolved.yaml"
TRAJECTORY_FRAME = "body in world (gravity-aligned, Z up; IMU source starts at the origin, yaw 0)"


def label(config: object) -> str | None:
    """The label a run configuration mapping gives its run: ``name``, else the IMU source's."""
    if not isinstance(config, dict):
        return None
    name = config.get("name")
    if isinstance(name, str) and name.strip():
        return name.strip()
    return source_label(config.get("imu_source"))


# --- running ---------------------------------------------------------------------------------


def load_sequence(config: RunConfig, *, progress: bool = True) -> Sequence:
    """Read the configured dataset (``asl``, ``magpie``, ``dso``, ``bag``, or ``auto``-detected)."""
    from vimu.datasets.load import load_dataset

    return load_dataset(
        config.dataset_path, config.dataset_format, imu_chain=config.imu_chain, progress=progress
    )


def build_source(seq: Sequence, config: RunConfig) -> ImuSource:
    """The configured IMU source (``imu_source:`` through the registry) over ``seq``; a
    ``noise: file:IMU.yaml`` (a Kalibr IMU file, e.g. ``vimu allan``'s) is read here."""
    from vimu.vio.imu_source import GivenNoise

    kind, _, arg = config.noise.partition(":")
    if kind != "file":
        return config.source.build(seq, config.noise)
    from vimu.datasets.noise_yaml import read_kalibr_imu_yaml

    path = Path(arg)
    if not path.is_file():
        raise VimuError("file not found (noise: file:IMU.yaml)", source=path, field="noise")
    densities, _ = read_kalibr_imu_yaml(path)
    return config.source.build(seq, GivenNoise(densities, f"file {path}"))


class SkippingLoader:
    """A camera loader that, with ``skip``, drops the frames it cannot decode (``run.skip_bad_frames``),
    recording each one's index and error, instead of stopping the run; without, its error says so."""

    def __init__(self, load: Callable[[int], object], skip: bool):
        self.load = load
        self.skip = skip
        self.skipped: list[dict] = []

    def __call__(self, index: int):
        from vimu.vio.prefetch import SkipFrame

        try:
            return self.load(index)
        except VimuError as err:
            if not self.skip:
                hint = f"{err.message}; vimu run --skip-bad-frames drops such frames and counts them"
                raise VimuError(hint, source=err.source, field=err.field) from None
            self.skipped.append({"frame": int(index), "error": str(err)})
            raise SkipFrame from err

    def summary(self) -> dict:
        return {"count": len(self.skipped), "frames": self.skipped}


def execute(seq: Sequence, source: ImuSource, config: RunConfig, *, progress: bool = True) -> RunResult:
    """VIO when the configured camera exists, else IMU-only dead reckoning."""
    from vimu.vio.pipeline import run_dead_reckoning, run_vio

    if config.camera in seq.cameras:
        cam = seq.cameras[config.camera]
        loader = cam.images = SkippingLoader(cam.images, config.skip_bad_frames)
        try:
            result = run_vio(seq, source, config.camera, progress=progress, **config.vio_kwargs())
        finally:
            cam.images = loader.load
        if config.skip_bad_frames:
            result.stats["frames_skipped"] = loader.summary()
        return result
    start = seq.time_span_ns()[0]
    common = {k: v for k, v in config.vio_kwargs().items() if k in ("init_window_s", "start_s", "duration_s")}
    return run_dead_reckoning(start, source, **common)


def run_record(
    config: RunConfig, source: ImuSource, result: RunResult, warned: list[str] | None = None
) -> dict:
    """The content of ``run.json``: what ran, on which source, the result's counters and the
    warnings the run raised (whole: a terminal shows them cut to one line)."""
    return {
        "mode": result.mode,
        "label": config.label,
        "trajectory_frame": TRAJECTORY_FRAME,
        "imu_source": source.summary(),
        "initialization": result.init,
        "stats": result.stats,
        **({"vision": result.vision.to_dict()} if result.vision is not None else {}),
        "warnings": list(warned or []),
    }


def write_run(
    out: str | PathLike,
    config: RunConfig,
    source: ImuSource,
    result: RunResult,
    warned: list[str] | None = None,
) -> Path:
    """Write the run folder ``out`` (see the module docstring); returns it."""
    from vimu.vio.config import dump

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tum.write_tum(out / TRAJECTORY_FILE, result.trajectory)
    tum.write_tum(out / TRAJECTORY_SRC_FILE, result.trajectory_src)
    (out / TIMING_FILE).write_text(json.dumps(result.timing, indent=2))
    (out / RUN_FILE).write_text(json.dumps(run_record(config, source, result, warned), indent=2, default=str))
    dump(config, out / CONFIG_FILE)
    return out


@contextmanager
def recorded_warnings() -> Iterator[list[str]]:
    """Record the warnings raised inside instead of printing them: the yielded list is filled,
    on exit, with each message as one line (whitespace collapsed), in order, repeats kept."""
    texts: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        yield texts
    texts.extend(" ".join(str(w.message).split()) for w in caught)


@dataclass
class Executed:
    """One configuration run: its source, result and folder."""

    source: ImuSource
    result: RunResult
    directory: Path
    warnings: list[str] = field(default_factory=list)  # whole texts, as in run.json


def run_configuration(
    config: RunConfig,
    out: str | PathLike,
    *,
    seq: Sequence | None = None,
    progress: bool = True,
    on_source: Callable[[ImuSource], object] | None = None,
) -> Executed:
    """Dataset (or the already loaded ``seq``) → IMU source → VIO or dead reckoning → run folder
    ``out``. ``on_source`` is called with the built source before the (long) run starts.

    The library's warnings of the source and the run (an unobservable axis, poor vision health)
    are recorded, written whole to ``run.json`` and returned in :attr:`Executed.warnings`."""
    seq = seq if seq is not None else load_sequence(config, progress=progress)
    with recorded_warnings() as warned:
        source = build_source(seq, config)
        if on_source is not None:
            on_source(source)
        result = execute(seq, source, config, progress=progress)
    return Executed(source, result, write_run(out, config, source, result, warned), warned)


# --- reading ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunFolder:
    """A run folder read back: its label, trajectory file and what else it holds (empty when absent)."""

    directory: Path
    label: str
    trajectory_path: Path
    run: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)

    def trajectory(self) -> PoseTrajectory:
        return tum.read_tum(self.trajectory_path)


def _mapping(path: Path) -> dict:
    """The top-level mapping of a run folder's JSON or YAML file; {} when absent or not a mapping."""
    if not path.is_file():
        return {}
    if path.suffix != ".json":
        doc = load_yaml_text(path.read_text(), path)
        return doc if isinstance(doc, dict) else {}
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise VimuError(f"not valid JSON: {err}", source=path) from err
    return doc if isinstance(doc, dict) else {}


def run_label(run_dir: str | PathLike) -> str:
    """The label of a run folder (see the module docstring)."""
    run_dir = Path(run_dir)
    return label(_mapping(run_dir / CONFIG_FILE)) or run_dir.resolve().name


def vision_summary(run: RunFolder) -> str:
    """The run's one-line vision health, from its ``run.json``."""
    from vimu.vio.health import VisionHealth

    if "vision" in run.run:
        return VisionHealth.from_dict(run.run["vision"]).summary()
    if run.run.get("mode") == "dead_reckoning":
        return "vision: imu_only (dead reckoning)"
    return "vision: unknown (run.json has no vision block)"


def read_run(run: str | PathLike) -> RunFolder:
    """A run folder, or a TUM file standing for its run (labelled by its stem unless it is a
    folder's ``trajectory.tum``). Raises :class:`VimuError` naming a missing folder or file."""
    run = Path(run)
    if run.is_file():
        folder, path = run.parent, run
    elif not run.is_dir():
        raise VimuError("run folder not found", source=run)
    else:
        folder, path = run, run / TRAJECTORY_FILE
        if not path.is_file():
            raise VimuError(f"run folder has no {TRAJECTORY_FILE}", source=path)
    if path.name != TRAJECTORY_FILE:
        return RunFolder(folder, path.stem, path)
    config = _mapping(folder / CONFIG_FILE)
    return RunFolder(
        folder,
        label(config) or folder.resolve().name,
        path,
        run=_mapping(folder / RUN_FILE),
        config=config,
        timing=_mapping(folder / TIMING_FILE),
    )
