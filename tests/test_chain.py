"""The README's workflow on the real drive, each command's output the next one's input, with no
option a newcomer would not guess: fuse --rate 100 → allan → run (dead reckoning, noise from
allan's imu.yaml) → eval against the Tango ground truth."""

from __future__ import annotations

import json

import pytest
import yaml

from vimu.main import main


@pytest.mark.slow
@pytest.mark.shared_data
def test_fuse_allan_run_eval_on_talbot_ugv_1(magpie_dir, tmp_path, capsys):
    drive = magpie_dir / "talbot_ugv_1"
    fused = tmp_path / "virtual.csv"
    imus = [str(drive / f"imu{k}.csv") for k in range(1, 6)]
    calib = str(magpie_dir / "kalibr_imu_chain.yaml")
    assert main(["fuse", "--calib", calib, "--rate", "100", "--out", str(fused), *imus]) == 0

    # allan takes the fused record as it is: uniform at 100 Hz but for one 100 ms gap, which is a
    # gap (listed) and not jitter, so the estimate pools the two gap-free segments.
    assert main(["allan", str(fused), "--out", str(tmp_path / "allan")]) == 0
    out = " ".join(capsys.readouterr().out.split())  # the summary wraps at 100 columns
    assert "1 gap (at 50.24 s for 100 ms; ~9 samples missing); analysed as 2 gap-free segments" in out
    sampling = json.loads((tmp_path / "allan" / "allan.json").read_text())["sampling"]
    assert sampling["jitter_max"] < 1e-6 and sampling["segmented"] and not sampling["resampled"]
    assert sampling["gaps"] == [{"start_s": pytest.approx(50.24, abs=0.01), "length_s": pytest.approx(0.1)}]

    config = tmp_path / "run.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "dataset": {"path": str(drive), "format": "magpie"},
                "imu_source": {"virtual": ["imu1", "imu2", "imu3", "imu4", "imu5"]},
                "noise": "file:allan/imu.yaml",  # relative to the configuration file
            }
        )
    )
    run_dir = tmp_path / "run"
    assert main(["run", str(config), "--out", str(run_dir), "--no-progress"]) == 0
    info = json.loads((run_dir / "run.json").read_text())
    assert info["mode"] == "dead_reckoning"
    assert info["imu_source"]["noise_origin"] == f"file {tmp_path / 'allan' / 'imu.yaml'}"
    written = yaml.safe_load((tmp_path / "allan" / "imu.yaml").read_text())
    assert info["imu_source"]["noise"]["gyro_white"] == written["gyroscope_noise_density"]

    report = tmp_path / "report"
    assert main(["eval", "--gt", str(drive / "gt.txt"), str(run_dir), "--out", str(report)]) == 0
    metrics = json.loads((report / "metrics.json").read_text())
    (row,) = metrics["configurations"]
    # The ground truth has a 17 s hole (Tango lost tracking): 849 of the 1219 poses match.
    assert row["n_est"] == 1219 and row["n_matched"] == 849
    assert 60.0 < row["duration_s"] < 70.0 and (report / "report.html").is_file()
    assert not row["frames"]["rotation_comparable"]  # Tango's device frame, not the rig body

    # align-gt's YAML is eval's --gt-extrinsic: the rotation becomes comparable.
    align = tmp_path / "align.yaml"
    argv = ["align-gt", "--imu", imus[0], "--gt", str(drive), "--calib", calib, "--out", str(align)]
    assert main(argv) == 0
    report = tmp_path / "report_extrinsic"
    argv = [
        "eval",
        "--gt",
        str(drive / "gt.txt"),
        str(run_dir),
        "--out",
        str(report),
        "--gt-extrinsic",
        str(align),
    ]
    assert main(argv) == 0
    (row,) = json.loads((report / "metrics.json").read_text())["configurations"]
    assert row["frames"]["rotation_comparable"] and row["n_matched"] == 849
