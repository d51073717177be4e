"""``vimu export CONFIG.yaml --out DIR``: the run config's IMU source as the only IMU of a dataset,
with calibration and configs for single-IMU estimators (see docs/export.md)."""

from __future__ import annotations

import argparse

from vimu.datasets import EXPORT_FORMATS, EXPORT_TARGETS

# The loader, the IMU source and the writers are imported where they run: `vimu export --help`
# needs none of them (they bring numpy and scipy, ~0.5 s).


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export",
        help="write a dataset whose imu0 is the configured IMU source (virtual or single), with "
        "configs for OpenVINS, VINS-Fusion, Kimera-VIO, ORB-SLAM3 and Basalt",
        description=(
            "Load the dataset of CONFIG.yaml, build its imu_source with its noise model, and write a "
            "dataset with that source as its only IMU (imu0, the body frame), the camera re-expressed "
            "in it, the ground truth, Kalibr YAMLs, one config folder per estimator, a vimu run config "
            "and a README saying how to run each."
        ),
    )
    p.add_argument("config", metavar="CONFIG.yaml", help="run configuration (dataset, imu_source, noise)")
    p.add_argument("--out", required=True, metavar="DIR", help="new (or empty) output folder")
    p.add_argument("--format", default="asl", choices=EXPORT_FORMATS, help="data container (default asl)")
    p.add_argument(
        "--for",
        dest="targets",
        default=",".join(EXPORT_TARGETS),
        metavar="LIST",
        help=f"comma-separated estimators (default all: {','.join(EXPORT_TARGETS)})",
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a setting")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from vimu.core.errors import VimuError
    from vimu.datasets.export import ExportImu, check_format, check_output, check_targets, export
    from vimu.runs import build_source, load_sequence
    from vimu.vio.config import load

    targets = check_targets(args.targets.split(","))
    check_output(args.out)
    check_format(args.format)
    config = load(args.config, args.set)
    seq = load_sequence(config, progress=not args.no_progress)
    try:
        source = build_source(seq, config)
    except VimuError as err:  # name the config's field: the source (or its noise) cannot be built
        field = "noise" if err.field == "noise" else "imu_source"
        raise VimuError(err.message, source=args.config, field=field) from None
    imu = ExportImu(
        source.name, source.description, source.samples, source.R_body_src, source.p_body_src,
        source.noise, source.noise_origin, config.backend.noise_inflation,
    )  # fmt: skip
    camera = config.camera if config.camera in seq.cameras else None
    result = export(
        seq, imu, args.out, fmt=args.format, targets=targets if camera else (), camera=camera,
        run_config=config.resolved, progress=not args.no_progress,
    )  # fmt: skip
    s = result.summary
    print(f"IMU source: {source.description}; noise: {source.noise_origin}")
    print(
        f"wrote {result.out}: {s['samples']} IMU samples, {s['frames']} frames ({s['format']}), "
        f"configs for {', '.join(s['targets']) or 'no estimator'}; see {result.out}/README.md"
    )
    return 0
