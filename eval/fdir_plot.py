"""FDIR figure: each sensor's statistic over time with its threshold, the events and the true
fault spans, and the per-IMU isolation (GLR) scores (matplotlib ``Figure``/Agg, no pyplot state)."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

DPI = 120


def plot_fdir(
    path: str | PathLike,
    t_ns: np.ndarray,
    traces: dict,
    glr: dict[str, np.ndarray],
    names: list[str],
    events: list,
    truth: list[dict] | None = None,
) -> Path:
    """traces: sensor → object with T, h, Tb, hb (m,); glr: sensor → (m, N) GLR scores of the full array."""
    t0 = int(t_ns[0])
    t = (t_ns - t0) * 1e-9
    sensors = list(traces)
    fig = Figure(figsize=(11, 3.2 * 2 * len(sensors)), dpi=DPI)
    axes = fig.subplots(2 * len(sensors), 1, sharex=True)
    for k, sensor in enumerate(sensors):
        ax, ax_g = axes[2 * k], axes[2 * k + 1]
        tr = traces[sensor]
        with np.errstate(invalid="ignore", divide="ignore"):
            ax.semilogy(t, np.maximum(tr.T / tr.h, 1e-4), lw=0.7, color="C0", label="window χ² / threshold")
            ax.semilogy(
                t, np.maximum(tr.Tb / tr.hb, 1e-4), lw=0.7, color="C4", label="window mean / threshold"
            )
        ax.axhline(1.0, lw=1.0, color="C3", ls="--", label="threshold")
        for ax_ in (ax, ax_g):
            for f in truth or []:
                if sensor in f["sensors"]:
                    end = t[-1] if f["end_ns"] is None else (f["end_ns"] - t0) * 1e-9
                    ax_.axvspan((f["start_ns"] - t0) * 1e-9, end, color="C1", alpha=0.15, lw=0)
            for e in events:
                if e.sensor == sensor:
                    ax_.axvline((e.t_ns - t0) * 1e-9, color="k" if e.kind == "fault" else "C2", lw=0.9)
        for e in events:
            if e.sensor == sensor:
                ax.annotate(f"{e.kind}: {e.imu}", ((e.t_ns - t0) * 1e-9, 1.5), fontsize=8)
        ax.set_ylabel("statistic / threshold")
        ax.set_title(f"{sensor}: parity tests over the window (shaded: true fault span, vertical: events)")
        ax.legend(loc="upper left", fontsize=8)
        g = glr[sensor]
        for i, n in enumerate(names):
            ax_g.semilogy(t, np.maximum(g[:, i], 1e-3), lw=0.7, label=n)
        ax_g.set_ylabel("GLR score")
        ax_g.set_title(f"{sensor}: per-IMU isolation score (bias GLR over the window, full array)")
        ax_g.legend(loc="upper left", fontsize=8, ncol=len(names))
    axes[-1].set_xlabel(f"time since {t0} ns [s]")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
