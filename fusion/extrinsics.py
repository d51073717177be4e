"""Ground truth ↔ IMU: clock offset and rotation from angular velocities.

Sign convention (CONVENTIONS: time): ``t_imu = t_gt + offset_gt_imu_s``. An IMU whose stamps
run 2.5 s ahead of the ground-truth clock has ``offset_gt_imu_s = +2.5``.

Method:

1. The ground-truth body rate ``ω_gt`` (frame: the ground truth's body, e.g. Tango ``device``)
   comes from consecutive orientations (``vimu.fusion.kinematics``); intervals longer than
   ``max_gap_s`` (tracking dropouts) are not used. Both ``ω_gt`` and the gyro ``ω_imu`` are put
   on one uniform lattice, low-passed (zero phase) at ``lowpass_hz``, and every epoch near a gap
   is masked.
2. Coarse offset: the normalized (Pearson) cross-correlation of the angular *speeds* |ω|
   (frame-free) over every lag within ±``max_offset_s``, each lag using only the epochs both
   streams cover, then a parabola through the peak.
3. Refinement: the rotation-invariant vector correlation ``tr(R̂ᵀB)/(‖ω_gt‖‖ω_imu‖)`` is
   maximised over offsets within ±2 lattice periods of the coarse peak (sub-sample, parabolic).
4. Rotation: Wahba's problem on the time-aligned, mean-removed (bias-free) rates solved by SVD,
   ``ω_imu ≈ s R_imu_gt ω_gt + b``, with one pass of outlier rejection (tracking glitches).

Quality figures: the correlation peaks, the residual angle RMS between ``ω_imu − b`` and
``s R ω_gt`` on turning epochs, the excitation singular values (a ground robot turns mostly
about one axis: the rotation about the weakly excited axes is the uncertain part) and a 1-σ
rotation uncertainty per axis from the residuals and the excitation.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory
from vimu.core.types import ImuSamples
from vimu.fusion.kinematics import angular_velocity_body, lowpass, resample_linear, uniform_grid

# Epochs where the ground truth turns faster than this count as "turning" (speed ratio, residual
# angle); if they add up to less than a second, the fastest 10 % of epochs are used instead.
TURNING_RAD_S = 0.3


@dataclass(frozen=True)
class GtImuAlignment:
    """Clock offset and rotation between a ground-truth body frame and an IMU.

    offset_gt_imu_s: s, ``t_imu = t_gt + offset_gt_imu_s``; offset_coarse_s: the speed-correlation
        estimate before refinement.
    speed_correlation: Pearson correlation of |ω| at the coarse peak (1 = identical shape).
    vector_correlation: rotation-invariant vector correlation at the refined offset.
    R_imu_gt: (3, 3) rotation gt body → IMU (``ω_imu = R_imu_gt ω_gt``); q_imu_gt_xyzw its quaternion.
    rotation_angle_deg: the rotation's angle, deg.
    gyro_scale: least-squares scale ``s``; speed_ratio_turning: Σ|ω_imu| / Σ|ω_gt| over turning
        epochs (≈ 1 for a calibrated gyro).
    gyro_bias: (3,) rad/s in the IMU frame.
    residual_rms_deg: RMS angle between ``ω_imu − b`` and ``s R ω_gt`` on turning epochs, deg;
    residual_rms_rad_s: RMS vector residual, rad/s.
    excitation_rad_s: (3,) singular values of the mean-removed ``ω_gt`` (RMS rate per principal
        axis), rad/s; excitation_condition: largest / smallest.
    rotation_sigma_deg: (3,) 1-σ rotation uncertainty about the excitation's principal axes
        (strongest first), deg, from the residual noise and the effective sample count.
    samples_used, outliers_rejected: lattice epochs in the rotation fit / dropped as outliers.
    overlap_s: the span both streams cover at the final offset, s.
    gt_frame, imu_frame: names of the two frames.
    lag_s, lag_correlation: the speed correlation over the admissible offsets (for plots).
    """

    offset_gt_imu_s: float
    offset_coarse_s: float
    speed_correlation: float
    vector_correlation: float
    R_imu_gt: np.ndarray
    q_imu_gt_xyzw: np.ndarray
    rotation_angle_deg: float
    gyro_scale: float
    speed_ratio_turning: float
    gyro_bias: np.ndarray
    residual_rms_deg: float
    residual_rms_rad_s: float
    excitation_rad_s: np.ndarray
    excitation_condition: float
    rotation_sigma_deg: np.ndarray
    samples_used: int
    outliers_rejected: int
    overlap_s: float
    gt_frame: str
    imu_frame: str
    lag_s: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    lag_correlation: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def to_dict(self) -> dict:
        """Plain Python types, keys named with their units and conventions (for YAML/JSON)."""
        out = {}
        for key, value in asdict(self).items():
            if key in ("lag_s", "lag_correlation"):
                continue  # curves for plots, not results
            out[key] = value.tolist() if isinstance(value, np.ndarray) else value
        out["convention"] = "t_imu = t_gt + offset_gt_imu_s; omega_imu = R_imu_gt @ omega_gt"
        return out


@dataclass
class _Lattice:
    """A signal on the common lattice ``t0 + i·period``: values (m, 3) and validity (m,)."""

    values: np.ndarray
    valid: np.ndarray


def _erode(mask: np.ndarray, margin: int) -> np.ndarray:
    """``mask`` with every run shortened by ``margin`` samples at both ends (filter edge effects)."""
    if margin <= 0:
        return mask
    bad = (~mask).astype(np.int64)
    window = np.ones(2 * margin + 1, dtype=np.int64)
    return np.convolve(bad, window, mode="same") == 0


def _to_lattice(
    t_ns: np.ndarray,
    values: np.ndarray,
    lattice: np.ndarray,
    rate_hz: float,
    lowpass_hz: float,
    max_gap_ns: int,
) -> _Lattice:
    inside = (lattice >= t_ns[0]) & (lattice <= t_ns[-1])
    valid = ~np.isnan(resample_linear(t_ns, values[:, 0], lattice, max_gap_ns=max_gap_ns))
    # Interpolate everywhere (no NaN for the filter), filter, then mask what was never data.
    filled = resample_linear(t_ns, values, np.clip(lattice, t_ns[0], t_ns[-1]))
    filled[~inside] = 0.0
    filtered = lowpass(filled, rate_hz, lowpass_hz)
    margin = int(np.ceil(2.0 * rate_hz / lowpass_hz))
    return _Lattice(filtered, _erode(valid & inside, margin))


def _masked_pearson(x: np.ndarray, mx: np.ndarray, y: np.ndarray, my: np.ndarray):
    """Pearson correlation r[k] of pairs (x_i, y_{i+k}) over epochs valid in both, all lags k.

    Returns (lags, r, n_pairs). Six FFT correlations instead of a loop over lags.
    """
    fx, fy = mx.astype(float), my.astype(float)
    x, y = np.where(mx, x, 0.0), np.where(my, y, 0.0)

    # Imported here: scipy.signal takes ~0.6 s to load, which every process importing this
    # module (each command, each sweep run) would pay for a step few of them take.
    from scipy.signal import correlate, correlation_lags

    def c(a, b):  # Σ_i b_i a_{i+k}
        return correlate(a, b, mode="full", method="fft")

    n = np.rint(c(fy, fx))
    sx, sy = c(fy, x), c(y, fx)
    sxx, syy, sxy = c(fy, x * x), c(y * y, fx), c(y, x)
    lags = correlation_lags(y.size, x.size, mode="full")
    with np.errstate(invalid="ignore", divide="ignore"):
        num = n * sxy - sx * sy
        den = np.sqrt(np.maximum(n * sxx - sx**2, 0.0) * np.maximum(n * syy - sy**2, 0.0))
        r = np.where(den > 0, num / den, np.nan)
    return lags, r, n


def _parabola_peak(y_m: float, y_0: float, y_p: float) -> float:
    """Sub-sample position (−0.5..0.5) of the extremum through three equally spaced points."""
    denom = y_m - 2.0 * y_0 + y_p
    if not np.isfinite(denom) or denom >= 0:
        return 0.0
    return float(np.clip(0.5 * (y_m - y_p) / denom, -0.5, 0.5))


def _wahba(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, float, float]:
    """R minimising Σ‖b − s R a‖² for mean-removed (n, 3) a, b (SVD, proper rotation).

    Returns (R, fit, s) with fit = tr(Rᵀ Σ b aᵀ) and the least-squares scale s = fit / Σ‖a‖².
    """
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.array([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt))])
    R = U @ np.diag(d) @ Vt
    fit = float(np.sum(S * d))
    aa = float(np.sum(a**2))
    return R, fit, fit / aa if aa > 0 else float("nan")


def _gt_rates(gt: PoseTrajectory, max_gap_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(t (k,) ns, ω (k, 3) rad/s in the gt body): angular velocity between poses, except across
    dropouts (an interval longer than ``max_gap_ns`` is not a rate)."""
    t_mid, w_gt = angular_velocity_body(gt.t_ns, gt.q_world_body_xyzw)
    short = np.diff(gt.t_ns) <= max_gap_ns
    t_mid, w_gt = t_mid[short], w_gt[short]
    if t_mid.size < 2:
        raise VimuError("ground truth has no two poses closer than max_gap_s", source=gt.source or gt.body)
    return t_mid, w_gt


def _check_spans(
    gt_span: tuple[int, int], imu_span: tuple[int, int], max_offset_s: float, source: str
) -> None:
    max_off_ns = int(max_offset_s * 1e9)
    best_overlap = min(gt_span[1] + max_off_ns, imu_span[1]) - max(gt_span[0] - max_off_ns, imu_span[0])
    if best_overlap <= 0:
        raise VimuError(
            f"ground truth [{gt_span[0] / 1e9:.3f}, {gt_span[1] / 1e9:.3f}] s and IMU "
            f"[{imu_span[0] / 1e9:.3f}, {imu_span[1] / 1e9:.3f}] s never overlap, even shifted by "
            f"±{max_offset_s:g} s (raise max_offset_s if the clocks differ more)",
            source=source,
            field="t",
        )


@dataclass
class _Coarse:
    """The speed-correlation peak: offset (ns), its correlation, and the admissible lags' curve."""

    offset_ns: float
    peak: float
    lags: np.ndarray
    r: np.ndarray
    admissible: np.ndarray


def _coarse_offset(
    A: _Lattice, B: _Lattice, rate_hz: float, max_offset_s: float, min_overlap_s: float, source: str
) -> _Coarse:
    """Step 1: the lag that best correlates the angular speeds (sub-sample by a parabola)."""
    lags, r, n = _masked_pearson(
        np.linalg.norm(A.values, axis=1), A.valid, np.linalg.norm(B.values, axis=1), B.valid
    )
    admissible = (np.abs(lags) <= max_offset_s * rate_hz) & (n >= min_overlap_s * rate_hz) & np.isfinite(r)
    if not admissible.any():
        raise VimuError(
            f"ground truth and IMU overlap less than {min_overlap_s:g} s at every offset within "
            f"±{max_offset_s:g} s (gaps included)",
            source=source,
            field="t",
        )
    k = int(np.argmax(np.where(admissible, r, -np.inf)))
    frac = 0.0
    if 0 < k < r.size - 1 and admissible[k - 1] and admissible[k + 1]:
        frac = _parabola_peak(r[k - 1], r[k], r[k + 1])
    return _Coarse((lags[k] + frac) * (1e9 / rate_hz), float(r[k]), lags, r, admissible)


class _Shifted:
    """The IMU's lattice signal shifted by a fractional offset, scored against the ground truth."""

    def __init__(self, A: _Lattice, B: _Lattice, lattice: np.ndarray, period_ns: float, min_pairs: float):
        self.A, self.B, self.period_ns, self.min_pairs = A, B, period_ns, min_pairs
        self.x = (lattice - lattice[0]).astype(float)

    def imu(self, offset_ns: float) -> tuple[np.ndarray, np.ndarray]:
        """(values (m, 3), valid (m,)) of the IMU at lattice time + offset."""
        count = self.x.size
        xq = self.x + offset_ns
        vals = np.stack([np.interp(xq, self.x, self.B.values[:, j]) for j in range(3)], axis=1)
        idx = np.clip(np.rint(xq / self.period_ns).astype(np.int64), 0, count - 1)
        inside = (xq >= 0) & (xq <= self.x[-1])
        valid = self.B.valid
        return vals, inside & valid[idx] & valid[np.clip(idx + 1, 0, count - 1)] & valid[
            np.clip(idx - 1, 0, count - 1)
        ]

    def score(self, offset_ns: float) -> float:
        """The vector correlation at ``offset_ns``: Wahba fit over the product of norms."""
        b, vb = self.imu(offset_ns)
        m = self.A.valid & vb
        if m.sum() < self.min_pairs:
            return -np.inf
        a_c, b_c = self.A.values[m] - self.A.values[m].mean(0), b[m] - b[m].mean(0)
        _, fit, _ = _wahba(b_c, a_c)
        return fit / float(np.sqrt(np.sum(a_c**2) * np.sum(b_c**2)))

    def refine(self, coarse_ns: float) -> float:
        """Step 2: the offset maximizing the vector correlation within ±2 periods of ``coarse_ns``."""
        steps = coarse_ns + np.linspace(-2.0, 2.0, 41) * self.period_ns
        scores = np.array([self.score(s) for s in steps])
        j = int(np.argmax(scores))
        frac = _parabola_peak(scores[j - 1], scores[j], scores[j + 1]) if 0 < j < steps.size - 1 else 0.0
        return steps[j] + frac * (steps[1] - steps[0])


def _robust_rotation(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Step 3: b ≈ bias + s R a by Wahba's SVD, with one pass of outlier rejection (5 MADs).

    Returns (R (3, 3), s, bias (3,), keep (n,))."""
    keep = np.ones(a.shape[0], dtype=bool)
    for _ in range(2):
        a_mean, b_mean = a[keep].mean(0), b[keep].mean(0)
        R, _, scale = _wahba(b[keep] - b_mean, a[keep] - a_mean)
        bias = b_mean - scale * R @ a_mean
        resid = np.linalg.norm(b - bias - scale * (a @ R.T), axis=1)
        med = np.median(resid[keep])
        mad = 1.4826 * np.median(np.abs(resid[keep] - med))
        keep = resid <= med + 5.0 * max(mad, 1e-12)
    return R, scale, bias, keep


def _rotation_sigma(
    a_k: np.ndarray, resid_vec: np.ndarray, scale: float, rate_hz: float, lowpass_hz: float, source: str
) -> tuple[np.ndarray, np.ndarray]:
    """Step 4: (excitation (3,) rad/s RMS per principal axis, rotation 1σ (3,) deg about them).

    Small-angle Wahba information (tr(C)I − C)·s²/σ², with σ² the per-axis residual variance
    and N reduced by the filter's correlation time."""
    a_c = a_k - a_k.mean(0)
    C = a_c.T @ a_c
    evals, evecs = np.linalg.eigh(C)
    order = np.argsort(evals)[::-1]
    evals, evecs = evals[order], evecs[:, order]
    excitation = np.sqrt(np.maximum(evals, 0.0) / a_c.shape[0])
    if excitation[-1] <= 0 or excitation[0] < 1e-3:
        raise VimuError("the ground truth barely rotates: nothing to align", source=source)
    sigma2 = float(np.mean(resid_vec**2))
    n_eff_ratio = min(1.0, 2.0 * lowpass_hz / rate_hz)
    info = (np.trace(C) * np.eye(3) - C) * scale**2 * n_eff_ratio / max(sigma2, 1e-300)
    cov = np.linalg.inv(info)
    return excitation, np.degrees(np.sqrt(np.maximum(np.diag(evecs.T @ cov @ evecs), 0.0)))


def align_gt_imu(
    gt: PoseTrajectory,
    imu: ImuSamples,
    *,
    max_offset_s: float = 10.0,
    rate_hz: float = 200.0,
    lowpass_hz: float = 5.0,
    max_gap_s: float = 0.1,
    min_overlap_s: float = 10.0,
) -> GtImuAlignment:
    """Estimate ``offset_gt_imu_s`` and ``R_imu_gt`` (see the module docstring for the method).

    gt: ground-truth poses ``T_world_body`` (only orientations are used); imu: the gyro in the
    IMU frame (calibrated if possible: a scale error leaves the rotation and offset unbiased but
    shows in ``gyro_scale``). Raises ``VimuError`` when the streams never overlap within
    ±``max_offset_s``, overlap less than ``min_overlap_s``, or carry no rotation to correlate.
    """
    if len(imu) < 2 or len(gt) < 3:
        raise VimuError(f"too few samples (IMU {len(imu)}, ground truth {len(gt)})", source=imu.name)
    max_gap_ns = int(max_gap_s * 1e9)
    t_mid, w_gt = _gt_rates(gt, max_gap_ns)
    gt_span = (int(t_mid[0]), int(t_mid[-1]))
    imu_span = (int(imu.t_ns[0]), int(imu.t_ns[-1]))
    _check_spans(gt_span, imu_span, max_offset_s, imu.name)

    period_ns = 1e9 / rate_hz
    lattice = uniform_grid(min(gt_span[0], imu_span[0]), max(gt_span[1], imu_span[1]), rate_hz)
    A = _to_lattice(t_mid, w_gt, lattice, rate_hz, lowpass_hz, max_gap_ns)
    B = _to_lattice(imu.t_ns, imu.gyro, lattice, rate_hz, lowpass_hz, max_gap_ns)

    coarse = _coarse_offset(A, B, rate_hz, max_offset_s, min_overlap_s, imu.name)
    shifted = _Shifted(A, B, lattice, period_ns, min_overlap_s * rate_hz)
    offset_ns = shifted.refine(coarse.offset_ns)
    vec_corr = shifted.score(offset_ns)

    b_all, vb = shifted.imu(offset_ns)
    m = A.valid & vb
    a, b = A.values[m], b_all[m]
    R, scale, bias, keep = _robust_rotation(a, b)
    a_k, b_k = a[keep], b[keep] - bias
    pred = scale * (a_k @ R.T)
    resid_vec = b_k - pred
    speed_gt = np.linalg.norm(a_k, axis=1)
    turning = speed_gt > TURNING_RAD_S
    if turning.sum() < rate_hz:
        turning = speed_gt >= np.quantile(speed_gt, 0.9)
    cosang = np.sum(b_k * pred, axis=1) / (
        np.linalg.norm(b_k, axis=1) * np.linalg.norm(pred, axis=1) + 1e-300
    )
    angles = np.degrees(np.arccos(np.clip(cosang[turning], -1.0, 1.0)))
    speed_ratio = float(np.linalg.norm(b_k[turning], axis=1).sum() / speed_gt[turning].sum())
    excitation, sigma_deg = _rotation_sigma(a_k, resid_vec, scale, rate_hz, lowpass_hz, gt.source or gt.body)

    rot = Rotation.from_matrix(R)
    overlap_ns = float(a.shape[0]) * period_ns
    return GtImuAlignment(
        offset_gt_imu_s=float(offset_ns) * 1e-9,
        offset_coarse_s=float(coarse.offset_ns) * 1e-9,
        speed_correlation=coarse.peak,
        vector_correlation=float(vec_corr),
        R_imu_gt=R,
        q_imu_gt_xyzw=rot.as_quat(),
        rotation_angle_deg=float(np.degrees(rot.magnitude())),
        gyro_scale=scale,
        speed_ratio_turning=speed_ratio,
        gyro_bias=bias,
        residual_rms_deg=float(np.sqrt(np.mean(angles**2))),
        residual_rms_rad_s=float(np.sqrt(np.mean(np.sum(resid_vec**2, axis=1)))),
        excitation_rad_s=excitation,
        excitation_condition=float(excitation[0] / excitation[-1]),
        rotation_sigma_deg=sigma_deg,
        samples_used=int(keep.sum()),
        outliers_rejected=int((~keep).sum()),
        overlap_s=overlap_ns * 1e-9,
        gt_frame=gt.body,
        imu_frame=imu.frame,
        lag_s=coarse.lags[coarse.admissible] / rate_hz,
        lag_correlation=coarse.r[coarse.admissible],
    )
