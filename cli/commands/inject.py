"""``vimu inject``: faults injected into a recorded IMU CSV, with a truth JSON of what was done."""

from __future__ import annotations

from pathlib import Path

from vimu.datasets.fault_truth import write_json
from vimu.datasets.imu_csv import read_imu_csv, write_imu_csv
from vimu.fusion.faults import KINDS, inject, parse_fault


def register(sub) -> None:
    p = sub.add_parser(
        "inject",
        help="inject faults (bias, ramp, stuck, spikes, noise, scale, saturation, dropout) into an IMU CSV",
        description="SPEC is IMU:KIND:CHANNELS:MAGNITUDE@START[-END], e.g. imu3:bias:gx:0.05@20 (SI units, "
        "seconds from the file's first sample). IMU must be the input's file stem. Kinds: "
        + ", ".join(KINDS),
    )
    p.add_argument("--fault", action="append", required=True, metavar="SPEC", help="a fault (repeatable)")
    p.add_argument("--out", required=True, type=Path, help="output CSV (same columns)")
    p.add_argument("--truth", type=Path, default=None, help="truth JSON (default OUT with .faults.json)")
    p.add_argument("--seed", type=int, default=0, help="seed for spikes and noise bursts")
    p.add_argument("csv", type=Path, metavar="IN.csv")
    p.set_defaults(run=run)


def run(args) -> int:
    samples = read_imu_csv(args.csv, clean=False)  # rows kept as recorded: only the faults change
    faults = [parse_fault(s) for s in args.fault]
    streams, truth = inject({samples.name: samples}, faults, args.seed)
    write_imu_csv(args.out, streams[samples.name])
    truth["input"], truth["output"] = str(args.csv), str(args.out)
    truth_path = args.truth or args.out.with_suffix(".faults.json")
    write_json(truth_path, truth)
    for f in truth["faults"]:
        end = "end" if f["end_s"] is None else f"{f['end_s']:g} s"
        print(
            f"{f['imu']}: {f['kind']} on {','.join(f['channels'])} magnitude {f['magnitude']:g} from "
            f"{f['start_s']:g} s to {end} ({f['samples_affected']} samples)"
        )
    print(f"wrote {args.out} and {truth_path}")
    return 0
