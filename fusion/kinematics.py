"""Angular velocity from stamped orientations, and the resampling and low-pass functions that go with it.

Used to compare a gyro against ground-truth poses (clock offset, device→IMU rotation, gyro
scale). Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError


def angular_velocity_body(t_ns: np.ndarray, quat_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame angular velocity between consecutive orientations.

    t_ns: (n,) int64 ns, strictly increasing. quat_xyzw: (n, 4) ``R_world_body`` as (x, y, z, w).
    Returns ``t_mid_ns`` (n-1,) int64 ns, the midpoints of the intervals, and ``omega_body``
    (n-1, 3) rad/s in the body frame: ``ω = log(R_iᵀ R_{i+1}) / Δt``, exact for a constant twist
    over each interval (and the gyro's reading for a noise-free gyro in ``body``).
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    q = np.asarray(quat_xyzw, dtype=float)
    if t_ns.ndim != 1 or q.shape != (t_ns.shape[0], 4):
        raise VimuError(
            f"expected t (n,) and quaternions (n, 4), got {t_ns.shape} and {q.shape}", source="poses"
        )
    if t_ns.shape[0] < 2:
        raise VimuError("need at least two poses for an angular velocity", source="poses")
    dt_ns = np.diff(t_ns)
    if np.any(dt_ns <= 0):
        i = int(np.flatnonzero(dt_ns <= 0)[0])
        raise VimuError(f"stamps not strictly increasing at pose {i + 1}", source="poses", field="t")
    R = Rotation.from_quat(q)
    delta = R[:-1].inv() * R[1:]
    omega = delta.as_rotvec() / (dt_ns * 1e-9)[:, None]
    return t_ns[:-1] + dt_ns // 2, omega


def uniform_grid(t_start_ns: int, t_end_ns: int, rate_hz: float) -> np.ndarray:
    """(m,) int64 ns stamps from ``t_start_ns`` at ``rate_hz`` up to and including ``t_end_ns`` if on grid."""
    if rate_hz <= 0 or t_end_ns < t_start_ns:
        raise VimuError(f"invalid grid: rate {rate_hz} Hz over [{t_start_ns}, {t_end_ns}] ns", source="grid")
    period = 1e9 / rate_hz
    m = int(np.floor((t_end_ns - t_start_ns) / period)) + 1
    return t_start_ns + np.round(np.arange(m) * period).astype(np.int64)


def resample_linear(
    t_ns: np.ndarray, values: np.ndarray, t_out_ns: np.ndarray, *, max_gap_ns: int | None = None
) -> np.ndarray:
    """Linear interpolation of ``values`` (n, k) at ``t_out_ns`` (m,); NaN outside the span and
    inside gaps longer than ``max_gap_ns`` (so no one mistakes a bridged gap for data).

    Stamps are taken relative to ``t_ns[0]`` before going to float, keeping ns precision.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    t_out_ns = np.asarray(t_out_ns, dtype=np.int64)
    values = np.asarray(values, dtype=float)
    squeeze = values.ndim == 1
    values = values[:, None] if squeeze else values
    if values.shape[0] != t_ns.shape[0] or t_ns.shape[0] < 2:
        raise VimuError(
            f"need matching (n,) stamps and (n, k) values, n >= 2; got {t_ns.shape}", source="resample"
        )
    x = (t_ns - t_ns[0]).astype(float)
    xq = (t_out_ns - t_ns[0]).astype(float)
    out = np.stack([np.interp(xq, x, values[:, k]) for k in range(values.shape[1])], axis=1)
    outside = (t_out_ns < t_ns[0]) | (t_out_ns > t_ns[-1])
    if max_gap_ns is not None:
        right = np.clip(np.searchsorted(t_ns, t_out_ns, side="left"), 1, t_ns.shape[0] - 1)
        on_sample = (t_ns[right] == t_out_ns) | (t_ns[right - 1] == t_out_ns)
        outside |= ((t_ns[right] - t_ns[right - 1]) > max_gap_ns) & ~on_sample
    out[outside] = np.nan
    return out[:, 0] if squeeze else out


def lowpass(values: np.ndarray, rate_hz: float, cutoff_hz: float, *, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 of uniformly sampled ``values`` (n, ...).

    Zero phase matters: a causal filter would delay the signal and bias any clock offset
    estimated from it. NaN runs are not allowed (fill or split first).
    """
    values = np.asarray(values, dtype=float)
    if not 0 < cutoff_hz < rate_hz / 2:
        raise VimuError(f"cutoff {cutoff_hz} Hz must lie in (0, {rate_hz / 2}) Hz", source="lowpass")
    if not np.all(np.isfinite(values)):
        raise VimuError("values contain NaN; fill gaps before filtering", source="lowpass")
    from scipy.signal import butter, sosfiltfilt  # here: scipy.signal takes ~0.6 s to load

    sos = butter(order, cutoff_hz, fs=rate_hz, output="sos")
    padlen = min(3 * (2 * len(sos) + 1), values.shape[0] - 1)
    return sosfiltfilt(sos, values, axis=0, padlen=padlen)
