"""Allan-deviation speed: vimu against allantools.oadev on the same record and the same τ.

    python bench/allan.py [--samples 10000000] [--channels 6] [--repeat 3] [--out DIR]

A 100 Hz IMU-like record (white noise, a rate random walk and gravity on the accelerometer
channels) of ``--samples`` × ``--channels``; both libraries on the octave grid (m = 1, 2, 4, …,
as allantools' ``taus="octave"``, restricted to the τ both return), both on one thread, run
``--repeat`` times each, taking turns; the fastest run of each counts, as ``timeit`` does (a
busy neighbour on the machine only ever adds time). Prints the largest relative difference of
vimu from allantools, the fastest and the slowest wall time and the CPU time of each side by
side with the speed ratio, and the load average; with ``--out``, writes ``allan_bench.json``.
Target: vimu ≥ 10× faster at 10⁷ samples × 6 channels.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import allantools
import numpy as np

from vimu.fusion.allan import allan_deviation

RATE = 100.0


def record(n: int, k: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    y = rng.standard_normal((n, k)) * 1e-3
    y += np.cumsum(rng.standard_normal((n, k)) * 1e-6, axis=0)
    y[:, k // 2 :] += 9.81 / np.sqrt(max(k - k // 2, 1))
    return y


def timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def theirs(y: np.ndarray) -> list:
    return [allantools.oadev(y[:, c], rate=RATE, data_type="freq", taus="octave") for c in range(y.shape[1])]


def max_rel_diff(ours, ref) -> tuple[float, int]:
    """Largest |ours / allantools − 1| over channels and shared τ, and the τ count compared."""
    rel, n_taus = 0.0, 0
    for c, (taus, adev, _, _) in enumerate(ref):
        common, ia, ib = np.intersect1d(np.round(taus * RATE), ours.m, return_indices=True)
        n_taus = common.size
        rel = max(rel, float(np.max(np.abs(ours.adev[ib, c] / adev[ia] - 1))))
    return rel, n_taus


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10_000_000)
    ap.add_argument("--channels", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each, taking turns; the fastest counts")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    y = record(args.samples, args.channels)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"record: {args.samples} samples x {args.channels} channels at {RATE:g} Hz")

    labels = ("allantools", "vimu")
    runs = (lambda: theirs(y), lambda: allan_deviation(y, RATE, grid="octave"))
    times: list[list[tuple[float, float]]] = [[], []]  # (wall, CPU) s of every run
    out: list[object] = [None] * 2
    for _ in range(args.repeat):
        for i, run in enumerate(runs):
            out[i], wall, cpu = timed(run)
            times[i].append((wall, cpu))

    ref, ours = out
    rel, n_taus = max_rel_diff(ours, ref)
    load = os.getloadavg()
    best = [min(t) for t in times]
    print(f"tau values compared: {n_taus} per channel (octave grid, m = 1 .. {int(ours.m[-1])})")
    print(f"max relative difference from allantools: {rel:.2e}")
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, {cpus} CPUs usable")
    base_wall, base_cpu = best[0]
    print(f"fastest of {args.repeat}: {'wall s':>8s} {'CPU s':>8s}   speed-up wall / CPU   every run, wall s")
    for label, (wall, cpu), every in zip(labels, best, times, strict=True):
        walls = " / ".join(f"{w:.2f}" for w, _ in every)
        ratios = f"{base_wall / wall:5.1f}x / {base_cpu / cpu:4.1f}x"
        print(f"{label:12s} {wall:8.2f} {cpu:8.2f}   {ratios}   {walls}")
    print("target: vimu >= 10x faster (wall)")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        doc = {
            "samples": args.samples,
            "channels": args.channels,
            "taus": n_taus,
            "max_rel_diff": rel,
            "repeat": args.repeat,
            "allantools_wall_s": base_wall,
            "allantools_cpu_s": base_cpu,
            "vimu_wall_s": best[1][0],
            "vimu_cpu_s": best[1][1],
            "ratio_wall": base_wall / best[1][0],
            "allantools_walls_s": [w for w, _ in times[0]],
            "vimu_walls_s": [w for w, _ in times[1]],
            "load_avg": load,
            "cpus": cpus,
        }
        (args.out / "allan_bench.json").write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
