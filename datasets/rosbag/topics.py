"""Which bag topics hold which streams, and the message types vimu reads and writes.

The defaults (:data:`DEFAULT_TOPICS`) cover the MagPIE rig (see :mod:`vimu.datasets.rosbag`).
:func:`resolve` matches a :class:`TopicMap` against a bag's topics.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
IMU = "sensor_msgs/msg/Imu"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry")
TF = "tf2_msgs/msg/TFMessage"


@dataclass(frozen=True)
class CameraTopics:
    """A camera's image topic (Image or CompressedImage) and optional CameraInfo topic."""

    image: str
    info: str | None = None


@dataclass(frozen=True)
class TopicMap:
    """Which topics hold which streams (names become ``Sequence`` keys)."""

    cameras: dict[str, CameraTopics] = field(default_factory=dict)
    imus: dict[str, str] = field(default_factory=dict)
    ground_truth: str | None = "/ground_truth"
    tango_start_device: str | None = "/tango/transform/start_of_service_T_device"
    tango_area_start: str | None = "/tango/transform/area_description_T_start_of_service"
    tf_static: str | None = "/tf_static"

    def with_imus_from(self, calibrations: Mapping[str, ImuCalibration]) -> TopicMap:
        """This map with each calibrated IMU on its calibration's ``topic`` (if it has one)."""
        imus = dict(self.imus)
        for name, calib in calibrations.items():
            if calib.topic:
                imus = {k: v for k, v in imus.items() if v != calib.topic}
                imus[name] = calib.topic
        return replace(self, imus=imus)


DEFAULT_TOPICS = TopicMap(
    cameras={"cam0": CameraTopics("/camera/color/image_raw", "/camera/color/camera_info")},
    imus={"imu0": "/camera/imu", **{f"imu{k}": f"/imu_chatter_B{k}" for k in range(1, 6)}},
)


def present_topics(topics: Mapping) -> str:
    """The topics of a bag (``AnyReader.topics``) with their types, for error messages."""
    return ", ".join(f"{name} [{info.msgtype}]" for name, info in sorted(topics.items())) or "none"


def resolve(present: Mapping, topics: TopicMap, strict: bool, path) -> dict[str, tuple[str, str]]:
    """topic → (role, name) for the topics to read from a bag with topics ``present``
    (``AnyReader.topics``); roles: image, info, imu, gt, tango_sd, tango_as, tf."""
    wanted: dict[str, tuple[str, str]] = {}
    missing: list[str] = []

    def want(topic: str | None, role: str, name: str, required: bool) -> bool:
        if topic and topic in present:
            wanted[topic] = (role, name)
            return True
        if topic and required:
            missing.append(topic)
        return False

    for name, cam in topics.cameras.items():
        if not want(cam.image, "image", name, False) and not want(
            f"{cam.image}/compressed", "image", name, False
        ):
            if strict:
                missing.append(cam.image)
            continue
        want(cam.info, "info", name, False)
    for name, topic in topics.imus.items():
        want(topic, "imu", name, strict)
    want(topics.ground_truth, "gt", "ground_truth", False)
    want(topics.tango_start_device, "tango_sd", "tango", False)
    want(topics.tango_area_start, "tango_as", "tango", False)
    want(topics.tf_static, "tf", "tf", False)
    streams = [v for v in wanted.values() if v[0] in ("image", "imu")]
    if missing or not streams:
        lacking = ", ".join(missing) if missing else "none of the mapped camera/IMU topics"
        raise VimuError(
            f"missing topics: {lacking}; topics present: {present_topics(present)}",
            source=path,
            field="topics",
        )
    for topic, (role, _) in wanted.items():
        msgtype = present[topic].msgtype
        ok = {
            "image": (IMAGE, COMPRESSED),
            "info": (CAMERA_INFO,),
            "imu": (IMU,),
            "gt": POSE_TYPES,
            "tango_sd": POSE_TYPES,
            "tango_as": POSE_TYPES,
            "tf": (TF,),
        }[role]
        if msgtype not in ok:
            raise VimuError(
                f"topic {topic} has type {msgtype}, expected {' or '.join(ok)}", source=path, field=topic
            )
    return wanted
