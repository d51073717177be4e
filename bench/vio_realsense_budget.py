"""Error budget of the VIO on a `realsense` preset folder: which calibration error costs what.

The preset writes a slightly wrong calibration and records the true one in ``truth.json``.
This script runs ``vimu run``'s defaults on the folder with the calibration handed to the VIO
as written, with everything exact, and with one error at a time made exact (camera
intrinsics and distortion, camera–IMU rotation and translation, camera time offset, imu0's
scale-misalignment), plus ``--set`` variants. ATE after SE(3) alignment against the folder's
ground truth over the same run; one table row per run.

    OPENBLAS_NUM_THREADS=1 nice -n 5 python bench/vio_realsense_budget.py RS_DIR --duration 20 \
        [--source imu0|imu1|virtual] [--only written,exact,...] [--set backend.max_reproj_px=2 ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import warnings
from pathlib import Path

import numpy as np

from vimu.core.sequence import Sequence
from vimu.eval.metrics import evaluate
from vimu.eval.trajectory import to_evo
from vimu.runs import build_source, execute, load_sequence
from vimu.vio.config import resolve

SOURCES = {
    "imu0": {"single": "imu0"},  # the BMI055
    "imu1": {"single": "imu1"},  # one member of the column the virtual IMU fuses
    "virtual": {"virtual": ["imu1", "imu2", "imu3", "imu4", "imu5"]},
}


def _exact(seq: Sequence, truth: dict, parts: set[str]) -> Sequence:
    """``seq`` with the named parts of the calibration replaced by the true ones."""
    cam = seq.cameras["cam0"]
    model, true = cam.model, truth["camera"]["true"]
    if "intrinsics" in parts:
        model = dataclasses.replace(
            model,
            fx=true["fx"],
            fy=true["fy"],
            cx=true["cx"],
            cy=true["cy"],
            distortion=tuple(true["distortion"]),
        )
    if "extrinsics" in parts:
        model = dataclasses.replace(
            model, R_body_cam=np.array(true["R_body_cam"]), p_body_cam=np.array(true["p_body_cam_m"])
        )
    offset = truth["camera"]["errors"]["time_offset_true_s"] if "time" in parts else cam.time_offset_s
    cameras = {**seq.cameras, "cam0": dataclasses.replace(cam, model=model, time_offset_s=offset)}
    calibrations = dict(seq.calibrations)
    if "imu" in parts:
        t = truth["imu0"]["true"]
        calibrations["imu0"] = dataclasses.replace(
            calibrations["imu0"],
            accel_M=np.array(t["accel_M"]),
            gyro_M=np.array(t["gyro_M"]),
            C_gyro_imu=np.array(t["C_gyro_imu"]),
        )
    return dataclasses.replace(seq, cameras=cameras, calibrations=calibrations)


ALL = {"intrinsics", "extrinsics", "time", "imu"}
VARIANTS = {
    "written": set(),
    "exact": ALL,
    "exact-but-intrinsics": ALL - {"intrinsics"},
    "exact-but-extrinsics": ALL - {"extrinsics"},
    "exact-but-time": ALL - {"time"},
    "exact-but-imu": ALL - {"imu"},
    "only-time-exact": {"time"},
    "only-intrinsics-exact": {"intrinsics"},
    "only-time-imu-exact": {"time", "imu"},
    "only-time-extrinsics-exact": {"time", "extrinsics"},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="vimu synth --preset realsense output folder")
    ap.add_argument("--duration", type=float, default=20.0, help="s of VIO per run (default 20)")
    ap.add_argument("--source", choices=sorted(SOURCES), default="imu0")
    ap.add_argument("--only", default=",".join(VARIANTS), help="comma-separated variants")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="run-config override")
    args = ap.parse_args()
    truth = json.loads((Path(args.folder) / "truth.json").read_text())
    raw = {"dataset": {"path": args.folder, "format": "asl"}, "imu_source": SOURCES[args.source]}
    config = resolve(raw, [f"run.duration_s={args.duration}", *args.set])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seq = load_sequence(config, progress=False)
    gt = to_evo(seq.ground_truth)
    print(f"sets: {args.set}")
    print(
        "| variant | source | keyframes | with visual factors | landmarks | rejected | reinit | resets "
        "| path [m] | ATE [m] | ATE [% path] | rot [deg] | time offset [ms] | fx fy cx cy "
        "| wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.only.split(","):
        variant = _exact(seq, truth, VARIANTS[name])
        tic = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            source = build_source(variant, config)
            result = execute(variant, source, config, progress=False)
        wall = time.perf_counter() - tic
        m = evaluate(gt, to_evo(result.trajectory), label=name, alignment="se3").metrics
        v, s = result.vision, result.stats
        offset = "–"
        if "time_offset" in s:
            h = s["time_offset"]["history"]
            t0 = seq.cameras["cam0"].t_ns[0]
            if h:
                first = f" (first at {(h[0]['t_ns'] - t0) * 1e-9:.1f} s: {1e3 * h[0]['offset_s']:.1f})"
            else:
                first = ""
            offset = f"{1e3 * s['time_offset']['estimated_s']:.1f}{first}"
        intr = "–"
        if s.get("camera_calibration"):  # backend.calibrate_camera: the graph's K(0)
            f = s["camera_calibration"]
            intr = f"{f['fx']:.1f} {f['fy']:.1f} {f['cx']:.1f} {f['cy']:.1f}" + "".join(
                f" {k}={f[k]:.4f}" for k in ("k1", "k2") if k in f
            )
        print(
            f"| {name} | {args.source} | {v.keyframes} | {100 * v.visual_fraction:.0f}% | {s['landmarks']} | "
            f"{s['rejected_triangulations']} | {v.reinitializations} | {v.smoother_resets} | "
            f"{m.gt_path_length_m:.2f} | {m.ape_trans_m.rmse:.3f} | {m.ate_rmse_pct_of_path:.2f} | "
            f"{np.degrees(m.ape_rot_rad.rmse):.2f} | {offset} | {intr} | {wall:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
