"""``vimu run CONFIG.yaml --out DIR``: VIO (or IMU-only dead reckoning) with the configured IMU source."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run",
        description=(
            "Load the dataset named in CONFIG.yaml, build the IMU source (single: IMU, or virtual: "
            "[IMU, ...]) with its noise model, and run monocular VIO (GTSAM fixed-lag smoother); "
            "datasets without the configured camera run IMU-only dead reckoning. Writes "
            "trajectory.tum (body poses), trajectory_src.tum, timing.json, run.json and "
            "config.resolved.yaml to DIR."
        ),
    )
    p.add_argument("config", metavar="CONFIG.yaml", help="run configuration (see docs/vio.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a setting, e.g. --set backend.lag_s=5 --set 'imu_source={single: imu1}'",
    )
    p.add_argument(
        "--skip-bad-frames",
        action="store_true",
        help="drop camera frames that cannot be decoded instead of stopping (counted; run.json "
        "stats.frames_skipped); the same as --set run.skip_bad_frames=true",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--strict",
        action="store_true",
        help="exit 3 when the camera did not constrain the run (vision status degraded or imu_only)",
    )
    p.set_defaults(run=run)


def _announce(source) -> None:
    print(f"IMU source: {source.description}")
    print(f"noise: {source.noise_origin}")


def run(args: argparse.Namespace) -> int:
    from vimu.runs import RUN_FILE, run_configuration
    from vimu.terminal import print_warnings
    from vimu.vio.config import load

    config = load(args.config, args.set + (["run.skip_bad_frames=true"] if args.skip_bad_frames else []))
    done = run_configuration(config, args.out, progress=not args.no_progress, on_source=_announce)
    result, t = done.result, done.result.timing
    print_warnings(done.warnings, pointer=f"(see {RUN_FILE})")
    rtf = t.get("realtime_factor_vio") or t.get("realtime_factor_total")
    print(
        f"{result.mode}: {len(result.trajectory)} poses over {t['sequence_s']:.1f} s in {t['total_s']:.1f} s "
        f"(real-time factor {rtf:.2f}); wrote {done.directory}/trajectory.tum"
    )
    skipped = result.stats.get("frames_skipped")
    if skipped and skipped["count"]:
        first = skipped["frames"][0]
        print(
            f"skipped {skipped['count']} undecodable frames (first: frame {first['frame']}, {first['error']})"
        )
    if result.vision is None:
        print(f"vision: imu_only; no camera {config.camera!r} in the dataset: IMU-only dead reckoning")
    else:
        print(result.vision.summary())
    if args.strict and (result.vision is None or result.vision.status != "vio"):
        return 3
    return 0
