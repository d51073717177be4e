"""``vimu fuse``: raw member IMU CSVs + Kalibr chain → one virtual-IMU CSV and a run summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError
from vimu.datasets.imu_csv import read_imu_csv, write_imu_csv
from vimu.datasets.kalibr import read_imu_chain
from vimu.fusion.array import DEFAULT_RANK_TOL
from vimu.fusion.timealign import DEFAULT_MAX_GAP_PERIODS
from vimu.fusion.virtual import FusionConfig, FusionSummary, virtual_imu


def register(sub) -> None:
    p = sub.add_parser(
        "fuse",
        description="Each input CSV's file stem names its Kalibr entry (imu1.csv <-> imu1). Columns "
        "t,gx,gy,gz,ax,ay,az: t integer ns, rad/s, m/s^2 (specific force, gravity kept). The output has "
        "the same columns, in the virtual frame.",
    )
    p.add_argument("--calib", required=True, type=Path, help="Kalibr IMU-chain YAML")
    p.add_argument("--reference", default="centroid", help="virtual frame: 'centroid' or a member IMU name")
    p.add_argument(
        "--rate", type=float, default=None, help="output rate in Hz (default: the reference's stamps)"
    )
    p.add_argument("--out", required=True, type=Path, help="output CSV")
    p.add_argument(
        "--max-gap", type=float, default=DEFAULT_MAX_GAP_PERIODS, help="gap limit in nominal periods"
    )
    p.add_argument(
        "--rank-tol", type=float, default=DEFAULT_RANK_TOL, help="relative singular-value tolerance of Y"
    )
    p.add_argument("--weighted", action="store_true", help="weight IMUs by their calibration noise densities")
    p.add_argument(
        "--static",
        default=None,
        metavar="auto|T0:T1",
        help="remove static biases from a stationary window: 'auto' or start:stop in s from the first sample",
    )
    p.add_argument("--summary", type=Path, default=None, help="also write the summary as JSON here")
    p.add_argument("imus", nargs="+", type=Path, metavar="IMU_CSV")
    p.set_defaults(run=run)


def _static_window(text: str | None, t0_ns: int):
    from vimu.fusion.correction import StaticWindow

    if text is None or text == "auto":
        return text
    try:
        start, stop = (float(v) for v in text.split(":"))
    except ValueError:
        raise VimuError(f"expected 'auto' or START:STOP seconds, got '{text}'", field="--static") from None
    return StaticWindow(t0_ns + int(start * 1e9), t0_ns + int(stop * 1e9))


def _vec(values, precision: int) -> str:
    return np.array2string(np.asarray(values), precision=precision)


def format_summary(s: FusionSummary) -> str:
    span = (s.t_stop_ns - s.t_start_ns) * 1e-9
    lines = [
        f"IMUs: {len(s.names)} ({', '.join(s.names)}), reference {s.reference}, clock: {s.clock}",
        f"time span: {span:.3f} s ({s.t_start_ns} .. {s.t_stop_ns} ns)",
        f"epochs: {s.epochs_total} on the clock, {s.epochs_written} written, {s.epochs_reduced} fused from "
        f"fewer IMUs (gaps), {s.epochs_dropped} left out (fewer than the minimum IMUs)",
        f"Y singular values [m]: {np.array2string(np.array(s.singular_values_Y), precision=4)}, "
        f"rank {s.rank_Y} at tolerance {s.rank_tol:g}",
        f"noise gains (virtual sigma per unit IMU sigma) gyro: {_vec(s.gain_gyro, 3)}"
        f"  accel: {np.array2string(np.array(s.gain_accel), precision=3)}",
    ]
    if s.static_window_s:
        lines.append(f"static biases removed over {s.static_window_s[1] - s.static_window_s[0]:.2f} s")
    lines.append(
        "per IMU: duplicates dropped, out-of-order sorted, gaps > limit (total s), epochs missing,"
        " residual noise sigma gyro [rad/s] / accel [m/s^2]"
    )
    for r in s.imus:
        gs = "-" if r.gyro_sigma is None else np.array2string(np.array(r.gyro_sigma), precision=4)
        acc = "-" if r.accel_sigma is None else np.array2string(np.array(r.accel_sigma), precision=3)
        lines.append(
            f"  {r.name}: {r.cleaning.n_duplicates} dup, {r.cleaning.n_reordered} reordered, {r.gaps} gaps "
            f"({r.gap_total_s:.3f} s), {r.epochs_missing} missing, sigma {gs} / {acc}"
        )
    if s.virtual_gyro_sigma is not None:
        lines.append(
            f"virtual IMU sigma from those estimates: gyro {_vec(s.virtual_gyro_sigma, 4)}"
            f" rad/s, accel {np.array2string(np.array(s.virtual_accel_sigma), precision=3)} m/s^2"
            f" ({s.residual_epochs} epochs with all IMUs)"
        )
    return "\n".join(lines)


def load_streams(paths: list[Path], calib_path: Path):
    """Read the CSVs and the chain; every stem must name a calibration entry."""
    calibs = read_imu_chain(calib_path)
    if len(paths) < 2:
        raise VimuError(f"fusion needs at least 2 IMU CSVs, got {len(paths)}", field="IMU_CSV")
    streams = {}
    for path in paths:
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


def run(args) -> int:
    streams, calibs = load_streams(args.imus, args.calib)
    t0 = min(int(s.t_ns[0]) for s in streams.values())
    config = FusionConfig(
        reference=args.reference,
        rate_hz=args.rate,
        max_gap_periods=args.max_gap,
        rank_tol=args.rank_tol,
        weighted=args.weighted,
        static_window=_static_window(args.static, t0),
    )
    result = virtual_imu(streams, calibs, config)
    if len(result.samples) == 0:
        raise VimuError("no epoch could be fused (do the streams overlap in time?)", field="t")
    write_imu_csv(args.out, result.samples)
    print(format_summary(result.summary))
    print(f"wrote {len(result.samples)} epochs to {args.out}")
    if args.summary:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        args.summary.write_text(json.dumps(result.summary.to_dict(), indent=2, default=str))
    return 0
