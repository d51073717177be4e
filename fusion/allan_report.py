"""The Allan analysis of one IMU record as one result: what ``vimu allan`` writes and prints.

:func:`allan_report` runs the pipeline — uniform record (refusing or resampling jittery
stamps), overlapping ADEV of the six channels, IEEE 952 fits, static check, the noise model
for GTSAM/Kalibr — and collects the warnings and, for a virtual IMU, the comparison with the
noise predicted from its members (:func:`member_prediction`). :meth:`AllanReport.to_dict` is
``allan.json`` (JSON-safe: arrays as lists, NaN/inf as null). No file I/O here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from vimu.core.types import ImuCalibration, ImuSamples
from vimu.fusion.allan import (
    DEFAULT_JITTER_TOLERANCE,
    DEFAULT_MAX_GAPS,
    ONE_SIGMA,
    AllanResult,
    allan_deviation,
    uniform_record,
)
from vimu.fusion.array import CENTROID, build_array
from vimu.fusion.noise_fit import (
    ACCEL_CHANNELS,
    GYRO_CHANNELS,
    TERMS,
    ImuNoise,
    MotionCheck,
    NoiseFit,
    detect_motion,
    fit_all,
    imu_noise,
)
from vimu.fusion.noise_predict import compare, member_densities, predict_virtual_noise

CHANNELS = GYRO_CHANNELS + ACCEL_CHANNELS


@dataclass(frozen=True)
class AllanOptions:
    """How to analyse a record (``vimu allan``'s options; defaults as there).

    rate_hz: nominal rate (None: from the stamps); jitter_tolerance: largest |dt − period|/period
    accepted as uniform; max_gaps: most gaps a record may have to be analysed segment by segment;
    resample: interpolate a non-uniform record onto a uniform grid instead; grid:
    ``"log"`` (``per_decade`` τ per decade) or ``"octave"``; confidence: of the intervals;
    max_tau_fraction: fit only τ ≤ this fraction of the record; quantization, ramp: fit those too.
    """

    rate_hz: float | None = None
    jitter_tolerance: float = DEFAULT_JITTER_TOLERANCE
    max_gaps: int = DEFAULT_MAX_GAPS
    resample: bool = False
    grid: str = "log"
    per_decade: int = 10
    confidence: float = ONE_SIGMA
    max_tau_fraction: float = 0.1
    quantization: bool = False
    ramp: bool = False


def analyse(
    samples: ImuSamples, options: AllanOptions, source: str
) -> tuple[AllanResult, dict[str, NoiseFit], MotionCheck]:
    """Uniform record → ADEV → IEEE 952 fits of every channel → static check."""
    data = np.column_stack([samples.gyro, samples.accel])
    uniform, sampling = uniform_record(
        samples.t_ns,
        data,
        rate_hz=options.rate_hz,
        tolerance=options.jitter_tolerance,
        resample=options.resample,
        max_gaps=options.max_gaps,
        channels=CHANNELS,
        source=source,
    )
    allan = allan_deviation(
        uniform,
        sampling.rate_hz,
        channels=CHANNELS,
        grid=options.grid,
        per_decade=options.per_decade,
        confidence=options.confidence,
        source=source,
        sampling=sampling,
        segments=sampling.segment_starts if sampling.segmented else None,
    )
    motion = detect_motion(uniform[:, :3], uniform[:, 3:], allan.rate_hz)
    fits = fit_all(
        allan, quantization=options.quantization, ramp=options.ramp, max_tau_fraction=options.max_tau_fraction
    )
    return allan, fits, motion


def member_prediction(
    members: Mapping[str, ImuSamples],
    calibs: Mapping[str, ImuCalibration],
    fits: Mapping[str, NoiseFit],
    options: AllanOptions,
    reference: str = CENTROID,
    sources: Mapping[str, str] | None = None,
) -> dict:
    """Fit each member (samples corrected into its IMU frame, keyed by calibration name; errors
    name ``sources[name]``), predict the virtual IMU's noise through the unweighted fusion map,
    and compare with ``fits``."""
    names = list(members)
    member_fits, static = {}, {}
    for name, samples in members.items():
        _, member_fits[name], motion = analyse(samples, options, (sources or {}).get(name, name))
        static[name] = motion.static
    array = build_array([calibs[n] for n in names], reference)
    densities = member_densities(member_fits, names)
    pred = predict_virtual_noise(array, densities)
    return {
        "members": names,
        "reference": reference,
        "maps": "unweighted least squares (vimu fuse without --weighted)",
        "members_static": static,
        "member_densities": {q: v.tolist() for q, v in densities.items()},
        "comparison": compare(pred, fits),
    }


def json_safe(value):
    """Arrays to lists, NaN/inf to None, numpy scalars to Python ones (recursively)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.floating | float):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _channel_dict(fit: NoiseFit, allan: AllanResult, c: int) -> dict:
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


@dataclass
class AllanReport:
    """One record's analysis. warnings: for people, each one sentence; trustworthy: a static
    record whose every fit is sound; prediction: :func:`member_prediction`'s dict, or None."""

    source: str
    samples: ImuSamples
    options: AllanOptions
    window_s: tuple[float | None, float | None]
    allan: AllanResult
    fits: dict[str, NoiseFit]
    motion: MotionCheck
    noise: ImuNoise
    warnings: list[str]
    trustworthy: bool
    prediction: dict | None = None

    def to_dict(self) -> dict:
        """``allan.json``."""
        cleaning = self.samples.cleaning
        allan = self.allan
        doc = {
            "input": self.source,
            "window_s": list(self.window_s),
            "n_samples_read": len(self.samples),
            "stamp_cleaning": None
            if cleaning is None
            else {
                "n_raw": cleaning.n_raw,
                "duplicates_dropped": cleaning.n_duplicates,
                "reordered": cleaning.n_reordered,
                "max_backstep_s": cleaning.max_backstep_ns * 1e-9,
            },
            "sampling": allan.sampling.as_dict(),
            "rate_hz": allan.rate_hz,
            "duration_s": allan.duration_s,
            "confidence": allan.confidence,
            "edf": "NIST SP 1065 simple approximation for the overlapping ADEV, "
            "noise type from the fitted model",
            "fit_tau_bound": f"tau <= {self.options.max_tau_fraction:g} T",
            "static_check": self.motion.as_dict(),
            "trustworthy": self.trustworthy,
            "warnings": self.warnings,
            "channels": {n: _channel_dict(self.fits[n], allan, allan.channel(n)) for n in CHANNELS},
            "noise_model": self.noise.as_dict(),
            "prediction": self.prediction,
        }
        return json_safe(doc)


def allan_report(
    samples: ImuSamples,
    options: AllanOptions,
    *,
    source: str,
    window_s: tuple[float | None, float | None] = (None, None),
    inflation: float = 1.0,
    members: Mapping[str, ImuSamples] | None = None,
    calibs: Mapping[str, ImuCalibration] | None = None,
    reference: str = CENTROID,
    member_sources: Mapping[str, str] | None = None,
) -> AllanReport:
    """Analyse ``samples`` (already cut to ``window_s``, s after the first sample); with
    ``members`` and their ``calibs``, compare with the noise predicted from them
    (:func:`member_prediction`)."""
    allan, fits, motion = analyse(samples, options, source)
    sampling = allan.sampling
    noise = imu_noise(fits, allan.rate_hz, inflation=inflation)
    warnings = []
    if not motion.static:
        warnings.append(
            "not a static record: every fitted value is an upper bound, not a noise parameter (the "
            "Allan deviation mixes motion with sensor noise: " + "; ".join(motion.reasons) + ")"
        )
    if sampling.segmented:
        longest = max(allan.segment_lengths) / allan.rate_hz
        warnings.append(
            f"{sampling.n_gaps} gap{'s' if sampling.n_gaps > 1 else ''} in the stamps "
            f"({sampling.gap_list()}): analysed as {len(allan.segment_lengths)} gap-free segments "
            f"(longest {longest:.1f} s, which bounds tau)"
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
    if members:
        prediction = member_prediction(members, calibs or {}, fits, options, reference, member_sources)
        if not all(prediction["members_static"].values()):
            warnings.append("some members are not static: the predicted noise is an upper bound too")
    return AllanReport(
        source, samples, options, window_s, allan, fits, motion, noise, warnings, trustworthy, prediction
    )


__all__ = ["AllanOptions", "AllanReport", "allan_report", "analyse", "member_prediction"]
