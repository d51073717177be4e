"""``vimu study scaling``: the paper's scaling study (Table 1, Figure 1) from simulation.
``vimu study vio-scaling``: VIO accuracy against the number of fused IMUs, a ready sweep."""

from __future__ import annotations

import json
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.terminal import add_wide, paragraph, table

# The study, its tables and its plot are imported where they run: `vimu study --help` needs
# none of them (they bring numpy, scipy and matplotlib, ~1.0 s).

# The terminal's Table 1: SI columns only (the paper's units are in table1.md and table1.csv).
_SHORT = {"gyro_white": "ARW", "accel_white": "VRW", "gyro_walk": "gyro RRW", "accel_walk": "accel RRW"}


def parse_n(text: str) -> list[int]:
    """``1..18``, ``1,2,4,8`` or a mix (``1..4,8,16``)."""
    values: list[int] = []
    try:
        for part in text.split(","):
            if ".." in part:
                a, b = (int(v) for v in part.split(".."))
                values.extend(range(a, b + 1))
            else:
                values.append(int(part))
    except ValueError:
        raise VimuError(f"expected e.g. '1..18' or '1,2,4,8', got '{text}'", field="--n") from None
    if not values or min(values) < 1:
        raise VimuError(f"N values must be >= 1, got '{text}'", field="--n")
    return values


def register(sub) -> None:
    p = sub.add_parser("study")
    studies = p.add_subparsers(dest="study", metavar="STUDY", required=True)
    s = studies.add_parser(
        "scaling",
        help="noise of the virtual IMU against the number of fused MEMS IMUs",
        description="Simulates a static array of max(N) MEMS IMUs (white noise + bias random walk by "
        "default), fuses the first N for each N with vimu's fusion, fits the Allan deviation of each "
        "output and compares with one MEMS IMU, a tactical IMU and the prediction from the member fits. "
        "Writes DIR/table1.md, DIR/table1.csv, DIR/scaling.png and DIR/study.json.",
    )
    s.add_argument("--n", default="1..18", help="N values, e.g. 1..18 or 1,2,4,8 (default %(default)s)")
    s.add_argument("--out", required=True, type=Path, metavar="DIR")
    s.add_argument("--layout", choices=("axes", "cube"), default="axes", help="array layout (default axes)")
    s.add_argument("--spacing", type=float, default=0.1, help="axes spacing / cube edge in m (default 0.1)")
    s.add_argument(
        "--reference",
        default="centroid",
        help="virtual frame: centroid or a member, e.g. imu1 (default centroid)",
    )
    s.add_argument("--mems-preset", default="mems-datasheet", help="MEMS preset (default %(default)s)")
    s.add_argument("--tactical-preset", default="tactical", help="tactical preset (default %(default)s)")
    s.add_argument("--full-noise", action="store_true", help="add bias instability, turn-on bias and LSB")
    s.add_argument("--duration", type=float, default=3600.0, help="array record length, s (default 3600)")
    s.add_argument(
        "--tactical-duration", type=float, default=21600.0, help="tactical record length, s (default 21600)"
    )
    s.add_argument("--rate", type=float, default=100.0, help="sample rate, Hz (default 100, as the paper)")
    s.add_argument("--seed", type=int, default=0)
    add_wide(s)
    v = studies.add_parser(
        "vio-scaling",
        help="VIO ATE against the number of fused IMUs (1..max) over seeds, as a sweep",
        description="Writes DIR/vio-scaling.yaml, a sweep of the synthetic PRESET x seeds x the first N IMUs "
        "fused (N = 1..max; N = 1 is imu1 alone), and runs it like `vimu sweep` (same engine, cache and "
        "resume): DIR/summary.csv has one row per N with the mean ATE and its 95%% CI over seeds, "
        "DIR/ate_vs_imus.png the figure, DIR/report.html everything.",
    )
    v.add_argument("--out", required=True, type=Path, metavar="DIR")
    v.add_argument("--preset", default="hallway", help="synthetic preset (default hallway)")
    v.add_argument("--seeds", type=int, default=5, metavar="K", help="seeds 0..K-1 (default 5)")
    v.add_argument(
        "--duration", type=float, default=60.0, metavar="S", help="sequence length, s (default 60)"
    )
    v.add_argument("--max-imus", type=int, default=5, metavar="N", help="fuse 1..N IMUs (default 5)")
    v.add_argument("--noise", default="calibration", help="noise model of every run (default calibration)")
    where = v.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, default=2, metavar="N", help="local worker processes (default 2)"
    )
    where.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask cluster")
    v.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def vio_scaling_sweep(preset: str, seeds: int, duration_s: float, max_imus: int, noise: str) -> dict:
    """The sweep file of ``vimu study vio-scaling``."""
    if seeds < 1:
        raise VimuError("need at least one seed", field="--seeds")
    if max_imus < 1:
        raise VimuError("need at least one IMU", field="--max-imus")
    imus = [f"imu{k}" for k in range(1, max_imus + 1)]
    return {
        "name": f"vio-scaling-{preset}",
        "base": {"noise": noise},
        "axes": {
            "dataset": [
                {
                    "synthetic": preset,
                    "duration_s": duration_s,
                    "n_imus": max_imus,
                    "seeds": list(range(seeds)),
                    "name": preset,
                }
            ],
            "imu_source": [{"generate": {"imus": imus, "prefixes": list(range(1, max_imus + 1))}}],
        },
    }


def run_vio_scaling(args) -> int:
    import yaml

    from vimu.main import main

    doc = vio_scaling_sweep(args.preset, args.seeds, args.duration, args.max_imus, args.noise)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "vio-scaling.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    argv = ["sweep", str(path), "--out", str(args.out)]
    argv += ["--scheduler", args.scheduler] if args.scheduler else ["--workers", str(args.workers)]
    return main(argv + (["--no-progress"] if args.no_progress else []))


def _axis_mean(values) -> float:
    import numpy as np

    v = np.asarray(values, dtype=float)
    return float(np.mean(v[np.isfinite(v)])) if np.isfinite(v).any() else float("nan")


def terminal_table(study) -> str:
    """Table 1 in SI units within 100 columns: axis means, '<x' for an unidentified term."""
    import numpy as np

    cfg = study.config
    intro = (
        f"Table 1: {cfg['duration_s']:g} s at {cfg['rate_hz']:g} Hz "
        f"(tactical {cfg['tactical_duration_s']:g} s), MEMS {cfg['mems_preset']}, seed {cfg['seed']}; "
        "axis means of the IEEE 952 fits; '<x' = not "
        "identified (x is an upper bound). Units: ARW rad/sqrt(s), VRW m/s/sqrt(s), gyro RRW "
        "rad/s/sqrt(s), accel RRW m/s^2/sqrt(s). Paper units, predictions and injected values: "
        "table1.md / table1.csv (or --wide)."
    )
    arw1 = next(
        _axis_mean(r.fitted["gyro_white"]) for r in study.rows if r.kind == "virtual" and r.n_imus == 1
    )
    rows = []
    for r in study.rows:
        cells = [r.label.replace(", one IMU", "")]
        for q in _SHORT:
            v = _axis_mean(r.fitted[q])
            cells.append(f"{v:.3e}" if np.isfinite(v) else f"<{np.nanmax(r.upper[q]):.2e}")
        ratio = _axis_mean(r.fitted["gyro_white"]) * np.sqrt(r.n_imus) / arw1
        cells.append(f"{ratio:.3f}" if r.kind == "virtual" else "")
        rows.append(cells)
    headers = ["IMU", *_SHORT.values(), "ARW*sqrt(N)/ARW(1)"]
    return paragraph(intro) + "\n\n" + table(headers, rows, right=(1, 2, 3, 4, 5))


def run(args) -> int:
    if args.study == "vio-scaling":
        return run_vio_scaling(args)
    import numpy as np

    from vimu.eval.scaling_plot import plot_scaling, table_csv, table_markdown
    from vimu.fusion.noise_predict import QUANTITIES, compare_rows, scaling_study

    ns = parse_n(args.n)
    study = scaling_study(
        ns,
        layout_name=args.layout,
        spacing=args.spacing,
        reference=args.reference,
        mems_preset=args.mems_preset,
        tactical_preset=args.tactical_preset,
        full_noise=args.full_noise,
        duration_s=args.duration,
        tactical_duration_s=args.tactical_duration,
        rate_hz=args.rate,
        seed=args.seed,
        progress=True,
    )
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "table1.md").write_text(table_markdown(study))
    (out / "table1.csv").write_text(table_csv(study))
    plot_scaling(study, out / "scaling.png")

    def clean(a):
        return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=float)]

    doc = {
        "config": study.config,
        "rows": [
            {
                "label": r.label,
                "kind": r.kind,
                "n_imus": r.n_imus,
                "rank_Y": r.rank_Y,
                "reduced_chi2_max": r.reduced_chi2,
                **{
                    q: {
                        "unit": QUANTITIES[q][3],
                        "fitted": clean(r.fitted[q]),
                        "upper_bound": clean(r.upper[q]),
                        "predicted": None if r.predicted is None else clean(r.predicted[q]),
                        "injected": clean(r.injected[q]),
                    }
                    for q in QUANTITIES
                },
            }
            for r in study.rows
        ],
        "predicted_vs_fitted": compare_rows(study),
    }
    (out / "study.json").write_text(json.dumps(doc, indent=1))
    tactical = next(r for r in study.rows if r.kind == "tactical")
    tac_arw = float(np.nanmean(tactical.fitted["gyro_white"]))
    beats = [
        r.n_imus for r in study.rows if r.kind == "virtual" and np.mean(r.fitted["gyro_white"]) < tac_arw
    ]
    print(table_markdown(study) if args.wide else terminal_table(study))
    print(f"virtual gyro ARW below the tactical IMU's ({tac_arw:.3e} rad/sqrt(s)) for N in {beats}")
    print(f"wrote table1.md, table1.csv, scaling.png, study.json to {out}")
    return 0
