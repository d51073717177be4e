"""The run folder (vimu.runs): read back, labelled through the IMU-source registry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory
from vimu.datasets.tum import write_tum
from vimu.runs import CONFIG_FILE, RUN_FILE, TIMING_FILE, TRAJECTORY_FILE, label, read_run, run_label


def _folder(tmp_path, config: str | None, name: str = "run"):
    d = tmp_path / name
    d.mkdir()
    t = np.arange(5, dtype=np.int64) * 100_000_000
    q = np.tile([0.0, 0.0, 0.0, 1.0], (5, 1))
    write_tum(d / TRAJECTORY_FILE, PoseTrajectory(t, np.zeros((5, 3)), q, "world", "body"))
    if config is not None:
        (d / CONFIG_FILE).write_text(config)
    return d


def test_read_run_holds_everything_the_folder_has(tmp_path):
    d = _folder(tmp_path, "imu_source: {virtual: {imus: [imu1, imu2], reference: imu2}}\n")
    (d / RUN_FILE).write_text(json.dumps({"mode": "vio", "stats": {"keyframes": 3}}))
    (d / TIMING_FILE).write_text(json.dumps({"total_s": 1.5}))
    run = read_run(d)
    assert run.label == "virtual(imu1+imu2)" and run.run["stats"]["keyframes"] == 3
    assert run.timing == {"total_s": 1.5} and run.config["imu_source"]["virtual"]["reference"] == "imu2"
    assert len(run.trajectory()) == 5
    # A TUM file stands for its run, labelled by its stem unless it is the folder's trajectory.
    assert read_run(d / TRAJECTORY_FILE).label == "virtual(imu1+imu2)"


def test_labels_name_then_source_then_folder(tmp_path):
    assert label({"name": " all five ", "imu_source": {"single": "imu1"}}) == "all five"
    assert label({"imu_source": {"single": "imu1"}}) == "imu1"
    assert label({"imu_source": {"bogus": "imu1"}}) is None
    assert run_label(_folder(tmp_path, "imu_source: {bogus: 1}\n", "unparsable")) == "unparsable"
    assert run_label(_folder(tmp_path, None, "bare")) == "bare"


def test_broken_files_name_the_file(tmp_path):
    d = _folder(tmp_path, "imu_source: [unclosed\n")
    with pytest.raises(VimuError, match="not valid YAML") as err:
        read_run(d)
    assert err.value.source.endswith(CONFIG_FILE)
    d = _folder(tmp_path, None, "json")
    (d / RUN_FILE).write_text("{")
    with pytest.raises(VimuError, match="not valid JSON"):
        read_run(d)
    with pytest.raises(VimuError, match="run folder not found"):
        read_run(tmp_path / "nowhere")
