"""How well the real IMUs of a `vimu synth --imu-from` folder agree with the ground truth the
camera was rendered along, and what that does to the VIO.

For each folder and IMU source (imu1, the virtual IMU of imu1..imu5), from the ground truth
(``T_world_body``, Tango's on MagPIE) and the source's extrinsic:

- the constant accelerometer and gyro biases (least squares of the specific force against the
  truth's acceleration plus gravity over 2 s windows; median of gyro minus the truth's rate
  over 1 s windows), and the forward axis (mean direction of travel in the source frame);
- the residual ``e(t) = f(t) − R_src_world (a + g) − b``: its effective density along the
  forward axis, σ(mean of e over T)·√T, for T = 0.25…8 s (constant for white noise, rising
  with T for a slow error);
- the same residual band-passed (below 0.3 Hz, 0.3–1.5 Hz: Gaussian σ 0.5 s and 0.1 s) for
  imu1..imu5 each, in the body frame: its rms and the mean pairwise correlation between the
  five IMUs (near 1: a motion or error they share, not sensor noise).

With ``--vio``, two controls run `vimu run`'s defaults on the same images (as
``bench/vio_real.py``): ``truth-imu``, the source's samples replaced by the truth's specific
force and rate plus the fitted biases and white noise at the source's own densities (what a
rig consistent with the truth would give), and ``band-removed``, the real samples with the
residual below ~1.5 Hz (Gaussian σ 0.1 s; ``--cut`` for others) taken out.

    OPENBLAS_NUM_THREADS=1 python bench/semi_consistency.py /tmp/ugv1/seg0 /tmp/ugv2 [--vio]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from vimu.core.constants import GRAVITY
from vimu.runs import execute

sys.path.insert(0, str(Path(__file__).resolve().parent))
from semi_common import SOURCES, load, se3_sim3  # noqa: E402

STEP_NS = 5_000_000  # truth resampled at 200 Hz before differentiating
SMOOTH_S = 0.05  # Gaussian σ on the truth's positions: Tango's jitter, twice differentiated


def truth_imu(seq, src) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What an IMU at the source's pose would read along the ground truth, without bias or noise.

    Returns keep (n,) bool over the source's samples (those inside the truth, 0.3 s margin),
    specific force (m, 3) m/s² and rate (m, 3) rad/s in the source frame at the kept samples."""
    gt, s = seq.ground_truth, src.samples
    R_bs = Rotation.from_matrix(src.R_body_src)
    tg = np.arange(gt.t_ns[0], gt.t_ns[-1], STEP_NS)
    at = gt.interpolate(tg)
    p = at.p_world_body + at.rotations.apply(src.p_body_src)
    p = gaussian_filter1d(p, SMOOTH_S / (STEP_NS * 1e-9), axis=0, mode="nearest")
    acc = np.gradient(np.gradient(p, STEP_NS * 1e-9, axis=0), STEP_NS * 1e-9, axis=0)
    keep = (s.t_ns > gt.t_ns[0] + 300_000_000) & (s.t_ns < gt.t_ns[-1] - 300_000_000)
    t = s.t_ns[keep]
    a = np.stack([np.interp(t, tg, acc[:, k]) for k in range(3)], axis=1)
    R = gt.interpolate(t).rotations * R_bs
    h = STEP_NS // 2
    dR = (gt.interpolate(t - h).rotations * R_bs).inv() * (gt.interpolate(t + h).rotations * R_bs)
    return keep, R.inv().apply(a + np.array([0.0, 0.0, GRAVITY])), dR.as_rotvec() / (2 * h * 1e-9)


def src_velocity(gt, src, t_ns: np.ndarray, h_s: float = 0.2) -> np.ndarray:
    """(n, 3) m/s, world: the source origin's velocity from the truth, central difference ± h_s."""
    h = int(h_s * 1e9)
    a, b = gt.interpolate(t_ns - h), gt.interpolate(t_ns + h)
    pa = a.p_world_body + a.rotations.apply(src.p_body_src)
    pb = b.p_world_body + b.rotations.apply(src.p_body_src)
    return (pb - pa) / (2 * h_s)


def biases(seq, src, window_s: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(accel bias (3,) m/s², gyro bias (3,) rad/s, forward axis (3,)), source frame."""
    gt, s = seq.ground_truth, src.samples
    keep = (s.t_ns > gt.t_ns[0] + 300_000_000) & (s.t_ns < gt.t_ns[-1] - 300_000_000)
    t, f, w = s.t_ns[keep], s.accel[keep], s.gyro[keep]
    R = gt.interpolate(t).rotations * Rotation.from_matrix(src.R_body_src)
    Rm = R.as_matrix()
    ts = (t - t[0]) * 1e-9
    dt = np.diff(ts, append=ts[-1])
    Rf = np.einsum("nij,nj->ni", Rm, f)
    # Δv of the truth over each window = ∫ R (f − b) dt − g T  →  linear in b.
    A, y, g_res = [], [], []
    for lo in np.arange(0.0, ts[-1] - window_s, window_s):
        m = np.flatnonzero((ts >= lo) & (ts < lo + window_s))
        dv = np.diff(src_velocity(gt, src, t[m[[0, -1]]]), axis=0)[0]
        A.append((Rm[m] * dt[m, None, None]).sum(0))
        y.append((Rf[m] * dt[m, None]).sum(0) - np.array([0.0, 0.0, GRAVITY]) * dt[m].sum() - dv)
    for lo in np.arange(0.0, ts[-1] - 1.0, 1.0):
        m = np.flatnonzero((ts >= lo) & (ts < lo + 1.0))
        rel = (R[m[0]].inv() * R[m[-1]]).as_rotvec() / ((t[m[-1]] - t[m[0]]) * 1e-9)
        g_res.append(w[m].mean(0) - rel)
    b_a = np.linalg.lstsq(np.concatenate(A), np.concatenate(y), rcond=None)[0]
    v = np.einsum("nji,nj->ni", Rm[::50], src_velocity(gt, src, t[::50])).mean(0)
    return b_a, np.median(np.array(g_res), axis=0), v / np.linalg.norm(v)


def residual(seq, src) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """keep (n,) bool, accel residual (m, 3) m/s² (source frame), and :func:`biases`."""
    keep, f_true, _ = truth_imu(seq, src)
    fitted = biases(seq, src)
    return keep, src.samples.accel[keep] - f_true - fitted[0], fitted


def run(config, seq, source) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = execute(seq, source, config, progress=False)
    m, s = se3_sim3(seq, result)
    v = result.vision
    return (
        f"{m.ate_rmse_pct_of_path:.2f} | {s.ate_rmse_pct_of_path:.2f} | {s.align_scale:.3f} | "
        f"{100 * v.visual_fraction:.0f}% | {v.smoother_resets}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", help="vimu synth --imu-from output folders")
    ap.add_argument("--vio", action="store_true", help="also run the VIO controls")
    ap.add_argument(
        "--cut",
        type=float,
        nargs="+",
        default=[0.1],
        metavar="S",
        help="Gaussian σ [s] of the residual taken out for band-removed (default 0.1: below ~1.5 Hz)",
    )
    args = ap.parse_args()
    spans = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
    print(
        "| data | source | accel bias [m/s²] | along travel | gyro bias [mrad/s] | "
        + " | ".join(f"fwd density T={T:g} s" for T in spans)
        + " |"
    )
    print("|---" * (5 + len(spans)) + "|")
    for folder in args.folders:
        for name, spec in SOURCES.items():
            _, seq, src = load(folder, spec)
            keep, e, (b_a, b_g, fwd) = residual(seq, src)
            dt = float(np.median(np.diff(src.samples.t_ns))) * 1e-9
            dens = []
            for T in spans:
                n = max(1, round(T / dt))
                means = e[: e.shape[0] // n * n].reshape(-1, n, 3).mean(axis=1) @ fwd
                dens.append(f"{means.std() * np.sqrt(T):.3f}")
            print(
                f"| {folder} | {name} | {np.round(b_a, 3).tolist()} | {b_a @ fwd:+.3f} | "
                f"{np.round(b_g * 1e3, 1).tolist()} | " + " | ".join(dens) + " |",
                flush=True,
            )
    print("\n| data | band | residual rms x / y / z [m/s²], body | correlation imu1..5 x / y / z |")
    print("|---|---|---|---|")
    for folder in args.folders:
        per = []
        for k in range(1, 6):
            _, seq, src = load(folder, {"single": f"imu{k}"})
            keep, e, _ = residual(seq, src)
            dt_s = float(np.median(np.diff(src.samples.t_ns))) * 1e-9
            per.append((src.samples.t_ns[keep], e @ src.R_body_src.T, dt_s))
        t_ref = per[0][0]
        for band, (lo, hi) in {"< 0.3 Hz": (0.5, None), "0.3-1.5 Hz": (0.1, 0.5)}.items():
            stack = []
            for t, e, dt_s in per:
                x = gaussian_filter1d(e, lo / dt_s, axis=0)
                if hi:
                    x = x - gaussian_filter1d(e, hi / dt_s, axis=0)
                stack.append(np.stack([np.interp(t_ref, t, x[:, a]) for a in range(3)], axis=1))
            B = np.array(stack)  # (5, n, 3)
            rms = B.std(axis=1).mean(axis=0)
            corr = [np.corrcoef(B[:, :, a])[np.triu_indices(5, 1)].mean() for a in range(3)]
            print(
                f"| {folder} | {band} | {' / '.join(f'{r:.3f}' for r in rms)} | "
                f"{' / '.join(f'{c:+.2f}' for c in corr)} |",
                flush=True,
            )
    if not args.vio:
        return
    print("\n| data | source | IMU | ATE [% path] | Sim(3) ATE [% path] | scale | visual | resets |")
    print("|---|---|---|---|---|---|---|---|")
    for folder in args.folders:
        for name, spec in SOURCES.items():
            config, seq, src = load(folder, spec)
            s = src.samples
            keep, f_true, w_true = truth_imu(seq, src)
            b_a, b_g, _ = biases(seq, src)
            rate = 1e9 / float(np.median(np.diff(s.t_ns)))
            rng = np.random.default_rng(0)
            acc, gyr = s.accel.copy(), s.gyro.copy()
            acc[keep] = f_true + b_a + rng.normal(0.0, src.noise.accel_white * np.sqrt(rate), f_true.shape)
            gyr[keep] = w_true + b_g + rng.normal(0.0, src.noise.gyro_white * np.sqrt(rate), w_true.shape)
            truth = replace(src, samples=replace(s, accel=acc, gyro=gyr))
            controls = [("real", src), ("truth-imu", truth)]
            e = s.accel[keep] - f_true - b_a
            for cut in args.cut:
                band = s.accel.copy()
                band[keep] -= gaussian_filter1d(e, cut * rate, axis=0, mode="nearest")
                controls.append((f"band-removed σ {cut:g} s", replace(src, samples=replace(s, accel=band))))
            for label, source in controls:
                print(f"| {folder} | {name} | {label} | {run(config, seq, source)} |", flush=True)


if __name__ == "__main__":
    main()
