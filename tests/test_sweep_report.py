"""Sweep aggregation against known numbers, and the sweep's report.html in a real browser."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_page_self_contained

from vimu.eval.aggregate import summarize, write_summary

ROOT = Path(__file__).resolve().parents[1]
SEEDS = [0, 1, 2, 3, 4]
ATE_A = [0.10, 0.20, 0.30, 0.40, 0.50]  # imu3, by seed
DIFF_B = [0.01, -0.02, 0.03, 0.04, 0.05]  # virtual − imu3, by seed: virtual lower only for seed 1


def _eval(ate: float, vision: dict | None = None, fdir: dict | None = None) -> dict:
    return {
        "ate_rmse_m": ate,
        "ate_pct_of_path": ate / 42.0 * 100,
        "rpe_trans_rmse_m": {"1": ate / 10, "5": ate / 3},
        "kitti": {"trans_pct": ate * 2, "rot_deg_per_m": ate / 100},
        "vision": vision,
        "fdir": fdir,
    }


def fake_sweep(out: Path) -> dict:
    """Two sources × five seeds (written in shuffled order) and one failed run."""
    runs = []
    order = [3, 0, 4, 1, 2]
    for source, values, n in (
        ("imu3", ATE_A, 1),
        ("virtual(imu1+imu2+imu3+imu4+imu5)", np.add(ATE_A, DIFF_B), 5),
    ):
        for k in order:
            run_id = f"{source[:4]}{k}"
            folder = out / "runs" / run_id
            folder.mkdir(parents=True)
            vision = {"tracked_features_median": 150 + k, "outage_s": 0.0, "reinitializations": [1] * k}
            (folder / "eval.json").write_text(
                json.dumps(_eval(float(values[k]), vision, {"events": [{}] * k}))
            )
            runs.append(
                {
                    "run_id": run_id,
                    "label": f"hallway · {source} seed {k}",
                    "axes": {
                        "dataset": "hallway-60s",
                        "imu_source": source,
                        "noise": "calibration",
                        "perturb": "none",
                    },
                    "seed": k,
                    "n_imus": n,
                    "folder": f"runs/{run_id}",
                    "status": "done",
                }
            )
    runs.append(
        {
            "run_id": "dead0000",
            "label": "hallway · imu3 · blackout seed 9",
            "axes": {
                "dataset": "hallway-60s",
                "imu_source": "imu3",
                "noise": "calibration",
                "perturb": "blackout",
            },
            "seed": 9,
            "n_imus": 1,
            "folder": "runs/dead0000",
            "status": "failed",
            "error": "killed by SIGSEGV",
            "stderr_tail": "Segmentation fault in gtsam::ISAM2::update " + "x" * 400,
        }
    )
    index = {"name": "report-test", "eval": {"rpe_deltas_m": [1.0, 5.0]}, "runs": runs}
    (out / "sweep.json").write_text(json.dumps(index))
    return index


def test_statistics_over_seeds_and_paired_comparison(tmp_path):
    summary = summarize(fake_sweep(tmp_path), tmp_path)
    confs = {c["configuration"]: c for c in summary.configurations}
    a = confs["imu3 · none"]["stats"]["ate_rmse_m"]
    # Known truth: mean 0.3, sample std sqrt(0.025), t(0.975, 4) = 2.7764451051977987.
    assert a["mean"] == pytest.approx(0.3) and a["median"] == pytest.approx(0.3)
    assert a["std"] == pytest.approx(np.sqrt(0.025))
    assert a["ci95_hi"] - a["mean"] == pytest.approx(2.7764451051977987 * np.sqrt(0.025) / np.sqrt(5))
    assert confs["imu3 · blackout"]["n_runs"] == 0 and confs["imu3 · blackout"]["n_failed"] == 1
    # Vision health and FDIR beside the errors: means over seeds.
    v = confs["virtual(imu1+imu2+imu3+imu4+imu5) · none"]["stats"]
    assert v["vision_tracked_features_median"]["mean"] == pytest.approx(152.0)
    assert v["vision_reinitializations_count"]["mean"] == pytest.approx(2.0)
    assert v["fdir_events"]["mean"] == pytest.approx(2.0)
    pair = next(p for p in summary.paired if p["context"]["perturb"] == "none")
    assert pair["a"] == "imu3" and pair["n"] == 5
    # Paired by seed although written shuffled: imu3 lower in 4 seeds, virtual lower in seed 1.
    assert (pair["wins_a"], pair["wins_b"], pair["ties"]) == (4, 1, 0)
    assert pair["mean_diff"] == pytest.approx(-np.mean(DIFF_B))
    # Exact two-sided signed-rank p for n = 5 with rank sum of the negatives 2 (|d| ranks 1..5,
    # the one negative difference has rank 2): P(W <= 2) = 3/32, doubled.
    assert pair["wilcoxon_p"] == pytest.approx(6 / 32)
    files = write_summary(summary, tmp_path)
    rows = files.summary_csv.read_text().splitlines()
    assert len(rows) == 1 + 3 and rows[0].startswith("configuration,dataset,imu_source,noise,perturb,n_imus")
    assert "\\begin{tabular}" in files.summary_tex.read_text()
    assert "imu3 $\\cdot$ none" in files.summary_tex.read_text()


def test_sweep_report_in_a_real_browser(tmp_path, browser):
    index = fake_sweep(tmp_path)
    files = write_summary(summarize(index, tmp_path), tmp_path, command="vimu sweep sweep.yaml --out DIR")
    artifacts = Path(os.environ.get("VIMU_TEST_ARTIFACTS", ROOT / "test-artifacts")) / "sweep-report"
    artifacts.mkdir(parents=True, exist_ok=True)
    driver = browser  # the session's chromium (tests/conftest.py)
    for width in (1400, 800):
        driver.set_window_size(width, 1000)
        driver.get(files.report_html.as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth]);"
        )
        assert len(images) == 2
        assert all(ok and w > 0 for _, ok, w in images), images
        scroll = driver.execute_script(
            "return [document.documentElement.scrollWidth, document.documentElement.clientWidth];"
        )
        assert scroll[0] <= scroll[1], f"horizontal scroll at {width} px: {scroll}"
        assert driver.find_element("tag name", "h1").text == "Sweep: report-test"
        assert "killed by SIGSEGV" in driver.page_source
        driver.save_screenshot(str(artifacts / f"report-{width}.png"))
    assert_page_self_contained(driver)
