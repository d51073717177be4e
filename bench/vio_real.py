"""VIO on semi-synthetic data with real IMUs: `vimu synth --imu-from MAGPIE_DRIVE` folders.

For every folder and IMU source (imu1 alone, the virtual IMU of imu1..imu5): one `vimu run`
with its defaults over ``--duration`` seconds (before the first ground-truth hole: Tango's
truth of talbot_ugv_1 has one at 22.2 s, so 20 s from the first keyframe), ATE after SE(3)
alignment against the folder's ground truth over the same stretch, the same after Sim(3)
alignment with its scale (on a ground robot that barely accelerates, monocular VIO's error is
mostly scale: a scale above 1 means the estimate is too short), and the run's vision health.
Prints one table row per run. ``--duration 0`` runs each folder whole (every segment that
``vimu synth --imu-from`` wrote is a folder of its own).

    OPENBLAS_NUM_THREADS=1 python bench/vio_real.py /tmp/ugv1 /tmp/ugv2 --duration 20
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from vimu.runs import execute

sys.path.insert(0, str(Path(__file__).resolve().parent))
from semi_common import SOURCES, load, se3_sim3  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", help="vimu synth --imu-from output folders")
    ap.add_argument(
        "--duration", type=float, default=20.0, help="s of VIO per run, 0 for the whole folder (default 20)"
    )
    ap.add_argument("--start", type=float, default=0.0, help="s skipped at the start (default 0)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="run-config override")
    args = ap.parse_args()
    print(
        "| data | source | keyframes | with visual factors | IMU-only | longest IMU-only [s] | reinit "
        "| resets | path [m] | ATE [m] | ATE [% path] | Sim(3) ATE [% path] | scale | status | wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for folder in args.folders:
        for name, spec in SOURCES.items():
            duration = args.duration if args.duration > 0 else "null"
            sets = [f"run.duration_s={duration}", f"run.start_s={args.start}", *args.set]
            tic = time.perf_counter()
            config, seq, source = load(folder, spec, sets)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = execute(seq, source, config, progress=False)
            wall = time.perf_counter() - tic
            m, s = se3_sim3(seq, result, name)
            v = result.vision
            print(
                f"| {folder} | {name} | {v.keyframes} | {100 * v.visual_fraction:.0f}% | "
                f"{100 * v.imu_only_fraction:.0f}% | {v.longest_imu_only_s:.1f} | {v.reinitializations} | "
                f"{v.smoother_resets} | {m.gt_path_length_m:.1f} | {m.ape_trans_m.rmse:.3f} | "
                f"{m.ate_rmse_pct_of_path:.2f} | {s.ate_rmse_pct_of_path:.2f} | {s.align_scale:.3f} | "
                f"{v.status} | {wall:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
