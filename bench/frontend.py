"""Front-end speed: per-stage ms/frame on real EuRoC frames, a rendered 640×480 pan and the
rendered hallway as JPEG files at 640×480 and 1280×720 (decoding included), and the RANSAC
back-ends the front end could use, timed side by side on the same correspondences.

    python bench/frontend.py [--euroc ../shared/data/euroc_v101_micro] [--out DIR]
    python bench/frontend.py --only hallway          # the resolution comparison alone
    python bench/frontend.py --only hallway --realsense 80   # + the realsense preset's first 80 frames

The hallway rows decode each JPEG (``cv2.imread``, the ASL reader's loader) in the timed loop,
on the main thread: ``decode`` is that cost, ``+decode`` the front end plus it (``vimu run``
decodes on a second thread instead, see bench/vio.py). 1280×720 runs with the default
``max_width`` (tracking at 640×360) and at full resolution (``max_width=0``).

Prints tables and, with ``--out``, writes ``frontend_bench.json``. Targets: < 15 ms/frame at
640×480 with ~200 features; 1280×720 no slower than 640×480.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pycolmap
import yaml
from tqdm import tqdm

from vimu.vio.frontend import FrontEnd, FrontEndParams

sys.path.insert(0, str(Path(__file__).resolve().parent))
from jpeg_hallway import DEFAULT_CACHE, jpeg_sequence  # noqa: E402

DEFAULT_EUROC = Path(__file__).resolve().parents[2] / "shared" / "data" / "euroc_v101_micro"
STAGES = ("resize", "normalize", "track", "undistort", "ransac", "detect", "keyframe", "total")
COLUMNS = (*STAGES, "total_p95", "cpu_ms", "decode", "+decode")


def euroc_frames(root: Path):
    cam_dir = root / "mav0" / "cam0"
    cfg = yaml.safe_load((cam_dir / "sensor.yaml").read_text().split("\n", 1)[1])  # skip "%YAML:1.0"
    fx, fy, cx, cy = cfg["intrinsics"]
    w, h = cfg["resolution"]
    cam = SimpleNamespace(
        fx=fx, fy=fy, cx=cx, cy=cy, width=w, height=h, distortion=cfg["distortion_coefficients"]
    )
    rows = [ln.split(",") for ln in (cam_dir / "data.csv").read_text().splitlines() if not ln.startswith("#")]
    return cam, [
        (int(t), cv2.imread(str(cam_dir / "data" / f.strip()), cv2.IMREAD_GRAYSCALE)) for t, f in rows
    ]


def pan_frames(n: int = 100):
    """A blurred random texture panned 2 px and rolled 0.1° per frame: features keep leaving."""
    rng = np.random.default_rng(0)
    tex = np.zeros((900, 1400))
    for sigma, weight in ((1.5, 1.0), (4.0, 2.0)):
        tex += weight * cv2.GaussianBlur(rng.uniform(0, 1, tex.shape), (0, 0), sigma)
    tex = ((tex - tex.min()) / np.ptp(tex) * 255).astype(np.uint8)
    frames = []
    for k in range(n):
        M = cv2.getRotationMatrix2D((320, 240), 0.1 * k, 1.0)
        M[:, 2] += [-150 - 2.0 * k, -200]
        frames.append((k * 50_000_000, cv2.warpAffine(tex, M, (640, 480), flags=cv2.INTER_LINEAR)))
    cam = SimpleNamespace(fx=500.0, fy=500.0, cx=319.5, cy=239.5, width=640, height=480, distortion=())
    return cam, frames


def run_frontend(name: str, cam, frames, params: FrontEndParams | None = None) -> dict:
    """frames: (t_ns, image) pairs, or (t_ns, loader) with ``loader()`` decoding the image
    inside the timed loop."""
    fe = FrontEnd(cam, params or FrontEndParams())
    decode, obs = [], []
    cpu0 = time.process_time()
    for t, img in tqdm(frames, desc=name, leave=False, disable=None):  # no bar when piped
        if callable(img):
            tic = time.perf_counter()
            img = img()
            decode.append((time.perf_counter() - tic) * 1e3)
        obs.append(fe.process(t, img))
    cpu_ms = (time.process_time() - cpu0) / len(frames) * 1e3
    rows = obs[1:]  # the first frame only detects
    out = {s: float(np.mean([o.timing[s] for o in rows])) for s in STAGES}
    out["decode"] = float(np.mean(decode)) if decode else 0.0
    out["+decode"] = out["total"] + out["decode"]
    out["track_size"] = list(fe.track_size)
    # CPU time (all threads) per frame: less sensitive than wall time to other jobs on the machine.
    out["cpu_ms"] = cpu_ms
    out["total_p95"] = float(np.percentile([o.timing["total"] for o in rows], 95))
    out["features_mean"] = float(np.mean([len(o) for o in rows]))
    out["inliers_min"] = int(min(o.n_inliers for o in rows))
    out["keyframes"] = int(sum(o.is_keyframe for o in obs))
    return out


def hallway(cache: Path, duration: float = 10.0) -> dict:
    """The hallway (seed 0) as JPEGs: 640×480, 1280×720 (default max_width), 1280×720 full res."""
    out = {}
    default = FrontEndParams()
    for name, res, params in (
        ("hallway 640x480", "640x480", default),
        ("hallway 1280x720", "1280x720", default),
        ("hallway 720p mw=0", "1280x720", dataclasses.replace(default, max_width=0)),
    ):
        cam = jpeg_sequence(0, duration, res, cache).cameras["cam0"]
        frames = [(int(t), lambda i=i, cam=cam: cam.image(i)) for i, t in enumerate(cam.t_ns)]
        out[name] = run_frontend(name, cam.model, frames, params)
    return out


def realsense(n: int) -> dict:
    """The first ``n`` frames of the ``realsense`` preset (1280×720 JPEGs with blur, noise and
    auto exposure): default ``max_width`` against full resolution, each JPEG decoded in the loop."""
    from vimu.datasets.synth.sequence import SynthConfig, synthesize

    syn = synthesize(SynthConfig(preset="realsense", duration_s=max(3.0, n / 20.0 + 1.0), seed=0))
    cam = syn.sequence.cameras["cam0"]
    files = [syn.frames.encoded(i) for i in tqdm(range(n), desc="render realsense", disable=None)]

    def decoder(data: bytes):
        return lambda: cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)

    frames = [(int(t), decoder(f)) for t, f in zip(cam.t_ns[:n], files, strict=True)]
    default = FrontEndParams()
    return {
        "realsense 1280x720": run_frontend("realsense", cam.model, frames, default),
        "realsense mw=0": run_frontend(
            "realsense", cam.model, frames, dataclasses.replace(default, max_width=0)
        ),
    }


def ransac_table(reps: int = 50) -> dict:
    """Same 200 correspondences (15 % outliers, 0.3 px noise), each estimator timed per call."""
    rng = np.random.default_rng(0)
    n = 200
    X = np.c_[rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(3, 8, n)]
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    Y = X @ R.T + [0.05, 0.01, 0.02]
    f, c = np.array([458.0, 457.0]), np.array([367.0, 248.0])
    uv0 = X[:, :2] / X[:, 2:] * f + c + rng.normal(0, 0.3, (n, 2))
    uv1 = Y[:, :2] / Y[:, 2:] * f + c + rng.normal(0, 0.3, (n, 2))
    uv1[:30] += rng.uniform(5, 30, (30, 2)) * rng.choice([-1, 1], (30, 2))
    K = np.array([[f[0], 0, c[0]], [0, f[1], c[1]], [0, 0, 1]])
    cam = pycolmap.Camera(model="PINHOLE", width=752, height=480, params=[f[0], f[1], c[0], c[1]])
    opt = pycolmap.RANSACOptions()
    opt.max_error = 1.0
    matches = np.c_[np.arange(n), np.arange(n)]
    calls = {
        "cv2.findFundamentalMat FM_RANSAC": lambda: cv2.findFundamentalMat(
            uv0, uv1, cv2.FM_RANSAC, 1.0, 0.99
        ),
        "cv2.findHomography RANSAC": lambda: cv2.findHomography(uv0, uv1, cv2.RANSAC, 2.0),
        "cv2.findEssentialMat RANSAC": lambda: cv2.findEssentialMat(uv0, uv1, K, cv2.RANSAC, 0.99, 1.0),
        "pycolmap.estimate_fundamental_matrix": lambda: pycolmap.estimate_fundamental_matrix(uv0, uv1, opt),
        "pycolmap.estimate_essential_matrix": lambda: pycolmap.estimate_essential_matrix(
            uv0, uv1, cam, cam, opt
        ),
        "pycolmap.estimate_calibrated_two_view_geometry": lambda: (
            pycolmap.estimate_calibrated_two_view_geometry(cam, uv0, cam, uv1, matches=matches)
        ),
    }
    out = {}
    for name, call in calls.items():
        call()
        t0 = time.perf_counter()
        for _ in range(reps):
            call()
        out[name] = (time.perf_counter() - t0) / reps * 1e3
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--euroc", type=Path, default=DEFAULT_EUROC)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--only", choices=["hallway"], help="only the hallway resolution comparison")
    ap.add_argument("--frames-cache", type=Path, default=DEFAULT_CACHE, help="rendered JPEG frames")
    ap.add_argument("--realsense", type=int, default=0, metavar="N", help="also N realsense-preset frames")
    args = ap.parse_args()
    results = {"opencv_threads": cv2.getNumThreads(), "load_average": os.getloadavg(), "frontend": {}}
    if args.only is None:
        results["frontend"]["pan 640x480"] = run_frontend("pan 640x480", *pan_frames())
        if (args.euroc / "mav0" / "cam0").exists():
            results["frontend"]["EuRoC 752x480"] = run_frontend("EuRoC 752x480", *euroc_frames(args.euroc))
    results["frontend"].update(hallway(args.frames_cache))
    if args.realsense:
        results["frontend"].update(realsense(args.realsense))
    print(
        f"front end, ms/frame (mean; OpenCV threads: {results['opencv_threads']}; "
        f"load average {results['load_average'][0]:.1f} on {os.cpu_count()} CPUs)"
    )
    print(f"{'sequence':18s}" + "".join(f"{s:>10s}" for s in COLUMNS) + "  features  kf")
    for name, r in results["frontend"].items():
        cols = "".join(f"{r[s]:10.2f}" for s in COLUMNS)
        print(f"{name:18s}{cols}  {r['features_mean']:8.0f}  {r['keyframes']:3d}")
    if args.only:
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "frontend_bench.json").write_text(json.dumps(results, indent=2))
        return
    results["ransac_ms_per_call"] = ransac_table()
    base = results["ransac_ms_per_call"]["cv2.findFundamentalMat FM_RANSAC"]
    print("\nRANSAC on 200 correspondences, ms/call (ratio to cv2 F)")
    for name, ms in results["ransac_ms_per_call"].items():
        print(f"  {name:48s} {ms:8.3f}  ×{ms / base:5.1f}")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "frontend_bench.json").write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
