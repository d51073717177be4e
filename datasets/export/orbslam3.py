"""ORB-SLAM3 (monocular-inertial): the settings file with ``Tbc``, ``IMU.NoiseGyro``,
``IMU.NoiseAcc``, ``IMU.GyroWalk``, ``IMU.AccWalk``, ``IMU.Frequency`` and the camera block, and
the EuRoC example's ``times.txt``.

ORB-SLAM3 reads continuous densities and discretizes them itself (``N·√f``, ``K/√f``). ``Tbc``
is camera → body (the IMU): ``dt: f``, as ORB-SLAM3 reads the matrix as float32, written with
every digit of the float64 value. No time offset key exists: the stamps carry it already.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vimu.datasets.export.common import TargetInput
from vimu.datasets.export.opencv_yaml import Comment, Matrix, dumps

CONFIG = "mono_inertial.yaml"
TIMES = "times.txt"


def config_doc(t: TargetInput) -> dict:
    m = t.camera
    doc: dict = {"note": Comment(f"written by vimu export; {t.provenance()}")}
    if m.distortion_model == "equidistant":
        doc["Camera.type"] = "KannalaBrandt8"
    else:
        doc["Camera.type"] = "PinHole"
    doc.update({"Camera.fx": m.fx, "Camera.fy": m.fy, "Camera.cx": m.cx, "Camera.cy": m.cy})
    d = list(m.distortion)
    if m.distortion_model == "equidistant":
        doc.update({f"Camera.k{i + 1}": float(d[i]) for i in range(4)})
    else:
        d += [0.0] * (4 - len(d))
        doc.update({"Camera.k1": d[0], "Camera.k2": d[1], "Camera.p1": d[2], "Camera.p2": d[3]})
        if len(d) == 5:
            doc["Camera.k3"] = d[4]
    n = t.noise
    doc.update(
        {
            "Camera.width": int(m.width),
            "Camera.height": int(m.height),
            "Camera.fps": max(1, int(round(t.camera_rate_hz))),
            "Camera.RGB": 1,
            "Tbc": Matrix(t.T_imu_cam, "f"),
            "noise": Comment("continuous densities (ORB-SLAM3 discretizes with IMU.Frequency)"),
            "IMU.NoiseGyro": n.gyro_white,
            "IMU.NoiseAcc": n.accel_white,
            "IMU.GyroWalk": n.gyro_walk,
            "IMU.AccWalk": n.accel_walk,
            "IMU.Frequency": int(round(t.rate_hz)),
            "ORBextractor.nFeatures": 1000,
            "ORBextractor.scaleFactor": 1.2,
            "ORBextractor.nLevels": 8,
            "ORBextractor.iniThFAST": 20,
            "ORBextractor.minThFAST": 7,
            "Viewer.KeyFrameSize": 0.05,
            "Viewer.KeyFrameLineWidth": 1.0,
            "Viewer.GraphLineWidth": 0.9,
            "Viewer.PointSize": 2.0,
            "Viewer.CameraSize": 0.08,
            "Viewer.CameraLineWidth": 3.0,
            "Viewer.ViewpointX": 0.0,
            "Viewer.ViewpointY": -0.7,
            "Viewer.ViewpointZ": -1.8,
            "Viewer.ViewpointF": 500.0,
        }
    )
    return doc


def write(folder: Path, t: TargetInput) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / CONFIG).write_text(dumps(config_doc(t)))
    (folder / TIMES).write_text("".join(f"{s}\n" for s in np.asarray(t.frame_t_ns).tolist()))
    return [folder / CONFIG, folder / TIMES]
