"""``vimu allan``: Allan deviation, IEEE 952 noise fit and Kalibr/GTSAM noise of one IMU CSV."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError
from vimu.datasets.imu_csv import read_imu_csv
from vimu.datasets.kalibr import read_imu_chain
from vimu.datasets.noise_yaml import write_kalibr_imu_yaml
from vimu.eval.allan_plot import plot_allan
from vimu.fusion.allan import DEFAULT_JITTER_TOLERANCE, ONE_SIGMA, allan_deviation, uniform_record
from vimu.fusion.array import build_array
from vimu.fusion.correction import correct
from vimu.fusion.noise_fit import (
    ACCEL_CHANNELS,
    GYRO_CHANNELS,
    TERMS,
    NoiseFit,
    detect_motion,
    fit_all,
    imu_noise,
)
from vimu.fusion.noise_predict import compare, member_densities, predict_virtual_noise

CHANNELS = GYRO_CHANNELS + ACCEL_CHANNELS


def register(sub) -> None:
    p = sub.add_parser(
        "allan",
        description="IN has columns t,gx,gy,gz,ax,ay,az (t integer ns; rad/s; m/s^2), or the EuRoC "
        "imu0/data.csv header. Writes DIR/allan.json, DIR/allan.png and DIR/imu.yaml. A record whose "
        "stamps stray more than --jitter-tolerance from the nominal period is refused unless --resample "
        "is given (linear interpolation onto a uniform grid; the repair is reported). The record should "
        "be static: motion is detected and reported, and then the fitted values are upper bounds.",
    )
    p.add_argument("input", type=Path, metavar="IN.csv")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    p.add_argument("--rate", type=float, default=None, help="nominal rate in Hz (default: from the stamps)")
    p.add_argument(
        "--resample", action="store_true", help="interpolate a non-uniform record onto a uniform grid"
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


def _clean(value):
    """JSON-safe: arrays to lists, NaN/inf to null."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _channel_json(fit: NoiseFit, allan, c: int) -> dict:
    out = {t: fit.coefficients[t].as_dict() for t in TERMS}
    out.update(
        taus=allan.taus,
        adev=allan.adev[:, c],
        ci_low=fit.ci_low,
        ci_high=fit.ci_high,
        edf=fit.edf,
        noise_alpha=fit.alpha,
        model_adev=fit.model_adev(allan.taus),
        slope_method={k: v.as_dict() for k, v in fit.slope.items()},
        fit={
            "tau_min_s": fit.tau_min,
            "tau_max_s": fit.tau_max,
            "points": fit.n_points,
            "iterations": fit.iterations,
            "reduced_chi2": fit.reduced_chi2,
            "warnings": fit.warnings,
        },
    )
    return out


def _fmt(coef) -> str:
    if coef.value is not None:
        return f"{coef.value:.3e}"
    if coef.upper_bound is not None and coef.fitted:
        return f"<{coef.upper_bound:.2e}"
    return "-"


def _analyse(samples, args, source):
    """Uniform record → ADEV → IEEE 952 fits → static check, with the command's options."""
    data = np.column_stack([samples.gyro, samples.accel])
    uniform, sampling = uniform_record(
        samples.t_ns,
        data,
        rate_hz=args.rate,
        tolerance=args.jitter_tolerance,
        resample=args.resample,
        channels=CHANNELS,
        source=str(source),
    )
    allan = allan_deviation(
        uniform,
        sampling.rate_hz,
        channels=CHANNELS,
        grid=args.grid,
        per_decade=args.per_decade,
        confidence=args.confidence,
        source=str(source),
        sampling=sampling,
    )
    motion = detect_motion(uniform[:, :3], uniform[:, 3:], allan.rate_hz)
    fits = fit_all(
        allan, quantization=args.quantization, ramp=args.ramp, max_tau_fraction=args.max_tau_fraction
    )
    return allan, fits, motion


def _prediction(args, fits) -> dict:
    """Fit each member (corrected into its IMU frame with the chain's intrinsics) and predict the
    virtual IMU's noise through the fusion map; compare with the fit of IN."""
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
    member_fits, static = {}, {}
    for path, name in zip(args.members, names, strict=True):
        corrected = correct(read_imu_csv(path), calibs[name])
        _, member_fits[name], motion = _analyse(corrected, args, path)
        static[name] = motion.static
    array = build_array([calibs[n] for n in names], args.reference)
    members = member_densities(member_fits, names)
    pred = predict_virtual_noise(array, members)
    return {
        "members": names,
        "reference": args.reference,
        "maps": "unweighted least squares (vimu fuse without --weighted)",
        "members_static": static,
        "member_densities": {q: v.tolist() for q, v in members.items()},
        "comparison": compare(pred, fits),
    }


def run(args) -> int:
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
    allan, fits, motion = _analyse(samples, args, args.input)
    sampling = allan.sampling
    noise = imu_noise(fits, allan.rate_hz, inflation=args.inflation)

    warnings = []
    if not motion.static:
        warnings.append(
            "the record is not static (" + "; ".join(motion.reasons) + "): the Allan deviation mixes "
            "motion with sensor noise, so every fitted value is an upper bound, not a noise parameter"
        )
    if sampling.resampled and sampling.interpolated_fraction > 0.001:
        warnings.append(
            f"{100 * sampling.interpolated_fraction:.2f}% of the uniform record is interpolated across gaps; "
            "short-tau noise is biased low there"
        )
    for name, fit in fits.items():
        warnings.extend(f"{name}: {w}" for w in fit.warnings)
    trustworthy = motion.static and all(f.trustworthy for f in fits.values())

    prediction = None
    if args.members:
        if args.calib is None:
            raise VimuError("--members needs --calib (the members' Kalibr IMU chain)", field="--calib")
        prediction = _prediction(args, fits)
        if not all(prediction["members_static"].values()):
            warnings.append("some members are not static: the predicted noise is an upper bound too")

    cleaning = samples.cleaning
    doc = {
        "input": str(args.input),
        "window_s": [args.start, args.stop],
        "n_samples_read": len(samples),
        "stamp_cleaning": None
        if cleaning is None
        else {
            "n_raw": cleaning.n_raw,
            "duplicates_dropped": cleaning.n_duplicates,
            "reordered": cleaning.n_reordered,
            "max_backstep_s": cleaning.max_backstep_ns * 1e-9,
        },
        "sampling": sampling.as_dict(),
        "rate_hz": allan.rate_hz,
        "duration_s": allan.duration_s,
        "confidence": allan.confidence,
        "edf": "NIST SP 1065 simple approximation for the overlapping ADEV, noise type from the fitted model",
        "fit_tau_bound": f"tau <= {args.max_tau_fraction:g} T",
        "static_check": motion.as_dict(),
        "trustworthy": trustworthy,
        "warnings": warnings,
        "channels": {name: _channel_json(fits[name], allan, allan.channel(name)) for name in CHANNELS},
        "noise_model": noise.as_dict(),
        "prediction": prediction,
    }
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "allan.json").write_text(json.dumps(_clean(doc), indent=1))
    title = f"{args.input.name}: {allan.duration_s:.0f} s at {allan.rate_hz:.4g} Hz"
    if not trustworthy:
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
    for w in warnings:
        print(f"warning: {w}")
    print(f"wrote {out / 'allan.json'}, {out / 'allan.png'}, {out / 'imu.yaml'}")
    return 0
