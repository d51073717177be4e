"""Overlapping Allan deviation of uniformly sampled IMU records, with confidence intervals.

The estimator is the fully overlapping Allan variance (IEEE Std 952, NIST SP 1065 eq. 11) of
rate-type data ``y`` (gyro rad/s, accel m/s²) sampled at ``f = 1/τ0``::

    σ²(mτ0) = 1 / (2 m² (N − 2m)) · Σ_{i=0}^{N−2m−1} (X[i+2m] − 2 X[i+m] + X[i])²,

with ``X = [0, cumsum(y − ȳ)]`` (``N = n + 1`` points) in units of ``y`` · samples, so no
``dt`` enters the sums: τ = m/f in seconds is the only time quantity. Subtracting the mean
first keeps the cumulative sum small (gravity on an accelerometer would otherwise cost
digits); the Allan variance is invariant to a constant offset. All τ come from one sweep over
each channel in cache-sized blocks (see :func:`overlapping_allan_variance`).

Confidence intervals use the equivalent degrees of freedom (EDF) of the overlapping Allan
variance by Greenhall & Riley's algorithm (``vimu.fusion.edf``; phase as point samples of the
integrated rate), chosen per τ for the dominant power-law noise type ``α`` (frequency PSD ∝ f^α:
+2 white PM / quantization, 0 white FM / angle-or-velocity random walk, −1 flicker FM /
bias instability, −2 random-walk FM / rate random walk). The interval is the chi-square
one, ``[σ²·edf/χ²_{1−p/2}(edf), σ²·edf/χ²_{p/2}(edf)]`` (SP 1065 eq. 45). Here the noise
type comes from the local log–log slope of the ADEV itself; ``vimu.fusion.noise_fit``
recomputes it from the fitted model.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from vimu.core.errors import VimuError
from vimu.fusion.edf import chi2_ppf, edf_greenhall

ONE_SIGMA = 0.6826894921370859  # erf(1/√2): the default ±1σ confidence level
DEFAULT_JITTER_TOLERANCE = 0.05  # max |Δt − τ0| / τ0 before a record counts as non-uniform
DEFAULT_MAX_GAPS = 20  # gaps a record may have and still be analysed segment by segment
GAP_PERIODS = 1.5  # an interval longer than this many periods is a gap, not jitter
_BLOCK = 8192  # phase path: samples per block; the three windows of X and the buffer stay in L2
_DOT = 8192  # longest BLAS dot: OpenBLAS spreads longer ones over threads, up to 100× slower under load
_CHUNK = 65536  # octave path, long lags: samples per octave per step; a, b and the scratch fit in L2
_LOCAL_OCTAVES = 12  # octave path: lags below 2^12 go chunk by chunk through scratch, with that halo
_LOCAL_CHUNK = 4 * _DOT  # samples a chunk there: the three scratch buffers fit in L2
_ALIGN = 8  # float64s per 64-byte cache line: stores that straddle lines cost about double
_GROUP = 3  # channels copied out of an (n, k) record per pass: one column alone costs a whole pass
_GATHER_BLOCK = 4096  # record rows transposed per step
_MAX_CONDITION = 1e5  # octave sums: above it, recomputed from the phase


@dataclass(frozen=True)
class SamplingReport:
    """How uniform a record's time stamps are, and what was done about it.

    All intervals in seconds. An interval longer than ``GAP_PERIODS`` nominal periods is a
    *gap* (samples missing); every other interval counts for the *jitter*: ``jitter_*`` are
    |Δt − period| / period over those intervals only, so one missing stretch does not read as
    jitter. ``gaps`` lists each gap as (start s after the first sample, length s); ``n_missing``
    counts the samples the gaps imply.

    A record is analysed as it is when its jitter is within ``tolerance``; with gaps too, it is
    analysed segment by segment (``segmented``; ``segment_starts`` are the sample indices that
    start a new gap-free segment). When ``resampled`` is true the record was linearly
    interpolated onto a uniform grid instead: ``n_interpolated_in_gaps`` grid points fall inside
    gaps (pure interpolation, no measurement within 1.5 periods), which biases the short-τ ADEV
    low in proportion to the fraction ``interpolated_fraction``.
    """

    n_samples: int
    rate_hz: float
    period_s: float
    dt_median_s: float
    dt_min_s: float
    dt_max_s: float
    jitter_rms: float
    jitter_max: float
    n_gaps: int
    n_missing: int
    max_gap_s: float
    tolerance: float
    uniform: bool
    gaps: tuple[tuple[float, float], ...] = ()
    segment_starts: tuple[int, ...] = ()
    segmented: bool = False
    resampled: bool = False
    n_output: int | None = None
    n_interpolated_in_gaps: int = 0

    @property
    def jitter_ok(self) -> bool:
        """The intervals that are not gaps are all within the tolerance."""
        return self.jitter_max <= self.tolerance

    @property
    def interpolated_fraction(self) -> float:
        return self.n_interpolated_in_gaps / self.n_output if self.n_output else 0.0

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["gaps"] = [{"start_s": t, "length_s": d} for t, d in self.gaps]
        out["segment_starts"] = list(self.segment_starts)
        out["interpolated_fraction"] = self.interpolated_fraction
        return out

    def gap_list(self, limit: int = 3) -> str:
        """The first ``limit`` gaps as text: 'at 35.21 s for 100 ms, ...'."""
        shown = ", ".join(f"at {t:.2f} s for {1e3 * d:.0f} ms" for t, d in self.gaps[:limit])
        more = len(self.gaps) - limit
        return shown + (f" and {more} more" if more > 0 else "")

    def summary(self) -> str:
        text = (
            f"{self.n_samples} samples at {self.rate_hz:.4g} Hz: jitter rms {100 * self.jitter_rms:.2f}% "
            f"max {100 * self.jitter_max:.1f}% of the period (gaps excluded); "
        )
        if self.n_gaps:
            text += (
                f"{self.n_gaps} gap{'s' if self.n_gaps > 1 else ''} "
                f"({self.gap_list()}; ~{self.n_missing} samples missing)"
            )
        else:
            text += "no gaps"
        if self.segmented:
            text += f"; analysed as {len(self.segment_starts) + 1} gap-free segments"
        if self.resampled:
            text += (
                f"; resampled onto {self.n_output} uniform samples, {self.n_interpolated_in_gaps} "
                f"({100 * self.interpolated_fraction:.2f}%) interpolated across gaps"
            )
        return text


@dataclass(frozen=True)
class AllanResult:
    """Overlapping Allan deviation of ``k`` channels on a common τ grid.

    taus: (m,) s. m: (m,) int averaging factors (τ = m/rate). adev: (m, k) in the channels'
    units (rad/s, m/s²). n_terms: (m,) number of overlapping second differences, N − 2m.
    alpha: (m, k) int noise exponent used for the EDF; edf: (m, k); ci_low, ci_high: (m, k)
    ADEV bounds at ``confidence``. ``duration_s`` = n/rate. ``source`` names the record in errors.
    segment_lengths: samples in each gap-free segment of a record analysed segment by segment
    (one entry, n, otherwise); the sums and degrees of freedom pool the segments.
    """

    taus: np.ndarray
    m: np.ndarray
    adev: np.ndarray
    n_terms: np.ndarray
    alpha: np.ndarray
    edf: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    rate_hz: float
    n_samples: int
    channels: tuple[str, ...]
    confidence: float = ONE_SIGMA
    sampling: SamplingReport | None = field(default=None, compare=False)
    source: str | None = None
    segment_lengths: tuple[int, ...] = ()

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.rate_hz

    def edf_at(self, alpha: np.ndarray, m: np.ndarray) -> np.ndarray:
        """EDF of the estimate at averaging factors ``m`` for noise types ``alpha`` (broadcast):
        independent segments add their degrees of freedom."""
        return pooled_edf(alpha, m, self.segment_lengths or (self.n_samples,))

    def channel(self, name: str) -> int:
        try:
            return self.channels.index(name)
        except ValueError:
            raise VimuError(
                f"unknown channel, have {list(self.channels)}", source=self.source, field=name
            ) from None


# --------------------------------------------------------------------------------------------
# Time stamps


def check_sampling(
    t_ns: np.ndarray,
    *,
    rate_hz: float | None = None,
    tolerance: float = DEFAULT_JITTER_TOLERANCE,
    source: str | None = None,
) -> SamplingReport:
    """Measure how uniform int64-ns stamps ``t_ns`` (n,) are; refuse unsorted or repeated ones.

    The nominal period is ``1/rate_hz`` if given, else the median interval. ``uniform`` is
    true when every interval is within ``tolerance`` (a fraction of the period) of it.
    """
    t = np.asarray(t_ns)
    if t.ndim != 1 or t.shape[0] < 3:
        raise VimuError(f"need at least 3 time stamps, got {t.shape}", source=source, field="t")
    if not np.issubdtype(t.dtype, np.integer):
        raise VimuError("time stamps must be integer nanoseconds", source=source, field="t")
    dt_ns = np.diff(t.astype(np.int64))
    bad = np.flatnonzero(dt_ns <= 0)
    if bad.size:
        raise VimuError(
            f"{bad.size} time stamps are repeated or go backwards (first at row {bad[0] + 1}); "
            "clean the stamps (sort, drop duplicates) before the Allan analysis",
            source=source,
            field="t",
        )
    if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
        raise VimuError(f"rate must be a positive number of Hz, got {rate_hz}", source=source, field="rate")
    dt = dt_ns * 1e-9
    median = float(np.median(dt))
    if rate_hz:
        period = 1.0 / rate_hz
    else:
        # The median interval is noisy under jitter; the span over the sample count (gaps
        # counted in whole periods) is not.
        gap = dt > 1.5 * median
        slots = (t.size - 1) + int(np.sum(np.rint(dt[gap] / median) - 1))
        period = float(t[-1] - t[0]) * 1e-9 / slots
    gap = dt > GAP_PERIODS * period
    rel = dt[~gap] / period - 1.0 if not gap.all() else np.zeros(1)
    gap_rows = np.flatnonzero(gap)
    return SamplingReport(
        n_samples=int(t.shape[0]),
        rate_hz=1.0 / period,
        period_s=period,
        dt_median_s=median,
        dt_min_s=float(dt.min()),
        dt_max_s=float(dt.max()),
        jitter_rms=float(np.sqrt(np.mean(rel**2))),
        jitter_max=float(np.max(np.abs(rel))),
        n_gaps=int(gap.sum()),
        n_missing=int(np.sum(np.rint(dt[gap] / period) - 1)),
        max_gap_s=float(dt.max()),
        tolerance=tolerance,
        uniform=bool(np.max(np.abs(rel)) <= tolerance and not gap.any()),
        gaps=tuple((float((t[i] - t[0]) * 1e-9), float(dt[i])) for i in gap_rows),
        segment_starts=tuple(int(i) + 1 for i in gap_rows),
    )


def resample_uniform(
    t_ns: np.ndarray, data: np.ndarray, report: SamplingReport
) -> tuple[np.ndarray, np.ndarray, SamplingReport]:
    """Linearly interpolate ``data`` (n, k) at ``t_ns`` (n,) onto a grid at ``report.rate_hz``.

    Returns the grid stamps (int64 ns), the (n', k) data and the report updated with the
    repair (``resampled``, ``n_output``, ``n_interpolated_in_gaps``). Linear interpolation
    averages neighbouring samples, which lowers white noise at τ near the period; the gap
    count tells how much of the record is made up.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    period_ns = report.period_s * 1e9
    n_out = int(np.floor((t[-1] - t[0]) / period_ns + 1e-6)) + 1
    grid = t[0] + np.rint(np.arange(n_out) * period_ns).astype(np.int64)
    rel = (t - t[0]).astype(float)
    grid_rel = (grid - t[0]).astype(float)
    out = np.empty((n_out, data.shape[1]))
    for c in range(data.shape[1]):
        out[:, c] = np.interp(grid_rel, rel, data[:, c])
    # Grid points whose bracketing measurements are more than 1.5 periods apart.
    right = np.clip(np.searchsorted(rel, grid_rel, side="left"), 1, t.size - 1)
    in_gap = (rel[right] - rel[right - 1]) > GAP_PERIODS * period_ns
    fields = report.as_dict()
    fields.pop("interpolated_fraction")
    fields.update(gaps=report.gaps, segment_starts=())  # the grid has no gaps
    fields.update(resampled=True, n_output=n_out, n_interpolated_in_gaps=int(in_gap.sum()))
    return grid, out, SamplingReport(**fields)


# --------------------------------------------------------------------------------------------
# τ grid


def max_averaging_factor(n_samples: int) -> int:
    """Largest m with at least two overlapping second differences (N − 2m ≥ 2, N = n + 1)."""
    return (n_samples - 1) // 2


def tau_grid(
    n_samples: int,
    rate_hz: float,
    *,
    grid: Literal["log", "octave"] = "log",
    per_decade: int = 10,
) -> np.ndarray:
    """Averaging factors m (int64, sorted, unique) from 1 to the record's limit.

    ``"log"``: about ``per_decade`` values per decade of τ; ``"octave"``: m = 1, 2, 4, …
    """
    m_max = max_averaging_factor(n_samples)
    if m_max < 1:
        raise VimuError(f"a record of {n_samples} samples is too short for any τ (need ≥ 3)", field="n")
    if grid == "octave":
        return 2 ** np.arange(int(np.floor(np.log2(m_max))) + 1, dtype=np.int64)
    if grid != "log":
        raise VimuError(f"unknown τ grid {grid!r}; use 'log' or 'octave'", field="grid")
    if per_decade < 1:
        raise VimuError("need at least one τ per decade", field="per_decade")
    count = int(np.floor(per_decade * np.log10(m_max))) + 1
    m = np.unique(np.rint(np.logspace(0, np.log10(m_max), count)).astype(np.int64))
    return m[(m >= 1) & (m <= m_max)]


def averaging_factors(taus_s: np.ndarray, n_samples: int, rate_hz: float, source=None) -> np.ndarray:
    """Requested τ (s) → m; refuses τ below one period or beyond what the record supports."""
    taus = np.atleast_1d(np.asarray(taus_s, dtype=float))
    if not np.all(np.isfinite(taus)) or np.any(taus <= 0):
        raise VimuError("τ values must be positive seconds", source=source, field="taus")
    m = np.rint(taus * rate_hz).astype(np.int64)
    if np.any(m < 1):
        raise VimuError(
            f"τ = {taus[m < 1].min():.3g} s is shorter than one sample period ({1 / rate_hz:.3g} s)",
            source=source,
            field="taus",
        )
    m_max = max_averaging_factor(n_samples)
    if np.any(m > m_max):
        raise VimuError(
            f"τ = {taus.max():.4g} s needs a record of at least {2 * int(m.max()) + 1} samples "
            f"({(2 * int(m.max()) + 1) / rate_hz:.4g} s), have {n_samples} "
            f"({n_samples / rate_hz:.4g} s); the longest supported τ is {m_max / rate_hz:.4g} s",
            source=source,
            field="taus",
        )
    return np.unique(m)


# --------------------------------------------------------------------------------------------
# Segments


def segment_lengths(n_samples: int, starts: tuple[int, ...] | list[int]) -> tuple[int, ...]:
    """Lengths of the segments of a record of ``n_samples`` split before each index in ``starts``."""
    edges = [0, *sorted(int(i) for i in starts), n_samples]
    return tuple(b - a for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a)


def pooled_edf(alpha: np.ndarray, m: np.ndarray, lengths: tuple[int, ...]) -> np.ndarray:
    """Σ over segments of the Greenhall EDF, counting a segment only where m fits in it."""
    alpha, m = np.broadcast_arrays(np.asarray(alpha), np.asarray(m))
    total = np.zeros(alpha.shape)
    for n in lengths:
        fits = m <= max_averaging_factor(n)
        if fits.any():
            total[fits] += edf_greenhall(alpha[fits], m[fits], n + 1)
    return total


# --------------------------------------------------------------------------------------------
# Estimator


def _validate(data: np.ndarray, channels: tuple[str, ...], source) -> None:
    if not np.all(np.isfinite(data)):
        rows, cols = np.nonzero(~np.isfinite(data))
        raise VimuError(
            f"{rows.size} NaN/inf values (first at sample {rows[0]}); remove or repair them first",
            source=source,
            field=channels[cols[0]],
        )
    flat = np.flatnonzero(np.ptp(data, axis=0) == 0)
    if flat.size:
        raise VimuError(
            f"the signal is constant ({data[0, flat[0]]!r} in every sample): no noise to characterize "
            "(stuck sensor, wrong column, or a resolution coarser than the noise)",
            source=source,
            field=channels[flat[0]],
        )


def _bad_channel(col: np.ndarray, name: str, source) -> VimuError:
    bad = np.flatnonzero(~np.isfinite(col))
    if not bad.size:
        return VimuError(
            f"values too large to sum (up to {np.max(np.abs(col)):.3g}); rescale the channel",
            source=source,
            field=name,
        )
    return VimuError(
        f"{bad.size} NaN/inf values (first at sample {bad[0]}); remove or repair them first",
        source=source,
        field=name,
    )


def _constant_channel(col: np.ndarray, name: str, source) -> VimuError:
    return VimuError(
        f"the signal is constant ({col[0]!r} in every sample): no noise to characterize "
        "(stuck sensor, wrong column, or a resolution coarser than the noise)",
        source=source,
        field=name,
    )


def _sum_squares(t: np.ndarray) -> float:
    """Σ t² (t contiguous) as BLAS dots of at most ``_DOT`` samples, in one call for the full rows."""
    full = t.size - t.size % _DOT
    total = 0.0
    if full:
        rows = t[:full].reshape(-1, _DOT)
        total = float(np.vecdot(rows, rows).sum())
    if full < t.size:
        tail = t[full:]
        total += float(np.dot(tail, tail))
    return total


def _local_octaves(d: np.ndarray, b: int, full: list, head: list, tail: list) -> None:
    """Octaves ``0 .. b−1`` (lags 1 … 2^(b−1)) of the centred samples ``d`` (n,), chunk by chunk.

    Each chunk of ``_LOCAL_CHUNK`` entries, with a halo of ``2^b − 1`` samples, is copied to
    scratch and doubled octave to octave between two scratch buffers (``D_2L[i] = D_L[i] +
    D_L[i+L]``) while it is in cache; no octave writes over data another still needs, so
    nothing is copied back (an in-place sum of overlapping slices would need that). The last
    doubling writes ``D_{2^b}`` over ``d[: n + 1 − 2^b]``: the next chunk reads only samples
    after it. For each octave ``j`` it adds ``Σ D²`` over all ``n + 1 − 2^j`` entries to
    ``full[j]``, over the first ``2^j`` to ``head[j]`` and over the last ``2^j`` to ``tail[j]``.
    """
    n = d.size
    top_lag = 1 << b
    count = n + 1 - top_lag  # entries of D_{2^b}
    width = _LOCAL_CHUNK + top_lag - 1  # samples a whole chunk reads
    src_buf, *bufs = (_aligned(width) for _ in range(3))

    def chunk(lo: int) -> None:  # any chunk, with the first one's heads and the last one's tails
        hi = min(lo + _LOCAL_CHUNK, count)
        last = hi == count
        size = hi - lo + top_lag - 1
        src = src_buf[:size]
        src[:] = d[lo : lo + size]
        for j in range(b):
            lag = 1 << j
            full[j] += _sum_squares(src[: size if last else hi - lo])  # the last owns all left
            if lo == 0:
                head[j] = _sum_squares(src[:lag])
            if last:
                tail[j] = _sum_squares(src[size - lag : size])
            out = d[lo:hi] if j == b - 1 else bufs[j & 1][: size - lag]
            np.add(src[: size - lag], src[lag:size], out=out)
            src, size = out, size - lag

    # The chunks between the first and the last all have one shape: their views are made once
    # and their dots land in one array, summed at the end (per-call overhead was a third of
    # the time at this chunk size).
    starts = range(0, count, _LOCAL_CHUNK)
    middle = starts[1:-1]
    steps = []
    src, size = src_buf, width
    for j in range(b):
        lag = 1 << j
        out = bufs[j & 1][: size - lag] if j < b - 1 else None  # None: into d
        steps.append((src[:_LOCAL_CHUNK].reshape(-1, _DOT), src[: size - lag], src[lag:size], out))
        src, size = out, size - lag
    dots = np.empty((len(middle), b, _LOCAL_CHUNK // _DOT))
    chunk(0)
    for c, lo in enumerate(middle):
        src_buf[:] = d[lo : lo + width]
        for j, (rows, a, a_ahead, out) in enumerate(steps):
            np.vecdot(rows, rows, out=dots[c, j])
            np.add(a, a_ahead, out=d[lo : lo + _LOCAL_CHUNK] if out is None else out)
    if len(starts) > 1:
        chunk(starts[-1])
    for j, v in enumerate(dots.sum(axis=(0, 2))):
        full[j] += float(v)


def _swept_octaves(d: np.ndarray, n: int, b: int, top: int, full: list, head: list, tail: list) -> None:
    """Octaves ``b .. top−1`` from ``D_{2^b}`` in ``d[: n + 1 − 2^b]`` (consumed), in one sweep.

    Lags of 2^b and more reach beyond a chunk's halo, so these octaves are built in place in
    ``d``: all advance together, ``_CHUNK`` samples a step, each trailing the one below by its
    lag, so the record is swept once for all of them while it is in cache. Octave ``j`` builds
    the next one over the first ``T = n + 1 − 2^(j+1)`` entries and never writes the last
    ``2^j``, summed at the end; the top octave only supplies its ``Σ D²``. Same sums as
    :func:`_local_octaves`.
    """
    lags = [1 << j for j in range(b, top)]
    counts = [n + 1 - lag for lag in lags]  # entries of each D
    ends = counts[1:] + counts[-1:]  # entries each octave builds; the top one: all of its own
    fronts = [0] * len(lags)
    t = _aligned(_CHUNK)
    while fronts[-1] < ends[-1]:
        ready = counts[0]  # d[:ready] holds D_lag for the octave at hand
        for i, lag in enumerate(lags):
            build = i < len(lags) - 1
            lo = fronts[i]
            hi = min(ready - (lag if build else 0), lo + _CHUNK)
            if hi >= ends[i]:
                hi = ends[i]
            else:
                hi -= hi % _ALIGN  # keep chunks on cache lines: misaligned stores cost double
            if hi > lo:
                a = d[lo:hi]
                full[b + i] += _sum_squares(a)
                if lo < lag:
                    head[b + i] += _sum_squares(d[lo : min(hi, lag)])
                if build:
                    bb = d[lo + lag : hi + lag]
                    if lag < hi - lo:
                        # bb overlaps a, where numpy falls back to a slow path: add out of place
                        s = t[: hi - lo]
                        np.add(a, bb, out=s)
                        a[:] = s
                    else:
                        a += bb
                fronts[i] = hi
            ready = fronts[i]
    for i in range(len(lags) - 1):
        rest = _sum_squares(d[ends[i] : counts[i]])
        full[b + i] += rest
        tail[b + i] = rest
        if lags[i] > ends[i]:  # the head runs on into the tail
            head[b + i] += _sum_squares(d[ends[i] : lags[i]])


def _octave_sums(d: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Σ_i (X[i+2m] − 2X[i+m] + X[i])² for averaging factors ``m`` that are powers of two, and
    each sum's condition number: two (len(m),) arrays.

    ``d`` (n,) holds the centred samples, i.e. the lag-1 window sums ``D_1``, and is consumed.
    With ``D_m[i] = X[i+m] − X[i]`` (the sum of ``m`` samples, ``n + 1 − m`` of them) the second
    difference is ``D_m[i+m] − D_m[i]`` and ``D_2m[i] = D_m[i] + D_m[i+m]``, so with
    ``T = n + 1 − 2m`` differences, ``F = Σ D_m²`` over all entries and ``H``, ``E`` over the
    first and the last ``m``::

        Σ_{i<T} (D_m[i+m] − D_m[i])² = 2 (F − E) + 2 (F − H) − Σ D_2m²:

    each octave costs one dot and one addition that builds the next octave, no difference.
    Octaves up to lag ``2^(_LOCAL_OCTAVES − 1)`` go chunk by chunk through scratch
    (:func:`_local_octaves`), the longer lags in one in-place sweep (:func:`_swept_octaves`);
    one octave more than ``m`` needs supplies the last ``Σ D_2m²``. The identity cancels where
    the window sums are large against their differences (drift, motion): the condition
    number ``(2(F − E) + 2(F − H) + Σ D_2m²) / sum`` bounds the relative error at about
    ``5e-16`` times it (measured); the caller recomputes those τ exactly.
    """
    n = d.size
    top = int(m[-1]).bit_length() + 1  # octaves 1, 2, …, 2·m[-1]
    b = min(_LOCAL_OCTAVES, top - 1)
    full, head, tail = [0.0] * top, [0.0] * top, [0.0] * top
    _local_octaves(d, b, full, head, tail)
    _swept_octaves(d, n, b, top, full, head, tail)
    j = np.array([int(v).bit_length() - 1 for v in m])
    full, head, tail = np.array(full), np.array(head), np.array(tail)
    own = 2 * (full[j] - tail[j]) + 2 * (full[j] - head[j])
    doubled = full[j + 1]
    sums = own - doubled
    with np.errstate(invalid="ignore", divide="ignore"):
        condition = np.where(sums > 0, (own + doubled) / sums, np.where(own + doubled > 0, np.inf, 1.0))
    return sums, condition


def _phase_sums(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Σ_i (X[i+2m] − 2X[i+m] + X[i])² for any sorted ``m`` from the phase ``x`` (N,), (len(m),).

    One sweep over ``x`` in ``_BLOCK``-sample blocks serves every τ while the block is in cache.
    """
    terms = x.size - 2 * m
    sums = np.zeros(m.size)
    buf = _aligned(_BLOCK)
    for start in range(0, int(terms[0]), _BLOCK):
        for j in range(m.size):
            if start >= terms[j]:
                break
            mj = int(m[j])
            stop = min(start + _BLOCK, int(terms[j]))
            d = buf[: stop - start]
            np.add(x[start + 2 * mj : stop + 2 * mj], x[start:stop], out=d)
            d -= x[start + mj : stop + mj]
            d -= x[start + mj : stop + mj]
            sums[j] += np.dot(d, d)  # _BLOCK ≤ _DOT: one dot
    return sums


def _gather(samples: np.ndarray, rows: np.ndarray) -> None:
    """Fill ``rows[:, 1:]`` (g, n) with the channels ``samples`` (n, g) less an offset near
    each one's mean (σ² ignores it; small numbers keep digits), in blocks that turn the
    record's rows into channel rows while they are in cache: one pass over the record."""
    offset = np.mean(samples[:_CHUNK], axis=0)[:, None]
    n = samples.shape[0]
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/inf are reported from the sums
        for lo in range(0, n, _GATHER_BLOCK):
            hi = min(lo + _GATHER_BLOCK, n)
            np.subtract(samples[lo:hi].T, offset, out=rows[:, 1 + lo : 1 + hi])


def _to_phase(x: np.ndarray) -> None:
    """``x`` (n + 1,) with the centred samples in ``x[1:]`` → the phase ``[0, cumsum]`` of the
    samples less their mean (else the cumulative sum drifts with the residual mean)."""
    with np.errstate(invalid="ignore", over="ignore"):
        x[0] = 0.0
        col = x[1:]
        col -= col.mean()
        np.cumsum(col, out=col)


def _aligned(size: int, offset: int = 0, rows: int | None = None) -> np.ndarray:
    """An empty float64 array of ``size`` (with ``rows``: of shape (rows, size)) whose element
    ``offset`` (of each row) starts a 64-byte cache line."""
    stride = -(-size // _ALIGN) * _ALIGN
    raw = np.empty((rows or 1) * stride + _ALIGN)
    start = (-(raw.ctypes.data // 8) - offset) % _ALIGN
    out = raw[start : start + (rows or 1) * stride].reshape(-1, stride)[:, :size]
    return out if rows else out[0]


def overlapping_allan_variance(
    y: np.ndarray,
    m: np.ndarray,
    *,
    channels: tuple[str, ...] | None = None,
    source: str | None = None,
    allow_constant: bool = False,
) -> np.ndarray:
    """σ²(m) of rate data ``y`` (n, k) for sorted unique averaging factors ``m``: (len(m), k), units y².

    Channels are copied out of ``y`` three at a time, in one pass over the record (a column
    alone costs a whole pass), with an offset near each one's mean removed (σ² ignores it;
    small numbers keep digits). When every m is a power of two (the octave grid) the sums
    come from window sums doubled from octave to octave (:func:`_octave_sums`), otherwise
    from the phase ``X = [0, cumsum]`` (:func:`_phase_sums`); both sweep the record once, in
    cache-sized blocks, for all τ. Memory: three float64 channel rows, 24 bytes a sample,
    plus ~1 MB of scratch (a second thread, summing another channel, measured slower on 2
    cores). A channel with NaN/inf or a constant one is refused, naming ``channels[c]`` and
    ``source`` (the first such channel); ``allow_constant`` lets a constant channel through
    (a short segment of a quantized signal may be).
    """
    n, k = y.shape
    names = channels or tuple(f"ch{c}" for c in range(k))
    m = np.asarray(m, dtype=np.int64)
    terms = n + 1 - 2 * m
    octave = bool(np.all((m & (m - 1)) == 0))
    buf = _aligned(n + 1, offset=1, rows=min(_GROUP, k))  # row[1:] on a cache line

    def channel_sums(c: int, x: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", over="ignore"):
            if octave:
                sums, condition = _octave_sums(x[1:], m)
                # Ill-conditioned τ (error beyond ~5e-11): the exact differences of the phase.
                redo = np.isfinite(sums) & (condition > _MAX_CONDITION)
                if redo.any():
                    _gather(y[:, c : c + 1], x[None])
                    _to_phase(x)
                    sums[redo] = _phase_sums(x, m[redo])
            else:
                _to_phase(x)
                sums = _phase_sums(x, m)
        # NaN/inf samples end up in the sums and a constant channel has only zero
        # differences: the samples are looked at again only then.
        if not np.all(np.isfinite(sums)):
            raise _bad_channel(y[:, c], names[c], source)
        if not allow_constant and not sums.any() and np.all(y[:, c] == y[0, c]):
            raise _constant_channel(y[:, c], names[c], source)
        return sums

    sums = []
    for c0 in range(0, k, _GROUP):
        rows = buf[: min(_GROUP, k - c0)]
        _gather(y[:, c0 : c0 + rows.shape[0]], rows)
        sums += [channel_sums(c0 + r, x) for r, x in enumerate(rows)]
    return np.stack(sums, axis=1) / (2.0 * m[:, None] ** 2 * terms[:, None])


def chi2_interval(adev: np.ndarray, edf: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """Chi-square bounds of an Allan deviation with ``edf`` degrees of freedom (SP 1065 eq. 45)."""
    if not 0 < confidence < 1:
        raise VimuError(f"confidence must be in (0, 1), got {confidence}", field="confidence")
    tail = (1 - confidence) / 2
    low = adev * np.sqrt(edf / chi2_ppf(1 - tail, edf))
    high = adev * np.sqrt(edf / chi2_ppf(tail, edf))
    return low, high


def alpha_from_slope(taus: np.ndarray, adev: np.ndarray) -> np.ndarray:
    """Dominant noise exponent per τ from the local log–log slope of ADEV (m, k) → (m, k) int.

    σ² ∝ τ^μ with μ = −α − 1 for −2 ≤ α ≤ 1; a slope of −1 (μ = −2) is taken as white PM
    (quantization), the usual case for IMUs. The slope is smoothed over ±2 grid points.
    """
    if taus.size < 2:
        return np.zeros(adev.shape, dtype=int)
    log_t = np.log(taus)
    log_v = 2 * np.log(np.maximum(adev, np.finfo(float).tiny))
    mu = np.gradient(log_v, log_t, axis=0)
    if taus.size >= 5:
        kernel = np.ones(5) / 5
        padded = np.pad(mu, ((2, 2), (0, 0)), mode="edge")
        mu = np.stack([np.convolve(padded[:, c], kernel, mode="valid") for c in range(mu.shape[1])], axis=1)
    alpha = np.clip(np.rint(-mu - 1), -2, 1).astype(int)
    alpha[mu <= -1.5] = 2
    return alpha


def allan_deviation(
    data: np.ndarray,
    rate_hz: float,
    *,
    taus: np.ndarray | None = None,
    grid: Literal["log", "octave"] = "log",
    per_decade: int = 10,
    confidence: float = ONE_SIGMA,
    channels: tuple[str, ...] | None = None,
    source: str | None = None,
    sampling: SamplingReport | None = None,
    segments: tuple[int, ...] | None = None,
) -> AllanResult:
    """Overlapping ADEV of a uniformly sampled record ``data`` (n,) or (n, k) at ``rate_hz``.

    ``taus`` (s) overrides the grid; each is rounded to a whole number of samples and must
    leave at least two overlapping differences (in the longest segment). NaN and constant
    channels are refused. ``segments``: sample indices where a new gap-free segment starts
    (the record is uniform within each, with unknown time between them); each τ pools the
    second differences of every segment long enough for it.
    """
    y = np.asarray(data, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2 or y.shape[0] == 0:
        raise VimuError(f"expected samples of shape (n, k), got {np.shape(data)}", source=source)
    n, k = y.shape
    names = tuple(channels) if channels is not None else tuple(f"ch{c}" for c in range(k))
    if len(names) != k:
        raise VimuError(f"{len(names)} channel names for {k} columns", source=source, field="channels")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise VimuError(f"rate must be a positive number of Hz, got {rate_hz}", source=source, field="rate")
    lengths = segment_lengths(n, segments or ())
    if max(lengths) < 3:
        raise VimuError(f"need at least 3 samples, got {max(lengths)}", source=source)
    n_long = max(lengths)
    m = (
        averaging_factors(taus, n_long, rate_hz, source)
        if taus is not None
        else tau_grid(n_long, rate_hz, grid=grid, per_decade=per_decade)
    )
    if len(lengths) == 1:
        avar = overlapping_allan_variance(y, m, channels=names, source=source)
        terms = n + 1 - 2 * m
    else:
        # Pool the squared second differences of every segment that holds 2m + 1 samples.
        _validate(y, names, source)
        sums = np.zeros((m.size, k))
        terms = np.zeros(m.size, dtype=np.int64)
        lo = 0
        for size in lengths:
            fits = m <= max_averaging_factor(size)
            if fits.any():
                part = overlapping_allan_variance(
                    y[lo : lo + size], m[fits], channels=names, source=source, allow_constant=True
                )
                t = size + 1 - 2 * m[fits]
                sums[fits] += part * (2.0 * m[fits, None] ** 2 * t[:, None])
                terms[fits] += t
            lo += size
        avar = sums / (2.0 * m[:, None] ** 2 * terms[:, None])
    adev = np.sqrt(avar)
    tau_s = m / rate_hz
    alpha = alpha_from_slope(tau_s, adev)
    edf = pooled_edf(alpha, m[:, None], lengths)
    low, high = chi2_interval(adev, edf, confidence)
    return AllanResult(
        taus=tau_s,
        m=m,
        adev=adev,
        n_terms=terms,
        alpha=alpha,
        edf=edf,
        ci_low=low,
        ci_high=high,
        rate_hz=float(rate_hz),
        n_samples=n,
        channels=names,
        confidence=confidence,
        sampling=sampling,
        source=source,
        segment_lengths=lengths,
    )


def uniform_record(
    t_ns: np.ndarray,
    data: np.ndarray,
    *,
    rate_hz: float | None = None,
    tolerance: float = DEFAULT_JITTER_TOLERANCE,
    resample: bool = False,
    max_gaps: int = DEFAULT_MAX_GAPS,
    channels: tuple[str, ...] | None = None,
    source: str | None = None,
) -> tuple[np.ndarray, SamplingReport]:
    """A time-stamped record (n,) + (n, k) as uniform samples (n', k) and its sampling report.

    Jitter and gaps are told apart (see :class:`SamplingReport`). A record whose jitter is
    within ``tolerance`` is taken as it is; if it has up to ``max_gaps`` gaps, the report says
    it is to be analysed segment by segment (``segment_starts``). With ``resample`` set, a
    record that is not uniform is linearly interpolated onto a uniform grid instead (see
    :func:`resample_uniform`) and the repair is in the report. Any other record is refused,
    naming its gaps and jitter and the option that would take it.
    """
    report = check_sampling(t_ns, rate_hz=rate_hz, tolerance=tolerance, source=source)
    y = np.asarray(data, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.shape[0] != report.n_samples:
        raise VimuError(f"{report.n_samples} stamps for {y.shape[0]} samples", source=source)
    if report.uniform:
        return y, report
    if resample:
        _validate(y, tuple(channels or (f"ch{c}" for c in range(y.shape[1]))), source)
        _, y, report = resample_uniform(t_ns, y, report)
        return y, report
    if report.jitter_ok and report.n_gaps <= max_gaps:
        return y, replace(report, segmented=True)
    if report.jitter_ok:
        raise VimuError(
            f"{report.summary()}: more than {max_gaps} gaps to analyse segment by segment; "
            f"allow them (vimu allan --max-gaps {report.n_gaps}) or interpolate across them "
            "(vimu allan --resample)",
            source=source,
            field="t",
        )
    raise VimuError(
        f"non-uniform sampling: {report.summary()}; the tolerance is {100 * tolerance:.0f}% "
        "of the period. Allan variance needs a uniform record: resample it (vimu allan "
        "--resample) or raise the tolerance (--jitter-tolerance)",
        source=source,
        field="t",
    )


def allan_from_stamps(
    t_ns: np.ndarray,
    data: np.ndarray,
    *,
    rate_hz: float | None = None,
    tolerance: float = DEFAULT_JITTER_TOLERANCE,
    resample: bool = False,
    max_gaps: int = DEFAULT_MAX_GAPS,
    source: str | None = None,
    **kwargs,
) -> AllanResult:
    """ADEV of a time-stamped record, after :func:`uniform_record` checked (or repaired) its
    sampling; the report is ``result.sampling``. Other keyword arguments go to
    :func:`allan_deviation`."""
    y, report = uniform_record(
        t_ns,
        data,
        rate_hz=rate_hz,
        tolerance=tolerance,
        resample=resample,
        max_gaps=max_gaps,
        channels=kwargs.get("channels"),
        source=source,
    )
    segments = report.segment_starts if report.segmented else None
    return allan_deviation(y, report.rate_hz, source=source, sampling=report, segments=segments, **kwargs)
