"""PNG plots comparing configurations against ground truth (matplotlib, no display needed).

Figures are built with ``matplotlib.figure.Figure`` (the Agg canvas), never pyplot, so the
plots neither need a display nor touch the global backend of the calling program. Legends sit
outside the axes (below them, constrained layout), so they never cover data; boxplot medians
are drawn black over translucent boxes.
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from scipy.spatial.transform import Rotation

from vimu.eval.metrics import Evaluation

DPI = 100
_MEDIAN = {"color": "k", "linewidth": 2.0}


def _colors(n: int) -> list:
    cycle = [f"C{k}" for k in range(10)]
    return [cycle[k % 10] for k in range(n)]


def _short(label: str, width: int = 18) -> str:
    """A tick label short enough not to crowd the axes (the legend and tables keep the full one)."""
    return label if len(label) <= width else label[: width - 1] + "…"


def _figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def _legend_below(fig: Figure, ax, n: int) -> None:
    """One legend for the figure, below the axes (outside the data area)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(3, max(1, n)), fontsize=8)


def plot_trajectories(gt_xyz: np.ndarray, evaluations: Sequence[Evaluation], path: str | PathLike) -> Path:
    """Top view (world x–y, m) of every aligned estimate over the ground truth.

    gt_xyz: (m, 3) m, the full ground-truth path in the world frame.
    """
    fig = _figure(7.5, 7.0)
    ax = fig.add_subplot()
    ax.plot(gt_xyz[:, 0], gt_xyz[:, 1], color="k", lw=2.0, ls="--", label="ground truth")
    for ev, color in zip(evaluations, _colors(len(evaluations)), strict=True):
        m = ev.metrics
        ax.plot(
            ev.est_xyz[:, 0],
            ev.est_xyz[:, 1],
            color=color,
            lw=1.2,
            label=f"{m.label} (ATE {m.ape_trans_m.rmse:.3f} m)",
        )
    ax.plot(gt_xyz[0, 0], gt_xyz[0, 1], "ko", ms=6, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    align = evaluations[0].metrics.alignment if evaluations else "none"
    ax.set_title(f"Trajectories, top view ({align} alignment)")
    ax.grid(True, alpha=0.3)
    _legend_below(fig, ax, len(evaluations) + 2)
    return _save(fig, path)


def plot_error_map(gt_xyz: np.ndarray, evaluations: Sequence[Evaluation], path: str | PathLike) -> Path:
    """One top view per configuration: the aligned estimate coloured by its position error [m]
    (one colour scale for all), the ground truth in grey underneath."""
    n = max(1, len(evaluations))
    cols = min(n, 2)
    rows = int(np.ceil(n / cols))
    fig = _figure(6.0 * cols, 5.2 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False).ravel())
    vmax = max((float(np.max(ev.ape_trans_m)) for ev in evaluations), default=1.0) or 1.0
    line = None
    for ax, ev in zip(axes, evaluations, strict=False):
        ax.plot(gt_xyz[:, 0], gt_xyz[:, 1], color="0.6", lw=1.0, ls="--")
        xy = ev.est_xyz[:, :2]
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        line = LineCollection(segments, cmap="viridis", linewidths=2.0)
        line.set_array(0.5 * (ev.ape_trans_m[:-1] + ev.ape_trans_m[1:]))
        line.set_clim(0.0, vmax)
        ax.add_collection(line)
        ax.autoscale()
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(_short(ev.metrics.label, 60), fontsize=10)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
    for ax in axes[len(evaluations) :]:
        ax.set_visible(False)
    if line is not None:
        fig.colorbar(line, ax=list(axes[: len(evaluations)]), label="absolute position error [m]", shrink=0.8)
    fig.suptitle("Aligned estimates coloured by position error (ground truth dashed)")
    return _save(fig, path)


def plot_error_over_time(evaluations: Sequence[Evaluation], path: str | PathLike) -> Path:
    """Absolute translation [m] and rotation [deg] error of each configuration over time [s]
    (rotation only where the frames allow it)."""
    fig = _figure(9, 7.0)
    ax_t, ax_r = fig.subplots(2, 1, sharex=True)
    withheld = []
    for ev, color in zip(evaluations, _colors(len(evaluations)), strict=True):
        ax_t.plot(ev.t_s, ev.ape_trans_m, color=color, lw=1.0, label=ev.metrics.label)
        if ev.metrics.rotation_comparable:
            ax_r.plot(ev.t_s, np.rad2deg(ev.ape_rot_rad), color=color, lw=1.0)
        else:
            withheld.append(ev.metrics.label)
    if withheld:
        _centered_note(
            ax_r,
            f"rotation not comparable for {', '.join(withheld)}:\n"
            "the frames differ (see the table's footnote)",
            fontsize=9,
        )
    ax_t.set_ylabel("APE translation [m]")
    ax_r.set_ylabel("APE rotation [deg]")
    ax_r.set_xlabel("time since ground-truth start [s]")
    ax_t.set_title("Absolute pose error over time")
    return _finish_error_pair(fig, ax_t, ax_r, len(evaluations), path)


def _centered_note(ax, text: str, *, fontsize: float) -> None:
    """``text`` in the middle of ``ax``: why a panel has no (or not all) data."""
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=fontsize)


def _finish_error_pair(fig, ax_t, ax_r, n_configs: int, path: str | PathLike) -> Path:
    """Grid, zero-based y axes and the legend below, for a translation/rotation pair of panels."""
    for ax in (ax_t, ax_r):
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0.0)
    _legend_below(fig, ax_t, n_configs)
    return _save(fig, path)


def plot_error_over_distance(evaluations: Sequence[Evaluation], path: str | PathLike) -> Path:
    """Absolute position error [m] against the ground truth's travelled distance [m]."""
    fig = _figure(9, 4.8)
    ax = fig.add_subplot()
    for ev, color in zip(evaluations, _colors(len(evaluations)), strict=True):
        ax.plot(ev.distance_m, ev.ape_trans_m, color=color, lw=1.0, label=ev.metrics.label)
    ax.set_xlabel("distance travelled along the ground truth [m]")
    ax.set_ylabel("APE translation [m]")
    ax.set_title("Absolute position error along the travelled distance")
    ax.grid(True, alpha=0.3)
    ax.set_ylim(bottom=0.0)
    _legend_below(fig, ax, len(evaluations))
    return _save(fig, path)


def plot_xyz(evaluations: Sequence[Evaluation], path: str | PathLike) -> Path:
    """x, y, z [m] of the matched ground truth and every aligned estimate over time [s]."""
    fig = _figure(9, 8.0)
    axes = fig.subplots(3, 1, sharex=True)
    ev0 = evaluations[0]
    for k, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
        ax.plot(ev0.t_s, ev0.gt_xyz[:, k], color="k", lw=1.6, ls="--", label="ground truth")
        for ev, color in zip(evaluations, _colors(len(evaluations)), strict=True):
            ax.plot(ev.t_s, ev.est_xyz[:, k], color=color, lw=1.0, label=ev.metrics.label)
        ax.set_ylabel(f"{name} [m]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time since ground-truth start [s]")
    axes[0].set_title("Position over time (world frame, aligned estimates)")
    _legend_below(fig, axes[0], len(evaluations) + 1)
    return _save(fig, path)


def _rpy_deg(traj) -> np.ndarray:
    """(n, 3) roll, pitch, yaw [deg] (intrinsic ZYX: yaw about world Z first), yaw unwrapped."""
    quat_xyzw = np.roll(np.asarray(traj.orientations_quat_wxyz), -1, axis=1)
    ypr = Rotation.from_quat(quat_xyzw).as_euler("ZYX")
    ypr[:, 0] = np.unwrap(ypr[:, 0])
    return np.rad2deg(ypr[:, ::-1])


def plot_rpy(evaluations: Sequence[Evaluation], path: str | PathLike) -> Path:
    """Roll, pitch, yaw [deg] of the matched ground truth and every aligned estimate over time [s];
    estimates whose frame differs from the ground truth's (no extrinsic) are not drawn."""
    fig = _figure(9, 8.0)
    axes = fig.subplots(3, 1, sharex=True)
    ev0 = evaluations[0]
    gt = _rpy_deg(ev0.ref)
    drawn = [ev for ev in evaluations if ev.metrics.rotation_comparable]
    colors = dict(zip([ev.metrics.label for ev in evaluations], _colors(len(evaluations)), strict=True))
    for k, (ax, name) in enumerate(zip(axes, ("roll", "pitch", "yaw"), strict=True)):
        ax.plot(ev0.t_s, gt[:, k], color="k", lw=1.6, ls="--", label="ground truth")
        for ev in drawn:
            ax.plot(
                ev.t_s,
                _rpy_deg(ev.est_aligned)[:, k],
                color=colors[ev.metrics.label],
                lw=1.0,
                label=ev.metrics.label,
            )
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time since ground-truth start [s]")
    skipped = [ev.metrics.label for ev in evaluations if not ev.metrics.rotation_comparable]
    title = "Orientation over time (roll, pitch, yaw: ZYX Euler angles in the world frame)"
    if skipped:
        title += f"\nnot drawn (frame differs from the ground truth's): {', '.join(skipped)}"
    axes[0].set_title(title, fontsize=10)
    _legend_below(fig, axes[0], len(drawn) + 1)
    return _save(fig, path)


def plot_rpe_boxplots(
    evaluations: Sequence[Evaluation], deltas_m: Sequence[float], path: str | PathLike
) -> Path:
    """RPE boxplots, one box per configuration: translation [m] (top) and rotation [deg] (bottom),
    one column per travelled distance. A distance without pairs shows an empty panel, labelled."""
    deltas = [float(d) for d in deltas_m]
    fig = _figure(max(4.0, 3.6 * len(deltas)), 7.0)
    axes = fig.subplots(2, len(deltas), squeeze=False)
    labels = [ev.metrics.label for ev in evaluations]
    colors = _colors(len(evaluations))
    withheld = any(not ev.metrics.rotation_comparable for ev in evaluations)
    for col, delta in enumerate(deltas):
        for row, (series, scale, unit) in enumerate(
            (("rpe_trans_m", 1.0, "m"), ("rpe_rot_rad", np.rad2deg(1.0), "deg"))
        ):
            ax = axes[row, col]
            have = [
                (k, getattr(ev, series)[delta] * scale)
                for k, ev in enumerate(evaluations)
                if delta in getattr(ev, series)
            ]
            if have:
                box = ax.boxplot(
                    [v for _, v in have],
                    positions=[k + 1 for k, _ in have],
                    widths=0.6,
                    patch_artist=True,
                    showfliers=True,
                    flierprops={"markersize": 2},
                    medianprops=_MEDIAN,
                )
                for patch, (k, _) in zip(box["boxes"], have, strict=True):
                    patch.set_facecolor(colors[k])
                    patch.set_alpha(0.45)
            else:
                text = "frames differ:\nnot comparable" if withheld else "no pairs"
                ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
            ax.set_xticks(range(1, len(labels) + 1))
            ax.set_xticklabels([_short(label) for label in labels], rotation=30, ha="right", fontsize=8)
            ax.set_xlim(0.4, len(labels) + 0.6)
            ax.grid(True, axis="y", alpha=0.3)
            kind = "translation" if row == 0 else "rotation"
            ax.set_ylabel(f"RPE {kind} [{unit}]")
            if row == 0:
                ax.set_title(f"Δ = {delta:g} m")
    fig.suptitle("Relative pose error over travelled distance (black line: median)")
    return _save(fig, path)


def plot_segments(evaluations: Sequence[Evaluation], path: str | PathLike) -> Path:
    """KITTI-style error against segment length: translation [%] and rotation [deg/100 m], the
    mean over pairs (markers) with the interquartile range (band)."""
    fig = _figure(9, 6.5)
    ax_t, ax_r = fig.subplots(2, 1, sharex=True)
    any_data = False
    for ev, color in zip(evaluations, _colors(len(evaluations)), strict=True):
        for ax, series in ((ax_t, ev.segment_trans_pct), (ax_r, ev.segment_rot_deg_per_100m)):
            if not series:
                continue
            any_data = True
            lengths = np.array(sorted(series))
            values = [series[d] for d in lengths]
            mean = np.array([np.mean(v) for v in values])
            q1 = np.array([np.percentile(v, 25) for v in values])
            q3 = np.array([np.percentile(v, 75) for v in values])
            label = ev.metrics.label if ax is ax_t else None
            # The mean (KITTI's figure, the table's) may lie outside the quartiles of a skewed
            # distribution, so the interquartile range is a band, not an error bar about the mean.
            ax.fill_between(lengths, q1, q3, color=color, alpha=0.2, lw=0)
            ax.plot(lengths, mean, "o-", color=color, ms=4, label=label)
    if not any_data:
        reasons = {ev.metrics.pct_note or ev.metrics.frames.get("note", "") for ev in evaluations} - {""}
        _centered_note(ax_t, "no segment errors:\n" + "\n".join(r[:90] for r in reasons), fontsize=8)
    ax_t.set_ylabel("translation error [%]")
    ax_r.set_ylabel("rotation error [deg/100 m]")
    ax_r.set_xlabel("segment length [m] (10–50 % of the matched path)")
    ax_t.set_title("KITTI-style relative error (mean; band: interquartile range)")
    return _finish_error_pair(fig, ax_t, ax_r, len(evaluations), path)


def _save(fig: Figure, path: str | PathLike) -> Path:
    path = Path(path)
    # A lighter zlib level: the plots are written on every evaluation, and size matters less.
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 3})
    return path
