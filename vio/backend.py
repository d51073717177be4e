"""The VIO back end: a GTSAM factor graph over keyframes, smoothed over a fixed lag.

Read it top to bottom like GTSAM's Python examples:

1. ``vimu.vio.preintegration.combined_params``: continuous-time densities² (CONVENTIONS:
   noise) times an explicit, reported inflation factor → ``PreintegrationCombinedParams``.
2. ``VioBackend.initialize``: priors on the first state X(0), V(0), B(0) (fixed sigmas, or
   the covariances a visual–inertial alignment measured, ``InitialPrior``).
3. ``VioBackend.add_keyframe``: preintegrate the IMU since the last keyframe
   (``PreintegratedCombinedMeasurements``), add a ``CombinedImuFactor``, predict the new
   state with ``NavState`` prediction, add visual factors, optionally zero-velocity factors,
   and update the fixed-lag smoother.

Variables (all in the IMU *source* frame ``src`` — a single IMU or the virtual IMU — because
preintegration happens there; the camera sits at ``T_src_cam``):
X(i) ``T_world_src`` at keyframe i, V(i) velocity of ``src`` in world [m/s], B(i) the
IMU bias (accel, gyro), L(j) a landmark in world [m]; with ``calibrate_camera`` (opt-in)
also K(0) the camera's pinhole calibration [px] and C(k) = X(k)∘``T_src_cam`` the camera pose
(``T_world_cam``) of every keyframe with projection factors.

Visual factors: ``GenericProjectionFactorCal3_S2`` (``GeneralSFMFactor2Cal3_S2`` on C(k), L(j),
K(0) with ``calibrate_camera``) with explicit landmarks and a Huber loss, not smart factors.
In a fixed-lag smoother a smart factor spans every pose that saw the track, so marginalizing
one of those poses must remove and re-add the factor; GTSAM's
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

import os
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam import (
    BatchFixedLagSmoother,
    FixedLagSmoother,
    FixedLagSmootherKeyTimestampMap,
    IncrementalFixedLagSmoother,
)
from gtsam.symbol_shorthand import B, C, K, L, V, X

from vimu.core.constants import GRAVITY
from vimu.core.errors import VimuError
from vimu.core.types import ImuSamples, NoiseDensities
from vimu.vio.landmarks import Track, gate_px, pnp, reprojection_px, triangulate
from vimu.vio.preintegration import combined_params, imu_intervals, integrate, noise_used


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
    max_reproj_px: px, triangulation acceptance in a view the camera constrained, and a third
        of the gate for later observations.
    gate_growth_s, max_gate_px: a view whose pose has gone ``t`` s without visual factors is
        accepted within ``max_reproj_px·(1 + t/gate_growth_s)``, at most ``max_gate_px``
        (``vimu.vio.landmarks.gate_px``).
    relocalize: PnP of a new keyframe against the live landmarks it sees when the IMU
        prediction reprojects them worse than ``max_reproj_px`` (median); pnp_min_inliers:
        inliers that PnP needs (and at least half the landmarks seen).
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
        ``InitialPrior`` the stationary ones are its floors. prior_gyro_bias_sigma_moving: the
        gyro bias's when a moving start has no alignment (the fallback starts from the bias the
        failed alignment measured from the camera's rotations, a few mrad/s off, or from 0; the
        stationary 2e-3 rad/s is tighter than either, docs/vio.md).
    gravity: m/s² (``MakeSharedU``: world Z up).
    relinearize_threshold, relinearize_skip: iSAM2 relinearization settings.
    factorization: iSAM2's ``"cholesky"`` (fast) or ``"qr"``. After a smoother reset, and over
        a moving fallback's first lag window (no alignment prior; then its factors move onto
        Cholesky), the back end runs on QR whatever this says: keyframes a frame apart on a
        quiet virtual IMU give IMU factors of σ 6e-6 rad against priors of 1e-2, and Cholesky
        of that Hessian (the factors' condition number squared) failed as indeterminate at
        every keyframe (46 smoother resets in 3 s, ``tests/test_vio_hallway.py``'s moving
        start); QR, on the factors themselves, ran it without one. QR costs 2-12× the
        smoother time, hence not the default.
    estimate_time_offset: estimate the camera's clock offset online and put the keyframes on
        the IMU clock (``vimu.vio.timeoffset``); max_time_offset_s: its search range ±, s.
    calibrate_camera: the undistorted pinhole's fx, fy, cx, cy as a variable K(0) of the graph
        (``Cal3_S2``, skew held at 0) that every projection factor sees, with a prior at the
        written values of σ ``calib_focal_rel``·f and ``calib_center_px``; re-stamped at every
        update so the smoother never marginalizes it. With ``estimate_time_offset`` it is
        freed only once the camera clock has its first estimate (``free_calibration``, called by
        the pipeline): in a pan an unknown clock offset shifts the image like a principal
        point, and K took it up (realsense seed 3, 60 s: cx −10 px, cy +12 px in 12 s, then
        the run diverged). Off by default: where the written calibration is right it takes
        up the IMU's errors instead — on the semi-synthetic talbot_ugv_1 second segment (exact
        intrinsics, real IMUs) ATE went from 2.36 to 4.72 % (imu1) and from 2.71 to 3.95 %
        (virtual); on the ``realsense`` preset (intrinsics 0.5–1 % off) it lowered the 60 s
        means from 0.55 to 0.44 % (imu0) and 0.43 to 0.32 % (virtual) (docs/vio.md).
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
    gate_growth_s: float = 0.5
    max_gate_px: float = 15.0
    relocalize: bool = True
    pnp_min_inliers: int = 8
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
    prior_gyro_bias_sigma_moving: float = 0.01
    prior_accel_bias_sigma: float = 0.1
    gravity: float = GRAVITY
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    factorization: str = "cholesky"
    estimate_time_offset: bool = True
    max_time_offset_s: float = 0.05
    calibrate_camera: bool = False
    calib_focal_rel: float = 0.01
    calib_center_px: float = 3.0

    def __post_init__(self) -> None:
        if self.factorization not in ("qr", "cholesky"):
            raise VimuError(
                f"unknown factorization {self.factorization!r} (expected qr or cholesky)",
                source="backend",
                field="factorization",
            )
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


@contextmanager
def _native_stdout(lines: list[str]) -> Iterator[None]:
    """Collect what native code writes to file descriptor 1 into ``lines``. GTSAM's
    ``GeneralSFMFactor2`` (the projection factor with a calibration variable) reports a
    landmark that an iteration moved behind a camera on C++'s stdout and carries on; those
    lines would land in the user's terminal, through the progress bar."""
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            sink.seek(0)
            lines.extend(sink.read().decode(errors="replace").splitlines())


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
    (m/s)², world. gyro_bias_sigma: (3,) rad/s. Correlations between attitude, velocity and
    bias are not carried over, nor the accelerometer bias's σ: the back end's own
    ``prior_accel_bias_sigma`` is used. Over a 1 s window the alignment observes the accel bias
    along the travel poorly (σ up to its own 0.3 m/s² prior), and that loose a prior on the
    first keyframe, before its landmarks, made the smoother's system indeterminate (the
    hallway's moving start: a reset at the third keyframe).
    """

    rotation_cov: np.ndarray
    velocity_cov: np.ndarray
    gyro_bias_sigma: np.ndarray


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
        noise_schedule: list[tuple[int, NoiseDensities]] | None = None,
    ) -> None:
        self.params = params or BackendParams()
        self.imu = imu
        self.noise = noise
        self.pim_params = self._pim_params(noise)
        # (t_ns, params) from t_ns on: the source's noise model after a change (FDIR exclusions).
        self.pim_schedule = [(int(t), self._pim_params(n)) for t, n in (noise_schedule or [])]
        self.noise_used = noise_used(noise, self.params.noise_inflation)
        self.imu_rate_hz = float(1e9 / np.median(np.diff(imu.t_ns))) if len(imu) > 1 else 1.0
        K = np.asarray(K, dtype=float)
        self.K = gtsam.Cal3_S2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2])
        self._K_inv = np.linalg.inv(self.K.K())
        self.src_P_cam = pose3(R_src_cam, p_src_cam)
        # Camera-pose variables C(k) = X(k)∘src_P_cam (calibrate_camera): GTSAM's projection
        # factor with a calibration variable, GeneralSFMFactor2, has no body-to-sensor pose.
        self._cam_sigma = gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)
        self._cams: set[int] = set()
        # K(0) is in the graph from the start, or once free_calibration says the clock is known.
        self._calib_on = self.params.calibrate_camera and not self.params.estimate_time_offset
        self._calib_pending = False
        f_sigma = self.params.calib_focal_rel * np.array([self.K.fx(), self.K.fy()])
        # Skew is not a calibration parameter here: a tight prior holds it at 0.
        self._calib_sigma = np.r_[f_sigma, 1e-3, [self.params.calib_center_px] * 2]
        self.pixel_noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(self.params.huber_k),
            gtsam.noiseModel.Isotropic.Sigma(2, self.params.pixel_sigma),
        )
        self.landmark_prior = gtsam.noiseModel.Isotropic.Sigma(3, self.params.landmark_prior_sigma)
        self.t_ns: list[int] = []  # keyframe stamps
        self.states: list[KeyframeState] = []  # latest estimate of every keyframe
        self.tracks: dict[int, Track] = {}
        self._live: set[int] = set()  # landmarks in the smoother's window
        self.n_landmarks = 0
        self.estimate = gtsam.Values()
        self.stats: dict[str, int | float | dict[str, float]] = {
            "keyframes": 0,
            "landmarks": 0,
            "projection_factors": 0,
            "gated_observations": 0,
            "rejected_triangulations": 0,
            "zero_velocity_keyframes": 0,
            "imu_only_keyframes": 0,
            "smoother_resets": 0,
            "pnp_relocalizations": 0,
            "dropped_views": 0,
        }
        # Wall-clock seconds per stage, summed over keyframes (reported in timing.json).
        self.timing = {"imu_preintegration": 0.0, "visual_factors": 0.0, "smoother_update": 0.0}
        self._last_uv: dict[int, np.ndarray] = {}
        self._last_f_mean: np.ndarray | None = None
        self._robust = self.params.factorization == "qr"  # QR from the first reset on
        # The moving fallback's updates while it starts on QR, replayed onto Cholesky (_to_cholesky).
        self._qr_start: list[tuple[gtsam.NonlinearFactorGraph, dict[int, float]]] | None = None

    # -- smoother ---------------------------------------------------------------------------

    def _pim_params(self, noise: NoiseDensities) -> gtsam.PreintegrationCombinedParams:
        params = self.params
        return combined_params(noise, params.noise_inflation, params.integration_sigma, params.gravity)

    def _new_smoother(self) -> FixedLagSmoother:
        if self.params.smoother == "batch":
            return BatchFixedLagSmoother(self.params.lag_s)
        isam = gtsam.ISAM2Params()
        isam.setRelinearizeThreshold(self.params.relinearize_threshold)
        isam.relinearizeSkip = self.params.relinearize_skip
        isam.setFactorization("QR" if self._robust else self.params.factorization.upper())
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
        self.t_ns = [int(t_ns)]
        self.states = [state]
        self._kf_factors, self._kf_still, self._kf_landmarks = [0], [stationary or prior is not None], [0]
        self._kf_since_visual = [0.0]
        self._last_visual_ns = int(t_ns)
        vel_sigma = self.params.prior_vel_sigma_static if stationary else self.params.prior_vel_sigma_moving
        gyro_sigma = None if stationary or prior is not None else self.params.prior_gyro_bias_sigma_moving
        if not stationary and prior is None and not self._robust and self.params.smoother == "incremental":
            # The moving fallback: a velocity known to 1 m/s beside IMU factors of µrad σ is
            # the Hessian Cholesky fails on at the first keyframes (``factorization``). QR
            # until the first lag window is full, then the same factors on Cholesky.
            self._robust = True
            self._qr_start = []
        self._anchor(0, state, vel_sigma, prior, gyro_sigma)
        self.stats["keyframes"] = 1

    def restart(self, state: KeyframeState, prior: InitialPrior | None = None) -> None:
        """Rebuild the visual part at the newest keyframe (re-initialization): a new smoother
        anchored at ``state`` with ``prior`` (an alignment's covariances; None: the old
        smoother's marginals of that keyframe, the IMU state kept), no tracks or landmarks."""
        i = len(self.t_ns) - 1
        if prior is None:
            prior = self._marginals(i)
        self.states[i] = state
        self._qr_start = None
        self._anchor(i, state, self.params.prior_vel_sigma_moving, prior)

    def _marginals(self, i: int) -> InitialPrior | None:
        """The smoother's marginal covariances of keyframe i (None if GTSAM cannot give them):
        what a restart keeps of the IMU state's uncertainty."""
        try:
            cov_x = self.smoother.marginalCovariance(X(i))
            cov_v = self.smoother.marginalCovariance(V(i))
            cov_b = self.smoother.marginalCovariance(B(i))  # accel m/s² then gyro rad/s
        except RuntimeError:
            return None
        return InitialPrior(cov_x[:3, :3], cov_v, np.sqrt(np.diag(cov_b))[3:])

    def _anchor(
        self,
        i: int,
        state: KeyframeState,
        vel_sigma: float,
        prior: InitialPrior | None,
        gyro_sigma: float | None = None,
    ) -> None:
        """A new smoother whose only factors are priors on X(i), V(i), B(i) at ``state``
        (velocity σ ``vel_sigma`` m/s, or the measured ``prior``; gyro bias σ ``gyro_sigma``
        rad/s, default ``prior_gyro_bias_sigma``)."""
        params = self.params
        self.smoother = self._new_smoother()
        self.tracks.clear()
        self._live.clear()
        self._cams.clear()
        bias = gtsam.imuBias.ConstantBias(state.accel_bias, state.gyro_bias)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        pose = pose3(state.R_world_src, state.p_world_src)
        gyro_sigma = params.prior_gyro_bias_sigma if gyro_sigma is None else gyro_sigma
        bias_sigma = np.r_[[params.prior_accel_bias_sigma] * 3, [gyro_sigma] * 3]
        if prior is None:
            pose_noise = gtsam.noiseModel.Diagonal.Sigmas(
                np.r_[[params.prior_rot_sigma] * 3, [params.prior_pos_sigma] * 3]
            )
            vel_noise = gtsam.noiseModel.Isotropic.Sigma(3, vel_sigma)
        else:
            up = state.R_world_src.T @ np.array([0.0, 0.0, 1.0])
            level = np.eye(3) - np.outer(up, up)
            cov = np.zeros((6, 6))
            tilt = level @ _floored(level @ prior.rotation_cov @ level, params.prior_rot_sigma) @ level
            cov[:3, :3] = tilt + params.prior_rot_sigma**2 * np.outer(up, up)
            cov[3:, 3:] = params.prior_pos_sigma**2 * np.eye(3)
            pose_noise = gtsam.noiseModel.Gaussian.Covariance(cov)
            vel_noise = gtsam.noiseModel.Gaussian.Covariance(
                _floored(prior.velocity_cov, params.prior_vel_sigma_static)
            )
            bias_sigma[3:] = np.maximum(prior.gyro_bias_sigma, bias_sigma[3:])
        graph.add(gtsam.PriorFactorPose3(X(i), pose, pose_noise))
        graph.add(gtsam.PriorFactorVector(V(i), state.v_world, vel_noise))
        graph.add(gtsam.PriorFactorConstantBias(B(i), bias, gtsam.noiseModel.Diagonal.Sigmas(bias_sigma)))
        values.insert(X(i), pose)
        values.insert(V(i), state.v_world)
        values.insert(B(i), bias)
        keys = [X(i), V(i), B(i)]
        if self._calib_on:  # after a restart, centred on the estimate so far
            self._add_calibration(graph, values)
            keys.append(K(0))
        stamp = self._t(self.t_ns[i])
        timestamps = FixedLagSmootherKeyTimestampMap()
        for key in keys:
            timestamps.insert((key, stamp))
        self.smoother.update(graph, values, timestamps)
        self.estimate = self.smoother.calculateEstimate()
        if self._qr_start is not None:
            self._qr_start.append((graph, dict.fromkeys(keys, stamp)))

    def _add_calibration(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """K(0) at the current calibration, with a prior of the written calibration's spread."""
        graph.add(gtsam.PriorFactorCal3_S2(K(0), self.K, gtsam.noiseModel.Diagonal.Sigmas(self._calib_sigma)))
        values.insert(K(0), self.K)

    def free_calibration(self) -> None:
        """Let the graph estimate the camera calibration from the next keyframe on (with
        ``calibrate_camera``; a no-op once it does)."""
        if self.params.calibrate_camera and not self._calib_on:
            self._calib_pending = True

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

        # 1. Preintegrate the IMU between the keyframes.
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
        pim = integrate(gtsam.PreintegratedCombinedMeasurements(params, bias_prev), gyro, accel, dt)

        # 2. Predict the new state and add the IMU factor.
        nav = pim.predict(gtsam.NavState(pose3(prev.R_world_src, prev.p_world_src), prev.v_world), bias_prev)
        self.t_ns.append(int(t_ns))
        self._kf_factors.append(0)
        self._kf_since_visual.append((t_ns - self._last_visual_ns) * 1e-9)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        graph.add(gtsam.CombinedImuFactor(X(i - 1), V(i - 1), X(i), V(i), B(i - 1), B(i), pim))
        stamp = self._t(t_ns)
        stamps = {X(i): stamp, V(i): stamp, B(i): stamp}
        if self._calib_pending:  # freed: K(0) joins the graph at its prior
            self._add_calibration(graph, values)
            self._calib_on, self._calib_pending = True, False
        if self._calib_on:
            stamps[K(0)] = stamp  # never marginalized: it is seen by the whole window
        toc = time.perf_counter()
        self.timing["imu_preintegration"] += toc - tic

        # 3. The pose the landmarks see, if the prediction disagrees with them (PnP); it is the
        #    initial value of X(i) and the pose new observations are gated and triangulated with.
        track_ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        pose_i = self._relocalize(i, nav.pose(), track_ids, uv)
        values.insert(X(i), pose_i)
        values.insert(V(i), nav.velocity())
        values.insert(B(i), bias_prev)

        # 4. Visual factors (and landmark bookkeeping).
        n_visual = self._add_visual(i, pose_i, track_ids, uv, graph, values, stamps, stamp)
        if n_visual == 0:
            self.stats["imu_only_keyframes"] += 1

        # 5. Zero velocity while the IMU and the image both say the vehicle stands still.
        still = self.params.zero_velocity and self._is_still(gyro, accel, prev.gyro_bias, track_ids, uv)
        if still:
            graph.add(gtsam.PriorFactorVector(V(i), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
            graph.add(
                gtsam.BetweenFactorPose3(
                    X(i - 1), X(i), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 2e-3)
                )
            )
            self.stats["zero_velocity_keyframes"] += 1
        self._kf_still.append(bool(still))
        if still:  # the image confirms the pose: as good as a visual update
            self._last_visual_ns = int(t_ns)
            self._kf_since_visual[i] = 0.0
        self._last_uv = dict(zip(track_ids.tolist(), uv, strict=True))

        tic = time.perf_counter()
        self.timing["visual_factors"] += tic - toc

        # 6. Smooth.
        self.states.append(
            KeyframeState(
                int(t_ns),
                pose_i.rotation().matrix(),
                pose_i.translation(),
                nav.velocity(),
                prev.accel_bias,
                prev.gyro_bias,
            )
        )
        self._update(graph, values, stamps)
        self._live = {j for j in self._live if self.estimate.exists(L(j))}
        self._kf_landmarks.append(len(self._live))
        self.timing["smoother_update"] += time.perf_counter() - tic
        self.stats["keyframes"] += 1
        return self.states[-1]

    # -- health -----------------------------------------------------------------------------

    @property
    def imu_only_s(self) -> float:
        """s from the last keyframe with visual factors (or a restart) to the newest keyframe."""
        return (self.t_ns[-1] - self._last_visual_ns) * 1e-9

    def keyframe_records(self) -> dict[str, np.ndarray]:
        """Per keyframe: t_ns (n,) int64, projection factors on it (n,), zero-velocity flag (n,)
        (the first keyframe: whether its initialization measured its state) and live landmarks
        after its update (n,)."""
        return {
            "t_ns": np.array(self.t_ns, dtype=np.int64),
            "factors": np.array(self._kf_factors),
            "still": np.array(self._kf_still, dtype=bool),
            "landmarks": np.array(self._kf_landmarks),
        }

    # -- pieces -----------------------------------------------------------------------------

    def _camera(self, pose_world_src: gtsam.Pose3) -> gtsam.PinholeCameraCal3_S2:
        return gtsam.PinholeCameraCal3_S2(pose_world_src.compose(self.src_P_cam), self.K)

    def _gate(self, k: int, base: float) -> float:
        params = self.params
        return gate_px(base, self._kf_since_visual[k], params.gate_growth_s, params.max_gate_px)

    def _relocalize(
        self, i: int, predicted: gtsam.Pose3, track_ids: np.ndarray, uv: np.ndarray
    ) -> gtsam.Pose3:
        """``predicted`` (``T_world_src``), or the pose PnP finds from the live landmarks the
        keyframe sees when the prediction reprojects them worse than ``max_reproj_px`` (median)."""
        params = self.params
        if not params.relocalize:
            return predicted
        rows, points = [], []
        for k, tid in enumerate(track_ids.tolist()):
            track = self.tracks.get(tid)
            if track is not None and track.landmark is not None and self.estimate.exists(L(track.landmark)):
                rows.append(k)
                points.append(self.estimate.atPoint3(L(track.landmark)))
        if len(rows) < params.pnp_min_inliers:
            return predicted
        points, z = np.array(points), uv[rows]
        K = self.K.K()
        predicted_err = reprojection_px(predicted.compose(self.src_P_cam), K, points, z)
        if np.median(predicted_err) <= params.max_reproj_px:
            return predicted
        found = pnp(points, z, K, params.max_reproj_px, max(params.pnp_min_inliers, len(rows) // 2))
        if found is None or found.median_px >= np.median(predicted_err):
            return predicted
        self.stats["pnp_relocalizations"] += 1
        self._kf_since_visual[i] = 0.0  # the landmarks now pin this pose
        return found.pose.compose(self.src_P_cam.inverse())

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
        params = self.params
        added = 0
        camera_i = self._camera(pose_i)
        gate_i = 3.0 * self._gate(i, params.max_reproj_px)
        seen = set(track_ids.tolist())
        # Keyframe k -> (camera pose, its world rotation) or None: once per call, not per track.
        views: dict[int, tuple[gtsam.Pose3, np.ndarray] | None] = {}

        def view(k: int) -> tuple[gtsam.Pose3, np.ndarray] | None:
            if k not in views:
                pose = self._pose(k, i, pose_i)
                cam = None if pose is None else pose.compose(self.src_P_cam)
                views[k] = None if cam is None else (cam, cam.rotation().matrix())
            return views[k]

        for tid, z in zip(track_ids.tolist(), uv, strict=True):
            track = self.tracks.setdefault(tid, Track())
            if track.landmark is not None and not self.estimate.exists(L(track.landmark)):
                track.landmark, track.observations = None, []  # its landmark left the window
            if track.landmark is not None:
                point = self.estimate.atPoint3(L(track.landmark))
                if not self._reprojects(camera_i, point, z, gate_i):
                    self.stats["gated_observations"] += 1
                    continue
                graph.add(self._factor(z, i, track.landmark, graph, values, stamps))
                stamps[L(track.landmark)] = stamp
                added += 1
                continue
            track.observations.append((i, z))
            obs = [(k, zk, view(k)) for k, zk in track.observations]
            obs = [o for o in obs if o[2] is not None]
            track.observations = [(k, zk) for k, zk, _ in obs]
            too_few = len(obs) < params.min_track_obs
            if too_few or self._ray_angle_deg(obs[0], obs[-1]) < params.min_parallax_deg:
                continue
            tri = triangulate(
                [cam for _, _, (cam, _) in obs],
                self.K,
                [zk for _, zk, _ in obs],
                np.array([self._gate(k, params.max_reproj_px) for k, _, _ in obs]),
                params.min_depth_m,
                params.max_depth_m,
            )
            if tri is None:
                self.stats["rejected_triangulations"] += 1
                continue
            j = self.n_landmarks
            self.n_landmarks += 1
            track.landmark = j
            self._live.add(j)
            values.insert(L(j), tri.point)
            # A weak prior keeps a landmark whose rays are nearly parallel (or that iSAM2
            # briefly moves behind a camera, where the projection Jacobian is zero) from
            # making the system indeterminate; it is loose against the rays' information.
            graph.add(gtsam.PriorFactorPoint3(L(j), tri.point, self.landmark_prior))
            stamps[L(j)] = stamp
            for (k, zk, _), keep in zip(obs, tri.kept, strict=True):
                if keep:
                    graph.add(self._factor(zk, k, j, graph, values, stamps))
                    added += 1
                else:
                    self.stats["dropped_views"] += 1
            track.observations = []
            self.stats["landmarks"] += 1
        # Tracks the front end no longer reports are finished.
        for tid in [t for t in self.tracks if t not in seen]:
            del self.tracks[tid]
        self.stats["projection_factors"] += added
        if self._kf_factors[i] > 0:
            self._last_visual_ns = self.t_ns[i]
            self._kf_since_visual[i] = 0.0
        return added

    def _factor(self, z: np.ndarray, k: int, j: int, graph, values, stamps) -> gtsam.NonlinearFactor:
        """Projection factor of landmark j in keyframe k (with calibrate_camera, on C(k) and K(0),
        creating C(k) in ``graph``/``values``/``stamps`` the first time)."""
        self._kf_factors[k] += 1
        if k != len(self.t_ns) - 1:
            self._kf_since_visual[k] = 0.0
        if not self._calib_on:
            return gtsam.GenericProjectionFactorCal3_S2(
                z, self.pixel_noise, X(k), L(j), self.K, self.src_P_cam
            )
        if k not in self._cams:
            # C(k) rigidly tied to X(k) (σ 1e-4: the extrinsic is not estimated here).
            pose = values.atPose3(X(k)) if values.exists(X(k)) else self.estimate.atPose3(X(k))
            values.insert(C(k), pose.compose(self.src_P_cam))
            graph.add(gtsam.BetweenFactorPose3(X(k), C(k), self.src_P_cam, self._cam_sigma))
            stamps[C(k)] = self._t(self.t_ns[k])
            self._cams.add(k)
        return gtsam.GeneralSFMFactor2Cal3_S2(z, self.pixel_noise, C(k), L(j), K(0))

    @staticmethod
    def _reprojects(
        camera: gtsam.PinholeCameraCal3_S2, point: np.ndarray, z: np.ndarray, gate: float
    ) -> bool:
        p_cam = camera.pose().transformTo(point)
        if p_cam[2] <= 0:
            return False
        return float(np.linalg.norm(camera.project(point) - z)) < gate

    def _ray_angle_deg(
        self,
        a: tuple[int, np.ndarray, tuple[gtsam.Pose3, np.ndarray]],
        b: tuple[int, np.ndarray, tuple[gtsam.Pose3, np.ndarray]],
    ) -> float:
        """Angle between two observations' rays in world (cheap parallax test before triangulating)."""
        # Called for every unmapped track at every keyframe (~70 times per keyframe on the
        # hallway): K⁻¹ once in ``__init__`` and a plain array, not inv + np.r_ per call (46 + 2×16
        # of ~140 µs per call, docs/frontend.md).
        rays = []
        for _, z, (_, R_world_cam) in (a, b):
            r = R_world_cam @ (self._K_inv @ np.array([z[0], z[1], 1.0]))
            rays.append(r / np.linalg.norm(r))
        return float(np.degrees(np.arccos(min(max(float(rays[0] @ rays[1]), -1.0), 1.0))))

    def _is_still(self, gyro, accel, gyro_bias, track_ids, uv) -> bool:
        """IMU quiet (mean rate ≈ bias, mean specific force unchanged) and the image static."""
        params = self.params
        # Starting to move tilts the mean specific force: compare with the previous interval's.
        f_mean = accel.mean(axis=0)
        f_prev, self._last_f_mean = self._last_f_mean, f_mean
        sigma_mean = self.noise.accel_white * np.sqrt(self.imu_rate_hz / len(accel))
        if f_prev is None or np.linalg.norm(f_mean - f_prev) > 4.0 * sigma_mean + params.zupt_accel_std:
            return False
        if np.linalg.norm(gyro.mean(axis=0) - gyro_bias) > params.zupt_gyro_rad_s:
            return False
        common = [k for k, tid in enumerate(track_ids.tolist()) if tid in self._last_uv]
        # Constant-velocity motion also has a quiet IMU: require visual evidence.
        if len(common) < 10:
            return False
        flow = np.linalg.norm(uv[common] - np.array([self._last_uv[t] for t in track_ids[common]]), axis=1)
        # Not the median: moving forward, the many distant features barely move.
        return bool(np.percentile(flow, 80) < params.zupt_flow_px)

    def _update(
        self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict[int, float]
    ) -> None:
        if self._qr_start is not None and max(stamps.values(), default=0.0) > self.params.lag_s:
            self._to_cholesky()  # before this update marginalizes anything
        timestamps = FixedLagSmootherKeyTimestampMap()
        for key, s in stamps.items():
            timestamps.insert((key, s))
        try:
            with self._gtsam_output():
                self.smoother.update(graph, values, timestamps)
                self.estimate = self.smoother.calculateEstimate()
        except RuntimeError as err:
            self.last_error = str(err)
            self._reset()
            return
        if self._qr_start is not None:
            self._qr_start.append((graph, stamps))
        self._refresh_states()

    @contextmanager
    def _gtsam_output(self) -> Iterator[None]:
        """Around a smoother update: with the calibration variable, what GTSAM prints is
        collected and passed to ``_count_behind`` (without it, GTSAM prints nothing here)."""
        if not self._calib_on:
            yield
            return
        printed: list[str] = []
        try:
            with _native_stdout(printed):
                yield
        finally:
            self._count_behind(printed)

    def _count_behind(self, printed: list[str]) -> None:
        """Count GTSAM's "landmark moved behind camera" lines (``landmarks_behind_camera``);
        anything else it printed goes on to stdout as it was."""
        rest = [line for line in printed if "CheiralityException" not in line]
        if len(rest) < len(printed):
            behind = len(printed) - len(rest)
            self.stats["landmarks_behind_camera"] = self.stats.get("landmarks_behind_camera", 0) + behind
        if rest:
            print("\n".join(rest), flush=True)

    def _to_cholesky(self) -> None:
        """End the moving fallback's QR start: every factor so far, at the current estimate, on a
        Cholesky smoother. Nothing is marginalized yet, so nothing is lost; QR cost ~12× the
        smoother time of Cholesky there (docs/vio.md). Stays on QR if Cholesky still fails."""
        updates, self._qr_start = self._qr_start, None
        graph = gtsam.NonlinearFactorGraph()
        stamps: dict[int, float] = {}
        for g, s in updates:
            graph.push_back(g)
            stamps.update(s)  # a re-stamped key keeps its latest stamp
        timestamps = FixedLagSmootherKeyTimestampMap()
        for key, s in stamps.items():
            timestamps.insert((key, s))
        self._robust = False
        smoother = self._new_smoother()
        try:
            with self._gtsam_output():
                smoother.update(graph, gtsam.Values(self.estimate), timestamps)
                estimate = smoother.calculateEstimate()
        except RuntimeError:
            self._robust = True
            return
        self.smoother, self.estimate = smoother, estimate
        self.stats["qr_start_s"] = float(max(stamps.values()))

    def _refresh_states(self) -> None:
        """Copy the smoother's estimate of every keyframe still in the window (and of K)."""
        if self._calib_on and self.estimate.exists(K(0)):
            self.K = self.estimate.atCal3_S2(K(0))
            self._K_inv = np.linalg.inv(self.K.K())
            fx, fy, _, cx, cy = (float(v) for v in self.K.vector())
            self.stats["camera_calibration"] = {"fx": fx, "fy": fy, "cx": cx, "cy": cy}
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
        """Restart the smoother at the newest keyframe with loose priors from its last estimate."""
        self.stats["smoother_resets"] += 1
        self._robust = True
        self._qr_start = None
        # The estimate was sound until the update failed: a tight velocity prior keeps it.
        self._anchor(len(self.t_ns) - 1, self.states[-1], 0.1, None)
