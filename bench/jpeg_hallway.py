"""The synthetic hallway at a chosen resolution, as JPEG files read back from disk.

A real camera recording reaches the front end as compressed files, and decoding them is part
of the per-frame cost (``decode`` in bench/frontend.py: a 1280×720 JPEG ~3× a 640×480 one). The
benchmarks therefore render the hallway once per (seed, duration, resolution), write the frames
as grayscale JPEGs into a cache folder (an interrupted render resumes), and run on a
``Sequence`` whose camera decodes them with the ASL reader's loader (``cv2.imread``),
exactly as ``vimu run`` on a recording does.

Resolutions: 640×480 is the hallway's own camera (``realsense_color_camera``); 1280×720 is a
RealSense D435i-class colour camera at 720p (fx ≈ 910 px, ~70° horizontal field of view, the
same lens distortion in normalized coordinates and the same mounting).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from vimu.core.sequence import CameraModel, CameraStream, Sequence
from vimu.datasets.euroc import PngFolderLoader
from vimu.datasets.synth.render import Renderer
from vimu.datasets.synth.sequence import SynthConfig, synthesize

DEFAULT_CACHE = Path("/tmp/vimu-bench-frames")
RESOLUTIONS = {"640x480": (640, 480), "1280x720": (1280, 720)}


def camera_at(base: CameraModel, width: int, height: int) -> CameraModel:
    """``base`` (the hallway's 640×480 camera) at ``width × height``; 720p: D435i-like intrinsics."""
    if (width, height) == (base.width, base.height):
        return base
    if (width, height) != (1280, 720):
        raise ValueError(f"no camera defined for {width}x{height}")
    return dataclasses.replace(base, fx=910.8, fy=911.2, cx=641.3, cy=362.6, width=width, height=height)


def jpeg_sequence(
    seed: int,
    duration_s: float,
    resolution: str,
    cache: Path = DEFAULT_CACHE,
    quality: int = 90,
    progress: bool = True,
) -> Sequence:
    """The hallway (``SynthConfig(duration_s, seed)``) with its camera at ``resolution``, frames
    as JPEG files under ``cache`` (rendered on first use), decoded on each access."""
    width, height = RESOLUTIONS[resolution]
    syn = synthesize(SynthConfig(duration_s=duration_s, seed=seed))
    seq = syn.sequence
    stream = seq.cameras["cam0"]
    camera = camera_at(stream.model, width, height)
    folder = Path(cache) / f"hallway_seed{seed}_{duration_s:g}s_{resolution}_q{quality}"
    paths = [folder / f"{t}.jpg" for t in stream.t_ns.tolist()]
    if not all(p.exists() for p in paths):
        folder.mkdir(parents=True, exist_ok=True)
        frames = syn.frames
        renderer = Renderer(syn.world, camera, noise_sigma=syn.settings["pixel_noise"], seed=seed)
        for i, path in enumerate(tqdm(paths, desc=f"render {resolution}", disable=not progress)):
            if path.exists():  # an interrupted render resumes
                continue
            image = renderer.render(frames.R_world_cam[i], frames.p_world_cam[i], frame=i)
            tmp = path.with_suffix(".tmp.jpg")
            cv2.imwrite(str(tmp), image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            tmp.replace(path)  # a run stopped mid-write leaves no truncated frame behind
    cam = CameraStream("cam0", stream.t_ns, PngFolderLoader(paths), camera, stream.topic)
    return dataclasses.replace(seq, cameras={"cam0": cam})


def decode_ms(seq: Sequence, n: int = 50) -> float:
    """Mean ms to decode one of the first ``n`` frames of ``seq``'s cam0."""
    cam = seq.cameras["cam0"]
    t0 = time.perf_counter()
    for i in range(min(n, len(cam))):
        cam.image(i)
    return (time.perf_counter() - t0) / min(n, len(cam)) * 1e3


if __name__ == "__main__":  # render the caches: python bench/jpeg_hallway.py
    for res in RESOLUTIONS:
        s = jpeg_sequence(0, 60.0, res)
        print(res, f"decode {decode_ms(s):.2f} ms/frame", np.shape(s.cameras["cam0"].image(0)))
