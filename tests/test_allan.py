"""Overlapping Allan deviation: equality with allantools, confidence-interval coverage, bad input."""

from __future__ import annotations

import allantools
import numpy as np
import pytest

from vimu.core.errors import VimuError
from vimu.fusion.allan import (
    ONE_SIGMA,
    allan_deviation,
    allan_from_stamps,
    averaging_factors,
    check_sampling,
    overlapping_allan_variance,
    tau_grid,
)

RATE = 100.0


def _imu_like(n: int, seed: int) -> np.ndarray:
    """(n, 3): white noise, a rate random walk, and a large offset (gravity) on the last channel."""
    rng = np.random.default_rng(seed)
    y = rng.normal(size=(n, 3)) * [1e-3, 2e-2, 5e-3]
    y[:, 1] += np.cumsum(rng.normal(size=n)) * 1e-4
    y[:, 2] += 9.81
    return y


@pytest.mark.parametrize("grid", ["log", "octave"])
def test_equals_allantools_oadev(grid):
    y = _imu_like(20_000, 1)
    ours = allan_deviation(y, RATE, grid=grid)
    for c in range(3):
        taus, adev, _, ns = allantools.oadev(y[:, c], rate=RATE, data_type="freq", taus=ours.taus)
        np.testing.assert_array_equal(taus, ours.taus)
        np.testing.assert_array_equal(ns, ours.n_terms)
        np.testing.assert_allclose(ours.adev[:, c], adev, rtol=1e-9, atol=0)


def _avar_longdouble(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Overlapping AVAR straight from the definition, in extended precision: the reference."""
    ph = np.concatenate([[0], np.cumsum(x.astype(np.longdouble))])
    return np.array(
        [
            np.sum((ph[2 * k :] - 2 * ph[k:-k] + ph[: -2 * k]) ** 2) / (2 * k * k * (ph.size - 2 * k))
            for k in m
        ]
    )


def _general(y: np.ndarray, m: np.ndarray) -> np.ndarray:
    """σ² at m through the phase path: adding m = 3 (not a power of two) routes every m there."""
    both = np.union1d(m, [3])
    return overlapping_allan_variance(y, both)[np.isin(both, m)]


def test_octave_path_exact_under_offset_and_random_walk():
    """A large offset on a random walk that dwarfs the white noise: the phase X grows to ~1e3
    while the second differences at m = 1 are ~1e-4, where differencing X costs digits, and
    the window sums dwarf their differences, where the octave identity cancels (its
    ill-conditioned τ are recomputed: within 1e-10 of the truth either way)."""
    n, offset = 1 << 16, 1e6
    rng = np.random.default_rng(5)
    wander = np.cumsum(rng.normal(size=n)) * 1e-4 + rng.normal(size=n) * 1e-8
    y = (offset + wander)[:, None]  # y − offset is exact: the reference sees the same samples
    m = tau_grid(n, RATE, grid="octave")
    truth = _avar_longdouble(y[:, 0] - offset, m)
    fast = overlapping_allan_variance(y, m)[:, 0]
    np.testing.assert_allclose(fast, truth, rtol=1e-10, atol=0)
    np.testing.assert_allclose(_general(y, m)[:, 0], truth, rtol=1e-9, atol=0)
    _, adev, _, _ = allantools.oadev(y[:, 0] - offset, rate=RATE, data_type="freq", taus=m / RATE)
    np.testing.assert_allclose(np.sqrt(fast), adev, rtol=1e-9, atol=0)


def test_octave_path_recomputes_ill_conditioned_taus():
    """A drift 5000× the noise: window sums dwarf their differences and the octave identity
    (sums of squares) would lose ~1e-8; those τ come from the phase's exact differences."""
    n = 1 << 17
    rng = np.random.default_rng(2)
    y = (rng.normal(size=n) * 1e-3 + np.linspace(0.0, 5.0, n))[:, None]
    m = tau_grid(n, RATE, grid="octave")
    truth = _avar_longdouble(y[:, 0] - y[0, 0], m)
    np.testing.assert_allclose(overlapping_allan_variance(y, m)[:, 0], truth, rtol=1e-10, atol=0)


def test_octave_path_short_records():
    for n in (3, 4, 5, 9, 100, 1000):
        y = _imu_like(n, 3)
        m = tau_grid(n, RATE, grid="octave")
        truth = np.stack([_avar_longdouble(y[:, c], m) for c in range(3)], axis=1)
        np.testing.assert_allclose(overlapping_allan_variance(y, m), truth, rtol=1e-12, atol=0)


@pytest.mark.parametrize("n", [36863, 36864, 102400])
def test_octave_path_chunk_edges(n):
    """Records whose lag-2^12 window sums fill one scratch chunk exactly, spill one entry into
    a second, or run through middle chunks to a partial last one; seven channels are copied
    out in groups of three, three and one."""
    rng = np.random.default_rng(n)
    y = np.concatenate([_imu_like(n, 4), _imu_like(n, 5), rng.normal(size=(n, 1))], axis=1)
    m = tau_grid(n, RATE, grid="octave")
    assert m[-1] >= 1 << 12  # both the chunked octaves and the swept ones run
    truth = np.stack([_avar_longdouble(y[:, c], m) for c in range(y.shape[1])], axis=1)
    np.testing.assert_allclose(overlapping_allan_variance(y, m), truth, rtol=1e-10, atol=0)


def test_octave_subset_matches_general_path():
    y = _imu_like(50_000, 2)
    m = np.array([2, 8, 64, 1024, 16384])  # octaves skipped in between still feed the next
    np.testing.assert_allclose(overlapping_allan_variance(y, m), _general(y, m), rtol=1e-10, atol=0)
    # With several bad channels the first one is named.
    bad = y.copy()
    bad[:, 1] = 0.25
    bad[7, 2] = np.inf
    with pytest.raises(VimuError, match=r"field 'gy'.*constant"):
        overlapping_allan_variance(bad, m, channels=("gx", "gy", "gz"))
    bad[3, 0] = np.nan
    with pytest.raises(VimuError, match=r"field 'gx'.*1 NaN/inf values \(first at sample 3\)"):
        overlapping_allan_variance(bad, m, channels=("gx", "gy", "gz"))


def test_explicit_taus_and_grid_limits():
    n = 1001
    m = tau_grid(n, RATE)
    assert m[0] == 1 and m[-1] == 500  # N − 2m ≥ 2 with N = n + 1 phase points
    assert np.all(np.diff(m) > 0)
    assert 22 <= m.size <= 28  # ~10 per decade over 2.7 decades (duplicates merged at small m)
    np.testing.assert_array_equal(tau_grid(n, RATE, grid="octave"), 2 ** np.arange(9))
    np.testing.assert_array_equal(averaging_factors([0.01, 0.5, 5.0], n, RATE), [1, 50, 500])
    with pytest.raises(VimuError, match="needs a record of at least 1003 samples"):
        averaging_factors([5.01], n, RATE)
    with pytest.raises(VimuError, match="shorter than one sample period"):
        averaging_factors([0.001], n, RATE)


def test_white_noise_ci_covers_truth_at_nominal_rate():
    """Over seeds, the ±1σ band holds the true ADEV N/√τ about 68% of the time at every τ."""
    n, density, seeds = 4000, 1e-3, 400
    rng = np.random.default_rng(7)
    y = rng.normal(size=(n, seeds)) * density * np.sqrt(RATE)
    res = allan_deviation(y, RATE)
    sel = res.taus <= 0.1 * res.duration_s
    truth = density / np.sqrt(res.taus[sel])[:, None]
    inside = (res.ci_low[sel] <= truth) & (truth <= res.ci_high[sel])
    per_tau = inside.mean(axis=1)
    # 400 seeds: binomial σ ≈ 2.3 %; at the longest τ the slope-based noise type misfires on
    # some seeds (the noise fit's model-based EDF does better, see test_noise_fit).
    assert np.all(np.abs(per_tau - ONE_SIGMA) < 0.1), per_tau
    assert abs(inside.mean() - ONE_SIGMA) < 0.03
    # A 95 % band is wider and covers more.
    wide = allan_deviation(y[:, :100], RATE, confidence=0.95)
    t100 = density / np.sqrt(wide.taus[sel])[:, None]
    assert ((wide.ci_low[sel] <= t100) & (t100 <= wide.ci_high[sel])).mean() > 0.9


def test_random_walk_ci_covers_truth():
    """Rate random walk K: true ADEV K·√(τ/3); coverage checked over seeds."""
    n, K, seeds = 20_000, 1e-4, 200
    rng = np.random.default_rng(3)
    y = np.cumsum(rng.normal(size=(n, seeds)) * K / np.sqrt(RATE), axis=0)
    res = allan_deviation(y, RATE, taus=np.array([0.1, 1.0, 10.0]))
    truth = K * np.sqrt(res.taus / 3)[:, None]
    inside = (res.ci_low <= truth) & (truth <= res.ci_high)
    assert np.all(res.alpha == -2)
    assert abs(inside.mean() - ONE_SIGMA) < 0.07, inside.mean(axis=1)


def test_sampling_report_and_refusal():
    rng = np.random.default_rng(0)
    period = 10_000_000
    t = np.arange(2000, dtype=np.int64) * period
    ok = check_sampling(t + rng.integers(-200_000, 200_000, t.size))
    assert ok.uniform and ok.rate_hz == pytest.approx(100.0, rel=1e-3) and ok.jitter_max < 0.05
    jittery = t + rng.integers(-2_000_000, 2_000_000, t.size)  # ±20 % of the period
    gapped = np.delete(jittery, np.arange(500, 520))
    y = rng.normal(size=(gapped.size, 2))
    with pytest.raises(VimuError, match=r"non-uniform sampling: .*1 gap \(at 4\.99 s .*--resample") as err:
        allan_from_stamps(gapped, y, source="imu.csv")
    assert "imu.csv" in str(err.value) and "field 't'" in str(err.value)
    res = allan_from_stamps(gapped, y, resample=True, channels=("gx", "gy"))
    rep = res.sampling
    assert rep.resampled and rep.n_gaps == 1 and rep.n_missing == 20
    assert rep.n_output == 2000 and 19 <= rep.n_interpolated_in_gaps <= 21
    assert rep.rate_hz == pytest.approx(100.0, rel=2e-4)
    assert res.n_samples == rep.n_output
    with pytest.raises(VimuError, match="repeated or go backwards"):
        check_sampling(np.array([0, 10, 10, 20], dtype=np.int64))
    with pytest.raises(VimuError, match="integer nanoseconds"):
        check_sampling(np.array([0.0, 0.01, 0.02]))


def test_bad_signals_are_refused():
    y = np.random.default_rng(0).normal(size=(1000, 3))
    with_nan = y.copy()
    with_nan[10, 1] = np.nan
    with pytest.raises(VimuError, match=r"field 'gy'.*NaN/inf values \(first at sample 10\)"):
        allan_deviation(with_nan, RATE, channels=("gx", "gy", "gz"), source="x.csv")
    const = y.copy()
    const[:, 2] = 0.25
    with pytest.raises(VimuError, match=r"field 'gz'.*constant"):
        allan_deviation(const, RATE, channels=("gx", "gy", "gz"))
    with pytest.raises(VimuError, match=r"field 'gx'.*constant"):
        allan_deviation(const[:, 2:], RATE, taus=np.array([0.02, 0.03]), channels=("gx",))
    with pytest.raises(VimuError, match=r"field 'gy'.*too large to sum"):
        allan_deviation(y * [1, 1e200, 1], RATE, channels=("gx", "gy", "gz"))
    with pytest.raises(VimuError, match="longest supported τ is 4.99 s"):
        allan_deviation(y, RATE, taus=np.array([1.0, 10.0]))
    with pytest.raises(VimuError, match="at least 3 samples"):
        allan_deviation(y[:2], RATE)
    with pytest.raises(VimuError, match="positive number of Hz"):
        allan_deviation(y, 0.0)


def test_gaps_are_not_jitter_and_segments_pool_the_record():
    """A uniform 100 Hz record with two missing stretches (what `vimu fuse --rate` writes): the
    jitter is zero, the gaps are listed with their times and lengths, and the segment-wise ADEV
    of white noise matches the truth σ/√τ and the gap-free estimate of the same samples."""
    rng = np.random.default_rng(7)
    n, sigma = 30_000, 2e-3
    t = np.arange(n, dtype=np.int64) * 10_000_000
    keep = np.ones(n, dtype=bool)
    keep[10_000:10_009] = False  # 100 ms: 9 samples missing
    keep[20_000:20_030] = False  # 310 ms
    y = rng.normal(size=(n, 2)) * sigma
    rep = check_sampling(t[keep])
    assert rep.jitter_max < 1e-9 and rep.n_gaps == 2 and rep.n_missing == 39 and not rep.uniform
    assert rep.gaps[0] == pytest.approx((99.99, 0.1)) and rep.gaps[1][1] == pytest.approx(0.31)
    assert rep.segment_starts == (10_000, 19_991)
    res = allan_from_stamps(t[keep], y[keep], taus=np.array([0.01, 0.1, 1.0, 10.0]))
    assert res.sampling.segmented and res.segment_lengths == (10_000, 9_991, 9_970)
    assert "2 gaps (at 99.99 s for 100 ms, at 199.99 s for 310 ms" in res.sampling.summary()
    truth = sigma / np.sqrt(res.taus * RATE)
    # Within 3σ of the estimate's own spread, 1/√(2·edf) relative.
    assert np.all(np.abs(res.adev / truth[:, None] - 1) < 3 / np.sqrt(2 * res.edf))
    # τ = 10 s fits only the segments of ≥ 2001 samples; the EDF pools the three segments.
    whole = allan_deviation(y[keep], RATE, taus=res.taus)
    np.testing.assert_allclose(res.adev[:3], whole.adev[:3], rtol=0.03)
    assert res.n_terms[0] == sum(s + 1 - 2 for s in res.segment_lengths)
    assert np.all(res.edf[0] > 0.95 * whole.edf[0])
    with pytest.raises(VimuError, match=r"more than 1 gaps .*--max-gaps 2\) or .*--resample"):
        allan_from_stamps(t[keep], y[keep], max_gaps=1)
