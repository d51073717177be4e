"""Sweep pieces without a cluster: perturbations on a sequence, a run past its timeout, run ids."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.sequence import CameraStream, Sequence
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.eval.sweep import stable_hash
from vimu.eval.sweep_engine import execute_run
from vimu.eval.sweep_perturb import apply_to_sequence, blackout_filter


def _sequence() -> Sequence:
    t = np.arange(1000, dtype=np.int64) * 10_000_000  # 100 Hz, 10 s
    imu = ImuSamples(t, np.zeros((1000, 3)), np.tile([0.0, 0.0, 9.81], (1000, 1)), name="imu1")
    cal = ImuCalibration("imu1", np.eye(3), np.array([0.1, 0.0, 0.0]))
    cam = CameraStream(
        "cam0", np.arange(50, dtype=np.int64) * 200_000_000, lambda i: np.full((4, 4), 7), None
    )
    return Sequence(imus={"imu1": imu}, calibrations={"imu1": cal}, cameras={"cam0": cam})


def test_camera_blackout_darkens_exactly_the_window():
    seq = _sequence()  # frames every 0.2 s
    black = blackout_filter(seq, "cam0", {"camera_blackout": {"start_s": 1.0, "duration_s": 2.0}})
    dark = [i for i in range(50) if not black(i, np.full((4, 4), 7)).any()]
    assert dark == list(range(5, 15))
    assert blackout_filter(seq, "cam0", {}) is None


def test_imu_fault_bias_and_stuck():
    seq = apply_to_sequence(
        _sequence(),
        {
            "imu_fault": {
                "imu": "imu1",
                "sensor": "gyro",
                "kind": "bias",
                "value": [0.5, 0, 0],
                "start_s": 2.0,
                "duration_s": 1.0,
            }
        },
    )
    g = seq.imus["imu1"].gyro[:, 0]
    assert np.flatnonzero(g).tolist() == list(range(200, 300)) and np.all(g[200:300] == 0.5)
    seq = _sequence()
    seq.imus["imu1"].accel[:, 2] += np.arange(1000) * 1e-3
    seq = apply_to_sequence(
        seq, {"imu_fault": {"imu": "imu1", "sensor": "accel", "kind": "stuck", "start_s": 5}}
    )
    a = seq.imus["imu1"].accel[:, 2]
    assert np.all(a[500:] == a[500]) and a[499] < a[500]


def test_calibration_error_has_exactly_the_given_size():
    seq = apply_to_sequence(
        _sequence(), {"calibration_error": {"rotation_deg": 0.5, "translation_m": 0.004, "seed": 3}}
    )
    cal = seq.calibrations["imu1"]
    assert np.rad2deg(Rotation.from_matrix(cal.R_imu_body).magnitude()) == pytest.approx(0.5, rel=1e-9)
    assert np.linalg.norm(cal.p_body_imu - [0.1, 0.0, 0.0]) == pytest.approx(0.004, rel=1e-9)


@pytest.mark.slow
def test_run_past_its_timeout_is_killed_and_recorded_failed(tmp_path):
    task = {
        "out": str(tmp_path),
        "run_id": "slow",
        "spec": {},
        "command": ["/bin/sh", "-c", "echo started >&2; exec sleep 60"],
        "timeout_s": 2.0,
    }
    result = execute_run(task)
    assert result["status"] == "failed" and result["returncode"] is None
    assert result["error"] == "timed out after 2 s: started" and "started" in result["stderr_tail"]
    assert result["seconds"] < 30
    assert json.loads((tmp_path / "runs" / "slow" / "result.json").read_text())["status"] == "failed"


def test_run_id_hash_is_canonical():
    assert stable_hash({"a": 1, "b": [1.5, None]}) == stable_hash({"b": [1.5, None], "a": 1})
    assert stable_hash({"a": 1}) != stable_hash({"a": 1.0000001})
