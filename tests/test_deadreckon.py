"""IMU-only dead reckoning: exact on an analytic trajectory; anchored drift on the real MagPIE drive."""

from __future__ import annotations

import numpy as np
import pytest
from test_backend import trajectory

from vimu.core.errors import VimuError
from vimu.core.types import ImuSamples
from vimu.datasets.magpie import read_magpie
from vimu.fusion.array import UnobservableWarning
from vimu.fusion.extrinsics import align_gt_imu
from vimu.vio.deadreckon import dead_reckon, drift_against_ground_truth
from vimu.vio.imu_source import SingleImu, VirtualImu


def test_exact_imu_reproduces_the_trajectory():
    t = np.arange(0.0, 10.0, 1 / 400)
    R, p, v, a, w = trajectory(t)
    f = np.einsum("nji,nj->ni", R, a + [0.0, 0.0, 9.81])
    imu = ImuSamples((t * 1e9).astype(np.int64), w, f, frame="body")
    traj, vel = dead_reckon(imu, 0, R[0], p[0], v[0], np.zeros(3), np.zeros(3), out_rate_hz=10)
    k = np.searchsorted(t * 1e9, traj.t_ns)
    # Zero-order hold at 400 Hz over 8 s of motion: millimetres.
    assert np.abs(traj.p_world_body - p[k]).max() < 0.01
    assert np.abs(vel - v[k]).max() < 0.005
    assert traj.duration_s == pytest.approx(t[-1], abs=1e-6)


def test_a_start_between_samples_integrates_from_the_start():
    """The state given is the state at the start, between two 100 Hz samples: the piece up to
    the next sample is integrated, not skipped (skipping it applied the state 8 ms late)."""
    t = np.arange(0.0, 6.0, 1 / 100)
    R, p, v, a, w = trajectory(t)
    f = np.einsum("nji,nj->ni", R, a + [0.0, 0.0, 9.81])
    imu = ImuSamples((t * 1e9).astype(np.int64), w, f, frame="body")
    start = 3.002  # s, 2 ms after a sample, moving at 0.8 m/s
    R0, p0, v0, _, _ = trajectory(np.array([start]))
    traj, _ = dead_reckon(imu, int(start * 1e9), R0[0], p0[0], v0[0], np.zeros(3), np.zeros(3))
    k = np.searchsorted(t * 1e9, traj.t_ns)
    assert traj.t_ns[0] == imu.t_ns[301]  # outputs stay on the samples' grid
    # Measured 2.1 mm; starting the given state at the next sample instead: 14 mm.
    assert np.abs(traj.p_world_body - p[k]).max() < 0.005
    with pytest.raises(VimuError, match="before the first sample"):
        dead_reckon(imu, -1, R0[0], p0[0], v0[0], np.zeros(3), np.zeros(3))


@pytest.mark.shared_data
def test_magpie_drive_heading_after_60_s(magpie_dir):
    seq = read_magpie(magpie_dir / "talbot_ugv_1")
    names = ["imu1", "imu2", "imu3", "imu4", "imu5"]
    results = {}
    with pytest.warns(UnobservableWarning, match="angular acceleration about axis"):  # nearly on a line
        virtual = VirtualImu.from_sequence(seq, names, "calibration")
    for src in (SingleImu.from_sequence(seq, "imu1", "calibration"), virtual):
        al = align_gt_imu(seq.ground_truth, src.samples)
        gt = seq.ground_truth.shifted(int(round(al.offset_gt_imu_s * 1e9)))
        t0 = int(src.samples.t_ns[0] + 2.0e9)  # the robot stands still for its first ~2.3 s
        results[src.frame] = d = drift_against_ground_truth(src.samples, gt, al.R_imu_gt.T, t0, 60.0)
        assert d.after_s == pytest.approx(60.0, abs=0.05)
        assert d.gt_path_m > 20.0
        # Calibrated gyros (scale ≈ 1.00 against Tango) hold the heading within a degree or two.
        assert abs(d.heading_error_deg) < 2.0, (src.name, d.as_dict())
        # Free-inertial MEMS position is not usable after a minute: an unobserved 0.01 m/s²
        # horizontal accel bias alone gives 18 m; check only that it is finite and reported.
        assert np.isfinite(d.position_error_m) and d.position_error_m > 1.0
    assert abs(results["virtual"].heading_error_deg) < abs(results["imu1"].heading_error_deg)
