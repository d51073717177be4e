"""`vimu run`: a real MagPIE drive (no camera: dead reckoning) and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from vimu.datasets.tum import read_tum
from vimu.main import main
from vimu.vio.health import VisionHealth


@pytest.mark.slow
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
    assert info["imu_source"]["noise_origin"].startswith("calibration (noise 'allan' found no static segment")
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
    # `vimu eval` shows each run's health beside ATE/RPE (here against a run as the truth);
    # a VIO run's `vision` block is read back as written.
    vio = tmp_path / "vio"
    vio.mkdir()
    (vio / "trajectory.tum").write_text((out / "trajectory.tum").read_text())
    health = VisionHealth(100, 0.7, 0.25, 0, 40.0, 3.5, 1, 0, "degraded")
    (vio / "run.json").write_text(json.dumps({"mode": "vio", "vision": health.to_dict()}))
    capsys.readouterr()
    gt = str(out / "trajectory.tum")
    assert main(["eval", "--gt", gt, str(out), str(vio), "--out", str(tmp_path / "r")]) == 0
    printed = capsys.readouterr().out
    assert "imu1: vision: imu_only (dead reckoning)" in printed
    # A long health line wraps at 100 columns, continuation lines indented.
    assert max(len(line) for line in printed.splitlines()) <= 100
    assert f"vio: {health.summary()}" in " ".join(printed.split())


def test_bad_config_is_one_line_and_exit_2(tmp_path, capsys):
    config = tmp_path / "bad.yaml"
    config.write_text(yaml.safe_dump({"dataset": {"path": str(tmp_path)}, "imu_source": {"single": "imu1"}}))
    assert main(["run", str(config), "--out", str(tmp_path / "o"), "--set", "backend.lag=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "backend.lag" in err
    assert main(["run", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "file not found" in capsys.readouterr().err


@pytest.mark.slow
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
    assert main(["run", str(config), "--out", str(out), "--no-progress"]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["mode"] == "vio" and info["stats"]["smoother_resets"] == 0
    # Standing still there is no parallax and so no landmark; the image confirms most keyframes
    # still, not all of the 8 in 4.7 s: more than 20 % unsupported is `degraded`, which --strict
    # refuses (exit 3) after writing the run folder.
    vision = info["vision"]
    assert vision["visual_fraction"] == 0.0 and vision["keyframes"] == info["stats"]["keyframes"]
    unsupported = info["stats"]["keyframes"] - info["stats"]["zero_velocity_keyframes"]
    assert vision["imu_only_fraction"] == pytest.approx(unsupported / vision["keyframes"], abs=0.15)
    assert vision["status"] == ("degraded" if vision["imu_only_fraction"] > 0.2 else "vio")
    code = main(["run", str(config), "--out", str(tmp_path / "strict"), "--no-progress", "--strict"])
    assert code == (3 if vision["status"] != "vio" else 0)
    assert info["stats"]["zero_velocity_keyframes"] >= 3
    traj = read_tum(out / "trajectory_src.tum")
    assert np.linalg.norm(traj.p_world_body - traj.p_world_body[0], axis=1).max() < 0.02


@pytest.mark.shared_data
def test_run_warnings_are_one_line_and_kept_whole_in_run_json(magpie_dir, tmp_path, capsys):
    # The five MagPIE IMUs sit nearly on a line: the virtual IMU warns of an unobservable
    # angular-acceleration axis, in a sentence longer than a terminal line.
    config = tmp_path / "virtual.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "dataset": {"path": str(magpie_dir / "talbot_ugv_1"), "format": "magpie"},
                "imu_source": {"virtual": ["imu1", "imu2", "imu3", "imu4", "imu5"]},
                "run": {"duration_s": 5},
            }
        )
    )
    out = tmp_path / "run"
    assert main(["run", str(config), "--out", str(out), "--no-progress"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]
    kept = json.loads((out / "run.json").read_text())["warnings"]
    assert err and len(err) == len(kept)
    assert any("is not observable" in text for text in kept)
    assert all(len(line) <= 100 for line in err)
    cut = [line for line, text in zip(err, kept, strict=True) if len(f"warning: {text}") > 100]
    assert cut and all(line.endswith("(see run.json)") for line in cut)
