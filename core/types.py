"""Data that crosses module borders: calibrations and IMU sample streams.

Frames and names follow CONVENTIONS.md: ``R_a_b`` rotates vectors from b into a,
``p_a_b`` is the origin of b expressed in a.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from vimu.core.errors import VimuError


@dataclass(frozen=True)
class NoiseDensities:
    """Continuous-time IMU noise (CONVENTIONS: noise). GTSAM/Kalibr take these squared.

    gyro_white: rad/s/√Hz (= rad/√s); gyro_walk: rad/s²/√Hz (= rad/s/√s);
    accel_white: m/s²/√Hz (= m/s/√s); accel_walk: m/s³/√Hz (= m/s²/√s).
    """

    gyro_white: float
    gyro_walk: float
    accel_white: float
    accel_walk: float

    def per_sample(self, rate_hz: float) -> dict[str, float]:
        """Discrete sigmas at ``rate_hz``: white σ_d = N·√f, bias step σ_bd = K/√f."""
        root = float(np.sqrt(rate_hz))
        return {
            "gyro_white": self.gyro_white * root,
            "gyro_walk": self.gyro_walk / root,
            "accel_white": self.accel_white * root,
            "accel_walk": self.accel_walk / root,
        }


@dataclass(frozen=True)
class ImuCalibration:
    """One IMU of a rigid array, as Kalibr's IMU-chain model describes it.

    Kalibr's measurement model, with ``a_b``/``ω_b`` the body's specific force and rate
    at the body origin and ``r = p_body_imu``::

        a_m = M_a R_imu_body (a_b + α×r + ω×(ω×r)) + b_a
        ω_m = M_g C_gyro_imu R_imu_body ω_b + A C_gyro_imu R_imu_body (a_b + α×r + ω×(ω×r)) + b_g

    (the g-sensitivity acts on the specific force at the IMU, which is what it senses).

    Attributes
    ----------
    name: the IMU's name (Kalibr key, e.g. ``"imu3"``).
    R_imu_body: (3, 3) rotation body → IMU (Kalibr's ``C_i_b``).
    p_body_imu: (3,) m, the IMU's position in the body frame (``−C_i_bᵀ t``).
    accel_M: (3, 3) accelerometer scale-misalignment (lower-triangular), unitless.
    gyro_M: (3, 3) gyroscope scale-misalignment (lower-triangular), unitless.
    C_gyro_imu: (3, 3) rotation IMU (accelerometer) frame → gyro frame.
    gyro_A: (3, 3) g-sensitivity, rad/s per m/s².
    time_offset_s: s, added to this IMU's stamps to put them on the body clock
        (``t_body = t_imu + time_offset_s``).
    noise: continuous-time densities from the calibration file (may be ``None``).
    rate_hz: nominal sample rate, Hz.
    topic: ROS topic the IMU was recorded on, if known.
    """

    name: str
    R_imu_body: np.ndarray
    p_body_imu: np.ndarray
    accel_M: np.ndarray = field(default_factory=lambda: np.eye(3))
    gyro_M: np.ndarray = field(default_factory=lambda: np.eye(3))
    C_gyro_imu: np.ndarray = field(default_factory=lambda: np.eye(3))
    gyro_A: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    time_offset_s: float = 0.0
    noise: NoiseDensities | None = None
    rate_hz: float | None = None
    topic: str | None = None

    def __post_init__(self) -> None:
        for name, shape in (
            ("R_imu_body", (3, 3)),
            ("p_body_imu", (3,)),
            ("accel_M", (3, 3)),
            ("gyro_M", (3, 3)),
            ("C_gyro_imu", (3, 3)),
            ("gyro_A", (3, 3)),
        ):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise VimuError(f"expected shape {shape}, got {value.shape}", source=self.name, field=name)
            if not np.all(np.isfinite(value)):
                raise VimuError("contains NaN or inf", source=self.name, field=name)
            object.__setattr__(self, name, value)
        for name in ("R_imu_body", "C_gyro_imu"):
            R = getattr(self, name)
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                raise VimuError("is not a proper rotation matrix", source=self.name, field=name)
        for name in ("accel_M", "gyro_M"):
            if abs(np.linalg.det(getattr(self, name))) < 1e-6:
                raise VimuError("is singular; cannot invert the sensor model", source=self.name, field=name)

    @property
    def R_body_imu(self) -> np.ndarray:
        """(3, 3) rotation IMU → body."""
        return self.R_imu_body.T


@dataclass(frozen=True)
class StampCleaning:
    """What cleaning a raw stamp vector did (see ``vimu.fusion.timealign.clean_stamps``).

    index: (m,) int64 indices into the raw samples, in the cleaned (strictly increasing) order.
    n_raw: samples read; n_duplicates: exact repeated stamps dropped (first kept);
    n_reordered: samples that arrived after a later stamp (backwards steps) and were sorted in;
    max_backstep_ns: the largest backwards step seen.
    """

    index: np.ndarray
    n_raw: int
    n_duplicates: int
    n_reordered: int
    max_backstep_ns: int

    def describe(self) -> str:
        return (
            f"{self.n_raw} samples read, {self.n_duplicates} duplicate stamps dropped, "
            f"{self.n_reordered} out-of-order samples sorted in (largest backwards step "
            f"{self.max_backstep_ns / 1e6:.3f} ms)"
        )


@dataclass
class ImuSamples:
    """One IMU's stream.

    t_ns: (n,) int64 ns on the recording clock, strictly increasing once cleaned.
    gyro: (n, 3) rad/s; accel: (n, 3) m/s² specific force (gravity kept), both in ``frame``.
    cleaning: what the reader repaired in the raw stamps, if anything was checked.
    """

    t_ns: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    frame: str = "imu"
    name: str = "imu"
    cleaning: StampCleaning | None = None

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64)
        self.gyro = np.asarray(self.gyro, dtype=float)
        self.accel = np.asarray(self.accel, dtype=float)
        n = self.t_ns.shape[0]
        if self.t_ns.ndim != 1 or self.gyro.shape != (n, 3) or self.accel.shape != (n, 3):
            raise VimuError(
                f"inconsistent shapes t{self.t_ns.shape} gyro{self.gyro.shape} accel{self.accel.shape}",
                source=self.name,
            )

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t_ns[-1] - self.t_ns[0]) * 1e-9 if len(self) else 0.0

    def slice(self, mask_or_index) -> ImuSamples:
        """The samples selected by a boolean mask, index array or slice (cleaning report kept)."""
        return replace(
            self,
            t_ns=self.t_ns[mask_or_index],
            gyro=self.gyro[mask_or_index],
            accel=self.accel[mask_or_index],
        )
