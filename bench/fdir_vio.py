"""VIO through an IMU failure: synthetic hallway, imu2's gyro bias stepping 0.05 rad/s at 30 s.

    python bench/fdir_vio.py [--out runs/fdir_vio] [--duration 60] [--seed 0] [--channel gz]

Renders the hallway (as ``vimu demo``), then runs the virtual IMU over imu1..imu5 three times on
the same images: fault-free, with the fault and no FDIR, with the fault and ``fdir: true``; prints
the ATE of each (evo, SE3) and the ratios to the fault-free run, and the FDIR events.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import yaml

from vimu.datasets.synth.sequence import SynthConfig, write_synthetic
from vimu.eval import evaluate_runs
from vimu.fusion.faults import inject, parse_fault
from vimu.runs import load_sequence, run_configuration
from vimu.vio.config import load

IMUS = ["imu1", "imu2", "imu3", "imu4", "imu5"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/fdir_vio"))
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--channel", default="gz")
    ap.add_argument("--only", default=None, help="run only this configuration (e.g. 'fault, FDIR')")
    ap.add_argument("--data", type=Path, default=None, help="an already rendered hallway (default OUT/data)")
    args = ap.parse_args()
    data = args.data or args.out / "data"
    if not (data / "mav0").exists():
        write_synthetic(SynthConfig(preset="hallway", duration_s=args.duration, seed=args.seed), data)
    spec = parse_fault(f"imu2:bias:{args.channel}:0.05@30")
    runs = {
        "fault-free": ({"virtual": IMUS}, False),
        "fault, no FDIR": ({"virtual": IMUS}, True),
        "fault, FDIR": ({"virtual": {"imus": IMUS, "fdir": True}}, True),
    }
    dirs, seq = [], None
    (args.out / "configs").mkdir(parents=True, exist_ok=True)
    for name, (source, faulty) in runs.items():
        if args.only and name != args.only:
            continue
        raw = {
            "name": name,
            "dataset": {"path": str(data.resolve()), "format": "asl", "camera": "cam0"},
            "imu_source": source,
            "noise": "calibration",
        }
        path = args.out / "configs" / (name.replace(" ", "_").replace(",", "") + ".yaml")
        path.write_text(yaml.safe_dump(raw, sort_keys=False))
        config = load(path)
        seq = seq or load_sequence(config)
        use = seq
        if faulty:
            imus, truth = inject(seq.imus, [spec])
            use = dataclasses.replace(seq, imus=imus)
        done = run_configuration(config, args.out / "runs" / path.stem, seq=use)
        dirs.append(done.directory)
        fd = done.source.details.get("fdir")
        if fd:
            events = [(e["t_ns"], e["imu"], e["sensor"]) for e in fd["events"]]
            print(f"{name}: FDIR events {json.dumps(events)}")
    gt = data / "mav0" / "state_groundtruth_estimate0" / "groundtruth_tum.txt"
    # SE(3), as docs/fdir.md's table: the comparison is of the fault's effect, all six DoF.
    report = evaluate_runs(str(gt), [str(d) for d in dirs], str(args.out / "report"), align="se3")
    print(report.table)
    metrics = json.loads(Path(report.files.metrics_json).read_text())
    print(json.dumps(metrics, indent=1)[:3000])


if __name__ == "__main__":
    main()
