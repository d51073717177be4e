"""VINS-Fusion: ``config.yaml`` (``body_T_cam0``, ``acc_n``, ``gyr_n``, ``acc_w``, ``gyr_w``, ``td``)
and the camodocal camera file ``cam0.yaml``. Noise is per sample (see ``export.noise``)."""

from __future__ import annotations

from pathlib import Path

from vimu.core.constants import GRAVITY
from vimu.datasets.export.common import IMAGE_TOPIC, IMU_TOPIC, TargetInput
from vimu.datasets.export.noise import vins_fusion
from vimu.datasets.export.opencv_yaml import Comment, Matrix, dumps

CONFIG = "config.yaml"
CAMERA = "cam0.yaml"


def camera_doc(t: TargetInput) -> dict:
    m = t.camera
    common = {"camera_name": "cam0", "image_width": int(m.width), "image_height": int(m.height)}
    if m.distortion_model == "equidistant":
        k1, k2, k3, k4 = m.distortion
        return {
            "model_type": "KANNALA_BRANDT",
            **common,
            # camodocal's Kannala-Brandt: k2..k5 are OpenCV's fisheye k1..k4; mu, mv, u0, v0 = fx, fy, cx, cy.
            "projection_parameters": {"k2": k1, "k3": k2, "k4": k3, "k5": k4,
                                      "mu": m.fx, "mv": m.fy, "u0": m.cx, "v0": m.cy},
        }  # fmt: skip
    d = list(m.distortion) + [0.0] * (4 - len(m.distortion))
    return {
        "model_type": "PINHOLE",
        **common,
        "distortion_parameters": {"k1": d[0], "k2": d[1], "p1": d[2], "p2": d[3]},
        "projection_parameters": {"fx": m.fx, "fy": m.fy, "cx": m.cx, "cy": m.cy},
    }


def config_doc(t: TargetInput) -> dict:
    n = vins_fusion(t.noise, t.rate_hz)
    return {
        "note": Comment(f"written by vimu export; {t.provenance()}"),
        "imu": 1,
        "num_of_cam": 1,
        "imu_topic": IMU_TOPIC,
        "image0_topic": IMAGE_TOPIC,
        "output_path": "output/",
        "cam0_calib": CAMERA,
        "image_width": int(t.camera.width),
        "image_height": int(t.camera.height),
        "estimate_extrinsic": 0,
        "body_T_cam0": Matrix(t.T_imu_cam, "d"),
        "multiple_thread": 1,
        "max_cnt": 150,
        "min_dist": 30,
        "freq": 10,
        "F_threshold": 1.0,
        "show_track": 0,
        "flow_back": 1,
        "max_solver_time": 0.04,
        "max_num_iterations": 8,
        "keyframe_parallax": 10.0,
        "noise": Comment(f"per-sample sigmas: {n.formula}; from continuous N, K times the inflation"),
        "acc_n": n.accel_white,
        "gyr_n": n.gyro_white,
        "acc_w": n.accel_walk,
        "gyr_w": n.gyro_walk,
        "g_norm": float(GRAVITY),
        "estimate_td": 0,
        "td": 0.0,
        "load_previous_pose_graph": 0,
        "pose_graph_save_path": "output/pose_graph/",
        "save_image": 0,
    }


def write(folder: Path, t: TargetInput) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / CONFIG).write_text(dumps(config_doc(t)))
    (folder / CAMERA).write_text(dumps(camera_doc(t)))
    return [folder / CONFIG, folder / CAMERA]
