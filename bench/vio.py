"""VIO benchmark on the synthetic hallway: accuracy over seeds, real-time factor, memory, blackout.

    python bench/vio.py --out bench-vio                   # everything below (~30 min on 2 cores)
    python bench/vio.py --only accuracy --seeds 0,1       # a subset
    python bench/vio.py --only resolution                 # 640×480 against 1280×720 (a few min)

- accuracy: for each seed, VIO with imu3 alone and with the 5-IMU virtual IMU on the same
  images; SE(3)-aligned ATE (``vimu.eval``) side by side, and which is lower.
- realtime: sequence duration / processing time (front end + back end wall; the main thread's
  CPU time; the whole run, rendering on the prefetch thread included), with the per-module
  seconds (target ≥ 2× on 2 cores). Since frames render on the prefetch thread beside the
  front and back end, their wall time includes what the renderer takes from them.
- memory: peak RSS of a 60 s and a 300 s run, each in its own subprocess (target within 20%).
- blackout: the camera blacked out for 2 s mid-run; ATE against the clean run (target ≤ 2×).
- resolution: the same hallway drive as JPEG files at 640×480 and at 1280×720 (rendered once
  into ``--frames-cache``, then decoded by the ASL reader's loader as on a recording), VIO with
  the virtual IMU side by side: front end ms/frame, back end s, and the real-time factor over
  front end + back end (wall), over the whole run's wall time including waiting for decoded
  images, over the main thread's CPU time and over the process's CPU time (all threads; CPU
  time is steadier than wall time on a shared machine), and ATE; 1280×720 with the default
  ``frontend.max_width`` and with full-resolution tracking
  (``max_width=0``). Target at 1280×720: ≥ 3× real time on 2 cores.

Prints tables and writes ``OUT/bench_vio.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from vimu.datasets.synth.sequence import SynthConfig, synthesize
from vimu.eval.metrics import evaluate
from vimu.eval.trajectory import to_evo
from vimu.vio.config import resolve
from vimu.vio.imu_source import SingleImu, VirtualImu
from vimu.vio.pipeline import run_vio as _run_vio

sys.path.insert(0, str(Path(__file__).resolve().parent))
from jpeg_hallway import DEFAULT_CACHE, jpeg_sequence  # noqa: E402

IMUS = ["imu1", "imu2", "imu3", "imu4", "imu5"]
SINGLE = "imu3"
# The same front- and back-end settings as `vimu run` with an empty configuration.
DEFAULTS = resolve({"dataset": {"path": "synthetic"}, "imu_source": {"single": SINGLE}})


def run_vio(seq, src, **kwargs):
    return _run_vio(seq, src, **{**DEFAULTS.vio_kwargs(), **kwargs})


def ate(seq, result, label: str) -> tuple[float, float, float]:
    """(ATE RMSE m, % of path, matched path m) with SE(3) alignment."""
    m = evaluate(to_evo(seq.ground_truth), to_evo(result.trajectory), label=label, alignment="se3").metrics
    return m.ape_trans_m.rmse, m.ate_rmse_pct_of_path, m.gt_path_length_m


def sources(seq, noise: str = "calibration"):
    return {
        SINGLE: SingleImu.from_sequence(seq, SINGLE, noise),
        "virtual": VirtualImu.from_sequence(seq, IMUS, noise),
    }


def accuracy(seeds: list[int], duration: float) -> list[dict]:
    rows = []
    for seed in seeds:
        seq = synthesize(SynthConfig(duration_s=duration, seed=seed)).sequence
        row = {"seed": seed}
        for name, src in sources(seq).items():
            res = run_vio(seq, src, progress=False)
            rmse, pct, length = ate(seq, res, name)
            row[name] = {"ate_m": rmse, "ate_pct": pct, "resets": res.stats["smoother_resets"]}
            row["path_m"] = length
        rows.append(row)
        print(
            f"seed {seed}: path {row['path_m']:.1f} m  {SINGLE} ATE {row[SINGLE]['ate_m']:.3f} m "
            f"({row[SINGLE]['ate_pct']:.2f}%)  virtual ATE {row['virtual']['ate_m']:.3f} m "
            f"({row['virtual']['ate_pct']:.2f}%)",
            flush=True,
        )
    return rows


def realtime(duration: float) -> dict:
    seq = synthesize(SynthConfig(duration_s=duration, seed=0)).sequence
    out = {}
    for name, src in sources(seq).items():
        main = time.thread_time()
        res = run_vio(seq, src, progress=False)
        # Frames are rendered on the prefetch thread while the front and back end run, so their
        # wall time includes what the renderer takes from them; the main thread's CPU time does not.
        out[name] = {**res.timing, "main_thread_cpu_s": time.thread_time() - main}
    return out


def blackout(duration: float, seed: int = 0, length_s: float = 2.0) -> dict:
    seq = synthesize(SynthConfig(duration_s=duration, seed=seed)).sequence
    cam = seq.cameras["cam0"]
    mid = cam.t_ns[0] + (cam.t_ns[-1] - cam.t_ns[0]) // 2
    dark = set(np.flatnonzero((cam.t_ns >= mid) & (cam.t_ns < mid + int(length_s * 1e9))).tolist())

    def black(i, image):
        return np.zeros_like(image) if i in dark else image

    src = VirtualImu.from_sequence(seq, IMUS, "calibration")
    clean = run_vio(seq, src, progress=False)
    dimmed = run_vio(seq, src, progress=False, image_filter=black)
    a_clean, _, _ = ate(seq, clean, "clean")
    a_dark, _, _ = ate(seq, dimmed, "blackout")
    return {
        "blackout_s": length_s,
        "frames_dark": len(dark),
        "ate_clean_m": a_clean,
        "ate_blackout_m": a_dark,
        "ratio": a_dark / a_clean,
        "imu_only_keyframes": dimmed.stats["imu_only_keyframes"],
        "resets": dimmed.stats["smoother_resets"],
    }


def resolution(duration: float, seed: int, cache: Path, repeats: int) -> list[dict]:
    """VIO (virtual IMU) on JPEG frames at 640×480 and 1280×720, alternating, ``repeats`` times."""
    seqs = {res: jpeg_sequence(seed, duration, res, cache) for res in ("640x480", "1280x720")}
    default = DEFAULTS.frontend
    cases = [
        ("640x480", "640x480", default),
        ("1280x720", "1280x720", default),
        ("1280x720 max_width=0", "1280x720", dataclasses.replace(default, max_width=0)),
    ]
    rows = []
    for rep in range(repeats):
        for label, res, params in cases:
            seq = seqs[res]
            src = VirtualImu.from_sequence(seq, IMUS, "calibration")
            cpu, main = time.process_time(), time.thread_time()
            out = run_vio(seq, src, progress=False, frontend=params)
            cpu, main = time.process_time() - cpu, time.thread_time() - main
            t = out.timing
            n = t["frames"]
            rows.append(
                {
                    "case": label,
                    "repeat": rep,
                    "max_width": params.max_width,
                    "rtf_wall": t["realtime_factor_total"],
                    "rtf_vio": t["realtime_factor_vio"],
                    "rtf_cpu": t["sequence_s"] / cpu,
                    "rtf_main_cpu": t["sequence_s"] / main,
                    "backend_s": t["backend"],
                    "frontend_ms": t["frontend"] / n * 1e3,
                    "backend_ms": t["backend"] / n * 1e3,
                    "wait_ms": t["image_load"] / n * 1e3,
                    "decode_ms": t["image_decode"] / n * 1e3,
                    "keyframes": t["keyframes"],
                    "ate_m": ate(seq, out, label)[0],
                    "imu_only_keyframes": out.stats["imu_only_keyframes"],
                    "timing": t,
                }
            )
            r = rows[-1]
            print(
                f"{label:22s} rtf vio {r['rtf_vio']:5.2f} wall {r['rtf_wall']:5.2f} main-thread cpu "
                f"{r['rtf_main_cpu']:5.2f}  front end {r['frontend_ms']:5.1f} ms/frame  back end "
                f"{r['backend_s']:5.1f} s  ATE {r['ate_m']:.3f} m",
                flush=True,
            )
    return rows


def child(duration: float) -> None:
    """One VIO run; print its peak RSS (run in a fresh process by ``memory``)."""
    seq = synthesize(SynthConfig(duration_s=duration, seed=0)).sequence
    src = VirtualImu.from_sequence(seq, IMUS, "calibration")
    t0 = time.perf_counter()
    res = run_vio(seq, src, progress=False)
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(
        json.dumps(
            {
                "duration_s": duration,
                "peak_rss_mib": peak_mib,
                "wall_s": time.perf_counter() - t0,
                "keyframes": res.stats["keyframes"],
            }
        )
    )


def memory(durations: list[float]) -> list[dict]:
    rows = []
    for d in durations:
        out = subprocess.run(
            [sys.executable, __file__, "--child", str(d)], check=True, capture_output=True, text=True
        ).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
        print(f"{d:g} s run: peak RSS {rows[-1]['peak_rss_mib']:.0f} MiB", flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="bench-vio", help="folder for bench_vio.json")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--memory-durations", default="60,300")
    ap.add_argument(
        "--only", choices=["accuracy", "realtime", "memory", "blackout", "resolution"], action="append"
    )
    ap.add_argument("--resolution-duration", type=float, default=30.0, help="s of hallway (resolution)")
    ap.add_argument("--resolution-repeats", type=int, default=1, help="turns over the cases (resolution)")
    ap.add_argument("--frames-cache", type=Path, default=DEFAULT_CACHE, help="rendered JPEG frames")
    ap.add_argument("--child", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        child(args.child)
        return 0
    parts = args.only or ["realtime", "resolution", "blackout", "accuracy", "memory"]
    report: dict = {"load_average": os.getloadavg(), "cpus": os.cpu_count()}
    print(f"load average {report['load_average'][0]:.1f} on {report['cpus']} CPUs", flush=True)
    if "resolution" in parts:
        rows = report["resolution"] = resolution(
            args.resolution_duration, 0, args.frames_cache, args.resolution_repeats
        )
        print(
            f"\nresolution, {args.resolution_duration:g} s hallway, virtual IMU, JPEG frames "
            "(real-time factor = sequence s / processing s; target at 1280x720 >= 3):"
        )
        print(
            f"{'case':22s} {'max_width':>9} {'front end':>10} {'back end':>9} {'rtf vio':>8} "
            f"{'rtf wall':>9} {'rtf main':>9} {'rtf cpu':>8} {'wait':>6} {'decode':>7} {'kf':>4} {'ATE m':>7}"
        )
        print(f"{'':22s} {'':9s} {'ms/frame':>10} {'s':>9}")
        for r in rows:
            print(
                f"{r['case']:22s} {r['max_width']:9d} {r['frontend_ms']:10.1f} {r['backend_s']:9.2f} "
                f"{r['rtf_vio']:8.2f} {r['rtf_wall']:9.2f} {r['rtf_main_cpu']:9.2f} {r['rtf_cpu']:8.2f} "
                f"{r['wait_ms']:6.1f} {r['decode_ms']:7.1f} {r['keyframes']:4d} {r['ate_m']:7.3f}"
            )
        print(
            "(front end, wait: main thread ms/frame, decode: the prefetch thread's; back end: s in all.\n"
            " Real-time factor = sequence s / s spent: vio = front end + back end (wall), wall = the\n"
            " whole run, main = the main thread's CPU time (what two free cores give while the\n"
            " decoder has the other one), cpu = the process's CPU time, every thread.)"
        )
        report["load_average_after_resolution"] = os.getloadavg()
    if "realtime" in parts:
        report["realtime"] = realtime(args.duration)
        print("\nreal-time factor (sequence s / processing s; target >= 2):")
        print(
            f"{'source':10} {'vio only':>9} {'main cpu':>9} {'incl. render':>13} {'frontend s':>11} "
            f"{'backend s':>10} {'render s':>9} {'wait s':>7}"
        )
        for name, t in report["realtime"].items():
            print(
                f"{name:10} {t['realtime_factor_vio']:9.2f} {t['sequence_s'] / t['main_thread_cpu_s']:9.2f} "
                f"{t['realtime_factor_total']:13.2f} {t['frontend']:11.1f} {t['backend']:10.1f} "
                f"{t['image_decode']:9.1f} {t['image_load']:7.1f}"
            )
            print(
                "           backend:", {k[8:]: round(v, 2) for k, v in t.items() if k.startswith("backend.")}
            )
    if "blackout" in parts:
        b = report["blackout"] = blackout(args.duration)
        print(
            f"\nblackout {b['blackout_s']:g} s ({b['frames_dark']} frames): "
            f"ATE {b['ate_blackout_m']:.3f} m vs "
            f"clean {b['ate_clean_m']:.3f} m -> ratio {b['ratio']:.2f} (target <= 2)"
        )
    if "accuracy" in parts:
        rows = report["accuracy"] = accuracy([int(s) for s in args.seeds.split(",")], args.duration)
        print(
            f"\n{'seed':>4} {'path m':>7} {SINGLE + ' ATE m':>11} {'%':>6} "
            f"{'virtual ATE m':>14} {'%':>6}  lower"
        )
        for r in rows:
            lower = "virtual" if r["virtual"]["ate_m"] < r[SINGLE]["ate_m"] else SINGLE
            print(
                f"{r['seed']:4d} {r['path_m']:7.1f} {r[SINGLE]['ate_m']:11.3f} {r[SINGLE]['ate_pct']:6.2f} "
                f"{r['virtual']['ate_m']:14.3f} {r['virtual']['ate_pct']:6.2f}  {lower}"
            )
        wins = sum(r["virtual"]["ate_m"] < r[SINGLE]["ate_m"] for r in rows)
        print(f"virtual IMU lower in {wins} of {len(rows)} seeds")
    if "memory" in parts:
        rows = report["memory"] = memory([float(d) for d in args.memory_durations.split(",")])
        ratio = rows[-1]["peak_rss_mib"] / rows[0]["peak_rss_mib"]
        report["memory_ratio"] = ratio
        print(
            f"peak RSS ratio {rows[-1]['duration_s']:g} s / {rows[0]['duration_s']:g} s: "
            f"{ratio:.2f} (target <= 1.2)"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_vio.json").write_text(json.dumps(report, indent=2, default=float))
    print(f"wrote {out / 'bench_vio.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
