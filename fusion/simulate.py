"""Multi-IMU simulator: N IMUs on one rigid body, Kalibr's measurement model, realistic noise.

API
---
::

    from vimu.fusion import simulate as sim
    from vimu.fusion.motion import Static, ground_robot, hallway_loop

    calibs = sim.layout("axes", 6)                       # list[ImuCalibration]
    result = sim.simulate_array(Static(), calibs, "mems", duration_s=600, rate_hz=100, seed=1)
    result.imus["imu1"]        # ImuSamples, raw readings in imu1's frame (t_ns, gyro, accel)
    result.truth               # KinematicState of the body at truth_rate_hz (or None)
    result.calibrations        # dict[str, ImuCalibration] incl. the preset's NoiseDensities
    result.biases["imu1"]      # (gyro_bias, accel_bias), (n, 3) each, if keep_biases=True

Measurement model (the paper's eqs. 1–4 = Kalibr's IMU-chain model; ``r = p_body_imu``,
``f = R_body_world (a_world − g_world)`` the specific force at the body origin, g = (0, 0, −9.81),
so an IMU at rest reads +9.81 m/s² along world up)::

    a_i = M_a R_imu_body (f + α×r + ω×(ω×r)) + b_a + n_a
    ω_i = M_g C_gyro R_imu_body ω + A C_gyro R_imu_body (f + α×r + ω×(ω×r)) + b_g + n_g

(the g-sensitivity A acts on the specific force at the IMU, the form
:func:`vimu.fusion.correction.correct` inverts; Kalibr's magnitudes A ~ 3e-4 rad/s per m/s²
make the lever-arm part negligible either way.)

Errors per IMU and axis, all optional and drawn from :class:`~vimu.fusion.presets.SensorNoise`:
white noise (per-sample σ = N·√f), bias random walk (step σ = K/√f, Var b(t) = K²t), bias
instability as a first-order Gauss–Markov process, a constant turn-on bias, and quantization
(rounding to the LSB). Scale-misalignment, C_gyro and g-sensitivity come from the calibrations
(ideal for the ``axes``/``cube`` layouts, Kalibr's for ``magpie``; see :func:`randomize_intrinsics`).

Timing (:class:`Timing`): ideal synchronous sampling at ``rate_hz``, or per-IMU independent
clocks (random phase, clock-rate error in ppm, Gaussian stamp jitter). Each IMU's stamps are on
its own clock, ``t_imu = t_body − time_offset_s`` (Kalibr's sign convention).

Determinism: ``seed`` feeds ``numpy.random.SeedSequence``; IMU ``k`` (0-based) and each error
source get their own child stream, so the same seed reproduces every number, adding IMUs does
not change the first ones, and chunked generation (memory-bounded, for 10⁷ samples) gives the
same numbers as one pass.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from vimu.core.constants import GRAVITY_WORLD
from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.fusion.motion import KinematicState, Motion, skew
from vimu.fusion.presets import ImuPreset, SensorNoise, get_preset, magpie_calibrations

#: Layout names :func:`layout` knows (a file layout is read by the CLI / datasets).
LAYOUTS = ("axes", "cube", "magpie")

# Child-stream indices per IMU: fixed so that adding an error source never reshuffles the others.
_STREAM_TIMING, _STREAM_TURN_ON = 0, 1
_STREAM = {
    ("gyro", "white"): 2,
    ("gyro", "walk"): 3,
    ("gyro", "gm"): 4,
    ("accel", "white"): 5,
    ("accel", "walk"): 6,
    ("accel", "gm"): 7,
}


@dataclass(frozen=True)
class Timing:
    """How each IMU samples and stamps.

    synchronous: all IMUs sample at ``start + k/rate`` exactly (ideal). Otherwise each IMU gets a
    random phase in [0, 1/rate), a clock-rate error ~ N(0, clock_ppm_sigma) ppm, and its stamps
    Gaussian jitter of σ ``stamp_jitter_s`` (stamps may then reorder if the jitter is large,
    like real drivers; the true sampling instants stay ordered).
    """

    synchronous: bool = True
    clock_ppm_sigma: float = 0.0
    stamp_jitter_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.clock_ppm_sigma >= 0 and self.stamp_jitter_s >= 0):
            raise VimuError("clock ppm and jitter sigmas must be >= 0", source="timing")
        if self.synchronous and (self.clock_ppm_sigma or self.stamp_jitter_s):
            raise VimuError(
                "a synchronous clock has no ppm error or jitter; use Timing.independent", source="timing"
            )

    @classmethod
    def independent(cls, clock_ppm_sigma: float = 20.0, stamp_jitter_s: float = 0.5e-3) -> Timing:
        return cls(False, clock_ppm_sigma, stamp_jitter_s)


@dataclass
class Simulation:
    """Output of :func:`simulate_array`.

    imus: name → raw readings in that IMU's frame (``frame == name``), stamps on the IMU's clock.
    truth: the body's exact motion on a uniform grid at ``truth_rate_hz`` (None if 0).
    calibrations: name → the calibration used, with its preset's densities and the rate set.
    preset: the first IMU's preset (the only one unless a mapping was given); presets: per IMU.
    biases: name → (gyro, accel) total bias (n, 3) rad/s and m/s² at each sample (keep_biases).
    sample_times_ns: name → (n,) int64 true sampling instants on the body clock.
    """

    imus: dict[str, ImuSamples]
    truth: KinematicState | None
    calibrations: dict[str, ImuCalibration]
    preset: ImuPreset
    rate_hz: float
    seed: int
    biases: dict[str, tuple[np.ndarray, np.ndarray]] | None
    sample_times_ns: dict[str, np.ndarray]
    presets: dict[str, ImuPreset]


def axes_layout(n: int, spacing: float = 0.1) -> list[ImuCalibration]:
    """The paper's code's array: aligned IMUs along ±x, ±y, ±z at multiples of ``spacing`` m.

    IMU k (0-based) sits on direction (+x, −x, +y, −y, +z, −z)[k mod 6] at distance
    ``spacing·(k // 6 + 1)``; all frames equal the body frame.
    """
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    k = np.arange(n)
    pos = dirs[k % 6] * (spacing * (k // 6 + 1))[:, None]
    return [ImuCalibration(f"imu{i + 1}", np.eye(3), pos[i]) for i in range(n)]


def cube_layout(n: int, edge: float = 0.1) -> list[ImuCalibration]:
    """Aligned IMUs on a cube of ``edge`` m centred on the body origin: the 8 corners first, then
    the 6 face centres, then the 12 edge midpoints (n <= 26)."""
    g = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)], dtype=float)
    nonzero = np.abs(g).sum(1)  # 3: corner, 1: face centre, 2: edge midpoint, 0: the centre
    pts = np.concatenate([g[nonzero == 3], g[nonzero == 1], g[nonzero == 2]]) * edge / 2
    if n > len(pts):
        raise VimuError(f"the cube layout holds at most {len(pts)} IMUs", source="layout", field="n")
    return [ImuCalibration(f"imu{i + 1}", np.eye(3), pts[i]) for i in range(n)]


def layout(name: str, n: int, *, spacing: float = 0.1) -> list[ImuCalibration]:
    """``axes`` (:func:`axes_layout`), ``cube`` (edge = ``spacing``) or ``magpie`` (Kalibr's rig)."""
    if n < 1:
        raise VimuError("need at least one IMU", source="layout", field="n")
    if name == "axes":
        return axes_layout(n, spacing)
    if name == "cube":
        return cube_layout(n, spacing)
    if name == "magpie":
        return magpie_calibrations(n)
    raise VimuError(f"unknown layout; choose {', '.join(LAYOUTS)} or a file", source="layout", field=name)


def layout_from_poses(
    names: Sequence[str], p_body_imu: np.ndarray, q_body_imu_xyzw: np.ndarray, source: str = "layout"
) -> list[ImuCalibration]:
    """Aligned-intrinsics calibrations from IMU poses in the body: ``p_body_imu`` (N, 3) m and
    the quaternions (N, 4) (x, y, z, w) of ``R_body_imu``."""
    p = np.asarray(p_body_imu, dtype=float)
    q = np.asarray(q_body_imu_xyzw, dtype=float)
    if p.shape != (len(names), 3) or q.shape != (len(names), 4):
        raise VimuError(f"expected ({len(names)}, 3) positions and (N, 4) quaternions", source=source)
    norm = np.linalg.norm(q, axis=1)
    if np.any(np.abs(norm - 1) > 1e-3):
        raise VimuError(f"quaternion norms {norm.round(4)} are not 1", source=source, field="q")
    R_body_imu = Rotation.from_quat(q / norm[:, None]).as_matrix()
    return [ImuCalibration(str(nm), R.T, pos) for nm, R, pos in zip(names, R_body_imu, p, strict=True)]


def randomize_intrinsics(
    calibs: Sequence[ImuCalibration], preset: ImuPreset, seed: int
) -> list[ImuCalibration]:
    """Calibrations with random lower-triangular scale-misalignment for accel and gyro and a
    random small C_gyro, drawn from the preset's ``scale_sigma`` and ``misalignment_sigma_rad``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5CA1E]))
    out = []
    tril = np.tril_indices(3, -1)
    for c in calibs:
        Ms = []
        for _ in range(2):
            M = np.diag(1.0 + preset.scale_sigma * rng.standard_normal(3))
            M[tril] = preset.misalignment_sigma_rad * rng.standard_normal(3)
            Ms.append(M)
        C = Rotation.from_rotvec(preset.misalignment_sigma_rad * rng.standard_normal(3)).as_matrix()
        out.append(replace(c, accel_M=Ms[0], gyro_M=Ms[1], C_gyro_imu=C))
    return out


def ideal_intrinsics(calib: ImuCalibration) -> ImuCalibration:
    """``calib`` with identity scale-misalignment and C_gyro and no g-sensitivity (geometry kept)."""
    return replace(calib, accel_M=np.eye(3), gyro_M=np.eye(3), C_gyro_imu=np.eye(3), gyro_A=np.zeros((3, 3)))


def preset_summary(preset: ImuPreset) -> dict:
    """The preset as plain JSON-ready values, units in the keys."""

    def triad(s: SensorNoise, unit: str) -> dict:
        return {
            f"white_{unit}_per_sqrt_hz": s.white.tolist(),
            f"walk_{unit}_per_s_sqrt_s": s.walk.tolist(),
            f"bias_instability_{unit}": s.bias_instability.tolist(),
            "gauss_markov_correlation_time_s": s.correlation_time_s,
            f"turn_on_bias_sigma_{unit}": s.turn_on_bias.tolist(),
            f"lsb_{unit}": s.lsb,
        }

    return {
        "name": preset.name,
        "description": preset.description,
        "gyro": triad(preset.gyro, "rad_s"),
        "accel": triad(preset.accel, "m_s2"),
        "default_rate_hz": preset.rate_hz,
        "scale_sigma": preset.scale_sigma,
        "misalignment_sigma_rad": preset.misalignment_sigma_rad,
        "sources": list(preset.sources),
    }


def ideal_readings(
    state: KinematicState, calib: ImuCalibration, g_world: np.ndarray = GRAVITY_WORLD
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free (gyro (n, 3) rad/s, accel (n, 3) m/s²) of ``calib``'s IMU along ``state``."""
    f = state.specific_force_body(g_world)
    w, al, r = state.omega_body, state.alpha_body, calib.p_body_imu
    # f + α×r + ω×(ω×r), with α×r = −[r]× α and ω×(ω×r) = ω (ω·r) − r |ω|² (cheaper than np.cross).
    wr = np.einsum("nj,j->n", w, r)
    ww = np.einsum("nj,nj->n", w, w)
    f_at_imu = f - np.einsum("ij,nj->ni", skew(r), al) + w * wr[:, None] - ww[:, None] * r
    # einsum, not matmul: (n, 3) @ (3, 3) goes through threaded BLAS, ~10x slower on a loaded machine.
    accel = np.einsum("ij,nj->ni", calib.accel_M @ calib.R_imu_body, f_at_imu)
    CR = calib.C_gyro_imu @ calib.R_imu_body
    # g-sensitivity acts on the specific force the IMU itself feels (as vimu.fusion.correction inverts it).
    gyro = np.einsum("ij,nj->ni", calib.gyro_M @ CR, w) + np.einsum("ij,nj->ni", calib.gyro_A @ CR, f_at_imu)
    return gyro, accel


class _ErrorState:
    """Per-IMU, per-triad running state of the stochastic errors across chunks."""

    def __init__(
        self, noise: SensorNoise, rate_hz: float, rngs: dict[str, np.random.Generator], turn_on: np.ndarray
    ):
        self.noise, self.rate, self.rngs = noise, rate_hz, rngs
        self.walk = turn_on.copy()  # walk starts from the turn-on bias
        self.phi = np.exp(-1.0 / (rate_hz * noise.correlation_time_s))
        sig = noise.gauss_markov_sigma
        # Stationary start: the state before the first sample is drawn from the steady state N(0, σ²).
        self.gm_prev = sig * rngs["gm"].standard_normal(3) if np.any(sig > 0) else np.zeros(3)

    def chunk(self, n: int, first: bool) -> tuple[np.ndarray, np.ndarray]:
        """(bias (n, 3), white noise (n, 3)) for the next ``n`` samples."""
        nz, f = self.noise, self.rate
        white = self.rngs["white"].standard_normal((n, 3)) * (nz.white * np.sqrt(f))
        steps = self.rngs["walk"].standard_normal((n, 3)) * (nz.walk / np.sqrt(f))
        if first:
            steps[0] = 0.0  # b[0] is the turn-on bias; Var b(k/f) = K² k/f
        walk = self.walk + np.cumsum(steps, axis=0)
        self.walk = walk[-1].copy()
        bias = walk
        sig = nz.gauss_markov_sigma
        if np.any(sig > 0):
            from scipy.signal import lfilter  # here: scipy.signal takes ~0.6 s to load

            drive = self.rngs["gm"].standard_normal((n, 3)) * (sig * np.sqrt(1.0 - self.phi**2))
            gm, _ = lfilter([1.0], [1.0, -self.phi], drive, axis=0, zi=(self.phi * self.gm_prev)[None, :])
            self.gm_prev = gm[-1].copy()
            bias = bias + gm
        return bias, white


def simulate_array(
    motion: Motion,
    calibs: Sequence[ImuCalibration] | str,
    preset: ImuPreset | str | Mapping[str, ImuPreset | str],
    duration_s: float,
    rate_hz: float | None = None,
    seed: int = 0,
    *,
    n_imus: int | None = None,
    timing: Timing | None = None,
    start_ns: int | None = None,
    noise: bool = True,
    truth_rate_hz: float = 200.0,
    keep_biases: bool = False,
    chunk_size: int = 1 << 18,
    progress: bool = False,
) -> Simulation:
    """Simulate every IMU of ``calibs`` on the rigid body following ``motion``.

    calibs: the array's calibrations, or a layout name (``axes``/``cube``/``magpie``, with
        ``n_imus``). preset: an :class:`ImuPreset` or its name (``mems``, ``tactical``, ...) for
        every IMU, or a mapping IMU name → preset for a mixed array (e.g.
        :func:`~vimu.fusion.presets.magpie_allan_presets`).
    duration_s: s of data from ``start_ns`` (default: the motion's origin ``t0_ns``).
    rate_hz: nominal sample rate (default: the (first) preset's). noise=False gives exact readings
        (no stochastic error, no quantization; the calibrations' intrinsics still apply).
    truth_rate_hz: rate of ``Simulation.truth`` (capped at ``rate_hz``; 0 for none).
    chunk_size: samples generated at once per IMU (bounds temporary memory; results do not
        depend on it). progress: show a tqdm bar over chunks.
    """
    if isinstance(calibs, str):
        calibs = layout(calibs, n_imus or 1)
    calibs = list(calibs)
    if not calibs:
        raise VimuError("no IMUs to simulate", source="simulate", field="calibs")
    names = [c.name for c in calibs]
    if len(set(names)) != len(names):
        raise VimuError(f"IMU names repeat: {names}", source="simulate", field="calibs")
    presets = _per_imu_presets(preset, names)
    rate_hz = float(rate_hz or presets[names[0]].rate_hz)
    if not (rate_hz > 0 and duration_s > 0):
        raise VimuError("rate and duration must be > 0", source="simulate", field="rate_hz")
    timing = timing or Timing()
    start_ns = int(motion.t0_ns if start_ns is None else start_ns)
    n = int(np.floor(duration_s * rate_hz + 1e-9)) + 1
    root = np.random.SeedSequence(seed)
    children = root.spawn(len(calibs))

    bar = tqdm(total=len(calibs) * n, unit="sample", unit_scale=True, desc="simulate") if progress else None
    imus, biases, sample_times, out_calibs = {}, {} if keep_biases else None, {}, {}
    for calib, child in zip(calibs, children, strict=True):
        preset = presets[calib.name]
        streams = [np.random.default_rng(s) for s in child.spawn(8)]
        times = _imu_clock(timing, start_ns, n, rate_hz, streams[_STREAM_TIMING])
        offset_ns = int(round(calib.time_offset_s * 1e9))
        stamps = times - offset_ns if offset_ns else times  # shared when equal: 80 MB per 10⁷ samples
        if not timing.synchronous and timing.stamp_jitter_s > 0:
            stamps = stamps + np.round(
                streams[_STREAM_TIMING].standard_normal(n) * timing.stamp_jitter_s * 1e9
            ).astype(np.int64)
        gyro = np.empty((n, 3))
        accel = np.empty((n, 3))
        gb = np.empty((n, 3)) if keep_biases else None
        ab = np.empty((n, 3)) if keep_biases else None
        errs = None
        if noise:
            turn_on = streams[_STREAM_TURN_ON].standard_normal((2, 3))
            errs = {
                sensor: _ErrorState(
                    getattr(preset, sensor),
                    rate_hz,
                    {kind: streams[_STREAM[(sensor, kind)]] for kind in ("white", "walk", "gm")},
                    turn_on[i] * getattr(preset, sensor).turn_on_bias,
                )
                for i, sensor in enumerate(("gyro", "accel"))
            }
        for lo in range(0, n, chunk_size):
            hi = min(n, lo + chunk_size)
            g, a = ideal_readings(motion.state(times[lo:hi]), calib)
            if errs is not None:
                for sensor, values, store in (("gyro", g, gb), ("accel", a, ab)):
                    bias, white = errs[sensor].chunk(hi - lo, lo == 0)
                    values += bias + white
                    lsb = getattr(preset, sensor).lsb
                    if lsb > 0:
                        np.round(values / lsb, out=values)
                        values *= lsb
                    if store is not None:
                        store[lo:hi] = bias
            gyro[lo:hi], accel[lo:hi] = g, a
            if bar is not None:
                bar.update(hi - lo)
        imus[calib.name] = ImuSamples(stamps, gyro, accel, frame=calib.name, name=calib.name)
        sample_times[calib.name] = times
        if keep_biases:
            biases[calib.name] = (gb, ab)
        out_calibs[calib.name] = replace(calib, noise=preset.densities(), rate_hz=rate_hz)
    if bar is not None:
        bar.close()

    truth = None
    if truth_rate_hz > 0:
        tr = min(float(truth_rate_hz), rate_hz)
        k = np.arange(int(np.floor(duration_s * tr + 1e-9)) + 1)
        truth = _state_chunked(motion, start_ns + np.round(k * (1e9 / tr)).astype(np.int64), chunk_size)
    return Simulation(
        imus, truth, out_calibs, presets[names[0]], rate_hz, int(seed), biases, sample_times, presets
    )


def _per_imu_presets(preset, names: list[str]) -> dict[str, ImuPreset]:
    if isinstance(preset, Mapping):
        missing = [n for n in names if n not in preset]
        if missing:
            raise VimuError(f"no preset for IMUs {missing}", source="simulate", field="preset")
        return {n: get_preset(preset[n]) if isinstance(preset[n], str) else preset[n] for n in names}
    one = get_preset(preset) if isinstance(preset, str) else preset
    return dict.fromkeys(names, one)


def _state_chunked(motion: Motion, t_ns: np.ndarray, chunk: int) -> KinematicState:
    """``motion.state(t_ns)`` evaluated ``chunk`` stamps at a time into preallocated arrays."""
    n = t_ns.shape[0]
    parts = {"R_world_body": (n, 3, 3)} | dict.fromkeys(
        ("p_world_body", "v_world", "a_world", "omega_body", "alpha_body"), (n, 3)
    )
    out = {name: np.empty(shape) for name, shape in parts.items()}
    for lo in range(0, n, chunk):
        s = motion.state(t_ns[lo : lo + chunk])
        for name in parts:
            out[name][lo : lo + chunk] = getattr(s, name)
    return KinematicState(t_ns, **out)


def _imu_clock(timing: Timing, start_ns: int, n: int, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
    """(n,) int64 ns true sampling instants of one IMU on the body clock."""
    k = np.arange(n, dtype=float)
    if timing.synchronous:
        return start_ns + np.round(k * (1e9 / rate_hz)).astype(np.int64)
    phase = rng.uniform(0.0, 1.0 / rate_hz)
    period = 1.0 / (rate_hz * (1.0 + 1e-6 * timing.clock_ppm_sigma * rng.standard_normal()))
    return start_ns + np.round((phase + k * period) * 1e9).astype(np.int64)


def to_pose_trajectory(state: KinematicState) -> PoseTrajectory:
    """``truth`` as a :class:`vimu.core.sequence.PoseTrajectory` (world ← body), e.g. for TUM."""
    return PoseTrajectory(state.t_ns, state.p_world_body, state.quat_world_body_xyzw(), "world", "body")
