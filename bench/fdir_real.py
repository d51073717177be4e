"""FDIR on the MagPIE drives: the clean statistic, an injected gyro bias step, and the fused gyro's
angular speed against Tango with and without FDIR.

    python bench/fdir_real.py [--data ../shared/data/magpie] [--imu imu3] [--channel gz] [--at 30]
                              [--out runs/fdir_real]

For each drive: FDIR at the defaults on the clean recording (events, the statistic's quantiles
over its threshold), then ``IMU:bias:CHANNEL:0.05@AT`` injected (raw reading, as ``vimu inject``
does): detection delay, isolated IMU, and Σ|ω| / Σ|ω_Tango| over turning epochs (the measure of
tests/test_real_fusion.py) for the clean fusion, the faulty fusion and the faulty one after FDIR.
The clean statistic's distribution (window-mean test over its threshold, both sensors, both drives)
is plotted to OUT/fdir_real_distribution.png: the fraction of epochs above each level.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

from vimu.datasets.imu_csv import read_imu_csv
from vimu.datasets.kalibr import read_imu_chain
from vimu.datasets.tango import read_tango
from vimu.fusion.faults import inject, parse_fault
from vimu.fusion.fdir import fdir_fusion, score_events
from vimu.fusion.kinematics import angular_velocity_body, lowpass, resample_linear, uniform_grid
from vimu.fusion.virtual import virtual_imu

GRID_HZ, CUTOFF_HZ, TURNING = 50.0, 5.0, 0.3


def speed_ratio(t_ns, gyro, gt) -> float:
    tm, w = angular_velocity_body(gt.t_ns, gt.q_world_body_xyzw)
    grid = uniform_grid(max(t_ns[0], tm[0]) + 10**9, min(t_ns[-1], tm[-1]) - 10**9, GRID_HZ)
    speed = np.linalg.norm(lowpass(resample_linear(t_ns, gyro, grid), GRID_HZ, CUTOFF_HZ), axis=1)
    best = None
    for off in np.arange(-0.05, 0.0501, 0.0025):
        ref = np.linalg.norm(
            lowpass(resample_linear(tm + int(off * 1e9), w, grid), GRID_HZ, CUTOFF_HZ), axis=1
        )
        score = np.corrcoef(ref, speed)[0, 1]
        if best is None or score > best[0]:
            best = (score, ref)
    ref = best[1]
    turning = (ref + speed) / 2 > TURNING
    return float(speed[turning].sum() / ref[turning].sum())


def quantiles(out) -> str:
    parts = []
    for s, tr in out.fdir.traces.items():
        r = tr.Tb / tr.hb
        r = r[np.isfinite(r)]
        parts.append(
            f"{s}: median {np.median(r):.3f}, 99% {np.quantile(r, 0.99):.3f}, "
            f"99.9% {np.quantile(r, 0.999):.3f}, max {r.max():.3f}"
        )
    return "; ".join(parts)


def plot_distribution(path: Path, curves: dict) -> Path:
    """Survival curves of T/h per drive and sensor (log-log), the threshold at 1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, r in curves.items():
        r = np.sort(r)
        ax.loglog(r, 1.0 - np.arange(r.size) / r.size, label=label)
    ax.axvline(1.0, color="k", ls="--", lw=1, label="threshold")
    ax.set_xlabel("window-mean statistic / threshold (defaults)")
    ax.set_ylabel("fraction of epochs above")
    ax.set_title("FDIR statistic on the clean MagPIE drives")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared/data/magpie")
    ap.add_argument("--imu", default="imu3")
    ap.add_argument("--channel", default="gz")
    ap.add_argument("--at", type=float, default=30.0)
    ap.add_argument("--out", type=Path, default=Path("runs/fdir_real"))
    args = ap.parse_args()
    curves = {}
    calibs = read_imu_chain(args.data / "kalibr_imu_chain.yaml")
    warnings.simplefilter("ignore")
    for drive in ("talbot_ugv_1", "talbot_ugv_2"):
        folder = args.data / drive
        streams = {f"imu{k}": read_imu_csv(folder / f"imu{k}.csv") for k in range(1, 6)}
        gt = read_tango(folder)
        clean = fdir_fusion(streams, calibs)
        print(f"\n## {drive}")
        print(
            f"clean: {len(clean.fdir.events)} events, {len(clean.fdir.rejected)} rejected; "
            + quantiles(clean)
        )
        for s, tr in clean.fdir.traces.items():
            r = tr.Tb / tr.hb
            curves[f"{drive} {s}"] = r[np.isfinite(r)]
        for e in clean.fdir.events:
            print(
                f"  event {e.sensor} {e.imu} at {(e.t_ns - clean.stacks.t_ns[0]) * 1e-9:.2f} s: "
                f"{e.statistic:.1f} > {e.threshold:.1f}"
            )
        spec = f"{args.imu}:bias:{args.channel}:0.05@{args.at}"
        faulty, truth = inject(streams, [parse_fault(spec)])
        no_fdir = virtual_imu(faulty, calibs)
        out = fdir_fusion(faulty, calibs)
        rows = score_events(out.fdir.events, truth["faults"], int(out.stacks.t_ns[-1]))
        print(f"{spec}: " + "; ".join(str(r) for r in rows))
        r_clean = speed_ratio(clean.fusion.samples.t_ns, clean.fusion.samples.gyro, gt)
        r_fault = speed_ratio(no_fdir.samples.t_ns, no_fdir.samples.gyro, gt)
        r_fdir = speed_ratio(out.fusion.samples.t_ns, out.fusion.samples.gyro, gt)
        t0 = truth["faults"][0]["start_ns"]
        after = no_fdir.samples.t_ns >= t0
        shift = np.mean(no_fdir.samples.gyro[after], axis=0) - np.mean(
            clean.fusion.samples.gyro[clean.fusion.samples.t_ns >= t0], axis=0
        )
        print(
            f"angular speed / Tango's: clean {r_clean:.4f}, faulty without FDIR {r_fault:.4f}, "
            f"faulty with FDIR {r_fdir:.4f}; the fault shifts the fused rate by {np.round(shift, 4)} rad/s"
        )
        for seg in out.segments:
            print(
                f"  from {(seg.t_ns - out.stacks.t_ns[0]) * 1e-9:.2f} s: gyro {'+'.join(seg.gyro_imus)} "
                f"gain {np.round(seg.gain_gyro, 3)}, "
                f"virtual gyro sigma {np.round(seg.virtual_gyro_sigma, 5)}, "
                f"bias offset removed {np.round(seg.gyro_offset, 4)} rad/s"
            )
    print(f"wrote {plot_distribution(args.out / 'fdir_real_distribution.png', curves)}")


if __name__ == "__main__":
    main()
