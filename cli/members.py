"""Shared by commands that take member IMU CSVs and a Kalibr chain (``fuse``, ``fdir``): reading
them, and the FDIR detector options."""

from __future__ import annotations

from pathlib import Path

from vimu.core.errors import VimuError
from vimu.fusion.fdir_config import NOISE_SOURCES, FdirConfig

# The readers (numpy) are imported where they run: the commands' `--help` builds the FDIR
# options from this module.


def require_file(path: Path, field: str) -> None:
    """A missing input file named as such, with the CSVs beside it (a misspelt name shows)."""
    if path.is_file():
        return
    folder = path.parent
    near = sorted(p.name for p in folder.glob(f"*{path.suffix}")) if folder.is_dir() else []
    hint = (
        f"; {folder} has {', '.join(near)}" if near else ("" if folder.is_dir() else f"; no folder {folder}")
    )
    raise VimuError(f"file not found{hint}", source=path, field=field)


def load_streams(paths: list[Path], calib_path: Path):
    """Read the CSVs and the chain; every stem must name a calibration entry."""
    from vimu.datasets.imu_csv import read_imu_csv
    from vimu.datasets.kalibr import read_imu_chain

    calibs = read_imu_chain(calib_path)
    if len(paths) < 2:
        raise VimuError(f"fusion needs at least 2 IMU CSVs, got {len(paths)}", field="IMU_CSV")
    streams = {}
    for path in paths:
        require_file(path, "IMU_CSV")
        if path.stem not in calibs:
            raise VimuError(
                f"no entry '{path.stem}' in {calib_path} (it has {', '.join(calibs)}); "
                "name each CSV after its Kalibr entry",
                source=path,
                field="file stem",
            )
        if path.stem in streams:
            raise VimuError("given twice", source=path)
        streams[path.stem] = read_imu_csv(path)
    return streams, calibs


def add_fdir_arguments(p) -> None:
    """Detector options shared by ``vimu fdir`` and ``vimu fuse --fdir``."""
    d = FdirConfig()
    p.add_argument(
        "--far",
        type=float,
        default=d.far_per_hour,
        metavar="PER_HOUR",
        help=f"target false alarms per hour (default {d.far_per_hour:g})",
    )
    p.add_argument(
        "--window",
        type=float,
        default=d.window_s,
        metavar="S",
        help=f"statistic window in s (default {d.window_s:g})",
    )
    p.add_argument(
        "--baseline",
        type=float,
        default=d.baseline_s,
        metavar="S",
        help=f"trailing parity baseline removed (slow biases), s (default {d.baseline_s:g})",
    )
    p.add_argument(
        "--persistence",
        default=f"{d.persistence[0]}/{d.persistence[1]}",
        metavar="K/N",
        help="latch after K of N epochs above the threshold (default %(default)s)",
    )
    p.add_argument(
        "--clear",
        type=float,
        default=None,
        metavar="S",
        help="clear a fault after S s of consistency (default: faults stay latched)",
    )
    p.add_argument(
        "--fdir-noise",
        default="residual",
        choices=NOISE_SOURCES,
        help="whitening: the fusion's residual noise estimate (default) or Kalibr's densities",
    )
    p.add_argument(
        "--test",
        default=d.tests,
        choices=("chi2", "bias", "both", "variance"),
        help="window chi-square, window-mean (bias GLR) test, both, or the window mean plus a "
        "per-channel variance test for zero-mean faults (default %(default)s)",
    )
    p.add_argument(
        "--noise-inflation",
        type=float,
        default=d.noise_inflation,
        help="factor on the whitening sigma (default %(default)s)",
    )


def fdir_config(args) -> FdirConfig:
    try:
        k, n = (int(v) for v in args.persistence.split("/"))
    except ValueError:
        raise VimuError(f"expected K/N, got {args.persistence!r}", field="--persistence") from None
    try:
        return FdirConfig(
            far_per_hour=args.far,
            window_s=args.window,
            baseline_s=args.baseline,
            persistence=(k, n),
            clear_s=args.clear,
            noise_inflation=args.noise_inflation,
            tests=args.test,
        )
    except VimuError as err:
        raise VimuError(err.message, field=f"--{err.field.replace('_s', '').replace('_', '-')}") from None


def format_fdir(summary: dict) -> str:
    import numpy as np

    lines = [
        f"FDIR: window {summary['window_epochs']} epochs at {summary['rate_hz']:.1f} Hz, parity dof "
        + ", ".join(f"{k} {v}" for k, v in summary["dof"].items())
        + ", thresholds chi2 "
        + ", ".join(f"{k} {v:.1f}" for k, v in summary["threshold"].items())
        + ", mean "
        + ", ".join(f"{k} {v:.1f}" for k, v in summary["bias_threshold"].items())
        + f", whitening: {summary['noise_source']}, robust dispersion chi2 "
        + ", ".join(f"{k} {v:.2f}" for k, v in summary["dispersion"].items())
        + ", mean "
        + ", ".join(f"{k} {v:.2f}" for k, v in summary["bias_dispersion"].items()),
    ]
    if not summary["events"]:
        lines.append("no fault detected")
    for e in summary["events"]:
        lines.append(
            f"  {e['kind']} {e['sensor']} {e['imu']} at {e['t_ns']} ns: {e['test']} test "
            f"{e['statistic']:.1f} > {e['threshold']:.1f}, isolation {e['isolation']}"
        )
    if summary["rejected_alarms"]:
        lines.append(f"  {len(summary['rejected_alarms'])} alarms no single IMU explains (not latched)")
    for s in summary["segments"]:
        lines.append(
            f"  from {s['t_ns']} ns: gyro {'+'.join(s['gyro_imus'])} "
            f"gain {np.round(s['gain_gyro'], 3).tolist()}, "
            f"accel {'+'.join(s['accel_imus'])} gain {np.round(s['gain_accel'], 3).tolist()}"
        )
    return "\n".join(lines)
