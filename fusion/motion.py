"""Rigid-body motion models with analytically exact, mutually consistent derivatives.

A motion gives, at any stamps, the body pose in the world and its first and second
derivatives, so that IMU samples computed from it (``vimu.fusion.simulate``) are exact
derivatives of the ground truth — no numerical differentiation anywhere.

Time (CONVENTIONS: time): :meth:`Motion.state` takes int64 ns stamps on the recording clock;
the models work in float seconds since their origin ``t0_ns`` (``t_s = (t_ns − t0_ns)·1e-9``,
subtracted in int64 first so precision does not depend on the epoch). :meth:`Motion.state_s`
takes those float seconds directly.

Models
------
- :class:`Static`: a fixed pose.
- :class:`ConstantTwist`: constant body-frame angular and linear velocity (a screw motion:
  a circle, a helix or a straight line), in closed form.
- :class:`SplineTrajectory`: a C4 quintic B-spline path through waypoints, traversed with a
  smooth time law (stationary window, C3 speed ramp, cruise, ramp down, stationary end), with
  attitude from Z-Y-X Euler angles (yaw optionally following the path heading) splined over
  the same path parameter. Builders: :func:`ground_robot` (planar, yaw = heading) and
  :func:`handheld` (6-DoF), both from waypoints.
- :class:`SampledMotion`: through a recorded ground truth's poses, low-passed and splined
  (simulated IMUs along a real drive's path).

Example::

    from vimu.fusion.motion import ground_robot, hallway_loop
    motion = ground_robot(hallway_loop(), speed=0.6, still_start_s=2.0)
    s = motion.state(t_ns)          # KinematicState, all (n, ...) arrays
    f_body = s.specific_force_body()  # what an ideal accelerometer at the body origin reads
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.spatial.transform import Rotation

from vimu.core.constants import GRAVITY_WORLD
from vimu.core.errors import VimuError


@dataclass(frozen=True)
class KinematicState:
    """The body's motion at ``n`` stamps (all arrays share the leading ``n``).

    t_ns: (n,) int64 ns on the recording clock.
    R_world_body: (n, 3, 3) rotation body → world.
    p_world_body: (n, 3) m, body origin in world.
    v_world: (n, 3) m/s, velocity of the body origin, world frame.
    a_world: (n, 3) m/s², kinematic acceleration of the body origin, world frame (no gravity).
    omega_body: (n, 3) rad/s, angular velocity of body w.r.t. world, in body (``Ṙ = R [ω]×``).
    alpha_body: (n, 3) rad/s², ``d/dt omega_body`` (body components; equals ``Rᵀ dω_world/dt``).
    """

    t_ns: np.ndarray
    R_world_body: np.ndarray
    p_world_body: np.ndarray
    v_world: np.ndarray
    a_world: np.ndarray
    omega_body: np.ndarray
    alpha_body: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def specific_force_body(self, g_world: np.ndarray = GRAVITY_WORLD) -> np.ndarray:
        """(n, 3) m/s², ``f = R_body_world (a_world − g_world)`` at the body origin."""
        return np.einsum("nji,nj->ni", self.R_world_body, self.a_world - g_world)

    def quat_world_body_xyzw(self) -> np.ndarray:
        """(n, 4) unit quaternions (x, y, z, w) of ``R_world_body``."""
        return Rotation.from_matrix(self.R_world_body).as_quat()

    def slice(self, index) -> KinematicState:
        return KinematicState(*(getattr(self, f)[index] for f in self.__dataclass_fields__))


class Motion(ABC):
    """A rigid-body motion; subclasses implement :meth:`_evaluate` on float seconds."""

    #: ns stamp of the model's time origin (t_s = 0).
    t0_ns: int = 0

    @property
    def duration_s(self) -> float | None:
        """Natural length of the motion in s (after it, the motion holds still), or None if unbounded."""
        return None

    def state(self, t_ns: np.ndarray) -> KinematicState:
        """The motion at int64 ns stamps ``t_ns`` (n,)."""
        t_ns = np.atleast_1d(np.asarray(t_ns))
        if not np.issubdtype(t_ns.dtype, np.integer):
            raise VimuError(f"stamps must be int64 ns, got dtype {t_ns.dtype}", source="motion", field="t_ns")
        t_ns = t_ns.astype(np.int64)
        t_s = (t_ns - np.int64(self.t0_ns)).astype(float) * 1e-9
        return KinematicState(t_ns, *self._evaluate(t_s))

    def state_s(self, t_s: np.ndarray) -> KinematicState:
        """The motion at float seconds since ``t0_ns`` (n,); ``t_ns`` is rounded to the nearest ns."""
        t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
        t_ns = np.int64(self.t0_ns) + np.round(t_s * 1e9).astype(np.int64)
        return KinematicState(t_ns, *self._evaluate(t_s))

    @abstractmethod
    def _evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, ...]:
        """(R_world_body, p_world_body, v_world, a_world, omega_body, alpha_body) at ``t_s`` (n,)."""


def _as_rotation_matrix(R: np.ndarray | None, field_name: str) -> np.ndarray:
    R = np.eye(3) if R is None else np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise VimuError("is not a proper 3x3 rotation matrix", source="motion", field=field_name)
    return R


def _vector3(v, field_name: str) -> np.ndarray:
    v = np.zeros(3) if v is None else np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise VimuError(f"expected 3 finite numbers, got shape {v.shape}", source="motion", field=field_name)
    return v


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) → (..., 3, 3) cross-product matrices ``[v]×``."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], -1),
            np.stack([v[..., 2], z, -v[..., 0]], -1),
            np.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


@dataclass(frozen=True)
class Static(Motion):
    """The body held at one pose: ``R_world_body`` (3, 3), ``p_world_body`` (3,) m."""

    R_world_body: np.ndarray = field(default_factory=lambda: np.eye(3))
    p_world_body: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t0_ns: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "R_world_body", _as_rotation_matrix(self.R_world_body, "R_world_body"))
        object.__setattr__(self, "p_world_body", _vector3(self.p_world_body, "p_world_body"))

    def _evaluate(self, t_s):
        n = t_s.shape[0]
        # Read-only broadcast views: no per-sample memory for a pose that never changes.
        zeros = np.broadcast_to(np.zeros(3), (n, 3))
        R = np.broadcast_to(self.R_world_body, (n, 3, 3))
        return R, np.broadcast_to(self.p_world_body, (n, 3)), zeros, zeros, zeros, zeros


@dataclass(frozen=True)
class ConstantTwist(Motion):
    """Constant body-frame twist: ``ω_body`` (3,) rad/s and ``v_body`` (3,) m/s, from pose (R0, p0) at t=0.

    Closed form: ``R(t) = R0 Exp(ω t)``, ``p(t) = p0 + R0 G(t) v`` with
    ``G(t) = ∫₀ᵗ Exp(ω s) ds``; ``v_world = R v``, ``a_world = R (ω × v)``, ``α = 0``.
    ``ω = (0, 0, w)`` with ``v = (u, 0, 0)`` drives a horizontal circle of radius ``u/w``.
    """

    omega_body: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_body: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R0_world_body: np.ndarray = field(default_factory=lambda: np.eye(3))
    p0_world_body: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t0_ns: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega_body", _vector3(self.omega_body, "omega_body"))
        object.__setattr__(self, "v_body", _vector3(self.v_body, "v_body"))
        object.__setattr__(self, "R0_world_body", _as_rotation_matrix(self.R0_world_body, "R0_world_body"))
        object.__setattr__(self, "p0_world_body", _vector3(self.p0_world_body, "p0_world_body"))

    def _evaluate(self, t_s):
        w = self.omega_body
        W = skew(w)
        W2 = W @ W
        speed = float(np.linalg.norm(w))
        t = t_s[:, None, None]
        if speed < 1e-9:
            # Series of Exp and its integral: exact to rounding for |ω t| this small.
            E = np.eye(3) + t * W + 0.5 * t**2 * W2
            G = t * np.eye(3) + 0.5 * t**2 * W + t**3 / 6.0 * W2
        else:
            th = speed * t
            E = np.eye(3) + np.sin(th) / speed * W + (1.0 - np.cos(th)) / speed**2 * W2
            G = t * np.eye(3) + (1.0 - np.cos(th)) / speed**2 * W + (t - np.sin(th) / speed) / speed**2 * W2
        R = np.einsum("ij,njk->nik", self.R0_world_body, E)
        p = self.p0_world_body + np.einsum("ij,njk,k->ni", self.R0_world_body, G, self.v_body)
        v = np.einsum("nij,j->ni", R, self.v_body)
        a = np.einsum("nij,j->ni", R, np.cross(w, self.v_body))
        n = t_s.shape[0]
        return R, p, v, a, np.broadcast_to(w, (n, 3)).copy(), np.zeros((n, 3))


@dataclass(frozen=True)
class TimeLaw:
    """Path parameter ``s(t)``: still, C3 ramp up to ``cruise``, cruise, ramp down, still.

    still_start_s: seconds held at s = 0 before moving; ramp_s: seconds of each speed ramp;
    cruise: ds/dt during cruise (path units/s; m/s for a chord-length path);
    length: total path parameter to travel; still_end_s: seconds held at ``length`` after stopping.
    The ramp's speed follows the septic smoothstep ``h(x) = 35x⁴ − 84x⁵ + 70x⁶ − 20x⁷``, whose
    first three derivatives vanish at both ends, so acceleration and jerk are continuous.
    """

    still_start_s: float
    ramp_s: float
    cruise: float
    length: float
    still_end_s: float = 0.0

    @property
    def cruise_s(self) -> float:
        return self.length / self.cruise - self.ramp_s  # each ramp covers cruise·ramp_s/2

    @property
    def duration_s(self) -> float:
        return self.still_start_s + 2.0 * self.ramp_s + self.cruise_s + self.still_end_s

    @classmethod
    def fit(
        cls,
        length: float,
        *,
        speed: float | None,
        duration_s: float | None,
        still_start_s: float,
        ramp_s: float,
        still_end_s: float,
    ) -> TimeLaw:
        """A law covering ``length`` at ``speed``, or exactly in ``duration_s`` (then speed follows)."""
        if (speed is None) == (duration_s is None):
            raise VimuError("give exactly one of speed and duration_s", source="motion", field="speed")
        if min(still_start_s, ramp_s, still_end_s) < 0 or ramp_s == 0:
            raise VimuError("still windows must be >= 0 and ramp_s > 0", source="motion", field="ramp_s")
        if duration_s is not None:
            moving = duration_s - still_start_s - still_end_s - ramp_s
            if moving <= ramp_s:
                raise VimuError(
                    f"duration {duration_s} s leaves no time to move after the still windows and ramps",
                    source="motion",
                    field="duration_s",
                )
            speed = length / moving
        if speed <= 0:
            raise VimuError("speed must be > 0", source="motion", field="speed")
        law = cls(still_start_s, ramp_s, float(speed), float(length), still_end_s)
        if law.cruise_s < 0:
            raise VimuError(
                f"path of length {length:.3g} too short for two {ramp_s} s ramps at {speed:.3g}/s",
                source="motion",
                field="ramp_s",
            )
        return law

    def __call__(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, ds/dt, d²s/dt²) at ``t_s`` (n,)."""
        T, c = self.ramp_s, self.cruise
        t1 = self.still_start_s
        t2 = t1 + T + self.cruise_s  # start of ramp down
        s_ramp = 0.5 * c * T

        def ramp(x):  # x in [0, 1]: distance, speed, accel of the ramp up
            h = x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)
            dh = 140 * x**3 * (1 - x) ** 3
            H = x**5 * (7 - 14 * x + 10 * x**2 - 2.5 * x**3)
            return c * T * H, c * h, c * dh / T

        s = np.zeros_like(t_s)
        sd = np.zeros_like(t_s)
        sdd = np.zeros_like(t_s)
        up = (t_s > t1) & (t_s < t1 + T)
        s[up], sd[up], sdd[up] = ramp((t_s[up] - t1) / T)
        cruise = (t_s >= t1 + T) & (t_s <= t2)
        s[cruise] = s_ramp + c * (t_s[cruise] - t1 - T)
        sd[cruise] = c
        down = (t_s > t2) & (t_s < t2 + T)
        # Ramp down is the ramp up mirrored in time and distance (so its acceleration flips sign).
        a, b, e = ramp((t2 + T - t_s[down]) / T)
        s[down], sd[down], sdd[down] = self.length - a, b, -e
        s[t_s >= t2 + T] = self.length
        return s, sd, sdd


def _euler_zyx(yaw, pitch, roll, dyaw, dpitch, droll, ddyaw, ddpitch, ddroll):
    """R = Rz(yaw) Ry(pitch) Rx(roll) with body angular velocity and acceleration, all (n,)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty(yaw.shape + (3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    w = np.stack(
        [
            droll - dyaw * sp,
            dpitch * cr + dyaw * cp * sr,
            -dpitch * sr + dyaw * cp * cr,
        ],
        -1,
    )
    alpha = np.stack(
        [
            ddroll - ddyaw * sp - dyaw * dpitch * cp,
            ddpitch * cr
            - dpitch * droll * sr
            + ddyaw * cp * sr
            - dyaw * dpitch * sp * sr
            + dyaw * droll * cp * cr,
            -ddpitch * sr
            - dpitch * droll * cr
            + ddyaw * cp * cr
            - dyaw * dpitch * sp * cr
            - dyaw * droll * cp * sr,
        ],
        -1,
    )
    return R, w, alpha


@dataclass(frozen=True)
class SplineTrajectory(Motion):
    """A path ``P(u)`` traversed with ``u = law(t)``, attitude from Z-Y-X Euler angles over ``u``.

    path: B-spline u → (3,) m, world frame (quintic for >= 6 waypoints: C4).
    law: the :class:`TimeLaw` giving u, du/dt, d²u/dt².
    angles: optional B-spline u → (yaw_offset, pitch, roll) rad; zeros if None.
    follow_heading: yaw = atan2(P'_y, P'_x) + yaw_offset (heading of the path's tangent);
        otherwise yaw = yaw_offset.
    The chain rule is applied analytically: ``v = P' u̇``, ``a = P'' u̇² + P' ü`` and likewise
    for the angles (the heading's second derivative uses P'''), so all derivatives are exact.
    """

    path: BSpline
    law: TimeLaw
    angles: BSpline | None = None
    follow_heading: bool = True
    t0_ns: int = 0

    @property
    def duration_s(self) -> float:
        return self.law.duration_s

    def _evaluate(self, t_s):
        u, ud, udd = self.law(t_s)
        P1, P2 = self.path(u, 1), self.path(u, 2)
        p = self.path(u)
        v = P1 * ud[:, None]
        a = P2 * (ud**2)[:, None] + P1 * udd[:, None]
        n = t_s.shape[0]
        if self.angles is not None:
            E0, E1, E2 = self.angles(u), self.angles(u, 1), self.angles(u, 2)
        else:
            E0 = E1 = E2 = np.zeros((n, 3))
        yaw, dyaw_du, ddyaw_du = E0[:, 0].copy(), E1[:, 0].copy(), E2[:, 0].copy()
        if self.follow_heading:
            P3 = self.path(u, 3)
            x1, y1, x2, y2, x3, y3 = P1[:, 0], P1[:, 1], P2[:, 0], P2[:, 1], P3[:, 0], P3[:, 1]
            q = x1**2 + y1**2
            num = x1 * y2 - y1 * x2
            yaw += np.arctan2(y1, x1)
            dyaw_du += num / q
            ddyaw_du += ((x1 * y3 - y1 * x3) * q - num * 2.0 * (x1 * x2 + y1 * y2)) / q**2
        d1 = np.stack([dyaw_du, E1[:, 1], E1[:, 2]], -1)
        d2 = np.stack([ddyaw_du, E2[:, 1], E2[:, 2]], -1)
        dt1 = d1 * ud[:, None]
        dt2 = d2 * (ud**2)[:, None] + d1 * udd[:, None]
        R, w, alpha = _euler_zyx(yaw, E0[:, 1], E0[:, 2], *dt1.T, *dt2.T)
        return R, p, v, a, w, alpha


@dataclass(frozen=True)
class SampledMotion(Motion):
    """A motion through sampled poses (a recorded ground truth), low-passed and splined, so
    that IMU readings simulated along it integrate back to it.

    position: quintic B-spline t_s → (3,) m, world. angles: quintic B-spline t_s → the Z-Y-X
    Euler angles (yaw unwrapped, pitch, roll) rad of ``R_world_base = R_world_body · R_base_bodyᵀ``;
    R_base_body: (3, 3), the body's attitude at the first sample (so the angles stay far from
    gimbal lock for a vehicle that mostly yaws). span_s: the samples' span; beyond it the
    splines extrapolate, so simulate inside it.
    """

    position: BSpline
    angles: BSpline
    R_base_body: np.ndarray
    span_s: float
    t0_ns: int = 0

    @property
    def duration_s(self) -> float:
        return self.span_s

    @classmethod
    def from_poses(
        cls,
        t_ns: np.ndarray,
        R_world_body: Rotation,
        p_world_body: np.ndarray,
        *,
        smooth_s: float = 0.05,
        step_ns: int = 5_000_000,
    ) -> SampledMotion:
        """Poses at int64 ``t_ns`` (n,), increasing: ``R_world_body`` (n rotations) and
        ``p_world_body`` (n, 3) m. They are resampled every ``step_ns`` (position linear,
        attitude slerp), low-passed with a Gaussian of σ ``smooth_s`` s (0: not at all; twice
        differentiated, a tracker's millimetre jitter would otherwise dominate the acceleration)
        and interpolated by quintic splines, which give the derivatives.

        Differencing the raw poses at an IMU's stamps instead does not integrate back: on
        Tango's truth of talbot_ugv_1 such rates drift 0.1–0.3° in 5 s (docs/vio.md)."""
        from scipy.ndimage import gaussian_filter1d
        from scipy.spatial.transform import Slerp

        t_ns = np.asarray(t_ns, dtype=np.int64)
        if t_ns.size < 6 or np.any(np.diff(t_ns) <= 0):
            raise VimuError("needs at least 6 poses with increasing stamps", source="motion", field="t_ns")
        grid = np.arange(t_ns[0], t_ns[-1] + 1, step_ns, dtype=np.int64)
        t_s = (grid - t_ns[0]).astype(float) * 1e-9
        p_ref = np.asarray(p_world_body, dtype=float)
        p = np.stack([np.interp(grid, t_ns, p_ref[:, k]) for k in range(3)], axis=1)
        R_grid = Slerp(t_ns, R_world_body)(grid)
        R_base_body = R_grid[0].as_matrix()
        euler = (R_grid * Rotation.from_matrix(R_base_body).inv()).as_euler("ZYX")
        euler[:, 0] = np.unwrap(euler[:, 0])
        if np.abs(euler[:, 1]).max() > np.radians(80.0):
            raise VimuError(
                "the attitude pitches by more than 80° from its first sample (Euler angles degenerate)",
                source="motion",
                field="R_world_body",
            )
        if smooth_s > 0:
            sigma = smooth_s / (step_ns * 1e-9)
            p = gaussian_filter1d(p, sigma, axis=0, mode="nearest")
            euler = gaussian_filter1d(euler, sigma, axis=0, mode="nearest")
        return cls(
            make_interp_spline(t_s, p, k=5),
            make_interp_spline(t_s, euler, k=5),
            R_base_body,
            float(t_s[-1]),
            int(t_ns[0]),
        )

    def _evaluate(self, t_s):
        p, v, a = self.position(t_s), self.position(t_s, 1), self.position(t_s, 2)
        E0, E1, E2 = self.angles(t_s), self.angles(t_s, 1), self.angles(t_s, 2)
        R, w, alpha = _euler_zyx(*E0.T, *E1.T, *E2.T)
        # Base-frame rates as rows: times R_base_body gives the body frame's (as ``Mounted``).
        return R @ self.R_base_body, p, v, a, w @ self.R_base_body, alpha @ self.R_base_body


def _chord_spline(values: np.ndarray, u: np.ndarray) -> BSpline:
    """Interpolating B-spline of degree min(5, n−1) through ``values`` (n, d) at knots ``u`` (n,)."""
    k = min(5, values.shape[0] - 1)
    return make_interp_spline(u, values, k=k)


def _chord_parameter(points: np.ndarray, source: str) -> np.ndarray:
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.any(steps < 1e-6):
        i = int(np.flatnonzero(steps < 1e-6)[0])
        raise VimuError(f"waypoints {i} and {i + 1} coincide", source=source, field="waypoints")
    return np.concatenate([[0.0], np.cumsum(steps)])


def _waypoints(waypoints, min_dim: int, source: str) -> np.ndarray:
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 2 or w.shape[0] < 2 or w.shape[1] not in (min_dim, 3):
        raise VimuError(
            f"expected an (n >= 2, {min_dim} or 3) array of waypoints, got shape {w.shape}",
            source=source,
            field="waypoints",
        )
    if not np.all(np.isfinite(w)):
        raise VimuError("contains NaN or inf", source=source, field="waypoints")
    return w


def _check_heading(path: BSpline, length: float, source: str) -> None:
    # Heading is undefined where the horizontal tangent vanishes (a cusp or a vertical segment).
    u = np.linspace(0.0, length, 20001)
    horiz = np.linalg.norm(path(u, 1)[:, :2], axis=1)
    if horiz.min() < 1e-3:
        raise VimuError(
            f"the path's horizontal direction vanishes near u={u[horiz.argmin()]:.3g} m: "
            "heading is undefined; spread the waypoints out",
            source=source,
            field="waypoints",
        )


def ground_robot(
    waypoints,
    *,
    speed: float | None = None,
    duration_s: float | None = None,
    still_start_s: float = 2.0,
    ramp_s: float = 2.0,
    still_end_s: float = 1.0,
    height: float | None = None,
    t0_ns: int = 0,
) -> SplineTrajectory:
    """A planar ground-robot drive through ``waypoints`` (n, 2|3) m (world x, y[, z]).

    Yaw follows the velocity heading, pitch = roll = 0, z = ``height`` (default: the first
    waypoint's z, else 0). The robot stands still for ``still_start_s`` (for VIO
    initialization), ramps up to ``speed`` m/s in ``ramp_s``, drives, ramps down and stands
    still for ``still_end_s``. ``speed`` defaults to 0.5 m/s; give ``duration_s`` instead to fix
    the total length in time (not both). Speed is nominal: the path is parametrized by chord length, so
    ``|v| = |P'(u)|·u̇`` differs from ``speed`` by the spline's few-% stretch between waypoints.
    """
    w = _waypoints(waypoints, 2, "ground_robot")
    z = float(w[0, 2]) if height is None and w.shape[1] == 3 else float(height or 0.0)
    xy = w[:, :2]
    u = _chord_parameter(xy, "ground_robot")
    path_xy = _chord_spline(xy, u)
    # Planar: append a constant z as a spline of the same knots (its derivatives are exactly 0).
    coeffs = np.column_stack([path_xy.c, np.full(path_xy.c.shape[0], z)])
    path = BSpline(path_xy.t, coeffs, path_xy.k)
    _check_heading(path, u[-1], "ground_robot")
    law = TimeLaw.fit(
        u[-1],
        speed=0.5 if speed is None and duration_s is None else speed,
        duration_s=duration_s,
        still_start_s=still_start_s,
        ramp_s=ramp_s,
        still_end_s=still_end_s,
    )
    return SplineTrajectory(path, law, None, True, t0_ns)


def handheld(
    waypoints,
    attitudes=None,
    *,
    speed: float | None = None,
    duration_s: float | None = None,
    still_start_s: float = 2.0,
    ramp_s: float = 1.5,
    still_end_s: float = 1.0,
    sway_rad: float = 0.15,
    t0_ns: int = 0,
) -> SplineTrajectory:
    """A hand-held 6-DoF walk through ``waypoints`` (n, 3) m with yaw following the heading.

    attitudes: (n, 3) rad per waypoint (yaw offset from heading, pitch, roll), splined over
    the path. If None, a deterministic sway of amplitude ``sway_rad`` is used (pitch and roll
    alternating, yaw looking to either side) so all six degrees of freedom are excited.
    Timing as in :func:`ground_robot` (default speed 0.8 m/s, a walking pace).
    """
    w = _waypoints(waypoints, 3, "handheld")
    if w.shape[1] != 3:
        raise VimuError("hand-held waypoints need x, y, z", source="handheld", field="waypoints")
    n = w.shape[0]
    if attitudes is None:
        i = np.arange(n)
        attitudes = sway_rad * np.column_stack(
            [0.5 * np.sin(1.3 * i), np.cos(2.1 * i), np.sin(2.9 * i + 0.5)]
        )
    attitudes = np.asarray(attitudes, dtype=float)
    if attitudes.shape != (n, 3) or not np.all(np.isfinite(attitudes)):
        raise VimuError(
            f"expected ({n}, 3) finite angles, got {attitudes.shape}", source="handheld", field="attitudes"
        )
    u = _chord_parameter(w, "handheld")
    path = _chord_spline(w, u)
    _check_heading(path, u[-1], "handheld")
    law = TimeLaw.fit(
        u[-1],
        speed=0.8 if speed is None and duration_s is None else speed,
        duration_s=duration_s,
        still_start_s=still_start_s,
        ramp_s=ramp_s,
        still_end_s=still_end_s,
    )
    return SplineTrajectory(path, law, _chord_spline(attitudes, u), True, t0_ns)


def hallway_loop(
    length: float = 14.0, width: float = 6.0, laps: int = 1, corner: float = 1.5, spacing: float = 1.0
) -> np.ndarray:
    """Waypoints (m, world x, y) of a counter-clockwise rounded-rectangle loop, ``laps`` times.

    A stand-in for a building's hallway circuit: ``length`` × ``width`` m with quarter-circle
    corners of radius ``corner``, starting and ending at (length/2, 0) heading +y. Waypoints are
    spaced ~``spacing`` m along the loop, so the quintic spline hugs the straights.
    """
    if not (0 < corner < min(length, width) / 2) or laps < 1 or spacing <= 0:
        raise VimuError(
            "need 0 < corner < min(length, width)/2, laps >= 1 and spacing > 0", source="hallway_loop"
        )
    a, b = length / 2 - corner, width / 2 - corner
    arc = np.pi / 2 * corner
    # (length of piece, function of the distance d along it → (x, y)), counter-clockwise from (L/2, 0).
    pieces = []
    for k, ((cx, cy), straight) in enumerate(
        zip([(a, b), (-a, b), (-a, -b), (a, -b)], [b, 2 * a, 2 * b, 2 * a], strict=True)
    ):
        heading = np.pi / 2 * (k + 1)  # direction of travel along the straight before corner k
        x0 = np.array([cx, cy]) + corner * np.array(
            [np.cos(heading - np.pi / 2), np.sin(heading - np.pi / 2)]
        )
        start = x0 - straight * np.array([np.cos(heading), np.sin(heading)])
        pieces.append(
            (straight, lambda d, s=start, h=heading: s + np.multiply.outer(d, [np.cos(h), np.sin(h)]))
        )
        pieces.append(
            (
                arc,
                lambda d, c=(cx, cy), h=heading: (
                    np.array(c)
                    + corner
                    * np.column_stack(
                        [np.cos(h - np.pi / 2 + d / corner), np.sin(h - np.pi / 2 + d / corner)]
                    )
                ),
            )
        )
    pieces.append((b, lambda d: np.array([length / 2, -b]) + np.multiply.outer(d, [0.0, 1.0])))
    total = sum(p[0] for p in pieces)
    d = np.linspace(0.0, total, max(8, int(np.ceil(total / spacing))) + 1)[:-1]
    edges = np.concatenate([[0.0], np.cumsum([p[0] for p in pieces])])
    lap = np.empty((d.size, 2))
    for i, (_, f) in enumerate(pieces):
        sel = (d >= edges[i]) & (d < edges[i + 1])
        lap[sel] = f(d[sel] - edges[i])
    return np.concatenate([np.tile(lap, (laps, 1)), lap[:1]])
