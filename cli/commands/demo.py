"""``vimu demo``: the synthetic hallway end to end — one IMU against the 5-IMU virtual IMU.

1. render the synthetic hallway (``vimu.datasets.synth``) into ``OUT/data`` (EuRoC/ASL +
   Kalibr chain + TUM ground truth);
2. write one run configuration per IMU source to ``OUT/configs`` (re-run any of them with
   ``vimu run``) and run VIO with each on the same images into ``OUT/runs``;
3. evaluate both against the ground truth (``vimu eval``: position + yaw aligned ATE, RPE) into
   ``OUT/report`` and print the comparison table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from vimu.core.errors import VimuError

DEMO_IMUS = ["imu1", "imu2", "imu3", "imu4", "imu5"]
DEMO_SINGLE = "imu3"  # the middle of the column: the fairest single IMU


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        description=(
            "Render the synthetic hallway (60 s at 20 Hz, five simulated MEMS IMUs), run VIO with "
            f"{DEMO_SINGLE} alone and with the virtual IMU over {', '.join(DEMO_IMUS)} on the same images, "
            "evaluate both against the exact ground truth and print the comparison table."
        ),
    )
    p.add_argument(
        "--out", default="vimu-demo", metavar="DIR", help="new output folder (default ./vimu-demo)"
    )
    p.add_argument(
        "--duration", type=float, default=60.0, metavar="S", help="sequence length, s (default 60)"
    )
    p.add_argument("--seed", type=int, default=0, metavar="K", help="seed of world, IMU and pixel noise")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def demo_configs(data: Path, duration_s: float | None = None) -> dict[str, dict]:
    """The two run configurations of the demo, by run name."""
    common = {
        "dataset": {"path": str(data), "format": "asl", "camera": "cam0"},
        "noise": "calibration",
        "run": {"duration_s": duration_s},
    }
    return {
        DEMO_SINGLE: {"name": DEMO_SINGLE, "imu_source": {"single": DEMO_SINGLE}, **common},
        "virtual": {"name": "virtual(5 IMUs)", "imu_source": {"virtual": DEMO_IMUS}, **common},
    }


def _announce(source) -> None:
    from vimu.terminal import paragraph

    print(paragraph(f"[2/3] VIO with {source.description}; noise: {source.noise_origin}", indent="      "))


def run(args: argparse.Namespace) -> int:
    from vimu.datasets.synth.sequence import SynthConfig, write_synthetic
    from vimu.eval import evaluate_runs
    from vimu.eval.synth_plot import plot_floorplan
    from vimu.runs import RUN_FILE, load_sequence, run_configuration
    from vimu.terminal import print_warnings
    from vimu.vio.config import load

    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise VimuError("output folder exists and is not empty; choose a new one", source=out)
    progress = not args.no_progress
    data = out / "data"
    print(f"[1/3] rendering the synthetic hallway ({args.duration:g} s, seed {args.seed}) into {data}")
    write_synthetic(
        SynthConfig(preset="hallway", duration_s=args.duration, seed=args.seed),
        data,
        progress=progress,
        floorplan=plot_floorplan,
    )

    (out / "configs").mkdir(parents=True, exist_ok=True)
    run_dirs = []
    seq = None
    for name, raw in demo_configs(data.resolve()).items():
        path = out / "configs" / f"{name}.yaml"
        path.write_text(yaml.safe_dump(raw, sort_keys=False))
        config = load(path)
        seq = seq or load_sequence(config, progress=progress)
        done = run_configuration(config, out / "runs" / name, seq=seq, progress=progress, on_source=_announce)
        print_warnings(done.warnings, pointer=f"(see {RUN_FILE})")
        run_dirs.append(done.directory)

    print("[3/3] evaluating against the ground truth")
    gt = data / "mav0" / "state_groundtruth_estimate0" / "groundtruth_tum.txt"
    report = evaluate_runs(str(gt), [str(d) for d in run_dirs], str(out / "report"), progress=progress)
    print(report.table)
    print(f"report: {report.files.report_html}  (metrics: {report.files.metrics_json})")
    print(f"re-run one configuration: vimu run {out / 'configs' / 'virtual.yaml'} --out RUN_DIR")
    return 0
