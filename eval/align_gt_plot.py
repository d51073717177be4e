"""The ``vimu align-gt`` figure: speed correlation against clock offset, and the aligned speeds."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.sequence import PoseTrajectory
from vimu.core.types import ImuSamples
from vimu.fusion.extrinsics import GtImuAlignment
from vimu.fusion.kinematics import angular_velocity_body


def plot_gt_imu_alignment(
    path: str | PathLike, r: GtImuAlignment, gt: PoseTrajectory, imu: ImuSamples
) -> Path:
    """PNG at ``path``: top, the correlation of angular speeds over the offsets tried (t_imu = t_gt
    + offset); bottom, |gyro| of ``imu`` and the ground truth's |ω| shifted by the found offset."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_mid, w = angular_velocity_body(gt.t_ns, gt.q_world_body_xyzw)
    speed = np.linalg.norm(w, axis=1)
    speed[np.diff(gt.t_ns) > 100_000_000] = np.nan  # break the line across tracking dropouts
    t0 = imu.t_ns[0]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7))
    ax1.plot(r.lag_s, r.lag_correlation, lw=0.8)
    ax1.axvline(r.offset_gt_imu_s, color="r", lw=0.8, label=f"offset {r.offset_gt_imu_s:+.4f} s")
    ax1.set_xlabel("offset t_imu - t_gt [s]")
    ax1.set_ylabel("speed correlation")
    ax1.legend()
    shift = int(round(r.offset_gt_imu_s * 1e9))
    ax2.plot((imu.t_ns - t0) * 1e-9, np.linalg.norm(imu.gyro, axis=1), lw=0.6, label=f"|gyro| {r.imu_frame}")
    ax2.plot(
        (t_mid + shift - t0) * 1e-9,
        speed,
        lw=0.6,
        label=f"|omega| {r.gt_frame}",
    )
    ax2.set_xlabel("IMU time [s]")
    ax2.set_ylabel("angular speed [rad/s]")
    ax2.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
