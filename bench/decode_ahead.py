"""Decoding frames on a second thread (``VIMU_DECODE_AHEAD``, default 4) against decoding them on
the main thread (0), alone and with every core busy.

Each run is one process: a rendered hallway (``--duration`` s, seed ``--seed``, 20 Hz camera)
and `vimu run`'s default VIO on the virtual IMU, its frames rendered by the camera's loader as
they are decoded. A batch starts ``n`` such processes at once, all with the thread or all
without, and takes the wall time until the last ends; batches alternate thread / no thread for
``--turns`` turns, with ``n`` = 1 (a free core beside each run) and ``n`` = the number of cores
(a sweep with a worker per core, or the test suite). The runs' trajectories must be identical
in both modes; the bench stops if not. Prints wall seconds per batch and the ratio
thread / no thread per turn (above 1: the thread costs time).

    python bench/decode_ahead.py --duration 20 --turns 2 --out bench-decode
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

MODES = {"thread": "4", "main thread": "0"}


def child(duration_s: float, seed: int) -> None:
    """One VIO run; prints its wall and CPU seconds and a digest of the trajectory (JSON)."""
    import warnings

    import numpy as np

    from vimu.datasets.synth.sequence import SynthConfig, synthesize
    from vimu.vio.config import resolve
    from vimu.vio.pipeline import run_vio

    warnings.simplefilter("ignore")
    config = SynthConfig(preset="hallway", duration_s=duration_s, seed=seed, camera_rate_hz=20.0)
    seq = synthesize(config).sequence
    run_config = resolve(
        {
            "dataset": {"path": "synthetic"},
            "imu_source": {"virtual": ["imu1", "imu2", "imu3", "imu4", "imu5"]},
            "noise": "calibration",  # the rendered hallway has no static segment for `allan`
        }
    )
    source = run_config.source.build(seq, run_config.noise)
    wall, cpu = time.perf_counter(), time.process_time()
    result = run_vio(seq, source, progress=False, **run_config.vio_kwargs())
    traj = result.trajectory
    digest = hashlib.sha256(
        np.ascontiguousarray(traj.t_ns).tobytes()
        + np.ascontiguousarray(traj.p_world_body).tobytes()
        + np.ascontiguousarray(traj.q_world_body_xyzw).tobytes()
    ).hexdigest()
    out = {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu, "digest": digest}
    print(json.dumps(out))


def batch(n: int, ahead: str, duration_s: float, seed: int) -> dict:
    """``n`` runs started at once with ``VIMU_DECODE_AHEAD=ahead``; the batch's wall time and
    each run's figures."""
    from vimu.eval.sweep_engine import RUN_ENV

    # The sweep's environment for its runs (one thread each), but for the mode under test.
    env = {**os.environ, **RUN_ENV, "VIMU_DECODE_AHEAD": ahead}
    cmd = [sys.executable, __file__, "--child", "--duration", str(duration_s), "--seed", str(seed)]
    tic = time.perf_counter()
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True) for _ in range(n)]
    runs = []
    for p in procs:
        stdout, _ = p.communicate()
        if p.returncode != 0:
            sys.exit(f"a run with VIMU_DECODE_AHEAD={ahead} failed (exit {p.returncode})")
        runs.append(json.loads(stdout.strip().splitlines()[-1]))
    return {"wall_s": time.perf_counter() - tic, "runs": runs}


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    labels = [f"{r['processes']} proc., turn {r['turn'] + 1}" for r in results]
    x = range(len(results))
    for k, mode in enumerate(MODES):
        ax.bar([i + (k - 0.5) * 0.38 for i in x], [r[mode]["wall_s"] for r in results], 0.38, label=mode)
    ax.set_xticks(list(x), labels, rotation=20)
    ax.set_ylabel("batch wall time [s]")
    ax.set_title("frames decoded on a second thread or on the main thread")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="s of hallway per run (default 20)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--turns", type=int, default=2, help="alternating turns per batch size (default 2)")
    ap.add_argument("--processes", default=f"1,{os.cpu_count() or 1}", help="batch sizes (default 1,cores)")
    ap.add_argument("--out", type=Path, help="folder for decode_ahead.json and decode_ahead.png")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.duration, args.seed)
        return
    sizes = [int(s) for s in args.processes.split(",")]
    plan = [(n, turn, mode) for n in sizes for turn in range(args.turns) for mode in MODES]
    results: dict[tuple[int, int], dict] = {}
    digests = set()
    for n, turn, mode in tqdm(plan, desc="batches", unit="batch"):
        got = batch(n, MODES[mode], args.duration, args.seed)
        digests.update(r["digest"] for r in got["runs"])
        if len(digests) != 1:
            sys.exit("the trajectories differ between runs: decoding ahead changed a result")
        results.setdefault((n, turn), {"processes": n, "turn": turn})[mode] = got
    print(f"{args.duration:g} s hallway per run, load average {os.getloadavg()[0]:.2f} at the end")
    print("| processes at once | turn | thread [s] | main thread [s] | thread / main thread |")
    print("|---|---|---|---|---|")
    rows = list(results.values())
    for r in rows:
        a, b = r["thread"]["wall_s"], r["main thread"]["wall_s"]
        r["ratio"] = a / b
        print(f"| {r['processes']} | {r['turn'] + 1} | {a:.1f} | {b:.1f} | {a / b:.2f} |")
    print("trajectories identical in both modes: yes")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "decode_ahead.json").write_text(json.dumps(rows, indent=1))
        plot(rows, args.out / "decode_ahead.png")
        print(f"wrote {args.out / 'decode_ahead.json'} and {args.out / 'decode_ahead.png'}")


if __name__ == "__main__":
    main()
