"""vimu.eval and `vimu eval`: known-truth alignment/metric cases and agreement with evo's own CLI."""

from __future__ import annotations

import argparse
import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from evo.core.trajectory import PoseTrajectory3D
from evo.tools import file_interface
from evo_cli import evo
from scipy.spatial.transform import Rotation as Rot

from vimu.commands import eval as eval_command
from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory
from vimu.eval.align import Alignment, align, umeyama_posyaw
from vimu.eval.metrics import evaluate
from vimu.eval.report import PLOT_FILES, write_report
from vimu.eval.runs import load_runs, read_tum, run_label
from vimu.eval.trajectory import to_evo

# --- synthetic trajectories ---------------------------------------------------------------


def ground_robot(t: np.ndarray) -> tuple[np.ndarray, Rot]:
    """A closed-form ~1 m/s drive (60 s -> ~60 m): curving in the plane, heading along the
    velocity, small bumps in z and small roll/pitch. t: (n,) s since the start."""
    xyz = np.c_[8 * np.sin(0.12 * t) + 0.4 * t, 6 * (1 - np.cos(0.15 * t)), 0.05 * np.sin(0.5 * t)]
    yaw = np.unwrap(np.arctan2(0.9 * np.sin(0.15 * t), 0.96 * np.cos(0.12 * t) + 0.4))
    R = Rot.from_euler("ZYX", np.c_[yaw, 0.02 * np.sin(0.7 * t), 0.03 * np.sin(0.9 * t)])
    return xyz, R


def traj(t: np.ndarray, xyz: np.ndarray, R: Rot) -> PoseTrajectory3D:
    q = R.as_quat()  # x, y, z, w
    return PoseTrajectory3D(xyz, np.roll(q, 1, axis=1), t)


def write_tum(path: Path, t: np.ndarray, xyz: np.ndarray, R: Rot) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, np.c_[t, xyz, R.as_quat()], fmt="%.9f", delimiter=" ", header="t x y z qx qy qz qw")
    return path


T0 = 1_700_000_000.0  # a Unix-epoch origin, as real recordings have
T_GT = T0 + np.arange(0.0, 60.0, 0.01)  # 100 Hz ground truth
T_EST = T_GT[::5]  # 20 Hz estimate on ground-truth stamps: known-truth cases are exact
T_VIO = T_EST + 0.003  # 20 Hz estimate 3 ms off the ground-truth grid, as a real run


def offset(xyz: np.ndarray, R: Rot, rot: Rot, t: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, Rot]:
    """Left-apply the world change p -> scale * rot p + t to a trajectory."""
    return scale * rot.apply(xyz) + t, rot * R


def drifting_estimate(seed: int = 1) -> tuple[np.ndarray, Rot]:
    """The estimate a VIO might give: yaw drift, position random walk and noise, in its own frame."""
    xyz, R = ground_robot(T_VIO - T0)
    rng = np.random.default_rng(seed)
    drift = Rot.from_euler("z", (0.002 * (T_VIO - T0))[:, None])
    walk = np.cumsum(rng.normal(0, 0.003, xyz.shape), axis=0)
    xyz = drift.apply(xyz) + walk + rng.normal(0, 0.01, xyz.shape)
    R = drift * R * Rot.from_rotvec(rng.normal(0, 0.003, (len(T_VIO), 3)))
    return offset(xyz, R, Rot.from_euler("xyz", [0.1, -0.2, 1.0]), np.array([3.0, -2.0, 1.0]))


@pytest.fixture(scope="module")
def gt() -> PoseTrajectory3D:
    return traj(T_GT, *ground_robot(T_GT - T0))


def estimate_at_gt_stamps(transform=None) -> tuple[np.ndarray, Rot]:
    xyz, R = ground_robot(T_EST - T0)
    return (xyz, R) if transform is None else transform(xyz, R)


# --- alignment ----------------------------------------------------------------------------


def test_posyaw_umeyama_recovers_yaw_and_translation():
    rng = np.random.default_rng(0)
    x = rng.normal(0, 5, (3, 200))
    R_true = Rot.from_euler("z", 2.5).as_matrix()  # beyond ±π/2 to catch a wrong atan2 branch
    t_true = np.array([4.0, -1.0, 0.7])
    noise = rng.normal(0, 0.01, x.shape)
    R, t = umeyama_posyaw(x, R_true @ x + t_true[:, None] + noise)
    assert np.rad2deg(abs(np.arctan2(R[1, 0], R[0, 0]) - 2.5)) < 0.01
    np.testing.assert_allclose(t, t_true, atol=5e-3)
    np.testing.assert_allclose(R[2], [0, 0, 1], atol=0)  # rotation only about z
    # With a roll in the data, the fit stays about z and keeps the yaw.
    R_roll = Rot.from_euler("xz", [0.1, 2.5]).as_matrix()
    R2, _ = umeyama_posyaw(x, R_roll @ x)
    np.testing.assert_allclose(R2[2], [0, 0, 1], atol=0)


def test_posyaw_is_the_least_squares_yaw():
    # Data no 4-DoF transform explains exactly (tilt, anisotropic noise): the closed form must
    # still beat every yaw on a fine grid (each with its own optimal translation).
    rng = np.random.default_rng(4)
    x = rng.normal(0, [6.0, 3.0, 0.5], (200, 3)).T
    y = Rot.from_euler("xz", [0.08, -1.1]).as_matrix() @ x + rng.normal(0, [0.3, 0.05, 0.2], (200, 3)).T

    def cost(R):
        r = y - R @ x
        return np.sum((r - r.mean(axis=1, keepdims=True)) ** 2)

    R, t = umeyama_posyaw(x, y)
    grid = Rot.from_euler("z", np.linspace(-np.pi, np.pi, 20001)[:, None]).as_matrix()
    assert cost(R) <= min(cost(Rg) for Rg in grid) + 1e-9
    np.testing.assert_allclose(t, (y - R @ x).mean(axis=1), atol=1e-12)


def test_posyaw_rejects_standing_estimate():
    x = np.zeros((3, 20))
    with pytest.raises(Exception, match="no horizontal motion"):
        umeyama_posyaw(x, np.random.default_rng(0).normal(size=(3, 20)))


def test_rigid_offset_vanishes_after_se3_alignment(gt):
    rot = Rot.from_euler("xyz", [0.2, -0.1, 1.3])
    est = traj(T_EST, *estimate_at_gt_stamps(lambda p, R: offset(p, R, rot, np.array([5.0, 1.0, -2.0]))))
    ev = evaluate(gt, est, label="rigid", alignment="se3")
    m = ev.metrics
    assert m.n_matched == len(T_EST)
    assert m.ape_trans_m.rmse < 1e-6 and m.ape_rot_rad.rmse < 1e-6
    assert all(r.trans_m.rmse < 1e-6 and r.rot_rad.rmse < 1e-6 for r in m.rpe)
    # The fitted transform is the inverse of the applied one.
    np.testing.assert_allclose(ev.alignment.R, rot.inv().as_matrix(), atol=1e-7)
    # Without alignment the offset shows in full.
    assert evaluate(gt, est, label="raw", alignment="none").metrics.ape_trans_m.rmse > 1.0


def test_scale_error_removed_by_sim3_not_se3(gt):
    scale = 1.05
    est = traj(
        T_EST,
        *estimate_at_gt_stamps(
            lambda p, R: offset(p, R, Rot.from_euler("z", 0.4), np.array([1.0, 2.0, 0.0]), scale)
        ),
    )
    se3 = evaluate(gt, est, label="se3", alignment="se3").metrics
    sim3 = evaluate(gt, est, label="sim3", alignment="sim3").metrics
    assert sim3.ape_trans_m.rmse < 1e-6
    assert sim3.align_scale == pytest.approx(1 / scale, rel=1e-9)
    assert se3.ape_trans_m.rmse > 0.3  # 5 % of a path tens of metres across
    assert se3.align_scale == 1.0
    # RPE keeps the scale error under SE(3): |s − 1| of each ~Δ-long chord.
    by_delta = {r.delta_m: r for r in se3.rpe}
    assert by_delta[1.0].trans_m.median == pytest.approx(0.05 * 1.0, rel=0.05)
    assert all(r.rot_rad.rmse < 1e-6 for r in sim3.rpe)


def test_posyaw_removes_yaw_and_translation_but_not_roll(gt):
    shift = np.array([7.0, -3.0, 0.5])
    yawed = traj(T_EST, *estimate_at_gt_stamps(lambda p, R: offset(p, R, Rot.from_euler("z", -2.0), shift)))
    m = evaluate(gt, yawed, label="yaw", alignment="posyaw").metrics
    assert m.ape_trans_m.rmse < 1e-6 and m.ape_rot_rad.rmse < 1e-6
    assert m.align_yaw_rad == pytest.approx(2.0, abs=1e-9)

    roll = np.deg2rad(3.0)
    rolled = traj(
        T_EST,
        *estimate_at_gt_stamps(lambda p, R: offset(p, R, Rot.from_euler("xz", [roll, -2.0]), np.zeros(3))),
    )
    posyaw = evaluate(gt, rolled, label="roll", alignment="posyaw").metrics
    se3 = evaluate(gt, rolled, label="roll", alignment="se3").metrics
    # A world roll is a constant 3° rotation error per pose that no yaw can undo.
    assert np.rad2deg(posyaw.ape_rot_rad.rmse) == pytest.approx(3.0, abs=0.05)
    assert posyaw.ape_trans_m.rmse > 0.2
    assert se3.ape_trans_m.rmse < 1e-6 and se3.ape_rot_rad.rmse < 1e-6


def test_white_position_noise_gives_ate_sigma_sqrt3(gt):
    sigma = 0.02
    xyz, R = ground_robot(T_EST - T0)
    xyz = xyz + np.random.default_rng(3).normal(0, sigma, xyz.shape)
    ev = evaluate(gt, traj(T_EST, xyz, R), label="noise", alignment="se3")
    m = ev.metrics
    # RMS of a 3-D N(0, σ²I) error is σ√3; the 6-DoF fit removes only ~6/1200 of the energy.
    assert m.ape_trans_m.rmse == pytest.approx(sigma * np.sqrt(3), rel=0.04)
    path = np.sum(np.linalg.norm(np.diff(ground_robot(T_EST - T0)[0], axis=0), axis=1))
    assert m.gt_path_length_m == pytest.approx(path, rel=1e-12)
    assert m.ate_rmse_pct_of_path == pytest.approx(100 * m.ape_trans_m.rmse / path, rel=1e-12)
    # Orientations were exact: the only rotation error is the fit's own small tilt, equal at every pose.
    fit_angle = Rot.from_matrix(ev.alignment.R).magnitude()
    assert fit_angle < 1e-3
    assert m.ape_rot_rad.rmse == pytest.approx(fit_angle, rel=1e-6)
    assert m.ape_rot_rad.std < 1e-9


def test_clock_offset_is_applied_as_evo_does(gt):
    xyz, R = drifting_estimate()
    on_clock = evaluate(gt, traj(T_VIO, xyz, R), label="a").metrics
    # The same estimate stamped on a clock 1000 s behind: t_gt = t_est + 1000.
    late = traj(T_VIO - 1000.0, xyz, R)
    with pytest.raises(VimuError, match=r"no stamps match.*e\.g\. 999\.997 to start both together"):
        evaluate(gt, late, label="b")
    shifted = evaluate(gt, late, label="b", t_offset_est_gt_s=1000.0).metrics
    assert shifted.n_matched == on_clock.n_matched == len(T_VIO)
    assert shifted.ape_trans_m == on_clock.ape_trans_m
    assert shifted.rpe == on_clock.rpe


def test_rpe_over_distance_on_straight_path_with_scale_error():
    # Straight 1 m/s line: every pair Δ apart on the ground truth is a chord of length Δ.
    t = T0 + np.arange(0.0, 30.0, 0.05)
    xyz = np.c_[t - T0, np.zeros_like(t), np.zeros_like(t)]
    R = Rot.identity(len(t))
    gt = traj(t, xyz, R)
    est = traj(t, 1.02 * xyz, R)
    m = evaluate(gt, est, label="scaled", alignment="none", deltas_m=(1.0, 5.0, 10.0)).metrics
    remaining = xyz[-1, 0] - xyz[:-1, 0]  # ground-truth distance still ahead of each start pose
    for r in m.rpe:
        # Each start pose pairs with the pose closest to Δ ahead; near the end a shorter partner
        # is accepted down to 0.9 Δ (evo's 10 % tolerance).
        assert r.n_pairs == np.count_nonzero(remaining >= 0.9 * r.delta_m - 1e-9)
        # The error of a pair d apart is 0.02 d, d within half a step (0.025 m) of Δ or in [0.9 Δ, Δ].
        assert r.trans_m.median == pytest.approx(0.02 * r.delta_m, abs=0.02 * 0.026)
        assert r.trans_m.max <= 0.02 * (r.delta_m + 0.026)
        assert r.trans_m.min >= 0.02 * (0.9 * r.delta_m - 1e-6)
    # KITTI-style: segments of 10..50 % of the 29.95 m path; every pair's error is 2 % of its own
    # length, which is Δ or (near the end) down to 0.9 Δ: 2 % of Δ at most, 1.8 % at least.
    assert [s.length_m for s in m.segments] == [3.0, 6.0, 9.0, 12.0, 15.0]
    for s in m.segments:
        assert 1.8 - 1e-9 <= s.trans_pct <= 2.0 * (1 + 0.026 / s.length_m) and s.rot_deg_per_100m < 1e-9
        assert r.rot_rad.max < 1e-12


def test_alignment_of_straight_line_is_a_clear_error():
    t = T0 + np.arange(0.0, 10.0, 0.1)
    xyz = np.c_[t - T0, np.zeros_like(t), np.zeros_like(t)]
    line = traj(t, xyz, Rot.identity(len(t)))
    with pytest.raises(VimuError, match="se3 alignment failed"):
        align(line, line, Alignment.SE3, source="est.tum")


@pytest.mark.slow
def test_short_path_skips_long_rpe_with_a_note(gt, tmp_path):
    t = T_EST[:120]  # 6 s, about 6 m
    est = traj(t, *ground_robot(t - T0))
    with pytest.warns(UserWarning, match="RPE at 10 m skipped"):
        ev = evaluate(gt, est, label="short", alignment="se3")
    m = ev.metrics
    by_delta = {r.delta_m: r for r in m.rpe}
    assert m.gt_path_length_m < 10.0
    assert by_delta[10.0].trans_m is None and "no pose pair" in by_delta[10.0].note
    assert by_delta[1.0].n_pairs > 0
    # The report says so instead of failing or inventing a number.
    files = write_report(
        tmp_path, gt_source="gt.tum", gt_xyz=gt.positions_xyz, evaluations=[ev], deltas_m=(1, 5, 10)
    )
    row = next(line for line in files.report_md.read_text().splitlines() if line.startswith("| short |"))
    # RPE 10 m is withheld with its reason; so are the percentages of a path this short (< 10 m).
    assert row.endswith("| —² | —² | —¹ | —¹ |") and row.split(" | ")[3] == "—¹"
    md = files.report_md.read_text()
    assert (
        "¹ the matched ground-truth path is 8.04 m, shorter than 10 m" in md
        and "² no pose pair 10 m apart" in md
    )
    assert "RPE 10 m: no pose pair" in md
    assert json.loads(files.metrics_json.read_text())["configurations"][0]["rpe"][2]["trans_m"] is None


# --- agreement with evo's command-line tools --------------------------------------------


def _run_vimu_eval(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="vimu")
    eval_command.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["eval", *argv])
    return args.run(args)


@pytest.fixture(scope="module")
def drift_pair(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("pair")
    gt_path = write_tum(root / "gt.tum", T_GT, *ground_robot(T_GT - T0))
    run = root / "vio_run"
    write_tum(run / "trajectory.tum", T_VIO, *drifting_estimate())
    return gt_path, run


@pytest.mark.slow
def test_vimu_eval_matches_evo_ape_and_rpe(drift_pair, tmp_path):
    gt_path, run = drift_pair
    est_path = run / "trajectory.tum"
    rpe_pairs = ["--delta_unit", "m", "--all_pairs", "--pairs_from_reference"]
    # (alignment, evo tool, metric key, extra evo flags)
    cases = [
        ("se3", "evo_ape", ("ape_trans_m",), ["-a"]),
        ("se3", "evo_ape", ("ape_rot_rad",), ["-a", "-r", "angle_rad"]),
        ("sim3", "evo_ape", ("ape_trans_m",), ["-a", "-s"]),
        ("se3", "evo_rpe", ("rpe", 1.0, "trans_m"), ["-a", "--delta", "1", *rpe_pairs]),
        ("se3", "evo_rpe", ("rpe", 5.0, "rot_rad"), ["-a", "-r", "angle_rad", "--delta", "5", *rpe_pairs]),
        ("sim3", "evo_rpe", ("rpe", 10.0, "trans_m"), ["-a", "-s", "--delta", "10", *rpe_pairs]),
    ]
    reports = {}
    for method in ("se3", "sim3"):
        out = tmp_path / method
        assert _run_vimu_eval(["--gt", str(gt_path), str(run), "--out", str(out), "--align", method]) == 0
        reports[method] = json.loads((out / "metrics.json").read_text())["configurations"][0]
    for k, (method, tool, key, flags) in enumerate(cases):
        done = evo(tool, [str(gt_path), str(est_path), *flags], tmp_path / f"evo{k}.zip")
        assert done.returncode == 0, f"{tool} {flags} failed:\n{done.log}"
        evo_stats = file_interface.load_res_file(tmp_path / f"evo{k}.zip").stats
        ours = reports[method]
        if key[0] == "rpe":
            ours = {r["delta_m"]: r for r in ours["rpe"]}[key[1]][key[2]]
        else:
            ours = ours[key[0]]
        for stat in ("rmse", "mean", "median", "std", "min", "max"):
            assert ours[stat] == pytest.approx(evo_stats[stat], rel=1e-9, abs=1e-12), (tool, flags, stat)
    # The pair is non-trivial: drift shows, and Sim(3) can only lower the ATE.
    assert 0.2 < reports["se3"]["ape_trans_m"]["rmse"] < 2.0
    assert reports["sim3"]["ape_trans_m"]["rmse"] <= reports["se3"]["ape_trans_m"]["rmse"]
    assert reports["se3"]["n_matched"] == len(T_VIO)


# --- report and CLI -----------------------------------------------------------------------


@pytest.mark.slow
def test_report_compares_configurations_with_embedded_plots(drift_pair, tmp_path):
    gt_path, run = drift_pair
    single = tmp_path / "run_a"
    write_tum(single / "trajectory.tum", T_VIO, *drifting_estimate(seed=7))
    (single / "config.resolved.yaml").write_text("imu_source:\n  single: imu3\n")
    virtual = tmp_path / "run_b"
    write_tum(virtual / "trajectory.tum", T_VIO, *drifting_estimate(seed=8))
    (virtual / "config.resolved.yaml").write_text("imu_source:\n  virtual: [imu1, imu2, imu3]\n")
    out = tmp_path / "report"
    code = _run_vimu_eval(
        ["--gt", str(gt_path), str(run), str(single), str(virtual), "--out", str(out), "--align", "posyaw"]
    )
    assert code == 0
    summary = json.loads((out / "metrics.json").read_text())
    labels = [c["label"] for c in summary["configurations"]]
    assert labels == ["vio_run", "imu3", "virtual(imu1+imu2+imu3)"]
    assert summary["alignment"] == "posyaw" and summary["rpe_deltas_m"] == [1.0, 5.0, 10.0]
    md = (out / "report.md").read_text()
    for label in labels:
        assert re.search(rf"^\| {re.escape(label)} \|", md, re.M)
    # The best ATE is marked, and it is the lowest of the three.
    best = min(summary["configurations"], key=lambda c: c["ape_trans_m"]["rmse"])
    assert f"**{best['ape_trans_m']['rmse']:.4f}**" in md
    html = (out / "report.html").read_text()
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert len(images) == len(PLOT_FILES) == 8
    for name in PLOT_FILES.values():
        png = (out / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
        assert base64.b64encode(png).decode() in images
    assert 'src="http' not in html and "<link" not in html  # self-contained


def test_run_label_prefers_name_then_imu_source_then_folder(tmp_path):
    named = tmp_path / "a"
    named.mkdir()
    (named / "config.resolved.yaml").write_text("name: all five\nimu_source: {single: imu1}\n")
    plain = tmp_path / "plain_run"
    plain.mkdir()
    assert run_label(named) == "all five"
    assert run_label(plain) == "plain_run"


def test_colliding_labels_keep_both_runs(tmp_path):
    dirs = []
    for name in ("seed1", "seed2"):
        d = tmp_path / name
        write_tum(d / "trajectory.tum", T_EST, *ground_robot(T_EST - T0))
        (d / "config.resolved.yaml").write_text("imu_source: {single: imu3}\n")
        dirs.append(d)
    assert [r.label for r in load_runs(dirs)] == ["imu3 [seed1]", "imu3 [seed2]"]
    # A TUM file may stand for its run; a file with another name is labelled by its stem.
    other = write_tum(tmp_path / "orbslam.tum", T_EST, *ground_robot(T_EST - T0))
    runs = load_runs([dirs[0] / "trajectory.tum", other])
    assert [r.label for r in runs] == ["imu3", "orbslam"]
    assert runs[1].trajectory.num_poses == len(T_EST)


# --- bad input ----------------------------------------------------------------------------


def test_missing_trajectory_names_the_file(drift_pair, tmp_path):
    gt_path, _ = drift_pair
    empty = tmp_path / "no_traj"
    empty.mkdir()
    with pytest.raises(VimuError, match=r"no_traj/trajectory\.tum.*no trajectory\.tum"):
        _run_vimu_eval(["--gt", str(gt_path), str(empty), "--out", str(tmp_path / "r")])


def test_no_overlapping_stamps(gt, tmp_path):
    path = write_tum(tmp_path / "late.tum", T_EST + 1000.0, *ground_robot(T_EST - T0))
    with pytest.raises(
        VimuError, match=r"late\.tum.*no stamps match.*0 of 1200 .* the clocks differ; pass --t-offset"
    ):
        evaluate(gt, read_tum(path), label="late", est_source=str(path))


def test_too_few_matched_poses(gt, tmp_path):
    # Only 4 stamps fall within max_diff of the 100 Hz ground truth.
    t = T0 + np.r_[1.0, 2.0, 3.0, 4.0, np.arange(10.0, 20.0, 0.5) + 0.005]
    path = write_tum(tmp_path / "sparse.tum", t, *ground_robot(t - T0))
    with pytest.raises(VimuError, match=r"sparse\.tum.*only 4 of 24 poses match"):
        evaluate(gt, read_tum(path), label="sparse", max_diff_s=0.004, est_source=str(path))


@pytest.mark.parametrize(
    ("row", "field", "message"),
    [
        ("1700000000.5 nan 0 0 0 0 0 1", "x", "nan"),
        ("1700000000.5 0 0 0 0 0 0 0", "q", "norm 0"),
        ("1700000000.1 5 0 0 0 0 0 1", "t", "repeated"),
        ("1699999999.0 0 0 0 0 0 0 1", "t", "goes backwards"),
        ("1700000000.5 0 0 0 0 0 1", "columns", "7 columns"),
    ],
)
def test_bad_rows_are_clear_errors(tmp_path, row, field, message):
    good = ["1700000000.0 0 0 0 0 0 0 1", "1700000000.1 1 0 0 0 0 0 1"]
    path = tmp_path / "gt.tum"
    path.write_text("\n".join([*good, row, "1700000001.0 2 0 0 0 0 0 1"]) + "\n")
    with pytest.raises(VimuError, match=message) as err:
        read_tum(path)
    assert err.value.field == field and str(path) in str(err.value) and "line 3" in str(err.value)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(VimuError, match=r"absent\.tum: file not found"):
        read_tum(tmp_path / "absent.tum")


def test_to_evo_keeps_stamps_and_quaternion_order():
    t_ns = np.array([1_713_722_594_131_355_300, 1_713_722_594_136_390_400], dtype=np.int64)
    q_xyzw = Rot.from_euler("z", [[0.0], [90.0]], degrees=True).as_quat()
    ours = to_evo(PoseTrajectory(t_ns, np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]), q_xyzw))
    np.testing.assert_allclose(ours.timestamps - 1_713_722_594, [0.1313553, 0.1363904], atol=5e-7)
    np.testing.assert_allclose(ours.poses_se3[1][:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(ours.poses_se3[1][:3, 3], [4.0, 5.0, 6.0])


@pytest.mark.slow
def test_duplicate_ground_truth_rows_are_dropped_and_reported(drift_pair, tmp_path, capsys):
    gt_path, run = drift_pair
    lines = gt_path.read_text().splitlines()
    dup = tmp_path / "gt_dup.tum"
    twice = {50, 100, 150}  # as Tango's logger does: a row written again right after itself
    dup.write_text(
        "\n".join(row for k, line in enumerate(lines) for row in [line] * (1 + (k in twice))) + "\n"
    )
    assert _run_vimu_eval(["--gt", str(dup), str(run), "--out", str(tmp_path / "r"), "--delta", "5"]) == 0
    assert "duplicate rows dropped: 3" in capsys.readouterr().err
    summary = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert summary["ground_truth_repairs"] == {"duplicate_rows_dropped": 3}
    assert summary["configurations"][0]["n_gt"] == len(T_GT)
    assert "duplicate rows dropped: 3" in (tmp_path / "r" / "report.md").read_text()


def test_cli_turns_bad_input_into_one_line_and_exit_2(drift_pair, tmp_path, capsys):
    from vimu.main import main

    gt_path, _ = drift_pair
    run = tmp_path / "nan_run"
    xyz, R = drifting_estimate()
    xyz[4, 1] = np.nan
    write_tum(run / "trajectory.tum", T_VIO, xyz, R)
    code = main(["eval", "--gt", str(gt_path), str(run), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and err.startswith("vimu eval: error:") and "nan_run/trajectory.tum" in err


def test_rpe_pairs_are_evos_pairs_on_paths_with_standing_stretches():
    from evo.core import filters

    from vimu.eval.metrics import pairs_by_path

    rng = np.random.default_rng(0)
    for _ in range(10):
        n = int(rng.integers(5, 400))
        # Steps of random length, a third of them zero (standing): ties and runs of equal distance.
        steps = rng.exponential(0.05, (n, 3)) * (rng.random((n, 1)) > 0.3)
        xyz = np.cumsum(steps, axis=0)
        poses = [np.block([[np.eye(3), p[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]) for p in xyz]
        for delta in (0.05, 0.5, 2.0):
            i, j = pairs_by_path(xyz, delta, 0.1 * delta)
            assert list(zip(i.tolist(), j.tolist(), strict=True)) == filters.filter_pairs_by_path(
                poses, delta, 0.1 * delta, all_pairs=True
            )
