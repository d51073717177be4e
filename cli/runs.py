"""Glue between a run configuration and the library: load the dataset, build the IMU source,
run VIO or dead reckoning, write the run folder. Lives in the CLI layer because ``vimu.vio``
must not import ``vimu.datasets``.

A run folder holds ``trajectory.tum`` (body poses in the VIO world frame, since ground truth
is of the body), ``trajectory_src.tum`` (the IMU source's own frame), ``timing.json``
(per-module seconds, real-time factor), ``run.json`` (IMU source, noise model, back-end
counters, initialization, ``vision`` health) and ``config.resolved.yaml``.
"""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.core.sequence import Sequence
from vimu.datasets.tum import write_tum
from vimu.vio.config import RunConfig, dump
from vimu.vio.imu_source import ImuSource, SingleImu, VirtualImu
from vimu.vio.pipeline import RunResult, run_dead_reckoning, run_vio


def _imu_chain(config: RunConfig) -> Path | None:
    """``dataset.imu_chain``, else ``kalibr_imu_chain.yaml`` in (or beside) the dataset, else None."""
    if config.imu_chain is not None:
        if not config.imu_chain.is_file():
            raise VimuError("file not found", source=config.imu_chain, field="dataset.imu_chain")
        return config.imu_chain
    path = config.dataset_path
    for folder in (path, path.parent) if path.is_dir() else (path.parent,):
        if (folder / "kalibr_imu_chain.yaml").is_file():
            return folder / "kalibr_imu_chain.yaml"
    return None


def load_sequence(config: RunConfig, *, progress: bool = True) -> Sequence:
    """Read the configured dataset (``asl`` folder, ``magpie`` drive or ROS ``bag``)."""
    from vimu.datasets.kalibr import read_imu_chain

    path, fmt = config.dataset_path, config.dataset_format
    if not path.exists():
        raise VimuError("dataset not found", source=path, field="dataset.path")
    chain = _imu_chain(config)
    if fmt == "magpie":
        from vimu.datasets.magpie import read_magpie

        return read_magpie(path, imu_chain=chain)
    calibrations = read_imu_chain(chain) if chain is not None else None
    if fmt == "asl":
        from vimu.datasets.euroc import read_euroc

        seq = read_euroc(path)
        if calibrations:
            # An ASL folder's sensor.yaml has no intrinsics; the Kalibr chain does.
            seq.calibrations.update(calibrations)
        return seq
    from vimu.datasets.rosbag import read_bag

    return read_bag(path, calibrations=calibrations, progress=progress)


def build_source(seq: Sequence, config: RunConfig) -> ImuSource:
    if config.source_kind == "single":
        return SingleImu.from_sequence(seq, config.source_imus[0], config.noise)
    return VirtualImu.from_sequence(seq, config.source_imus, config.noise)


def execute(seq: Sequence, source: ImuSource, config: RunConfig, *, progress: bool = True) -> RunResult:
    """VIO when the configured camera exists, else IMU-only dead reckoning."""
    if config.camera in seq.cameras:
        return run_vio(seq, source, config.camera, progress=progress, **config.vio_kwargs())
    start = seq.time_span_ns()[0]
    common = {k: v for k, v in config.vio_kwargs().items() if k in ("init_window_s", "start_s", "duration_s")}
    return run_dead_reckoning(start, source, **common)


def write_run(out: str | PathLike, config: RunConfig, source: ImuSource, result: RunResult) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_tum(out / "trajectory.tum", result.trajectory)
    write_tum(out / "trajectory_src.tum", result.trajectory_src)
    (out / "timing.json").write_text(json.dumps(result.timing, indent=2))
    run = {
        "mode": result.mode,
        "label": config.label,
        "trajectory_frame": "body in world (gravity-aligned, Z up; IMU source starts at the origin, yaw 0)",
        "imu_source": source.summary(),
        "initialization": result.init,
        "stats": result.stats,
    }
    if result.vision is not None:
        run["vision"] = result.vision.to_dict()
    (out / "run.json").write_text(json.dumps(run, indent=2, default=str))
    dump(config, out / "config.resolved.yaml")
    return out
