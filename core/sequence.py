"""A recording as vimu sees it: IMU streams, cameras, ground truth and metadata.

These are plain typed containers with no file I/O, so ``vio`` and ``eval`` consume a
``Sequence`` without importing ``vimu.datasets``. Readers in ``vimu.datasets`` build them;
image pixels are fetched lazily through a loader object the reader supplies.

Frames and names follow CONVENTIONS.md: ``R_a_b`` rotates vectors from b into a, ``p_a_b``
is the origin of b in a, quaternions are (x, y, z, w), stamps are int64 ns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration, ImuSamples

# A quaternion whose norm is this far from 1 is a corrupt value, not rounding in a file.
_QUAT_NORM_TOL = 1e-2


@dataclass
class PoseTrajectory:
    """Stamped poses ``T_world_body(t)`` of one frame (``body``) in another (``world``).

    t_ns: (n,) int64 ns, strictly increasing.
    p_world_body: (n, 3) m, the origin of ``body`` expressed in ``world``.
    q_world_body_xyzw: (n, 4) unit quaternions (x, y, z, w) rotating ``body`` vectors into
        ``world``; normalized on construction (files carry rounding).
    world, body: the frame names (e.g. ``"area"``/``"device"`` for Tango, ``"world"``/``"body"``).
    repairs: documented repairs a reader applied, e.g. ``{"duplicate_rows_dropped": 431}``.
    """

    t_ns: np.ndarray
    p_world_body: np.ndarray
    q_world_body_xyzw: np.ndarray
    world: str = "world"
    body: str = "body"
    repairs: dict[str, int] = field(default_factory=dict)
    source: str | None = None

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64)
        self.p_world_body = np.asarray(self.p_world_body, dtype=float)
        q = np.asarray(self.q_world_body_xyzw, dtype=float)
        n = self.t_ns.shape[0]
        src = self.source or f"trajectory {self.body}->{self.world}"
        if self.t_ns.ndim != 1 or self.p_world_body.shape != (n, 3) or q.shape != (n, 4):
            raise VimuError(
                f"inconsistent shapes t{self.t_ns.shape} p{self.p_world_body.shape} q{q.shape}", source=src
            )
        if n and np.any(np.diff(self.t_ns) <= 0):
            i = int(np.flatnonzero(np.diff(self.t_ns) <= 0)[0])
            raise VimuError(f"stamps not strictly increasing at pose {i + 1}", source=src, field="t")
        if not (np.all(np.isfinite(self.p_world_body)) and np.all(np.isfinite(q))):
            raise VimuError("contains NaN or inf", source=src, field="pose")
        norm = np.linalg.norm(q, axis=1)
        if n and np.any(np.abs(norm - 1.0) > _QUAT_NORM_TOL):
            i = int(np.flatnonzero(np.abs(norm - 1.0) > _QUAT_NORM_TOL)[0])
            raise VimuError(f"quaternion {i} has norm {norm[i]:.4g}, expected 1", source=src, field="q")
        self.q_world_body_xyzw = q / norm[:, None] if n else q

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t_ns[-1] - self.t_ns[0]) * 1e-9 if len(self) else 0.0

    @property
    def rotations(self) -> Rotation:
        """``R_world_body`` for every pose as one scipy ``Rotation``."""
        return Rotation.from_quat(self.q_world_body_xyzw)

    def slice(self, mask_or_index) -> PoseTrajectory:
        return PoseTrajectory(
            self.t_ns[mask_or_index],
            self.p_world_body[mask_or_index],
            self.q_world_body_xyzw[mask_or_index],
            self.world,
            self.body,
            dict(self.repairs),
            self.source,
        )

    def shifted(self, offset_ns: int) -> PoseTrajectory:
        """The same poses with ``offset_ns`` added to every stamp."""
        out = self.slice(slice(None))
        out.t_ns = self.t_ns + np.int64(offset_ns)
        return out

    def interpolate(self, t_ns: np.ndarray) -> PoseTrajectory:
        """Poses at ``t_ns`` (within the span): linear in position, slerp in rotation."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if len(self) < 2 or t_ns.size and (t_ns.min() < self.t_ns[0] or t_ns.max() > self.t_ns[-1]):
            raise VimuError(
                "requested stamps outside the trajectory span", source=self.source or self.body, field="t"
            )
        # Relative float seconds keep ns precision over hours (CONVENTIONS: time).
        x = (self.t_ns - self.t_ns[0]) * 1e-9
        xq = (t_ns - self.t_ns[0]) * 1e-9
        p = np.stack([np.interp(xq, x, self.p_world_body[:, k]) for k in range(3)], axis=1)
        q = Slerp(x, self.rotations)(xq).as_quat()
        return PoseTrajectory(t_ns, p, q, self.world, self.body, {}, self.source)

    def then(self, R_body_x: np.ndarray, p_body_x: np.ndarray, frame: str) -> PoseTrajectory:
        """Right-compose a fixed transform: ``T_world_x(t) = T_world_body(t) ∘ T_body_x``."""
        R_wb = self.rotations
        R_bx = Rotation.from_matrix(np.asarray(R_body_x, dtype=float))
        p = self.p_world_body + R_wb.apply(np.asarray(p_body_x, dtype=float))
        q = (R_wb * R_bx).as_quat()
        return PoseTrajectory(self.t_ns, p, q, self.world, frame, dict(self.repairs), self.source)


def compose_fixed(
    R_a_w: np.ndarray, p_a_w: np.ndarray, traj: PoseTrajectory, frame: str | None = None
) -> PoseTrajectory:
    """Left-compose a fixed transform: ``T_a_body(t) = T_a_w ∘ T_w_body(t)`` (``a`` named ``frame``)."""
    R = Rotation.from_matrix(np.asarray(R_a_w, dtype=float))
    p = R.apply(traj.p_world_body) + np.asarray(p_a_w, dtype=float)
    q = (R * traj.rotations).as_quat()
    return PoseTrajectory(traj.t_ns, p, q, frame or traj.world, traj.body, dict(traj.repairs), traj.source)


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with radial-tangential (or equidistant) distortion.

    fx, fy, cx, cy: px. width, height: px.
    distortion_model: ``"radtan"`` (OpenCV plumb-bob k1 k2 p1 p2 [k3]), ``"equidistant"``
        (k1..k4) or ``"none"``; distortion: its coefficients.
    R_body_cam: (3, 3) rotation camera → body; p_body_cam: (3,) m, the camera's optical
        centre in the body frame (so ``T_body_cam`` maps camera points into the body).
    rate_hz: nominal frame rate, Hz (``None`` if unknown).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion_model: str = "radtan"
    distortion: tuple[float, ...] = ()
    R_body_cam: np.ndarray = field(default_factory=lambda: np.eye(3))
    p_body_cam: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rate_hz: float | None = None

    def __post_init__(self) -> None:
        if not all(np.isfinite([self.fx, self.fy, self.cx, self.cy])) or self.fx <= 0 or self.fy <= 0:
            raise VimuError(
                f"invalid focal lengths fx={self.fx} fy={self.fy}", source="camera", field="intrinsics"
            )
        if self.width <= 0 or self.height <= 0:
            raise VimuError(
                f"invalid resolution {self.width}x{self.height}", source="camera", field="resolution"
            )
        if self.distortion_model not in ("radtan", "equidistant", "none"):
            raise VimuError(
                f"unknown distortion model {self.distortion_model!r} (expected radtan, equidistant or none)",
                source="camera",
                field="distortion_model",
            )
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))
        R = np.asarray(self.R_body_cam, dtype=float)
        p = np.asarray(self.p_body_cam, dtype=float)
        if R.shape != (3, 3) or p.shape != (3,):
            raise VimuError("T_body_cam must be a (3, 3) rotation and (3,) position", source="camera")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
            raise VimuError("is not a proper rotation matrix", source="camera", field="R_body_cam")
        object.__setattr__(self, "R_body_cam", R)
        object.__setattr__(self, "p_body_cam", p)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix, px."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def T_body_cam(self) -> np.ndarray:
        """(4, 4) homogeneous transform camera → body."""
        T = np.eye(4)
        T[:3, :3] = self.R_body_cam
        T[:3, 3] = self.p_body_cam
        return T

    @property
    def T_cam_body(self) -> np.ndarray:
        """(4, 4) homogeneous transform body → camera (Kalibr's ``T_cam_imu`` with imu0 = body)."""
        T = np.eye(4)
        T[:3, :3] = self.R_body_cam.T
        T[:3, 3] = -self.R_body_cam.T @ self.p_body_cam
        return T


class ImageLoader(Protocol):
    """Lazy access to one camera's frames: ``loader(i)`` returns frame ``i`` as a numpy array
    (``(h, w)`` uint8 grayscale or ``(h, w, 3)`` uint8 RGB), ``len(loader)`` the frame count."""

    def __call__(self, index: int) -> np.ndarray: ...

    def __len__(self) -> int: ...


@dataclass
class CameraStream:
    """One camera: stamps, lazy images and its model.

    t_ns: (n,) int64 ns, strictly increasing (mid-exposure stamps as recorded).
    images: loader returning frame ``i`` (grayscale ``(h, w)`` or RGB ``(h, w, 3)`` uint8).
    model: intrinsics, distortion and ``T_body_cam``; ``None`` only when the source has none
        (``Sequence.require_camera_model`` raises a clear error for consumers that need it).
    time_offset_s: s, added to the frame stamps to put them on the body (IMU) clock,
        ``t_body = t_cam + time_offset_s`` (Kalibr's ``timeshift_cam_imu``); stamps stay as recorded.
    """

    name: str
    t_ns: np.ndarray
    images: Callable[[int], np.ndarray]
    model: CameraModel | None = None
    topic: str | None = None
    time_offset_s: float = 0.0

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64)
        if self.t_ns.ndim != 1:
            raise VimuError("stamps must be one-dimensional", source=self.name, field="t")
        if np.any(np.diff(self.t_ns) <= 0):
            i = int(np.flatnonzero(np.diff(self.t_ns) <= 0)[0])
            raise VimuError(
                f"frame stamps not strictly increasing at frame {i + 1}", source=self.name, field="t"
            )

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def image(self, index: int) -> np.ndarray:
        return self.images(index)

    @property
    def rate_hz(self) -> float | None:
        if self.model is not None and self.model.rate_hz:
            return self.model.rate_hz
        if len(self) < 2:
            return None
        return float(1e9 / np.median(np.diff(self.t_ns)))


@dataclass
class Sequence:
    """A visual-inertial recording.

    imus: named IMU streams (raw as recorded, each in its own frame ``imuK``).
    calibrations: the matching ``ImuCalibration`` per name (may be missing for some names).
    cameras: zero or more ``CameraStream``s, by name (``"cam0"``, ...).
    ground_truth: ``T_world_frame(t)`` of ``ground_truth.body`` (e.g. ``"device"`` for Tango,
        ``"body"`` for EuRoC's imu0), or ``None``.
    metadata: free-form provenance (reader, source path, repairs, notes).
    """

    imus: dict[str, ImuSamples] = field(default_factory=dict)
    calibrations: dict[str, ImuCalibration] = field(default_factory=dict)
    cameras: dict[str, CameraStream] = field(default_factory=dict)
    ground_truth: PoseTrajectory | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def require_camera_model(self, name: str) -> CameraModel:
        cam = self.cameras.get(name)
        if cam is None:
            raise VimuError(
                f"no camera {name!r}; cameras present: {sorted(self.cameras) or 'none'}", source="sequence"
            )
        if cam.model is None:
            raise VimuError(
                "camera has no intrinsics (give a camera_info topic or camchain YAML)", source=name
            )
        return cam.model

    def time_span_ns(self) -> tuple[int, int]:
        """(first, last) stamp over all IMU and camera streams, ns."""
        stamps = [s.t_ns for s in self.imus.values() if len(s)] + [
            c.t_ns for c in self.cameras.values() if len(c)
        ]
        if not stamps:
            raise VimuError("sequence holds no IMU or camera samples", source="sequence")
        return int(min(t[0] for t in stamps)), int(max(t[-1] for t in stamps))

    def summary(self) -> dict[str, Any]:
        """Counts and spans for printing or JSON."""
        return {
            "imus": {
                k: {"samples": len(v), "duration_s": round(v.duration_s, 3)} for k, v in self.imus.items()
            },
            "cameras": {k: {"frames": len(v)} for k, v in self.cameras.items()},
            "ground_truth": None
            if self.ground_truth is None
            else {
                "poses": len(self.ground_truth),
                "frame": f"{self.ground_truth.body} in {self.ground_truth.world}",
                "repairs": self.ground_truth.repairs,
            },
        }
