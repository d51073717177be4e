"""``vimu fuse``: raw member IMU CSVs + Kalibr chain → one virtual-IMU CSV and a run summary."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

from vimu.core.errors import VimuError
from vimu.fusion import DEFAULT_MAX_GAP_PERIODS, DEFAULT_RANK_TOL
from vimu.members import add_fdir_arguments, fdir_config, format_fdir, load_streams
from vimu.terminal import add_wide, table, warning_line

if TYPE_CHECKING:
    from vimu.fusion.virtual import FusionSummary

# The fusion, the detector and the writers are imported where they run: `vimu fuse --help`
# needs none of them (they bring numpy and scipy, ~0.7 s).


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
    p.add_argument(
        "--fdir", action="store_true", help="detect and isolate faulty IMUs and re-fuse without them"
    )
    p.add_argument("--events", type=Path, default=None, help="with --fdir: write the FDIR events JSON here")
    add_fdir_arguments(p)
    add_wide(p)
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
    import numpy as np

    return np.array2string(np.asarray(values), precision=precision)


def _sigmas(values, precision: int) -> str:
    """[a b c] with an exact 0 (the NNLS bound) shown as 0*."""
    if values is None:
        return "-"
    return "[" + " ".join("0*" if v == 0.0 else f"{v:.{precision}g}" for v in values) + "]"


def format_summary(s: FusionSummary) -> str:
    """The summary within 100 columns (the JSON of --summary holds every number)."""
    import numpy as np

    span = (s.t_stop_ns - s.t_start_ns) * 1e-9
    lines = [
        f"IMUs: {len(s.names)} ({', '.join(s.names)}), reference {s.reference}, clock: {s.clock}",
        f"time span: {span:.3f} s ({s.t_start_ns} .. {s.t_stop_ns} ns)",
        f"epochs: {s.epochs_total} on the clock, {s.epochs_written} written; {s.epochs_reduced} fused from "
        f"fewer IMUs (gaps), {s.epochs_dropped} left out (too few IMUs)",
        f"Y singular values [m]: {np.array2string(np.array(s.singular_values_Y), precision=4)}, "
        f"rank {s.rank_Y} at tolerance {s.rank_tol:g}",
        f"noise gains (virtual sigma per unit IMU sigma): gyro {_vec(s.gain_gyro, 3)}, "
        f"accel {_vec(s.gain_accel, 3)}",
    ]
    if s.static_window_s:
        lines.append(f"static biases removed over {s.static_window_s[1] - s.static_window_s[0]:.2f} s")
    rows, at_bound = [], False
    for r in s.imus:
        at_bound |= bool(r.sigma_at_bound())
        rows.append(
            [r.name, r.cleaning.n_duplicates, r.cleaning.n_reordered, r.gaps, f"{r.gap_total_s:.3f}",
             r.epochs_missing, _sigmas(r.gyro_sigma, 4), _sigmas(r.accel_sigma, 3)]
        )  # fmt: skip
    headers = ["IMU", "dup", "reord.", "gaps", "gap s", "missing", "sigma gyro [rad/s]", "accel [m/s^2]"]
    lines.append(table(headers, rows, right=(1, 2, 3, 4, 5)))
    lines.append("(dup = duplicate stamps dropped, reord. = out-of-order sorted; sigma from the residuals)")
    if at_bound:
        lines.append("0* = at the fit's bound (sigma^2 >= 0): that axis's noise is not resolved, not zero")
    if s.virtual_gyro_sigma is not None:
        lines.append(
            f"virtual IMU sigma from those ({s.residual_epochs} epochs with all IMUs): "
            f"gyro {_vec(s.virtual_gyro_sigma, 4)} rad/s,"
        )
        lines.append(f"  accel {_vec(s.virtual_accel_sigma, 3)} m/s^2")
    return "\n".join(lines)


def run(args) -> int:
    from vimu.datasets.fault_truth import events_document, write_json
    from vimu.datasets.imu_csv import write_imu_csv
    from vimu.fusion.allan_report import json_safe
    from vimu.fusion.fdir import fdir_fusion
    from vimu.fusion.virtual import FusionConfig, virtual_imu

    if args.events and not args.fdir:
        raise VimuError("--events needs --fdir", field="--events")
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
    fdir = None
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        if args.fdir:
            fdir = fdir_fusion(streams, calibs, config, fdir_config(args), noise=args.fdir_noise)
            result = fdir.fusion
        else:
            result = virtual_imu(streams, calibs, config)
    caught = [str(w.message) for w in record]
    pointer = f"(see {args.summary.name})" if args.summary else "(see --wide)"
    for text in caught:
        print(warning_line(text, wide=args.wide, pointer=pointer), file=sys.stderr)
    if len(result.samples) == 0:
        raise VimuError("no epoch could be fused (do the streams overlap in time?)", field="t")
    write_imu_csv(args.out, result.samples)
    print(format_summary(result.summary))
    if fdir is not None:
        print(format_fdir(fdir.summary()))
        if args.events:
            write_json(args.events, events_document(fdir.fdir.events))
            print(f"wrote {len(fdir.fdir.events)} FDIR events to {args.events}")
    print(f"wrote {len(result.samples)} epochs to {args.out}")
    if args.summary:
        doc = result.summary.to_dict() | ({"fdir": fdir.summary()} if fdir is not None else {})
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        doc["warnings"] = caught
        args.summary.write_text(json.dumps(json_safe(doc), indent=2))
    return 0
