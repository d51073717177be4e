"""``vimu fdir``: fault detection and isolation over member IMU CSVs: statistic plot, events, scores."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError
from vimu.datasets.fault_truth import events_document, read_fault_truth, write_json
from vimu.eval.fdir_plot import plot_fdir
from vimu.fusion.fdir import NOISE_SOURCES, FdirConfig, fdir_fusion, glr_scores, score_events
from vimu.fusion.virtual import FusionConfig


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
        choices=("chi2", "bias", "both"),
        help="window chi-square, window-mean (bias GLR) test, or both (default %(default)s)",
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


def register(sub) -> None:
    p = sub.add_parser(
        "fdir",
        help="detect and isolate IMU faults in member CSVs (statistic plot, events, scores vs truth)",
        description="Parity-space fault detection on the fusion's residuals, GLR isolation confirmed by "
        "leave-one-out re-fusion. Each CSV's file stem names its Kalibr entry.",
    )
    p.add_argument("--calib", required=True, type=Path, help="Kalibr IMU-chain YAML")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--truth", type=Path, default=None, help="faults.json from vimu inject / simulate --fault")
    p.add_argument("--reference", default="centroid")
    add_fdir_arguments(p)
    p.add_argument("imus", nargs="+", type=Path, metavar="IMU_CSV")
    p.set_defaults(run=run)


def run(args) -> int:
    from vimu.commands.fuse import load_streams

    streams, calibs = load_streams(args.imus, args.calib)
    truth = read_fault_truth(args.truth) if args.truth else None
    config = fdir_config(args)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unobservable-axis warning is in the summary
        out = fdir_fusion(
            streams, calibs, FusionConfig(reference=args.reference), config, noise=args.fdir_noise
        )
    res, st = out.fusion, out.stacks
    summary = out.summary()
    glr = {
        s: glr_scores(
            res.array,
            st,
            out.fdir.sigma[s] / (np.sqrt(st.var_factor)[:, None] * config.noise_inflation),
            s,
            config,
        )
        for s in ("gyro", "accel")
    }
    doc = {
        "imus": list(res.summary.names),
        "calibration": str(args.calib),
        **summary,
        "events": events_document(out.fdir.events),
        "events_detail": summary["events"],
    }
    for s, tr in out.fdir.traces.items():
        for test, (T, h) in (("chi2", (tr.T, tr.h)), ("mean", (tr.Tb, tr.hb))):
            fin = np.isfinite(h) & np.isfinite(T)
            ratio = T[fin] / h[fin]
            doc[f"{s}_{test}_over_threshold"] = {
                "epochs": int(fin.sum()),
                "max": float(ratio.max()) if ratio.size else None,
                "quantiles": {q: float(np.quantile(ratio, float(q))) for q in ("0.5", "0.9", "0.99", "0.999")}
                if ratio.size
                else None,
            }
    if truth is not None:
        doc["truth"] = truth
        doc["scores"] = score_events(out.fdir.events, truth, int(st.t_ns[-1]))
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "fdir.json", doc)
    png = plot_fdir(
        args.out / "fdir.png", st.t_ns, out.fdir.traces, glr, list(res.summary.names), out.fdir.events, truth
    )
    print(format_fdir(summary))
    for row in doc.get("scores", []):
        if row.get("fault"):
            delay = "-" if row["delay_s"] is None else f"{row['delay_s']:.3f} s"
            print(
                f"  truth {row['fault']}: detected {row['detected']}, delay {delay}, isolated {row['imu']} "
                f"({'correct' if row['correct'] else 'wrong'})"
            )
        else:
            print(f"  false alarm: {row['sensor']} {row['imu']} at {row['t_ns']} ns")
    print(f"wrote {args.out / 'fdir.json'} and {png}")
    return 0
