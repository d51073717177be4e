"""IMU-only dead reckoning (the paper's eq. 11) and the stationary initialization it shares with VIO.

Strapdown navigation from an initial ``NavState``: GTSAM's ``PreintegratedImuMeasurements``
accumulates the rotation, velocity and position increments of the bias-corrected samples and
``predict`` composes them with the initial state and gravity (``MakeSharedU``, world Z up)::

    R_j = R_i ΔR_ij,  v_j = v_i + g Δt + R_i Δv_ij,  p_j = p_i + v_i Δt + ½ g Δt² + R_i Δp_ij

which is eq. 11 summed exactly over the samples. One preintegration from the start is used
(no re-anchoring), so the prediction at every output stamp is the pure IMU solution.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.constants import GRAVITY
from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.vio.preintegration import imu_params, imu_pieces

if TYPE_CHECKING:
    from vimu.fusion.motion import Motion

# A window counts as stationary when the means of its fifths agree within these per axis:
# vibration (a MAV's rotors, a robot's motors) averages out, rotation and acceleration do not.
STILL_GYRO_SPREAD = 0.02  # rad/s
STILL_ACCEL_SPREAD = 0.2  # m/s²
_STILL_PARTS = 5


@dataclass(frozen=True)
class InitialState:
    """Initial attitude and biases of an IMU source from a window of its samples.

    R_world_src: (3, 3), gravity-aligned (world Z up), yaw chosen so that the rotation from
    ``src`` is the smallest one that levels it (yaw is unobservable without other sensors).
    gyro_bias: (3,) rad/s (the mean rate if stationary, else zero). accel_bias: (3,) m/s², only
    the magnitude error along gravity (a tilt and a bias cannot be told apart at rest).
    up_src: (3,) unit vector, "up" in ``src`` (the mean specific force direction).
    stationary: whether the window passed the stillness test. window_ns: (start, stop).
    """

    R_world_src: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    up_src: np.ndarray
    stationary: bool
    window_ns: tuple[int, int]

    def moving(self) -> InitialState:
        """The same window judged moving by other evidence (images): no bias estimates."""
        return replace(self, stationary=False, gyro_bias=np.zeros(3), accel_bias=np.zeros(3))

    def as_dict(self) -> dict:
        return {
            "stationary": self.stationary,
            "window_ns": list(self.window_ns),
            "up_src": self.up_src.tolist(),
            "gyro_bias": self.gyro_bias.tolist(),
            "accel_bias": self.accel_bias.tolist(),
            "roll_pitch_deg": np.degrees(
                Rotation.from_matrix(self.R_world_src).as_euler("ZYX")[1:][::-1]
            ).tolist(),
        }


def initial_state(
    samples: ImuSamples, t_ns: int, window_s: float = 1.0, gravity: float = GRAVITY
) -> InitialState:
    """Attitude and biases from the samples in ``[t_ns − window_s, t_ns]``.

    Stationary window (the means of its fifths agree within ``STILL_GYRO_SPREAD`` and
    ``STILL_ACCEL_SPREAD``): gravity
    direction from the mean specific force, gyro bias from the mean rate. Moving: the mean
    specific force still approximates gravity when the mean acceleration over the window is
    small against g; the gyro bias starts at zero and the VIO's loose priors solve the rest.
    """
    t0 = int(t_ns - round(window_s * 1e9))
    sel = (samples.t_ns >= t0) & (samples.t_ns <= t_ns)
    if sel.sum() < 10:
        raise VimuError(
            f"only {int(sel.sum())} IMU samples in the {window_s:g} s initialization window",
            source=samples.name,
            field="init.window_s",
        )
    gyro, accel = samples.gyro[sel], samples.accel[sel]
    parts = np.array_split(np.arange(gyro.shape[0]), _STILL_PARTS)
    g_means = np.array([gyro[p].mean(axis=0) for p in parts])
    a_means = np.array([accel[p].mean(axis=0) for p in parts])
    stationary = bool(
        np.ptp(g_means, axis=0).max() <= STILL_GYRO_SPREAD
        and np.ptp(a_means, axis=0).max() <= STILL_ACCEL_SPREAD
    )
    f = accel.mean(axis=0)
    up = f / np.linalg.norm(f)
    R, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [up])
    gyro_bias = gyro.mean(axis=0) if stationary else np.zeros(3)
    accel_bias = (np.linalg.norm(f) - gravity) * up if stationary else np.zeros(3)
    return InitialState(
        R.as_matrix(),
        gyro_bias,
        accel_bias,
        up,
        stationary,
        (int(samples.t_ns[sel][0]), int(samples.t_ns[sel][-1])),
    )


def dead_reckon(
    samples: ImuSamples,
    t_start_ns: int,
    R_world_src: np.ndarray,
    p_world_src: np.ndarray,
    v_world: np.ndarray,
    gyro_bias: np.ndarray,
    accel_bias: np.ndarray,
    *,
    out_rate_hz: float = 20.0,
    gravity: float = GRAVITY,
) -> tuple[PoseTrajectory, np.ndarray]:
    """Integrate ``samples`` from ``t_start_ns`` with constant biases; poses of ``src`` in world.

    The state given is the one at ``t_start_ns``, which need not be a sample's stamp: the
    first piece runs from it to the next sample (``imu_pieces``), so a start between samples
    is not moved to the next one (that moved the state up to a sample period late: at 105 Hz
    and 0.3 rad/s of rocking, centimetres in 5 s). Returns the trajectory at ``out_rate_hz``
    from the first sample at or after ``t_start_ns`` (plus the last sample) and the
    velocities (n, 3) m/s at the same stamps. Sample intervals longer than 1 s are an error
    (a gap that size is not dead reckoning but guessing).
    """
    if samples.t_ns.size and t_start_ns < samples.t_ns[0]:
        raise VimuError(
            f"the start {t_start_ns} ns is before the first sample ({samples.t_ns[0]} ns)",
            source=samples.name,
            field="t_start_ns",
        )
    sel = samples.t_ns >= t_start_ns
    t = samples.t_ns[sel]
    if t.size < 2:
        raise VimuError("fewer than 2 IMU samples after the start", source=samples.name, field="t")
    dt = np.diff(t) * 1e-9
    if dt.max() > 1.0:
        raise VimuError(f"gap of {dt.max():.3g} s in the IMU stream", source=samples.name, field="t")
    params = imu_params(gravity=gravity)  # covariances do not change the mean prediction
    bias = gtsam.imuBias.ConstantBias(np.asarray(accel_bias, float), np.asarray(gyro_bias, float))
    pim = gtsam.PreintegratedImuMeasurements(params, bias)
    start = gtsam.NavState(
        gtsam.Rot3(np.asarray(R_world_src, float)), np.asarray(p_world_src, float), v_world
    )
    starts, gyro, accel, dt = imu_pieces(samples, int(t_start_ns), int(t[-1]))
    step = int(round(1e9 / out_rate_hz))
    next_out = t[0]  # outputs on the samples' grid, as the run's stamps always were
    stamps, poses, vels = [], [], []
    # GTSAM integrates one piece per call: this loop is the integrator itself. A pose is taken
    # at the start of a piece once per output step, and at the end.
    for k in range(starts.size + 1):
        t_k = starts[k] if k < starts.size else t[-1]
        if t_k >= next_out or k == starts.size:
            nav = pim.predict(start, bias) if k else start
            stamps.append(t_k)
            poses.append(nav.pose())
            vels.append(nav.velocity())
            next_out = t_k + step
        if k < starts.size:
            pim.integrateMeasurement(accel[k], gyro[k], dt[k])
    q = np.array([Rotation.from_matrix(p.rotation().matrix()).as_quat() for p in poses])
    p = np.array([pp.translation() for pp in poses])
    return PoseTrajectory(np.array(stamps), p, q, "world", samples.frame), np.array(vels)


@dataclass(frozen=True)
class Drift:
    """Dead-reckoning error ``after_s`` seconds after a ground-truth-anchored start.

    heading_error_deg: change of heading (yaw about world up) of the estimate minus that of
    the ground truth over the interval, wrapped to ±180°. position_error_m: horizontal and 3-D
    distance between estimate and ground truth at the end (the unknown gt-body ↔ IMU lever
    arm, ~0.1 m on MagPIE, is not modelled). gt_path_m: distance the ground truth travelled.
    """

    after_s: float
    heading_error_deg: float
    position_error_m: float
    horizontal_error_m: float
    gt_path_m: float
    trajectory: PoseTrajectory

    def as_dict(self) -> dict:
        return {
            k: getattr(self, k)
            for k in ("after_s", "heading_error_deg", "position_error_m", "horizontal_error_m", "gt_path_m")
        }


def _yaw(R: np.ndarray) -> np.ndarray:
    # Heading of the body x-projection is frame-dependent; the yaw of a relative rotation
    # about world z is not, for a vehicle that stays level.
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def drift_against_ground_truth(
    samples: ImuSamples,
    gt: PoseTrajectory,
    R_gt_src: np.ndarray,
    t0_ns: int,
    after_s: float = 60.0,
    window_s: float = 1.5,
) -> Drift:
    """Dead reckoning from ``t0_ns`` anchored to the ground truth, and its error ``after_s`` later.

    Start: position of the ground truth; heading from the ground truth's attitude composed with
    ``R_gt_src`` (src → gt body, e.g. from ``vimu.fusion.extrinsics.align_gt_imu``); roll and
    pitch from the IMU's own levelling (a 1° tilt error would add 0.17 m/s² of fake
    acceleration); velocity zero and biases from the stationary window before ``t0_ns``.
    """
    init = initial_state(samples, t0_ns, window_s)
    if not init.stationary:
        raise VimuError("the window before the start is not stationary", source=samples.name, field="t0")
    g0 = gt.interpolate(np.array([t0_ns]))
    R_gt = g0.rotations.as_matrix()[0] @ R_gt_src
    # Keep the ground truth's heading, level with the IMU's gravity direction.
    fix, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [R_gt @ init.up_src])
    R0 = fix.as_matrix() @ R_gt
    samples = samples.slice(samples.t_ns <= t0_ns + int(after_s * 1e9) + 1)
    traj, _ = dead_reckon(
        samples, t0_ns, R0, g0.p_world_body[0], np.zeros(3), init.gyro_bias, init.accel_bias
    )
    t_end = int(traj.t_ns[-1])
    ends = gt.interpolate(np.array([t0_ns, t_end]))
    R_e = traj.rotations.as_matrix()
    R_g = ends.rotations.as_matrix()
    d_est = _yaw(R_e[-1] @ R_e[0].T)
    d_gt = _yaw(R_g[1] @ R_g[0].T)
    heading = float(np.degrees((d_est - d_gt + np.pi) % (2 * np.pi) - np.pi))
    err = traj.p_world_body[-1] - ends.p_world_body[1]
    inside = gt.slice((gt.t_ns >= t0_ns) & (gt.t_ns <= t_end))
    path = float(np.linalg.norm(np.diff(inside.p_world_body, axis=0), axis=1).sum())
    return Drift(
        (t_end - t0_ns) * 1e-9,
        heading,
        float(np.linalg.norm(err)),
        float(np.linalg.norm(err[:2])),
        path,
        traj,
    )


def errors_along_motion(
    imu: ImuSamples, calib: ImuCalibration, motion: Motion, starts_ns: np.ndarray, window_s: float = 5.0
) -> np.ndarray:
    """m, (k,): ``imu`` dead-reckoned from ``motion``'s true state at each of ``starts_ns``
    (body clock) for ``window_s``, the end position's error against the motion.

    imu: the corrected readings (``vimu.fusion.correction.correct``) of ``calib``'s IMU, on its
    own clock (``calib.time_offset_s`` puts it on the body's). The start state is the IMU's
    own: attitude ``R_world_body R_body_imu``, position and velocity at its lever arm, biases
    zero. A check that an IMU and a truth agree before VIO is judged on them: readings
    simulated along a :class:`vimu.fusion.motion.SampledMotion` come back to it within
    millimetres, rates differenced from recorded poses drift by decimetres.
    """
    imu = replace(imu, t_ns=imu.t_ns + int(round(calib.time_offset_s * 1e9)))
    r = calib.p_body_imu
    errors = []
    for t0 in np.asarray(starts_ns, dtype=np.int64):
        s = motion.state(np.array([t0]))
        R, p, v, w = s.R_world_body[0], s.p_world_body[0], s.v_world[0], s.omega_body[0]
        sub = imu.slice(imu.t_ns <= t0 + int(window_s * 1e9))  # the sample before t0 starts it
        traj, _ = dead_reckon(
            sub, int(t0), R @ calib.R_body_imu, p + R @ r, v + R @ np.cross(w, r), np.zeros(3), np.zeros(3)
        )
        end = motion.state(traj.t_ns[-1:])
        errors.append(np.linalg.norm(traj.p_world_body[-1] - end.p_world_body[0] - end.R_world_body[0] @ r))
    return np.array(errors)
