"""IEEE Std 952 noise-model fit to an Allan deviation, with a slope-method cross-check.

Model (Allan variance of rate data; U = rad/s for a gyro, m/s² for an accelerometer)::

    σ²(τ) = 3Q²/τ² + N²/τ + (2 ln2/π) B² + K²τ/3 + R²τ²/2

Q quantization [U·s], N white noise [U·√s = U/√Hz: rad/√s, m/s/√s], B bias instability
[U] (the ADEV floor is 0.664·B), K rate random walk [U/√s: rad/s/√s, m/s²/√s], R ramp
[U/s]. The squared coefficients enter linearly, so they are found by non-negative least
squares (``scipy.optimize.nnls``) on rows whitened by the standard deviation of each Allan
variance estimate, ``σ²(τ)·√(2/edf)`` (chi-square with ``edf`` degrees of freedom; σ² the
geometric mean of model and measurement, see ``_scale``);
the weights and the EDF (noise type from the term that dominates the model at each τ) are
re-evaluated from the fit until it settles (iteratively reweighted).

Only τ ≤ ``max_tau_fraction``·T (default T/10, T = record length) are fitted: beyond that
an estimate rests on fewer than ~15 degrees of freedom and the model would chase noise.

A term is *identified* only when it dominates the model somewhere inside the fitted range
and its coefficient exceeds twice its standard error; otherwise its value is ``None`` with
the reason. In particular a record without a +½ slope region reports no random walk
instead of a number fitted to noise. The standard errors come from the weighted fit and
ignore the correlation between overlapping ADEV points, so they are optimistic.

Every coefficient also carries ``upper_bound``: the largest value the term can have alone
without exceeding a one-sided chi-square upper limit of the measured Allan variance at any
fitted τ (Bonferroni over the points: ≥ 95 % jointly). Exports use it for a walk that was not
identified. With a poor fit (motion) an identified value can exceed it: the model is wrong.

The slope method is done independently on the measured ADEV: N is the −½ line at τ = 1 s,
K the +½ line at τ = 3 s, B the ADEV floor / 0.664.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize

from vimu.core.errors import VimuError
from vimu.core.types import NoiseDensities
from vimu.fusion.allan import AllanResult, chi2_interval
from vimu.fusion.edf import chi2_ppf

TERMS: tuple[str, ...] = ("quantization", "white", "bias_instability", "random_walk", "ramp")
DEFAULT_TERMS: tuple[str, ...] = ("white", "bias_instability", "random_walk")
_FLICKER = 2.0 * np.log(2.0) / np.pi  # σ² of flicker noise per B²: (0.664)² = 2 ln2 / π
# Noise exponent α per term, for the EDF (ramp has no simple EDF: the random-walk one is used).
_ALPHA = {"quantization": 2, "white": 0, "bias_instability": -1, "random_walk": -2, "ramp": -2}
_SLOPES = {"quantization": -1.0, "white": -0.5, "bias_instability": 0.0, "random_walk": 0.5, "ramp": 1.0}


def basis(taus: np.ndarray) -> np.ndarray:
    """(len(taus), 5) model columns in ``TERMS`` order: σ² = basis @ [Q², N², B², K², R²]."""
    t = np.asarray(taus, dtype=float)
    return np.stack([3.0 / t**2, 1.0 / t, np.full_like(t, _FLICKER), t / 3.0, t**2 / 2.0], axis=1)


def units_for(signal_unit: str) -> dict[str, str]:
    """Units of each coefficient for a signal in ``signal_unit`` ("rad/s", "m/s^2" or other U)."""
    if signal_unit == "rad/s":
        return {
            "quantization": "rad",
            "white": "rad/sqrt(s)",
            "bias_instability": "rad/s",
            "random_walk": "rad/s/sqrt(s)",
            "ramp": "rad/s^2",
        }
    if signal_unit in ("m/s^2", "m/s²"):
        return {
            "quantization": "m/s",
            "white": "m/s/sqrt(s)",
            "bias_instability": "m/s^2",
            "random_walk": "m/s^2/sqrt(s)",
            "ramp": "m/s^3",
        }
    u = signal_unit
    return {
        "quantization": f"({u})*s",
        "white": f"({u})*sqrt(s)",
        "bias_instability": u,
        "random_walk": f"({u})/sqrt(s)",
        "ramp": f"({u})/s",
    }


def signal_unit_of(channel: str) -> str:
    """vimu's channel names: ``g*`` are gyro (rad/s), ``a*`` accelerometer (m/s²)."""
    if channel.startswith(("g", "w")):
        return "rad/s"
    if channel.startswith("a"):
        return "m/s^2"
    raise VimuError("cannot tell the unit of this channel; pass unit='rad/s' or 'm/s^2'", field=channel)


@dataclass(frozen=True)
class Coefficient:
    """One noise coefficient. ``value`` is ``None`` when not fitted or not identified (see ``note``)."""

    name: str
    value: float | None
    unit: str
    std_error: float | None = None
    fitted: bool = True
    identified: bool = False
    note: str = ""
    upper_bound: float | None = None

    def as_dict(self) -> dict:
        return {
            "value": self.value,
            "unit": self.unit,
            "std_error": self.std_error,
            "fitted": self.fitted,
            "identified": self.identified,
            "upper_bound": self.upper_bound,
            "note": self.note,
        }


@dataclass(frozen=True)
class NoiseFit:
    """IEEE 952 fit of one channel.

    ``coefficients`` maps each of ``TERMS`` to a :class:`Coefficient`; ``slope`` holds the
    slope-method cross-check (``white``, ``random_walk``, ``bias_instability``).
    ``squared`` (5,) are the fitted Q², N², B², K², R² (zeros for terms not fitted), used
    by :meth:`model_adev`. ``tau_min``/``tau_max`` (s) bound the fitted points; ``edf``
    and ``alpha`` (per point of the Allan result, NaN/0 outside the fit) come from the model.
    ``reduced_chi2`` is the whitened residual sum of squares per degree of freedom
    (≈ 1 when the model and the EDF describe the record; ≫ 1 for motion or unmodelled noise).
    """

    channel: str
    signal_unit: str
    coefficients: dict[str, Coefficient]
    slope: dict[str, Coefficient]
    squared: np.ndarray
    tau_min: float
    tau_max: float
    n_points: int
    iterations: int
    reduced_chi2: float
    edf: np.ndarray
    alpha: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    warnings: list[str] = field(default_factory=list)

    def __getitem__(self, name: str) -> Coefficient:
        return self.coefficients[name]

    @property
    def trustworthy(self) -> bool:
        """No fit warning (model fits, see ``reduced_chi2``)."""
        return not self.warnings

    @property
    def white(self) -> float | None:
        return self.coefficients["white"].value

    @property
    def random_walk(self) -> float | None:
        return self.coefficients["random_walk"].value

    @property
    def bias_instability(self) -> float | None:
        return self.coefficients["bias_instability"].value

    def model_adev(self, taus: np.ndarray) -> np.ndarray:
        """Fitted model ADEV at ``taus`` (s), in the signal unit."""
        return np.sqrt(basis(taus) @ self.squared)

    def term_adev(self, name: str, taus: np.ndarray) -> np.ndarray:
        """ADEV of one fitted term alone at ``taus`` (s)."""
        j = TERMS.index(name)
        return np.sqrt(basis(taus)[:, j] * self.squared[j])


def _scale(model: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """Level for the standard deviation of each Allan variance: √(model · measured).

    Model-only weights let a poor fit inflate itself to shrink its residuals; data-only
    weights favour points that fell low. The geometric mean has neither runaway.
    """
    return np.sqrt(model * measured)


def _nnls_fit(A: np.ndarray, y: np.ndarray, sd: np.ndarray) -> tuple[np.ndarray, float]:
    Aw = A / sd[:, None]
    scale = np.linalg.norm(Aw, axis=0)
    scale[scale == 0] = 1.0
    c, rnorm = optimize.nnls(Aw / scale, y / sd)
    return c / scale, float(rnorm)


def _slope_method(taus: np.ndarray, adev: np.ndarray, units: dict[str, str]) -> dict[str, Coefficient]:
    """Read N, K and B off the measured ADEV by its local log–log slope (smoothed over ±2 points)."""
    log_t, log_s = np.log(taus), np.log(adev)
    slope = np.gradient(log_s, log_t) if taus.size >= 2 else np.zeros_like(taus)
    if taus.size >= 5:
        slope = np.convolve(np.pad(slope, 2, mode="edge"), np.ones(5) / 5, mode="valid")
    out: dict[str, Coefficient] = {}
    for name, target, tau_ref, factor in (("white", -0.5, 1.0, 1.0), ("random_walk", 0.5, 3.0, 1.0)):
        sel = np.abs(slope - target) < 0.15
        if not sel.any():
            out[name] = Coefficient(
                name, None, units[name], note=f"no {target:+.1f} slope region in the fitted τ range"
            )
            continue
        # The line of slope `target` through the selected points, read at tau_ref.
        level = np.exp(np.mean(log_s[sel] - target * (log_t[sel] - np.log(tau_ref))))
        value = level * factor if name == "white" else level * np.sqrt(3.0 / tau_ref)
        out[name] = Coefficient(
            name,
            float(value),
            units[name],
            identified=True,
            note=f"{int(sel.sum())} points with slope {target:+.1f}±0.15; line read at τ={tau_ref:g} s",
        )
    floor = int(np.argmin(adev))
    flat = bool(np.abs(slope[floor]) < 0.15)
    out["bias_instability"] = Coefficient(
        "bias_instability",
        float(adev[floor] / np.sqrt(_FLICKER)),
        units["bias_instability"],
        identified=flat,
        note=f"ADEV floor {adev[floor]:.4g} at τ={taus[floor]:.4g} s / 0.664"
        + ("" if flat else "; the minimum is not a flat region, so this is only an upper bound"),
    )
    return out


def _active_terms(terms: tuple[str, ...], quantization: bool, ramp: bool) -> tuple[str, ...]:
    wanted = set(terms) | ({"quantization"} if quantization else set()) | ({"ramp"} if ramp else set())
    unknown = set(terms) - set(TERMS)
    if unknown:
        raise VimuError(f"unknown noise terms {sorted(unknown)}; choose from {TERMS}", field="terms")
    return tuple(t for t in TERMS if t in wanted)


def _weighted_fit(
    A: np.ndarray,
    avar: np.ndarray,
    alpha: np.ndarray,
    m: np.ndarray,
    allan: AllanResult,
    active: tuple[str, ...],
    max_iterations: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Iteratively reweighted NNLS: σ of each Allan variance from the model's own EDF, the noise
    type at each τ from the term that dominates the model there.

    Returns (squared coefficients (k,), model AVAR, α per τ, EDF per τ, iterations)."""
    model = avar.copy()
    alpha = alpha.copy()
    coef = np.zeros(A.shape[1])
    iteration = 0
    while iteration < max_iterations:
        iteration += 1
        edf = allan.edf_at(alpha, m)
        sd = _scale(model, avar) * np.sqrt(2.0 / edf)
        new, _ = _nnls_fit(A, avar, sd)
        converged = np.allclose(new, coef, rtol=1e-6, atol=0)
        coef = new
        model = np.maximum(A @ coef, np.finfo(float).tiny)
        contrib = A * coef
        alpha = np.array([_ALPHA[active[j]] for j in np.argmax(contrib, axis=1)])
        if converged:
            break
    return coef, model, alpha, allan.edf_at(alpha, m), iteration


def _coefficient_std(A: np.ndarray, coef: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """Standard errors (k,) of the squared coefficients from the weighted normal equations (NaN
    for a coefficient at zero or a singular system)."""
    std_sq = np.full(coef.size, np.nan)
    positive = coef > 0
    if positive.any():
        Aw = A[:, positive] / sd[:, None]
        try:
            cov = np.linalg.inv(Aw.T @ Aw)
            std_sq[positive] = np.sqrt(np.clip(np.diag(cov), 0, None))
        except np.linalg.LinAlgError:
            pass
    return std_sq


def _coefficients(
    active: tuple[str, ...],
    coef: np.ndarray,
    std_sq: np.ndarray,
    dominant: np.ndarray,
    tau_last: float,
    units: dict[str, str],
) -> dict[str, Coefficient]:
    """Each term identified (dominates somewhere and is significant), or not, with the reason."""
    coefficients: dict[str, Coefficient] = {}
    for t in TERMS:
        if t not in active:
            option = {"quantization": "quantization=True", "ramp": "ramp=True"}.get(t, f"'{t}' in terms")
            note = f"not fitted (enable with {option})"
            coefficients[t] = Coefficient(t, None, units[t], fitted=False, note=note)
            continue
        j = active.index(t)
        sq, se_sq = coef[j], std_sq[j]
        value = float(np.sqrt(sq))
        # σ of √(c) from σ of c: d√c = dc / (2√c).
        se = float(se_sq / (2 * value)) if sq > 0 and np.isfinite(se_sq) else None
        dominates = bool(np.any(dominant == j)) and sq > 0
        significant = sq > 0 and np.isfinite(se_sq) and sq > 2 * se_sq
        if dominates and significant:
            coefficients[t] = Coefficient(t, value, units[t], se, identified=True)
            continue
        if sq == 0:
            why = "fitted to zero"
        elif not dominates:
            why = f"never dominates the model for τ ≤ {tau_last:.3g} s"
        else:
            why = f"not significant ({sq:.3g} ± {se_sq:.2g} for the square)"
        note = f"not identified: {why}"
        if not dominates:
            note += f" (no {_SLOPES[t]:+.1f} slope region)"
        if sq > 0:
            note += f"; the fitted {value:.3g} {units[t]} is at most an upper bound"
        coefficients[t] = Coefficient(t, None, units[t], se, identified=False, note=note)
    return coefficients


def _bands(
    allan: AllanResult,
    c: int,
    sel: np.ndarray,
    edf: np.ndarray,
    alpha: np.ndarray,
    cols: list[int],
    coef,
    active,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(EDF, α, CI low, CI high) at every τ of ``allan``: beyond the fitted range the noise type
    comes from the model's dominant term as well (for the plotted bands)."""
    full_edf = np.full(allan.taus.size, np.nan)
    full_edf[sel] = edf
    full_alpha = np.zeros(allan.taus.size, dtype=int)
    full_alpha[sel] = alpha
    rest = ~sel
    if rest.any():
        contrib_rest = basis(allan.taus[rest])[:, cols] * coef
        full_alpha[rest] = [_ALPHA[active[j]] for j in np.argmax(contrib_rest, axis=1)]
        full_edf[rest] = allan.edf_at(full_alpha[rest], allan.m[rest])
    low, high = chi2_interval(allan.adev[:, c], full_edf, allan.confidence)
    return full_edf, full_alpha, low, high


def _upper_bounds(avar_points: np.ndarray, edf: np.ndarray, A_all: np.ndarray) -> np.ndarray:
    """Per-term bound on the squared coefficient (len(TERMS),).

    A term alone cannot exceed the measured Allan variance at any τ. Its coefficient is bounded
    by the tightest one-sided chi-square upper limit over the fitted points, each at level
    1 − 0.05/points (Bonferroni): the bound holds with ≥ 95 % confidence jointly, whether or not
    the term is identified (Kalibr and VIO need a number for an unresolved walk)."""
    level = 0.05 / avar_points.size
    upper_var = avar_points * edf / chi2_ppf(level, edf)
    return np.min(upper_var[:, None] / A_all, axis=0)


def fit_noise(
    allan: AllanResult,
    channel: str | int,
    *,
    unit: str | None = None,
    terms: tuple[str, ...] = DEFAULT_TERMS,
    quantization: bool = False,
    ramp: bool = False,
    max_tau_fraction: float = 0.1,
    max_iterations: int = 20,
) -> NoiseFit:
    """Fit the IEEE 952 model to one channel of ``allan`` (white + flicker + walk by default).

    ``quantization``/``ramp`` add the Q and R terms. ``unit`` is the channel's unit, inferred
    from vimu's names (``gx``… rad/s, ``ax``… m/s²) when omitted. Steps: the fitted τ range
    (τ ≤ ``max_tau_fraction`` T), reweighted NNLS, standard errors, identification of each term,
    confidence bands, upper bounds.
    """
    c = allan.channel(channel) if isinstance(channel, str) else int(channel)
    name = allan.channels[c]
    signal_unit = unit or signal_unit_of(name)
    units = units_for(signal_unit)
    active = _active_terms(terms, quantization, ramp)
    if not 0 < max_tau_fraction <= 0.5:
        raise VimuError("max_tau_fraction must be in (0, 0.5]", field="max_tau_fraction")
    tau_max = max_tau_fraction * allan.duration_s
    sel = allan.taus <= tau_max
    if sel.sum() < len(active) + 2:
        raise VimuError(
            f"only {int(sel.sum())} τ values up to {tau_max:.3g} s (T/{1 / max_tau_fraction:g}) for "
            f"{len(active)} terms: the record ({allan.duration_s:.3g} s) is too short to fit",
            source=allan.source,
            field=name,
        )
    taus, m = allan.taus[sel], allan.m[sel]
    avar = allan.adev[sel, c] ** 2
    A_all = basis(taus)
    cols = [TERMS.index(t) for t in active]
    A = A_all[:, cols]

    coef, model, alpha, edf, iteration = _weighted_fit(
        A, avar, allan.alpha[sel, c], m, allan, active, max_iterations
    )
    sd = _scale(model, avar) * np.sqrt(2.0 / edf)
    resid = (avar - model) / sd
    dof = max(int(sel.sum()) - int((coef > 0).sum()), 1)
    reduced_chi2 = float(resid @ resid / dof)
    std_sq = _coefficient_std(A, coef, sd)
    coefficients = _coefficients(active, coef, std_sq, np.argmax(A * coef, axis=1), taus[-1], units)

    squared = np.zeros(len(TERMS))
    for j, col in enumerate(cols):
        squared[col] = coef[j]
    full_edf, full_alpha, low, high = _bands(allan, c, sel, edf, alpha, cols, coef, active)
    bound_sq = _upper_bounds(allan.adev[sel, c] ** 2, edf, A_all)
    coefficients = {
        t: replace(coef_t, upper_bound=float(np.sqrt(bound_sq[TERMS.index(t)])))
        for t, coef_t in coefficients.items()
    }

    warnings: list[str] = []
    if reduced_chi2 > 5:
        warnings.append(
            f"the IEEE 952 model fits poorly (reduced chi-square {reduced_chi2:.1f}): motion, "
            "temperature drift or unmodelled noise; treat the coefficients as upper bounds"
        )
    return NoiseFit(
        channel=name,
        signal_unit=signal_unit,
        coefficients=coefficients,
        slope=_slope_method(taus, allan.adev[sel, c], units),
        squared=squared,
        tau_min=float(taus[0]),
        tau_max=float(taus[-1]),
        n_points=int(sel.sum()),
        iterations=iteration,
        reduced_chi2=reduced_chi2,
        edf=full_edf,
        alpha=full_alpha,
        ci_low=low,
        ci_high=high,
        warnings=warnings,
    )


def fit_all(allan: AllanResult, **kwargs) -> dict[str, NoiseFit]:
    """:func:`fit_noise` for every channel of ``allan``."""
    return {name: fit_noise(allan, name, **kwargs) for name in allan.channels}


# --------------------------------------------------------------------------------------------
# Exports: Kalibr / GTSAM noise from the per-axis fits

GYRO_CHANNELS = ("gx", "gy", "gz")
ACCEL_CHANNELS = ("ax", "ay", "az")


@dataclass(frozen=True)
class ImuNoise:
    """Continuous-time IMU noise from the per-axis fits, ready for Kalibr and GTSAM.

    Per-axis fitted values (3,) in SI: ``gyro_white`` rad/√s, ``gyro_walk`` rad/s/√s,
    ``accel_white`` m/s/√s, ``accel_walk`` m/s²/√s. A walk that was not identified is replaced
    by its upper bound (``*_walk_identified`` false for that axis): a VIO needs a number, and
    the bound is the honest one. ``densities`` are the scalars Kalibr takes: the largest axis
    value times ``inflation``, a user factor (default 1) kept separate so the fitted numbers
    are never lost. ``rate_hz`` is the rate the discrete sigmas refer to.
    """

    gyro_white: np.ndarray
    gyro_walk: np.ndarray
    accel_white: np.ndarray
    accel_walk: np.ndarray
    gyro_walk_identified: np.ndarray
    accel_walk_identified: np.ndarray
    rate_hz: float
    inflation: float = 1.0

    @property
    def fitted(self) -> NoiseDensities:
        """Scalar densities before inflation (largest axis)."""
        return NoiseDensities(
            gyro_white=float(self.gyro_white.max()),
            gyro_walk=float(self.gyro_walk.max()),
            accel_white=float(self.accel_white.max()),
            accel_walk=float(self.accel_walk.max()),
        )

    @property
    def upper_bounds(self) -> list[str]:
        """The walks whose scalar (largest-axis) value is an upper bound: that axis was not identified."""
        out = []
        for name, values, flags in (
            ("gyro_walk", self.gyro_walk, self.gyro_walk_identified),
            ("accel_walk", self.accel_walk, self.accel_walk_identified),
        ):
            if not flags[int(np.argmax(values))]:
                out.append(name)
        return out

    @property
    def densities(self) -> NoiseDensities:
        """Scalar densities handed to Kalibr/GTSAM: ``fitted`` × ``inflation``."""
        f = self.fitted
        k = self.inflation
        return NoiseDensities(f.gyro_white * k, f.gyro_walk * k, f.accel_white * k, f.accel_walk * k)

    def gtsam_covariances(self) -> dict[str, np.ndarray]:
        """(3, 3) continuous covariances, density² · I, for ``PreintegrationParams``
        (gyroscope/accelerometer) and the bias random walks (``bias_omega``/``bias_acc``)."""
        d = self.densities
        eye = np.eye(3)
        return {
            "gyroscope_covariance": d.gyro_white**2 * eye,
            "accelerometer_covariance": d.accel_white**2 * eye,
            "bias_omega_covariance": d.gyro_walk**2 * eye,
            "bias_acc_covariance": d.accel_walk**2 * eye,
        }

    def as_dict(self) -> dict:
        f, d = self.fitted, self.densities
        return {
            "inflation": self.inflation,
            "rate_hz": self.rate_hz,
            "fitted_per_axis": {
                "gyro_white": {"value": self.gyro_white.tolist(), "unit": "rad/sqrt(s)"},
                "gyro_walk": {
                    "value": self.gyro_walk.tolist(),
                    "unit": "rad/s/sqrt(s)",
                    "identified": self.gyro_walk_identified.tolist(),
                },
                "accel_white": {"value": self.accel_white.tolist(), "unit": "m/s/sqrt(s)"},
                "accel_walk": {
                    "value": self.accel_walk.tolist(),
                    "unit": "m/s^2/sqrt(s)",
                    "identified": self.accel_walk_identified.tolist(),
                },
            },
            "fitted": f.__dict__,
            "used": d.__dict__,
            "used_note": f"largest axis x inflation {self.inflation:g}",
            "used_upper_bounds": self.upper_bounds,
            "gtsam_continuous_covariance_diagonal": {
                k: float(v[0, 0]) for k, v in self.gtsam_covariances().items()
            },
            "discrete_per_sample": {
                **d.per_sample(self.rate_hz),
                "note": f"at {self.rate_hz:g} Hz: white sigma_d = N*sqrt(f), bias step sigma_bd = K/sqrt(f)",
            },
        }


def imu_noise(fits: dict[str, NoiseFit], rate_hz: float, *, inflation: float = 1.0) -> ImuNoise:
    """Collect the gyro and accelerometer fits (channels ``gx..az``) into an :class:`ImuNoise`."""
    if not (np.isfinite(inflation) and inflation > 0):
        raise VimuError(f"inflation must be a positive number, got {inflation}", field="inflation")
    missing = [c for c in GYRO_CHANNELS + ACCEL_CHANNELS if c not in fits]
    if missing:
        raise VimuError(f"no fit for channel(s) {', '.join(missing)}", field=missing[0])

    def white(channels):
        out = []
        for c in channels:
            w = fits[c]["white"]
            out.append(w.value if w.value is not None else w.upper_bound)
        return np.array(out, dtype=float)

    def walk(channels):
        coefs = [fits[c]["random_walk"] for c in channels]
        values = np.array([k.value if k.identified else k.upper_bound for k in coefs], dtype=float)
        return values, np.array([k.identified for k in coefs])

    gw, gi = walk(GYRO_CHANNELS)
    aw, ai = walk(ACCEL_CHANNELS)
    return ImuNoise(
        white(GYRO_CHANNELS), gw, white(ACCEL_CHANNELS), aw, gi, ai, float(rate_hz), float(inflation)
    )


# --------------------------------------------------------------------------------------------
# Is the record static?


@dataclass(frozen=True)
class MotionCheck:
    """Whether a record looks static enough for an Allan analysis.

    Over windows of ``window_s``: ``gyro_mean_spread`` (rad/s) and ``accel_mean_spread`` (m/s²)
    are the largest deviation of a window mean from the median window mean (rotation,
    acceleration, tilt); ``std_ratio`` the 95th/5th percentile ratio of the window standard
    deviations per channel (vibration that comes and goes). Thresholds are in the fields.
    """

    window_s: float
    gyro_mean_spread: float
    accel_mean_spread: float
    std_ratio: dict[str, float]
    gyro_threshold: float
    accel_threshold: float
    std_ratio_threshold: float
    reasons: list[str]

    @property
    def static(self) -> bool:
        return not self.reasons

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["static"] = self.static
        return out


def detect_motion(
    gyro: np.ndarray,
    accel: np.ndarray,
    rate_hz: float,
    *,
    window_s: float = 1.0,
    gyro_threshold: float = 0.01,
    accel_threshold: float = 0.1,
    std_ratio_threshold: float = 1.5,
) -> MotionCheck:
    """Flag motion in a uniformly sampled record: gyro (n, 3) rad/s and accel (n, 3) m/s².

    Thresholds: window means may wander by ``gyro_threshold`` (0.01 rad/s ≈ 0.6 °/s) and
    ``accel_threshold`` (0.1 m/s²) — far above the bias drift of a static MEMS IMU over an
    hour — and window noise levels may differ by ``std_ratio_threshold``.
    """
    w = max(int(round(window_s * rate_hz)), 8)
    k = gyro.shape[0] // w
    if k < 3:
        return MotionCheck(window_s, 0.0, 0.0, {}, gyro_threshold, accel_threshold, std_ratio_threshold, [])
    data = np.column_stack([gyro, accel])[: k * w].reshape(k, w, 6)
    means, stds = data.mean(axis=1), data.std(axis=1)
    spread = np.abs(means - np.median(means, axis=0)).max(axis=0)
    low, high = np.percentile(stds, [5, 95], axis=0)
    ratio = high / np.maximum(low, np.finfo(float).tiny)
    names = GYRO_CHANNELS + ACCEL_CHANNELS
    g_spread, a_spread = float(spread[:3].max()), float(spread[3:].max())
    reasons = []
    if g_spread > gyro_threshold:
        reasons.append(
            f"gyro {window_s:g}-s means wander by {g_spread:.3g} rad/s (> {gyro_threshold:g}): rotation"
        )
    if a_spread > accel_threshold:
        reasons.append(
            f"accel {window_s:g}-s means wander by {a_spread:.3g} m/s^2 (> {accel_threshold:g}): "
            "acceleration or tilt"
        )
    noisy = [f"{names[c]} {ratio[c]:.2f}" for c in range(6) if ratio[c] > std_ratio_threshold]
    if noisy:
        reasons.append(
            "the noise level changes over the record (95th/5th percentile of window std: "
            f"{', '.join(noisy)}; > {std_ratio_threshold:g}): vibration or motion"
        )
    return MotionCheck(
        window_s,
        g_spread,
        a_spread,
        {names[c]: float(ratio[c]) for c in range(6)},
        gyro_threshold,
        accel_threshold,
        std_ratio_threshold,
        reasons,
    )
