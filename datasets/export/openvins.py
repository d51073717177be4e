"""OpenVINS: ``estimator_config.yaml`` pointing at ``kalibr_imu_chain.yaml`` and
``kalibr_imucam_chain.yaml`` (OpenVINS' file names; Kalibr's continuous densities)."""

from __future__ import annotations

from pathlib import Path

from vimu.datasets.export import kalibr
from vimu.datasets.export.common import TargetInput
from vimu.datasets.export.opencv_yaml import Comment, dumps

IMU_FILE = "kalibr_imu_chain.yaml"
IMUCAM_FILE = "kalibr_imucam_chain.yaml"
CONFIG = "estimator_config.yaml"


def estimator_config(t: TargetInput) -> dict:
    # The settings a monocular run on this export needs; everything else keeps OpenVINS' defaults.
    return {
        "note": Comment(f"written by vimu export; {t.provenance()}"),
        "verbosity": "INFO",
        "use_fej": True,
        "integration": "rk4",
        "use_stereo": False,
        "max_cameras": 1,
        "calib_cam_extrinsics": True,
        "calib_cam_intrinsics": True,
        "calib_cam_timeoffset": True,
        "calib_imu_intrinsics": False,
        "calib_imu_g_sensitivity": False,
        "max_clones": 11,
        "max_slam": 50,
        "max_slam_in_update": 25,
        "max_msckf_in_update": 40,
        "dt_slam_delay": 1,
        "gravity_mag": 9.81,
        "init_window_time": 2.0,
        "init_imu_thresh": 1.5,
        "num_pts": 200,
        "fast_threshold": 20,
        "grid_x": 5,
        "grid_y": 5,
        "min_px_dist": 10,
        "knn_ratio": 0.70,
        "track_frequency": round(t.camera_rate_hz, 3),
        "downsample_cameras": False,
        "histogram_method": "HISTOGRAM",
        "relative_config_imu": IMU_FILE,
        "relative_config_imucam": IMUCAM_FILE,
    }


def write(folder: Path, t: TargetInput) -> list[Path]:
    files = kalibr.write(folder, t, imu_name=IMU_FILE, cam_name=IMUCAM_FILE, none_as_radtan=True)
    (folder / CONFIG).write_text(dumps(estimator_config(t)))
    return [*files, folder / CONFIG]
