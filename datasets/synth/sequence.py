"""Synthetic visual-inertial sequences: the rendered hallway, the IMU array and exact truth.

``synthesize`` builds a ``Sequence`` whose camera renders lazily (frame ``i`` is ray-cast when
asked for); ``write_synthetic`` writes it as an EuRoC/ASL folder plus Kalibr YAMLs, a JSON
summary, a floor-plan plot and optionally ROS bags::

    OUT/mav0/cam0/...                     rendered 640×480 mono8 PNGs at 20 Hz
    OUT/mav0/imu0..imu5/...               RealSense-like imu0 (200 Hz) and the MagPIE column
    OUT/mav0/state_groundtruth_estimate0/groundtruth_tum.txt   exact body poses, 200 Hz
    OUT/kalibr_imu_chain.yaml             the IMUs as simulated (geometry, intrinsics, noise)
    OUT/camchain.yaml                     cam0 intrinsics, distortion and T_cam_imu (imu0 = body)
    OUT/synth.json, OUT/floorplan.png     resolved configuration, counts, feature statistics
                                          (the plan when a ``floorplan`` plotter is given)
    OUT/sequence.bag                      (--bag) the RealSense-like topics, ROS1
    OUT/sequence_ros2/                    (--ros2) the same as a ROS2 (Humble) mcap bag

Frames: ``world`` (Z up, floor z = 0) and ``body`` = ``imu0``, the RealSense IMU, as in the
paper's Kalibr calibration. The motion builders move a robot base (x forward, z up); the body
is mounted on it with ``R_BASE_BODY``, and the IMU samples are exact derivatives of the
mounted motion.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from os import PathLike
from pathlib import Path

import cv2
import numpy as np
from scipy.interpolate import make_interp_spline
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel, CameraStream, PoseTrajectory, Sequence
from vimu.core.types import ImuCalibration
from vimu.datasets.synth import PRESETS
from vimu.datasets.synth.realsense import (
    VIGNETTING,
    Degrader,
    auto_exposure,
    check_difficulty,
    draw_calibration_error,
    imu0_errors,
    realsense_ir_camera,
    reprojection_error_px,
    stamp_defects,
    thumbnail_camera,
    vignette,
    written_camera,
)
from vimu.datasets.synth.render import Renderer
from vimu.datasets.synth.world import (
    R_BASE_BODY,
    ROBOT_HEIGHT,
    World,
    arc_length,
    hallway_drive_waypoints,
    hallway_world,
    handheld_waypoints,
    realsense_color_camera,
    realsense_walk_keys,
)
from vimu.fusion.motion import KinematicState, Motion, SplineTrajectory, TimeLaw, ground_robot, handheld
from vimu.fusion.presets import ImuPreset, SensorNoise, get_preset, magpie_calibrations
from vimu.fusion.simulate import Timing, preset_summary, simulate_array

#: Recording clock origin: 2024-04-21 00:00:00 UTC (the MagPIE drives' day), int64 ns.
DEFAULT_T0_NS = 1_713_657_600 * 1_000_000_000
SPEED = {"hallway": 0.75, "handheld": 0.9}  # m/s, a robot's and a walker's cruise speed
#: realsense: still start (≥ 1 s for the VIO's still initialization), speed ramp, still end.
REALSENSE_WINDOWS = {"still_start_s": 2.0, "ramp_s": 1.0, "still_end_s": 0.5}
GT_RATE_HZ = 200.0
REALSENSE_KEY_DT = 0.05  # s of motion time between the realsense walk's key poses

# The D435i's BMI055 as Kalibr calibrated it on the paper's rig (magpie/kalibr_imu_chain.yaml, imu0).
REALSENSE_IMU = ImuPreset(
    name="realsense-d435i",
    description="RealSense D435i IMU (BMI055) with the MagPIE Kalibr imu0 densities",
    gyro=SensorNoise(white=1.5974e-3, walk=5.6388e-05),
    accel=SensorNoise(white=1.7333e-2, walk=3.611e-3),
    rate_hz=200.0,
    sources=("magpie/kalibr_imu_chain.yaml, imu0",),
)


@dataclass(frozen=True)
class SynthConfig:
    """Everything that defines a synthetic sequence (written to ``synth.json``).

    preset: ``hallway`` (ground robot, planar, 0.75 m/s) or ``handheld`` (6-DoF walk).
    duration_s: s of data, including the still start. seed: world textures, IMU noise, pixel noise.
    camera_rate_hz: frame rate. imu_preset: the noise model of imu1..imu5 (fusion.presets).
    n_imus: how many of the MagPIE column's IMUs (1..5). with_imu0: also the RealSense-like imu0.
    imu_noise: False gives exact (noise-free) readings. pixel_noise: grey-level σ.
    ideal_clocks: IMUs sample synchronously on the body clock; otherwise each of imu1..imu5
    has its own clock (random phase, 20 ppm rate error, 0.5 ms stamp jitter) as on the rig.
    difficulty: ``realsense`` only, 0..2 (default 1): scales every degradation of
    ``vimu.datasets.synth.realsense`` (pixel_noise does not apply there).
    """

    preset: str = "hallway"
    duration_s: float = 60.0
    seed: int = 0
    camera_rate_hz: float = 20.0
    imu_preset: str = "mems"
    n_imus: int = 5
    with_imu0: bool = True
    imu_noise: bool = True
    pixel_noise: float = 1.5
    ideal_clocks: bool = False
    t0_ns: int = DEFAULT_T0_NS
    difficulty: float = 1.0

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise VimuError(f"unknown preset; choose {' or '.join(PRESETS)}", source="synth", field="preset")
        if not 3.0 <= self.duration_s <= 3600.0:
            raise VimuError(
                f"duration must be within 3..3600 s, got {self.duration_s}", source="synth", field="duration"
            )
        if not 0 < self.camera_rate_hz <= 100:
            raise VimuError("camera rate must be in (0, 100] Hz", source="synth", field="camera_rate_hz")
        if not 1 <= self.n_imus <= 5:
            raise VimuError("the MagPIE column has 1..5 IMUs", source="synth", field="n_imus")
        check_difficulty(self.difficulty)


@dataclass(frozen=True)
class Mounted(Motion):
    """``base`` with a fixed frame mounted on it: ``T_world_body(t) = T_world_base(t) ∘ T_base_body``.

    R_base_body: (3, 3) body → base; p_base_body: (3,) m, the body origin in the base frame.
    Derivatives are composed exactly (rigid-body kinematics of a point fixed on the base)."""

    base: Motion
    R_base_body: np.ndarray
    p_base_body: np.ndarray

    @property
    def t0_ns(self) -> int:  # type: ignore[override]
        return self.base.t0_ns

    @property
    def duration_s(self) -> float | None:
        return self.base.duration_s

    def _evaluate(self, t_s):
        R, p, v, a, w, al = self.base._evaluate(t_s)
        r = self.p_base_body
        wr = np.cross(w, r)
        v_b = v + np.einsum("nij,nj->ni", R, wr)
        a_b = a + np.einsum("nij,nj->ni", R, np.cross(al, r) + np.cross(w, wr))
        p_b = p + np.einsum("nij,j->ni", R, r)
        # ω and α rows are base-frame vectors: times R_base_body = R_body_base applied to each.
        return R @ self.R_base_body, p_b, v_b, a_b, w @ self.R_base_body, al @ self.R_base_body


def _time_windows(duration_s: float) -> dict[str, float]:
    """Still start (VIO initialization), ramps and still end, shortened for short sequences."""
    return {
        "still_start_s": min(2.0, 0.2 * duration_s),
        "ramp_s": min(2.0, 0.15 * duration_s),
        "still_end_s": min(1.0, 0.1 * duration_s),
    }


def _leading(points: np.ndarray, length: float) -> int:
    """How many leading points of a polyline cover ``length`` m (one beyond it, if there is one)."""
    return min(len(points), int(np.searchsorted(arc_length(points[:, :2]), length, side="left")) + 1)


def build_motion(preset: str, duration_s: float, t0_ns: int = DEFAULT_T0_NS, seed: int = 0) -> Mounted:
    """The body's motion for ``preset``: the hallway loop driven (or walked) for ``duration_s``.

    Cruise speed is ``SPEED[preset]``; the path is as much of the loop (laps repeat) as that
    speed covers, with waypoints at most 1 m apart and at least 8 of them, and the time law
    is fitted to last exactly ``duration_s``. ``realsense``: the slow hand-held walk with
    camera pans of :func:`~vimu.datasets.synth.world.realsense_walk_keys` (drawn from
    ``seed``), its key poses splined over motion time."""
    if preset == "realsense":
        return _realsense_motion(duration_s, t0_ns, seed)
    w = _time_windows(duration_s)
    moving = duration_s - w["still_start_s"] - w["still_end_s"] - w["ramp_s"]
    distance = SPEED[preset] * moving
    laps = int(np.ceil(distance / 40.0)) + 1
    spacing = min(1.0, distance / 8.0)
    if preset == "hallway":
        points = hallway_drive_waypoints(laps, spacing)
        points = points[: _leading(points, distance)]
        base = ground_robot(points, speed=None, duration_s=duration_s, height=ROBOT_HEIGHT, t0_ns=t0_ns, **w)
    else:
        points, attitudes = handheld_waypoints(laps, spacing)
        n = _leading(points, distance)
        base = handheld(points[:n], attitudes[:n], speed=None, duration_s=duration_s, t0_ns=t0_ns, **w)
    return Mounted(base, R_BASE_BODY, np.zeros(3))


def _realsense_motion(duration_s: float, t0_ns: int, seed: int) -> Mounted:
    w = dict(REALSENSE_WINDOWS)
    if duration_s < 3.0 * sum(w.values()):
        w = {k: v * duration_s / (3.0 * sum(w.values())) for k, v in w.items()}
    length = duration_s - w["still_start_s"] - w["ramp_s"] - w["still_end_s"]
    positions, attitudes, _ = realsense_walk_keys(length, seed)
    u = np.arange(positions.shape[0]) * REALSENSE_KEY_DT
    law = TimeLaw.fit(length, speed=1.0, duration_s=None, **w)
    base = SplineTrajectory(
        make_interp_spline(u, positions, k=5), law, make_interp_spline(u, attitudes, k=5), False, t0_ns
    )
    return Mounted(base, R_BASE_BODY, np.zeros(3))


def body_trajectory(state: KinematicState) -> PoseTrajectory:
    """The exact ``T_world_body`` poses of ``state`` as a ``PoseTrajectory``."""
    return PoseTrajectory(
        state.t_ns, state.p_world_body, state.quat_world_body_xyzw(), "world", "body", {}, "synthetic truth"
    )


class RenderedFrames:
    """Lazy camera images: frame ``i`` is rendered at the camera pose of stamp ``t_ns[i]``.

    R_world_cam (n, 3, 3), p_world_cam (n, 3) m. The last frame is cached. With
    ``count_features`` the goodFeaturesToTrack count (maxCorners 1000, quality 0.01, distance 7)
    of every rendered frame is kept in ``features`` (for a run's statistics)."""

    def __init__(
        self,
        renderer: Renderer,
        R_world_cam: np.ndarray,
        p_world_cam: np.ndarray,
        count_features: bool = False,
    ):
        self.renderer = renderer
        self.R_world_cam, self.p_world_cam = R_world_cam, p_world_cam
        self.count_features = count_features
        self.features: dict[int, int] = {}
        self._cached: tuple[int, np.ndarray] | None = None

    def __len__(self) -> int:
        return int(self.R_world_cam.shape[0])

    def make(self, index: int) -> np.ndarray:
        """Frame ``index`` rendered (no caching, no feature count)."""
        return self.renderer.render(self.R_world_cam[index], self.p_world_cam[index], frame=index)

    def __call__(self, index: int) -> np.ndarray:
        if self._cached is not None and self._cached[0] == index:
            return self._cached[1]
        image = self.make(index)
        if self.count_features:
            corners = cv2.goodFeaturesToTrack(image, maxCorners=1000, qualityLevel=0.01, minDistance=7)
            self.features[index] = 0 if corners is None else len(corners)
        self._cached = (index, image)
        return image


def camera_poses(motion: Motion, t_ns: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """(R_world_cam (n, 3, 3), p_world_cam (n, 3) m) at ``t_ns``: ``T_world_body ∘ T_body_cam``."""
    s = motion.state(t_ns)
    R = s.R_world_body @ camera.R_body_cam
    p = s.p_world_body + s.R_world_body @ camera.p_body_cam
    return R, p


def _imu0_calibration() -> ImuCalibration:
    return ImuCalibration("imu0", np.eye(3), np.zeros(3), rate_hz=REALSENSE_IMU.rate_hz, topic="/camera/imu")


@dataclass
class Synthetic:
    """A sequence with rendered images and what made it: ``sequence`` (lazy camera),
    ``world``, ``frames`` (the camera's loader, with feature counts), ``settings`` (the
    resolved configuration, for ``synth.json``) and ``motion`` (None for a recorded path)."""

    sequence: Sequence
    world: World
    frames: RenderedFrames
    settings: dict
    motion: Motion | None = None


def _column(motion, config: SynthConfig, progress: bool) -> tuple[dict, dict]:
    """The MagPIE column's samples and calibrations along ``motion`` (per-IMU clocks unless ideal)."""
    sim = simulate_array(
        motion,
        magpie_calibrations(config.n_imus),
        get_preset(config.imu_preset),
        config.duration_s,
        seed=config.seed,
        timing=Timing() if config.ideal_clocks else Timing.independent(),
        noise=config.imu_noise,
        truth_rate_hz=0,
        progress=progress,
    )
    return dict(sim.imus), dict(sim.calibrations)


def synthesize(config: SynthConfig, *, world: World | None = None, progress: bool = False) -> Synthetic:
    """Build the synthetic ``Sequence`` for ``config`` (IMUs simulated now, images on demand)."""
    if config.preset == "realsense":
        return synthesize_realsense(config, world=world, progress=progress)
    motion = build_motion(config.preset, config.duration_s, config.t0_ns)
    world = world or hallway_world(config.seed)
    camera = realsense_color_camera(config.camera_rate_hz)
    imus, calibs = _column(motion, config, progress)
    if config.with_imu0:
        # The RealSense IMU shares the camera's clock, so it samples on the body clock.
        rs = simulate_array(
            motion,
            [_imu0_calibration()],
            REALSENSE_IMU,
            config.duration_s,
            seed=config.seed + 1_000_003,
            noise=config.imu_noise,
            truth_rate_hz=0,
        )
        imus = {"imu0": rs.imus["imu0"], **imus}
        calibs = {"imu0": rs.calibrations["imu0"], **calibs}
    n_frames = int(np.floor(config.duration_s * config.camera_rate_hz + 1e-9)) + 1
    t_cam = config.t0_ns + np.round(np.arange(n_frames) * (1e9 / config.camera_rate_hz)).astype(np.int64)
    R_wc, p_wc = camera_poses(motion, t_cam, camera)
    renderer = Renderer(world, camera, noise_sigma=config.pixel_noise, seed=config.seed)
    frames = RenderedFrames(renderer, R_wc, p_wc)
    n_gt = int(np.floor(config.duration_s * GT_RATE_HZ + 1e-9)) + 1
    t_gt = config.t0_ns + np.round(np.arange(n_gt) * (1e9 / GT_RATE_HZ)).astype(np.int64)
    seq = Sequence(
        imus=imus,
        calibrations=calibs,
        cameras={"cam0": CameraStream("cam0", t_cam, frames, camera, "/camera/color/image_raw")},
        ground_truth=body_trajectory(motion.state(t_gt)),
        metadata={"generator": f"vimu synth {config.preset}", "config": asdict(config)},
    )
    return Synthetic(seq, world, frames, asdict(config), motion)


# Rendered frames are stored uncompressed and unfiltered: every VIO run decodes all of them, and
# a 640×480 frame then decodes in 0.3 ms instead of 3.0 ms CPU (OpenCV's default, zlib level 1)
# and encodes in 1 ms instead of 7.7, for 308 KB instead of ~180 KB (docs/frontend.md).
FAST_PNG = (cv2.IMWRITE_PNG_COMPRESSION, 0, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE)

# Draws the floor plan: (png path, world, ground truth, title). Plotting lives in vimu.eval.
FloorPlan = Callable[[Path, World, PoseTrajectory, str], object]


class RealSenseFrames(RenderedFrames):
    """The ``realsense`` camera: frame ``i`` is the JPEG of :class:`Degrader`'s pixels,
    decoded; :meth:`encoded` gives the file's bytes (what ``cam0/data/*.jpg`` holds)."""

    def __init__(self, make_degrader, R_world_cam: np.ndarray, p_world_cam: np.ndarray):
        super().__init__(None, R_world_cam, p_world_cam)
        self._make_degrader = make_degrader
        self._degrader: Degrader | None = None

    @property
    def degrader(self) -> Degrader:
        """The pixel chain, built on first use (a 1280×720 renderer takes seconds to set up)."""
        if self._degrader is None:
            self._degrader = self._make_degrader()
        return self._degrader

    @property
    def renderer(self) -> Renderer:  # type: ignore[override]
        return self.degrader.renderer

    @renderer.setter
    def renderer(self, value) -> None:  # the base class assigns it; the chain owns it here
        pass

    def _jpeg(self, index: int) -> bytes:
        d = self.degrader
        return d.jpeg(d.image(self.R_world_cam[index], self.p_world_cam[index], index))

    def make(self, index: int) -> np.ndarray:
        return cv2.imdecode(np.frombuffer(self._jpeg(index), np.uint8), cv2.IMREAD_GRAYSCALE)

    def encoded(self, index: int) -> bytes:
        """Frame ``index``'s JPEG file; decodes it too, for the cache and the feature count."""
        data = self._jpeg(index)
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
        if self.count_features:
            corners = cv2.goodFeaturesToTrack(image, maxCorners=1000, qualityLevel=0.01, minDistance=7)
            self.features[index] = 0 if corners is None else len(corners)
        self._cached = (index, image)
        return data


def _frame_times(config: SynthConfig, rng: np.random.Generator) -> np.ndarray:
    """True mid-exposure instants (int64 ns): the nominal rate with 0.2 ms·d jitter, 2 %·d of
    the frames after the still start dropped (never two in a row, never the first or last)."""
    d = config.difficulty
    n = int(np.floor(config.duration_s * config.camera_rate_hz + 1e-9)) + 1
    period = 1e9 / config.camera_rate_hz
    jitter = np.clip(rng.standard_normal(n) * 0.2e-3 * d * 1e9, -0.2 * period, 0.2 * period)
    t = config.t0_ns + np.round(np.arange(n) * period + jitter).astype(np.int64)
    drop = rng.random(n) < 0.02 * d
    drop[: int(REALSENSE_WINDOWS["still_start_s"] * config.camera_rate_hz) + 1] = False
    drop[-1] = False
    drop[1:] &= ~drop[:-1]
    return t[~drop]


def synthesize_realsense(
    config: SynthConfig, *, world: World | None = None, progress: bool = False
) -> Synthetic:
    """The ``realsense`` preset (``vimu.datasets.synth.realsense``): the slow hand-held walk seen
    by a D435i infrared imager through the pixel chain, a BMI055 imu0 as it comes from the
    factory and the MagPIE column; the camera's and imu0's *written* calibrations carry the
    drawn errors, the true ones are in ``settings["realism"]``."""
    d = config.difficulty
    rng = np.random.default_rng([config.seed, 0xD435])
    motion = build_motion("realsense", config.duration_s, config.t0_ns, config.seed)
    world = world or hallway_world(config.seed)
    true_cam = realsense_ir_camera(config.camera_rate_hz)
    err = draw_calibration_error(rng, d)
    written = written_camera(true_cam, err)
    t_true = _frame_times(config, rng)
    t_stamp = t_true - int(round(err.time_offset_s * 1e9))  # t_body = t_stamp + offset
    s = motion.state(t_true)
    R_wc = s.R_world_body @ true_cam.R_body_cam
    p_wc = s.p_world_body + s.R_world_body @ true_cam.p_body_cam
    omega_cam = s.omega_body @ true_cam.R_body_cam  # rows: R_cam_body ω
    v_world = s.v_world + np.einsum("nij,nj->ni", s.R_world_body, np.cross(s.omega_body, true_cam.p_body_cam))
    v_cam = np.einsum("nji,nj->ni", R_wc, v_world)
    # Metering: the auto exposure sees each frame's mean brightness (a 1/16-scale render).
    thumb_cam = thumbnail_camera(true_cam)
    thumb = Renderer(world, thumb_cam, noise_sigma=0.0, seed=config.seed)
    lens = vignette(thumb_cam, VIGNETTING * d)
    scene = np.array(
        [
            float((thumb.radiance(R_wc[k], p_wc[k])[0] * lens).mean())
            for k in tqdm(range(len(t_true)), desc="metering", unit="frame", disable=not progress)
        ]
    )
    photometric = auto_exposure(scene, d, rng)

    def degrader() -> Degrader:
        renderer = Renderer(world, true_cam, noise_sigma=0.0, seed=config.seed)
        return Degrader(renderer, photometric, omega_cam, v_cam, config.seed)

    frames = RealSenseFrames(degrader, R_wc, p_wc)

    imus, calibs = _column(motion, config, progress)
    imu0_report = None
    if config.with_imu0:
        errors = imu0_errors(_imu0_calibration(), d, config.seed)
        rs = simulate_array(
            motion,
            [errors.true],
            errors.preset,
            config.duration_s,
            seed=config.seed + 1_000_003,
            noise=config.imu_noise,
            truth_rate_hz=0,
            keep_biases=True,
        )
        imu0, defects = stamp_defects(rs.imus["imu0"], errors, rng)
        imus = {"imu0": imu0, **imus}
        calibs = {"imu0": errors.written, **calibs}
        gb, ab = rs.biases["imu0"]
        imu0_report = {
            "preset": preset_summary(errors.preset),
            "true": {
                "accel_M": errors.true.accel_M.tolist(),
                "gyro_M": errors.true.gyro_M.tolist(),
                "C_gyro_imu": errors.true.C_gyro_imu.tolist(),
                "turn_on_bias_gyro_rad_s": gb[0].tolist(),
                "turn_on_bias_accel_m_s2": ab[0].tolist(),
            },
            "written": {
                "accel_M": np.eye(3).tolist(),
                "gyro_M": np.eye(3).tolist(),
                "C_gyro_imu": np.eye(3).tolist(),
            },
            "scale_misalignment_max_abs": float(
                max(
                    np.abs(errors.true.accel_M - np.eye(3)).max(),
                    np.abs(errors.true.gyro_M - np.eye(3)).max(),
                )
            ),
            **defects,
        }
    n_gt = int(np.floor(config.duration_s * GT_RATE_HZ + 1e-9)) + 1
    t_gt = config.t0_ns + np.round(np.arange(n_gt) * (1e9 / GT_RATE_HZ)).astype(np.int64)
    realism = {
        "difficulty": d,
        "camera": {
            "true": camera_dict(true_cam),
            "written": camera_dict(written),
            "errors": {
                "fx_rel": err.fx_rel,
                "fy_rel": err.fy_rel,
                "cx_px": err.cx_px,
                "cy_px": err.cy_px,
                "rotation_deg": err.rotation_deg,
                "rotvec_body_cam_rad": err.rotvec_body_cam.tolist(),
                "translation_m": err.p_body_cam_m.tolist(),
                "time_offset_true_s": err.time_offset_s,
                "time_offset_written_s": 0.0,
                "distortion_kept": err.distortion_kept.tolist(),
                "ray_error": reprojection_error_px(true_cam, written),
            },
            "frames_dropped": int(np.floor(config.duration_s * config.camera_rate_hz + 1e-9))
            + 1
            - len(t_true),
            "frame_stamp_jitter_sigma_s": 0.2e-3 * d,
            "photometric": photometric.summary(),
        },
        "imu0": imu0_report,
    }
    settings = asdict(config) | {"realism": realism}
    seq = Sequence(
        imus=imus,
        calibrations=calibs,
        cameras={
            "cam0": CameraStream(
                "cam0", t_stamp, frames, written, "/camera/infra1/image_rect_raw", time_offset_s=0.0
            )
        },
        ground_truth=body_trajectory(motion.state(t_gt)),
        metadata={"generator": "vimu synth realsense", "config": asdict(config), "difficulty": d},
    )
    return Synthetic(seq, world, frames, settings, motion)


def camera_dict(m: CameraModel) -> dict:
    """A camera model as JSON-ready values (intrinsics px, distortion, T_body_cam)."""
    return {
        "fx": m.fx,
        "fy": m.fy,
        "cx": m.cx,
        "cy": m.cy,
        "width": m.width,
        "height": m.height,
        "distortion_model": m.distortion_model,
        "distortion": list(m.distortion),
        "R_body_cam": m.R_body_cam.tolist(),
        "p_body_cam_m": m.p_body_cam.tolist(),
    }


def _path_length(traj: PoseTrajectory) -> float:
    return float(np.linalg.norm(np.diff(traj.p_world_body, axis=0), axis=1).sum())


def write_folder(
    syn: Synthetic,
    out_dir: str | PathLike,
    *,
    bag: bool = False,
    ros2: bool = False,
    progress: bool = True,
    floorplan: FloorPlan | None = None,
) -> dict:
    """Write ``syn`` to ``out_dir`` (layout in the module docstring), rendering as it goes;
    ``floorplan`` (e.g. ``vimu.eval.synth_plot.plot_floorplan``) draws ``floorplan.png``.

    Returns the summary also written to ``synth.json``: the settings, counts, path length, and
    the goodFeaturesToTrack count (maxCorners 1000, quality 0.01, distance 7) of every frame."""
    from vimu.datasets.camchain import CamchainEntry, write_camchain
    from vimu.datasets.euroc import read_euroc, write_asl
    from vimu.datasets.kalibr import write_imu_chain

    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise VimuError("output folder exists and is not empty; choose a new one", source=out)
    seq = syn.sequence
    syn.frames.count_features = True
    encoded = {"cam0": (".jpg", syn.frames.encoded)} if isinstance(syn.frames, RealSenseFrames) else None
    write_asl(seq, out, progress=progress, encoded=encoded, png_params=FAST_PNG)
    write_imu_chain(out / "kalibr_imu_chain.yaml", seq.calibrations)
    cam = seq.cameras["cam0"]
    camchain = {"cam0": CamchainEntry("cam0", cam.model, cam.time_offset_s, cam.topic)}
    write_camchain(out / "camchain.yaml", camchain)
    if "realism" in syn.settings:
        (out / "truth.json").write_text(json.dumps(syn.settings["realism"], indent=2) + "\n")
    feats = np.array([syn.frames.features[i] for i in range(len(cam))])
    gt = seq.ground_truth
    summary = {
        "config": syn.settings,
        "frames": len(cam),
        "camera": {"width": cam.model.width, "height": cam.model.height, "rate_hz": cam.model.rate_hz},
        "imus": {n: {"samples": len(s), "rate_hz": seq.calibrations[n].rate_hz} for n, s in seq.imus.items()},
        "ground_truth": {"poses": len(gt), "frame": f"{gt.body} in {gt.world}"},
        "path_length_m": round(_path_length(gt), 3),
        "features_per_frame": {
            "min": int(feats.min()),
            "median": float(np.median(feats)),
            "max": int(feats.max()),
            "frames_below_150": int((feats < 150).sum()),
        },
    }
    if bag or ros2:
        from vimu.datasets.rosbag import write_bag

        # From the written ASL folder, so frames are not rendered twice and the bags carry
        # exactly the PNGs' pixels.
        written = read_euroc(out)
        if bag:
            write_bag(written, out / "sequence.bag", ros=1, progress=progress)
            summary["bag"] = "sequence.bag"
        if ros2:
            write_bag(written, out / "sequence_ros2", ros=2, storage="mcap", progress=progress)
            summary["ros2_bag"] = "sequence_ros2"
    title = f"{summary['path_length_m']:.1f} m in {gt.duration_s:.1f} s"
    if floorplan is not None:
        floorplan(out / "floorplan.png", syn.world, gt, f"{seq.metadata.get('generator', 'vimu')}: {title}")
    (out / "synth.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def write_synthetic(
    config: SynthConfig,
    out_dir: str | PathLike,
    *,
    bag: bool = False,
    ros2: bool = False,
    progress: bool = True,
    floorplan: FloorPlan | None = None,
) -> dict:
    """Synthesize ``config`` and write it to ``out_dir`` (see :func:`write_folder`)."""
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):  # fail before simulating anything
        raise VimuError("output folder exists and is not empty; choose a new one", source=out)
    syn = synthesize(config, progress=progress)
    return write_folder(syn, out, bag=bag, ros2=ros2, progress=progress, floorplan=floorplan)
