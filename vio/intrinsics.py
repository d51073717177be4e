"""Camera intrinsics refined online from the gyro: a rotating camera calibrates itself.

The calibration handed to a VIO is a factory's or a quick Kalibr run's: focal lengths off by
~1 %, the principal point by a few pixels, part of the distortion unmodelled. On the
``realsense`` preset that costs more than anything else but the time offset (docs/vio.md,
"Error budget"): 0.34 % of the path with everything exact, 1.30 % with only the intrinsics as
written. OpenVINS refines the intrinsics in its filter state; here, as for the time offset
(``vimu.vio.timeoffset``), they are estimated beside the graph, from the frames where the
camera turns fast: between two consecutive frames of a pan the image moves by the rotation
the gyro measured, and a wrong focal length, principal point or radial term shows as a
residual of that prediction (Hartley's self-calibration of a rotating camera, with the
rotation known). ``fx, fy, cx, cy, k1`` minimize the predicted-minus-tracked raw pixel
positions (robust loss: translation parallax and KLT slips), within bounds, from the written
values; the pipeline re-undistorts the keyframes' raw pixels with the fitted model.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from vimu.core.sequence import CameraModel
from vimu.vio.camera import Undistorter
from vimu.vio.timeoffset import TimeOffsetEstimator, frame_rotation


def _model(written: CameraModel, q: np.ndarray) -> CameraModel:
    dist = list(written.distortion) or [0.0, 0.0, 0.0, 0.0]
    dist[0] = float(q[4])
    return replace(
        written, fx=float(q[0]), fy=float(q[1]), cx=float(q[2]), cy=float(q[3]), distortion=tuple(dist)
    )


def _vector(model: CameraModel) -> np.ndarray:
    """(fx, fy, cx, cy, k1) of ``model``."""
    return np.array([model.fx, model.fy, model.cx, model.cy, (list(model.distortion) or [0.0])[0]])


def _median_px(residual: np.ndarray) -> float:
    return float(np.median(np.linalg.norm(residual.reshape(-1, 2), axis=1)))


@dataclass
class IntrinsicsEstimator:
    """Online ``fx, fy, cx, cy, k1`` of ``written`` (a radtan pinhole) from fast-turning
    frame pairs (raw pixels) and the gyro's rotation between them (``clock``: its offset and
    bias). min_rate_rad_s: pairs turning slower are not used. points_per_pair: tracks kept per
    pair (spread at random). min_pairs: pairs before the first fit, and new ones before the
    next. max_pairs: pairs kept (oldest dropped). max_focal_rel, max_center_px, max_k1: bounds
    of the fit around the written values."""

    written: CameraModel
    clock: TimeOffsetEstimator
    R_src_cam: np.ndarray
    min_rate_rad_s: float = 0.5
    points_per_pair: int = 40
    min_pairs: int = 20
    max_pairs: int = 200
    max_focal_rel: float = 0.05
    max_center_px: float = 30.0
    max_k1: float = 0.2
    prior_focal_rel: float = 0.01
    prior_center_px: float = 3.0
    prior_k1: float = 0.02
    model: CameraModel | None = None
    history: list[tuple[int, dict]] = field(default_factory=list)
    _pairs: list[tuple[int, int, np.ndarray, np.ndarray]] = field(default_factory=list)
    _new: int = 0
    _last: tuple[int, np.ndarray, np.ndarray] | None = None
    _rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))

    def __post_init__(self) -> None:
        if self.written.distortion_model != "radtan":
            raise ValueError("online intrinsics need a radtan camera")
        self.undistorter = Undistorter(self.written)

    def add_frame(self, t_ns: int, track_ids: np.ndarray, uv_raw: np.ndarray) -> bool:
        """Feed one frame (camera clock, raw pixels of its tracks). True when the fit changed."""
        last, self._last = self._last, (int(t_ns), np.asarray(track_ids), np.asarray(uv_raw))
        if last is None or not self.clock.history:  # the gyro's rotations need the offset first
            return False
        _, ia, ib = np.intersect1d(last[1], track_ids, return_indices=True)
        if len(ia) < self.points_per_pair:
            return False
        theta = self.clock.imu_rotation(np.array([last[0]]), np.array([t_ns]))[0]
        if np.linalg.norm(theta) / ((t_ns - last[0]) * 1e-9) < self.min_rate_rad_s:
            return False
        # Only what a pure rotation explains (translation parallax would bias the fit).
        written = Undistorter(self.written)
        fit = frame_rotation(written.normalized(last[2][ia]), written.normalized(np.asarray(uv_raw)[ib]))
        if fit is None or fit[1] > self.clock.max_parallax_rad:
            return False
        pick = self._rng.choice(len(ia), self.points_per_pair, replace=False)
        self._pairs.append((last[0], int(t_ns), last[2][ia[pick]], np.asarray(uv_raw)[ib[pick]]))
        if len(self._pairs) > self.max_pairs:
            del self._pairs[0]
        self._new += 1
        if len(self._pairs) < self.min_pairs or self._new < self.min_pairs:
            return False
        self._new = 0
        return self._fit(int(t_ns))

    def _fit(self, t_ns: int) -> bool:
        ta = np.array([p[0] for p in self._pairs])
        tb = np.array([p[1] for p in self._pairs])
        # R_ca_cb of every pair from the gyro (in camera a), as matrices (m, 3, 3).
        R = Rotation.from_rotvec(self.clock.imu_rotation(ta, tb) @ self.R_src_cam).as_matrix()
        R = np.repeat(R, self.points_per_pair, axis=0)
        uv_a = np.concatenate([p[2] for p in self._pairs])
        uv_b = np.concatenate([p[3] for p in self._pairs])

        w = self.written
        q0 = _vector(w)
        # A prior at the written values with a factory calibration's spread: what the pans do
        # not observe (pitch is rare in a hand-held walk: fy) stays where it was written.
        prior_sigma = np.array([w.fx, w.fy, 0.0, 0.0, 0.0]) * self.prior_focal_rel
        prior_sigma[2:] = [self.prior_center_px, self.prior_center_px, self.prior_k1]

        def residual(q: np.ndarray) -> np.ndarray:
            und = Undistorter(_model(w, q))
            rays = np.c_[und.normalized(uv_a), np.ones(len(uv_a))]
            in_b = np.einsum("nji,nj->ni", R, rays)  # R_cb_ca r_a = R_ca_cbᵀ r_a
            return np.r_[(und.distort(in_b[:, :2] / in_b[:, 2:]) - uv_b).ravel(), (q - q0) / prior_sigma]

        span = np.array([w.fx, w.fy, 0.0, 0.0, 0.0]) * self.max_focal_rel
        span[2:] = [self.max_center_px, self.max_center_px, self.max_k1]
        start = q0 if self.model is None else _vector(self.model)
        bounds = (q0 - span, q0 + span)
        fit = least_squares(residual, start, bounds=bounds, loss="soft_l1", f_scale=1.0, x_scale=span)
        if not fit.success or np.any(np.isclose(fit.x, q0 - span) | np.isclose(fit.x, q0 + span)):
            return False  # no interior optimum: keep what we had
        self.model = _model(self.written, fit.x)
        self.undistorter = Undistorter(self.model)
        self.history.append(
            (
                t_ns,
                {
                    "fx": self.model.fx,
                    "fy": self.model.fy,
                    "cx": self.model.cx,
                    "cy": self.model.cy,
                    "k1": self.model.distortion[0],
                    "pairs": len(self._pairs),
                    "median_px_written": _median_px(residual(q0)[:-5]),
                    "median_px_fitted": _median_px(fit.fun[:-5]),
                },
            )
        )
        return True
