"""Fault detection, isolation and recovery (FDIR) for an IMU array, from the fusion's own residuals.

Parity space. On a rigid body the stacked gyros read ``ω_m = N ω + e`` and the accelerometers,
after the centripetal term of the fused rate is removed, ``a_m − S(ω) = N a + Y_o α_o + e``
(``Y_o``: the angular-acceleration directions the fusion keeps, see :mod:`vimu.fusion.array`).
The range of the fusion's hat matrices (``FusionMaps.gyro_hat``/``accel_hat``) is what the model
explains; whitened by the per-channel noise σ (``W = diag(1/σ)``), its orthogonal complement has an
orthonormal basis ``V`` and the parity vector ``p = Vᵀ W m`` is N(0, I) when every IMU is healthy,
whatever the motion: gyro ``3N − 3`` degrees of freedom, accelerometer ``3N − 3 − rank(Y)``.
A bias ``b`` on channel j of IMU i moves it by ``b·s_ij``, ``s_ij = Vᵀ W e_ij`` (its signature).

Detection. Slow biases differ per IMU and would sit in ``p`` forever, so a trailing baseline (the
mean of ``p`` over ``baseline_s`` ending where the window starts) is removed; the statistic is
``T_k = Σ_{j in window k} |p_j − b_k|² / (1 + 1/c_k)`` (c_k baseline epochs), χ² with window×dof
degrees of freedom when the IMUs are healthy; the default test is the window mean's
``|Σ(p − b)|²/L`` (χ²(d): vibration averages out), and ``variance`` adds each channel's window
variance along its signature (zero-mean faults). An alarm latches after ``k`` of ``n`` consecutive
epochs above the threshold, which is set so that such latches start at the target false-alarm
rate per hour on healthy parity (:func:`latch_rate_curve`, :func:`persistent_threshold`).

Isolation. The generalized likelihood ratio of "a constant bias on IMU i" over the window is
``g_i = |P_i z|² / L`` with ``z`` the window's summed parity and ``P_i`` the projector onto IMU
i's signature columns; the largest wins, and is confirmed by leave-one-out re-fusion: without it,
the remaining IMUs' statistic must fall below its own threshold. If another IMU's removal clears
and the winner's does not, that one is isolated (noted). After isolation the IMU's sensor leaves
the fusion from the detection epoch on (:func:`refuse`), and monitoring goes on without it.
Clearing (optional): the full array's statistic, against the baseline frozen at the fault,
stays below the threshold for ``clear_s``.

Vectorized over epochs (cumulative sums) and chunked: a loop runs per event, never per epoch.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import integrate, optimize, special

from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.fusion.array import ImuArray, quadratic_rates
from vimu.fusion.correction import correct
from vimu.fusion.fdir_config import NOISE_SOURCES, TESTS, FdirConfig
from vimu.fusion.timealign import cleaned, resample, shift_clock

SENSORS = ("gyro", "accel")
CHUNK_EPOCHS = 1 << 17  # statistics are computed this many epochs at a time (plus the history they need)


@dataclass(frozen=True)
class ParityModel:
    """Parity space of one sensor type over one set of IMUs.

    names: (N,) members; sigma: (3N,) per-channel per-sample σ used for whitening (rad/s or m/s²);
    B: (d, 3N) the parity map ``Vᵀ W`` (p = B m is unitless, N(0, I) when healthy);
    signatures: (N, d, 3) B's columns of each IMU (parity per unit bias on its x, y, z);
    proj: (N, d, d) projectors onto each IMU's signature span (the GLR's hypotheses).
    """

    sensor: str
    names: tuple[str, ...]
    sigma: np.ndarray
    B: np.ndarray
    signatures: np.ndarray
    proj: np.ndarray

    @property
    def dof(self) -> int:
        return int(self.B.shape[0])

    def directions(self) -> np.ndarray:
        """(d, 3N) each channel's unit signature: where extra noise on that channel shows in p."""
        return self.B / np.maximum(np.linalg.norm(self.B, axis=0), 1e-300)[None, :]

    def parity_sigma(self) -> np.ndarray:
        """(N, 3) the bias on each IMU and axis that moves the parity by one σ per sample."""
        return 1.0 / np.maximum(np.linalg.norm(self.signatures, axis=1), 1e-300)

    def isolability(self) -> np.ndarray:
        """(N, 3) 1 − the largest share of a bias signature another IMU's columns explain.

        0: a bias on that IMU and axis looks exactly like a fault of another IMU (not isolable);
        1: orthogonal to every other IMU's columns.
        """
        s = self.signatures  # (N, d, 3)
        norm2 = np.maximum(np.sum(s**2, axis=1), 1e-300)  # (N, 3)
        # share[k, i, j] = |P_k s_ij|² / |s_ij|²
        share = np.sum(np.einsum("kde,ieb->kidb", self.proj, s) ** 2, axis=2) / norm2[None]
        share[np.arange(len(s)), np.arange(len(s))] = 0.0
        return np.clip(1.0 - share.max(axis=0), 0.0, 1.0)


def parity_model(array: ImuArray, sensor: str, sigma: np.ndarray) -> ParityModel:
    """The whitened parity space of ``array``'s fusion for ``sensor`` (``"gyro"``/``"accel"``).

    sigma: (N, 3) or (N,) per-IMU per-sample noise σ (rad/s or m/s²), > 0.
    """
    if sensor not in SENSORS:
        raise VimuError(f"unknown sensor {sensor!r}", source="fdir", field="sensor")
    n = len(array)
    sig = np.asarray(sigma, dtype=float)
    s = np.broadcast_to(sig if sig.ndim == 0 else sig.reshape(n, -1), (n, 3)).reshape(-1)
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise VimuError("noise sigmas must be positive and finite", source="fdir", field="sigma")
    maps = array.maps()
    hat = maps.gyro_hat if sensor == "gyro" else maps.accel_hat
    U, sv, _ = np.linalg.svd(hat)
    explained = U[:, : int(np.sum(sv > 1e-9 * sv[0]))]  # range of the fusion's projector
    Uw, _, _ = np.linalg.svd(explained / s[:, None], full_matrices=True)
    V = Uw[:, explained.shape[1] :]  # (3N, d), orthonormal, ⟂ the whitened model
    if V.shape[1] == 0:
        raise VimuError(f"{n} IMUs leave no {sensor} redundancy to test", source="fdir", field="imus")
    B = V.T / s[None, :]
    sig = B.reshape(B.shape[0], n, 3).transpose(1, 0, 2)  # (N, d, 3)
    proj = np.stack([_projector(si) for si in sig])
    return ParityModel(sensor, tuple(array.names), s, B, sig, proj)


def _projector(cols: np.ndarray) -> np.ndarray:
    U, sv, _ = np.linalg.svd(cols, full_matrices=False)
    U = U[:, sv > 1e-9 * max(sv[0], 1e-300)]
    return U @ U.T


# ---------------------------------------------------------------- thresholds


def _chi2_logpdf(x: np.ndarray, k: float) -> np.ndarray:
    x = np.maximum(x, 1e-300)
    return (k / 2 - 1) * np.log(x) - x / 2 - (k / 2) * np.log(2.0) - special.gammaln(k / 2)


def _upcrossing_probability(h: float, window: int, dof: int) -> float:
    """P(T_{k−1} ≤ h < T_k) for the moving sum T of ``window`` iid χ²(dof) terms.

    T_{k−1} = S + x_out, T_k = S + x_in with S ~ χ²((window−1)·dof) and x ~ χ²(dof) independent:
    the probability is ∫ f_S(h − u) F(u) (1 − F(u)) du over u = h − S ≥ 0 (F the χ²(dof) CDF).
    """
    if window == 1:
        F = special.gammainc(dof / 2, h / 2)
        return float(F * (1 - F))
    u_max = min(h, float(special.gammaincinv(dof / 2, 1 - 1e-13)) * 2)
    u = np.linspace(0.0, u_max, 4001)
    F = special.gammainc(dof / 2, u / 2)
    f = np.exp(_chi2_logpdf(h - u, (window - 1) * dof)) * F * (1 - F)
    return float(integrate.trapezoid(f, u))


def threshold_for_far(far_per_hour: float, rate_hz: float, window: int, dof: int) -> float:
    """χ² threshold whose fault-free upcrossing rate is ``far_per_hour`` for white parity."""
    target = far_per_hour / (3600.0 * rate_hz)
    D = window * dof
    lo, hi = float(D), float(special.gammainccinv(D / 2, 1e-15) * 2)

    def g(h):
        return np.log(max(_upcrossing_probability(h, window, dof), 1e-300)) - np.log(target)

    if g(lo) < 0:
        return lo
    return float(optimize.brentq(g, lo, hi, xtol=1e-6 * D))


# Latch rates are measured on this many epochs of simulated white parity (one curve per test,
# window, dof and persistence, cached); below ~50 latches the tail is extrapolated (cubic in log).
LATCH_SIM_EPOCHS = 1 << 21
_SIM_CHUNK = 1 << 17


def _window_stat(test: str, p: np.ndarray, window: int, U: np.ndarray | None = None) -> np.ndarray:
    """(m − window,) the healthy statistic of parity p (d, m): ``bias`` |Σp|²/L, ``chi2`` Σ|p|²,
    ``variance`` max over channels c of Σ(u_cᵀp)² (U (d, c) the unit signatures)."""
    if test == "variance":
        q = np.cumsum((U.T @ p) ** 2, axis=1, dtype=np.float64)
        return np.max(q[:, window:] - q[:, :-window], axis=0)
    if test == "bias":
        S = np.cumsum(p, axis=1, dtype=np.float64)
        z = S[:, window:] - S[:, :-window]
        return np.einsum("ij,ij->j", z, z) / window
    q = np.cumsum(np.einsum("ij,ij->j", p, p), dtype=np.float64)
    return q[window:] - q[:-window]


@functools.lru_cache(maxsize=64)
def latch_rate_curve(
    test: str, window: int, dof: int, k: int, n: int, directions: bytes | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(h (g,), latch onsets per epoch (g,)) of a k-of-n persistence on white parity.

    A latch at level h starts at epoch j when k of the n statistics ending at j exceed h and not
    k of those ending at j − 1: with U_j the k-th largest of the last n statistics, when
    U_{j−1} ≤ h < U_j. Counted for every h at once from the (U_{j−1}, U_j) pairs, over
    ``LATCH_SIM_EPOCHS`` of N(0, I) parity (a fixed seed: the same thresholds every run). The
    statistics of overlapping windows are strongly correlated, and the persistence needs the parity
    raised over k + window epochs: no closed form counts this, the simulation does.
    directions: for ``variance``, the (dof, c) float64 unit signatures as bytes (the channels'
    projections are correlated: the curve depends on them).
    """
    dirs = None if directions is None else np.frombuffer(directions).reshape(dof, -1).astype(np.float32)
    rng = np.random.default_rng([window, dof, k, n, TESTS.index(test)])
    D = {"bias": dof, "chi2": window * dof, "variance": window}[test]
    h0 = float(D)  # the healthy statistic's mean: the curve starts there
    lows, highs = [], []
    for _ in range(LATCH_SIM_EPOCHS // _SIM_CHUNK):
        p = rng.standard_normal((dof, _SIM_CHUNK + window + n), dtype=np.float32)
        T = _window_stat(test, p, window, dirs)
        # U_j below the curve's lowest level h0 matters as "below": partition only the windows
        # holding k statistics above h0.
        U = np.full(T.size - n + 1, h0 - 1.0)
        cand = np.flatnonzero(_windowed((T > h0).astype(np.int64), n)[n - 1 :] >= k)
        if cand.size:
            rows = np.lib.stride_tricks.sliding_window_view(T, n)[cand]
            U[cand] = np.partition(rows, n - k, axis=1)[:, n - k]
        lo, hi = U[:-1][-_SIM_CHUNK:], U[1:][-_SIM_CHUNK:]
        up = hi > lo
        lows.append(lo[up])
        highs.append(hi[up])
    lo, hi = np.sort(np.concatenate(lows)), np.sort(np.concatenate(highs))
    top = 1e-9 / (1 if dirs is None else dirs.shape[1])
    h = np.linspace(h0, 2 * float(special.gammainccinv(D / 2, top)), 2001)
    onsets = np.searchsorted(lo, h, side="right") - np.searchsorted(hi, h, side="right")
    # Non-increasing in h: the tail as counted (the count rises from h0 to the mode first).
    return h, np.maximum.accumulate(onsets[::-1])[::-1] / float(LATCH_SIM_EPOCHS)


def persistent_threshold(
    far_per_hour: float,
    rate_hz: float,
    window: int,
    dof: int,
    persistence: tuple[int, int],
    test: str,
    directions: np.ndarray | None = None,
) -> float:
    """The level at which k-of-n latches on healthy parity start ``far_per_hour`` times an hour.

    From :func:`latch_rate_curve`: interpolated where the simulation holds ≥ 50 latches, else
    log(rate) is fitted by a cubic in h over the curve's tail (5–30000 latches) and solved (a
    lower order where the cubic would turn up before reaching the target).
    """
    k, n = persistence
    if test == "chi2" and (k, n) == (1, 1):
        return threshold_for_far(far_per_hour, rate_hz, window, dof)  # exact upcrossings
    key = None if directions is None else np.ascontiguousarray(directions, dtype=np.float64).tobytes()
    h, rate = latch_rate_curve(test, window, dof, k, n, key)
    q = far_per_hour / (3600.0 * rate_hz)
    if rate[0] <= q:
        return float(h[0])
    counts = rate * LATCH_SIM_EPOCHS
    j = int(np.flatnonzero(rate > q)[-1])  # last level still above the target
    if counts[min(j + 1, len(h) - 1)] >= 50:
        return float(np.interp(np.log(q), np.log(rate[j : j + 2])[::-1], h[j : j + 2][::-1]))
    # The tail only: past the curve's plateau (the envelope is flat up to the count's mode).
    tail = np.arange(h.size) >= np.flatnonzero(counts < counts[0])[0]
    sel = tail & (counts >= 5) & (counts <= 30000)
    x, y, w = h[sel], np.log(rate[sel]), np.sqrt(counts[sel])
    grid = np.linspace(x[0], x[-1] + 10 * (x[-1] - x[0]) + 10, 20001)
    for deg in (3, 2, 1):  # the lowest-order fit whose tail keeps falling, from the cubic down
        v = np.polyval(np.polyfit(x, y, deg, w=w), grid)
        below = np.flatnonzero(v <= np.log(q))
        if below.size and np.all(np.diff(v[: below[0] + 1]) <= 0):
            return float(grid[below[0]])
    return float(grid[-1])


@dataclass(frozen=True)
class Thresholds:
    """Threshold per number of valid epochs in the window (same tail probability as a full one)."""

    window: int
    dof: int
    full: float
    tail: float
    bias: float = np.inf  # threshold of the window-mean (bias GLR) test, χ²(dof)
    variance: float = np.inf  # threshold of the per-channel variance test (window sums)
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def make(
        cls,
        far_per_hour: float,
        rate_hz: float,
        window: int,
        dof: int,
        tests: str = "both",
        persistence: tuple[int, int] = (1, 1),
        model: ParityModel | None = None,
    ) -> Thresholds:
        """Thresholds for ``tests`` (``chi2``, ``bias`` or ``both``; both share the rate half and half)
        whose k-of-n ``persistence`` latches start ``far_per_hour`` times an hour on healthy parity."""
        far = far_per_hour / 2 if tests in ("both", "variance") else far_per_hour
        kn = tuple(persistence)
        chi2 = tests in ("chi2", "both")
        h = persistent_threshold(far, rate_hz, window, dof, kn, "chi2") if chi2 else np.inf
        hb = persistent_threshold(far, rate_hz, window, dof, kn, "bias") if tests != "chi2" else np.inf
        hv = np.inf
        if tests == "variance":
            if model is None:
                raise VimuError("the variance test needs the parity model", source="fdir", field="tests")
            hv = persistent_threshold(far, rate_hz, window, dof, kn, "variance", model.directions())
        return cls(window, dof, h, float(special.gammaincc(window * dof / 2, h / 2)), hb, hv)

    def at(self, count: np.ndarray) -> np.ndarray:
        """(n,) thresholds for windows holding ``count`` valid epochs (NaN where none)."""
        out = np.full(count.shape, np.nan)
        for c in np.unique(count):
            if c <= 0:
                continue
            if c not in self._cache:
                self._cache[c] = (
                    self.full
                    if c == self.window
                    else float(2 * special.gammainccinv(c * self.dof / 2, self.tail))
                )
            out[count == c] = self._cache[c]
        return out


def minimum_detectable_bias(
    model: ParityModel, thresholds: Thresholds, pd: float = 0.99, test: str = "bias"
) -> np.ndarray:
    """(N, 3) the constant bias per IMU and axis that one full window detects with probability ``pd``.

    test ``bias``: |Σp|²/L against χ²(dof); ``chi2``: Σ|p|² against χ²(L·dof). A bias b on channel
    ij adds the non-centrality L·(b/σp_ij)² to either (σp: :meth:`ParityModel.parity_sigma`).
    """
    from scipy import stats  # ~0.4 s to load: only here (see fusion.allan.chi2_interval)

    if test == "chi2" or not np.isfinite(thresholds.bias):
        D, h = thresholds.window * thresholds.dof, thresholds.full
    else:
        D, h = thresholds.dof, thresholds.bias

    def miss(lam):
        return stats.ncx2(D, lam).sf(h) - pd

    lam = optimize.brentq(miss, 1e-6, 100.0 * D + 10.0 * h + 1e4)
    return np.sqrt(lam / thresholds.window) * model.parity_sigma()


# ---------------------------------------------------------------- statistics


@dataclass
class Stacks:
    """Corrected member IMUs on one clock.

    t_ns: (m,) int64; gyro, accel: (m, N, 3) rad/s and m/s² in each IMU's frame (NaN where invalid);
    valid: (m, N); var_factor: (N,) mean interpolation variance factor of each IMU (1 on its own stamps).
    """

    t_ns: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    valid: np.ndarray
    var_factor: np.ndarray

    @property
    def rate_hz(self) -> float:
        return float(1e9 / np.median(np.diff(self.t_ns)))


def aligned_stacks(
    streams: dict[str, ImuSamples],
    calibs: dict[str, ImuCalibration],
    names: Sequence[str],
    clock_ns: np.ndarray,
    max_gap_ns: Sequence[float],
    biases: Sequence[tuple[np.ndarray, np.ndarray] | None] | None = None,
) -> Stacks:
    """The member IMUs corrected (Kalibr model), shifted to the body clock and resampled at ``clock_ns``,
    as :func:`vimu.fusion.virtual.virtual_imu` prepares them (``biases``: static biases it removed)."""
    m, n = clock_ns.shape[0], len(names)
    G, A = np.empty((m, n, 3)), np.empty((m, n, 3))
    valid = np.empty((m, n), dtype=bool)
    var = np.empty(n)
    for i, name in enumerate(names):
        s = streams[name] if streams[name].cleaning is not None else cleaned(streams[name])
        s = shift_clock(correct(s, calibs[name]), calibs[name].time_offset_s)
        r = resample(s, clock_ns, int(max_gap_ns[i]))
        G[:, i], A[:, i], valid[:, i] = r.gyro, r.accel, r.valid
        if biases is not None and biases[i] is not None:
            G[:, i] -= biases[i][0]
            A[:, i] -= biases[i][1]
        var[i] = float(np.nanmean(r.weight_var)) if r.valid.any() else 1.0
    return Stacks(np.asarray(clock_ns, dtype=np.int64), G, A, valid, var)


def _subset(array: ImuArray, mask: np.ndarray) -> ImuArray:
    """``array.subset(mask)``, kept so that its maps are computed once per member set."""
    key = ("fdir-subset", np.asarray(mask, dtype=bool).tobytes())
    if key not in array._cache:
        array._cache[key] = array.subset(np.asarray(mask, dtype=bool))
    return array._cache[key]


def _fused_rate(array: ImuArray, gyro: np.ndarray, valid: np.ndarray, members: np.ndarray) -> np.ndarray:
    """(m, 3) rad/s least-squares rate from the valid ``members`` (NaN where fewer than 2).

    gyro: (m, N, 3); valid: (m, N); members: (N,) bool."""
    ok = valid & members[None, :]
    out = np.full((gyro.shape[0], 3), np.nan)
    codes = ok.astype(np.int64) @ (1 << np.arange(ok.shape[1]))
    for code in np.unique(codes):
        mask = (int(code) >> np.arange(ok.shape[1])) & 1 == 1
        if mask.sum() < 2:
            continue
        rows = codes == code
        G = _subset(array, mask).maps().gyro
        out[rows] = gyro[rows][:, mask].reshape(int(rows.sum()), -1) @ G.T
    return out


def _parity(
    model: ParityModel,
    array: ImuArray,
    members: np.ndarray,
    stacks: Stacks,
    lo: int,
    hi: int,
    gyro_members: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(parity (k, d) with zeros where not every member is valid, valid (k,)) for epochs [lo, hi)."""
    g = stacks.gyro[lo:hi][:, members]
    ok = stacks.valid[lo:hi][:, members].all(axis=1)
    if model.sensor == "gyro":
        m = g.reshape(hi - lo, -1)
    else:
        omega = _fused_rate(array, stacks.gyro[lo:hi], stacks.valid[lo:hi], gyro_members)
        ok &= np.isfinite(omega).all(axis=1)
        sub = _subset(array, members)
        m = (
            stacks.accel[lo:hi][:, members].reshape(hi - lo, -1)
            - quadratic_rates(np.nan_to_num(omega)) @ sub.Q.T
        )
    p = np.where(ok[:, None], (model.B @ np.nan_to_num(m).T).T, 0.0)
    return p, ok


def _windowed(x: np.ndarray, n: int) -> np.ndarray:
    """Trailing sums over n epochs (inclusive), shape like x; shorter at the start."""
    c = np.cumsum(x, axis=0)
    out = c.copy()
    out[n:] -= c[:-n]
    return out


@dataclass
class Statistic:
    """Per epoch: T (k,), threshold h (k,) (NaN: no decision), the window's summed, baseline-removed
    parity z (k, d), its valid epoch count (k,), the baseline (k, d) removed and the variance scale (k,)."""

    T: np.ndarray
    h: np.ndarray
    z: np.ndarray
    count: np.ndarray
    baseline: np.ndarray
    scale: np.ndarray
    Tb: np.ndarray  # window-mean (bias GLR) statistic, χ²(d) when healthy
    hb: np.ndarray
    Tv: np.ndarray | None = None  # largest per-channel window variance (window sum of L when healthy)
    hv: np.ndarray | None = None
    Tvc: np.ndarray | None = None  # (k, 3N) per channel

    def ratio(self) -> np.ndarray:
        """(k,) the largest of T/h, Tb/hb, Tv/hv (> 1: an alarm; NaN: no decision)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.fmax(self.T / self.h, self.Tb / self.hb)
            return r if self.Tv is None else np.fmax(r, self.Tv / self.hv)


def statistic(
    model: ParityModel,
    thresholds: Thresholds,
    parity: np.ndarray,
    ok: np.ndarray,
    baseline_n: int,
    min_baseline_n: int,
    frozen: tuple[np.ndarray, float] | None = None,
    adaptive: bool = True,
    dispersion: float = 1.0,
    bias_dispersion: float = 1.0,
) -> Statistic:
    """The windowed, baseline-removed χ² statistic of parity vectors (k, d) (valid mask ``ok``).

    adaptive: divide T by the baseline's own parity variance per dof where that exceeds 1 (the
    model's): vibration above the record's average level is not a fault. dispersion: the record's
    robust dispersion factor (:func:`dispersion_factor`) of that adaptive statistic, applied on top.
    frozen: (baseline
    (d,), variance scale) fixed at a fault's latch, for clearing.
    """
    L = thresholds.window
    k = parity.shape[0]
    okf = ok.astype(float)
    S1 = _windowed(parity, L)
    S2 = _windowed(np.sum(parity**2, axis=1), L)
    cnt = _windowed(okf, L)
    if frozen is None:
        # Baseline: mean over the baseline_n epochs that end where the window starts.
        P1, C1 = np.cumsum(parity, axis=0), np.cumsum(okf)
        end = np.arange(k) - L  # last baseline index (inclusive)
        start = end - baseline_n
        e = np.clip(end, -1, k - 1)
        s = np.clip(start, -1, k - 1)
        pick = lambda c, i: np.where((i >= 0)[:, None] if c.ndim == 2 else i >= 0, c[np.maximum(i, 0)], 0)  # noqa: E731
        bsum = pick(P1, e) - pick(P1, s)
        bcnt = pick(C1, e) - pick(C1, s)
        b = bsum / np.maximum(bcnt, 1)[:, None]
        scale = np.full(k, float(dispersion))
        if adaptive:
            Q1 = np.cumsum(np.sum(parity**2, axis=1))
            bsq = pick(Q1, e) - pick(Q1, s)
            var = (bsq - bcnt * np.sum(b * b, axis=1)) / np.maximum((bcnt - 1) * parity.shape[1], 1)
            scale = np.maximum(var, 1.0) * dispersion
    else:
        b = np.broadcast_to(frozen[0], parity.shape)
        bcnt = np.full(k, float(baseline_n))
        scale = np.full(k, frozen[1])
    T = S2 - 2 * np.sum(b * S1, axis=1) + cnt * np.sum(b * b, axis=1)
    T = T / ((1.0 + 1.0 / np.maximum(bcnt, 1)) * scale)
    h = thresholds.at(cnt.astype(int))
    h[bcnt < min_baseline_n] = np.nan
    z = S1 - cnt[:, None] * b
    # Window-mean test: Var z = cnt (1 + cnt / bcnt) per dof for white parity.
    Tb = np.sum(z * z, axis=1) / (np.maximum(cnt, 1) * (1.0 + cnt / np.maximum(bcnt, 1)))
    if frozen is None and adaptive:
        # Vibration-aware: the window mean's own variance over the baseline, per dof (1 for white
        # parity; coloured, motion-correlated parity averages out less than σ²/L).
        live = (cnt > 0) & (bcnt >= min_baseline_n)
        Q, C = np.cumsum(np.where(live, Tb, 0.0)), np.cumsum(live.astype(float))
        mean = (pick(Q, e) - pick(Q, s)) / np.maximum(pick(C, e) - pick(C, s), 1.0)
        Tb /= np.maximum(mean / parity.shape[1], 1.0)
    else:
        Tb /= scale / dispersion
    Tb /= bias_dispersion
    hb = np.where(np.isfinite(h) | (bcnt >= min_baseline_n) & (cnt > 0), thresholds.bias, np.nan)
    out = Statistic(T, h, z, cnt, b, scale, Tb, hb)
    if np.isfinite(thresholds.variance):
        # Per channel c: Σ_window (u_cᵀ(p − b))², scaled to a full window, divided by its own mean
        # over the trailing baseline where that exceeds the healthy L (vibration, as for Tb).
        U = model.directions()
        P, bu = parity @ U, b @ U
        S1u, S2u = _windowed(P, L), _windowed(P * P, L)
        Tvc = (S2u - 2 * bu * S1u + cnt[:, None] * bu * bu) * (L / np.maximum(cnt, 1))[:, None]
        Tvc /= 1.0 + 1.0 / np.maximum(bcnt, 1)[:, None]
        if frozen is None and adaptive:
            live = ((cnt > 0) & (bcnt >= min_baseline_n)).astype(float)
            Q, C = np.cumsum(Tvc * live[:, None], axis=0), np.cumsum(live)
            mean = (pick(Q, e) - pick(Q, s)) / np.maximum(pick(C, e) - pick(C, s), 1.0)[:, None]
            Tvc = Tvc / np.maximum(mean / L, 1.0)
        out.Tvc, out.Tv = Tvc, Tvc.max(axis=1)
        out.hv = np.where(np.isfinite(hb), thresholds.variance, np.nan)
    return out


def bias_dispersion_factor(Tb: np.ndarray, dof: int, quantile: float = 0.5) -> float:
    """The window-mean statistic's ``quantile`` over χ²(dof)'s (≥ 1): its robust scale on this record.

    1 for white parity; larger where the parity holds vibration and motion-correlated structure
    (the window mean of coloured parity varies more than σ²/L). The median: a fault disturbs far
    fewer than half the epochs of a record (the baseline absorbs a step within ``baseline_s``).
    """
    Tb = Tb[np.isfinite(Tb)]
    if Tb.size < 100:
        return 1.0
    ref = 2 * special.gammaincinv(dof / 2, quantile)
    return float(max(1.0, np.quantile(Tb, quantile) / ref))


def dispersion_factor(T: np.ndarray, dof: int) -> float:
    """How much wider than χ²(D) the record's statistic is, from robust quantiles (≥ 1).

    For T = g·χ²(ν) (Satterthwaite), median ≈ g·ν and IQR ≈ 1.349·g·√(2ν), so
    g ≈ (IQR / 1.908)² / median: 1 for white parity, larger where vibration and asynchronous
    sampling make the parity correlated and heavy-tailed. Quartiles ignore the minority of
    epochs a fault disturbs.
    """
    T = T[np.isfinite(T)]
    if T.size < 100:
        return 1.0
    q25, q50, q75 = np.quantile(T, [0.25, 0.5, 0.75])
    del dof
    return float(max(1.0, ((q75 - q25) / 1.9078) ** 2 / max(q50, 1e-12)))


def _latch(ratio: np.ndarray, k: int, n: int) -> int | None:
    """First index where k of the last n epochs exceeded their threshold (ratio > 1)."""
    above = (ratio > 1.0).astype(np.int64)  # NaN (no decision) compares False
    hits = np.flatnonzero(_windowed(above, n) >= k)
    return int(hits[0]) if hits.size else None


def _cleared(ratio: np.ndarray, n: int) -> int | None:
    """First index ending n consecutive epochs below threshold."""
    below = (ratio <= 1.0).astype(np.int64)
    hits = np.flatnonzero(_windowed(below, n) >= n)
    return int(hits[0]) if hits.size else None


# ---------------------------------------------------------------- the detector


@dataclass
class FdirEvent:
    """One latched fault or clearing. t_ns on the fused clock; statistic and threshold unitless (χ²)."""

    t_ns: int
    imu: str | None
    sensor: str
    kind: str  # "fault" | "cleared"
    statistic: float
    threshold: float
    isolation: str = "glr"  # "glr" (confirmed), "leave-one-out", "unconfirmed", "not isolable"
    test: str = "chi2"  # which statistic fired: "chi2" (window χ²), "bias" (window mean), "variance"
    glr_scores: dict[str, float] = field(default_factory=dict)
    loo_ratio: dict[str, float] = field(default_factory=dict)  # leave-one-out T / threshold
    epoch: int = -1

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class SensorTrace:
    """The statistics actually monitored for one sensor, per epoch (NaN where no decision):
    T, h the window χ² and its threshold, Tb, hb the window-mean test and its threshold, Tv, hv the
    per-channel variance test and its threshold (NaN throughout unless ``tests`` is ``variance``)."""

    T: np.ndarray
    h: np.ndarray
    Tb: np.ndarray
    hb: np.ndarray
    Tv: np.ndarray
    hv: np.ndarray

    @classmethod
    def empty(cls, m: int) -> SensorTrace:
        return cls(*(np.full(m, np.nan) for _ in range(6)))

    def fill(self, lo: int, hi: int, st: Statistic, off: int) -> None:
        self.T[lo:hi], self.h[lo:hi], self.Tb[lo:hi], self.hb[lo:hi] = (
            st.T[off:],
            st.h[off:],
            st.Tb[off:],
            st.hb[off:],
        )
        if st.Tv is not None:
            self.Tv[lo:hi], self.hv[lo:hi] = st.Tv[off:], st.hv[off:]

    def blank(self, k: int) -> None:
        for a in (self.T, self.h, self.Tb, self.hb, self.Tv, self.hv):
            a[k:] = np.nan

    def ratio(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.fmax(np.fmax(self.T / self.h, self.Tb / self.hb), self.Tv / self.hv)


@dataclass
class FdirResult:
    """events in time order; traces per sensor; gyro_members/accel_members: (m, N) bool, which IMU each
    sensor fuses at each epoch after FDIR; sigma per sensor (N, 3) used; dof and window per sensor;
    rejected: alarms that leave-one-out could not pin on one IMU (not latched)."""

    events: list[FdirEvent]
    traces: dict[str, SensorTrace]
    members: dict[str, np.ndarray]
    sigma: dict[str, np.ndarray]
    window: int
    thresholds: dict[str, float]
    dof: dict[str, int]
    rate_hz: float
    rejected: list[FdirEvent] = field(default_factory=list)  # alarms no single IMU explains
    dispersion: dict[str, float] = field(default_factory=dict)  # robust factor T was divided by
    bias_dispersion: dict[str, float] = field(default_factory=dict)  # same for the window-mean test
    bias_thresholds: dict[str, float] = field(default_factory=dict)


class _Monitor:
    """Parity models, thresholds and LOO models for one sensor over one member set (cached)."""

    def __init__(self, array: ImuArray, sigma: dict, config: FdirConfig, rate: float, window: int):
        self.array, self.sigma, self.config, self.rate, self.window = array, sigma, config, rate, window
        self._models: dict = {}
        self.dispersion = dict.fromkeys(SENSORS, 1.0)
        self.bias_dispersion = dict.fromkeys(SENSORS, 1.0)

    def statistic(self, sensor, model, th, p, ok, Bn, Bmin, **kw) -> Statistic:
        return statistic(
            model,
            th,
            p,
            ok,
            Bn,
            Bmin,
            adaptive=self.config.adaptive,
            dispersion=self.dispersion[sensor],
            bias_dispersion=self.bias_dispersion[sensor],
            **kw,
        )

    def model(self, sensor: str, members: np.ndarray) -> tuple[ParityModel, Thresholds] | None:
        key = (sensor, members.tobytes())
        if key not in self._models:
            if members.sum() < 2:
                self._models[key] = None
            else:
                sub = _subset(self.array, members)
                try:
                    model = parity_model(sub, sensor, self.sigma[sensor][members])
                except VimuError:
                    self._models[key] = None
                else:
                    th = Thresholds.make(
                        self.config.far_per_hour,
                        self.rate,
                        self.window,
                        model.dof,
                        self.config.tests,
                        self.config.persistence,
                        model,
                    )
                    self._models[key] = (model, th)
        return self._models[key]


def run_fdir(
    array: ImuArray,
    stacks: Stacks,
    sigma_gyro: np.ndarray,
    sigma_accel: np.ndarray,
    config: FdirConfig | None = None,
    *,
    sensors: Sequence[str] = SENSORS,
) -> FdirResult:
    """Detect, isolate and (optionally) clear faults over a whole record.

    sigma_gyro, sigma_accel: (N, 3) per-IMU per-sample noise σ at the IMUs' native rates (rad/s, m/s²);
    the interpolation factor of the common clock and ``config.noise_inflation`` are applied here.
    """
    config = config or FdirConfig()
    rate = stacks.rate_hz
    m, n_imu = stacks.valid.shape
    L = max(1, int(round(config.window_s * rate)))
    Bn = max(1, int(round(config.baseline_s * rate)))
    Bmin = max(1, int(round(config.min_baseline_s * rate)))
    kk, nn = config.persistence
    scale = np.sqrt(stacks.var_factor)[:, None] * config.noise_inflation
    sigma = {"gyro": np.asarray(sigma_gyro, float) * scale, "accel": np.asarray(sigma_accel, float) * scale}
    mon = _Monitor(array, sigma, config, rate, L)
    history = L + Bn
    everyone = np.ones(n_imu, dtype=bool)
    if config.robust:
        for sensor in sensors:
            got = mon.model(sensor, everyone)
            if got is not None:
                p, ok = _parity(got[0], array, everyone, stacks, 0, min(m, CHUNK_EPOCHS), everyone)
                st = statistic(got[0], got[1], p, ok, Bn, Bmin, adaptive=config.adaptive)
                mon.dispersion[sensor] = dispersion_factor(st.T[np.isfinite(st.h)], got[0].dof)
                mon.bias_dispersion[sensor] = bias_dispersion_factor(st.Tb[np.isfinite(st.hb)], got[0].dof)

    members = {s: np.ones(n_imu, dtype=bool) for s in SENSORS}
    member_track = {s: np.ones((m, n_imu), dtype=bool) for s in SENSORS}
    traces = {s: SensorTrace.empty(m) for s in sensors}
    done = {s: False for s in sensors}
    # Faults that may clear: (sensor, imu index, latch epoch, member mask at the latch, frozen baseline).
    pending: list[tuple[str, int, int, np.ndarray, tuple]] = []
    events: list[FdirEvent] = []
    rejected: list[FdirEvent] = []
    pos = 0
    while pos < m:
        hi = min(m, pos + CHUNK_EPOCHS)
        best: tuple | None = None  # (epoch, what, payload)
        for sensor in sensors:
            if done[sensor]:
                continue
            got = mon.model(sensor, members[sensor])
            if got is None:
                continue
            model, th = got
            lo = max(0, pos - history)
            p, ok = _parity(model, array, members[sensor], stacks, lo, hi, members["gyro"])
            st = mon.statistic(sensor, model, th, p, ok, Bn, Bmin)
            off = pos - lo
            traces[sensor].fill(pos, hi, st, off)
            j = _latch(st.ratio()[off:], kk, nn)
            if j is not None and (best is None or pos + j < best[0]):
                best = (pos + j, "fault", (sensor, model, th, st, off + j, lo))
        for idx, (sensor, _imu, k0, mask, frozen) in enumerate(pending):
            got = mon.model(sensor, mask)
            if got is None:
                continue
            model, th = got
            lo = max(pos, k0 + 1)
            if lo >= hi:
                continue
            p, ok = _parity(model, array, mask, stacks, lo, hi, members["gyro"])
            st = mon.statistic(sensor, model, th, p, ok, Bn, 0, frozen=frozen)
            need = max(1, int(round(config.clear_s * rate)))
            j = _cleared(st.ratio(), need)
            if j is not None and (best is None or lo + j < best[0]):
                best = (lo + j, "cleared", (idx, float(st.T[j]), float(st.h[j])))
        if best is None:
            pos = hi
            continue
        k, what, payload = best
        if what == "fault":
            sensor, model, th, st, local, lo = payload
            ev = _isolate(mon, sensor, members, model, st, local, lo, stacks, Bn, Bmin)
            ev.t_ns, ev.epoch = int(stacks.t_ns[k]), k
            if ev.isolation == "unconfirmed" and config.require_confirmation:
                rejected.append(ev)
                below = np.flatnonzero(~(st.ratio()[local:] > 1.0))
                pos = k + (int(below[0]) if below.size else len(st.T) - local)
                pos = max(pos, k + 1)
                continue
            events.append(ev)
            if ev.imu is None:
                done[sensor] = True
                traces[sensor].blank(k + 1)
            else:
                i = model.names.index(ev.imu)
                imu = int(np.flatnonzero(members[sensor])[i])
                members[sensor] = members[sensor].copy()
                members[sensor][imu] = False
                member_track[sensor][k:, imu] = False
                if config.clear_s is not None:
                    mask = members[sensor].copy()
                    mask[imu] = True
                    pending.append(
                        (sensor, imu, k, mask, (st.baseline[local].copy(), float(st.scale[local])))
                    )
        else:
            idx, T, h = payload
            sensor, imu = pending.pop(idx)[:2]
            members[sensor] = members[sensor].copy()
            members[sensor][imu] = True
            member_track[sensor][k:, imu] = True
            events.append(FdirEvent(int(stacks.t_ns[k]), array.names[imu], sensor, "cleared", T, h, epoch=k))
        pos = k + 1
    dof, thr, bthr = {}, {}, {}
    for s in SENSORS:
        got = mon.model(s, np.ones(n_imu, dtype=bool))
        if got is not None:
            dof[s], thr[s], bthr[s] = got[0].dof, got[1].full, got[1].bias
    return FdirResult(
        events,
        traces,
        member_track,
        sigma,
        L,
        thr,
        dof,
        rate,
        rejected,
        mon.dispersion,
        mon.bias_dispersion,
        bthr,
    )


def _single_look_ratio(
    st: Statistic, model: ParityModel, window: int, config: FdirConfig, rate: float
) -> float:
    """The last epoch's statistic over its *single-look* threshold (> 1: inconsistent).

    Leave-one-out asks whether the remaining IMUs agree at one epoch, not whether they would
    latch: the persistent thresholds are set for k of n epochs and a healthy array exceeds them
    at a single epoch a few percent of the time. Here each test's threshold is its χ² quantile
    at the target's per-epoch probability (the variance test's over its channels).
    """
    far = config.far_per_hour / (2 if config.tests in ("both", "variance") else 1)
    q = far / (3600.0 * rate)
    d = model.dof
    with np.errstate(invalid="ignore", divide="ignore"):
        r = float(st.Tb[-1] / (2 * special.gammainccinv(d / 2, q))) if config.tests != "chi2" else np.nan
        if config.tests in ("chi2", "both"):
            r = float(np.fmax(r, st.T[-1] / (2 * special.gammainccinv(window * d / 2, q))))
        if st.Tv is not None:
            r = float(np.fmax(r, st.Tv[-1] / (2 * special.gammainccinv(window / 2, q / model.B.shape[1]))))
    return r


def _isolate(
    mon: _Monitor,
    sensor: str,
    members: dict,
    model: ParityModel,
    st: Statistic,
    local: int,
    lo: int,
    stacks: Stacks,
    Bn: int,
    Bmin: int,
) -> FdirEvent:
    z = st.z[local]
    cnt = max(st.count[local], 1.0)
    T, h, test = float(st.T[local]), float(st.h[local]), "chi2"
    if not st.T[local] > st.h[local]:
        T, h, test = float(st.Tb[local]), float(st.hb[local]), "bias"
    if st.Tv is not None and not st.Tb[local] > st.hb[local] and st.Tv[local] > st.hv[local]:
        T, h, test = float(st.Tv[local]), float(st.hv[local]), "variance"
    if test == "variance":  # the channel whose variance rose most names the IMU
        scores = st.Tvc[local].reshape(-1, 3).max(axis=1) / max(st.hv[local], 1e-300)
    else:
        glr = np.einsum("ide,e->id", model.proj, z)
        scores = np.sum(glr**2, axis=1) / cnt
    names = model.names
    ev = FdirEvent(
        0,
        None,
        sensor,
        "fault",
        T,
        h,
        test=test,
        glr_scores=dict(zip(names, scores.round(6).tolist(), strict=True)),
    )
    if len(names) < 3:
        ev.isolation = "not isolable"
        return ev
    idx = np.flatnonzero(members[sensor])
    ratios = np.full(len(names), np.inf)
    k = lo + local
    for j, imu in enumerate(idx):
        sub = members[sensor].copy()
        sub[imu] = False
        got = mon.model(sensor, sub)
        if got is None:
            continue
        m2, th2 = got
        a = max(0, k + 1 - mon.window - Bn)
        p, ok = _parity(m2, mon.array, sub, stacks, a, k + 1, members["gyro"])
        s2 = mon.statistic(sensor, m2, th2, p, ok, Bn, min(Bmin, k + 1 - a - mon.window))
        r = _single_look_ratio(s2, m2, mon.window, mon.config, mon.rate)
        if np.isfinite(r):
            ratios[j] = r
    ev.loo_ratio = {n: (float(r) if np.isfinite(r) else None) for n, r in zip(names, ratios, strict=True)}
    best = int(np.argmax(scores))
    if ratios[best] <= 1.0:
        ev.isolation = "glr"
    elif np.min(ratios) <= 1.0:
        best, ev.isolation = int(np.argmin(ratios)), "leave-one-out"
    else:
        ev.isolation = "unconfirmed"
    ev.imu = names[best]
    return ev


# ---------------------------------------------------------------- recovery


def refuse(array: ImuArray, stacks: Stacks, gyro_members: np.ndarray, accel_members: np.ndarray):
    """Fuse ``stacks`` epoch by epoch from the IMUs each sensor still trusts (and that have data).

    gyro_members, accel_members: (m, N) bool. Returns (ω (m, 3) rad/s, a (m, 3) m/s²) in the
    virtual frame, NaN where fewer than two IMUs remain or the reduced geometry cannot observe a.
    """
    m, n = stacks.valid.shape
    g_ok, a_ok = gyro_members & stacks.valid, accel_members & stacks.valid
    bits = 1 << np.arange(n)
    codes = (g_ok.astype(np.int64) @ bits) | ((a_ok.astype(np.int64) @ bits) << n)
    omega, accel = np.full((m, 3), np.nan), np.full((m, 3), np.nan)
    for code in np.unique(codes):
        gm = (int(code) >> np.arange(n)) & 1 == 1
        am = (int(code) >> (n + np.arange(n))) & 1 == 1
        if gm.sum() < 2 or am.sum() < 2:
            continue
        rows = np.flatnonzero(codes == code)
        try:
            mg, ma = _subset(array, gm).maps(), _subset(array, am).maps()
        except VimuError:
            continue
        w = stacks.gyro[rows][:, gm].reshape(rows.size, -1) @ mg.gyro.T
        a = stacks.accel[rows][:, am].reshape(rows.size, -1) @ ma.accel.T - quadratic_rates(w) @ ma.accel_q.T
        omega[rows], accel[rows] = w, a
    return omega, accel


def continuous_refuse(
    array: ImuArray,
    stacks: Stacks,
    result: FdirResult,
    gyro: np.ndarray,
    accel: np.ndarray,
    gap: int,
    span: int,
) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """The output re-fused from each member change on, offset to continue the output before it.

    Every IMU carries its own bias, so the mean over fewer IMUs has a different one: dropping a
    gyro of the rig moves the fused rate by (mean of the others' biases − mean of all), a step a
    filter that has estimated the fused bias cannot follow (its bias random walk is slow). The
    offset is the mean difference between the new member set's fusion and the output in force over
    the ``span`` epochs that end ``gap`` epochs before the change (window + persistence: before the
    fault could show), where every member was healthy. gyro, accel: (m, 3) the output before FDIR
    (virtual frame, rad/s, m/s²). Returns the new output (NaN where the members cannot fuse) and,
    per change, the (gyro, accel) offsets removed.
    """
    m = stacks.valid.shape[0]
    out_g, out_a = np.array(gyro, dtype=float), np.array(accel, dtype=float)
    starts = sorted({e.epoch for e in result.events})
    offsets = []
    for j, k in enumerate(starts):
        end = starts[j + 1] if j + 1 < len(starts) else m
        e = max(0, k - gap)
        a = max(0, e - span)
        gm = np.broadcast_to(result.members["gyro"][k], (end - a, stacks.valid.shape[1]))
        am = np.broadcast_to(result.members["accel"][k], gm.shape)
        sub = Stacks(
            stacks.t_ns[a:end],
            stacks.gyro[a:end],
            stacks.accel[a:end],
            stacks.valid[a:end],
            stacks.var_factor,
        )
        w, acc = refuse(array, sub, gm, am)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN history: no offset
            og = np.nan_to_num(np.nanmean(w[: e - a] - out_g[a:e], axis=0)) if e > a else np.zeros(3)
            oa = np.nan_to_num(np.nanmean(acc[: e - a] - out_a[a:e], axis=0)) if e > a else np.zeros(3)
        out_g[k:end], out_a[k:end] = w[k - a :] - og, acc[k - a :] - oa
        offsets.append((og, oa))
    return out_g, out_a, offsets


@dataclass
class Segment:
    """One stretch of the record fused from a fixed member set; gains: virtual σ per unit IMU σ (3,);
    virtual_sigma: from the whitening σ through the reduced maps (rad/s, m/s² per sample)."""

    t_ns: int
    gyro_imus: list[str]
    accel_imus: list[str]
    gain_gyro: list[float]
    gain_accel: list[float]
    virtual_gyro_sigma: list[float]
    virtual_accel_sigma: list[float]
    gyro_offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # rad/s removed
    accel_offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m/s² removed


def segments(
    array: ImuArray, result: FdirResult, t_ns: np.ndarray, sigma_scale: float = 1.0
) -> list[Segment]:
    """The member sets in force over the record (one per event, the first from the start).

    sigma_scale: factor from the whitening σ to the noise σ (1 / the residual margin)."""
    starts = [0] + sorted({e.epoch for e in result.events})
    out = []
    for k in starts:
        gm, am = result.members["gyro"][k], result.members["accel"][k]
        sg, sa = array.subset(gm), array.subset(am)
        try:
            gg, ga = sg.gains()["gyro"], sa.gains()["accel"]
            vg = np.sqrt(np.diag(sg.covariance(result.sigma["gyro"][gm] * sigma_scale, "gyro")))
            va = np.sqrt(np.diag(sa.covariance(result.sigma["accel"][am] * sigma_scale, "accel")))
        except VimuError:
            gg = ga = vg = va = np.full(3, np.nan)
        out.append(
            Segment(
                int(t_ns[k]),
                list(sg.names),
                list(sa.names),
                gg.tolist(),
                ga.tolist(),
                vg.tolist(),
                va.tolist(),
            )
        )
    return out


# ---------------------------------------------------------------- scoring against injected truth


def score_events(events: Sequence[FdirEvent], truth: Sequence[dict], t_end_ns: int) -> list[dict]:
    """Per true fault: detected (first matching-sensor fault event inside its span), delay s, isolated
    IMU correct; events matching no fault are false alarms (returned with ``"fault": None``)."""
    used = set()
    rows = []
    for f in truth:
        start, end = f["start_ns"], f["end_ns"] if f["end_ns"] is not None else t_end_ns
        hit = None
        for j, e in enumerate(events):
            if e.kind == "fault" and e.sensor in f["sensors"] and start <= e.t_ns <= end and j not in used:
                hit = j
                break
        row = {
            "fault": f["spec"],
            "detected": hit is not None,
            "delay_s": None,
            "imu": None,
            "correct": False,
        }
        if hit is not None:
            used.add(hit)
            e = events[hit]
            row.update(delay_s=(e.t_ns - start) * 1e-9, imu=e.imu, sensor=e.sensor, correct=e.imu == f["imu"])
        rows.append(row)
    for j, e in enumerate(events):
        if e.kind == "fault" and j not in used:
            rows.append(
                {"fault": None, "false_alarm": True, "t_ns": e.t_ns, "imu": e.imu, "sensor": e.sensor}
            )
    return rows


# ---------------------------------------------------------------- the pipeline: fuse, detect, re-fuse


@dataclass
class FdirFusion:
    """The virtual IMU after FDIR (``fusion.samples`` re-fused from the first event on) and what FDIR did."""

    fusion: object  # vimu.fusion.virtual.FusionResult
    fdir: FdirResult
    stacks: Stacks
    segments: list[Segment]
    noise_source: str
    margin: float = 1.0  # factor on the whitening σ of the residual estimate (1: calibration)

    def summary(self) -> dict:
        r = self.fdir
        return {
            "noise_source": self.noise_source,
            "residual_margin": self.margin,
            "rate_hz": r.rate_hz,
            "window_epochs": r.window,
            "dof": r.dof,
            "threshold": r.thresholds,
            "dispersion": r.dispersion,
            "bias_dispersion": r.bias_dispersion,
            "bias_threshold": r.bias_thresholds,
            "sigma_gyro": r.sigma["gyro"].tolist(),
            "sigma_accel": r.sigma["accel"].tolist(),
            "events": [e.to_dict() for e in r.events],
            "rejected_alarms": [e.to_dict() for e in r.rejected],
            "segments": [asdict(s) for s in self.segments],
        }


def member_sigmas(summary, calibs: dict[str, ImuCalibration], noise: str) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) gyro and accel per-sample σ of the members: the fusion's residual estimate or Kalibr's
    densities."""
    if noise not in NOISE_SOURCES:
        raise VimuError(
            f"unknown noise source {noise!r}; one of {', '.join(NOISE_SOURCES)}", source="fdir", field="noise"
        )
    sg, sa = [], []
    for rep in summary.imus:
        if noise == "residual" and rep.gyro_sigma is not None and rep.accel_sigma is not None:
            sg.append(rep.gyro_sigma)
            sa.append(rep.accel_sigma)
            continue
        c = calibs[rep.name]
        if c.noise is None:
            raise VimuError(
                f"no residual noise estimate and no calibration densities for {rep.name}",
                source="fdir",
                field="noise",
            )
        root = np.sqrt(1e3 / rep.period_ms)
        sg.append([c.noise.gyro_white * root] * 3)
        sa.append([c.noise.accel_white * root] * 3)
    # A channel the NNLS put at zero would make the whitening blow up: floor at a tenth of the median.
    out = []
    for s in (np.array(sg), np.array(sa)):
        out.append(np.maximum(s, 0.1 * np.median(s)))
    return out[0], out[1]


def fdir_fusion(
    streams: dict[str, ImuSamples],
    calibs: dict[str, ImuCalibration],
    fusion_config=None,
    config: FdirConfig | None = None,
    *,
    names: Sequence[str] | None = None,
    noise: str = "residual",
) -> FdirFusion:
    """:func:`vimu.fusion.virtual.virtual_imu`, then FDIR on the same corrected, aligned members,
    then the output re-fused without each isolated IMU's sensor from its detection epoch on."""
    from vimu.fusion.timealign import nominal_period_ns
    from vimu.fusion.virtual import FusionConfig, virtual_imu

    fusion_config = fusion_config or FusionConfig()
    result = virtual_imu(streams, calibs, fusion_config, names=names)
    s = result.summary
    biases = [
        None if r.gyro_bias is None else (np.array(r.gyro_bias), np.array(r.accel_bias)) for r in s.imus
    ]
    gaps = [fusion_config.max_gap_periods * nominal_period_ns(streams[n].t_ns) for n in s.names]
    stacks = aligned_stacks(streams, calibs, s.names, result.samples.t_ns, gaps, biases)
    sg, sa = member_sigmas(s, calibs, noise)
    cfg = config or FdirConfig()
    margin = cfg.residual_margin if noise == "residual" else 1.0
    fd = run_fdir(result.array, stacks, sg * margin, sa * margin, cfg)
    segs = segments(result.array, fd, stacks.t_ns, 1.0 / margin)
    if fd.events:
        rate = stacks.rate_hz
        gap = int(round(cfg.window_s * rate)) + cfg.persistence[1]
        span = max(1, int(round(cfg.baseline_s * rate)))
        smp = result.samples
        omega, accel, offsets = continuous_refuse(result.array, stacks, fd, smp.gyro, smp.accel, gap, span)
        for seg, (og, oa) in zip(segs[1:], offsets, strict=True):
            seg.gyro_offset, seg.accel_offset = og.tolist(), oa.tolist()
        k = min(e.epoch for e in fd.events)
        keep = np.isfinite(omega[k:]).all(axis=1) & np.isfinite(accel[k:]).all(axis=1)
        t = np.concatenate([smp.t_ns[:k], smp.t_ns[k:][keep]])
        g = np.concatenate([smp.gyro[:k], omega[k:][keep]])
        a = np.concatenate([smp.accel[:k], accel[k:][keep]])
        result.samples = ImuSamples(t, g, a, frame=smp.frame, name=smp.name)
        if result.alpha is not None:
            result.alpha = np.concatenate([result.alpha[:k], np.full((int(keep.sum()), 3), np.nan)])
        result.n_used = np.concatenate([result.n_used[:k], result.n_used[k:][keep]])
    return FdirFusion(result, fd, stacks, segs, noise, margin)


def glr_scores(
    array: ImuArray, stacks: Stacks, sigma: np.ndarray, sensor: str, config: FdirConfig
) -> np.ndarray:
    """(m, N) each IMU's bias GLR score over the sliding window, for the full array (for plots)."""
    rate = stacks.rate_hz
    L = max(1, int(round(config.window_s * rate)))
    Bn = max(1, int(round(config.baseline_s * rate)))
    Bmin = max(1, int(round(config.min_baseline_s * rate)))
    scale = np.sqrt(stacks.var_factor)[:, None] * config.noise_inflation
    model = parity_model(array, sensor, np.asarray(sigma) * scale)
    th = Thresholds(L, model.dof, 1.0, 0.5)  # only the sums are used
    everyone = np.ones(len(array), dtype=bool)
    out = np.full((stacks.t_ns.shape[0], len(array)), np.nan)
    for lo in range(0, stacks.t_ns.shape[0], CHUNK_EPOCHS):
        a = max(0, lo - L - Bn)
        hi = min(stacks.t_ns.shape[0], lo + CHUNK_EPOCHS)
        p, ok = _parity(model, array, everyone, stacks, a, hi, everyone)
        st = statistic(model, th, p, ok, Bn, Bmin, adaptive=config.adaptive)
        z = st.z[lo - a :]
        out[lo:hi] = (
            np.sum(np.einsum("ide,ke->kid", model.proj, z) ** 2, axis=2)
            / np.maximum(st.count[lo - a :], 1)[:, None]
        )
    return out


def detectability(
    array: ImuArray, sigma_gyro: np.ndarray, sigma_accel: np.ndarray, config: FdirConfig, rate_hz: float
) -> dict:
    """Per sensor: parity dof, threshold, per-sample parity σ, minimum detectable bias and isolability,
    each (N, 3) per IMU and axis (IMU frame); sigmas (N,) or (N, 3) per-sample (rad/s, m/s²)."""
    L = max(1, int(round(config.window_s * rate_hz)))
    out = {"rate_hz": rate_hz, "window_epochs": L, "far_per_hour": config.far_per_hour, "pd": config.pd}
    for sensor, sig in (("gyro", sigma_gyro), ("accel", sigma_accel)):
        try:
            model = parity_model(array, sensor, sig)
        except VimuError as err:
            out[sensor] = {"dof": 0, "note": err.message}
            continue
        th = Thresholds.make(
            config.far_per_hour, rate_hz, L, model.dof, config.tests, config.persistence, model
        )
        test = "chi2" if config.tests == "chi2" else "bias"
        out[sensor] = {
            "dof": model.dof,
            "test": test,
            "threshold": th.full if test == "chi2" else th.bias,
            "parity_sigma": model.parity_sigma().tolist(),
            "mdb": minimum_detectable_bias(model, th, config.pd, test).tolist(),
            "isolability": model.isolability().tolist(),
        }
    return out
