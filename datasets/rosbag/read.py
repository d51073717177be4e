"""Reading a bag into a ``Sequence``: one pass over the mapped topics, images fetched lazily."""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraStream, PoseTrajectory, Sequence
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.datasets.camchain import CamchainEntry
from vimu.datasets.rosbag.messages import camera_model_from_info, decode_image, pose_of, stamp_ns
from vimu.datasets.rosbag.topics import DEFAULT_TOPICS, TopicMap, resolve
from vimu.datasets.tango import compose_area_device
from vimu.fusion.timealign import cleaned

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
        wanted = resolve(reader.topics, topics, strict, path)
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
        p, q, parent, child = pose_of(msg, conn.msgtype)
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
            model = camera_model_from_info(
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
