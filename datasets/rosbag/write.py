"""Writing a ``Sequence`` as a ROS1 ``.bag`` or a ROS2 bag folder, time-ordered, stamps exact."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.sequence import Sequence
from vimu.datasets.rosbag.messages import Messages
from vimu.datasets.rosbag.topics import (
    CAMERA_INFO,
    COMPRESSED,
    DEFAULT_TOPICS,
    IMAGE,
    IMU,
    TF,
    CameraTopics,
    TopicMap,
)


def write_bag(
    sequence: Sequence,
    path: str | PathLike,
    *,
    ros: int = 1,
    storage: str = "sqlite3",
    topics: TopicMap | None = None,
    color_encoding: str = "rgb8",
    compressed: bool = False,
    body_frame: str = "body",
    progress: bool = True,
) -> Path:
    """Write ``sequence`` as a ROS1 ``.bag`` (``ros=1``) or a ROS2 bag folder (``ros=2``,
    ``storage`` ``"sqlite3"`` or ``"mcap"``), time-ordered, stamps exact.

    Cameras go to ``topics.cameras[name]`` (default ``cam0`` → RealSense colour topics, others
    ``/<name>/image_raw``) as Image (``mono8``/``mono16``, colour as ``color_encoding`` rgb8 or
    bgr8) or, with ``compressed``, lossless PNG CompressedImage on ``<image>/compressed``, with
    a CameraInfo per frame; IMUs to ``topics.imus[name]`` (else ``/<name>``); ground truth as
    TransformStamped (world → body) on ``topics.ground_truth``; camera and IMU extrinsics as
    ``/tf_static`` from ``body_frame``.
    """
    path = Path(path)
    if path.exists():
        raise VimuError("output exists; choose a new path", source=path)
    if color_encoding not in ("rgb8", "bgr8"):
        raise VimuError(
            f"color_encoding must be rgb8 or bgr8, got {color_encoding!r}", field="color_encoding"
        )
    topics = topics or DEFAULT_TOPICS
    if ros == 1:
        writer = Writer1(path)
    elif ros == 2:
        plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
        if storage not in plugins:
            raise VimuError(f"storage must be sqlite3 or mcap, got {storage!r}", field="storage")
        writer = Writer2(path, version=9, storage_plugin=plugins[storage])
    else:
        raise VimuError(f"ros must be 1 or 2, got {ros}", field="ros")
    m = Messages(ros1=ros == 1)

    cam_topics = {
        n: topics.cameras.get(n, CameraTopics(f"/{n}/image_raw", f"/{n}/camera_info"))
        for n in sequence.cameras
    }
    imu_topics = {n: topics.imus.get(n) or f"/{n}" for n in sequence.imus}
    events = []  # (t_ns, kind, name, index); sorted once, then written in time order
    for name, cam in sequence.cameras.items():
        events += [(int(t), 0, name, i) for i, t in enumerate(cam.t_ns.tolist())]
    for name, imu in sequence.imus.items():
        events += [(int(t), 1, name, i) for i, t in enumerate(imu.t_ns.tolist())]
    gt = sequence.ground_truth
    if gt is not None and topics.ground_truth:
        events += [(int(t), 2, "gt", i) for i, t in enumerate(gt.t_ns.tolist())]
    events.sort()
    if not events:
        raise VimuError("sequence has nothing to write", source=path)

    with writer:

        def conn(topic: str, msgtype: str):
            return writer.add_connection(topic, msgtype, typestore=m.store)

        c_img, c_info = {}, {}
        for name, cam in sequence.cameras.items():
            image_topic = cam_topics[name].image + ("/compressed" if compressed else "")
            c_img[name] = conn(image_topic, COMPRESSED if compressed else IMAGE)
            if cam.model is not None:
                c_info[name] = conn(cam_topics[name].info or f"/{name}/camera_info", CAMERA_INFO)
        c_imu = {name: conn(imu_topics[name], IMU) for name in sequence.imus}
        c_gt = (
            conn(topics.ground_truth, "geometry_msgs/msg/TransformStamped")
            if gt is not None and topics.ground_truth
            else None
        )

        statics = []
        t0 = events[0][0]
        for name, cam in sequence.cameras.items():
            if cam.model is not None:
                q = Rotation.from_matrix(cam.model.R_body_cam).as_quat()
                statics.append(m.transform(t0, body_frame, name, cam.model.p_body_cam, q))
        for name in sequence.imus:
            calib = sequence.calibrations.get(name)
            if calib is not None:
                statics.append(
                    m.transform(
                        t0,
                        body_frame,
                        name,
                        calib.p_body_imu,
                        Rotation.from_matrix(calib.R_body_imu).as_quat(),
                    )
                )
        if statics and topics.tf_static:
            c_tf = conn(topics.tf_static, TF)
            writer.write(c_tf, t0, m.serialize(m.T[TF](transforms=statics), TF))

        cov = {}
        for name, imu in sequence.imus.items():
            calib = sequence.calibrations.get(name)
            if calib is not None and calib.noise is not None and len(imu) > 1:
                rate = calib.rate_hz or 1e9 / float(np.median(np.diff(imu.t_ns)))
                cov[name] = (calib.noise.gyro_white**2 * rate, calib.noise.accel_white**2 * rate)
        for t, kind, name, i in tqdm(events, desc=f"writing {path.name}", unit="msg", disable=not progress):
            if kind == 0:
                cam = sequence.cameras[name]
                image = cam.image(i)
                msg = m.compressed(t, name, image) if compressed else m.image(t, name, image, color_encoding)
                writer.write(c_img[name], t, m.serialize(msg, COMPRESSED if compressed else IMAGE))
                if name in c_info:
                    writer.write(c_info[name], t, m.serialize(m.camera_info(t, name, cam.model), CAMERA_INFO))
            elif kind == 1:
                imu = sequence.imus[name]
                cg, ca = cov.get(name, (0.0, 0.0))
                msg = m.imu(t, name, imu.gyro[i], imu.accel[i], cg, ca)
                writer.write(c_imu[name], t, m.serialize(msg, IMU))
            else:
                msg = m.transform(t, gt.world, gt.body, gt.p_world_body[i], gt.q_world_body_xyzw[i])
                writer.write(c_gt, t, m.serialize(msg, "geometry_msgs/msg/TransformStamped"))
    return path
