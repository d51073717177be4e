"""`vimu eval` on real ground truth (MagPIE Tango, EuRoC V1_01) agrees with evo_ape/evo_rpe."""

from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path

import numpy as np
import pytest
from evo.tools import file_interface
from evo_cli import evo
from scipy.spatial.transform import Rotation as Rot

from vimu.commands import eval as eval_command
from vimu.eval.runs import read_tum

pytestmark = pytest.mark.shared_data


def _tango_repairs(gt_path: Path):
    """The Tango ground truth repeats rows; reading it must say so."""
    if "magpie" in str(gt_path):
        return pytest.warns(UserWarning, match="duplicate rows dropped")
    return contextlib.nullcontext()


def _perturbed_copy(gt_path: Path, out: Path, *, every: int, seed: int) -> Path:
    """A VIO-like estimate from real ground truth: every ``every``-th pose, stamps 2 ms late,
    heading drift of 0.1°/s, a position random walk, noise and a rigid frame change."""
    with _tango_repairs(gt_path):
        gt = read_tum(gt_path)
    t = gt.timestamps[::every] + 0.002
    xyz = gt.positions_xyz[::every]
    R = Rot.from_quat(np.roll(gt.orientations_quat_wxyz[::every], -1, axis=1))
    rng = np.random.default_rng(seed)
    drift = Rot.from_euler("z", np.deg2rad(0.1) * (t - t[0])[:, None])
    xyz = drift.apply(xyz - xyz[0]) + np.cumsum(rng.normal(0, 0.002, xyz.shape), axis=0)
    xyz += rng.normal(0, 0.005, xyz.shape)
    frame = Rot.from_euler("xyz", [0.05, 0.1, -2.0])
    xyz, R = frame.apply(xyz) + [1.0, 2.0, 3.0], frame * drift * R
    out.mkdir(parents=True, exist_ok=True)
    np.savetxt(out / "trajectory.tum", np.c_[t, xyz, R.as_quat()], fmt="%.9f", delimiter=" ")
    return out


def _vimu_eval(argv: list[str]) -> dict:
    parser = argparse.ArgumentParser(prog="vimu")
    eval_command.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["eval", *argv])
    assert args.run(args) == 0
    return json.loads((Path(args.out) / "metrics.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize(
    ("dataset", "gt_rel", "every", "align", "evo_flags", "delta"),
    [
        ("magpie", "talbot_ugv_1/gt.txt", 10, "se3", ["-a"], 5.0),
        ("euroc", "mav0/state_groundtruth_estimate0/groundtruth_tum.txt", 1, "sim3", ["-a", "-s"], 1.0),
    ],
)
def test_real_ground_truth_matchesevo(
    request, tmp_path, capsys, dataset, gt_rel, every, align, evo_flags, delta
):
    root = request.getfixturevalue(f"{dataset}_dir")
    gt_path = root / gt_rel
    run = _perturbed_copy(gt_path, tmp_path / f"{dataset}_run", every=every, seed=5)
    est_path = run / "trajectory.tum"
    rpe_flags = ["--delta", f"{delta:g}", "--delta_unit", "m", "--all_pairs", "--pairs_from_reference"]
    pair = [str(gt_path), str(est_path), *evo_flags]
    summary = _vimu_eval(
        ["--gt", str(gt_path), str(run), "--out", str(tmp_path / "report"), "--align", align,
         "--delta", f"{delta:g}"]
    )  # fmt: skip
    # `vimu eval` prints the reader's repairs as one-line warnings on stderr.
    assert ("duplicate rows dropped" in capsys.readouterr().err) == ("magpie" in str(gt_path))
    ours = summary["configurations"][0]
    for key, flags in (("ape", pair), ("rpe", [*pair, *rpe_flags])):
        done = evo(f"evo_{key}", flags, tmp_path / f"{key}.zip")
        assert done.returncode == 0, done.log
        evo_stats = file_interface.load_res_file(tmp_path / f"{key}.zip").stats
        mine = ours["ape_trans_m"] if key == "ape" else ours["rpe"][0]["trans_m"]
        for stat in ("rmse", "mean", "median", "std", "min", "max"):
            assert mine[stat] == pytest.approx(evo_stats[stat], rel=1e-9, abs=1e-12), (key, stat)
    # Every estimated pose found its ground-truth partner 2 ms away, and the drift is visible.
    assert ours["n_matched"] == ours["n_est"]
    assert 0.01 < ours["ape_trans_m"]["rmse"] < 1.0
