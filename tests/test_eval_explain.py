"""`vimu eval` numbers that explain themselves: each case is the input that used to print a
misleading number or wrong advice, and the output it gives now."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation as Rot
from test_eval import T0, T_EST, T_GT, ground_robot, traj, write_tum

from vimu.core.errors import VimuError
from vimu.eval.compare import terminal_table
from vimu.eval.frames import read_extrinsic
from vimu.eval.metrics import evaluate
from vimu.eval.runs import read_tum
from vimu.main import main
from vimu.runs import TRAJECTORY_FRAME

# Tango phone on the robot: ~170° from the rig body, as MagPIE's (issue: ATE rotation 166.9°).
R_BODY_DEVICE = Rot.from_euler("zyx", [88.0, -3.0, 171.0], degrees=True)


def run_folder(path: Path, t: np.ndarray, xyz: np.ndarray, R: Rot, name: str, mode: str = "vio") -> Path:
    """A run folder as `vimu run` writes it: body poses, run.json, timing.json, configuration."""
    write_tum(path / "trajectory.tum", t, xyz, R)
    record = {
        "mode": mode,
        "label": name,
        "trajectory_frame": TRAJECTORY_FRAME,
        "imu_source": {
            "name": "imu3",
            "description": "imu3 alone",
            "noise": {"gyro_white": 1.7e-4, "gyro_walk": 2e-5, "accel_white": 2e-3, "accel_walk": 3e-4},
            "noise_origin": "calibration (Kalibr densities)",
        },
    }
    (path / "run.json").write_text(json.dumps(record))
    (path / "timing.json").write_text(json.dumps({"realtime_factor_total": 2.5}))
    (path / "config.resolved.yaml").write_text(yaml.safe_dump({"name": name}))
    return path


@pytest.fixture(scope="module")
def magpie_like(tmp_path_factory) -> tuple[Path, Path]:
    """A MagPIE-shaped drive whose gt.txt is the device (phone) and a run of the exact body poses."""
    root = tmp_path_factory.mktemp("magpie")
    drive = root / "talbot_ugv_1"
    drive.mkdir()
    (drive / "imu1.csv").write_text("t,gx,gy,gz,ax,ay,az\n")  # only its name marks the layout
    xyz, R_body = ground_robot(T_GT - T0)
    gt = write_tum(drive / "gt.txt", T_GT, xyz, R_body * R_BODY_DEVICE)
    xyz, R = ground_robot(T_EST - T0)
    run = run_folder(root / "run", T_EST, xyz, R, "imu3-dr", mode="dead_reckoning")
    return gt, run


def _evaluate(gt: Path, run: Path, **frames_kw):
    """What `vimu eval` computes for one run folder, without writing the report."""
    from vimu.eval.frames import resolve_frames
    from vimu.runs import read_run

    folder = read_run(run)
    frames = resolve_frames(gt, folder.run, **frames_kw)
    return evaluate(read_tum(gt), read_tum(folder.trajectory_path), label=folder.label, frames=frames)


def test_device_ground_truth_withholds_rotation_and_says_why(magpie_like):
    gt, run = magpie_like
    ev = _evaluate(gt, run)
    m = ev.metrics
    # Old: "ATE rot RMSE 170.x" beside the translation, as if it were the estimate's error.
    assert np.rad2deg(m.ape_rot_rad.rmse) > 150
    assert m.frames["ground_truth"] == "device" and m.frames["estimate"] == "body"
    assert m.rotation_comparable is False and all(r.trans_m is None for r in m.rpe)
    # New: the translation (exact body poses: 0), a dash for the rotation and every RPE, and why.
    table = terminal_table([m], [1.0, 5.0, 10.0])
    cells = next(line for line in table.splitlines() if line.startswith("imu3-dr")).split()
    assert float(cells[2]) < 1e-6 and cells[4:] == ["—¹"] * (len(cells) - 4)
    assert "¹ the ground truth is the device frame" in table and "--gt-extrinsic" in table
    assert "Tango" in m.frames["note"]


def test_known_extrinsic_is_applied(magpie_like, tmp_path):
    gt, run = magpie_like
    ext = tmp_path / "ext.yaml"
    ext.write_text(yaml.safe_dump({"R_body_gt": R_BODY_DEVICE.as_matrix().tolist()}))
    m = _evaluate(gt, run, extrinsic=read_extrinsic(ext)).metrics
    assert m.rotation_comparable and "R_body_gt from" in m.frames["extrinsic"]
    # Exact body poses moved into the device frame: nothing is left of the 170°.
    assert m.ape_rot_rad.rmse < 1e-6 and m.ape_trans_m.rmse < 1e-6
    assert all(r.trans_m.rmse < 1e-6 and r.rot_rad.rmse < 1e-6 for r in m.rpe)
    assert "moved into the ground truth's device frame" in m.frames["note"]
    ext.write_text(yaml.safe_dump({"R_body_gt": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}))
    with pytest.raises(VimuError, match="field 'R_body_gt': expected a 3×3 rotation matrix"):
        read_extrinsic(ext)


def test_still_ground_truth_gives_no_percent_of_path(tmp_path):
    # EuRoC V1_01's still start: 2 mm of jitter, 0.011 m of path (old: "22.225 % of path").
    rng = np.random.default_rng(3)
    t = T0 + np.arange(0.0, 5.0, 0.05)
    xyz = np.cumsum(rng.normal(0, 1e-4, (t.size, 3)), axis=0)
    gt = traj(t, xyz, Rot.identity(t.size))
    est = traj(t, xyz + rng.normal(0, 2e-3, xyz.shape), Rot.identity(t.size))
    with pytest.warns(UserWarning, match="RPE at 1 m skipped"):
        m = evaluate(gt, est, label="still", deltas_m=[1.0]).metrics
    assert m.gt_path_length_m < 0.05 and m.ate_rmse_pct_of_path > 10  # the old, misleading figure
    assert "shorter than 10 m" in m.pct_note and m.segments == []
    table = terminal_table([m], [1.0])
    row = next(line for line in table.splitlines() if line.startswith("still"))
    assert row.split()[3] == "—¹" and "¹ the matched ground-truth path is" in table


def test_all_poses_matched_is_not_told_to_raise_max_diff(tmp_path):
    # EuRoC micro: 8 keyframes, all on ground-truth stamps (old: "only 8 of 8 ... raise --max-diff").
    gt = traj(T_GT, *ground_robot(T_GT - T0))
    t = T_EST[:8]
    est = write_tum(tmp_path / "kf.tum", t, *ground_robot(t - T0))
    with pytest.raises(VimuError) as err:
        evaluate(gt, read_tum(est), label="kf", est_source=str(est))
    msg = str(err.value)
    assert "only 8 of 8 poses match" in msg and "all 8 estimated poses matched" in msg
    assert "--max-diff would not help" in msg and "evaluate a longer run" in msg


def test_stamps_between_ground_truth_poses_get_the_max_diff_that_works(tmp_path):
    gt = traj(T_GT, *ground_robot(T_GT - T0))
    t = T_EST[:40] + 0.004  # 4 ms off a 100 Hz ground truth
    est = read_tum(write_tum(tmp_path / "off.tum", t, *ground_robot(t - T0)))
    with pytest.raises(VimuError, match=r"--max-diff (\S+) would match at least 10") as err:
        evaluate(gt, est, label="off", max_diff_s=0.002)
    suggested = float(err.value.args[0].split("--max-diff ")[1].split()[0])
    assert 0.004 <= suggested < 0.0045
    assert evaluate(gt, est, label="off", max_diff_s=suggested, deltas_m=[1.0]).metrics.n_matched == 40


def test_clock_offset_gets_t_offset_advice(tmp_path):
    gt = traj(T_GT, *ground_robot(T_GT - T0))
    t = np.arange(0.0, 20.0, 0.05)  # stamps from 0, ground truth in Unix time
    est = read_tum(write_tum(tmp_path / "rel.tum", t, *ground_robot(t)))
    with pytest.raises(
        VimuError, match=r"0 of 400 .*the clocks differ; pass --t-offset .*e\.g\. 1700000000\.000"
    ):
        evaluate(gt, est, label="rel")
    # A partial overlap is named as a clock problem with the offset that starts both together.
    t2 = T0 - 19.8 + np.arange(0.0, 20.0, 0.05)
    est2 = read_tum(write_tum(tmp_path / "early.tum", t2, *ground_robot(t2 - t2[0])))
    with pytest.raises(VimuError, match=r"the clocks differ; pass --t-offset .*e\.g\. 19\.800"):
        evaluate(gt, est2, label="early")


def test_align_origin_maps_the_first_pose(tmp_path):
    gt = traj(T_GT, *ground_robot(T_GT - T0))
    xyz, R = ground_robot(T_EST - T0)
    # The estimate in its own world (yaw 1 rad, shifted) with a heading drift growing from 0.
    drift = Rot.from_euler("z", 0.004 * (T_EST - T0)[:, None])
    world = Rot.from_euler("z", 1.0)
    xyz_est = world.apply(drift.apply(xyz - xyz[0])) + [5.0, -3.0, 0.0]
    est = traj(T_EST, xyz_est, world * drift * R)
    m = evaluate(gt, est, label="o", alignment="origin", deltas_m=[1.0])
    # Origin alignment undoes the start exactly: the drift is all that is left, zero at the start.
    truth = drift.apply(xyz - xyz[0]) + xyz[0]
    ape = np.linalg.norm(truth - xyz, axis=1)
    assert m.ape_trans_m[0] < 1e-9
    assert m.ape_trans_m == pytest.approx(ape, abs=1e-6)
    assert m.metrics.alignment == "origin" and m.metrics.align_yaw_rad == pytest.approx(-1.0, abs=1e-9)


@pytest.mark.slow
def test_eval_cli_defaults_fit_a_terminal_and_refuse_a_run_folder_as_gt(magpie_like, tmp_path, capsys):
    gt, run = magpie_like
    xyz, R = ground_robot(T_EST - T0)
    long_run = run_folder(
        tmp_path / "long", T_EST, xyz + 0.01, R, "virtual(imu1+imu2+imu3+imu4+imu5, weighted)"
    )
    out = tmp_path / "r"
    assert main(["eval", "--gt", str(gt), str(long_run), "--out", str(out), "--no-progress"]) == 0
    captured = capsys.readouterr()
    table = [line for line in captured.out.splitlines() if not line.startswith(("report:", "metrics:"))]
    assert max(len(line) for line in table) <= 100, captured.out
    assert "more columns" in captured.out and "--wide" in captured.out and "evaluating" not in captured.err
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["alignment"] == "posyaw"  # the default
    # The report says why the rotation cells are dashes, as the terminal does.
    html = (out / "report.html").read_text()
    assert "rotation between them is not known" in html and "<td>—¹</td>" in html
    # Every column with --wide (the report's full header).
    wide = terminal_table([_evaluate(gt, run).metrics], [1.0, 5.0, 10.0], wide=True)
    assert "RPE 10 m rot RMSE [deg]" in wide and "KITTI r [deg/100 m]" in wide
    assert "RPE 10 m rot RMSE [deg]" in (out / "table.csv").read_text().splitlines()[0]
    # `vimu eval --gt RUN_DIR GT`: the folder exists, and the message says what it is.
    assert main(["eval", "--gt", str(run), str(gt), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "file not found" not in err and err.count("\n") == 0
    assert "is a run folder, not a ground truth" in err and "vimu eval --gt GT.tum RUN_DIR" in err
    assert main(["eval", "--gt", str(gt.parent), str(run), "--out", str(tmp_path / "x")]) == 2
    assert f"this folder holds {gt}" in capsys.readouterr().err


def test_real_datasets_say_their_ground_truth_frame(magpie_dir, euroc_dir):
    from vimu.eval.frames import ground_truth_frame

    assert ground_truth_frame(magpie_dir / "talbot_ugv_1" / "gt.txt")[0] == "device"
    assert ground_truth_frame(magpie_dir / "talbot_ugv_2" / "tango_start.csv")[0] == "device"
    gt = euroc_dir / "mav0" / "state_groundtruth_estimate0" / "groundtruth_tum.txt"
    assert ground_truth_frame(gt) == (
        "body",
        "the ASL dataset's state_groundtruth_estimate0 (mav0/body.yaml body_frame)",
    )


def test_align_gt_output_gives_the_body_to_tango_rotation(magpie_dir, tmp_path, capsys):
    """`--gt-extrinsic` from `vimu align-gt --calib` of imu3 on the real drive agrees with the
    data README's rotation device → imu1 (quaternion ≈ (0.003, 0.719, −0.695, 0.003)), taken to
    the body through each IMU's own Kalibr C_i_b."""
    from vimu.datasets.kalibr import read_imu_chain

    drive, chain = magpie_dir / "talbot_ugv_1", magpie_dir / "kalibr_imu_chain.yaml"
    out = tmp_path / "align.yaml"
    argv = [
        "align-gt",
        "--imu",
        str(drive / "imu3.csv"),
        "--gt",
        str(drive / "gt.txt"),
        "--calib",
        str(chain),
    ]
    assert main([*argv, "--out", str(out)]) == 0
    capsys.readouterr()
    R_body_gt, p_body_gt, what = read_extrinsic(out)
    expected = (
        read_imu_chain(chain)["imu1"].R_imu_body.T @ Rot.from_quat([0.003, 0.719, -0.695, 0.003]).as_matrix()
    )
    assert np.degrees(Rot.from_matrix(R_body_gt.T @ expected).magnitude()) < 2.0
    assert np.degrees(Rot.from_matrix(R_body_gt).magnitude()) > 150  # the mounting the ATE rotation measured
    assert np.all(p_body_gt == 0) and "imu3" in what
