"""ROS1 ``.bag`` and ROS2 (``.db3``, ``.mcap``, or a bag folder) recordings ↔ ``Sequence``, via rosbags.

Reading maps topics to streams with a ``TopicMap``. The defaults cover the MagPIE rig:

- camera ``cam0``: ``/camera/color/image_raw`` (+ ``/camera/color/camera_info``), RealSense D435i;
  ``<image topic>/compressed`` is used when the raw topic is absent;
- IMUs: ``imu0`` = ``/camera/imu`` (RealSense, Kalibr's body), ``imu1``..``imu5`` =
  ``/imu_chatter_B1``..``B5`` (Kalibr's ``imuK`` names, so a Kalibr chain's entries match);
- ground truth: ``/ground_truth`` (any stamped pose), or Tango's
  ``/tango/transform/start_of_service_T_device`` and
  ``/tango/transform/area_description_T_start_of_service``, composed as in ``vimu.datasets.tango``;
- ``/tf_static``: fixed transforms from the body frame to camera and IMU frames.

Message types: ``sensor_msgs/Image`` (mono8, mono16, rgb8, bgr8, rgba8, bgra8; colour returned
as RGB), ``sensor_msgs/CompressedImage`` (anything OpenCV decodes), ``sensor_msgs/Imu``,
``sensor_msgs/CameraInfo`` (plumb_bob/radtan, equidistant), ground truth as
``geometry_msgs/PoseStamped``, ``TransformStamped`` or ``nav_msgs/Odometry``. Stamps come from
``header.stamp`` (int ns exact); images are fetched lazily from the bag.

Writing (``write_bag``) produces the same topics for ROS1 (Noetic types) or ROS2 (Humble types;
sqlite3 or mcap storage), so a written sequence reads back identical.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from os import PathLike
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel, CameraStream, PoseTrajectory, Sequence
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.datasets.camchain import CamchainEntry, distortion_model_name, read_camchain
from vimu.datasets.tango import compose_area_device
from vimu.fusion.timealign import cleaned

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


def topics_from_camchain(path: str | PathLike) -> TopicMap:
    """``DEFAULT_TOPICS`` with each camera of a Kalibr camchain on its ``rostopic``
    (CameraInfo on the sibling ``camera_info`` topic)."""
    cameras = dict(DEFAULT_TOPICS.cameras)
    for name, entry in read_camchain(path).items():
        if entry.topic:
            cameras[name] = CameraTopics(entry.topic, entry.topic.rsplit("/", 1)[0] + "/camera_info")
    return replace(DEFAULT_TOPICS, cameras=cameras)


# What rosbags and its storage back ends raise for unreadable bytes (junk, truncation, damage).
_BAG_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Reader1Error,
    Reader2Error,
    SerdeError,
    UnicodeDecodeError,
    struct.error,
    sqlite3.Error,
    EOFError,
    OSError,
)


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _bag_error(path: Path, err: BaseException, what: str = "cannot read bag") -> VimuError:
    text = " ".join(str(a) for a in err.args) or type(err).__name__
    return VimuError(f"{what} (corrupt or truncated?): {text}", source=path)


def _open(path: Path) -> AnyReader:
    if not path.exists():
        raise VimuError("bag not found", source=path)
    if path.is_file() and path.suffix not in (".bag", ".db3", ".mcap"):
        raise VimuError(
            f"unknown bag type {path.suffix!r} (expected .bag, .db3, .mcap or a folder)", source=path
        )
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except _BAG_ERRORS as err:
        raise _bag_error(path, err) from None
    return reader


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


class BagImageLoader:
    """Lazy frames of one image topic: sequential access streams, random access seeks by stamp.

    log_ns: (n,) the bag's receive stamps of the frames (in stamp order); rank: (n,) position
    among the topic's messages that share that receive stamp. in_bag_order: the frames' stamp
    order is the bag's order, so frame i+1 is the message after frame i and can be streamed.
    """

    def __init__(self, path: Path, topic: str, log_ns: np.ndarray, rank: np.ndarray, in_bag_order: bool):
        self.path, self.topic = path, topic
        self.log_ns, self.rank = log_ns, rank
        self.in_bag_order = in_bag_order
        self._reader: AnyReader | None = None
        self._stream = None
        self._next = -1

    def __len__(self) -> int:
        return int(self.log_ns.shape[0])

    def _messages(self, start: int):
        assert self._reader is not None
        conns = [c for c in self._reader.connections if c.topic == self.topic]
        yield from self._reader.messages(connections=conns, start=start)

    def __call__(self, index: int) -> np.ndarray:
        if not 0 <= index < len(self):
            raise IndexError(index)
        if self._reader is None:
            self._reader = _open(self.path)
        try:
            if index != self._next or not self.in_bag_order:
                self._stream = self._messages(int(self.log_ns[index]))
                for _ in range(int(self.rank[index])):
                    next(self._stream)
            conn, log_ns, raw = next(self._stream)
            if log_ns != self.log_ns[index]:
                raise VimuError(f"frame {index} is no longer where the index put it", source=self.path)
            msg = self._reader.deserialize(raw, conn.msgtype)
        except VimuError:
            raise
        except StopIteration:
            raise VimuError(
                f"frame {index} of {self.topic} is missing from the bag", source=self.path
            ) from None
        except _BAG_ERRORS as err:
            raise _bag_error(self.path, err, f"cannot read frame {index} of {self.topic}") from None
        self._next = index + 1
        return decode_image(msg, conn.msgtype, source=f"{self.path}:{self.topic}")

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader, self._stream, self._next = None, None, -1

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing useful to do
            pass


def _pose_of(msg, msgtype: str) -> tuple[np.ndarray, np.ndarray, str, str]:
    """(p (3,), q_xyzw (4,), parent frame, child frame) of a stamped pose message."""
    if msgtype.endswith("TransformStamped"):
        t, r, child = msg.transform.translation, msg.transform.rotation, msg.child_frame_id
    elif msgtype.endswith("Odometry"):
        t, r, child = msg.pose.pose.position, msg.pose.pose.orientation, msg.child_frame_id
    else:
        t, r, child = msg.pose.position, msg.pose.orientation, ""
    return np.array([t.x, t.y, t.z]), np.array([r.x, r.y, r.z, r.w]), msg.header.frame_id, child


def _camera_model_from_info(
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


def _present(reader: AnyReader) -> str:
    return ", ".join(f"{name} [{info.msgtype}]" for name, info in sorted(reader.topics.items())) or "none"


def _resolve(reader: AnyReader, topics: TopicMap, strict: bool, path: Path) -> dict[str, tuple[str, str]]:
    """topic → (role, name) for the topics to read; roles: image, info, imu, gt, tango_sd, tango_as, tf."""
    present = reader.topics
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
            f"missing topics: {lacking}; topics present: {_present(reader)}", source=path, field="topics"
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


class _Collector:
    """Per-topic buffers filled during the single pass over the bag."""

    def __init__(self, count: int):
        self.t = np.empty(count, dtype=np.int64)
        self.log = np.empty(count, dtype=np.int64)
        self.values = np.empty((count, 7))
        self.n = 0
        self.first: Any = None
        self.frames: tuple[str, str] = ("", "")

    def add(self, t: int, log: int, values=None) -> None:
        self.t[self.n], self.log[self.n] = t, log
        if values is not None:
            self.values[self.n] = values
        self.n += 1


def read_bag(
    path: str | PathLike,
    topics: TopicMap | None = None,
    *,
    strict: bool | None = None,
    calibrations: Mapping[str, ImuCalibration] | None = None,
    camchain: Mapping[str, CamchainEntry] | None = None,
    body_frame: str = "body",
    require_intrinsics: bool = True,
    progress: bool = True,
) -> Sequence:
    """Read a ROS1/ROS2 bag into a ``Sequence``.

    topics: the topic map (default ``DEFAULT_TOPICS``); calibrations (e.g. a Kalibr chain) put
    each IMU on its calibration's topic and are attached to the sequence; camchain supplies
    intrinsics/extrinsics by camera name, overriding CameraInfo and ``/tf_static``.
    strict: every mapped camera/IMU topic must be present (default: True when ``topics`` is
    given, False for the defaults, which need at least one mapped stream). Errors list the
    topics present. A camera with no intrinsics from CameraInfo or camchain is an error unless
    ``require_intrinsics`` is False. IMU stamps are cleaned (``vimu.fusion.timealign``).
    """
    path = Path(path)
    strict = (topics is not None) if strict is None else strict
    topics = topics or DEFAULT_TOPICS
    if calibrations:
        topics = topics.with_imus_from(calibrations)
    reader = _open(path)
    try:
        wanted = _resolve(reader, topics, strict, path)
        conns = [c for c in reader.connections if c.topic in wanted]
        buffers = {t: _Collector(reader.topics[t].msgcount) for t in wanted}
        rank: dict[str, list[int]] = {t: [] for t in wanted if wanted[t][0] == "image"}
        total = sum(reader.topics[t].msgcount for t in wanted)
        try:
            for conn, log_ns, raw in tqdm(
                reader.messages(connections=conns),
                total=total,
                desc="reading bag",
                unit="msg",
                disable=not progress,
            ):
                _ingest(
                    reader,
                    conn,
                    log_ns,
                    raw,
                    wanted[conn.topic][0],
                    buffers[conn.topic],
                    rank.get(conn.topic),
                )
        except VimuError:
            raise
        except _BAG_ERRORS as err:
            raise _bag_error(path, err) from None
    finally:
        reader.close()
    return _assemble(
        path, topics, wanted, buffers, rank, calibrations, camchain, body_frame, require_intrinsics
    )


def _ingest(reader, conn, log_ns: int, raw, role: str, buf: _Collector, rank: list[int] | None) -> None:
    if role == "image":
        msg = reader.deserialize(raw, conn.msgtype)
        same = buf.n and buf.log[buf.n - 1] == log_ns
        rank.append(rank[-1] + 1 if same else 0)
        if buf.first is None:
            buf.first = msg.header.frame_id
        buf.add(stamp_ns(msg.header), log_ns)
    elif role == "imu":
        msg = reader.deserialize(raw, conn.msgtype)
        w, a = msg.angular_velocity, msg.linear_acceleration
        buf.add(stamp_ns(msg.header), log_ns, (w.x, w.y, w.z, a.x, a.y, a.z, 0.0))
        if buf.first is None:
            buf.first = msg.header.frame_id
    elif role == "info":
        if buf.first is None:
            buf.first = reader.deserialize(raw, conn.msgtype)
    elif role == "tf":
        msg = reader.deserialize(raw, conn.msgtype)
        buf.first = (buf.first or []) + list(msg.transforms)
    else:
        msg = reader.deserialize(raw, conn.msgtype)
        p, q, parent, child = _pose_of(msg, conn.msgtype)
        buf.add(stamp_ns(msg.header), log_ns, np.concatenate([p, q]))
        if buf.first is None:
            buf.frames = (parent, child)
            buf.first = True


def _trajectory(buf: _Collector, path: Path, topic: str, world: str, body: str) -> PoseTrajectory:
    t, v = buf.t[: buf.n], buf.values[: buf.n]
    # Exact repeats (same stamp and pose) are the documented duplicate repair; anything else
    # out of order is an error raised by PoseTrajectory.
    dup = np.zeros(t.shape[0], dtype=bool)
    dup[1:] = (t[1:] == t[:-1]) & np.all(v[1:] == v[:-1], axis=1)
    repairs = {"duplicate_rows_dropped": int(dup.sum())} if dup.any() else {}
    try:
        return PoseTrajectory(t[~dup], v[~dup, :3], v[~dup, 3:], world, body, repairs, f"{path}:{topic}")
    except VimuError as err:
        raise VimuError(err.message, source=f"{path}:{topic}", field=err.field) from None


def _assemble(
    path, topics, wanted, buffers, rank, calibrations, camchain, body_frame, require_intrinsics
) -> Sequence:
    by_role: dict[str, dict[str, str]] = {}
    for topic, (role, name) in wanted.items():
        by_role.setdefault(role, {})[name] = topic
    tf: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if "tf" in by_role:
        for tr in buffers[by_role["tf"]["tf"]].first or []:
            if tr.header.frame_id == body_frame:
                r, t = tr.transform.rotation, tr.transform.translation
                tf[tr.child_frame_id] = (
                    Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix(),
                    np.array([t.x, t.y, t.z]),
                )
    seq = Sequence(
        metadata={"reader": "rosbag", "source": str(path), "topics": {t: list(v) for t, v in wanted.items()}}
    )

    for name, topic in by_role.get("imu", {}).items():
        buf = buffers[topic]
        raw = ImuSamples(
            buf.t[: buf.n], buf.values[: buf.n, :3], buf.values[: buf.n, 3:6], frame=name, name=name
        )
        seq.imus[name] = cleaned(raw, source=f"{path}:{topic}")
        if calibrations and name in calibrations:
            seq.calibrations[name] = calibrations[name]
        elif buf.first in tf:
            R_body_imu, p_body_imu = tf[buf.first]
            seq.calibrations[name] = ImuCalibration(name, R_body_imu.T, p_body_imu, topic=topic)

    for name, topic in by_role.get("image", {}).items():
        buf = buffers[topic]
        info_topic = by_role.get("info", {}).get(name)
        frame = buf.first or ""
        model = None
        if camchain and name in camchain:
            model = camchain[name].model
        elif info_topic and buffers[info_topic].first is not None:
            info = buffers[info_topic].first
            model = _camera_model_from_info(
                info, source=f"{path}:{info_topic}", T_body=tf.get(info.header.frame_id or frame)
            )
        if model is None and require_intrinsics:
            raise VimuError(
                f"camera {name} ({topic}) has no intrinsics: "
                + (
                    f"CameraInfo on {info_topic} is uncalibrated"
                    if info_topic
                    else "no CameraInfo topic in the bag"
                )
                + "; give a camchain YAML or a camera_info topic",
                source=path,
                field=name,
            )
        t, log = buf.t[: buf.n], buf.log[: buf.n]
        order = np.argsort(t, kind="stable")
        if np.any(np.diff(t[order]) == 0):
            i = int(np.flatnonzero(np.diff(t[order]) == 0)[0])
            raise VimuError(
                f"two frames share the stamp {t[order][i]} ns", source=f"{path}:{topic}", field="stamp"
            )
        in_bag_order = bool(np.all(order == np.arange(order.size)))
        loader = BagImageLoader(
            path, topic, log[order], np.asarray(rank[topic], dtype=np.int64)[order], in_bag_order
        )
        offset = camchain[name].offset_cam_imu_s if camchain and name in camchain else 0.0
        seq.cameras[name] = CameraStream(name, t[order], loader, model, topic, offset)

    if "gt" in by_role:
        topic = by_role["gt"]["ground_truth"]
        buf = buffers[topic]
        if buf.n:
            world, body = buf.frames
            seq.ground_truth = _trajectory(buf, path, topic, world or "world", body or "body")
    if seq.ground_truth is None and "tango_sd" in by_role and "tango_as" in by_role:
        sd, as_ = by_role["tango_sd"]["tango"], by_role["tango_as"]["tango"]
        if buffers[sd].n and buffers[as_].n:
            start_device = _trajectory(buffers[sd], path, sd, "start", "device")
            area_start = _trajectory(buffers[as_], path, as_, "area", "start")
            seq.ground_truth = compose_area_device(area_start, start_device)
    return seq


# --- writing -------------------------------------------------------------------------------


class _Messages:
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
    m = _Messages(ros1=ros == 1)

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


__all__ = [
    "DEFAULT_TOPICS",
    "BagImageLoader",
    "CameraTopics",
    "TopicMap",
    "decode_image",
    "read_bag",
    "topics_from_camchain",
    "write_bag",
]
