"""``vimu allan``: Allan deviation, IEEE 952 noise fit and Kalibr/GTSAM noise of one IMU CSV."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError
from vimu.datasets.imu_csv import read_imu_csv
from vimu.datasets.kalibr import read_imu_chain
from vimu.datasets.noise_yaml import write_kalibr_imu_yaml
from vimu.eval.allan_plot import plot_allan
from vimu.fusion.allan import DEFAULT_JITTER_TOLERANCE, DEFAULT_MAX_GAPS, ONE_SIGMA
from vimu.fusion.allan_report import CHANNELS, AllanOptions, allan_report
from vimu.fusion.correction import correct
from vimu.members import require_file


def register(sub) -> None:
    p = sub.add_parser(
        "allan",
        description="IN has columns t,gx,gy,gz,ax,ay,az (t integer ns; rad/s; m/s^2), or the EuRoC "
        "imu0/data.csv header. Writes DIR/allan.json, DIR/allan.png and DIR/imu.yaml. Stamp intervals "
        "longer than 1.5 periods are gaps (listed with their times and lengths); the others are jitter. "
        "A record with up to --max-gaps gaps and jitter within --jitter-tolerance is analysed segment "
        "by segment; any other is refused unless --resample is given (linear interpolation onto a "
        "uniform grid; the repair is reported). The record should be static: motion is detected and "
        "reported, and then the fitted values are upper bounds.",
    )
    p.add_argument("input", type=Path, metavar="IN.csv")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    p.add_argument("--rate", type=float, default=None, help="nominal rate in Hz (default: from the stamps)")
    p.add_argument(
        "--resample", action="store_true", help="interpolate a non-uniform record onto a uniform grid"
    )
    p.add_argument(
        "--max-gaps",
        type=int,
        default=DEFAULT_MAX_GAPS,
        help="most gaps analysed segment by segment (default %(default)s)",
    )
    p.add_argument(
        "--jitter-tolerance",
        type=float,
        default=DEFAULT_JITTER_TOLERANCE,
        help="largest |dt - period| / period accepted as uniform (default %(default)s)",
    )
    p.add_argument("--start", type=float, default=None, help="use samples from this many s after the first")
    p.add_argument("--stop", type=float, default=None, help="use samples up to this many s after the first")
    p.add_argument("--grid", choices=("log", "octave"), default="log", help="tau grid (default log)")
    p.add_argument("--per-decade", type=int, default=10, help="tau values per decade on the log grid")
    p.add_argument("--confidence", type=float, default=ONE_SIGMA, help="confidence level (default 1 sigma)")
    p.add_argument(
        "--max-tau-fraction", type=float, default=0.1, help="fit only tau <= this fraction of the record"
    )
    p.add_argument("--quantization", action="store_true", help="also fit quantization noise Q")
    p.add_argument("--ramp", action="store_true", help="also fit rate ramp R")
    p.add_argument(
        "--inflation", type=float, default=1.0, help="noise inflation for imu.yaml (kept separate)"
    )
    p.add_argument("--rostopic", default="/imu0", help="rostopic written to imu.yaml")
    p.add_argument(
        "--members",
        nargs="+",
        type=Path,
        default=None,
        metavar="CSV",
        help="IN is a virtual IMU (vimu fuse): also fit these member CSVs and compare IN's noise with "
        "the noise predicted through the fusion map (needs --calib; stems name Kalibr entries)",
    )
    p.add_argument("--calib", type=Path, default=None, help="Kalibr IMU-chain YAML of the members")
    p.add_argument(
        "--reference", default="centroid", help="virtual frame used by vimu fuse (default centroid)"
    )
    p.set_defaults(run=run)


def _fmt(coef) -> str:
    if coef.value is not None:
        return f"{coef.value:.3e}"
    if coef.upper_bound is not None and coef.fitted:
        return f"<{coef.upper_bound:.2e}"
    return "-"


def _options(args) -> AllanOptions:
    return AllanOptions(
        rate_hz=args.rate,
        jitter_tolerance=args.jitter_tolerance,
        max_gaps=args.max_gaps,
        resample=args.resample,
        grid=args.grid,
        per_decade=args.per_decade,
        confidence=args.confidence,
        max_tau_fraction=args.max_tau_fraction,
        quantization=args.quantization,
        ramp=args.ramp,
    )


def _members(args) -> tuple[dict, dict, dict]:
    """The member CSVs corrected into their IMU frames (keyed by Kalibr entry = file stem), the
    chain, and each member's file."""
    for path in args.members:
        require_file(path, "--members")
    calibs = read_imu_chain(args.calib)
    names = [p.stem for p in args.members]
    missing = [n for n in names if n not in calibs]
    if missing:
        raise VimuError(
            f"no entry '{missing[0]}' in the calibration (it has {', '.join(calibs)}); name each "
            "member CSV after its Kalibr entry",
            source=args.calib,
            field=missing[0],
        )
    members = {n: correct(read_imu_csv(p), calibs[n]) for p, n in zip(args.members, names, strict=True)}
    return members, calibs, {n: str(p) for p, n in zip(args.members, names, strict=True)}


def run(args) -> int:
    require_file(args.input, "IN.csv")
    samples = read_imu_csv(args.input)
    if args.start is not None or args.stop is not None:
        rel = (samples.t_ns - samples.t_ns[0]) * 1e-9
        keep = (rel >= (args.start or 0.0)) & (rel <= (np.inf if args.stop is None else args.stop))
        if keep.sum() < 3:
            raise VimuError(
                f"the window {args.start}..{args.stop} s holds {int(keep.sum())} samples "
                f"(the record spans {rel[-1]:.3f} s)",
                source=args.input,
                field="--start/--stop",
            )
        samples = samples.slice(keep)
    members = calibs = sources = None
    if args.members:
        if args.calib is None:
            raise VimuError("--members needs --calib (the members' Kalibr IMU chain)", field="--calib")
        members, calibs, sources = _members(args)
    report = allan_report(
        samples,
        _options(args),
        source=str(args.input),
        window_s=(args.start, args.stop),
        inflation=args.inflation,
        members=members,
        calibs=calibs,
        reference=args.reference,
        member_sources=sources,
    )
    allan, fits, motion, noise = report.allan, report.fits, report.motion, report.noise
    sampling, cleaning, prediction = allan.sampling, samples.cleaning, report.prediction

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "allan.json").write_text(json.dumps(report.to_dict(), indent=1))
    title = f"{args.input.name}: {allan.duration_s:.0f} s at {allan.rate_hz:.4g} Hz"
    if not report.trustworthy:
        title += " (NOT a static record: upper bounds)" if not motion.static else " (poor model fit)"
    plot_allan(allan, fits, out / "allan.png", title=title)
    write_kalibr_imu_yaml(out / "imu.yaml", noise, rostopic=args.rostopic)

    print(f"{args.input}: {sampling.summary()}")
    if cleaning is not None and (cleaning.n_duplicates or cleaning.n_reordered):
        print(f"stamps: {cleaning.n_duplicates} duplicates dropped, {cleaning.n_reordered} reordered")
    if not motion.static:
        print("NOT A STATIC RECORD: every value below is an upper bound, not a noise parameter")
    print("'<x' = not identified (no region where the term dominates): x is an upper bound")
    print(f"{'ch':3} {'white':>11} {'bias_inst':>11} {'rand_walk':>11}  white U*sqrt(s), B U, K U/sqrt(s)")
    for name in CHANNELS:
        f = fits[name]
        print(
            f"{name:3} {_fmt(f['white']):>11} {_fmt(f['bias_instability']):>11} {_fmt(f['random_walk']):>11}"
            f"  U = {'rad/s' if name[0] == 'g' else 'm/s^2'}"
        )
    d = noise.densities
    print(
        f"imu.yaml (inflation {noise.inflation:g}): gyro {d.gyro_white:.3e} rad/s/sqrt(Hz), "
        f"{d.gyro_walk:.3e} rad/s^2/sqrt(Hz); accel {d.accel_white:.3e} m/s^2/sqrt(Hz), "
        f"{d.accel_walk:.3e} m/s^3/sqrt(Hz)"
    )
    if prediction is not None:
        count = len(prediction["members"])
        print(f"predicted from {count} members through the fusion map (fitted / predicted):")
        for q, row in prediction["comparison"].items():
            ratios = ", ".join("n.i." if r is None else f"{r:.3f}" for r in row["ratio"])
            pred = ", ".join(f"{v:.3e}" for v in row["predicted"])
            print(f"  {q:11} predicted [{pred}] {row['unit']}; ratio x,y,z: {ratios}")
    for w in report.warnings:
        print(f"warning: {w}")
    print(f"wrote {out / 'allan.json'}, {out / 'allan.png'}, {out / 'imu.yaml'}")
    return 0
