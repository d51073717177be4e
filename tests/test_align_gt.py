"""Ground truth ↔ IMU alignment: synthetic truth, the MagPIE drive, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory
from vimu.core.types import ImuSamples
from vimu.datasets.imu_csv import read_imu_csv, write_imu_csv
from vimu.fusion.extrinsics import align_gt_imu
from vimu.main import main

# README: the rotation from the Tango device to imu1, (x, y, z, w).
DEVICE_TO_IMU1 = Rotation.from_quat([0.003, 0.719, -0.695, 0.003])


def _rate(t_s: np.ndarray) -> np.ndarray:
    """A body rate with energy on every axis (rad/s), (n, 3)."""
    freqs = np.array([[0.13, 0.41, 0.9], [0.21, 0.55, 1.3], [0.17, 0.33, 0.7]])
    amps = np.array([[0.6, 0.3, 0.2], [0.4, 0.3, 0.2], [0.8, 0.4, 0.3]])
    return np.stack(
        [(amps[k] * np.sin(2 * np.pi * freqs[k] * t_s[:, None] + k)).sum(1) for k in range(3)], axis=1
    )


def synthetic_pair(offset_s: float, R_imu_gt: Rotation, seed: int = 0, duration_s: float = 40.0):
    """Poses at 200 Hz integrated from a known rate, and a 100 Hz jittered gyro on a shifted clock."""
    rng = np.random.default_rng(seed)
    dt = 1e-3
    t = np.arange(0.0, duration_s, dt)
    # R_k = step_0 · step_1 ⋯ step_{k-1}, as a vectorized prefix product (log-depth scan).
    R = Rotation.concatenate([Rotation.identity(), Rotation.from_rotvec(_rate(t[:-1] + dt / 2) * dt)])
    shift = 1
    while shift < len(R):
        R = Rotation.concatenate([R[:shift], R[:-shift] * R[shift:]])
        shift *= 2
    T0 = 1_700_000_000_000_000_000
    pick = np.arange(0, t.size, 5)
    gt = PoseTrajectory(
        T0 + np.round(t[pick] * 1e9).astype(np.int64), np.zeros((pick.size, 3)), R[pick].as_quat()
    )
    t_gt = np.sort(rng.uniform(1.0, duration_s - 1.0, int(duration_s * 100)))  # jittered sample times
    bias = np.array([0.01, -0.02, 0.005])
    gyro = R_imu_gt.apply(_rate(t_gt)) + bias + rng.normal(scale=0.005, size=(t_gt.size, 3))
    t_imu = T0 + np.round((t_gt + offset_s) * 1e9).astype(np.int64)
    return gt, ImuSamples(t_imu, gyro, np.zeros_like(gyro), "imuX", "imuX")


@pytest.mark.parametrize("offset_s", [0.0, 0.0123, -3.7])
def test_synthetic_offset_and_rotation_recovered(offset_s):
    R_true = Rotation.from_euler("zyx", [120, -35, 80], degrees=True)
    gt, imu = synthetic_pair(offset_s, R_true)
    r = align_gt_imu(gt, imu)
    assert abs(r.offset_gt_imu_s - offset_s) < 1e-3
    assert (Rotation.from_matrix(r.R_imu_gt) * R_true.inv()).magnitude() < np.radians(0.1)
    np.testing.assert_allclose(r.gyro_bias, [0.01, -0.02, 0.005], atol=2e-3)
    assert abs(r.gyro_scale - 1.0) < 0.01 and r.speed_correlation > 0.99
    # Rich excitation on every axis: a well-conditioned problem and a small uncertainty.
    assert r.excitation_condition < 5 and np.all(r.rotation_sigma_deg < 0.1)


def test_never_overlapping_streams_are_an_error():
    gt, imu = synthetic_pair(0.0, Rotation.identity(), duration_s=20.0)
    far = imu.slice(slice(None))
    far.t_ns = imu.t_ns + 3600 * 10**9  # one hour later
    with pytest.raises(VimuError, match="never overlap"):
        align_gt_imu(gt, far)
    # Overlapping by only a few seconds at the best lag: too little to trust.
    near = imu.slice(slice(None))
    near.t_ns = imu.t_ns + 26 * 10**9
    with pytest.raises(VimuError, match="overlap less than"):
        align_gt_imu(gt, near, max_offset_s=10.0)


def test_still_ground_truth_is_an_error():
    gt, imu = synthetic_pair(0.0, Rotation.identity(), duration_s=20.0)
    still = PoseTrajectory(gt.t_ns, gt.p_world_body, np.tile([0, 0, 0, 1.0], (len(gt), 1)))
    with pytest.raises(VimuError):
        align_gt_imu(still, imu)


def _angle_to_reference(doc: dict) -> float:
    return float(np.degrees((Rotation.from_quat(doc["q_imu_gt_xyzw"]) * DEVICE_TO_IMU1.inv()).magnitude()))


def test_cli_on_talbot_ugv_1(magpie_dir, tmp_path, capsys):
    drive = magpie_dir / "talbot_ugv_1"
    out = tmp_path / "align.yaml"
    argv = ["align-gt", "--imu", str(drive / "imu1.csv"), "--gt", str(drive), "--out", str(out)]
    assert main([*argv, "--calib", str(magpie_dir / "kalibr_imu_chain.yaml")]) == 0
    doc = yaml.safe_load(out.read_text())
    assert abs(doc["offset_gt_imu_s"]) < 0.020
    assert _angle_to_reference(doc) < 2.0
    # README: the calibrated gyro's angular speed matches Tango's (≈ 1.00), the raw one ≈ 0.86.
    assert abs(doc["speed_ratio_turning"] - 1.0) < 0.03
    out_text = capsys.readouterr().out
    assert "clock offset" in out_text and max(len(line) for line in out_text.splitlines()) <= 100
    # Tango lost tracking for 17.3 s of the 68 s: the hole is named, not hidden in "overlap 43.5 s".
    assert doc["ground_truth_holes"] == [
        {"start_s": pytest.approx(22.2, abs=0.1), "length_s": pytest.approx(17.35, abs=0.01)}
    ]
    assert "ground truth holes inside the overlap: 1, 17.3 s without poses (17.3 s from 22.2 s" in out_text
    # Repairs as text, not a Python dict.
    assert "ground truth repairs: start duplicate rows dropped: 431;" in out_text and "{" not in out_text

    assert main(argv) == 0  # raw gyro: rotation direction unaffected, scale the raw one
    raw = yaml.safe_load(out.read_text())
    assert abs(raw["offset_gt_imu_s"]) < 0.020 and _angle_to_reference(raw) < 2.0
    assert 0.84 < raw["speed_ratio_turning"] < 0.89


def test_cli_recovers_a_shifted_clock(magpie_dir, tmp_path):
    drive = magpie_dir / "talbot_ugv_1"
    imu = read_imu_csv(drive / "imu1.csv")
    imu.t_ns = imu.t_ns + 2_500_000_000
    shifted = write_imu_csv(tmp_path / "imu1.csv", imu)
    out = tmp_path / "align.yaml"
    assert main(["align-gt", "--imu", str(shifted), "--gt", str(drive / "gt.txt"), "--out", str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    assert abs(doc["offset_gt_imu_s"] - 2.5) < 0.020
    assert _angle_to_reference(doc) < 2.0


def test_cli_errors_are_one_line(magpie_dir, tmp_path, capsys):
    drive = magpie_dir / "talbot_ugv_1"
    imu = read_imu_csv(drive / "imu1.csv")
    imu.t_ns = imu.t_ns + 10**12  # ~17 minutes later than the ground truth
    late = write_imu_csv(tmp_path / "imu1.csv", imu)
    assert main(["align-gt", "--imu", str(late), "--gt", str(drive)]) == 2
    err = capsys.readouterr().err
    assert "never overlap" in err and len(err.strip().splitlines()) == 1
    chain = magpie_dir / "kalibr_imu_chain.yaml"
    assert (
        main(["align-gt", "--imu", str(late), "--gt", str(drive), "--calib", str(chain), "--name", "imu9"])
        == 2
    )
    assert "no entry 'imu9'" in capsys.readouterr().err


def test_euroc_ground_truth_is_the_imu_frame(euroc_dir, tmp_path):
    """EuRoC's ground truth is of the body = imu0 frame: identity rotation, ~zero offset."""
    mav0 = euroc_dir / "mav0"
    out = tmp_path / "euroc.yaml"
    gt = mav0 / "state_groundtruth_estimate0" / "groundtruth_tum.txt"
    imu = mav0 / "imu0" / "data.csv"
    assert main(["align-gt", "--imu", str(imu), "--gt", str(gt), "--out", str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    assert doc["imu_name"] == "imu0" and doc["imu_frame"] == "imu0"  # the folder, not "data"
    assert doc["ground_truth_holes"] == []
    assert abs(doc["offset_gt_imu_s"]) < 0.005
    assert np.degrees(Rotation.from_quat(doc["q_imu_gt_xyzw"]).magnitude()) < 0.2
    assert abs(doc["gyro_scale"] - 1.0) < 0.02 and doc["excitation_condition"] < 5
