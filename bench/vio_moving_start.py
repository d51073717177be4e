"""VIO started mid-motion: `vimu run`'s defaults from ``--starts`` seconds into each folder.

For every folder (e.g. `vimu synth --preset realsense --duration 60 --seed K` outputs), start
and source (imu0 alone, the virtual IMU of imu1..imu5): ``--duration`` s of VIO from that start
(``run.start_s``), how it started (still, aligned, the moving fallback), the angle the
alignment's refinement moved gravity from its closed form, the camera clock it estimated from
the window (–: none), the speed it found against the truth's at the first keyframe, the tilt of
the run's first pose against the truth's, ATE after SE(3) alignment over the run, and its
vision health. One table row per run.

    OPENBLAS_NUM_THREADS=1 python bench/vio_moving_start.py RS0 RS1 ... --starts 10,30 --duration 10
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vimu.runs import execute

sys.path.insert(0, str(Path(__file__).resolve().parent))
from semi_common import load, se3_sim3  # noqa: E402

SOURCES = {"imu0": {"single": "imu0"}, "virtual": {"virtual": ["imu1", "imu2", "imu3", "imu4", "imu5"]}}


def _truth_at_start(seq, trajectory) -> tuple[float, float]:
    """The truth's body speed [m/s] at the run's first pose, and the angle [deg] between the
    up direction in the body of that pose and of the truth's (both worlds are gravity-aligned)."""
    gt = seq.ground_truth
    t0 = trajectory.t_ns[0]
    i = int(np.clip(np.searchsorted(gt.t_ns, t0), 1, len(gt.t_ns) - 1))
    dt = (gt.t_ns[i] - gt.t_ns[i - 1]) * 1e-9
    speed = float(np.linalg.norm(gt.p_world_body[i] - gt.p_world_body[i - 1]) / dt)
    up_true = Rotation.from_quat(gt.q_world_body_xyzw[i]).inv().apply([0.0, 0.0, 1.0])
    up_est = Rotation.from_quat(trajectory.q_world_body_xyzw[0]).inv().apply([0.0, 0.0, 1.0])
    return speed, float(np.degrees(np.arccos(np.clip(up_true @ up_est, -1.0, 1.0))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", help="ASL folders with ground truth")
    ap.add_argument("--starts", default="10,30", help="comma-separated s into each folder (default 10,30)")
    ap.add_argument("--duration", type=float, default=10.0, help="s of VIO per run (default 10)")
    ap.add_argument("--sources", default="imu0,virtual", help=f"comma-separated, of {sorted(SOURCES)}")
    args = ap.parse_args()
    print(
        "| data | start [s] | source | init | camera clock [ms] | gravity moved [deg] | aligned speed [m/s] "
        "| true speed [m/s] | tilt at start [deg] | ATE [% path] | visual | reinit | resets | wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for folder in args.folders:
        for start in (float(s) for s in args.starts.split(",")):
            for name in args.sources.split(","):
                sets = [f"run.start_s={start}", f"run.duration_s={args.duration}"]
                config, seq, source = load(folder, SOURCES[name], sets)
                tic = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    result = execute(seq, source, config, progress=False)
                wall = time.perf_counter() - tic
                m, _ = se3_sim3(seq, result, name)
                aligned, v = result.init.get("alignment", {}), result.vision
                moved = aligned.get("closed_form", {}).get("gravity_to_refined_deg")
                speed = aligned.get("speed_m_s")
                clock = result.init["time_offset_s"]
                true_speed, tilt = _truth_at_start(seq, result.trajectory)
                cells = [
                    Path(folder).name,
                    f"{start:g}",
                    name,
                    result.init["method"],
                    "–" if clock is None else f"{1e3 * clock:+.1f}",
                    "–" if moved is None else f"{moved:.1f}",
                    "–" if speed is None else f"{speed:.3f} ± {aligned['speed_sigma_m_s']:.3f}",
                    f"{true_speed:.3f}",
                    f"{tilt:.1f}",
                    f"{m.ate_rmse_pct_of_path:.2f}",
                    f"{100 * v.visual_fraction:.0f}%",
                    str(v.reinitializations),
                    str(v.smoother_resets),
                    f"{wall:.0f}",
                ]
                print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
