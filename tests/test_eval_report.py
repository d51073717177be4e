"""The single-run evaluation report: what it holds beside the errors, its files, and the page in a
real browser (Debian chromium through chromium-driver, selenium)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_page_self_contained
from test_eval import T0, T_GT, T_VIO, drifting_estimate, ground_robot, write_tum
from test_eval_explain import run_folder

from vimu.eval.compare import evaluate_runs
from vimu.eval.report import PLOT_FILES
from vimu.eval.runs import read_tum

LONG = "virtual(imu1+imu2+imu3+imu4+imu5, weighted, rank_tol 0.05)"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """One report of two configurations (one with a long label), written once for these tests."""
    root = tmp_path_factory.mktemp("report")
    gt = write_tum(root / "gt.tum", T_GT, *ground_robot(T_GT - T0))
    runs = [
        run_folder(root / "imu3", T_VIO, *drifting_estimate(seed=2), "imu3"),
        run_folder(root / "virtual", T_VIO, *drifting_estimate(seed=3), LONG),
    ]
    vision = {
        "keyframes": 120,
        "visual_fraction": 0.95,
        "imu_only_fraction": 0.05,
        "landmarks_min": 12,
        "landmarks_median": 48.0,
        "longest_imu_only_s": 0.5,
        "reinitializations": 0,
        "smoother_resets": 0,
        "status": "vio",
    }
    record = json.loads((runs[0] / "run.json").read_text())
    (runs[0] / "run.json").write_text(json.dumps(record | {"vision": vision}))
    return evaluate_runs(gt, runs, root / "out", progress=False)


@pytest.mark.slow
def test_report_says_what_ran_and_saves_tables_and_aligned_trajectories(report):
    files = report.files
    summary = json.loads(files.metrics_json.read_text())
    info = [c["run"] for c in summary["configurations"]]
    assert [i["label"] for i in info] == ["imu3", LONG]
    assert info[0]["imu_source"] == "imu3 alone" and info[0]["realtime_factor"] == 2.5
    assert info[0]["noise"].startswith("calibration (Kalibr densities): gyro white 0.00017")
    assert info[0]["vision"].startswith("vio") and "unknown" in info[1]["vision"]
    ev = report.evaluations[0]
    assert info[0]["path_m"] == pytest.approx(ev.ref.path_length) and info[0]["duration_s"] == pytest.approx(
        59.95
    )
    # KITTI-style segments: 10..50 % of the matched path, in % and deg/100 m.
    m = ev.metrics
    assert [s.fraction for s in m.segments] == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert [s.length_m for s in m.segments] == [
        float(f"{f * m.gt_path_length_m:.2g}") for f in (0.1, 0.2, 0.3, 0.4, 0.5)
    ]
    assert all(s.n_pairs > 100 and 0 < s.trans_pct < 20 for s in m.segments)
    # The aligned estimate as TUM: read back, it gives the same ATE as the report.
    aligned = read_tum(files.aligned_tum["imu3"])
    truth = read_tum(files.aligned_tum["ground truth"])
    ate = np.sqrt(np.mean(np.sum((aligned.positions_xyz - truth.positions_xyz) ** 2, axis=1)))
    assert ate == pytest.approx(m.ape_trans_m.rmse, rel=1e-6)
    # Tables as CSV and LaTeX, the same rows as the report.
    csv_rows = files.table_csv.read_text().splitlines()
    assert csv_rows[0].startswith("configuration,matched,ATE RMSE [m]") and csv_rows[1].startswith(
        "imu3,1200/1200,"
    )
    tex = files.table_tex.read_text()
    assert "\\begin{tabular}" in tex and "KITTI t [\\%]" in tex and "virtual(imu1+imu2" in tex
    assert sorted(p.name for p in files.plots.values()) == sorted(PLOT_FILES.values())


@pytest.mark.slow
def test_report_in_a_real_browser(report, browser, artifacts):
    page = report.files.report_html.as_uri()
    for width in (1400, 800):
        browser.set_window_size(width, 1000)
        browser.get(page)
        images = browser.execute_script(
            "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth]);"
        )
        assert len(images) == len(PLOT_FILES)
        assert all(ok and w > 0 for _, ok, w in images), images
        scroll = browser.execute_script(
            "return [document.documentElement.scrollWidth, document.documentElement.clientWidth];"
        )
        assert scroll[0] <= scroll[1], f"horizontal scroll at {width} px: {scroll}"
        # Every table fits its page: nothing is wider than the body.
        widest = browser.execute_script(
            "const b = document.body.clientWidth;"
            "return Array.from(document.querySelectorAll('table')).map(t => t.scrollWidth - b);"
        )
        assert max(widest) <= 0, widest
        assert browser.find_element("tag name", "h1").text == "Trajectory evaluation"
        browser.save_screenshot(str(artifacts / f"report-{width}.png"))
    assert_page_self_contained(browser)
    assert (artifacts / "report-800.png").stat().st_size > 10_000
