"""The virtual IMU: corrected, time-aligned member IMUs fused epoch by epoch (vectorized).

Pipeline of :func:`virtual_imu` (each step reported in :class:`FusionSummary`):

1. clean stamps (duplicates dropped, small backwards steps sorted in) unless the reader did;
2. invert each IMU's Kalibr model (:func:`vimu.fusion.correction.correct`);
3. shift each IMU's clock by its ``time_offset``;
4. optionally remove static biases from a stationary window (given, or ``"auto"``-detected);
5. resample every IMU onto one clock — the reference IMU's stamps (for ``centroid``: the first
   IMU's), or a uniform rate — never bridging a gap longer than ``max_gap_periods`` periods;
6. fuse: epochs where some IMUs are in a gap use the IMUs that have data (their reduced
   geometry); epochs with fewer than ``min_imus`` (or an unobservable reduced geometry) are left
   out. Nothing is invented: every such epoch is counted.
7. estimate each IMU's white noise from the least-squares residuals, which on a rigid body hold
   only sensor noise: ``E[r rᵀ] = (I − P) Σ (I − P)`` with P the fit's hat matrix (from the
   first ``RESIDUAL_MAX_EPOCHS`` epochs with every IMU: ample for a variance, bounded memory).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import nnls

from vimu.core.constants import GRAVITY
from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration, ImuSamples, StampCleaning
from vimu.fusion import DEFAULT_MAX_GAP_PERIODS, DEFAULT_RANK_TOL
from vimu.fusion.array import CENTROID, FusionMaps, ImuArray, build_array, quadratic_rates
from vimu.fusion.correction import StaticWindow, correct, detect_static_window, static_biases
from vimu.fusion.timealign import cleaned, nominal_period_ns, resample, shift_clock, uniform_clock

RESIDUAL_HIGHPASS_S = 1.0  # residual detrending window: removes bias and slow calibration errors
RESIDUAL_MAX_EPOCHS = 2**18  # noise is estimated from the first epochs with every IMU, at most this many


@dataclass(frozen=True)
class FusionConfig:
    """How to build the virtual IMU.

    reference: ``"centroid"`` or a member IMU's name (defines the virtual frame).
    rate_hz: output rate; ``None`` → the reference IMU's own stamps.
    max_gap_periods: interpolation never bridges a gap longer than this many nominal periods.
    min_imus: fewest IMUs an epoch may be fused from.
    rank_tol: relative singular-value tolerance for Y (see :mod:`vimu.fusion.array`).
    weighted: weight IMUs by their calibration noise densities (else equal weights).
    static_window: ``None`` (keep biases), ``"auto"`` (detect), or a :class:`StaticWindow`.
    """

    reference: str = CENTROID
    rate_hz: float | None = None
    max_gap_periods: float = DEFAULT_MAX_GAP_PERIODS
    min_imus: int = 2
    rank_tol: float = DEFAULT_RANK_TOL
    weighted: bool = False
    static_window: StaticWindow | str | None = None


@dataclass
class ImuReport:
    """What happened to one member IMU. Sigmas are per sample at its native rate."""

    name: str
    cleaning: StampCleaning
    period_ms: float
    time_offset_s: float
    gaps: int  # intervals between samples longer than the gap limit
    gap_total_s: float
    epochs_missing: int  # output epochs this IMU could not contribute to
    gyro_bias: list[float] | None = None  # rad/s, IMU frame, removed
    accel_bias: list[float] | None = None  # m/s², IMU frame, removed
    gyro_sigma: list[float] | None = None  # rad/s per axis, from the fit residuals
    accel_sigma: list[float] | None = None  # m/s² per axis, from the fit residuals
    gyro_density: list[float] | None = None  # rad/√s = sigma/√rate
    accel_density: list[float] | None = None  # m/s/√s

    def sigma_at_bound(self) -> list[str]:
        """Axes whose residual sigma is exactly 0: the non-negative least squares stopped at its
        bound σ² ≥ 0, so the noise there is not resolved (not measured as zero)."""
        return [
            f"{sensor} {'xyz'[k]}"
            for sensor, sigma in (("gyro", self.gyro_sigma), ("accel", self.accel_sigma))
            if sigma is not None
            for k, v in enumerate(sigma)
            if v == 0.0
        ]


@dataclass
class FusionSummary:
    """The run summary ``vimu fuse`` prints and writes."""

    names: list[str]
    reference: str
    clock: str
    t_start_ns: int
    t_stop_ns: int
    epochs_total: int
    epochs_written: int
    epochs_reduced: int  # fused from fewer than all IMUs
    epochs_dropped: int  # fewer than min_imus, or unobservable reduced geometry
    max_gap_ms: float
    rank_tol: float
    singular_values_Y: list[float]
    rank_Y: int
    unobservable_alpha_axes: list[list[float]]
    gain_gyro: list[float]  # virtual sigma per axis for unit per-IMU sigma
    gain_accel: list[float]
    static_window_s: list[float] | None
    imus: list[ImuReport] = field(default_factory=list)
    virtual_gyro_sigma: list[float] | None = None  # from residual-estimated per-IMU noise
    virtual_accel_sigma: list[float] | None = None
    residual_epochs: int = 0

    def to_dict(self) -> dict:
        """Numbers and lists only (the cleaning's sample index is left out: it is the raw order)."""
        doc = asdict(self)
        for rep, entry in zip(self.imus, doc["imus"], strict=True):
            c = rep.cleaning
            entry["cleaning"] = {
                "n_raw": int(c.n_raw),
                "n_duplicates": int(c.n_duplicates),
                "n_reordered": int(c.n_reordered),
                "max_backstep_ns": int(c.max_backstep_ns),
            }
            entry["sigma_at_bound"] = rep.sigma_at_bound()
        return doc


@dataclass
class FusionResult:
    """samples: the virtual IMU (frame ``virtual``; rad/s, m/s² specific force; t on the output clock).

    alpha: (n, 3) rad/s² angular acceleration in the virtual frame where the geometry observes it
    (NaN elsewhere), or ``None`` when Y is rank-deficient. n_used: (n,) IMUs fused per epoch.
    """

    samples: ImuSamples
    alpha: np.ndarray | None
    n_used: np.ndarray
    array: ImuArray
    maps: FusionMaps
    summary: FusionSummary


def fuse_stacked(
    array: ImuArray, gyro: np.ndarray, accel: np.ndarray, maps: FusionMaps | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Fuse synchronous, corrected measurements: the paper's eqs. 6–9, vectorized over epochs.

    gyro, accel: (n, N, 3) each IMU's rate (rad/s) and specific force (m/s²) in its own frame.
    Epoch-major, unlike :func:`virtual_imu`'s per-IMU (N, n, 3) stacks: each epoch's row is then
    one contiguous (3N,) vector in the maps' column order, so the fusion is one matrix product per
    map without copying (``virtual_imu`` resamples IMU by IMU, so it fuses block by block instead).
    Returns (ω (n, 3) rad/s, a (n, 3) m/s², α (n, 3) rad/s² or None), all in the virtual frame.
    """
    maps = maps or array.maps()
    n = gyro.shape[0]
    omega = _apply(maps.gyro, gyro.reshape(n, -1))
    a_m = accel.reshape(n, -1)
    q = quadratic_rates(omega)  # T(a_m − Q q) = T a_m − (TQ) q: no per-IMU centripetal terms
    accel_v = _apply(maps.accel, a_m) - _apply(maps.accel_q, q)
    alpha = None if maps.alpha is None else _apply(maps.alpha, a_m) - _apply(maps.alpha_q, q)
    return omega, accel_v, alpha


def _fuse_per_imu(
    array: ImuArray, maps: FusionMaps, gyro: list[np.ndarray], accel: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`fuse_stacked` for per-IMU (n, 3) arrays: the maps applied block by block, so the
    measurements never need interleaving into (n, 3N)."""

    def mapped(M: np.ndarray, xs: list[np.ndarray]) -> np.ndarray:
        out = _apply(M[:, 0:3], xs[0])
        for i in range(1, len(xs)):
            out += _apply(M[:, 3 * i : 3 * i + 3], xs[i])
        return out

    omega = mapped(maps.gyro, gyro)
    q = quadratic_rates(omega)
    accel_v = mapped(maps.accel, accel) - _apply(maps.accel_q, q)
    alpha = None if maps.alpha is None else mapped(maps.alpha, accel) - _apply(maps.alpha_q, q)
    return omega, accel_v, alpha


def _apply(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Rows of ``x`` (n, k) mapped by ``M`` (3, k). ``(M @ xᵀ)ᵀ``: OpenBLAS is several times faster
    for this wide-times-thin shape than for ``x @ Mᵀ``."""
    return (M @ x.T).T


def _gaps(t_ns: np.ndarray, limit_ns: float) -> tuple[int, float]:
    steps = np.diff(t_ns)
    big = steps > limit_ns
    return int(big.sum()), float(steps[big].sum() * 1e-9)


def _static_biases(streams: list[ImuSamples], array: ImuArray, window: StaticWindow) -> list[tuple]:
    """Per-IMU biases with the accelerometers made to agree on one gravity vector (virtual frame)."""
    means = []
    for s in streams:
        sel = (s.t_ns >= window.start_ns) & (s.t_ns <= window.stop_ns)
        if sel.sum() < 10:
            raise VimuError("too few samples in the static window", source=s.name, field="static_window")
        means.append(s.accel[sel].mean(axis=0))
    # At rest every IMU reads the same specific force rotated into its frame (no lever-arm terms).
    f_virtual = np.mean([R.T @ m for R, m in zip(array.R_imu_virtual, means, strict=True)], axis=0)
    g_virtual = GRAVITY * f_virtual / np.linalg.norm(f_virtual)
    return [
        static_biases(s, window, R @ g_virtual) for s, R in zip(streams, array.R_imu_virtual, strict=True)
    ]


def _residual_noise(
    hat: np.ndarray, stacked: np.ndarray, var_factor: np.ndarray, window: int
) -> np.ndarray | None:
    """Per-channel white-noise variances (3N,) from fit residuals.

    hat: (3N, 3N) the fit's hat matrix; stacked: (k, 3N) measurements at epochs where all IMUs
    were used; var_factor: (k, N) interpolation variance factors. Residuals are detrended with a
    moving average (bias, slow calibration errors), then ``E[r rᵀ] = (I−P) diag(c̄ s) (I−P)`` is solved
    for s ≥ 0 by NNLS (all covariance entries).
    """
    k = stacked.shape[0]
    if k < 4 * window:
        return None
    r = stacked - _apply(hat, stacked)
    c = np.cumsum(np.vstack([np.zeros(r.shape[1]), r]), axis=0)
    trend = (c[window:] - c[:-window]) / window
    half = window // 2
    r = r[half : half + trend.shape[0]] - trend
    # Use every entry of the residual covariance, not only its diagonal: better conditioned.
    C = r.T @ r / r.shape[0]
    mean_c = np.repeat(np.nanmean(var_factor, axis=0), 3)
    Q = np.eye(hat.shape[0]) - hat
    iu = np.triu_indices(hat.shape[0])
    H = np.einsum("kj,lj->klj", Q, Q)[iu] * mean_c[None, :]
    s, _ = nnls(H, C[iu])
    return s


def _check_names(
    streams: Mapping[str, ImuSamples], calibs: Mapping[str, ImuCalibration], names: list[str]
) -> None:
    if len(names) < 2:
        raise VimuError(f"fusion needs at least 2 IMUs, got {len(names)}", field="imus")
    missing = [n for n in names if n not in calibs]
    if missing:
        raise VimuError(
            f"no calibration entry for IMU '{missing[0]}'; the calibration has {', '.join(calibs)}",
            source="calibration",
            field=missing[0],
        )
    absent = [n for n in names if n not in streams]
    if absent:
        raise VimuError(f"no samples for IMU '{absent[0]}'", field=absent[0])


def _prepare(stream: ImuSamples, calib: ImuCalibration) -> ImuSamples:
    """Steps 1–3: stamps cleaned (unless the reader did), Kalibr model inverted, clock shifted."""
    s = stream if stream.cleaning is not None else cleaned(stream)
    return shift_clock(correct(s, calib), calib.time_offset_s)


def _remove_static_biases(
    prepared: list[ImuSamples], array: ImuArray, names: list[str], window: StaticWindow | str | None
) -> tuple[StaticWindow | None, list[tuple] | None]:
    """Step 4, in place: the window used (detected for ``"auto"``) and each IMU's (gyro, accel) bias."""
    if window == "auto":
        window = detect_static_window(prepared[0])
        if window is None:
            raise VimuError(
                "no stationary interval of 1 s found for bias estimation; name one or omit it",
                source=names[0],
                field="static_window",
            )
    if not isinstance(window, StaticWindow):
        return None, None
    biases = _static_biases(prepared, array, window)
    for s, (bg, ba) in zip(prepared, biases, strict=True):
        s.gyro = s.gyro - bg
        s.accel = s.accel - ba
    return window, biases


@dataclass
class _Resampled:
    """Step 5: every IMU on one clock (m,) ns. G, A: (N, m, 3) rad/s and m/s², per-IMU contiguous;
    valid: (N, m) where an IMU has data; var_factor: (N, m) interpolation variance factors."""

    clock: np.ndarray
    clock_name: str
    G: np.ndarray
    A: np.ndarray
    valid: np.ndarray
    var_factor: np.ndarray


def _resample_all(
    prepared: list[ImuSamples], names: list[str], config: FusionConfig, max_gap: list[float]
) -> _Resampled:
    ref_index = 0 if config.reference == CENTROID else names.index(config.reference)
    if config.rate_hz is None:
        clock = prepared[ref_index].t_ns
        clock_name = f"stamps of {names[ref_index]}"
    else:
        clock = uniform_clock(prepared, config.rate_hz)
        clock_name = f"uniform {config.rate_hz:g} Hz"
    m, n_imu = clock.shape[0], len(names)
    G = np.empty((n_imu, m, 3))
    A = np.empty((n_imu, m, 3))
    valid = np.empty((n_imu, m), dtype=bool)
    var_factor = np.empty((n_imu, m))
    for i, (s, g) in enumerate(zip(prepared, max_gap, strict=True)):
        r = resample(s, clock, int(g), out=(G[i], A[i]))
        valid[i], var_factor[i] = r.valid, r.weight_var
    return _Resampled(clock, clock_name, G, A, valid, var_factor)


def _weights(calibs: Mapping[str, ImuCalibration], names: list[str], weighted: bool) -> dict:
    """Per-IMU white-noise sigmas (N,) for weighted fusion, or None each (equal weights)."""
    if not weighted:
        return {"gyro_sigma": None, "accel_sigma": None}
    if any(calibs[n].noise is None for n in names):
        raise VimuError("weighted fusion needs noise densities for every IMU", source="calibration")
    return {
        "gyro_sigma": np.array([calibs[n].noise.gyro_white for n in names]),
        "accel_sigma": np.array([calibs[n].noise.accel_white for n in names]),
    }


def _fuse_epochs(
    array: ImuArray, r: _Resampled, weights: dict, min_imus: int, with_alpha: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Step 6: (ω (m, 3), a (m, 3), α (m, 3) or None, used (m,)); NaN where an epoch is left out."""
    n_imu, m = r.valid.shape
    omega = np.full((m, 3), np.nan)
    accel = np.full((m, 3), np.nan)
    alpha = np.full((m, 3), np.nan) if with_alpha else None
    # Epochs grouped by which IMUs have data there (one bit per IMU); nearly all use every IMU.
    codes = np.zeros(m, dtype=np.int64)
    for i in range(n_imu):
        codes |= r.valid[i].astype(np.int64) << i
    every = (1 << n_imu) - 1
    used = np.zeros(m, dtype=bool)
    for code in np.unique(codes):
        pattern = (int(code) >> np.arange(n_imu)) & 1 == 1
        if pattern.sum() < min_imus:
            continue
        sub = array if code == every else array.subset(pattern)
        sub_w = {k: None if v is None else v[pattern] for k, v in weights.items()}
        try:
            maps = sub.maps(**sub_w)
        except VimuError:
            continue  # this reduced geometry cannot observe the specific force: epochs left out
        rows = np.flatnonzero(codes == code)
        members = np.flatnonzero(pattern)
        if code == every:  # nearly all epochs: fuse the whole stacks in place (no gathers), keep these rows
            w, a, al = _fuse_per_imu(sub, maps, list(r.G), list(r.A))
            w, a, al = w[rows], a[rows], None if al is None else al[rows]
        else:
            w, a, al = _fuse_per_imu(
                sub, maps, [r.G[i][rows] for i in members], [r.A[i][rows] for i in members]
            )
        omega[rows], accel[rows], used[rows] = w, a, True
        if alpha is not None and al is not None:
            alpha[rows] = al
    return omega, accel, alpha, used


def _member_noise(
    array: ImuArray, maps_w: FusionMaps, r: _Resampled, omega: np.ndarray, used: np.ndarray
) -> tuple[np.ndarray | None, np.ndarray | None, int]:
    """Step 7: per-channel white-noise variances (3N,) of gyro and accel from the fit residuals
    (None when too few epochs), and how many epochs they come from."""
    full = np.flatnonzero(used & r.valid.all(axis=0))[:RESIDUAL_MAX_EPOCHS]
    hp = max(8, int(RESIDUAL_HIGHPASS_S * 1e9 / np.median(np.diff(r.clock))))
    stacked_g = r.G[:, full].transpose(1, 0, 2).reshape(full.size, -1)  # (k, 3N)
    a_rigid = r.A[:, full].transpose(1, 0, 2).reshape(full.size, -1) - _apply(
        array.Q, quadratic_rates(omega[full])
    )
    s_g = _residual_noise(maps_w.gyro_hat, stacked_g, r.var_factor[:, full].T, hp)
    s_a = _residual_noise(maps_w.accel_hat, a_rigid, r.var_factor[:, full].T, hp)
    return s_g, s_a, int(full.size)


def _imu_report(
    name: str,
    s: ImuSamples,
    calib: ImuCalibration,
    period_ns: float,
    max_gap_ns: float,
    valid: np.ndarray,
    bias: tuple | None,
    s_g: np.ndarray | None,
    s_a: np.ndarray | None,
) -> ImuReport:
    """What happened to one IMU; s_g, s_a: its three residual variances per sensor, or None."""
    gaps, gap_s = _gaps(s.t_ns, max_gap_ns)
    rep = ImuReport(
        name=name,
        cleaning=s.cleaning,
        period_ms=period_ns / 1e6,
        time_offset_s=calib.time_offset_s,
        gaps=gaps,
        gap_total_s=gap_s,
        epochs_missing=int((~valid).sum()),
    )
    if bias is not None:
        rep.gyro_bias, rep.accel_bias = bias[0].tolist(), bias[1].tolist()
    root = np.sqrt(1e9 / period_ns)
    if s_g is not None:
        rep.gyro_sigma = np.sqrt(s_g).tolist()
        rep.gyro_density = (np.sqrt(s_g) / root).tolist()
    if s_a is not None:
        rep.accel_sigma = np.sqrt(s_a).tolist()
        rep.accel_density = (np.sqrt(s_a) / root).tolist()
    return rep


def virtual_imu(
    streams: Mapping[str, ImuSamples],
    calibs: Mapping[str, ImuCalibration],
    config: FusionConfig | None = None,
    *,
    names: Sequence[str] | None = None,
) -> FusionResult:
    """Fuse raw member streams (each in its IMU's own frame, as recorded) into the virtual IMU.

    streams: raw samples keyed by IMU name; calibs: Kalibr calibrations keyed by name;
    names: which IMUs to use and in what order (default: all streams, in the given order).
    The steps are the module docstring's.
    """
    config = config or FusionConfig()
    names = list(names or streams.keys())
    _check_names(streams, calibs, names)
    array = build_array([calibs[n] for n in names], config.reference, rank_tol=config.rank_tol)
    maps_full = array.check_observability(array.maps())

    prepared = [_prepare(streams[n], calibs[n]) for n in names]  # 1–3
    periods = [nominal_period_ns(s.t_ns) for s in prepared]
    window, biases = _remove_static_biases(prepared, array, names, config.static_window)  # 4
    max_gap = [config.max_gap_periods * p for p in periods]
    r = _resample_all(prepared, names, config, max_gap)  # 5
    weights = _weights(calibs, names, config.weighted)
    omega, accel, alpha, used = _fuse_epochs(
        array, r, weights, config.min_imus, maps_full.alpha is not None
    )  # 6
    maps_w = array.maps(**weights)
    s_g, s_a, residual_epochs = _member_noise(array, maps_w, r, omega, used)  # 7

    reports = [
        _imu_report(
            n,
            s,
            calibs[n],
            periods[i],
            max_gap[i],
            r.valid[i],
            None if biases is None else biases[i],
            None if s_g is None else s_g[3 * i : 3 * i + 3],
            None if s_a is None else s_a[3 * i : 3 * i + 3],
        )
        for i, (n, s) in enumerate(zip(names, prepared, strict=True))
    ]
    clock = r.clock
    gains = array.gains()
    summary = FusionSummary(
        names=names,
        reference=config.reference,
        clock=r.clock_name,
        t_start_ns=int(clock[used][0]) if used.any() else 0,
        t_stop_ns=int(clock[used][-1]) if used.any() else 0,
        epochs_total=clock.shape[0],
        epochs_written=int(used.sum()),
        epochs_reduced=int((used & ~r.valid.all(axis=0)).sum()),
        epochs_dropped=int((~used).sum()),
        max_gap_ms=float(max(max_gap) / 1e6),
        rank_tol=config.rank_tol,
        singular_values_Y=maps_full.singular_values.tolist(),
        rank_Y=maps_full.rank,
        unobservable_alpha_axes=maps_full.unobservable_axes.tolist(),
        gain_gyro=gains["gyro"].tolist(),
        gain_accel=gains["accel"].tolist(),
        static_window_s=None if window is None else [window.start_ns * 1e-9, window.stop_ns * 1e-9],
        imus=reports,
        residual_epochs=residual_epochs,
    )
    if s_g is not None:
        summary.virtual_gyro_sigma = np.sqrt(np.diag(array.covariance(np.sqrt(s_g), "gyro", maps_w))).tolist()
    if s_a is not None:
        summary.virtual_accel_sigma = np.sqrt(
            np.diag(array.covariance(np.sqrt(s_a), "accel", maps_w))
        ).tolist()
    n_used = r.valid.sum(axis=0)
    out = ImuSamples(clock[used], omega[used], accel[used], frame="virtual", name="virtual")
    return FusionResult(out, None if alpha is None else alpha[used], n_used[used], array, maps_full, summary)
