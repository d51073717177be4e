"""``vimu allan``: Allan deviation, IEEE 952 noise fit and Kalibr/GTSAM noise of one IMU CSV."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vimu.core.errors import VimuError
from vimu.fusion.allan import DEFAULT_JITTER_TOLERANCE, DEFAULT_MAX_GAPS, ONE_SIGMA
from vimu.terminal import add_wide, paragraph, table, warning_line

if TYPE_CHECKING:
    from vimu.fusion.allan_report import AllanOptions

# The readers, the fit, the report and the plot are imported where they run: `vimu allan
# --help` needs none of them (they bring scipy and matplotlib, ~1.5 s).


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
    add_wide(p)
    p.set_defaults(run=run)


def _unit_names(sensor: str) -> dict[str, str]:
    """Each fitted term's unit for ``sensor`` ``"g"`` or ``"a"`` (CONVENTIONS: noise)."""
    from vimu.fusion.noise_fit import units_for

    return units_for("rad/s" if sensor == "g" else "m/s^2")


def _units(sensor: str) -> str:
    """The fitted terms' units for ``sensor`` ``"g"`` or ``"a"``, on one line."""
    u = _unit_names(sensor)
    return f"N {u['white']}, B {u['bias_instability']}, K {u['random_walk']}"


def _densities(noise) -> list[str]:
    """The imu.yaml densities, the walks marked when they are upper bounds (not identified)."""
    d = noise.densities
    lines = [f"imu.yaml (largest axis x inflation {noise.inflation:g}):"]
    for sensor, white, walk, flags, key in (
        ("gyro", d.gyro_white, d.gyro_walk, noise.gyro_walk_identified, "g"),
        ("accel", d.accel_white, d.accel_walk, noise.accel_walk_identified, "a"),
    ):
        u = _unit_names(key)
        per_axis = noise.gyro_walk if sensor == "gyro" else noise.accel_walk
        if flags[int(np.argmax(per_axis))]:  # the largest axis, the one used, was identified
            k = f"K {walk:.3e} {u['random_walk']}"
        else:
            axes = "".join("xyz"[i] for i in range(3) if not flags[i])
            k = f"K <= {walk:.3e} {u['random_walk']} (upper bound: not identified on {axes})"
        lines.append(f"  {sensor:5} N {white:.3e} {u['white']}, {k}")
    return lines


def _channels() -> tuple[str, ...]:
    from vimu.fusion.allan_report import CHANNELS

    return CHANNELS


def grouped_warnings(warnings: list[str]) -> list[str]:
    """One line for the channels that share a warning (``gx: ...``, ``gy: ...``): their names, then
    the text without the parts that differ (numbers in parentheses; allan.json keeps each)."""
    groups: dict[str, list[str]] = {}
    texts: dict[str, str] = {}
    out: list[str] = []
    for w in warnings:
        name, sep, text = w.partition(": ")
        if not sep or name not in _channels():
            out.append(w)
            continue
        key = re.sub(r" \([^()]*\d[^()]*\)", "", text)
        if key not in groups:
            out.append(key)  # placeholder, filled below
        groups.setdefault(key, []).append(name)
        texts[key] = text
    return [
        (f"{', '.join(groups[w])}: " + (texts[w] if len(groups[w]) == 1 else w)) if w in groups else w
        for w in out
    ]


def _fmt(coef) -> str:
    if coef.value is not None:
        return f"{coef.value:.3e}"
    if coef.upper_bound is not None and coef.fitted:
        return f"<{coef.upper_bound:.2e}"
    return "-"


def _options(args) -> AllanOptions:
    from vimu.fusion.allan_report import AllanOptions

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
    from vimu.datasets.imu_csv import read_imu_csv
    from vimu.datasets.kalibr import read_imu_chain
    from vimu.fusion.correction import correct
    from vimu.members import require_file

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
    from vimu.datasets.imu_csv import read_imu_csv
    from vimu.datasets.noise_yaml import write_kalibr_imu_yaml
    from vimu.eval.allan_plot import plot_allan
    from vimu.fusion.allan_report import allan_report
    from vimu.members import require_file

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

    wide = args.wide
    print(paragraph(f"{args.input}: {sampling.summary()}", wide=wide))
    if cleaning is not None and (cleaning.n_duplicates or cleaning.n_reordered):
        print(f"stamps: {cleaning.n_duplicates} duplicates dropped, {cleaning.n_reordered} reordered")
    if not motion.static:
        print("NOT A STATIC RECORD: every value below is an upper bound, not a noise parameter")
    rows = [
        [name, *(_fmt(fits[name][t]) for t in ("white", "bias_instability", "random_walk"))]
        for name in _channels()
    ]
    print(table(["ch", "white N", "bias inst. B", "rate RW K"], rows, right=(1, 2, 3)))
    print(f"units: gyro {_units('g')}; accel {_units('a')}")
    print("'<x' = not identified (no tau range where the term dominates): x is an upper bound")
    for line in _densities(noise):
        print(line)
    if prediction is not None:
        count = len(prediction["members"])
        print(f"predicted from {count} members through the fusion map (ratio = fitted / predicted):")
        unidentified = False
        for q, row in prediction["comparison"].items():
            unidentified |= any(r is None for r in row["ratio"])
            ratios = ", ".join("n.i." if r is None else f"{r:.3f}" for r in row["ratio"])
            pred = ", ".join(f"{v:.3e}" for v in row["predicted"])
            print(f"  {q:11} [{pred}] {row['unit']}; ratio x,y,z: {ratios}")
        if unidentified:
            print("  n.i. = not identified in IN's fit on that axis, so there is no fitted value to compare")
    for w in report.warnings if wide else grouped_warnings(report.warnings):
        print(warning_line(w, wide=wide, pointer="(see allan.json)"))
    print(f"wrote allan.json, allan.png, imu.yaml to {out}")
    return 0
