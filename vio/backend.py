"""The VIO back end: a GTSAM factor graph over keyframes, smoothed over a fixed lag.

Read it top to bottom like GTSAM's Python examples:

1. ``imu_params``: continuous-time densities² (CONVENTIONS: noise) times an explicit,
   reported inflation factor → ``PreintegrationCombinedParams``.
2. ``VioBackend.initialize``: priors on the first state X(0), V(0), B(0) (fixed sigmas, or
   the covariances a visual–inertial alignment measured, ``InitialPrior``).
3. ``VioBackend.add_keyframe``: preintegrate the IMU since the last keyframe
   (``PreintegratedCombinedMeasurements``), add a ``CombinedImuFactor``, predict the new
   state with ``NavState`` prediction, add visual factors, optionally zero-velocity factors,
   and update the fixed-lag smoother.

Variables (all in the IMU *source* frame ``src`` — a single IMU or the virtual IMU — because
preintegration happens there; the camera sits at ``T_src_cam``):
X(i) ``T_world_src`` at keyframe i, V(i) velocity of ``src`` in world [m/s], B(i) the
IMU bias (accel, gyro), L(j) a landmark in world [m].

Visual factors: ``GenericProjectionFactorCal3_S2`` with explicit landmarks and a Huber loss,
not smart factors. In a fixed-lag smoother a smart factor spans every pose that saw the
track, so marginalizing one of those poses must remove and re-add the factor; GTSAM's
``IncrementalFixedLagSmoother`` does not do that and fails with indeterminant systems or
stale factors. Explicit landmarks are ordinary variables: they carry a timestamp (their
latest observation) and leave the window with it, which the smoother handles.
Landmarks are created only after a track has ``min_track_obs`` keyframe observations, enough
parallax and a small reprojection error when triangulated from the current estimates.

Smoother: ``IncrementalFixedLagSmoother`` (iSAM2) by default. Fallbacks, both reported in
``VioBackend.stats``: ``smoother: batch`` selects ``BatchFixedLagSmoother`` (Levenberg–
Marquardt over the window, slower but immune to iSAM2's marginalization problems); and if an
update still fails (GTSAM raises for an indeterminant system), the back end restarts the
smoother from the last estimate with priors from it ("reset"), drops its landmarks and
carries on rather than aborting the run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam import (
    BatchFixedLagSmoother,
    FixedLagSmoother,
    FixedLagSmootherKeyTimestampMap,
    IncrementalFixedLagSmoother,
)
from gtsam.symbol_shorthand import B, L, V, X

from vimu.core.constants import GRAVITY
from vimu.core.errors import VimuError
from vimu.core.types import ImuSamples, NoiseDensities

# Bias random walks below these are floored: with a walk as small as a good MEMS part's
# (1e-6 rad/s²/√Hz) iSAM2's Cholesky reports the window indeterminate, and an Allan fit often
# reports 0 for a walk hidden under bias instability. Reported in ``VioBackend.noise_used``.
MIN_GYRO_WALK = 1e-5  # rad/s²/√Hz
MIN_ACCEL_WALK = 1e-4  # m/s³/√Hz


@dataclass(frozen=True)
class BackendParams:
    """Back-end settings (all have the config key of the same name under ``backend:``).

    lag_s: fixed-lag window, s. smoother: ``"incremental"`` (iSAM2) or ``"batch"``.
    noise_inflation: multiplies every IMU density (σ); covariances scale by its square.
    integration_sigma: σ of GTSAM's position-integration noise (``integrationCovariance``
        = σ²·I), a small regularizer of the velocity → position step.
    pixel_sigma: px, isotropic measurement sigma. huber_k: Huber threshold in σ units.
    min_track_obs: keyframe observations before a track becomes a landmark.
    min_parallax_deg: minimum angle between the first and last ray of a new landmark.
    max_reproj_px: triangulation acceptance and the gate for later observations (px).
    min_depth_m, max_depth_m: accepted landmark depth range in every observing camera.
    landmark_prior_sigma: m, weak isotropic prior on a new landmark at its triangulation.
    zero_velocity: add zero-velocity + no-motion factors when IMU and image both say still.
    zupt_gyro_rad_s: stillness threshold on |mean ω − b_g| between keyframes.
    zupt_accel_std: m/s², allowed change of the mean specific force between consecutive
        keyframe intervals on top of 4× the white noise of that mean.
    zupt_flow_px: px, 80th percentile of the feature displacement between keyframes below
        which the image is still.
    prior_*: sigmas of the first state's prior (rotation rad, position m, velocity m/s when
        stationary / moving, gyro bias rad/s, accel bias m/s²); with a measured
        ``InitialPrior`` the stationary ones are its floors.
    gravity: m/s² (``MakeSharedU``: world Z up).
    relinearize_threshold, relinearize_skip: iSAM2 relinearization settings.
    """

    lag_s: float = 3.0
    smoother: str = "incremental"
    noise_inflation: float = 1.0
    integration_sigma: float = 1e-4
    pixel_sigma: float = 1.0
    huber_k: float = 1.345
    min_track_obs: int = 3
    min_parallax_deg: float = 3.0
    max_reproj_px: float = 3.0
    min_depth_m: float = 0.2
    max_depth_m: float = 40.0
    landmark_prior_sigma: float = 2.0
    zero_velocity: bool = True
    zupt_gyro_rad_s: float = 0.005
    zupt_accel_std: float = 0.02
    zupt_flow_px: float = 2.0
    prior_rot_sigma: float = 0.01
    prior_pos_sigma: float = 1e-3
    prior_vel_sigma_static: float = 1e-2
    prior_vel_sigma_moving: float = 1.0
    prior_gyro_bias_sigma: float = 2e-3
    prior_accel_bias_sigma: float = 0.1
    gravity: float = GRAVITY
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1

    def __post_init__(self) -> None:
        if self.smoother not in ("incremental", "batch"):
            raise VimuError(
                f"unknown smoother {self.smoother!r} (expected incremental or batch)",
                source="backend",
                field="smoother",
            )
        for name in ("lag_s", "noise_inflation", "pixel_sigma", "huber_k", "max_reproj_px"):
            if not getattr(self, name) > 0:
                raise VimuError("must be positive", source="backend", field=name)
        if self.min_track_obs < 2:
            raise VimuError("must be at least 2", source="backend", field="min_track_obs")


def noise_used(noise: NoiseDensities, params: BackendParams) -> NoiseDensities:
    """The densities the factors use: inflation × source densities, walks floored."""
    k = params.noise_inflation
    return NoiseDensities(
        k * noise.gyro_white,
        max(k * noise.gyro_walk, MIN_GYRO_WALK),
        k * noise.accel_white,
        max(k * noise.accel_walk, MIN_ACCEL_WALK),
    )


def imu_params(noise: NoiseDensities, params: BackendParams) -> gtsam.PreintegrationCombinedParams:
    """GTSAM preintegration parameters: densities² × inflation² (continuous time, SI)."""
    k2 = params.noise_inflation**2
    I3 = np.eye(3)
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(params.gravity)
    p.setGyroscopeCovariance(k2 * noise.gyro_white**2 * I3)
    p.setAccelerometerCovariance(k2 * noise.accel_white**2 * I3)
    used = noise_used(noise, params)
    p.setBiasOmegaCovariance(used.gyro_walk**2 * I3)
    p.setBiasAccCovariance(used.accel_walk**2 * I3)
    p.setIntegrationCovariance(params.integration_sigma**2 * I3)
    return p


def imu_intervals(samples: ImuSamples, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-order-hold pieces of the IMU signal covering exactly ``[t0_ns, t1_ns]``.

    Returns gyro (m, 3) rad/s, accel (m, 3) m/s² and dt (m,) s: each piece holds the latest
    sample at or before its start (the first piece uses the sample before ``t0_ns`` if any).
    """
    t = samples.t_ns
    lo = int(np.searchsorted(t, t0_ns, side="right")) - 1
    hi = int(np.searchsorted(t, t1_ns, side="left"))
    lo = max(lo, 0)
    idx = np.arange(lo, max(hi, lo + 1))
    starts = np.clip(t[idx], t0_ns, t1_ns)
    ends = np.append(starts[1:], t1_ns)
    dt = (ends - starts) * 1e-9
    keep = dt > 0
    return samples.gyro[idx][keep], samples.accel[idx][keep], dt[keep]


def pose3(R: np.ndarray, p: np.ndarray) -> gtsam.Pose3:
    """GTSAM adapter: (3, 3) rotation and (3,) translation → ``Pose3``."""
    return gtsam.Pose3(gtsam.Rot3(np.asarray(R, dtype=float)), np.asarray(p, dtype=float))


def _floored(cov: np.ndarray, sigma: float) -> np.ndarray:
    """``cov`` (3, 3) with every principal σ raised to at least ``sigma``."""
    lam, vec = np.linalg.eigh(cov)
    return (vec * np.maximum(lam, sigma**2)) @ vec.T


@dataclass
class KeyframeState:
    """The estimate of one keyframe (source frame ``src``, world Z up).

    t_ns: int64 ns. R_world_src: (3, 3). p_world_src: (3,) m. v_world: (3,) m/s.
    accel_bias: (3,) m/s², gyro_bias: (3,) rad/s, both in ``src``.
    """

    t_ns: int
    R_world_src: np.ndarray
    p_world_src: np.ndarray
    v_world: np.ndarray
    accel_bias: np.ndarray
    gyro_bias: np.ndarray


@dataclass(frozen=True)
class InitialPrior:
    """Covariances an initialization measured for the first keyframe (visual–inertial alignment).

    rotation_cov: (3, 3) rad², tangent of ``R_world_src`` in ``src`` (right perturbation, as
    GTSAM's ``Pose3``); only its tilt part is used, yaw is the gauge. velocity_cov: (3, 3)
    (m/s)², world. bias_sigma: (6,) accel m/s² then gyro rad/s (``ConstantBias`` order).
    Correlations between attitude, velocity and bias are not carried over.
    """

    rotation_cov: np.ndarray
    velocity_cov: np.ndarray
    bias_sigma: np.ndarray


@dataclass
class _Track:
    """Keyframe observations of one front-end track: (keyframe index, uv (2,) px)."""

    observations: list[tuple[int, np.ndarray]] = field(default_factory=list)
    landmark: int | None = None


class VioBackend:
    """Keyframe VIO over an IMU source; see the module docstring for the graph.

    imu: the source's samples (frame ``src``); noise: its densities.
    K: (3, 3) px, the undistorted pinhole intrinsics of the front end's ``uv``.
    R_src_cam, p_src_cam: the camera in the IMU source frame (rotation cam → src, m).
    """

    def __init__(
        self,
        imu: ImuSamples,
        noise: NoiseDensities,
        K: np.ndarray,
        R_src_cam: np.ndarray,
        p_src_cam: np.ndarray,
        params: BackendParams | None = None,
        noise_schedule: list | None = None,
    ) -> None:
        self.params = params or BackendParams()
        self.imu = imu
        self.noise = noise
        self.pim_params = imu_params(noise, self.params)
        # (t_ns, densities) from t_ns on: the source's noise model after a change (FDIR exclusions).
        self.pim_schedule = [(int(t), imu_params(n, self.params)) for t, n in (noise_schedule or [])]
        self.noise_used = noise_used(noise, self.params)
        self.imu_rate_hz = float(1e9 / np.median(np.diff(imu.t_ns))) if len(imu) > 1 else 1.0
        K = np.asarray(K, dtype=float)
        self.K = gtsam.Cal3_S2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2])
        self.src_P_cam = pose3(R_src_cam, p_src_cam)
        self.pixel_noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(self.params.huber_k),
            gtsam.noiseModel.Isotropic.Sigma(2, self.params.pixel_sigma),
        )
        self.landmark_prior = gtsam.noiseModel.Isotropic.Sigma(3, self.params.landmark_prior_sigma)
        self.t_ns: list[int] = []  # keyframe stamps
        self.states: list[KeyframeState] = []  # latest estimate of every keyframe
        self.tracks: dict[int, _Track] = {}
        self.n_landmarks = 0
        self.estimate = gtsam.Values()
        self.stats: dict[str, int] = {
            "keyframes": 0,
            "landmarks": 0,
            "projection_factors": 0,
            "gated_observations": 0,
            "rejected_triangulations": 0,
            "zero_velocity_keyframes": 0,
            "imu_only_keyframes": 0,
            "smoother_resets": 0,
        }
        # Wall-clock seconds per stage, summed over keyframes (reported in timing.json).
        self.timing = {"imu_preintegration": 0.0, "visual_factors": 0.0, "smoother_update": 0.0}
        self._last_uv: dict[int, np.ndarray] = {}
        self._last_f_mean: np.ndarray | None = None

    # -- smoother ---------------------------------------------------------------------------

    def _new_smoother(self) -> FixedLagSmoother:
        if self.params.smoother == "batch":
            return BatchFixedLagSmoother(self.params.lag_s)
        isam = gtsam.ISAM2Params()
        isam.setRelinearizeThreshold(self.params.relinearize_threshold)
        isam.relinearizeSkip = self.params.relinearize_skip
        return IncrementalFixedLagSmoother(self.params.lag_s, isam)

    def _t(self, t_ns: int) -> float:
        # Smoother timestamps: float seconds from the first keyframe (CONVENTIONS: time).
        return (t_ns - self.t_ns[0]) * 1e-9

    # -- initialization ---------------------------------------------------------------------

    def initialize(
        self, t_ns: int, state: KeyframeState, stationary: bool, prior: InitialPrior | None = None
    ) -> None:
        """Anchor the graph: priors on X(0), V(0), B(0) from an initial state.

        ``stationary`` selects the tight velocity prior (the vehicle stands still) or the
        loose one (velocity unknown; the first window's IMU and visual factors solve it).
        ``prior``: the covariances a visual–inertial alignment measured (they replace both);
        never tighter than the stationary start's sigmas, and yaw keeps ``prior_rot_sigma``
        (it is the gauge, unobservable).
        """
        p = self.params
        self.t_ns = [int(t_ns)]
        self.states = [state]
        self.smoother = self._new_smoother()
        bias = gtsam.imuBias.ConstantBias(state.accel_bias, state.gyro_bias)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        pose = pose3(state.R_world_src, state.p_world_src)
        bias_sigma = np.r_[[p.prior_accel_bias_sigma] * 3, [p.prior_gyro_bias_sigma] * 3]
        if prior is None:
            vel_sigma = p.prior_vel_sigma_static if stationary else p.prior_vel_sigma_moving
            pose_noise = gtsam.noiseModel.Diagonal.Sigmas(
                np.r_[[p.prior_rot_sigma] * 3, [p.prior_pos_sigma] * 3]
            )
            vel_noise = gtsam.noiseModel.Isotropic.Sigma(3, vel_sigma)
        else:
            up = state.R_world_src.T @ np.array([0.0, 0.0, 1.0])
            level = np.eye(3) - np.outer(up, up)
            cov = np.zeros((6, 6))
            tilt = level @ _floored(level @ prior.rotation_cov @ level, p.prior_rot_sigma) @ level
            cov[:3, :3] = tilt + p.prior_rot_sigma**2 * np.outer(up, up)
            cov[3:, 3:] = p.prior_pos_sigma**2 * np.eye(3)
            pose_noise = gtsam.noiseModel.Gaussian.Covariance(cov)
            vel_noise = gtsam.noiseModel.Gaussian.Covariance(
                _floored(prior.velocity_cov, p.prior_vel_sigma_static)
            )
            bias_sigma = np.maximum(prior.bias_sigma, bias_sigma)
        graph.add(gtsam.PriorFactorPose3(X(0), pose, pose_noise))
        graph.add(gtsam.PriorFactorVector(V(0), state.v_world, vel_noise))
        graph.add(gtsam.PriorFactorConstantBias(B(0), bias, gtsam.noiseModel.Diagonal.Sigmas(bias_sigma)))
        values.insert(X(0), pose)
        values.insert(V(0), state.v_world)
        values.insert(B(0), bias)
        self._update(graph, values, {X(0): 0.0, V(0): 0.0, B(0): 0.0})
        self.stats["keyframes"] = 1

    # -- one keyframe -----------------------------------------------------------------------

    def add_keyframe(self, t_ns: int, track_ids: np.ndarray, uv: np.ndarray) -> KeyframeState:
        """Add keyframe ``i`` at ``t_ns`` with observations ``uv`` (k, 2) px of ``track_ids`` (k,).

        An empty observation set (camera blacked out, no features) gives an IMU-only keyframe.
        Returns the new keyframe's estimate after the smoother update.
        """
        i = len(self.t_ns)
        t_prev = self.t_ns[-1]
        if t_ns <= t_prev:
            raise VimuError(f"keyframe stamp {t_ns} not after {t_prev}", source="backend", field="t_ns")
        prev = self.states[-1]
        bias_prev = gtsam.imuBias.ConstantBias(prev.accel_bias, prev.gyro_bias)

        # 1. Preintegrate the IMU between the keyframes (GTSAM integrates one sample per call).
        tic = time.perf_counter()
        gyro, accel, dt = imu_intervals(self.imu, t_prev, t_ns)
        if dt.size == 0:
            raise VimuError(
                f"no IMU samples between keyframes at {t_prev} and {t_ns} ns", source=self.imu.name, field="t"
            )
        params = self.pim_params
        for t_from, p_from in self.pim_schedule:
            if t_prev >= t_from:
                params = p_from
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias_prev)
        for w, a, d in zip(gyro, accel, dt, strict=True):
            pim.integrateMeasurement(a, w, d)

        # 2. Predict the new state (initial values) and add the IMU factor.
        nav = pim.predict(gtsam.NavState(pose3(prev.R_world_src, prev.p_world_src), prev.v_world), bias_prev)
        self.t_ns.append(int(t_ns))
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        graph.add(gtsam.CombinedImuFactor(X(i - 1), V(i - 1), X(i), V(i), B(i - 1), B(i), pim))
        values.insert(X(i), nav.pose())
        values.insert(V(i), nav.velocity())
        values.insert(B(i), bias_prev)
        stamp = self._t(t_ns)
        stamps = {X(i): stamp, V(i): stamp, B(i): stamp}
        toc = time.perf_counter()
        self.timing["imu_preintegration"] += toc - tic

        # 3. Visual factors (and landmark bookkeeping).
        track_ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        n_visual = self._add_visual(i, nav.pose(), track_ids, uv, graph, values, stamps, stamp)
        if n_visual == 0:
            self.stats["imu_only_keyframes"] += 1

        # 4. Zero velocity while the IMU and the image both say the vehicle stands still.
        if self.params.zero_velocity and self._is_still(gyro, accel, prev.gyro_bias, track_ids, uv):
            graph.add(gtsam.PriorFactorVector(V(i), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
            graph.add(
                gtsam.BetweenFactorPose3(
                    X(i - 1), X(i), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 2e-3)
                )
            )
            self.stats["zero_velocity_keyframes"] += 1
        self._last_uv = dict(zip(track_ids.tolist(), uv, strict=True))

        tic = time.perf_counter()
        self.timing["visual_factors"] += tic - toc

        # 5. Smooth.
        self.states.append(
            KeyframeState(
                int(t_ns),
                nav.pose().rotation().matrix(),
                nav.pose().translation(),
                nav.velocity(),
                prev.accel_bias,
                prev.gyro_bias,
            )
        )
        self._update(graph, values, stamps)
        self.timing["smoother_update"] += time.perf_counter() - tic
        self.stats["keyframes"] += 1
        return self.states[-1]

    # -- pieces -----------------------------------------------------------------------------

    def _camera(self, pose_world_src: gtsam.Pose3) -> gtsam.PinholeCameraCal3_S2:
        return gtsam.PinholeCameraCal3_S2(pose_world_src.compose(self.src_P_cam), self.K)

    def _pose(self, k: int, current: int, current_pose: gtsam.Pose3) -> gtsam.Pose3 | None:
        """Pose of keyframe k if it can take new factors (None once it is leaving the window)."""
        if k == current:
            return current_pose
        # A key the smoother marginalizes in this very update must not get new factors:
        # iSAM2 can only marginalize leaves, and the new factor would tie it to the landmark.
        if self.t_ns[current] - self.t_ns[k] > 0.9 * self.params.lag_s * 1e9:
            return None
        return self.estimate.atPose3(X(k)) if self.estimate.exists(X(k)) else None

    def _add_visual(self, i, pose_i, track_ids, uv, graph, values, stamps, stamp) -> int:
        """Projection factors for keyframe ``i``; returns how many were added."""
        p = self.params
        added = 0
        camera_i = self._camera(pose_i)
        seen = set(track_ids.tolist())
        for tid, z in zip(track_ids.tolist(), uv, strict=True):
            track = self.tracks.setdefault(tid, _Track())
            if track.landmark is not None and not self.estimate.exists(L(track.landmark)):
                track.landmark, track.observations = None, []  # its landmark left the window
            if track.landmark is not None:
                point = self.estimate.atPoint3(L(track.landmark))
                if not self._reprojects(camera_i, point, z, 3.0 * p.max_reproj_px):
                    self.stats["gated_observations"] += 1
                    continue
                graph.add(self._factor(z, i, track.landmark))
                stamps[L(track.landmark)] = stamp
                added += 1
                continue
            track.observations.append((i, z))
            obs = [(k, zk, self._pose(k, i, pose_i)) for k, zk in track.observations]
            obs = [o for o in obs if o[2] is not None]
            track.observations = [(k, zk) for k, zk, _ in obs]
            if len(obs) < p.min_track_obs or self._ray_angle_deg(obs[0], obs[-1]) < p.min_parallax_deg:
                continue
            point = self._triangulate(obs)
            if point is None:
                self.stats["rejected_triangulations"] += 1
                continue
            j = self.n_landmarks
            self.n_landmarks += 1
            track.landmark = j
            values.insert(L(j), point)
            # A weak prior keeps a landmark whose rays are nearly parallel (or that iSAM2
            # briefly moves behind a camera, where the projection Jacobian is zero) from
            # making the system indeterminate; it is loose against the rays' information.
            graph.add(gtsam.PriorFactorPoint3(L(j), point, self.landmark_prior))
            stamps[L(j)] = stamp
            for k, zk, _ in obs:
                graph.add(self._factor(zk, k, j))
                added += 1
            track.observations = []
            self.stats["landmarks"] += 1
        # Tracks the front end no longer reports are finished.
        for tid in [t for t in self.tracks if t not in seen]:
            del self.tracks[tid]
        self.stats["projection_factors"] += added
        return added

    def _factor(self, z: np.ndarray, k: int, j: int) -> gtsam.GenericProjectionFactorCal3_S2:
        return gtsam.GenericProjectionFactorCal3_S2(z, self.pixel_noise, X(k), L(j), self.K, self.src_P_cam)

    @staticmethod
    def _reprojects(
        camera: gtsam.PinholeCameraCal3_S2, point: np.ndarray, z: np.ndarray, gate: float
    ) -> bool:
        p_cam = camera.pose().transformTo(point)
        if p_cam[2] <= 0:
            return False
        return float(np.linalg.norm(camera.project(point) - z)) < gate

    def _ray_angle_deg(
        self, a: tuple[int, np.ndarray, gtsam.Pose3], b: tuple[int, np.ndarray, gtsam.Pose3]
    ) -> float:
        """Angle between two observations' rays in world (cheap parallax test before triangulating)."""
        Kinv = np.linalg.inv(self.K.K())
        rays = []
        for _, z, pose in (a, b):
            r = pose.compose(self.src_P_cam).rotation().matrix() @ (Kinv @ np.r_[z, 1.0])
            rays.append(r / np.linalg.norm(r))
        return float(np.degrees(np.arccos(np.clip(rays[0] @ rays[1], -1.0, 1.0))))

    def _triangulate(self, obs: list[tuple[int, np.ndarray, gtsam.Pose3]]) -> np.ndarray | None:
        """DLT + Gauss–Newton triangulation from the current estimates, with acceptance tests."""
        p = self.params
        cam_poses = [pose.compose(self.src_P_cam) for _, _, pose in obs]
        try:
            zs = gtsam.Point2Vector([z for _, z, _ in obs])
            point = gtsam.triangulatePoint3(gtsam.Pose3Vector(cam_poses), self.K, zs, 1e-9, True)
        except RuntimeError:
            return None
        depths = np.array([c.transformTo(point)[2] for c in cam_poses])
        if np.any(depths < p.min_depth_m) or np.any(depths > p.max_depth_m):
            return None
        for c, (_, z, _) in zip(cam_poses, obs, strict=True):
            if np.linalg.norm(gtsam.PinholeCameraCal3_S2(c, self.K).project(point) - z) > p.max_reproj_px:
                return None
        return point

    def _is_still(self, gyro, accel, gyro_bias, track_ids, uv) -> bool:
        """IMU quiet (mean rate ≈ bias, mean specific force unchanged) and the image static."""
        p = self.params
        # Starting to move tilts the mean specific force: compare with the previous interval's.
        f_mean = accel.mean(axis=0)
        f_prev, self._last_f_mean = self._last_f_mean, f_mean
        sigma_mean = self.noise.accel_white * np.sqrt(self.imu_rate_hz / len(accel))
        if f_prev is None or np.linalg.norm(f_mean - f_prev) > 4.0 * sigma_mean + p.zupt_accel_std:
            return False
        if np.linalg.norm(gyro.mean(axis=0) - gyro_bias) > p.zupt_gyro_rad_s:
            return False
        common = [k for k, tid in enumerate(track_ids.tolist()) if tid in self._last_uv]
        # Constant-velocity motion also has a quiet IMU: require visual evidence.
        if len(common) < 10:
            return False
        flow = np.linalg.norm(uv[common] - np.array([self._last_uv[t] for t in track_ids[common]]), axis=1)
        # Not the median: moving forward, the many distant features barely move.
        return bool(np.percentile(flow, 80) < p.zupt_flow_px)

    def _update(
        self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict[int, float]
    ) -> None:
        timestamps = FixedLagSmootherKeyTimestampMap()
        for key, s in stamps.items():
            timestamps.insert((key, s))
        try:
            self.smoother.update(graph, values, timestamps)
            self.estimate = self.smoother.calculateEstimate()
        except RuntimeError as err:
            self.last_error = str(err)
            self._reset()
            return
        self._refresh_states()

    def _refresh_states(self) -> None:
        """Copy the smoother's estimate of every keyframe still in the window."""
        for k in range(len(self.states) - 1, -1, -1):
            if not self.estimate.exists(X(k)):
                break
            pose = self.estimate.atPose3(X(k))
            bias = self.estimate.atConstantBias(B(k))
            self.states[k] = KeyframeState(
                self.t_ns[k],
                pose.rotation().matrix(),
                pose.translation(),
                self.estimate.atVector(V(k)),
                bias.accelerometer(),
                bias.gyroscope(),
            )

    def _reset(self) -> None:
        """Restart the smoother at the newest keyframe with priors from its last estimate."""
        self.stats["smoother_resets"] += 1
        i = len(self.t_ns) - 1
        s = self.states[-1]
        p = self.params
        self.smoother = self._new_smoother()
        self.tracks.clear()
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        pose = pose3(s.R_world_src, s.p_world_src)
        bias = gtsam.imuBias.ConstantBias(s.accel_bias, s.gyro_bias)
        graph.add(gtsam.PriorFactorPose3(X(i), pose, gtsam.noiseModel.Isotropic.Sigma(6, 0.01)))
        graph.add(gtsam.PriorFactorVector(V(i), s.v_world, gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
        graph.add(
            gtsam.PriorFactorConstantBias(
                B(i),
                bias,
                gtsam.noiseModel.Diagonal.Sigmas(
                    np.r_[[p.prior_accel_bias_sigma] * 3, [p.prior_gyro_bias_sigma] * 3]
                ),
            )
        )
        values.insert(X(i), pose)
        values.insert(V(i), s.v_world)
        values.insert(B(i), bias)
        timestamps = FixedLagSmootherKeyTimestampMap()
        for key in (X(i), V(i), B(i)):
            timestamps.insert((key, self._t(self.t_ns[i])))
        self.smoother.update(graph, values, timestamps)
        self.estimate = self.smoother.calculateEstimate()
