"""The scaling study's outputs: Table 1 (Markdown and CSV, SI and the paper's units) and Figure 1
(noise of the virtual IMU against N, with the single MEMS IMU, the tactical IMU and 1/√N)."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from vimu.fusion.noise_predict import QUANTITIES, ScalingStudy, StudyRow

DPI = 120
_DEG = 180.0 / np.pi
#: SI → the paper's units: √h = 60 √s; 1/h = 1/3600 s.
PAPER_UNITS: dict[str, tuple[str, str, float]] = {
    # quantity: (column name, unit, factor from SI)
    "gyro_white": ("ARW", "deg/sqrt(h)", _DEG * 60.0),
    "accel_white": ("VRW", "m/s/sqrt(h)", 60.0),
    "gyro_walk": ("gyro RRW", "deg/h/sqrt(h)", _DEG * 3600.0 * 60.0),
    "accel_walk": ("accel RRW", "m/s/h/sqrt(h)", 3600.0 * 60.0),
}
_ORDER = ("gyro_white", "accel_white", "gyro_walk", "accel_walk")


def _mean(values: np.ndarray) -> float:
    """Axis mean of identified values; NaN if no axis identified the term."""
    v = np.asarray(values, dtype=float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def _cell(value: float, upper: float | None = None) -> str:
    if np.isfinite(value):
        return f"{value:.3e}"
    return f"n.i. (<{upper:.2e})" if upper is not None and np.isfinite(upper) else "n.i."


def table_markdown(study: ScalingStudy) -> str:
    """Table 1: axis means of the fitted noise, SI and the paper's units, with the prediction."""
    cfg = study.config
    head = [
        "# Table 1 — single MEMS IMU, tactical IMU and the virtual IMU of N MEMS IMUs",
        "",
        f"Static simulation ({cfg['noise']}): MEMS preset `{cfg['mems_preset']}`, tactical preset "
        f"`{cfg['tactical_preset']}`, layout `{cfg['layout']}` (spacing {cfg['spacing_m']} m, virtual frame "
        f"`{cfg['reference']}`), "
        f"{cfg['duration_s']:g} s at {cfg['rate_hz']:g} Hz (tactical {cfg['tactical_duration_s']:g} s), "
        f"seed {cfg['seed']}. Values are the IEEE 952 fit of each simulated output, mean of the three "
        "axes; `n.i.` = not identified in the record (upper bound given); `pred.` = predicted from the "
        "member IMUs' fits through the fusion map; `inj.` = the injected noise through the map.",
        "",
    ]
    cols = ["IMU"]
    for q in _ORDER:
        name, unit, _ = PAPER_UNITS[q]
        cols += [f"{name} [{QUANTITIES[q][3]}]", f"{name} [{unit}]"]
    cols += ["ARW pred. [rad/sqrt(s)]", "VRW pred. [m/s/sqrt(s)]", "ARW inj. [rad/sqrt(s)]"]
    cols += ["ARW x sqrt(N) / ARW(1)"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    arw1 = next(_mean(r.fitted["gyro_white"]) for r in study.rows if r.kind == "virtual" and r.n_imus == 1)
    for r in study.rows:
        cells = [r.label]
        for q in _ORDER:
            v, ub = _mean(r.fitted[q]), float(np.nanmax(r.upper[q]))
            factor = PAPER_UNITS[q][2]
            cells += [_cell(v, ub), _cell(v * factor, ub * factor)]
        pred = ["", ""] if r.predicted is None else [f"{np.mean(r.predicted[q]):.3e}" for q in _ORDER[:2]]
        ratio = (
            f"{_mean(r.fitted['gyro_white']) * np.sqrt(r.n_imus) / arw1:.3f}" if r.kind == "virtual" else ""
        )
        cells += [*pred, f"{np.mean(r.injected['gyro_white']):.3e}", ratio]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(head + lines) + "\n"


def table_csv(study: ScalingStudy) -> str:
    """Per-axis table: one row per IMU × quantity × axis, SI and paper units, fit/upper/pred/injected."""
    header = (
        "imu,kind,n_imus,quantity,axis,unit,fitted,upper_bound,predicted,injected,paper_unit,"
        "fitted_paper_unit"
    )
    rows = [header]
    for r in study.rows:
        for q in _ORDER:
            _, unit_paper, factor = PAPER_UNITS[q]
            for k, axis in enumerate("xyz"):
                pred = "" if r.predicted is None else repr(float(r.predicted[q][k]))
                fitted = r.fitted[q][k]
                rows.append(
                    ",".join(
                        [
                            f'"{r.label}"',
                            r.kind,
                            str(r.n_imus),
                            q,
                            axis,
                            QUANTITIES[q][3],
                            "" if not np.isfinite(fitted) else repr(float(fitted)),
                            repr(float(r.upper[q][k])),
                            pred,
                            repr(float(r.injected[q][k])),
                            unit_paper,
                            "" if not np.isfinite(fitted) else repr(float(fitted * factor)),
                        ]
                    )
                )
    return "\n".join(rows) + "\n"


def _virtual(study: ScalingStudy) -> list[StudyRow]:
    return [r for r in study.rows if r.kind == "virtual"]


def plot_scaling(study: ScalingStudy, path: str | PathLike) -> Path:
    """Write :func:`scaling_figure` as PNG to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    scaling_figure(study).savefig(path, dpi=DPI)
    return path


def scaling_figure(study: ScalingStudy) -> Figure:
    """Figure 1: fitted (markers, per-axis range as error bar) and predicted noise of the virtual IMU
    against N for each quantity, upper bounds (open downward triangles) where no axis identified the
    term; 1/√N from N = 1; single MEMS and tactical IMU as lines. The N axis has a tick at every
    integer."""
    rows = _virtual(study)
    mems = next(r for r in study.rows if r.kind == "mems")
    tactical = next(r for r in study.rows if r.kind == "tactical")
    ns = np.array([r.n_imus for r in rows], dtype=float)
    fig = Figure(figsize=(11, 8.8), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    for ax, q in zip(axes, _ORDER, strict=True):
        name, unit_paper, factor = PAPER_UNITS[q]
        fitted = np.array([r.fitted[q] for r in rows]) * factor
        mean = np.array([_mean(f) for f in fitted])
        ok = np.isfinite(mean)
        # Axis range of the identified rows only (an all-NaN row has none).
        lo, hi = np.full_like(mean, np.nan), np.full_like(mean, np.nan)
        lo[ok], hi[ok] = np.nanmin(fitted[ok], axis=1), np.nanmax(fitted[ok], axis=1)
        ax.errorbar(
            ns[ok],
            mean[ok],
            yerr=[mean[ok] - lo[ok], hi[ok] - mean[ok]],
            fmt="o",
            ms=4,
            color="C0",
            capsize=2,
            label="virtual IMU, fitted (axis mean, range)",
        )
        # Not identified on any axis: the fit's upper bound, drawn as a bound (a downward marker).
        upper = np.array([np.nanmax(r.upper[q]) if np.isfinite(r.upper[q]).any() else np.nan for r in rows])
        bound = ~ok & np.isfinite(upper)
        if bound.any():
            ax.plot(
                ns[bound],
                upper[bound] * factor,
                "v",
                mfc="none",
                color="C0",
                ms=7,
                label="virtual IMU, not identified: upper bound",
            )
        pred = [np.mean(r.predicted[q]) if r.predicted is not None else _mean(r.fitted[q]) for r in rows]
        ax.plot(
            ns, np.array(pred) * factor, "s", mfc="none", color="C1", ms=6, label="predicted from member fits"
        )
        base = _mean(mems.fitted[q]) * factor
        if np.isfinite(base):
            grid = np.linspace(1, ns.max(), 200)
            ax.plot(grid, base / np.sqrt(grid), "-", color="0.5", lw=1, label="single MEMS / sqrt(N)")
            ax.axhline(base, color="C3", ls="--", lw=1, label="single MEMS IMU")
        tac = _mean(tactical.fitted[q]) * factor
        if np.isfinite(tac):
            ax.axhline(tac, color="k", ls=":", lw=1.2, label="tactical IMU")
        injected = np.array([np.mean(r.injected[q]) for r in rows]) * factor
        ax.plot(ns, injected, "-", color="C2", lw=0.8, label="injected noise through the fusion map")
        ax.set_xscale("log")
        ax.set_yscale("log")
        # A tick at every N; on the log axis labels above 10 would collide, so there only every
        # fourth and the last are labelled.
        ticks = list(range(int(ns.min()), int(ns.max()) + 1))
        shown = [str(n) if n <= 10 or n % 4 == 0 or n == ticks[-1] else "" for n in ticks]
        ax.set_xticks(ticks, shown, fontsize=8)
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xlabel("number of MEMS IMUs N")
        ax.set_ylabel(f"{name} [{unit_paper}]")
        ax.set_title(name, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    cfg = study.config
    fig.suptitle(
        f"Virtual IMU noise vs N ({cfg['layout']} layout, {cfg['mems_preset']} vs {cfg['tactical_preset']}, "
        f"{cfg['duration_s']:g} s static, seed {cfg['seed']})",
        fontsize=11,
    )
    # One legend for the four panels, below them, so it covers no data.
    entries: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    fig.legend(entries.values(), entries.keys(), loc="outside lower center", ncols=3, fontsize=8)
    return fig
