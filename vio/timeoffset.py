"""Camera–IMU time offset, estimated online from the camera's and the gyro's rotations.

A camera whose stamps are off the IMU clock by ``td`` (``t_imu = t_cam + td``) shows, at
every keyframe, the scene ``td`` earlier or later than the pose the back end puts there: in a
1.4 rad/s pan a 14 ms offset is 1.1°, 12 px at f = 640 px. On the ``realsense`` preset it is
the largest single error of the calibration handed to the VIO (docs/vio.md, "Error budget").

VINS-Mono (Qin & Shen, "Online temporal calibration for monocular visual-inertial systems",
2018) shifts every observation by ``td`` times its image velocity and estimates ``td`` in the
window; OpenVINS keeps it in the filter state. Here the offset is estimated outside the graph,
which keeps the back end's factors those of GTSAM: the rotation between consecutive frames is
measured from the tracked bearings (Kabsch on unit rays, which is exact for a rotation and
nearly so at 20 Hz, where translation parallax is a small fraction of a pan's image motion),
and ``td`` is the shift of the gyro's integrated rotation over the same intervals that
explains them best, with a constant gyro bias solved for at every candidate shift (grid, then
a parabola through the best three). The pipeline adds ``td`` to the camera stamps of the
keyframes it hands to the back end; the rotation between camera and IMU is the calibration's.

Everything here is pure numpy: ``frame_rotation`` per frame pair, ``TimeOffsetEstimator``
accumulates them and re-estimates when enough rotation has been seen.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.types import ImuSamples


def _rays(xy: np.ndarray) -> np.ndarray:
    r = np.c_[xy, np.ones(len(xy))]
    return r / np.linalg.norm(r, axis=1, keepdims=True)


def frame_rotation(
    xy_a: np.ndarray, xy_b: np.ndarray, min_points: int = 20
) -> tuple[np.ndarray, float] | None:
    """Rotation vector (3,) rad of camera a → camera b (``R_a_b``, right-handed, in frame a)
    from matched normalized bearings ``xy_a``, ``xy_b`` (k, 2), and the median angle [rad]
    between the rays of b and the rotated rays of a (how far the motion is from a pure
    rotation: translation parallax); None with fewer than ``min_points`` matches. Kabsch on
    unit rays, then once more on the 80 % that fit best (KLT slips, close points)."""
    if len(xy_a) < min_points:
        return None
    a, b = _rays(xy_a), _rays(xy_b)
    keep = np.ones(len(a), bool)
    for _ in range(2):
        # Rays in b = R_b_a rays in a; Kabsch gives R_b_a.
        u, _, vt = np.linalg.svd(b[keep].T @ a[keep])
        d = np.sign(np.linalg.det(u @ vt))
        R_b_a = u @ np.diag([1.0, 1.0, d]) @ vt
        res = np.linalg.norm(b - a @ R_b_a.T, axis=1)
        keep = res <= np.percentile(res, 80)
    return Rotation.from_matrix(R_b_a.T).as_rotvec(), float(np.median(res))


def _residual(g: np.ndarray, dt: np.ndarray, theta: np.ndarray) -> tuple[float, np.ndarray]:
    """Gyro rotations ``g`` (n, 3) rad against the camera's ``theta`` (n, 3) over intervals
    ``dt`` (n,) s: residual sum of squares and the constant gyro bias (3,) rad/s that
    minimizes it."""
    bias = ((g - theta) * dt[:, None]).sum(0) / (dt**2).sum()
    return float(((g - bias * dt[:, None] - theta) ** 2).sum()), bias


@dataclass
class TimeOffsetEstimator:
    """Online ``td`` (s, ``t_imu = t_cam + td``) from consecutive frames and the gyro.

    imu: the source's samples (gyro in ``src``, rad/s). R_src_cam: (3, 3).
    max_offset_s: the search range ±. max_parallax_rad: frame pairs whose rays a pure rotation
    explains worse than this (median) are not used (1.5e-3 rad: 1 px at f = 640 px; a ground
    robot turning at a corner while driving on is mostly parallax). min_rotation_rad: total
    rotation (sum over frame pairs of |θ|, only pairs turning faster than ``min_rate_rad_s``)
    before the first estimate, and again before each re-estimate. max_pairs: frame pairs kept
    (oldest dropped). offset_sigma_s: the last estimate's σ from the cost's curvature (inf
    before one).
    """

    imu: ImuSamples
    R_src_cam: np.ndarray
    max_offset_s: float = 0.05
    max_parallax_rad: float = 1.5e-3
    min_rate_rad_s: float = 0.3
    min_rotation_rad: float = 1.0
    max_pairs: int = 2000
    step_s: float = 0.001
    offset_s: float = 0.0
    offset_sigma_s: float = np.inf
    history: list[tuple[int, float]] = field(default_factory=list)
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _t: list[tuple[int, int]] = field(default_factory=list)
    _theta: list[np.ndarray] = field(default_factory=list)
    _since: float = 0.0
    _last: tuple[int, np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        t = self.imu.t_ns
        dt = np.diff(t) * 1e-9
        # Cumulative ∫ω dt at every sample (trapezoid), in src; the rotation over a short
        # interval is its difference (small-angle: frame pairs are 50 ms apart).
        self._cum = np.vstack(
            [np.zeros(3), np.cumsum(0.5 * (self.imu.gyro[1:] + self.imu.gyro[:-1]) * dt[:, None], 0)]
        )

    def add_frame(self, t_ns: int, track_ids: np.ndarray, xy: np.ndarray) -> bool:
        """Feed one frame (stamp on the camera clock, its tracks' normalized bearings).
        Returns True when the estimate changed."""
        last, self._last = self._last, (int(t_ns), np.asarray(track_ids), np.asarray(xy))
        if last is None:
            return False
        _, ia, ib = np.intersect1d(last[1], track_ids, return_indices=True)
        fit = frame_rotation(last[2][ia], np.asarray(xy)[ib])
        if fit is None or fit[1] > self.max_parallax_rad:
            return False
        rv = fit[0]
        dt = (t_ns - last[0]) * 1e-9
        if dt <= 0 or np.linalg.norm(rv) / dt < self.min_rate_rad_s:
            return False
        self._t.append((last[0], int(t_ns)))
        self._theta.append(self.R_src_cam @ rv)  # the camera's rotation, in src
        if len(self._t) > self.max_pairs:
            del self._t[0], self._theta[0]
        self._since += float(np.linalg.norm(rv))
        if self._since < self.min_rotation_rad:
            return False
        self._since = 0.0
        return self._estimate()

    def _gyro_rotation(self, t_ns: np.ndarray) -> np.ndarray:
        t = self.imu.t_ns
        return np.stack([np.interp(t_ns, t, self._cum[:, k]) for k in range(3)], axis=-1)

    def _fit(
        self, shift: float, ta: np.ndarray, tb: np.ndarray, theta: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """Residual sum of squares at ``shift`` [s] and the constant gyro bias (3,) solved there."""
        g = self._gyro_rotation(tb + shift * 1e9) - self._gyro_rotation(ta + shift * 1e9)
        return _residual(g, (tb - ta) * 1e-9, theta)

    def imu_rotation(self, ta_ns: np.ndarray, tb_ns: np.ndarray) -> np.ndarray:
        """The gyro's rotation vectors (n, 3) rad in ``src`` between the camera stamps ``ta_ns``
        and ``tb_ns`` (n,), on the IMU clock with the current offset and bias (small angles)."""
        ta = np.asarray(ta_ns, dtype=float) + self.offset_s * 1e9
        tb = np.asarray(tb_ns, dtype=float) + self.offset_s * 1e9
        g = self._gyro_rotation(tb) - self._gyro_rotation(ta)
        return g - self.gyro_bias * ((tb - ta) * 1e-9)[:, None]

    def _estimate(self) -> bool:
        ta = np.array([a for a, _ in self._t], dtype=float)
        tb = np.array([b for _, b in self._t], dtype=float)
        theta = np.array(self._theta)
        shifts = np.arange(-self.max_offset_s, self.max_offset_s + 0.5 * self.step_s, self.step_s)
        # Every shift's gyro rotations in one interpolation (the costly part), then each
        # shift's fit on its own row, as _fit does it.
        offsets = (shifts * 1e9)[:, None]
        g = self._gyro_rotation(tb[None, :] + offsets) - self._gyro_rotation(ta[None, :] + offsets)
        dt = (tb - ta) * 1e-9
        cost = np.array([_residual(row, dt, theta)[0] for row in g])
        k = int(np.argmin(cost))
        if k in (0, len(shifts) - 1):  # no minimum inside the range: keep what we had
            return False
        c0, c1, c2 = cost[k - 1 : k + 2]
        curvature = c0 - 2 * c1 + c2
        if curvature <= 0:
            return False
        self.offset_s = float(shifts[k] + 0.5 * self.step_s * (c0 - c2) / curvature)
        # Least squares near the minimum: σ² = 2 s² / C'' with s² the residual variance per
        # component (3 per pair, less the 3 bias components and the shift).
        dof = max(theta.size - 4, 1)
        self.offset_sigma_s = float(np.sqrt(2.0 * (c1 / dof) * self.step_s**2 / curvature))
        self.gyro_bias = self._fit(self.offset_s, ta, tb, theta)[1]
        self.history.append((int(tb[-1]), self.offset_s))
        return True

    @property
    def offset_ns(self) -> int:
        return int(round(self.offset_s * 1e9))
