"""Kalibr ``kalibr_imu_chain.yaml`` + ``camchain-imucam.yaml`` (vimu, OpenVINS, Basalt's import).

``imu0`` is the exported IMU source and the reference (``T_i_b`` identity, model ``calibrated``:
its samples are already corrected); ``T_cam_imu`` maps imu0 points into the camera. Densities
are continuous (Kalibr's convention, as vimu's).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from vimu.datasets.camchain import camera_entry
from vimu.datasets.export.common import IMAGE_TOPIC, IMU_TOPIC, TargetInput

IMU_CHAIN = "kalibr_imu_chain.yaml"
CAMCHAIN = "camchain-imucam.yaml"


def imu_chain_doc(t: TargetInput) -> dict:
    n = t.noise
    return {
        "imu0": {
            "T_i_b": np.eye(4).tolist(),
            "accelerometer_noise_density": float(n.accel_white),
            "accelerometer_random_walk": float(n.accel_walk),
            "gyroscope_noise_density": float(n.gyro_white),
            "gyroscope_random_walk": float(n.gyro_walk),
            "model": "calibrated",
            "rostopic": IMU_TOPIC,
            "time_offset": 0.0,
            "update_rate": float(t.rate_hz),
        }
    }


def camchain_doc(t: TargetInput, *, none_as_radtan: bool = False) -> dict:
    entry = camera_entry(t.camera, offset_cam_imu_s=0.0, topic=IMAGE_TOPIC)
    if none_as_radtan and entry["distortion_model"] == "none":
        # OpenVINS knows radtan and equidistant only; zero radtan is the same camera.
        entry["distortion_model"], entry["distortion_coeffs"] = "radtan", [0.0, 0.0, 0.0, 0.0]
    return {"cam0": entry}


def _dump(path: Path, doc: dict, header: str) -> Path:
    path.write_text(f"# {header}\n" + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return path


def write(folder: Path, t: TargetInput, *, imu_name: str = IMU_CHAIN, cam_name: str = CAMCHAIN,
          none_as_radtan: bool = False) -> list[Path]:  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    note = t.provenance()
    return [
        _dump(folder / imu_name, imu_chain_doc(t), f"Kalibr IMU chain written by vimu export. {note}"),
        _dump(folder / cam_name, camchain_doc(t, none_as_radtan=none_as_radtan), f"Kalibr camchain. {note}"),
    ]
