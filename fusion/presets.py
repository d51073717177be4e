"""IMU presets for the simulator: noise models with their sources, and the MagPIE rig's calibration.

Every number here cites where it comes from. Units are SI and continuous-time (CONVENTIONS:
noise): white density N in U/√Hz (= rad/√s for a gyro, m/s/√s for an accelerometer), random walk
K in U/s/√s, bias instability B as the IEEE-952 coefficient in U (ADEV floor 0.664·B).

Presets (:data:`PRESETS`, :func:`get_preset`):

- ``mems`` — the paper's LSM6DSOX IMUs as their authors characterized them: the mean over
  IMU1..IMU5 and the three axes of ``magpie/allan_parameters_authors.csv`` (1-hour static log).
  Walk and bias instability average only the entries the authors' fit found (non-zero); no fit
  found an accelerometer walk on Z, the others give it. Quantization is the LSB at the
  LSM6DSOX power-on full scales (±250 dps: 8.75 mdps/LSB; ±2 g: 0.061 mg/LSB, ST DS12814
  Table 2), turn-on bias σ its typical zero-rate level (±1 dps) and zero-g offset (±20 mg).
- ``mems-kalibr`` — the same IMUs with the (inflated, VIO-tuning) densities of
  ``magpie/kalibr_imu_chain.yaml``, mean of imu1..imu5: ~10× the Allan white noise.
- ``mems-datasheet`` — LSM6DSOX typical datasheet values (ST DS12814): rate noise density
  3.8 mdps/√Hz, acceleration noise density 70 µg/√Hz (high-performance mode).
- ``tactical`` — a tactical-grade IMU, ADIS16495-class (Analog Devices datasheet, typical):
  ARW 0.12 °/√h = 3.49e-5 rad/√s, gyro in-run bias stability 0.8 °/h, VRW 0.008 m/s/√h =
  1.33e-4 m/s/√s, accelerometer in-run bias stability 3.2 µg. The VRW is the corrected value
  of the paper's Table 1 (printed there as 1.30e-3, a 10× typo for 1.3e-4). The datasheet gives
  no rate random walk; K is set so the +½ line meets the bias-instability floor at τ = 1000 s
  (``K = 0.664·B·√(3/1000)``), an assumption stated here and in docs/simulation.md.
- ``bmi055`` — the RealSense D435i's Bosch BMI055 (the ``realsense`` synthetic preset's imu0):
  gyro 1.7e-4 rad/s/√Hz, accel 2.0e-3 m/s²/√Hz, turn-on biases σ 0.01 rad/s and 0.1 m/s²,
  ±1 % sensitivity (see ``_bmi055`` for the sources).

``magpie_calibrations()`` returns the rig's five LSM6DSOX IMUs as Kalibr calibrated them
(``magpie/kalibr_imu_chain.yaml``, copied here as numbers so the package needs no data files;
tests check the copy against the file).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from vimu.core.constants import STANDARD_GRAVITY
from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration, NoiseDensities

_DEG = np.pi / 180.0
_G = STANDARD_GRAVITY  # datasheet values given in g

#: ADEV peak of a first-order Gauss–Markov process is 0.6174·σ (at τ ≈ 1.89 T_c); a GM process
#: standing in for bias instability B gets σ = 0.664·B / 0.6174 so its peak sits on B's floor.
GM_PEAK_ADEV_PER_SIGMA = 0.6174


def _axes3(value, name: str) -> np.ndarray:
    v = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise VimuError("must be finite and >= 0 (one value or one per axis)", source="preset", field=name)
    return v


@dataclass(frozen=True)
class SensorNoise:
    """Stochastic errors of one sensor triad (gyro: U = rad/s; accelerometer: U = m/s²).

    white: (3,) U/√Hz continuous white density N; per-sample σ = N·√f.
    walk: (3,) U/s/√s bias random walk K; per-step σ = K/√f, so Var b(t) = K²·t.
    bias_instability: (3,) U, IEEE-952 B; simulated as a Gauss–Markov process with
        correlation time ``correlation_time_s`` and σ = 0.664·B/0.6174 (0 disables it).
    correlation_time_s: s, the Gauss–Markov correlation time.
    turn_on_bias: (3,) U, σ of a constant bias drawn once per IMU and run.
    lsb: U, output quantization step (readings are rounded to multiples of it; 0 disables).
    """

    white: np.ndarray
    walk: np.ndarray
    bias_instability: np.ndarray = field(default_factory=lambda: np.zeros(3))
    correlation_time_s: float = 100.0
    turn_on_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lsb: float = 0.0

    def __post_init__(self) -> None:
        for name in ("white", "walk", "bias_instability", "turn_on_bias"):
            object.__setattr__(self, name, _axes3(getattr(self, name), name))
        if not self.correlation_time_s > 0 or not self.lsb >= 0:
            raise VimuError("correlation_time_s must be > 0 and lsb >= 0", source="preset", field="noise")

    @property
    def gauss_markov_sigma(self) -> np.ndarray:
        """(3,) U, steady-state σ of the Gauss–Markov bias-instability process."""
        return 0.664 * self.bias_instability / GM_PEAK_ADEV_PER_SIGMA


@dataclass(frozen=True)
class ImuPreset:
    """A simulated IMU model: noise of both triads, default rate and the sources of the numbers.

    scale_sigma: σ of scale-factor errors (fraction) and misalignment_sigma_rad: σ of small axis
    misalignments, used only by :func:`vimu.fusion.simulate.randomize_intrinsics`.
    """

    name: str
    description: str
    gyro: SensorNoise
    accel: SensorNoise
    rate_hz: float
    sources: tuple[str, ...]
    scale_sigma: float = 0.0
    misalignment_sigma_rad: float = 0.0

    def densities(self) -> NoiseDensities:
        """Axis-mean continuous densities, as Kalibr and GTSAM take them."""
        return NoiseDensities(
            gyro_white=float(self.gyro.white.mean()),
            gyro_walk=float(self.gyro.walk.mean()),
            accel_white=float(self.accel.white.mean()),
            accel_walk=float(self.accel.walk.mean()),
        )

    def white_and_walk(self) -> ImuPreset:
        """This preset with only white noise and bias random walk (no instability, turn-on bias, LSB)."""

        def strip(s: SensorNoise) -> SensorNoise:
            return replace(s, bias_instability=np.zeros(3), turn_on_bias=np.zeros(3), lsb=0.0)

        return replace(self, name=f"{self.name}/white+walk", gyro=strip(self.gyro), accel=strip(self.accel))


# The authors' Allan fits (magpie/allan_parameters_authors.csv): per IMU, per channel
# (gx, gy, gz, ax, ay, az), the white (WN), random walk (RW), quantization (QN) and
# bias-instability (BI) coefficients; 0 where their fit found no such term.
MAGPIE_ALLAN: dict[str, dict[str, tuple[float, ...]]] = {
    "IMU1": {
        "WN": (4.723e-05, 4.475e-05, 4.667e-05, 0.0006028, 0.00108, 0.0007627),
        "RW": (4.737e-07, 0.0, 0.0, 1.826e-05, 1.36e-05, 0.0),
        "QN": (0.0, 0.0, 0.0, 1.85e-05, 2.825e-05, 0.0),
        "BI": (1.378e-05, 7.192e-06, 1.617e-05, 0.0003984, 0.0004282, 0.00099),
    },
    "IMU2": {
        "WN": (5.113e-05, 6.072e-05, 2.91e-05, 0.000571, 0.000695, 0.000503),
        "RW": (1.991e-06, 0.0, 2.04e-07, 3.18e-05, 5.04e-05, 0.0),
        "QN": (0.0, 0.0, 0.0, 0.0, 3.05e-05, 0.0),
        "BI": (1.226e-05, 1.514e-05, 3.827e-06, 0.0003531, 0.000335, 0.000967),
    },
    "IMU3": {
        "WN": (5.219e-05, 5.596e-05, 4.077e-05, 0.0005916, 0.000621, 0.000481),
        "RW": (2.214e-06, 1.178e-06, 4.338e-06, 4.082e-05, 6.211e-05, 0.0),
        "QN": (0.0, 0.0, 0.0, 0.0, 6.036e-06, 0.0),
        "BI": (1.345e-05, 6.839e-06, 0.0, 0.00035, 0.0003123, 0.000776),
    },
    "IMU4": {
        "WN": (5.416e-05, 5.48e-05, 5.055e-05, 0.0005931, 0.0005914, 0.0004899),
        "RW": (2.126e-06, 6.922e-07, 0.0, 3.301e-05, 2.9e-05, 0.0),
        "QN": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        "BI": (1.46e-05, 4.005e-06, 1.085e-05, 0.0003752, 0.0003888, 0.0007942),
    },
    "IMU5": {
        "WN": (5.689e-05, 4.984e-05, 5.095e-05, 0.0005756, 0.0005372, 0.0005763),
        "RW": (9.375e-07, 5.692e-07, 1.757e-06, 0.0, 0.0, 0.0),
        "QN": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        "BI": (9.057e-06, 5.726e-06, 1.366e-05, 0.000389, 0.000452, 0.0004725),
    },
}


def _allan_mean(key: str, sensor: slice) -> float:
    """Mean of the authors' non-zero ``key`` coefficients over IMU1..5 and the sensor's three axes."""
    values = np.array([MAGPIE_ALLAN[imu][key][sensor] for imu in MAGPIE_ALLAN]).ravel()
    return float(values[values > 0].mean())


_GYRO, _ACCEL = slice(0, 3), slice(3, 6)
_ALLAN_SOURCE = (
    "magpie/allan_parameters_authors.csv (authors' Allan fits, 1-hour static log), mean of IMU1..5"
)
_LSM_SOURCE = "ST LSM6DSOX datasheet DS12814, typical values"
_LSM_TURN_ON = {"gyro": 1.0 * _DEG, "accel": 0.020 * _G}  # zero-rate level ±1 dps, zero-g offset ±20 mg
_LSM_LSB = {"gyro": 8.75e-3 * _DEG, "accel": 0.061e-3 * _G}  # at ±250 dps and ±2 g


def _mems(name: str, description: str, gyro_white, gyro_walk, accel_white, accel_walk, sources) -> ImuPreset:
    return ImuPreset(
        name=name,
        description=description,
        gyro=SensorNoise(
            white=gyro_white,
            walk=gyro_walk,
            bias_instability=_allan_mean("BI", _GYRO),
            turn_on_bias=_LSM_TURN_ON["gyro"],
            lsb=_LSM_LSB["gyro"],
        ),
        accel=SensorNoise(
            white=accel_white,
            walk=accel_walk,
            bias_instability=_allan_mean("BI", _ACCEL),
            turn_on_bias=_LSM_TURN_ON["accel"],
            lsb=_LSM_LSB["accel"],
        ),
        rate_hz=105.0,  # the MagPIE rig's LSM6DSOX rate
        sources=sources,
        scale_sigma=0.01,  # sensitivity tolerance ±1 % (DS12814)
        misalignment_sigma_rad=0.5 * _DEG,
    )


def _tactical() -> ImuPreset:
    gyro_b, accel_b = 0.8 * _DEG / 3600.0, 3.2e-6 * _G
    rrw = 0.664 * np.sqrt(3.0 / 1000.0)  # K such that K²τ/3 = (0.664 B)² at τ = 1000 s
    return ImuPreset(
        name="tactical",
        description="tactical-grade IMU (ADIS16495-class); VRW = the paper's corrected 1.3e-4",
        gyro=SensorNoise(
            white=0.12 * _DEG / 60.0, walk=rrw * gyro_b, bias_instability=gyro_b, correlation_time_s=300.0
        ),
        accel=SensorNoise(
            white=0.008 / 60.0, walk=rrw * accel_b, bias_instability=accel_b, correlation_time_s=300.0
        ),
        rate_hz=200.0,
        sources=(
            "Analog Devices ADIS16495 datasheet, typical: ARW 0.12 deg/sqrt(h), VRW 0.008 m/s/sqrt(h), "
            "in-run bias stability 0.8 deg/h and 3.2 ug",
            "paper Table 1 tactical VRW, corrected from 1.30e-3 to 1.3e-4 m/s/sqrt(s)",
            "rate random walk not on the datasheet: K = 0.664 B sqrt(3/1000 s) (assumption)",
        ),
    )


def _bmi055() -> ImuPreset:
    # Bosch BMI055 (the RealSense D435i's IMU). Densities are the class values hand-held VIO
    # configurations use for this part (an Allan fit of a D435i at rest: gyro 1.7e-4 rad/s/√Hz,
    # accel 2.0e-3 m/s²/√Hz); the datasheet's typical 0.014 °/s/√Hz and 150 µg/√Hz bracket
    # them. Walks from the same fits. Turn-on bias: the uncalibrated part's zero-rate offset
    # (datasheet ±1 °/s ≈ 0.017 rad/s; σ 0.01 rad/s) and zero-g offset (±70 mg; σ 0.1 m/s²).
    return ImuPreset(
        name="bmi055",
        description="Bosch BMI055 (RealSense D435i IMU), hand-held VIO class values",
        gyro=SensorNoise(white=1.7e-4, walk=1.1e-5, turn_on_bias=0.01, lsb=0.061 * _DEG),
        accel=SensorNoise(white=2.0e-3, walk=4.0e-4, turn_on_bias=0.1, lsb=0.98e-3 * _G),
        rate_hz=200.0,
        sources=(
            "Allan fit of a RealSense D435i BMI055 at rest as used by hand-held VIO configurations: "
            "gyro 1.7e-4 rad/s/sqrt(Hz), walk 1.1e-5; accel 2.0e-3 m/s^2/sqrt(Hz), walk 4.0e-4",
            "Bosch BMI055 datasheet BST-BMI055-DS000: zero-rate offset +-1 deg/s, zero-g offset "
            "+-70 mg, LSB 0.061 deg/s (+-2000 deg/s) and 0.98 mg (+-2 g), sensitivity tolerance +-1 %",
        ),
        scale_sigma=0.01,
        misalignment_sigma_rad=0.5 * _DEG,
    )


PRESETS: dict[str, ImuPreset] = {
    "mems": _mems(
        "mems",
        "LSM6DSOX-class MEMS IMU, the paper's authors' Allan fits",
        _allan_mean("WN", _GYRO),
        _allan_mean("RW", _GYRO),
        _allan_mean("WN", _ACCEL),
        _allan_mean("RW", _ACCEL),
        (_ALLAN_SOURCE, _LSM_SOURCE + " (LSB at +-250 dps / +-2 g, turn-on bias, sensitivity tolerance)"),
    ),
    "mems-kalibr": _mems(
        "mems-kalibr",
        "LSM6DSOX-class MEMS IMU with the Kalibr calibration's (inflated) densities",
        # magpie/kalibr_imu_chain.yaml, mean over imu1..imu5.
        5.0070e-04,
        5.13428e-05,
        6.8592e-03,
        5.55152e-04,
        (
            "magpie/kalibr_imu_chain.yaml noise densities and random walks, mean of imu1..imu5",
            _ALLAN_SOURCE + " (bias instability)",
            _LSM_SOURCE,
        ),
    ),
    "mems-datasheet": _mems(
        "mems-datasheet",
        "LSM6DSOX typical datasheet noise",
        3.8e-3 * _DEG,
        _allan_mean("RW", _GYRO),
        70e-6 * _G,
        _allan_mean("RW", _ACCEL),
        (
            _LSM_SOURCE + ": rate noise density 3.8 mdps/sqrt(Hz), acceleration noise density 70 ug/sqrt(Hz)",
            _ALLAN_SOURCE + " (walk and bias instability, not on the datasheet)",
        ),
    ),
    "tactical": _tactical(),
    "bmi055": _bmi055(),
}


def get_preset(name: str) -> ImuPreset:
    """The preset called ``name`` (see :data:`PRESETS`)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise VimuError(
            f"unknown preset; choose one of {', '.join(PRESETS)}", source="preset", field=name
        ) from None


# magpie/kalibr_imu_chain.yaml, imu1..imu5 (the LSM6DSOX column; body = imu0, the RealSense IMU).
# C_i_b = R_imu_body; t is T_i_b's translation (p_body_imu = −C_i_bᵀ t).
MAGPIE_KALIBR: dict[str, dict] = {
    "imu1": {
        "C_i_b": (
            (0.9999954571804308, 0.0023348540262827133, -0.0019063250449577553),
            (0.0017039554379139172, 0.08380340011494619, 0.9964808511281287),
            (0.002486393847861874, -0.9964795725883446, 0.08379904092400531),
        ),
        "t": (-0.012034244261993298, 0.023763881959034748, -0.1487085539332768),
        "accel_M": (
            (1.0067886605208658, 0.0, 0.0),
            (-0.00016487858669112543, 1.0018627959510005, 0.0),
            (0.003513332522239426, -0.0034190293680935097, 1.0070096090892349),
        ),
        "gyro_M": (
            (0.8623152041359442, 0.0, 0.0),
            (0.0015668737086602515, 0.8829328235399099, 0.0),
            (0.002068471984583883, -0.012319554861809712, 0.8751908141588398),
        ),
        "C_gyro_i": (
            (0.99993284772991, -0.007321390665675739, 0.0089831658936377),
            (0.0073518864944263455, 0.9999673078154537, -0.003366461834936959),
            (-0.008958225032065836, 0.0034322789853931984, 0.9999539837738738),
        ),
        "A": (
            (-1.1973888312601635e-05, -0.0002347333476440975, 0.00018147685292041693),
            (0.00032023797929944846, -0.00013369643814293392, 6.484588945149461e-05),
            (8.251062697027483e-05, 0.0002627710448888386, 0.00020824241173738255),
        ),
        "time_offset": 0.0,
        "rostopic": "/imu_chatter_B1",
    },
    "imu2": {
        "C_i_b": (
            (0.9999935025993001, 0.0002067918022825143, 0.0035988882081533797),
            (-0.003603716339437424, 0.08209936960799491, 0.9966176331665597),
            (-8.937409662999212e-05, -0.9966241271146916, 0.08209958139449003),
        ),
        "t": (-0.012490935051393816, 0.021829718255727996, -0.07147962418519861),
        "accel_M": (
            (1.0068444561026795, 0.0, 0.0),
            (-0.0013693216968147153, 0.9981546098653556, 0.0),
            (0.007110708246489197, -0.001417073341060579, 1.009652949207838),
        ),
        "gyro_M": (
            (0.8637694533439392, 0.0, 0.0),
            (0.001850306721331423, 0.8738853001849585, 0.0),
            (-0.01568705381941783, -0.002587935821508085, 0.8675635280131061),
        ),
        "C_gyro_i": (
            (0.9999853023239859, 0.0008669748525596853, -0.00535196137980088),
            (-0.0008576081996507661, 0.9999980971821605, 0.0017521815640452012),
            (0.005353470293346437, -0.0017475659250847243, 0.9999841430588562),
        ),
        "A": (
            (7.472135328362004e-05, 0.00020768324831197245, -6.120748961569671e-05),
            (0.00023204367987441472, 0.00014372991117946987, -0.00045687757553645563),
            (7.591801237261571e-05, 0.0003201566970232771, -7.173847983534e-05),
        ),
        "time_offset": 0.0008125000000000001,
        "rostopic": "/imu_chatter_B2",
    },
    "imu3": {
        "C_i_b": (
            (0.9999578824756792, -0.007896134398342351, -0.004678069721515442),
            (0.005521612073932939, 0.11043311115519444, 0.9938682205205526),
            (-0.00733110324992377, -0.9938521917378601, 0.11047205937698074),
        ),
        "t": (-0.012937550720053119, 0.020525457709254992, 0.005866060537047356),
        "accel_M": (
            (1.0035345146353705, 0.0, 0.0),
            (-0.0019903120108592, 0.9993266004510527, 0.0),
            (0.00876209056138892, 0.000788843454762016, 0.9942309827246059),
        ),
        "gyro_M": (
            (0.8710749242413586, 0.0, 0.0),
            (0.014714809860154622, 0.8795345550472826, 0.0),
            (0.000372873144321399, -0.006830072141064297, 0.8717506381994413),
        ),
        "C_gyro_i": (
            (0.9999686663399425, 0.006837875953475754, 0.003988707906342864),
            (-0.006821540072369456, 0.9999683488575889, -0.00409485946875917),
            (-0.004016581800275173, 0.004067522031004496, 0.9999836610341039),
        ),
        "A": (
            (2.1487488367070687e-05, 0.0002101879953308209, 0.0001549098317991632),
            (9.14131070363466e-05, -5.523704039503881e-05, -0.000174685083665046),
            (6.352073146699329e-05, 0.000304866272657414, -4.268268808484731e-05),
        ),
        "time_offset": 0.0015,
        "rostopic": "/imu_chatter_B3",
    },
    "imu4": {
        "C_i_b": (
            (0.99997426718641, -0.006065342877448698, 0.003831002581728692),
            (-0.0034807523204498435, 0.05673956100909089, 0.9983829458578404),
            (-0.006272904294337081, -0.9983705894267292, 0.056716988984249206),
        ),
        "t": (-0.012830989863259814, 0.02160852503234203, 0.08229916082150696),
        "accel_M": (
            (1.0073853487663278, 0.0, 0.0),
            (-0.00011428679816457912, 0.9897030324357753, 0.0),
            (0.006023928789731069, -0.001693452925442081, 0.9910166406717835),
        ),
        "gyro_M": (
            (0.8686651651934979, 0.0, 0.0),
            (-0.000492002383407138, 0.8713090523085487, 0.0),
            (-0.0034888161396177, 0.0016117412524507037, 0.8646577823992685),
        ),
        "C_gyro_i": (
            (0.9999908534225171, 0.002800219455677289, 0.003232930915664151),
            (-0.0027929178378532224, 0.9999935441231043, -0.002260823315454276),
            (-0.003239240845693932, 0.002251773326235741, 0.9999922183875385),
        ),
        "A": (
            (-7.398197348169988e-05, 2.4752443151606797e-05, 9.941003073140479e-05),
            (-1.3465949717504625e-05, -0.00017599619778790163, 0.00015826442526726796),
            (3.880885112009536e-05, 0.00018968001209236952, 0.00012620150548026316),
        ),
        "time_offset": 0.00125,
        "rostopic": "/imu_chatter_B4",
    },
    "imu5": {
        "C_i_b": (
            (0.9999819641258099, 0.003959855396342512, -0.004515635982549041),
            (0.004246336215597933, 0.06556296619359236, 0.9978393989478676),
            (0.0042473582178733146, -0.9978405769506156, 0.06554496883080463),
        ),
        "t": (-0.01422771824736651, 0.021045796867073988, 0.15991855677564024),
        "accel_M": (
            (1.00071453313461, 0.0, 0.0),
            (-0.00010057338646622271, 0.9922191272341674, 0.0),
            (0.004892980738911679, -0.0009461030268675793, 1.0012410017324331),
        ),
        "gyro_M": (
            (0.8664031579862193, 0.0, 0.0),
            (-0.016621047932816088, 0.8738155547534068, 0.0),
            (-0.0024691653745158655, -0.00022467756364744632, 0.8682782180670173),
        ),
        "C_gyro_i": (
            (0.9999429284152248, -0.008959760420561269, 0.005819158495091355),
            (0.00897133554175727, 0.9999578239211953, -0.0019660919066398336),
            (-0.0058012973533557895, 0.0020181853220890395, 0.9999811357605822),
        ),
        "A": (
            (9.637951557128515e-05, 0.00010164195315212747, -0.000521259254235437),
            (0.00030065584562102116, -2.6835166065433133e-05, -0.00034303185157160304),
            (0.00011806441172869374, 0.0002497846186384214, -7.471334700041985e-05),
        ),
        "time_offset": 0.0,
        "rostopic": "/imu_chatter_B5",
    },
}


def magpie_calibrations(n: int = 5, *, intrinsics: bool = True) -> list[ImuCalibration]:
    """The first ``n`` (1..5) of the MagPIE rig's IMUs as Kalibr calibrated them.

    intrinsics: keep Kalibr's accel/gyro scale-misalignment, C_gyro and g-sensitivity and the
    time offsets (True), or only the geometry with ideal intrinsics (False).
    """
    if not 1 <= n <= len(MAGPIE_KALIBR):
        raise VimuError(
            f"the MagPIE rig has 1..{len(MAGPIE_KALIBR)} IMUs, asked for {n}", source="layout", field="n"
        )
    out = []
    for name, e in list(MAGPIE_KALIBR.items())[:n]:
        R = np.array(e["C_i_b"])
        extra = {}
        if intrinsics:
            extra = dict(
                accel_M=np.array(e["accel_M"]),
                gyro_M=np.array(e["gyro_M"]),
                C_gyro_imu=np.array(e["C_gyro_i"]),
                gyro_A=np.array(e["A"]),
                time_offset_s=e["time_offset"],
            )
        out.append(
            ImuCalibration(
                name=name,
                R_imu_body=R,
                p_body_imu=-R.T @ np.array(e["t"]),
                rate_hz=105.0,
                topic=e["rostopic"],
                **extra,
            )
        )
    return out


def magpie_allan_presets() -> dict[str, ImuPreset]:
    """Per-IMU presets ``imu1``..``imu5`` with each LSM6DSOX's own per-axis Allan fit.

    From :data:`MAGPIE_ALLAN` (the authors' table): white, walk and bias instability per axis as
    fitted, 0 where their fit found no such term (a 1-hour log shows no walk there). LSB,
    turn-on bias and tolerances as in ``mems``. Pair with :func:`magpie_calibrations`.
    """
    base = PRESETS["mems"]
    out = {}
    for k, (imu, fit) in enumerate(MAGPIE_ALLAN.items(), start=1):

        def triad(noise: SensorNoise, sensor: slice, fit=fit) -> SensorNoise:
            return replace(
                noise, white=fit["WN"][sensor], walk=fit["RW"][sensor], bias_instability=fit["BI"][sensor]
            )

        out[f"imu{k}"] = replace(
            base,
            name=f"mems-{imu}",
            description=f"LSM6DSOX {imu} of the MagPIE rig, the authors' per-axis Allan fit",
            gyro=triad(base.gyro, _GYRO),
            accel=triad(base.accel, _ACCEL),
            sources=(f"magpie/allan_parameters_authors.csv, {imu} (per axis)", *base.sources[1:]),
        )
    return out
