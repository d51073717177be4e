"""Fusion throughput: N = 18 IMUs × 10⁶ epochs, vectorized vs a per-epoch loop, and peak memory.

Run: python bench/fusion.py [--epochs 1000000] [--imus 18] [--chunk 100000] [--pipeline-samples 1000000]
Prints epochs/s for the vectorized fusion (``fuse_stacked`` over chunks), the same for a
per-epoch Python loop on a sample of epochs (the paper's code style), their ratio, and the
peak resident memory; then the whole ``virtual_imu`` pipeline (stamp cleaning, Kalibr
inversion, resampling of asynchronous clocks, gap handling, fusion, residual noise) on
``--imus`` streams of ``--pipeline-samples`` samples each, with its peak memory.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from rigid import random_calibs  # noqa: E402

from vimu.core.types import ImuSamples  # noqa: E402
from vimu.fusion.array import build_array  # noqa: E402
from vimu.fusion.virtual import FusionConfig, fuse_stacked, virtual_imu  # noqa: E402


def per_epoch_loop(array, gyro, accel):
    """Reference: one small least-squares solve per epoch, as a straightforward port would do."""
    maps = array.maps()
    out = np.empty((gyro.shape[0], 6))
    for k in range(gyro.shape[0]):
        w = maps.gyro @ gyro[k].reshape(-1)
        s = array.centripetal(w[None])[0].reshape(-1)
        out[k, :3], out[k, 3:] = w, maps.accel @ (accel[k].reshape(-1) - s)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=1_000_000)
    ap.add_argument("--imus", type=int, default=18)
    ap.add_argument("--chunk", type=int, default=100_000)
    ap.add_argument("--loop-epochs", type=int, default=20_000)
    ap.add_argument("--pipeline-samples", type=int, default=1_000_000, help="0 skips the pipeline run")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    array = build_array(random_calibs(rng, args.imus), "centroid")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        maps = array.maps()
    chunk_g = rng.normal(size=(args.chunk, args.imus, 3))
    chunk_a = rng.normal(size=(args.chunk, args.imus, 3)) + 9.81

    start = time.perf_counter()
    done = 0
    while done < args.epochs:
        n = min(args.chunk, args.epochs - done)
        fuse_stacked(array, chunk_g[:n], chunk_a[:n], maps)
        done += n
    vec_s = time.perf_counter() - start
    vec_rate = args.epochs / vec_s

    k = args.loop_epochs
    start = time.perf_counter()
    ref = per_epoch_loop(array, chunk_g[:k], chunk_a[:k])
    loop_rate = k / (time.perf_counter() - start)
    w, a, _ = fuse_stacked(array, chunk_g[:k], chunk_a[:k], maps)
    agree = float(np.abs(np.hstack([w, a]) - ref).max())

    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"N = {args.imus} IMUs, {args.epochs:,} epochs in chunks of {args.chunk:,}")
    print(f"vectorized fusion: {vec_rate:,.0f} epochs/s ({vec_s:.2f} s)")
    print(f"per-epoch loop:    {loop_rate:,.0f} epochs/s (on {k:,} epochs; max difference {agree:.1e})")
    print(f"ratio vectorized / loop: {vec_rate / loop_rate:,.0f}x")
    print(f"target >= 2,000,000 epochs/s: {'met' if vec_rate >= 2e6 else 'NOT met'}")
    print(f"peak resident memory: {peak_mib:,.0f} MiB")
    if args.pipeline_samples:
        pipeline(array, rng, args.imus, args.pipeline_samples)


def pipeline(array, rng, n_imus: int, n: int) -> None:
    """The whole virtual_imu on asynchronous 100 Hz streams (random phases), timed."""
    calibs = random_calibs(np.random.default_rng(0), n_imus)
    streams = {}
    for c in calibs:
        t = 10**18 + np.arange(n, dtype=np.int64) * 10_000_000 + int(rng.integers(0, 10_000_000))
        streams[c.name] = ImuSamples(t, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) + 9.81, name=c.name)
    input_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = virtual_imu(streams, {c.name: c for c in calibs}, FusionConfig(reference="centroid"))
    took = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"whole pipeline, {n_imus} asynchronous streams x {n:,} samples: {len(result.samples) / took:,.0f} "
        f"epochs/s ({took:.2f} s), peak resident memory {peak:,.0f} MiB (inputs held: {input_mib:,.0f} MiB)"
    )


if __name__ == "__main__":
    main()
