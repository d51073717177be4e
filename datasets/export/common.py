"""What every target writer receives: the exported camera in the source's frame, the IMU noise, topics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vimu.core.sequence import CameraModel
from vimu.core.types import NoiseDensities

IMU_TOPIC = "/imu0"
IMAGE_TOPIC = "/cam0/image_raw"
INFO_TOPIC = "/cam0/camera_info"
GT_TOPIC = "/ground_truth"


@dataclass(frozen=True)
class TargetInput:
    """One export, as the per-estimator writers see it.

    camera: cam0's model with ``R_body_cam``/``p_body_cam`` = ``T_imu0_cam`` (the exported body is
    the IMU source's frame, ``imu0``). frame_t_ns: (n,) int64 ns, cam0's stamps on the IMU clock.
    noise: continuous densities, already times ``inflation``. rate_hz: the IMU's rate, Hz.
    noise_origin: how the source's noise model was obtained (stated in every file).
    """

    camera: CameraModel
    frame_t_ns: np.ndarray
    noise: NoiseDensities
    rate_hz: float
    inflation: float
    noise_origin: str
    source: str

    @property
    def camera_rate_hz(self) -> float:
        return float(1e9 / np.median(np.diff(self.frame_t_ns))) if len(self.frame_t_ns) > 1 else 0.0

    @property
    def T_imu_cam(self) -> np.ndarray:
        """(4, 4) camera → IMU (the exported body)."""
        return self.camera.T_body_cam

    def provenance(self) -> str:
        return (
            f"IMU source {self.source}; noise {self.noise_origin}, inflation {self.inflation:g} applied; "
            "time offsets already applied to the stamps"
        )
