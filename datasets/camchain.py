"""Kalibr camera-chain YAML (``camchain-imucam.yaml``): intrinsics, distortion and camera–IMU extrinsics.

Each ``camK`` entry::

    T_cam_imu: 4×4, maps points of the IMU Kalibr calibrated against into the camera
    camera_model: pinhole
    intrinsics: [fu, fv, pu, pv]
    distortion_model: radtan | equidistant | none
    distortion_coeffs: [k1, k2, p1, p2] (radtan) or [k1, k2, k3, k4] (equidistant)
    resolution: [width, height]
    rostopic: /cam0/image_raw
    timeshift_cam_imu: s, Kalibr's ``t_imu = t_cam + timeshift_cam_imu``

vimu's body frame is the IMU Kalibr calibrated the cameras against (on the MagPIE rig the
RealSense IMU, Kalibr's ``imu0``), so ``T_cam_imu`` is read as ``T_cam_body``.

Some projects write the inverse, ``T_imu_cam`` (camera → IMU; OpenVINS's
``kalibr_imucam_chain.yaml``). It is accepted, inverted, and the entry says so
(:attr:`CamchainEntry.extrinsics_from`). A file with both keys must have them agree.
The OpenCV ``%YAML:1.0`` first line such files carry is skipped by the YAML reader.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
import yaml

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.core.yamlfile import read_yaml_mapping

_MODELS = {
    "radtan": "radtan",
    "radial-tangential": "radtan",
    "plumb_bob": "radtan",
    "equidistant": "equidistant",
    "fisheye": "equidistant",
    "none": "none",
}


def distortion_model_name(name: str, *, source, field: str = "distortion_model") -> str:
    """Kalibr/EuRoC/ROS distortion model names → vimu's (``radtan``, ``equidistant``, ``none``)."""
    key = str(name).strip().lower()
    if key not in _MODELS:
        raise VimuError(
            f"unsupported distortion model {name!r} (supported: {', '.join(sorted(_MODELS))})",
            source=source,
            field=field,
        )
    return _MODELS[key]


@dataclass(frozen=True)
class CamchainEntry:
    """One camera of a camchain file.

    model: intrinsics, distortion and ``T_body_cam`` (from ``T_cam_imu`` inverted).
    offset_cam_imu_s: s, ``t_imu = t_cam + offset_cam_imu_s`` (Kalibr's ``timeshift_cam_imu``).
    topic: the ROS image topic, if given.
    extrinsics_from: the key the extrinsics came from, ``"T_cam_imu"`` or
    ``"T_imu_cam (camera -> IMU, inverted)"``.
    """

    name: str
    model: CameraModel
    offset_cam_imu_s: float = 0.0
    topic: str | None = None
    extrinsics_from: str = "T_cam_imu"


def homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(4, 4) from a rotation (3, 3) and translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def split_homogeneous(T, *, source, field: str) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), p (3,)) from a 4×4 list/array, checking shape, last row and orthonormality."""
    try:
        T = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        raise VimuError("expected a 4x4 matrix of numbers", source=source, field=field) from None
    if T.shape == (16,):
        T = T.reshape(4, 4)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise VimuError(f"expected a finite 4x4 matrix, got shape {T.shape}", source=source, field=field)
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise VimuError(f"last row must be [0, 0, 0, 1], got {T[3].tolist()}", source=source, field=field)
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise VimuError("rotation block is not a proper rotation matrix", source=source, field=field)
    return R, T[:3, 3].copy()


def _numbers(entry: Mapping, key: str, count: int | tuple[int, ...], *, source, name: str) -> list[float]:
    if key not in entry:
        raise VimuError(f"missing '{key}'", source=source, field=f"{name}.{key}")
    try:
        values = [float(v) for v in entry[key]]
    except (TypeError, ValueError):
        raise VimuError(
            f"expected a list of numbers, got {entry[key]!r}", source=source, field=f"{name}.{key}"
        ) from None
    counts = (count,) if isinstance(count, int) else count
    if len(values) not in counts or not np.all(np.isfinite(values)):
        raise VimuError(
            f"expected {' or '.join(map(str, counts))} finite numbers, got {entry[key]!r}",
            source=source,
            field=f"{name}.{key}",
        )
    return values


def parse_camera_entry(name: str, entry: Mapping, *, source) -> CamchainEntry:
    """One ``camK`` mapping → ``CamchainEntry`` (errors name the file and ``camK.key``)."""
    if not isinstance(entry, Mapping):
        raise VimuError("expected a mapping", source=source, field=name)
    model = str(entry.get("camera_model", "pinhole")).lower()
    if model != "pinhole":
        raise VimuError(
            f"unsupported camera model {model!r} (only pinhole)", source=source, field=f"{name}.camera_model"
        )
    fx, fy, cx, cy = _numbers(entry, "intrinsics", 4, source=source, name=name)
    width, height = (int(v) for v in _numbers(entry, "resolution", 2, source=source, name=name))
    dist_model = distortion_model_name(
        entry.get("distortion_model", "none"), source=source, field=f"{name}.distortion_model"
    )
    coeffs: list[float] = []
    if dist_model != "none":
        coeffs = _numbers(
            entry, "distortion_coeffs", (4, 5) if dist_model == "radtan" else 4, source=source, name=name
        )
    R_body_cam, p_body_cam, extrinsics_from = _body_cam(name, entry, source)
    rate = entry.get("rate_hz")
    try:
        cam = CameraModel(
            fx, fy, cx, cy, width, height, dist_model, tuple(coeffs), R_body_cam, p_body_cam,
            None if rate is None else float(rate),
        )  # fmt: skip
    except VimuError as err:
        raise VimuError(err.message, source=source, field=f"{name}.{err.field or 'intrinsics'}") from None
    shift = entry.get("timeshift_cam_imu", 0.0)
    try:
        shift = float(shift)
    except (TypeError, ValueError):
        raise VimuError(
            f"expected seconds, got {shift!r}", source=source, field=f"{name}.timeshift_cam_imu"
        ) from None
    topic = entry.get("rostopic")
    return CamchainEntry(name, cam, shift, None if topic is None else str(topic), extrinsics_from)


INVERTED = "T_imu_cam (camera -> IMU, inverted)"


def _body_cam(name: str, entry: Mapping, source) -> tuple[np.ndarray, np.ndarray, str]:
    """(R_body_cam, p_body_cam, key used) from ``T_cam_imu`` or its inverse ``T_imu_cam``."""
    forward = inverse = None
    if "T_cam_imu" in entry:
        R_cam_body, p_cam_body = split_homogeneous(
            entry["T_cam_imu"], source=source, field=f"{name}.T_cam_imu"
        )
        forward = (R_cam_body.T, -R_cam_body.T @ p_cam_body)
    if "T_imu_cam" in entry:
        inverse = split_homogeneous(entry["T_imu_cam"], source=source, field=f"{name}.T_imu_cam")
    if forward is None and inverse is None:
        raise VimuError(
            "missing 'T_cam_imu' (IMU -> camera extrinsics; 'T_imu_cam', its inverse, is accepted too)",
            source=source,
            field=f"{name}.T_cam_imu",
        )
    if forward is not None and inverse is not None:
        if not (
            np.allclose(forward[0], inverse[0], atol=1e-6) and np.allclose(forward[1], inverse[1], atol=1e-6)
        ):
            raise VimuError(
                "T_cam_imu and T_imu_cam are both given and are not each other's inverse; keep one",
                source=source,
                field=f"{name}.T_imu_cam",
            )
    if forward is not None:
        return forward[0], forward[1], "T_cam_imu"
    return inverse[0], inverse[1], INVERTED


def read_camchain(path: str | PathLike) -> dict[str, CamchainEntry]:
    """Read every ``camK`` of a Kalibr camchain YAML, in file order."""
    path = Path(path)
    doc = read_yaml_mapping(path, "camK entries")
    cams = {str(k): v for k, v in doc.items() if str(k).startswith("cam")}
    if not cams:
        raise VimuError(f"no camK entries (keys: {', '.join(map(str, doc))})", source=path)
    return {name: parse_camera_entry(name, entry, source=path) for name, entry in cams.items()}


_WRITE_MODELS = {"radtan": "radtan", "equidistant": "equidistant", "none": "none"}


def camera_entry(model: CameraModel, *, offset_cam_imu_s: float = 0.0, topic: str | None = None) -> dict:
    """The camchain mapping for one camera (plain Python types, for ``yaml.safe_dump``)."""
    entry = {
        "T_cam_imu": [[float(v) for v in row] for row in model.T_cam_body],
        "camera_model": "pinhole",
        "intrinsics": [float(model.fx), float(model.fy), float(model.cx), float(model.cy)],
        "distortion_model": _WRITE_MODELS[model.distortion_model],
        "distortion_coeffs": [float(v) for v in model.distortion],
        "resolution": [int(model.width), int(model.height)],
        "timeshift_cam_imu": float(offset_cam_imu_s),
        "cam_overlaps": [],
    }
    if model.rate_hz is not None:
        entry["rate_hz"] = float(model.rate_hz)
    if topic:
        entry["rostopic"] = topic
    return entry


def write_camchain(path: str | PathLike, cameras: Mapping[str, CamchainEntry]) -> Path:
    """Write a Kalibr camchain YAML (``camK`` keys in the given order)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        name: camera_entry(c.model, offset_cam_imu_s=c.offset_cam_imu_s, topic=c.topic)
        for name, c in cameras.items()
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return path
