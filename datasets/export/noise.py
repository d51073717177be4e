"""IMU noise as each estimator wants it, from vimu's continuous-time densities.

vimu (CONVENTIONS: noise) keeps white noise N and bias random walk K as continuous densities.
Per estimator (from each project's sources, where the values enter the propagation):

- Kalibr / OpenVINS (``*_noise_density``, ``*_random_walk``): continuous; written N, K.
- Kimera-VIO (the same keys): continuous, GTSAM takes the squares; written N, K.
- ORB-SLAM3 (``IMU.NoiseGyro/Acc``, ``IMU.GyroWalk/AccWalk``): continuous, it discretizes with
  ``IMU.Frequency`` (N·√f, K/√f); written N, K.
- Basalt (``*_noise_std``, ``*_bias_std``): continuous, it discretizes with ``imu_update_rate``;
  written N, K.
- VINS-Fusion (``acc_n``, ``gyr_n``, ``acc_w``, ``gyr_w``): per sample. The white noise is one
  sample's σ; the bias walk enters each propagation step as ``dt·n_w``, so a step's σ is ``w·dt``.
  Written N·√f and K·√f.

VINS-Fusion's walk: a continuous walk K gives a per-step σ of K·√dt; equating with ``w·dt``
gives ``w = K/√dt = K·√f``. Every number is the source's density times the stated inflation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vimu.core.types import NoiseDensities

CONTINUOUS = "continuous density"
PER_SAMPLE = "per-sample (discrete) sigma"


@dataclass(frozen=True)
class TargetNoise:
    """The four numbers one target reads, and how they were obtained from the densities."""

    gyro_white: float
    gyro_walk: float
    accel_white: float
    accel_walk: float
    convention: str
    formula: str


def continuous(noise: NoiseDensities) -> TargetNoise:
    return TargetNoise(
        noise.gyro_white, noise.gyro_walk, noise.accel_white, noise.accel_walk, CONTINUOUS, "N, K as they are"
    )


def vins_fusion(noise: NoiseDensities, rate_hz: float) -> TargetNoise:
    root = float(np.sqrt(rate_hz))
    return TargetNoise(
        noise.gyro_white * root,
        noise.gyro_walk * root,
        noise.accel_white * root,
        noise.accel_walk * root,
        PER_SAMPLE,
        f"n = N*sqrt(f), w = K*sqrt(f), f = {rate_hz:g} Hz",
    )
