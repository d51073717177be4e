"""`vimu demo` end to end on a short hallway: renders, runs both IMU sources, evaluates."""

from __future__ import annotations

import json

import pytest
import yaml

from vimu.main import main


@pytest.mark.acceptance
def test_demo_short_hallway(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--duration", "8", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "virtual(5 IMUs)" in printed and "report:" in printed
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    by_label = {r["label"]: r for r in metrics["configurations"]}
    assert set(by_label) == {"imu3", "virtual(5 IMUs)"}
    for r in by_label.values():
        assert r["n_matched"] >= 10
        # 8 s (1.6 s still): a few metres of path; no divergence means centimetres.
        assert r["ape_trans_m"]["rmse"] < 0.1, r["ape_trans_m"]
    for name in ("imu3", "virtual"):
        run = out / "runs" / name
        timing = json.loads((run / "timing.json").read_text())
        assert timing["keyframes"] >= 5 and timing["realtime_factor_vio"] > 0
        resolved = yaml.safe_load((run / "config.resolved.yaml").read_text())
        assert resolved["backend"]["lag_s"] > 0
        info = json.loads((run / "run.json").read_text())
        assert info["stats"]["smoother_resets"] == 0
    assert (out / "report" / "report.html").is_file()
