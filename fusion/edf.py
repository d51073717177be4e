"""Equivalent degrees of freedom of Allan-type variances by Greenhall's algorithm.

C. A. Greenhall & W. J. Riley, "Uncertainty of stability variances based on finite
differences", 35th PTTI Meeting (2003). The estimator is a mean of ``M`` squared
``d``-th differences of the phase (``d = 2``: Allan, ``d = 3``: Hadamard), stride
``τ/S``, of phase averaged over ``τ/F`` (``F = m``: one sample interval, unmodified;
``F = 1``: τ, modified). For Gaussian power-law noise of frequency PSD ∝ f^α the variance of
that mean is a sum over lags of squared covariances of the differences, so::

    1/edf = BasicSum(J, M, S, F) / (sz(0)² M),
    BasicSum = sz(0)² + (1 − J/M) sz(J/S)² + 2 Σ_{j=1}^{J−1} (1 − j/M) sz(j/S)²,

with ``J = min(M, (d+1) S)`` (the differences decorrelate beyond ``d + 1`` strides for
α ≤ 0), ``sz`` the covariance of the differences at lag ``t`` (in units of τ) built from
the generalized autocovariance ``sw`` of the noise: ``sx`` applies the prefilter, ``sz``
the d-th difference. For ``J`` beyond ``J_MAX`` terms the paper replaces the sum by the
asymptotic ``(a0 − a1/r)/r`` (``r = M/S``, its Tables 1–3) or rescales it to ``J_MAX``
terms at the same ``r``; the sum with ``F = ∞`` stands in for large ``m`` when α ≤ 0.

Everything is vectorized over (α, m) pairs: the sums run over a fixed grid of ``J_MAX + 1``
lags with zero weights past each pair's ``J``. Three departures from a literal transcription:

- By default the phase points are point samples (``F = ∞`` in the exact sums for α ≤ 0):
  that is what the cumulative sum of rate samples is, and it makes the white-FM EDF
  exact. The paper's ``F = m`` (phase averaged over each sample interval) is
  ``phase="averaged"``.
- Flicker PM (α = 1) with a large ``F`` evaluates ``sx`` by its series in ``1/(F t)²``;
  ``F²·`` (a second difference at step ``1/F``) loses about ``2 log10(F)`` digits.
- White PM (α = 2, unmodified) with ``r ≤ d`` uses the exact finite sum over the nonzero
  lags ``k·τ``, of which Greenhall's ``a0 − a1/r`` is the ``r > d`` form.
"""

from __future__ import annotations

from math import comb
from typing import Literal

import numpy as np

from vimu.core.errors import VimuError

J_MAX = 100  # Greenhall's cap on the number of lag terms summed exactly
ALPHAS = (2, 1, 0, -1, -2)

# (a0, a1) of 1/edf ≈ (a0 − a1/r)/r for large r, by α, for d = 1, 2, 3. Table 1: modified
# (F = 1); Table 2: unmodified (F = m). None where α + 2d ≤ 1 (the variance diverges).
_TABLE1 = {
    2: ((2 / 3, 1 / 3), (7 / 9, 1 / 2), (22 / 25, 2 / 3)),
    1: ((0.840, 0.345), (0.997, 0.616), (1.141, 0.843)),
    0: ((1.079, 0.368), (1.033, 0.607), (1.184, 0.848)),
    -1: (None, (1.048, 0.534), (1.180, 0.816)),
    -2: (None, (1.302, 0.535), (1.175, 0.777)),
}
_TABLE2 = {
    1: ((78.6, 25.2), (790.0, 410.0), (9950.0, 6520.0)),
    0: ((2 / 3, 1 / 6), (2 / 3, 1 / 3), (7 / 9, 1 / 2)),
    -1: (None, (0.852, 0.375), (0.997, 0.617)),
    -2: (None, (1.079, 0.368), (1.033, 0.607)),
}
# Flicker PM, unmodified: sz(0) ≈ b0 + b1·ln m (Table 3), by d.
_TABLE3 = ((6.0, 4.0), (15.23, 12.0), (47.8, 40.0))

# sx of flicker PM for |F t| ≥ 2: −2 ln|t| − 3 + Σ_{k≥2} c_k (F t)^{−2(k−1)}, where
# c_k = 1/(k (k−1) (2k−1)); with (F t)^−2 ≤ 1/4, 27 terms reach double precision.
_FPM_SERIES = np.array([1.0 / (k * (k - 1) * (2 * k - 1)) for k in range(2, 29)])


def _sw(t: np.ndarray, alpha: int) -> np.ndarray:
    """Generalized autocovariance of the phase for frequency PSD ∝ f^α (paper eq. 7)."""
    a = np.abs(t)
    if alpha == 2:
        return -a
    if alpha == 0:
        return a**3
    if alpha == -2:
        return -(a**5)
    log = np.log(np.where(a > 0, a, 1.0))  # t^n·ln|t| → 0 at t = 0
    return t**2 * log if alpha == 1 else -(t**4) * log


def _sx_flicker_pm(t: np.ndarray, F: np.ndarray) -> np.ndarray:
    """sx for α = 1 and finite F, without the cancellation of the second difference."""
    ft = F * t
    far = np.abs(ft) >= 2.0
    v = np.where(far, 1.0 / np.where(far, ft, 1.0) ** 2, 0.0)
    tail = np.zeros_like(v)
    for c in _FPM_SERIES[::-1]:
        tail = (tail + c) * v
    with np.errstate(divide="ignore"):
        series = -2.0 * np.log(np.where(far, np.abs(t), 1.0)) - 3.0 + tail
    h = 1.0 / F
    near = F**2 * (2 * _sw(t, 1) - _sw(t - h, 1) - _sw(t + h, 1))
    return np.where(far, series, near)


def _sx(t: np.ndarray, F: np.ndarray, alpha: int) -> np.ndarray:
    """Covariance of the phase averaged over τ/F (paper eq. 8); F = ∞: point samples."""
    inf = np.isinf(F)
    Ff = np.where(inf, 1.0, F)
    if alpha == 1:
        out = _sx_flicker_pm(t, Ff)
    else:
        h = 1.0 / Ff
        out = Ff**2 * (2 * _sw(t, alpha) - _sw(t - h, alpha) - _sw(t + h, alpha))
    if np.any(inf):
        out = np.where(inf, _sw(t, alpha + 2), out)
    return out


def _sz(t: np.ndarray, F: np.ndarray, alpha: int, d: int) -> np.ndarray:
    """Covariance of the d-th differences at lag t (units of τ), paper eq. 9."""
    k = np.arange(-d, d + 1)
    coef = np.array([(-1) ** int(i) * comb(2 * d, d + int(i)) for i in k], dtype=float)
    return _sx(t[..., None] + k, F[..., None], alpha) @ coef


def _basic_sum(J, M, S, F, alpha: int, d: int) -> np.ndarray:
    """BasicSum(J, M, S, F) / sz(0)² (paper eq. 10) for 1-D arrays of J ≤ J_MAX, M, S, F."""
    j = np.arange(J_MAX + 1, dtype=float)
    J, M, S, F = (np.asarray(x, dtype=float)[:, None] for x in (J, M, S, F))
    weight = np.where(j < J, 2.0 * (1.0 - j / M), np.where(j == J, 1.0 - J / M, 0.0))
    weight[:, 0] = 1.0
    sz = _sz(j / S, np.broadcast_to(F, (F.shape[0], j.size)), alpha, d)
    return np.sum(weight * sz**2, axis=1) / sz[:, 0] ** 2


def _inv_edf(
    alpha: int, m: np.ndarray, n_phase: int, d: int, overlapping: bool, modified: bool, sampled: bool
) -> np.ndarray:
    """1/edf for one α over 1-D int m, case by case as in the paper's section 4."""
    mf = m.astype(float)
    F = np.ones_like(mf) if modified else mf
    S = m if overlapping else np.ones_like(m)
    L = (m if modified else 1) + m * d  # span of the filter in phase points: m/F + m·d
    M = (1 + S * (n_phase - L) // m).astype(float)  # integer arithmetic: exact
    S = S.astype(float)
    J = np.minimum(M, (d + 1) * S)
    r = M / S
    out = np.empty_like(mf)
    exact = J <= J_MAX
    table = ~exact & (r > d + 1)
    scaled = ~exact & ~table
    # Beyond J_MAX terms with r ≤ d + 1: J_MAX terms at stride m' = J_MAX/r keep the ratio r.
    m_scaled = J_MAX / r[scaled]
    jmax = np.full(m_scaled.shape, float(J_MAX))

    if modified:
        out[exact] = _basic_sum(J[exact], M[exact], S[exact], F[exact], alpha, d) / M[exact]
        a0, a1 = _TABLE1[alpha][d - 1]
        out[table] = (a0 - a1 / r[table]) / r[table]
        out[scaled] = _basic_sum(jmax, jmax, m_scaled, F[scaled], alpha, d) / J_MAX
    elif alpha <= 0:
        # Point-sampled phase is the F → ∞ limit; the paper keeps F = m while m is small.
        F_sum = np.where(sampled | (mf * (d + 1) > J_MAX), np.inf, mf)
        out[exact] = _basic_sum(J[exact], M[exact], S[exact], F_sum[exact], alpha, d) / M[exact]
        a0, a1 = _TABLE2[alpha][d - 1]
        out[table] = (a0 - a1 / r[table]) / r[table]
        out[scaled] = _basic_sum(jmax, jmax, m_scaled, np.full(m_scaled.shape, np.inf), alpha, d) / J_MAX
    elif alpha == 1:
        out[exact] = _basic_sum(J[exact], M[exact], S[exact], F[exact], alpha, d) / M[exact]
        # sz(0) grows as ln m: the large-m forms are normalized by its fit b0 + b1·ln m.
        b0, b1 = _TABLE3[d - 1]
        sz0 = b0 + b1 * np.log(mf)
        a0, a1 = _TABLE2[1][d - 1]
        out[table] = (a0 - a1 / r[table]) / (sz0[table] ** 2 * r[table])
        sz0_scaled = _sz(np.zeros_like(m_scaled), m_scaled, 1, d)
        out[scaled] = (
            _basic_sum(jmax, jmax, m_scaled, m_scaled, 1, d) * sz0_scaled**2 / (sz0[scaled] ** 2 * J_MAX)
        )
    else:
        # White PM: the differences correlate only at lags k·τ, |k| ≤ d, with weights
        # binom(2d, d−k)²; summing those below r gives 1/edf exactly.
        k = np.arange(1, d + 1)
        rho2 = np.array([comb(2 * d, d - int(i)) ** 2 for i in k]) / comb(2 * d, d) ** 2
        lag_weight = np.clip(1.0 - k / r[:, None], 0.0, None)
        out[:] = (1.0 + 2.0 * lag_weight @ rho2) / M
    return out


def edf_greenhall(
    alpha: np.ndarray | int,
    m: np.ndarray | int,
    n_phase: int,
    *,
    d: int = 2,
    overlapping: bool = True,
    modified: bool = False,
    phase: Literal["sampled", "averaged"] = "sampled",
) -> np.ndarray:
    """Equivalent degrees of freedom of a d-th difference variance (Greenhall & Riley 2003).

    alpha: power-law exponents of the frequency PSD in {2, 1, 0, −1, −2} (2 white PM /
    quantization, 0 white FM / angle-or-velocity random walk, −1 flicker FM / bias
    instability, −2 random-walk FM / rate random walk), int. m: averaging factors
    (τ = m·τ0), int ≥ 1. alpha and m broadcast against each other; the result has their
    broadcast shape, float. n_phase: number of phase points N = samples + 1 of a rate
    record (the cumulative sum with its leading zero). d: 1 first difference, 2 Allan,
    3 Hadamard variance. overlapping: stride τ0 (True) or τ (False); modified: the
    modified variance (phase averaged over m points first).

    phase (unmodified variances, α ≤ 0, m(d + 1) ≤ 100 only; elsewhere both agree):
    ``"sampled"`` treats the phase points as samples of the integrated rate, which is what
    ``X = [0, cumsum(y)]`` of rate samples is (each sample the mean rate over its
    interval); for white FM this is exact, e.g. ``2M²/(3M − 1)`` at m = 1 (M = N − 2).
    ``"averaged"`` is the paper's prescription, ``F = m``: phase averaged over each
    sample interval, as from a phase meter; it equals ``allantools.edf_greenhall`` and
    overstates white-FM EDF at m = 1 by ~17 % for rate data.

    The overlapping Allan variance of ``allan.py`` is the default (d = 2, unmodified,
    overlapping), valid for ``N − 2m ≥ 1``.
    """
    a = np.asarray(alpha)
    mm = np.asarray(m)
    if not np.all(np.isin(a, ALPHAS)):
        raise VimuError(f"noise exponents must be integers in {list(ALPHAS)}", field="alpha")
    if phase not in ("sampled", "averaged"):
        raise VimuError(f"phase must be 'sampled' or 'averaged', got {phase!r}", field="phase")
    if d not in (1, 2, 3):
        raise VimuError(f"difference order must be 1, 2 or 3, got {d}", field="d")
    if np.any(a + 2 * d <= 1):
        raise VimuError(f"α + 2d must exceed 1: d = {d} diverges for α = {int(a.min())}", field="alpha")
    if not np.all(np.isfinite(mm)) or np.any(mm < 1) or np.any(mm != np.rint(mm)):
        raise VimuError("averaging factors must be integers ≥ 1", field="m")
    span = mm.max(initial=1) * (d + 1) if modified else 1 + mm.max(initial=1) * d
    if int(n_phase) != n_phase or n_phase < span:
        raise VimuError(
            f"{n_phase} phase points are too few for m = {int(mm.max(initial=1))} (need ≥ {span})",
            field="n_phase",
        )
    a, mm = np.broadcast_arrays(a.astype(np.int64), mm.astype(np.int64))
    # The same (α, m) pair recurs across channels: compute each once.
    pairs, inverse = np.unique(np.stack([a.ravel(), mm.ravel()]), axis=1, return_inverse=True)
    inv = np.empty(pairs.shape[1])
    for value in np.unique(pairs[0]):
        sel = pairs[0] == value
        inv[sel] = _inv_edf(
            int(value), pairs[1, sel], int(n_phase), d, overlapping, modified, phase == "sampled"
        )
    return (1.0 / inv)[inverse.ravel()].reshape(a.shape)


def chi2_ppf(q: np.ndarray | float, df: np.ndarray | float) -> np.ndarray:
    """Quantile ``q`` of the chi-square distribution with ``df`` degrees of freedom: what
    ``scipy.stats.chi2.ppf`` computes (``2·gammaincinv(df/2, q)``), without loading
    scipy.stats (~0.4 s), which every VIO or sweep run would otherwise import for nothing."""
    from scipy import special  # here: scipy.special costs ~0.3 s to import, `--help` need not pay it

    return 2.0 * special.gammaincinv(np.asarray(df, float) / 2.0, q)
