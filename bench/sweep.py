"""Sweep throughput: runs per hour on a local Dask cluster of 1 and of 2 workers, side by side.

    python bench/sweep.py                      # 12 dead-reckoning runs on simulated 20 s drives
    python bench/sweep.py --vio --runs 8       # VIO runs on a rendered 15 s hallway (slower)

The same runs are executed three times, each time into a fresh output folder (nothing skipped):
1 worker and 2 workers with runs forked from a warm process (``vimu sweep``'s way), then 2
workers starting each run's process afresh; the datasets are made beforehand, so only the runs
are timed (cluster start-up included, as a user sees it). Prints runs/hour for each, the ratios
2 workers / 1 and forked / fresh, and writes ``OUT/bench_sweep.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from vimu.commands.sweep import CHILD_COMMAND, resolve_config  # noqa: E402
from vimu.eval.sweep import plan  # noqa: E402
from vimu.eval.sweep_engine import run_sweep  # noqa: E402
from vimu.main import main  # noqa: E402


def datasets(root: Path, vio: bool, seeds: int) -> list[dict]:
    out = []
    for seed in range(seeds):
        path = root / f"data{seed}"
        if not path.exists():
            if vio:
                from vimu.datasets.synth.sequence import SynthConfig, write_synthetic

                write_synthetic(SynthConfig(duration_s=15.0, seed=seed), path, progress=False)
            else:
                args = ["simulate", "--layout", "magpie", "--motion", "spline", "--duration", "20"]
                main([*args, "--seed", str(seed), "--out", str(path)])
        fmt = "asl" if vio else "magpie"
        out.append({"path": str(path), "format": fmt, "name": "data", "seed": seed})
    return out


def sweep_doc(data: list[dict], n_sources: int) -> dict:
    imus = ["imu1", "imu2", "imu3", "imu4", "imu5"]
    return {
        "name": "bench",
        "base": {"noise": "calibration"},
        "axes": {
            "dataset": data,
            "imu_source": [{"generate": {"imus": imus, "prefixes": list(range(1, n_sources + 1))}}],
        },
        "eval": {"rpe_deltas_m": [1.0, 2.0]},
    }


def main_bench() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="bench-sweep", type=Path)
    ap.add_argument("--runs", type=int, default=12, help="runs per sweep: seeds x sources (default 12)")
    ap.add_argument("--vio", action="store_true", help="VIO on a rendered hallway instead of dead reckoning")
    args = ap.parse_args()
    n_sources = 4 if args.runs % 4 == 0 else (2 if args.runs % 2 == 0 else 1)
    seeds = max(1, args.runs // n_sources)
    data = datasets(args.out / "data", args.vio, seeds)
    doc = sweep_doc(data, n_sources)
    report = {"runs": seeds * n_sources, "kind": "vio" if args.vio else "dead reckoning", "sweeps": {}}
    # (workers, runs forked from a warm process): 1 against 2 workers, then forked against fresh.
    for workers, forked in ((1, True), (2, True), (2, False)):
        name = f"{workers} worker(s), {'forked' if forked else 'fresh processes'}"
        out = args.out / f"workers{workers}-{'forked' if forked else 'fresh'}-{time.time_ns()}"
        p = plan(doc, out, resolve_config, source="bench")
        t0 = time.perf_counter()
        outcome = run_sweep(
            p, out, command=CHILD_COMMAND, fork_server=forked, workers=workers, progress=False
        )
        wall = time.perf_counter() - t0
        if outcome.failed:
            raise SystemExit(f"{len(outcome.failed)} runs failed in {out}")
        rate = len(p.runs) / wall * 3600.0
        report["sweeps"][name] = {"workers": workers, "forked": forked, "wall_s": wall, "runs_per_hour": rate}
        print(f"{name}: {len(p.runs)} runs in {wall:.1f} s = {rate:.0f} runs/h", flush=True)
    rates = [v["runs_per_hour"] for v in report["sweeps"].values()]
    report["ratio_2_over_1"] = rates[1] / rates[0]
    report["ratio_forked_over_fresh"] = rates[1] / rates[2]
    print(f"runs/hour, 2 workers / 1 worker (forked): {report['ratio_2_over_1']:.2f}")
    print(f"runs/hour, forked / fresh processes (2 workers): {report['ratio_forked_over_fresh']:.2f}")
    (args.out / "bench_sweep.json").write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out / 'bench_sweep.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_bench())
