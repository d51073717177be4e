"""The scaling study: virtual-IMU noise of N fused MEMS IMUs against 1/√N, the tactical IMU and the
prediction Σ_v = G diag(σ²) Gᵀ from the member fits."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vimu.fusion.array import build_array
from vimu.fusion.noise_predict import compare_rows, predict_virtual_noise, scaling_study
from vimu.fusion.simulate import layout
from vimu.main import main


@pytest.fixture(scope="module")
def study():
    # 10 min per IMU is plenty for white noise (the fit's N is good to ~1 %).
    return scaling_study(range(1, 19), duration_s=600.0, tactical_duration_s=1200.0, seed=3)


def _virtual(study):
    return {r.n_imus: r for r in study.rows if r.kind == "virtual"}


@pytest.mark.slow
def test_gyro_arw_scales_as_one_over_sqrt_n(study):
    rows = _virtual(study)
    arw1 = rows[1].fitted["gyro_white"]
    assert np.all(np.isfinite(arw1))
    for n, r in rows.items():
        ratio = r.fitted["gyro_white"] * np.sqrt(n) / arw1
        assert np.all(np.abs(ratio - 1) < 0.10), (n, ratio)


@pytest.mark.slow
def test_virtual_gyro_beats_tactical_from_four_imus(study):
    tactical = next(r for r in study.rows if r.kind == "tactical")
    tac = tactical.fitted["gyro_white"]
    assert np.allclose(tac, 0.12 * np.pi / 180 / 60, rtol=0.03)  # 0.12 deg/√h, the preset
    rows = _virtual(study)
    for n, r in rows.items():
        better = np.all(r.fitted["gyro_white"] < tac.min())
        assert better == (n >= 4), (n, r.fitted["gyro_white"], tac)


@pytest.mark.slow
def test_predicted_and_fitted_white_noise_agree_per_axis(study):
    for entry in compare_rows(study):
        for q in ("gyro_white", "accel_white"):
            ratio = np.array(entry["fitted_over_predicted"][q], dtype=float)
            assert np.all(np.abs(ratio - 1) < 0.10), (entry["n_imus"], q, ratio)
    for r in _virtual(study).values():
        for q in ("gyro_white", "accel_white"):
            assert np.all(np.abs(r.fitted[q] / r.injected[q] - 1) < 0.10), (r.n_imus, q)


@pytest.mark.slow
def test_member_reference_raises_vrw_and_is_predicted(study):
    """Virtual frame at imu1: the accel map extrapolates over the lever arms (gain > 1/√N)."""
    st = scaling_study([1, 2, 6], reference="imu1", duration_s=600.0, tactical_duration_s=300.0, seed=3)
    centroid = _virtual(study)
    for n, r in _virtual(st).items():
        if n == 1:
            continue
        # No axis improves (within the fit's 1 %); the axes across the lever arms get worse.
        assert np.all(r.fitted["accel_white"] >= centroid[n].fitted["accel_white"] * 0.99)
        assert r.fitted["accel_white"].mean() > 1.1 * centroid[n].fitted["accel_white"].mean()
        assert np.all(np.abs(r.fitted["accel_white"] / r.predicted["accel_white"] - 1) < 0.10)
        np.testing.assert_allclose(r.fitted["gyro_white"], centroid[n].fitted["gyro_white"], rtol=1e-9)


def test_prediction_is_the_linear_map_of_member_densities():
    calibs = layout("cube", 8, spacing=0.1)
    array = build_array(calibs)
    sigma = np.linspace(1.0, 2.0, 24).reshape(8, 3) * 1e-4
    pred = predict_virtual_noise(array, {"gyro_white": sigma, "accel_white": sigma})
    G = array.maps().gyro
    np.testing.assert_allclose(
        pred.covariance["gyro_white"], G @ np.diag(sigma.ravel() ** 2) @ G.T, rtol=1e-12
    )
    # Aligned IMUs: the gyro map averages, so each axis is the RMS of the members / √N.
    np.testing.assert_allclose(pred.density["gyro_white"], np.sqrt((sigma**2).mean(axis=0) / 8), rtol=1e-12)


@pytest.mark.slow
def test_rate_random_walk_prediction_on_a_longer_record():
    """1 h: the accel walk is identified; fit vs prediction within the record's statistics (~20 %)."""
    st = scaling_study([1, 4], duration_s=3600.0, tactical_duration_s=600.0, seed=5)
    four = _virtual(st)[4]
    fitted, predicted, injected = (
        getattr(four, k)["accel_walk"] for k in ("fitted", "predicted", "injected")
    )
    assert np.all(np.isfinite(fitted))
    assert np.all(np.abs(fitted / injected - 1) < 0.35), fitted / injected
    assert abs(np.median(fitted / predicted) - 1) < 0.25, fitted / predicted


@pytest.mark.slow
def test_cli_writes_table_and_figure(tmp_path, capsys):
    code = main(
        ["study", "scaling", "--n", "1..3,8", "--layout", "cube", "--duration", "300",
         "--tactical-duration", "300", "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    # The terminal gets the SI columns in 100 columns; table1.md the paper's units too.
    assert "virtual N=8" in out and "virtual gyro ARW below the tactical" in out
    assert (
        "deg/sqrt(h)" not in out and max(len(s) for s in out.splitlines() if not s.startswith("wrote")) <= 100
    )
    md = (tmp_path / "table1.md").read_text()
    assert "virtual N=8" in md and "m/s/h/sqrt(h)" in md and "deg/sqrt(h)" in md
    csv = (tmp_path / "table1.csv").read_text().splitlines()
    assert len(csv) == 1 + (2 + 4) * 4 * 3  # MEMS, tactical, N = 1, 2, 3, 8; 4 quantities; 3 axes
    doc = json.loads((tmp_path / "study.json").read_text(), parse_constant=lambda t: pytest.fail(t))
    assert doc["config"]["layout"] == "cube" and doc["config"]["n_values"] == [1, 2, 3, 8]
    assert (tmp_path / "scaling.png").stat().st_size > 20_000
    assert main(["study", "scaling", "--n", "0..3", "--out", str(tmp_path)]) == 2
    assert "N values must be >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_figure_ticks_every_n_and_marks_upper_bounds(study):
    from vimu.eval.scaling_plot import _ORDER, scaling_figure

    fig = scaling_figure(study)
    virtual = [r for r in study.rows if r.kind == "virtual"]
    n_bounds = 0
    for ax, q in zip(fig.axes[:4], _ORDER, strict=True):
        assert [int(t) for t in ax.get_xticks()] == list(range(1, 19))
        unidentified = [
            r for r in virtual if not np.isfinite(r.fitted[q]).any() and np.isfinite(r.upper[q]).any()
        ]
        bounds = [line for line in ax.get_lines() if line.get_marker() == "v"]
        assert sum(len(line.get_xdata()) for line in bounds) == len(unidentified)
        n_bounds += len(unidentified)
    # The 600 s record leaves some random walks unidentified: the figure draws them as bounds.
    assert n_bounds > 0
    # One legend, outside the panels.
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
