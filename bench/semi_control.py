"""The control for the semi-synthetic drives: simulated IMUs along the real drive's path.

For each MagPIE drive and segment of ``vimu synth --imu-from`` (the same segmentation, world,
camera and clock alignment), ``vimu.datasets.synth.semi.simulated_along``: the ground truth as a
:class:`vimu.fusion.motion.SampledMotion` (low-passed, σ ``--smooth`` s), the five-IMU column
simulated along it with the drive's Kalibr calibrations (``--imus exact``: noise-free; ``mems``:
the LSM6DSOX preset's noise and turn-on biases), frames rendered along the same motion, then
`vimu run`'s defaults with imu1 alone and with the virtual IMU of imu1..imu5 (noise from the
calibration). Where the real IMUs miss 1 % of the path and these do not, what the real ones
disagree with is the truth, not the motion.
Before the VIO, a consistency check: dead reckoning imu1's exact readings from the true state
over 5 s windows, the largest position error against the truth.

    OPENBLAS_NUM_THREADS=1 python bench/semi_control.py ../shared/data/magpie/talbot_ugv_1 \\
        ../shared/data/magpie/talbot_ugv_2 [--imus exact mems]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from vimu.datasets.synth.semi import semi_synthetic, simulated_along
from vimu.fusion.correction import correct
from vimu.fusion.motion import SampledMotion
from vimu.vio.config import resolve
from vimu.vio.deadreckon import errors_along_motion
from vimu.vio.imu_source import SingleImu, VirtualImu
from vimu.vio.pipeline import run_vio

sys.path.insert(0, str(Path(__file__).resolve().parent))
from semi_common import SOURCES, se3_sim3  # noqa: E402


def dead_reckoning_error(seq, motion: SampledMotion, window_s: float = 5.0) -> float:
    """m: the largest end error of imu1 dead-reckoned from the true state over ``window_s`` windows."""
    calib = seq.calibrations["imu1"]
    starts = motion.t0_ns + (np.arange(0.5, motion.duration_s - window_s - 0.5, window_s) * 1e9).astype(
        np.int64
    )
    return float(errors_along_motion(correct(seq.imus["imu1"], calib), calib, motion, starts, window_s).max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("drives", nargs="+", help="MagPIE drive folders (with Tango ground truth)")
    ap.add_argument("--imus", nargs="+", choices=("exact", "mems"), default=["exact", "mems"])
    ap.add_argument("--smooth", type=float, default=0.05, help="low-pass σ of the truth, s (default 0.05)")
    args = ap.parse_args()
    raw = {"dataset": {"path": "synthetic"}, "imu_source": SOURCES["imu1"], "noise": "calibration"}
    config = resolve(raw)
    print(
        "| drive, segment | IMUs | DR error 5 s [m] | source | init | ATE [% path] | Sim(3) ATE [% path] "
        "| scale | visual | resets | wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for drive in args.drives:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            segments = semi_synthetic(drive)
        for k, syn in enumerate(segments):
            gt = syn.sequence.ground_truth
            motion = SampledMotion.from_poses(gt.t_ns, gt.rotations, gt.p_world_body, smooth_s=args.smooth)
            for imus in args.imus:
                seq = simulated_along(syn, imus, motion=motion)
                dr = dead_reckoning_error(seq, motion) if imus == "exact" else float("nan")
                for name, spec in SOURCES.items():
                    tic = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        if "single" in spec:
                            source = SingleImu.from_sequence(seq, spec["single"], "calibration")
                        else:
                            source = VirtualImu.from_sequence(seq, spec["virtual"], "calibration")
                        result = run_vio(seq, source, progress=False, **config.vio_kwargs())
                    m, s = se3_sim3(seq, result, name)
                    v, wall = result.vision, time.perf_counter() - tic
                    cells = [
                        f"{Path(drive).name}, {k + 1}",
                        imus,
                        f"{dr:.4f}",
                        name,
                        result.init["method"],
                        f"{m.ate_rmse_pct_of_path:.2f}",
                        f"{s.ate_rmse_pct_of_path:.2f}",
                        f"{s.align_scale:.3f}",
                        f"{100 * v.visual_fraction:.0f}%",
                        str(v.smoother_resets),
                        f"{wall:.0f}",
                    ]
                    print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
