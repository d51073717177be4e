"""IEEE 952 fit: known white noise and rate random walk recovered; no invented random walk."""

from __future__ import annotations

import numpy as np
import pytest

from vimu.core.errors import VimuError
from vimu.fusion.allan import ONE_SIGMA, allan_deviation
from vimu.fusion.noise_fit import fit_noise

RATE = 100.0
N_TRUE = 2e-4  # rad/√s
K_TRUE = 2e-6  # rad/s/√s: the +½ line crosses the white line at τ = √3·N/K ≈ 173 s


def _record(n: int, seed: int, white: float = N_TRUE, walk: float = K_TRUE) -> np.ndarray:
    rng = np.random.default_rng(seed)
    y = rng.standard_normal(n) * (white * np.sqrt(RATE))
    if walk:
        y += np.cumsum(rng.standard_normal(n) * (walk / np.sqrt(RATE)))
    return y


def _fit(y: np.ndarray, **kwargs):
    return fit_noise(allan_deviation(y, RATE, channels=("gx",)), "gx", **kwargs)


def test_white_noise_within_2_percent_at_1e6_samples():
    fit = _fit(_record(10**6, 11))
    white = fit["white"]
    assert white.identified and white.unit == "rad/sqrt(s)"
    assert white.value == pytest.approx(N_TRUE, rel=0.02)
    assert fit.slope["white"].value == pytest.approx(N_TRUE, rel=0.02)
    assert fit["random_walk"].unit == "rad/s/sqrt(s)" and fit["bias_instability"].unit == "rad/s"
    assert not fit["quantization"].fitted and fit["quantization"].value is None


@pytest.mark.slow
def test_random_walk_within_10_percent_at_1e7_samples_median_of_5_seeds():
    walks, slope_walks = [], []
    for seed in range(5):
        fit = _fit(_record(10**7, 100 + seed))
        assert fit["random_walk"].identified, fit["random_walk"].note
        assert fit.tau_max <= 0.1 * 1e5
        walks.append(fit["random_walk"].value)
        slope_walks.append(fit.slope["random_walk"].value)
        assert fit["white"].value == pytest.approx(N_TRUE, rel=0.01)
    assert np.median(walks) == pytest.approx(K_TRUE, rel=0.10)
    assert np.median(slope_walks) == pytest.approx(K_TRUE, rel=0.25)  # the cruder cross-check


def test_pure_white_noise_reports_no_random_walk():
    for seed in range(5):
        fit = _fit(_record(10**6, 200 + seed, walk=0.0))
        walk = fit["random_walk"]
        assert walk.value is None and not walk.identified
        assert "not identified" in walk.note
        assert fit.slope["random_walk"].value is None
        assert fit["white"].value == pytest.approx(N_TRUE, rel=0.02)
        # The joint 95 % upper bounds hold the truth and are not absurdly loose.
        assert N_TRUE <= fit["white"].upper_bound < 1.1 * N_TRUE
        assert 0 < walk.upper_bound < 1e-5


@pytest.mark.slow
def test_model_based_ci_coverage_over_seeds():
    """With the EDF from the fitted model, the ±1σ band covers the truth ~68 % of the time."""
    inside = []
    for seed in range(60):
        y = _record(20_000, 300 + seed, walk=0.0)
        fit = _fit(y)
        sel = np.isfinite(fit.edf) & (np.arange(fit.edf.size) < fit.n_points)
        taus = allan_deviation(y, RATE).taus[sel]
        truth = N_TRUE / np.sqrt(taus)
        inside.append((fit.ci_low[sel] <= truth) & (truth <= fit.ci_high[sel]))
    rate = np.concatenate(inside).mean()
    assert abs(rate - ONE_SIGMA) < 0.05, rate


def test_quantization_on_request():
    """Angle read out with a white rounding error of step q: IEEE 952 quantization Q = q/√12."""
    rng = np.random.default_rng(5)
    n, q = 400_000, 1e-4  # rad per count
    angle = np.cumsum(rng.standard_normal(n + 1) * (N_TRUE * np.sqrt(RATE))) / RATE
    angle += rng.uniform(-q / 2, q / 2, n + 1)  # the (dithered) rounding error, white in angle
    y = np.diff(angle) * RATE
    fit = _fit(y, quantization=True, ramp=True)
    assert fit["quantization"].identified and fit["quantization"].unit == "rad"
    assert fit["quantization"].value == pytest.approx(q / np.sqrt(12), rel=0.05)
    assert fit["white"].value == pytest.approx(N_TRUE, rel=0.05)
    assert fit["ramp"].fitted and fit["ramp"].value is None  # no ramp in the data
    assert _fit(y)["quantization"].note.startswith("not fitted")


def test_too_short_and_bad_arguments():
    res = allan_deviation(_record(30, 1), RATE, channels=("gx",))
    with pytest.raises(VimuError, match="too short to fit"):
        fit_noise(res, "gx")
    res = allan_deviation(_record(10_000, 1), RATE, channels=("q1",))
    with pytest.raises(VimuError, match="cannot tell the unit"):
        fit_noise(res, "q1")
    assert fit_noise(res, "q1", unit="rad/s")["white"].value == pytest.approx(N_TRUE, rel=0.05)
    with pytest.raises(VimuError, match="unknown noise terms"):
        fit_noise(res, "q1", unit="rad/s", terms=("white", "pink"))
