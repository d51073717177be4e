"""``vimu fdir``: fault detection and isolation over member IMU CSVs: statistic plot, events, scores."""

from __future__ import annotations

import warnings
from pathlib import Path

from vimu.members import add_fdir_arguments, fdir_config, format_fdir, load_streams

# The detector, the readers and the plot are imported where they run: `vimu fdir --help` needs
# none of them (they bring numpy, scipy and matplotlib, ~1.3 s).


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
    import numpy as np

    from vimu.datasets.fault_truth import events_document, read_fault_truth, write_json
    from vimu.eval.fdir_plot import plot_fdir
    from vimu.fusion.fdir import fdir_fusion, glr_scores, score_events
    from vimu.fusion.virtual import FusionConfig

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
        for test, (T, h) in (("chi2", (tr.T, tr.h)), ("mean", (tr.Tb, tr.hb)), ("variance", (tr.Tv, tr.hv))):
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
