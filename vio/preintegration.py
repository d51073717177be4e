"""GTSAM IMU preintegration in one place: the parameters and the integration loop.

The back end (``CombinedImuFactor`` between keyframes), the visual–inertial alignment
(``ImuFactor`` between its frames) and dead reckoning (one preintegration from the start) all
build their parameters and integrate here, so the densities, the gravity convention
(``MakeSharedU``: world Z up) and the midpoint hold of the samples are the same for all.

Densities are continuous-time (CONVENTIONS: noise); GTSAM takes their squares as
covariances. ``noise_used`` is what the factors integrate with: an explicit inflation times
the source's densities, bias walks floored.
"""

from __future__ import annotations

import gtsam
import numpy as np

from vimu.core.constants import GRAVITY
from vimu.core.types import ImuSamples, NoiseDensities

# Bias random walks below these are floored: with a walk as small as a good MEMS part's
# (1e-6 rad/s²/√Hz) iSAM2's Cholesky reports the window indeterminate, and an Allan fit often
# reports 0 for a walk hidden under bias instability. Reported as the back end's ``noise_used``.
MIN_GYRO_WALK = 1e-5  # rad/s²/√Hz
MIN_ACCEL_WALK = 1e-4  # m/s³/√Hz


def noise_used(noise: NoiseDensities, inflation: float = 1.0) -> NoiseDensities:
    """The densities the factors use: ``inflation`` × source densities, walks floored."""
    k = inflation
    return NoiseDensities(
        k * noise.gyro_white,
        max(k * noise.gyro_walk, MIN_GYRO_WALK),
        k * noise.accel_white,
        max(k * noise.accel_walk, MIN_ACCEL_WALK),
    )


def combined_params(
    noise: NoiseDensities, inflation: float = 1.0, integration_sigma: float = 1e-4, gravity: float = GRAVITY
) -> gtsam.PreintegrationCombinedParams:
    """Parameters of ``CombinedImuFactor`` (biases random-walk between keyframes)."""
    used = noise_used(noise, inflation)
    I3 = np.eye(3)
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(gravity)
    p.setGyroscopeCovariance(used.gyro_white**2 * I3)
    p.setAccelerometerCovariance(used.accel_white**2 * I3)
    p.setBiasOmegaCovariance(used.gyro_walk**2 * I3)
    p.setBiasAccCovariance(used.accel_walk**2 * I3)
    p.setIntegrationCovariance(integration_sigma**2 * I3)
    return p


def imu_params(
    noise: NoiseDensities | None = None, integration_sigma: float = 1e-4, gravity: float = GRAVITY
) -> gtsam.PreintegrationParams:
    """Parameters of ``ImuFactor`` (constant bias). Without ``noise`` (dead reckoning, where
    the covariances do not change the mean) nominal MEMS densities are set: GTSAM needs some."""
    gyro, accel = (1e-3, 1e-2) if noise is None else (noise.gyro_white, noise.accel_white)
    p = gtsam.PreintegrationParams.MakeSharedU(gravity)
    p.setGyroscopeCovariance(gyro**2 * np.eye(3))
    p.setAccelerometerCovariance(accel**2 * np.eye(3))
    p.setIntegrationCovariance(integration_sigma**2 * np.eye(3))
    return p


def imu_intervals(samples: ImuSamples, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """gyro (m, 3) rad/s, accel (m, 3) m/s², dt (m,) s of :func:`imu_pieces`."""
    return imu_pieces(samples, t0_ns, t1_ns)[1:]


def imu_pieces(
    samples: ImuSamples, t0_ns: int, t1_ns: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pieces of the IMU signal covering exactly ``[t0_ns, t1_ns]``, one per sample interval.

    Returns start stamps (m,) int64 ns, gyro (m, 3) rad/s, accel (m, 3) m/s² and dt (m,) s,
    each piece lasting dt from its start. Each piece holds the signal
    interpolated linearly between the samples around it, at the piece's midpoint: for a whole
    interval the mean of its two samples (the midpoint rule, as VINS-Mono integrates). Holding
    the latest sample instead (zero-order hold) integrates the signal half a sample period late,
    4.8 ms at 105 Hz, which in a hand-held turn is a rotation error a camera sees. The first piece
    starts from the sample before ``t0_ns`` if any; after the last sample the signal is held.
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
    idx, starts, ends, dt = idx[keep], starts[keep], ends[keep], dt[keep]
    nxt = np.minimum(idx + 1, len(t) - 1)
    span = (t[nxt] - t[idx]).astype(float)
    # Fraction of the way from sample idx to the next at the piece's midpoint (0 past the end).
    # In float64 the ns stamps keep 256 ns steps: 3e-5 of a 105 Hz period, far below any noise.
    frac = np.divide(0.5 * (starts + ends) - t[idx], span, out=np.zeros(len(idx)), where=span > 0)
    frac = np.clip(frac, 0.0, 1.0)[:, None]

    def at_midpoints(x: np.ndarray) -> np.ndarray:
        return x[idx] + frac * (x[nxt] - x[idx])

    return starts, at_midpoints(samples.gyro), at_midpoints(samples.accel), dt


def integrate(pim, gyro: np.ndarray, accel: np.ndarray, dt: np.ndarray):
    """Feed (m, 3) rad/s, (m, 3) m/s², (m,) s into a GTSAM preintegration; returns it.
    GTSAM integrates one sample per call: this loop is the integrator itself."""
    for w, a, d in zip(gyro, accel, dt, strict=True):
        pim.integrateMeasurement(a, w, d)
    return pim


def preintegrate(params, samples: ImuSamples, t0_ns: int, t1_ns: int, bias: gtsam.imuBias.ConstantBias):
    """The preintegrated measurement of ``samples`` over ``[t0_ns, t1_ns]`` with ``bias``:
    ``PreintegratedCombinedMeasurements`` for combined parameters, else
    ``PreintegratedImuMeasurements``. Empty (``deltaTij() == 0``) when no sample covers it."""
    if isinstance(params, gtsam.PreintegrationCombinedParams):
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
    else:
        pim = gtsam.PreintegratedImuMeasurements(params, bias)
    return integrate(pim, *imu_intervals(samples, t0_ns, t1_ns))
