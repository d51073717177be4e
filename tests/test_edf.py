"""Greenhall EDF: equality with allantools, exact finite-sample truth, interval coverage."""

from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest
from allantools.ci import edf_greenhall as at_edf_greenhall
from scipy import stats

from vimu.core.errors import VimuError
from vimu.fusion.edf import J_MAX, chi2_ppf, edf_greenhall

N_PHASE = (1_001, 100_001, 10_000_001)  # 1e3, 1e5, 1e7 samples + 1
# allantools evaluates flicker-PM sx as F²·(second difference at step 1/F), which loses
# ~2·log10(F) digits: measured 7e-12 relative at F = 460, 8e-8 at 5e4, 6e-4 at 5e6. Up to
# F = 1000 it is good to 1e-10; beyond, the high-precision reference below stands in.
AT_FPM_MAX_FILTER = 1000


def _octave_m(n_phase: int) -> np.ndarray:
    """m = 1, 2, 4, … up to (N − 1)//2, plus the edges of every branch of the algorithm."""
    m_max = (n_phase - 1) // 2
    edges = [33, 34, m_max, m_max - 1, m_max - 40, n_phase // 4, n_phase // 5]  # m(d+1) ≶ 100, M ≤ 100, r ≶ 3
    m = np.r_[2 ** np.arange(int(np.log2(m_max)) + 1), edges]
    return np.unique(m[(m >= 1) & (m <= m_max)])


def _regime(m: int, n_phase: int) -> tuple[str, float]:
    """Branch of the overlapping Allan EDF (d = 2) and the prefilter F summed there."""
    M = n_phase - 2 * m
    r = M / m
    if min(M, 3 * m) <= J_MAX:
        return "exact", m
    return ("table", 0.0) if r > 3 else ("scaled", J_MAX / r)


@pytest.mark.parametrize("alpha", [2, 1, 0, -1, -2])
def test_equals_allantools_overlapping_allan(alpha):
    seen = set()
    for n_phase in N_PHASE:
        m = _octave_m(n_phase)
        ours = edf_greenhall(alpha, m, n_phase, phase="averaged")
        default = edf_greenhall(alpha, m, n_phase)
        for mi, edf, edf_default in zip(m.tolist(), ours, default, strict=True):
            regime, filt = _regime(mi, n_phase)
            if alpha == 2 and math.ceil((n_phase - 2 * mi) / mi) <= 2:
                continue  # allantools has no K ≤ d branch: see test_exact_quadratic_form
            if alpha == 1 and filt > AT_FPM_MAX_FILTER:
                continue
            ref = at_edf_greenhall(alpha, 2, mi, n_phase, overlapping=True, modified=False)
            assert edf == pytest.approx(ref, rel=1e-10, abs=0), (n_phase, mi)
            if alpha > 0 or 3 * mi > J_MAX:  # the phase models differ only for α ≤ 0, m ≤ 33
                assert edf_default == pytest.approx(ref, rel=1e-10, abs=0), (n_phase, mi)
            seen.add(regime)
    assert seen == {"exact", "table", "scaled"}


@pytest.mark.parametrize(
    ("d", "overlapping", "modified"),
    [
        (1, True, False),
        (3, True, False),
        (2, False, False),
        (2, True, True),
        (3, False, True),
        (1, True, True),
    ],
)
def test_equals_allantools_other_variances(d, overlapping, modified):
    for n_phase in (1_001, 100_001):
        m_max = n_phase // (d + 1) if modified else (n_phase - 1) // d
        m = 2 ** np.arange(int(np.log2(m_max)) + 1)
        for alpha in (a for a in (2, 1, 0, -1, -2) if a + 2 * d > 1):
            kwargs = {"d": d, "overlapping": overlapping, "modified": modified}
            ours = edf_greenhall(alpha, m, n_phase, phase="averaged", **kwargs)
            for mi, edf in zip(m.tolist(), ours, strict=True):
                try:
                    ref = at_edf_greenhall(alpha, d, mi, n_phase, overlapping=overlapping, modified=modified)
                except NotImplementedError:
                    continue  # white PM with r ≤ d
                if alpha == 1 and not modified and mi > AT_FPM_MAX_FILTER:
                    continue
                assert edf == pytest.approx(ref, rel=1e-10, abs=0), (alpha, n_phase, mi)


def _fpm_reference(n_phase: int, m: int, overlapping: bool) -> float:
    """Flicker-PM Allan EDF from the paper's equations, literally, in 60-digit arithmetic."""
    getcontext().prec = 60

    def sx(t: Decimal, F: Decimal) -> Decimal:
        def g(u: Decimal) -> Decimal:
            return u * u * abs(u).ln() if u else Decimal(0)

        return F * F * (2 * g(t) - g(t - 1 / F) - g(t + 1 / F))

    def sz(t: Decimal, F: Decimal) -> Decimal:
        return 6 * sx(t, F) - 4 * sx(t - 1, F) - 4 * sx(t + 1, F) + sx(t - 2, F) + sx(t + 2, F)

    def basic_sum(J: int, M: int, S: Decimal, F: Decimal) -> Decimal:
        total = sz(Decimal(0), F) ** 2 + (1 - Decimal(J) / M) * sz(J / S, F) ** 2
        return total + sum(2 * (1 - Decimal(j) / M) * sz(j / S, F) ** 2 for j in range(1, J))

    S = m if overlapping else 1
    M = 1 + S * (n_phase - 1 - 2 * m) // m
    J = min(M, 3 * S)
    if J <= J_MAX:
        return float(M * sz(Decimal(0), Decimal(m)) ** 2 / basic_sum(J, M, Decimal(S), Decimal(m)))
    m_scaled = J_MAX / (Decimal(M) / S)
    assert M / S <= 3, "the reference covers the exact and rescaled branches only"
    sz0 = Decimal(15.23) + 12 * Decimal(m).ln()  # Table 3, d = 2
    return float(J_MAX * sz0**2 / basic_sum(J_MAX, J_MAX, m_scaled, m_scaled))


@pytest.mark.parametrize(
    ("n_phase", "m", "overlapping"),
    [
        (10_000_001, 4_999_999, True),  # M = 3 terms, prefilter F = m = 5e6
        (10_000_001, 4_999_960, True),
        (10_000_001, 4_999_000, True),  # rescaled sum at F = m' = 2.5e5
        (100_001, 49_990, True),
        (10_000_001, 2**20, False),  # stride τ: exact sum at F = 2^20
    ],
)
def test_flicker_pm_large_filter_against_high_precision(n_phase, m, overlapping):
    edf = float(edf_greenhall(1, m, n_phase, overlapping=overlapping))
    assert edf == pytest.approx(_fpm_reference(n_phase, m, overlapping), rel=1e-12, abs=0)


def test_white_fm_at_m1_is_the_known_value():
    # At m = 1 the Allan variance of white FM is the mean of M = N − 2 squared first
    # differences of independent rate samples: correlation −1/2 at lag one, none beyond,
    # so edf = M²·2² / (M·2² + 2(M − 1)·1²) = 2M²/(3M − 1) → 2(N − 2)/3.
    for n_phase in N_PHASE:
        M = n_phase - 2
        assert float(edf_greenhall(0, 1, n_phase)) == pytest.approx(2 * M**2 / (3 * M - 1), rel=1e-12)


@pytest.mark.parametrize("alpha", [2, 0])
def test_exact_quadratic_form(alpha):
    # σ̂² ∝ dᵀd with d = D·X Gaussian of covariance C = D Σ Dᵀ: edf = 2E²/Var = tr(C)²/tr(C²).
    # White PM: the phase points are independent (Σ = I); white FM: X = [0, cumsum(y)] of
    # independent y, Σ_ij = min(i, j). Every m up to (N − 1)//2, all branches exact here.
    n_phase = 65
    idx = np.arange(n_phase)
    cov = np.eye(n_phase) if alpha == 2 else np.minimum.outer(idx, idx).astype(float)
    m = np.arange(1, (n_phase - 1) // 2 + 1)
    edf = edf_greenhall(alpha, m, n_phase)
    for mi, value in zip(m.tolist(), edf, strict=True):
        rows = n_phase - 2 * mi
        D = np.zeros((rows, n_phase))
        D[np.arange(rows), np.arange(rows)] = 1.0
        D[np.arange(rows), np.arange(rows) + mi] = -2.0
        D[np.arange(rows), np.arange(rows) + 2 * mi] = 1.0
        C = D @ cov @ D.T
        assert value == pytest.approx(np.trace(C) ** 2 / np.sum(C * C), rel=1e-12), mi


def test_white_fm_large_m_against_exact_covariance():
    # Exact EDF from the covariance of the overlapping differences of white FM (unit
    # rate variance): 2m − 3|j| for |j| ≤ m, |j| − 2m for m ≤ |j| ≤ 2m, 0 beyond. The exact
    # sums match to rounding; the large-m tables and rescaled sums to 0.2 % (measured ≤ 0.11 %).
    n_phase = 100_001
    m = _octave_m(n_phase)
    for mi, edf in zip(m.tolist(), edf_greenhall(0, m, n_phase), strict=True):
        M = n_phase - 2 * mi
        j = np.arange(min(M, 2 * mi + 1))
        c = np.where(j <= mi, 2 * mi - 3 * j, j - 2 * mi).astype(float)
        weight = np.where(j == 0, M, 2 * (M - j))
        exact = M**2 * c[0] ** 2 / np.sum(weight * c**2)
        rel = 1e-12 if _regime(mi, n_phase)[0] == "exact" else 2e-3
        assert edf == pytest.approx(exact, rel=rel), mi


@pytest.mark.parametrize("m", [16, 64])  # exact sum (J = 48) and large-m table (J = 192)
def test_chi2_interval_coverage_white_fm(m):
    # 4000 records of 512 white-FM samples; Allan variance truth 1/m. A ±1σ chi-square
    # interval with the right EDF misses low and high 15.9 % each and covers 68.3 %.
    # Binomial sd with 4000 records: 0.74 % (coverage), 0.58 % (each tail); the chi-square
    # shape itself is an approximation (≤ 1 % off here). Tolerances 3 % / 2.5 % are ~4 sd
    # and still reject an EDF off by a factor of 1.5 (coverage then moves by ~10 %).
    n, records, conf = 512, 4000, 0.6826894921370859
    y = np.random.default_rng(11).normal(size=(records, n))
    X = np.concatenate([np.zeros((records, 1)), np.cumsum(y, axis=1)], axis=1)
    d = X[:, 2 * m :] - 2 * X[:, m:-m] + X[:, : -2 * m]
    avar = np.mean(d**2, axis=1) / (2 * m**2)
    edf = float(edf_greenhall(0, m, n + 1))
    low = avar * edf / stats.chi2.ppf(0.5 + conf / 2, edf)
    high = avar * edf / stats.chi2.ppf(0.5 - conf / 2, edf)
    truth = 1.0 / m
    assert np.mean((low <= truth) & (truth <= high)) == pytest.approx(conf, abs=0.03)
    assert np.mean(high < truth) == pytest.approx((1 - conf) / 2, abs=0.025)
    assert np.mean(low > truth) == pytest.approx((1 - conf) / 2, abs=0.025)


def test_broadcasts_over_tau_and_channels():
    n_phase = 100_001
    m = np.array([1, 7, 50, 1000, 30000, 49999])
    alpha = np.array([[2, 0, -1], [0, 0, -2], [1, -1, -2], [0, 2, -1], [-2, -2, 0], [2, 1, 0]])
    edf = edf_greenhall(alpha, m[:, None], n_phase)
    assert edf.shape == (6, 3) and edf.dtype == float
    for i, j in np.ndindex(edf.shape):
        assert edf[i, j] == float(edf_greenhall(int(alpha[i, j]), int(m[i]), n_phase))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"alpha": 3, "m": 1, "n_phase": 100}, "alpha"),
        ({"alpha": -1, "m": 1, "n_phase": 100, "d": 1}, "alpha"),
        ({"alpha": 0, "m": 0, "n_phase": 100}, "m"),
        ({"alpha": 0, "m": 2.5, "n_phase": 100}, "m"),
        ({"alpha": 0, "m": 50, "n_phase": 100}, "n_phase"),
        ({"alpha": 0, "m": 1, "n_phase": 100, "d": 4}, "d"),
        ({"alpha": 0, "m": 1, "n_phase": 100, "phase": "raw"}, "phase"),
    ],
)
def test_bad_input_names_the_field(kwargs, field):
    with pytest.raises(VimuError) as err:
        edf_greenhall(kwargs.pop("alpha"), kwargs.pop("m"), kwargs.pop("n_phase"), **kwargs)
    assert err.value.field == field


def test_chi2_quantile_is_scipy_stats_to_the_bit():
    df = np.array([0.7, 1.0, 2.5, 10.0, 123.4, 1e4])[:, None]
    q = np.array([1e-6, 0.025, 0.16, 0.5, 0.84, 0.975])[None, :]
    np.testing.assert_array_equal(chi2_ppf(q, df), stats.chi2.ppf(q, df))
    assert chi2_ppf(0.5, 2.0) == pytest.approx(2 * np.log(2), rel=1e-12)  # median of chi2(2): 2 ln 2
