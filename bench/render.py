"""Benchmark: rendering speed and trackable features along the synthetic drives.

Run: ``python bench/render.py [--frames N] [--all-frames] [--preset hallway|handheld|realsense]``

hallway/handheld render the 640×480 colour camera; realsense the 1280×720 infrared imager, and
its last row is the whole realsense frame (cast, texture, blur, vignetting, exposure, noise,
JPEG encode and decode), i.e. what ``vimu synth --preset realsense`` spends per frame.

Renders N frames spread over the 60 s trajectory and prints frames per second for the ray
cast alone, the full render (cast + trilinear texture sampling + shading + noise), and the
render plus the feature count, side by side with the 20 fps target. ``--all-frames`` renders
every frame of the 60 s, 20 Hz sequence (1201) and reports the goodFeaturesToTrack counts
(maxCorners 1000, quality 0.01, min distance 7), the acceptance check that every frame has
at least 150. The load average is printed because these machines are shared: a load above
the core count means the numbers are lower bounds.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from vimu.datasets.synth.render import Renderer
from vimu.datasets.synth.sequence import SynthConfig, build_motion, camera_poses, synthesize
from vimu.datasets.synth.world import hallway_world, realsense_color_camera

TARGET_FPS = 20.0


def _rate(fn, n: int) -> tuple[float, float]:
    """(frames per wall-clock second, frames per CPU second of this process).

    On a shared machine the wall rate is what we got; the CPU rate is what an idle machine
    would give (conservative: OpenCV's worker threads add CPU time, not wall time)."""
    wall, cpu = time.perf_counter(), time.process_time()
    for k in range(n):
        fn(k)
    return n / (time.perf_counter() - wall), n / (time.process_time() - cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=120, help="frames to time (default 120)")
    ap.add_argument("--all-frames", action="store_true", help="count features in all 1201 frames")
    ap.add_argument("--preset", choices=("hallway", "handheld", "realsense"), default="hallway")
    args = ap.parse_args()

    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    world = hallway_world(0)
    t_world = time.perf_counter() - t0
    t0 = time.perf_counter()
    syn = None
    if args.preset == "realsense":
        syn = synthesize(SynthConfig(preset="realsense", duration_s=60.0), world=world)
        renderer, R, p = syn.frames.renderer, syn.frames.R_world_cam, syn.frames.p_world_cam
        cam, n_all = renderer.camera, len(syn.frames)
    else:
        cam = realsense_color_camera()
        renderer = Renderer(world, cam)
        motion = build_motion(args.preset, 60.0)
        n_all = 1201
        t_all = motion.t0_ns + np.round(np.arange(n_all) * 5e7).astype(np.int64)
        R, p = camera_poses(motion, t_all, cam)
    t_init = time.perf_counter() - t0
    pick = np.linspace(0, n_all - 1, args.frames).astype(int)

    renderer.render(R[0], p[0])  # warm-up (allocations, caches)
    cast = _rate(lambda k: renderer.cast(R[pick[k]], p[pick[k]]), len(pick))
    full = _rate(lambda k: renderer.render(R[pick[k]], p[pick[k]], frame=int(pick[k])), len(pick))

    def with_features(k: int) -> None:
        img = renderer.render(R[pick[k]], p[pick[k]], frame=int(pick[k]))
        cv2.goodFeaturesToTrack(img, maxCorners=1000, qualityLevel=0.01, minDistance=7)

    feats = _rate(with_features, len(pick))
    stages = [("ray cast only", cast), ("full render", full), ("render + goodFeatures", feats)]
    if syn is not None:
        stages.append(("realsense frame + JPEG", _rate(lambda k: syn.frames.make(int(pick[k])), len(pick))))
    load_after = os.getloadavg()[0]
    cores = os.cpu_count() or 1
    print(f"world build {t_world:.2f} s ({len(world)} rectangles, atlas {world.atlas[0].shape}), "
          f"renderer init {t_init:.2f} s")  # fmt: skip
    print(f"{args.preset}, {cam.width}x{cam.height}, {len(pick)} frames over 60 s:")
    print(f"  {'stage':<24}{'fps wall':>10}{'/ 20':>7}{'fps CPU':>10}{'/ 20':>7}")
    for name, (wall, cpu) in stages:
        print(f"  {name:<24}{wall:>10.1f}{wall / TARGET_FPS:>7.2f}{cpu:>10.1f}{cpu / TARGET_FPS:>7.2f}")
    shared = max(load_before, load_after) > 0.5 * cores
    print(
        f"load average {load_before:.1f} -> {load_after:.1f} on {cores} cores"
        + (" (machine shared: these rates are lower bounds)" if shared else "")
    )
    if args.all_frames:
        counts = np.empty(n_all, dtype=int)
        for k in range(n_all):
            img = renderer.render(R[k], p[k], frame=k)
            c = cv2.goodFeaturesToTrack(img, maxCorners=1000, qualityLevel=0.01, minDistance=7)
            counts[k] = 0 if c is None else len(c)
        print(
            f"features per frame, all {n_all} frames: min {counts.min()} (frame {counts.argmin()}), "
            f"median {np.median(counts):g}, max {counts.max()}, frames below 150: {(counts < 150).sum()}"
        )


if __name__ == "__main__":
    main()
