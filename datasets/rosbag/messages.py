"""Message conversion both ways: deserialized ROS messages → arrays (reading) and the few
message types vimu writes, built and serialized for ROS1 (Noetic) or ROS2 (Humble)."""

from __future__ import annotations

import cv2
import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.datasets.camchain import distortion_model_name
from vimu.datasets.rosbag.topics import CAMERA_INFO, COMPRESSED, IMAGE, IMU, TF


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def decode_image(msg, msgtype: str, *, source) -> np.ndarray:
    """A deserialized Image/CompressedImage → (h, w) or (h, w, 3) RGB array (a copy)."""
    if msgtype == COMPRESSED:
        image = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise VimuError(f"cannot decode compressed image (format {msg.format!r})", source=source)
        if image.ndim == 3:
            code = cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
            image = cv2.cvtColor(image, code)
        return image
    enc = msg.encoding.lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    channels = {
        "mono8": 1,
        "8uc1": 1,
        "rgb8": 3,
        "bgr8": 3,
        "8uc3": 3,
        "rgba8": 4,
        "bgra8": 4,
        "mono16": 2,
        "16uc1": 2,
    }
    if enc not in channels:
        raise VimuError(
            f"unsupported image encoding {msg.encoding!r} (supported: {', '.join(channels)})",
            source=source,
            field="encoding",
        )
    width_bytes = w * channels[enc]
    if data.size < h * step or step < width_bytes:
        raise VimuError(
            f"image data {data.size} B too short for {h}x{step} B rows", source=source, field="data"
        )
    rows = data[: h * step].reshape(h, step)[:, :width_bytes]
    if channels[enc] == 2:
        dtype = ">u2" if msg.is_bigendian else "<u2"
        return np.ascontiguousarray(rows).view(dtype).astype(np.uint16).reshape(h, w)
    if channels[enc] == 1:
        return rows.copy()
    pixels = rows.reshape(h, w, channels[enc])[..., :3]
    return np.ascontiguousarray(pixels[..., ::-1] if enc.startswith("bgr") else pixels)


def pose_of(msg, msgtype: str) -> tuple[np.ndarray, np.ndarray, str, str]:
    """(p (3,), q_xyzw (4,), parent frame, child frame) of a stamped pose message."""
    if msgtype.endswith("TransformStamped"):
        t, r, child = msg.transform.translation, msg.transform.rotation, msg.child_frame_id
    elif msgtype.endswith("Odometry"):
        t, r, child = msg.pose.pose.position, msg.pose.pose.orientation, msg.child_frame_id
    else:
        t, r, child = msg.pose.position, msg.pose.orientation, ""
    return np.array([t.x, t.y, t.z]), np.array([r.x, r.y, r.z, r.w]), msg.header.frame_id, child


def camera_model_from_info(
    msg, *, source, T_body: tuple[np.ndarray, np.ndarray] | None
) -> CameraModel | None:
    K = np.asarray(getattr(msg, "k", getattr(msg, "K", None)), dtype=float)
    D = np.asarray(getattr(msg, "d", getattr(msg, "D", ())), dtype=float)
    if K.size != 9 or K[0] <= 0 or K[4] <= 0:
        return None  # an uncalibrated camera publishes K = 0
    model = distortion_model_name(msg.distortion_model or "none", source=source) if D.size else "none"
    if model == "radtan" and D.size > 5:
        raise VimuError(f"{D.size} distortion coefficients; radtan takes 4 or 5", source=source, field="D")
    R, p = T_body if T_body is not None else (np.eye(3), np.zeros(3))
    return CameraModel(
        float(K[0]), float(K[4]), float(K[2]), float(K[5]), int(msg.width), int(msg.height),
        model, tuple(D.tolist()), R, p,
    )  # fmt: skip


class Messages:
    """Builds and serializes the few message types vimu writes, for ROS1 or ROS2."""

    def __init__(self, ros1: bool):
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if TF not in self.store.types:
            self.store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF))
        self.T = self.store.types
        self.seq = 0

    def serialize(self, msg, msgtype: str) -> bytes:
        return (
            self.store.serialize_ros1(msg, msgtype) if self.ros1 else self.store.serialize_cdr(msg, msgtype)
        )

    def header(self, t_ns: int, frame_id: str):
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        stamp = self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        Header = self.T["std_msgs/msg/Header"]
        self.seq += 1
        return (
            Header(seq=self.seq, stamp=stamp, frame_id=frame_id)
            if self.ros1
            else Header(stamp=stamp, frame_id=frame_id)
        )

    def vector(self, v):
        return self.T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quaternion(self, q):
        return self.T["geometry_msgs/msg/Quaternion"](
            x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
        )

    def image(self, t_ns: int, frame: str, image: np.ndarray, color_encoding: str):
        image = np.ascontiguousarray(image)
        if image.ndim == 2 and image.dtype == np.uint8:
            enc, data = "mono8", image
        elif image.ndim == 2 and image.dtype == np.uint16:
            enc, data = "mono16", image.astype("<u2")
        elif image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8:
            enc, data = color_encoding, image[..., ::-1] if color_encoding == "bgr8" else image
        else:
            raise VimuError(f"cannot write image of shape {image.shape} and type {image.dtype}", source=frame)
        h, w = image.shape[:2]
        buf = np.frombuffer(np.ascontiguousarray(data).tobytes(), dtype=np.uint8)
        return self.T[IMAGE](
            header=self.header(t_ns, frame), height=h, width=w, encoding=enc, is_bigendian=0,
            step=buf.size // h, data=buf,
        )  # fmt: skip

    def compressed(self, t_ns: int, frame: str, image: np.ndarray):
        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
        ok, png = cv2.imencode(".png", bgr)
        if not ok:
            raise VimuError(f"cannot PNG-encode image of shape {image.shape}", source=frame)
        return self.T[COMPRESSED](header=self.header(t_ns, frame), format="png", data=png.ravel())

    def camera_info(self, t_ns: int, frame: str, m: CameraModel):
        K = m.K.ravel()
        D = np.asarray(m.distortion, dtype=float)
        P = np.hstack([m.K, np.zeros((3, 1))]).ravel()
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        arrays = dict(zip(names, (D, K, np.eye(3).ravel(), P), strict=True))
        model = {"radtan": "plumb_bob", "equidistant": "equidistant", "none": ""}[m.distortion_model]
        return self.T[CAMERA_INFO](
            header=self.header(t_ns, frame), height=m.height, width=m.width, distortion_model=model,
            binning_x=0, binning_y=0, roi=roi, **arrays,
        )  # fmt: skip

    def imu(self, t_ns: int, frame: str, gyro, accel, cov_gyro: float, cov_accel: float):
        no_orientation = np.zeros(9)
        no_orientation[0] = -1.0  # ROS: orientation not provided
        return self.T[IMU](
            header=self.header(t_ns, frame),
            orientation=self.quaternion((0.0, 0.0, 0.0, 1.0)),
            orientation_covariance=no_orientation,
            angular_velocity=self.vector(gyro),
            angular_velocity_covariance=np.eye(3).ravel() * cov_gyro,
            linear_acceleration=self.vector(accel),
            linear_acceleration_covariance=np.eye(3).ravel() * cov_accel,
        )

    def transform(self, t_ns: int, parent: str, child: str, p, q):
        Transform = self.T["geometry_msgs/msg/Transform"]
        return self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_ns, parent),
            child_frame_id=child,
            transform=Transform(translation=self.vector(p), rotation=self.quaternion(q)),
        )
