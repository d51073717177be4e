"""Time alignment of asynchronous IMU streams: clean stamps, shift clocks, resample onto one clock.

Policy (documented in README "Timestamps"):

- Exact repeated stamps: the first sample is kept, the others dropped and counted.
- Small backwards steps (a sample stamped earlier than one before it, by at most
  ``max_backstep_periods`` nominal periods): sorted back into place and counted.
- A larger backwards jump means the file is not one stream in time order: that is an error.
- Resampling interpolates linearly and never bridges a gap between two samples longer than
  ``max_gap_ns``; epochs there are marked invalid for that IMU, never filled in.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from vimu.core.errors import VimuError
from vimu.core.types import ImuSamples, StampCleaning

DEFAULT_MAX_BACKSTEP_PERIODS = 5.0


def nominal_period_ns(t_ns: np.ndarray) -> int:
    """Median positive stamp step, ns: robust to jitter, gaps and repeats."""
    steps = np.diff(np.asarray(t_ns, dtype=np.int64))
    steps = steps[steps > 0]
    if steps.size == 0:
        raise VimuError("fewer than two distinct stamps; cannot tell the sample rate", field="t")
    return int(np.median(steps))


def clean_stamps(
    t_ns: np.ndarray,
    *,
    source: str | None = None,
    max_backstep_periods: float = DEFAULT_MAX_BACKSTEP_PERIODS,
) -> StampCleaning:
    """Decide the order in which raw samples are used.

    t_ns: (n,) int64 raw stamps as recorded. Returns the indices that put them in strictly
    increasing order with duplicates removed, and what was repaired. Raises ``VimuError``
    (naming ``source`` and field ``t``) for an empty stream or a backwards jump of more than
    ``max_backstep_periods`` nominal periods.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    n = int(t.shape[0])
    if n == 0:
        raise VimuError("no samples", source=source, field="t")
    if n == 1:
        return StampCleaning(np.zeros(1, dtype=np.int64), 1, 0, 0, 0)
    running_max = np.maximum.accumulate(t)
    backstep = np.zeros(n, dtype=np.int64)
    backstep[1:] = np.maximum(running_max[:-1] - t[1:], 0)
    max_back = int(backstep.max())
    if max_back > 0:
        period = nominal_period_ns(t)
        if max_back > max_backstep_periods * period:
            row = int(np.argmax(backstep))
            raise VimuError(
                f"stamps go backwards by {max_back / 1e9:.6f} s at data row {row + 1} "
                f"(more than {max_backstep_periods:g} sample periods of {period / 1e6:.3f} ms): "
                "not one stream in time order",
                source=source,
                field="t",
            )
    order = np.argsort(t, kind="stable")
    sorted_t = t[order]
    keep = np.ones(n, dtype=bool)
    keep[1:] = sorted_t[1:] != sorted_t[:-1]
    return StampCleaning(
        index=order[keep],
        n_raw=n,
        n_duplicates=int(n - keep.sum()),
        n_reordered=int(np.count_nonzero(backstep > 0)),
        max_backstep_ns=max_back,
    )


def cleaned(samples: ImuSamples, *, source: str | None = None, **kwargs) -> ImuSamples:
    """``samples`` in strictly increasing stamp order, with the repair recorded in ``cleaning``."""
    report = clean_stamps(samples.t_ns, source=source or samples.name, **kwargs)
    in_order = report.index.size == len(samples) and bool(np.all(report.index == np.arange(len(samples))))
    return replace(samples if in_order else samples.slice(report.index), cleaning=report)


def shift_clock(samples: ImuSamples, offset_s: float) -> ImuSamples:
    """Stamps moved by ``offset_s`` (``t_new = t + offset``), rounded to whole ns."""
    if offset_s == 0.0:
        return samples
    return replace(samples, t_ns=samples.t_ns + np.int64(round(offset_s * 1e9)))


@dataclass(frozen=True)
class Resampled:
    """One IMU on a common clock.

    gyro, accel: (m, 3) in the IMU's frame, NaN where ``valid`` is False.
    valid: (m,) epochs inside the stream and not inside a gap longer than the limit.
    weight_var: (m,) the variance factor (1−u)² + u² that linear interpolation at fraction u
        applies to white noise (1 at a sample, 0.5 halfway), for noise estimation.
    """

    gyro: np.ndarray
    accel: np.ndarray
    valid: np.ndarray
    weight_var: np.ndarray


def resample(
    samples: ImuSamples,
    t_out_ns: np.ndarray,
    max_gap_ns: int,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> Resampled:
    """Linear interpolation of a cleaned stream at ``t_out_ns`` ((m,) int64, increasing).

    An epoch is valid when it lies within the stream's span and the two samples around it are
    at most ``max_gap_ns`` apart (an epoch exactly on a sample is always valid). ``out``:
    optional (m, 3) arrays (views allowed) to write gyro and accel into, saving a copy.
    """
    t = samples.t_ns
    t_out = np.asarray(t_out_ns, dtype=np.int64)
    right = np.searchsorted(t, t_out, side="left")  # first sample at or after the epoch
    inside = (right < t.shape[0]) & (t_out >= t[0])
    right_c = np.clip(right, 0, t.shape[0] - 1)
    exact = inside & (t[right_c] == t_out)
    left = np.clip(right_c - 1, 0, None)
    span = t[right_c] - t[left]  # int64 ns, exact
    valid = exact | (inside & (span <= max_gap_ns) & (right_c > 0))
    left = np.where(exact, right_c, left)
    u = np.where(exact, 0.0, (t_out - t[left]) / np.maximum(np.where(exact, 1, span), 1))
    gyro, accel = out if out is not None else (np.empty((t_out.shape[0], 3)), np.empty((t_out.shape[0], 3)))
    for src, dst in ((samples.gyro, gyro), (samples.accel, accel)):
        before = src.take(left, axis=0)
        np.subtract(src.take(right_c, axis=0), before, out=dst)
        dst *= u[:, None]
        dst += before
        dst[~valid] = np.nan
    weight_var = np.where(valid, (1.0 - u) ** 2 + u**2, np.nan)
    return Resampled(gyro, accel, valid, weight_var)


def uniform_clock(streams: list[ImuSamples], rate_hz: float) -> np.ndarray:
    """(m,) int64 ns epochs at ``rate_hz`` over the span all streams cover."""
    if not rate_hz > 0:
        raise VimuError(f"rate must be positive, got {rate_hz}", field="rate")
    start = max(int(s.t_ns[0]) for s in streams)
    stop = min(int(s.t_ns[-1]) for s in streams)
    if stop <= start:
        raise VimuError("the IMU streams do not overlap in time", field="t")
    period = 1e9 / rate_hz
    count = int(np.floor((stop - start) / period)) + 1
    return start + np.round(np.arange(count) * period).astype(np.int64)
