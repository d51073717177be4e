"""`vimu run`: a real MagPIE drive (no camera: dead reckoning) and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from vimu.datasets.tum import read_tum
from vimu.main import main


@pytest.mark.shared_data
def test_run_writes_the_run_folder(magpie_dir, tmp_path, capsys):
    config = tmp_path / "drive.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "dataset": {"path": str(magpie_dir / "talbot_ugv_1"), "format": "magpie"},
                "imu_source": {"single": "imu1"},
                "noise": "allan",
            }
        )
    )
    out = tmp_path / "run"
    assert main(["run", str(config), "--out", str(out), "--no-progress", "--set", "init.window_s=1.5"]) == 0
    traj = read_tum(out / "trajectory.tum")
    info = json.loads((out / "run.json").read_text())
    assert info["mode"] == "dead_reckoning" and info["initialization"]["stationary"]
    # No 10 s static segment in the drive: the calibration's densities, and the run says so.
    assert info["imu_source"]["noise_origin"].startswith("calibration (allan requested")
    assert 60.0 < traj.duration_s < 70.0 and np.all(np.isfinite(traj.p_world_body))
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["init"]["window_s"] == 1.5 and resolved["backend"]["lag_s"] == 3.0
    assert json.loads((out / "timing.json").read_text())["sequence_s"] > 60.0
    # No camera: an IMU-only track, which --strict refuses (exit 3) after writing it.
    assert "vision: imu_only" in capsys.readouterr().out
    strict = tmp_path / "strict"
    args = [
        "run",
        str(config),
        "--out",
        str(strict),
        "--no-progress",
        "--strict",
        "--set",
        "run.duration_s=5",
    ]
    assert main(args) == 3
    assert (strict / "trajectory.tum").is_file()


def test_bad_config_is_one_line_and_exit_2(tmp_path, capsys):
    config = tmp_path / "bad.yaml"
    config.write_text(yaml.safe_dump({"dataset": {"path": str(tmp_path)}, "imu_source": {"single": "imu1"}}))
    assert main(["run", str(config), "--out", str(tmp_path / "o"), "--set", "backend.lag=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "backend.lag" in err
    assert main(["run", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "file not found" in capsys.readouterr().err


@pytest.mark.shared_data
def test_vio_on_real_stationary_euroc_frames_stays_put(euroc_dir, tmp_path, capsys):
    """Real images and IMU, platform standing (it moves ~2 mm): the estimate must not drift."""
    config = tmp_path / "euroc.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "dataset": {"path": str(euroc_dir), "format": "asl"},
                "imu_source": {"single": "imu0"},
                "noise": "calibration",
            }
        )
    )
    out = tmp_path / "run"
    # --strict: the camera constrained the run (standing still, every keyframe confirmed by it).
    assert main(["run", str(config), "--out", str(out), "--no-progress", "--strict"]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["mode"] == "vio" and info["stats"]["smoother_resets"] == 0
    assert info["vision"]["status"] == "vio" and info["vision"]["imu_only_fraction"] <= 0.2
    # `vimu eval` shows the health beside ATE/RPE (here against the run itself as the truth).
    capsys.readouterr()
    assert main(["eval", "--gt", str(out / "trajectory.tum"), str(out), "--out", str(tmp_path / "rep")]) == 0
    assert "imu0: vision: vio; " in capsys.readouterr().out
    assert info["stats"]["zero_velocity_keyframes"] >= 3
    traj = read_tum(out / "trajectory_src.tum")
    assert np.linalg.norm(traj.p_world_body - traj.p_world_body[0], axis=1).max() < 0.02
