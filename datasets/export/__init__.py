"""``vimu export``: a dataset whose only IMU, ``imu0``, is any IMU source, with calibration and
configs for single-IMU estimators (OpenVINS, VINS-Fusion, Kimera-VIO, ORB-SLAM3, Basalt).

The exported body frame is the source's frame: ``imu0`` has the identity pose, the camera's
extrinsics become ``T_imu0_cam = T_src_body ∘ T_body_cam``, ground truth of vimu's body becomes
``T_world_imu0 = T_world_body ∘ T_body_src`` (ground truth of another frame, e.g. Tango's device,
is kept as it is and said so), and every stamp is on the IMU clock (the camera's time offset
added). The noise written is the source's continuous densities times the stated inflation,
converted per target (``vimu.datasets.export.noise``).

Layout of ``out``::

    mav0/ | dataset.bag | dataset_ros2/ | dso/     the data, per ``fmt``
    kalibr_imu_chain.yaml, camchain-imucam.yaml   Kalibr (vimu reads them too)
    groundtruth.tum                               ground truth (TUM, exact ns)
    openvins/ vins-fusion/ kimera/ orbslam3/ basalt/   one folder per target
    vimu_run.yaml                                 a `vimu run` config for the export ({single: imu0})
    export.json, README.md                        what was written, and how to run each estimator
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
import yaml

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraStream, Sequence
from vimu.core.types import ImuCalibration, ImuSamples, NoiseDensities
from vimu.datasets import EXPORT_FORMATS, EXPORT_TARGETS
from vimu.datasets.export import basalt, kalibr, kimera, openvins, orbslam3, vins_fusion
from vimu.datasets.export.common import GT_TOPIC, IMAGE_TOPIC, IMU_TOPIC, INFO_TOPIC, TargetInput
from vimu.datasets.export.readme import readme
from vimu.datasets.tum import write_tum

FORMATS = EXPORT_FORMATS
#: target name → (folder, writer); the folder is named after the target
TARGETS: dict[str, tuple[str, Callable[[Path, TargetInput], list[Path]]]] = {
    name: (name, writer)
    for name, writer in zip(
        EXPORT_TARGETS,
        (openvins.write, vins_fusion.write, kimera.write, orbslam3.write, basalt.write),
        strict=True,
    )
}
BODY = "imu0"


@dataclass(frozen=True)
class ExportImu:
    """The IMU source to export (what ``vimu.vio.imu_source.ImuSource`` carries, as plain data).

    samples: stamps (n,) int64 ns on the body clock, gyro (n, 3) rad/s, accel (n, 3) m/s², in the
    source frame. R_body_src: (3, 3) source → body; p_body_src: (3,) m, the source origin in the
    body. noise: continuous densities as estimated; inflation: the factor applied on export.
    """

    name: str
    description: str
    samples: ImuSamples
    R_body_src: np.ndarray
    p_body_src: np.ndarray
    noise: NoiseDensities
    noise_origin: str
    inflation: float = 1.0

    @property
    def rate_hz(self) -> float:
        if len(self.samples) < 2:
            raise VimuError("fewer than 2 samples", source=self.name, field="imu_source")
        return float(1e9 / np.median(np.diff(self.samples.t_ns)))

    @property
    def exported_noise(self) -> NoiseDensities:
        k = float(self.inflation)
        n = self.noise
        return NoiseDensities(n.gyro_white * k, n.gyro_walk * k, n.accel_white * k, n.accel_walk * k)


@dataclass
class ExportResult:
    out: Path
    sequence: Sequence
    files: dict[str, list[str]]
    summary: dict


def check_targets(targets: Iterable[str], *, field: str = "--for") -> tuple[str, ...]:
    chosen = tuple(t.strip().lower() for t in targets if t.strip())
    unknown = [t for t in chosen if t not in TARGETS]
    if unknown:
        raise VimuError(f"unknown target {unknown[0]!r} (known: {', '.join(TARGETS)})", field=field)
    return chosen


def check_output(out: str | PathLike, *, field: str = "--out") -> Path:
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise VimuError("output folder exists and is not empty; choose a new one", source=out, field=field)
    return out


def check_format(fmt: str, *, field: str = "--format") -> str:
    if fmt not in FORMATS:
        raise VimuError(f"unknown format {fmt!r} (known: {', '.join(FORMATS)})", field=field)
    return fmt


def exported_sequence(seq: Sequence, imu: ExportImu, camera: str | None) -> Sequence:
    """``seq`` as seen from the source: ``imu0`` = the source (the body), ``cam0`` = ``camera``."""
    R_src_body = np.asarray(imu.R_body_src, dtype=float).T
    p_body_src = np.asarray(imu.p_body_src, dtype=float)
    samples = dataclasses.replace(imu.samples, name=BODY, frame=BODY, cleaning=None)
    calib = ImuCalibration(
        BODY, np.eye(3), np.zeros(3), noise=imu.exported_noise, rate_hz=imu.rate_hz, topic=IMU_TOPIC
    )
    out = Sequence(
        imus={BODY: samples},
        calibrations={BODY: calib},
        metadata={
            "exported_by": "vimu export",
            "imu_source": imu.name,
            "imu_source_description": imu.description,
            "noise_origin": imu.noise_origin,
            "noise_inflation": float(imu.inflation),
            "R_body_imu0": imu.R_body_src.tolist(),
            "p_body_imu0": p_body_src.tolist(),
        },
    )
    if camera is not None:
        model = seq.require_camera_model(camera)
        cam = seq.cameras[camera]
        in_src = dataclasses.replace(
            model,
            R_body_cam=R_src_body @ model.R_body_cam,
            p_body_cam=R_src_body @ (model.p_body_cam - p_body_src),
        )
        shift = np.int64(round(cam.time_offset_s * 1e9))  # t_imu = t_cam + offset
        out.cameras["cam0"] = CameraStream("cam0", cam.t_ns + shift, cam.images, in_src, IMAGE_TOPIC, 0.0)
        out.metadata["camera"] = {"from": camera, "time_offset_applied_s": float(cam.time_offset_s)}
    gt = seq.ground_truth
    if gt is not None:
        if gt.body == "body":
            out.ground_truth = gt.then(imu.R_body_src, p_body_src, BODY)
            out.metadata["ground_truth"] = (
                f"{BODY} in {gt.world} (the body's ground truth moved to the source)"
            )
        else:
            out.ground_truth = gt
            out.metadata["ground_truth"] = (
                f"{gt.body} in {gt.world}, as recorded: its pose relative to the body is not known here"
            )
    return out


def _write_data(exp: Sequence, out: Path, fmt: str, progress: bool) -> tuple[str, list[Path]]:
    if fmt == "asl":
        from vimu.datasets.euroc import write_asl

        mav0 = write_asl(exp, out, progress=progress, link_images=True)
        return ".", [mav0]
    if fmt == "dso":
        from vimu.datasets.dso import write_dso

        return "dso", [write_dso(exp, out / "dso", progress=progress)]
    from vimu.datasets.rosbag import CameraTopics, TopicMap, write_bag

    topics = TopicMap(
        cameras={"cam0": CameraTopics(IMAGE_TOPIC, INFO_TOPIC)}, imus={BODY: IMU_TOPIC}, ground_truth=GT_TOPIC
    )
    if fmt == "bag":
        return "dataset.bag", [write_bag(exp, out / "dataset.bag", ros=1, topics=topics, progress=progress)]
    return "dataset_ros2", [write_bag(exp, out / "dataset_ros2", ros=2, topics=topics, progress=progress)]


def export(
    seq: Sequence,
    imu: ExportImu,
    out: str | PathLike,
    *,
    fmt: str = "asl",
    targets: Iterable[str] = tuple(TARGETS),
    camera: str | None = "cam0",
    run_config: dict | None = None,
    progress: bool = True,
) -> ExportResult:
    """Write the export of ``seq`` with ``imu`` as ``imu0`` to ``out`` (layout in the module docstring).

    camera: the camera to export as ``cam0`` (None: IMU only, no estimator configs).
    run_config: the resolved run configuration it came from; its front-end and back-end settings
    go to ``vimu_run.yaml`` (``noise_inflation`` 1: the inflation is in the written densities).
    """
    out = check_output(out)
    fmt = check_format(fmt)
    targets = check_targets(targets)
    if camera is not None and camera not in seq.cameras:
        raise VimuError(
            f"no camera {camera!r}; the dataset has {', '.join(seq.cameras) or 'none'}",
            field="dataset.camera",
        )
    if targets and camera is None:
        raise VimuError("the estimators need a camera; the dataset has none", field="--for")
    exp = exported_sequence(seq, imu, camera)
    out.mkdir(parents=True, exist_ok=True)
    data_path, data_files = _write_data(exp, out, fmt, progress)
    files: dict[str, list[str]] = {"data": [str(p.relative_to(out)) for p in data_files]}
    t_input = None
    if camera is not None:
        cam = exp.cameras["cam0"]
        t_input = TargetInput(
            camera=cam.model,
            frame_t_ns=cam.t_ns,
            noise=imu.exported_noise,
            rate_hz=imu.rate_hz,
            inflation=float(imu.inflation),
            noise_origin=imu.noise_origin,
            source=imu.name,
        )
        files["kalibr"] = [str(p.relative_to(out)) for p in kalibr.write(out, t_input)]
        for name in targets:
            folder, writer = TARGETS[name]
            files[name] = [str(p.relative_to(out)) for p in writer(out / folder, t_input)]
    if exp.ground_truth is not None:
        write_tum(out / "groundtruth.tum", exp.ground_truth)
        files["ground_truth"] = ["groundtruth.tum"]
    vimu_config = _vimu_run_config(data_path, fmt, run_config)
    (out / "vimu_run.yaml").write_text(
        "# vimu run vimu_run.yaml --out RUN: the exported source as imu0 (its densities already inflated)\n"
        + yaml.safe_dump(vimu_config, sort_keys=False)
    )
    noise = imu.exported_noise
    summary = {
        "imu_source": imu.name,
        "description": imu.description,
        "samples": len(imu.samples),
        "rate_hz": round(imu.rate_hz, 6),
        "noise_origin": imu.noise_origin,
        "noise_inflation": float(imu.inflation),
        "noise_written": dataclasses.asdict(noise),
        "noise_estimated": dataclasses.asdict(imu.noise),
        "R_body_imu0": np.asarray(imu.R_body_src).tolist(),
        "p_body_imu0": np.asarray(imu.p_body_src).tolist(),
        "format": fmt,
        "frames": len(exp.cameras["cam0"]) if camera is not None else 0,
        "ground_truth": exp.metadata.get("ground_truth"),
        "targets": list(targets),
        "files": files,
    }
    (out / "export.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "README.md").write_text(readme(summary, t_input, data_path))
    return ExportResult(out, exp, files, summary)


def _vimu_run_config(data_path: str, fmt: str, run_config: dict | None) -> dict:
    doc: dict = {
        "name": "exported imu0",
        "dataset": {"path": data_path, "format": {"ros2": "bag"}.get(fmt, fmt), "camera": "cam0"},
        "imu_source": {"single": BODY},
        "noise": "calibration",
    }
    if run_config:
        for key in ("init", "run", "frontend"):
            if run_config.get(key):
                doc[key] = run_config[key]
        doc["backend"] = {**(run_config.get("backend") or {}), "noise_inflation": 1.0}
    return doc
