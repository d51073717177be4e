"""Statistics over a sweep's runs: per configuration over seeds, and paired IMU-source comparisons.

Per run (:func:`run_metrics`, in the run's own process): ATE/RPE with :func:`vimu.eval.metrics.evaluate`
(evo), and the KITTI-style relative error: for each segment length Δ, the mean over all pose
pairs Δ of ground-truth travel apart of ``‖t(E)‖ / Δ`` (in %) and ``angle(E) / Δ`` (deg/m),
and the mean over the pairs of every length (KITTI's odometry score, on shorter segments).

Per configuration (every axis value but the seed): mean, median, sample std and the 95 %
confidence interval of the mean (Student t, n − 1 degrees of freedom) of each metric over its
seeds. Paired comparison of two IMU sources: runs on the same dataset and seed with every other
axis equal; differences A − B, wins, and the Wilcoxon signed-rank p (scipy, two-sided).

Outputs (:func:`write_summary`): ``summary.csv``, ``summary.tex``, ``metrics.json``,
``ate_boxplot.png``, ``ate_vs_imus.png`` and a self-contained ``report.html``.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.version import __version__

DPI = 110
PLOTS = {"boxplot": "ate_boxplot.png", "scaling": "ate_vs_imus.png"}


def _kitti(ev, deltas: Sequence[float]) -> dict:
    per = {}
    trans_all, rot_all = [], []
    for d in deltas:
        d = float(d)
        if d not in ev.rpe_trans_m:
            per[f"{d:g}"] = None
            continue
        t = ev.rpe_trans_m[d] / d
        r = np.rad2deg(ev.rpe_rot_rad[d]) / d
        trans_all.append(t)
        rot_all.append(r)
        per[f"{d:g}"] = {
            "trans_pct": 100.0 * float(np.mean(t)),
            "rot_deg_per_m": float(np.mean(r)),
            "n": int(t.size),
        }
    if not trans_all:
        return {"segments": per, "trans_pct": None, "rot_deg_per_m": None}
    return {
        "segments": per,
        "trans_pct": 100.0 * float(np.mean(np.concatenate(trans_all))),
        "rot_deg_per_m": float(np.mean(np.concatenate(rot_all))),
    }


def _numeric(block) -> dict[str, float]:
    """Top-level numbers (and counts of lists) of a run.json block, for averaging."""
    out: dict[str, float] = {}
    if isinstance(block, dict):
        for k, v in block.items():
            if isinstance(v, bool):
                out[k] = float(v)
            elif isinstance(v, int | float) and math.isfinite(v):
                out[k] = float(v)
            elif isinstance(v, list):
                out[f"{k}_count"] = float(len(v))
    elif isinstance(block, list):
        out["events"] = float(len(block))
    return out


def run_metrics(gt, est, *, label: str, settings: dict, run_json: dict) -> dict:
    """``eval.json`` of one run: evo ATE/RPE, KITTI-style % error, vision health and FDIR events.

    gt, est: vimu ``PoseTrajectory`` (body in world, int64 ns); settings: the sweep's ``eval``.
    """
    from vimu.eval.metrics import evaluate
    from vimu.eval.trajectory import to_evo

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # RPE lengths longer than a short run are reported as None
        ev = evaluate(
            to_evo(gt),
            to_evo(est),
            label=label,
            alignment=settings["align"],
            max_diff_s=settings["max_diff_s"],
            deltas_m=settings["rpe_deltas_m"],
        )
    m = ev.metrics
    return {
        "label": label,
        "mode": run_json.get("mode"),
        "ate_rmse_m": m.ape_trans_m.rmse,
        "ate_pct_of_path": m.ate_rmse_pct_of_path,
        "ate_rot_rmse_deg": float(np.rad2deg(m.ape_rot_rad.rmse)),
        "path_m": m.gt_path_length_m,
        "rpe_trans_rmse_m": {f"{r.delta_m:g}": None if r.trans_m is None else r.trans_m.rmse for r in m.rpe},
        "kitti": _kitti(ev, settings["rpe_deltas_m"]),
        "vision": run_json.get("vision"),
        "fdir": run_json.get("fdir"),
        "stats": run_json.get("stats", {}),
        "metrics": m.to_dict(),
    }


@dataclass(frozen=True)
class Stat:
    """Mean, median, sample std and 95 % CI of the mean over n values (CI None below n = 2)."""

    n: int
    mean: float
    median: float
    std: float
    ci95_lo: float | None
    ci95_hi: float | None

    @classmethod
    def of(cls, values: Sequence[float]) -> Stat | None:
        v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
        if v.size == 0:
            return None
        mean = float(v.mean())
        std = float(v.std(ddof=1)) if v.size > 1 else 0.0
        if v.size > 1:
            from scipy import stats  # here: a run's own process needs none of scipy.stats

            half = float(stats.t.ppf(0.975, v.size - 1)) * std / math.sqrt(v.size)
            lo, hi = mean - half, mean + half
        else:
            lo = hi = None
        return cls(int(v.size), mean, float(np.median(v)), std, lo, hi)

    def as_dict(self) -> dict:
        return self.__dict__.copy()


def _metric_values(ev: dict, deltas: Sequence[float]) -> dict[str, float | None]:
    out = {
        "ate_rmse_m": ev["ate_rmse_m"],
        "ate_pct_of_path": ev["ate_pct_of_path"],
        "kitti_trans_pct": ev["kitti"]["trans_pct"],
        "kitti_rot_deg_per_m": ev["kitti"]["rot_deg_per_m"],
    }
    for d in deltas:
        out[f"rpe_{d:g}m_rmse_m"] = ev["rpe_trans_rmse_m"].get(f"{d:g}")
    for k, v in _numeric(ev.get("vision")).items():
        out[f"vision_{k}"] = v
    fdir = ev.get("fdir")
    if fdir is not None:
        events = fdir.get("events") if isinstance(fdir, dict) else fdir
        out["fdir_events"] = float(len(events)) if isinstance(events, list) else None
        for k, v in _numeric(fdir if isinstance(fdir, dict) else None).items():
            out[f"fdir_{k}"] = v
    return out


@dataclass
class Summary:
    """Everything the sweep's report shows (``metrics.json`` is :meth:`as_dict`)."""

    name: str
    axes: list[str]
    deltas: list[float]
    configurations: list[dict]
    paired: list[dict]
    runs: list[dict]
    failed: list[dict]

    def as_dict(self) -> dict:
        return {
            "sweep": self.name,
            "vimu_version": __version__,
            "axes": self.axes,
            "rpe_deltas_m": self.deltas,
            "statistics": "per configuration over seeds: mean, median, sample std, 95 % CI of the mean "
            "(Student t); paired: same dataset and seed, differences A - B, Wilcoxon signed-rank p",
            "configurations": self.configurations,
            "paired": self.paired,
            "runs": self.runs,
            "failed": self.failed,
        }


def _config_name(axes: dict[str, str], shown: list[str]) -> str:
    return " · ".join(axes[a] for a in shown) or "all"


def summarize(index: dict, out: str | PathLike) -> Summary:
    """Aggregate the runs listed in ``sweep.json`` (``index``) whose folders are in ``out``."""
    out = Path(out)
    deltas = [float(d) for d in index["eval"]["rpe_deltas_m"]]
    records = index["runs"]
    axes = list(records[0]["axes"]) if records else []
    # Axes with one value everywhere are the same for every configuration: not shown in names.
    varying = [a for a in axes if len({r["axes"][a] for r in records}) > 1]
    runs, failed = [], []
    for rec in records:
        if rec["status"] != "done":
            failed.append({k: rec.get(k) for k in ("run_id", "label", "status", "error", "stderr_tail")})
            continue
        ev = json.loads((out / rec["folder"] / "eval.json").read_text())
        runs.append(
            {
                "run_id": rec["run_id"],
                "label": rec["label"],
                "axes": rec["axes"],
                "seed": rec["seed"],
                "n_imus": rec["n_imus"],
                "values": _metric_values(ev, deltas),
            }
        )
    groups: dict[tuple, list[dict]] = {}
    for rec in records:
        groups.setdefault(tuple(rec["axes"][a] for a in axes), [])
    for run in runs:
        groups[tuple(run["axes"][a] for a in axes)].append(run)
    configurations = []
    for key, members in groups.items():
        axes_values = dict(zip(axes, key, strict=True))
        all_records = [r for r in records if tuple(r["axes"][a] for a in axes) == key]
        names = sorted({k for m in members for k in m["values"]}, key=_metric_order)
        statistics = {k: Stat.of([m["values"].get(k) for m in members]) for k in names}
        configurations.append(
            {
                "configuration": _config_name(axes_values, varying),
                "axes": axes_values,
                "n_imus": all_records[0]["n_imus"],
                "n_runs": len(members),
                "n_failed": len(all_records) - len(members),
                "seeds": [m["seed"] for m in members],
                "stats": {k: None if s is None else s.as_dict() for k, s in statistics.items()},
            }
        )
    return Summary(
        index.get("name", "sweep"), axes, deltas, configurations, _paired(runs, axes), runs, failed
    )


def _metric_order(name: str) -> tuple:
    first = ["ate_rmse_m", "ate_pct_of_path"]
    return (first.index(name) if name in first else len(first), name)


def _paired(
    runs: list[dict], axes: list[str], metric: str = "ate_rmse_m", max_sources: int = 8
) -> list[dict]:
    """Every pair of IMU sources (or each against the first, past ``max_sources``) per context."""
    if "imu_source" not in axes:
        return []
    from scipy import stats

    others = [a for a in axes if a != "imu_source"]
    contexts: dict[tuple, dict[str, dict]] = {}
    for r in runs:
        ctx = tuple(r["axes"][a] for a in others)
        contexts.setdefault(ctx, {}).setdefault(r["axes"]["imu_source"], {})[r["seed"]] = r["values"].get(
            metric
        )
    out = []
    for ctx, by_source in contexts.items():
        names = list(by_source)
        pairs = (
            [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
            if len(names) <= max_sources
            else [(names[0], b) for b in names[1:]]
        )
        for a, b in pairs:
            seeds = sorted(
                (
                    s
                    for s in set(by_source[a]) & set(by_source[b])
                    if by_source[a][s] is not None and by_source[b][s] is not None
                ),
                key=lambda s: (s is None, s),
            )
            if not seeds:
                continue
            va = np.array([by_source[a][s] for s in seeds])
            vb = np.array([by_source[b][s] for s in seeds])
            diff = va - vb
            p = None
            if np.any(diff != 0):
                try:
                    p = float(stats.wilcoxon(va, vb).pvalue)
                except ValueError:
                    p = None
            out.append(
                {
                    "context": dict(zip(others, ctx, strict=True)),
                    "a": a,
                    "b": b,
                    "metric": metric,
                    "n": len(seeds),
                    "seeds": seeds,
                    "mean_diff": float(diff.mean()),
                    "median_diff": float(np.median(diff)),
                    "wins_a": int((diff < 0).sum()),
                    "wins_b": int((diff > 0).sum()),
                    "ties": int((diff == 0).sum()),
                    "wilcoxon_p": p,
                }
            )
    return out


# ---- files ----------------------------------------------------------------------------------

_CSV_STATS = ("mean", "median", "std", "ci95_lo", "ci95_hi")


def _csv_metrics(summary: Summary) -> list[str]:
    names: list[str] = []
    for c in summary.configurations:
        names += [k for k in c["stats"] if k not in names]
    return sorted(names, key=_metric_order)


def summary_csv(summary: Summary) -> str:
    metrics = _csv_metrics(summary)
    header = ["configuration", *summary.axes, "n_imus", "n_runs", "n_failed"]
    header += [f"{m}_{s}" for m in metrics for s in _CSV_STATS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for c in summary.configurations:
        row = [
            c["configuration"],
            *(c["axes"][a] for a in summary.axes),
            c["n_imus"],
            c["n_runs"],
            c["n_failed"],
        ]
        for m in metrics:
            s = c["stats"].get(m)
            row += ["" if s is None or s[k] is None else repr(float(s[k])) for k in _CSV_STATS]
        w.writerow(row)
    return buf.getvalue()


def _fmt(s: dict | None, key: str = "mean", digits: int = 4) -> str:
    return "n/a" if s is None or s.get(key) is None else f"{s[key]:.{digits}f}"


def _ci(s: dict | None, digits: int = 4) -> str:
    if s is None:
        return "n/a"
    if s["ci95_lo"] is None:
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} [{s['ci95_lo']:.{digits}f}, {s['ci95_hi']:.{digits}f}]"


def table(summary: Summary) -> tuple[list[str], list[list[str]]]:
    """The human table: one row per configuration."""
    d = f"{summary.deltas[-1]:g}"
    header = [
        "configuration",
        "IMUs",
        "runs",
        "ATE mean [m] (95% CI)",
        "ATE median [m]",
        "ATE std [m]",
        "ATE [% path]",
        f"RPE {d} m [m]",
        "KITTI t [%]",
        "KITTI r [deg/m]",
    ]
    extra = sorted(
        {k for c in summary.configurations for k in c["stats"] if k.startswith(("vision_", "fdir_"))}
    )
    header += extra
    rows = []
    for c in summary.configurations:
        st = c["stats"]
        runs = f"{c['n_runs']}" + (f" (+{c['n_failed']} failed)" if c["n_failed"] else "")
        rows.append(
            [
                c["configuration"],
                str(c["n_imus"]),
                runs,
                _ci(st.get("ate_rmse_m")),
                _fmt(st.get("ate_rmse_m"), "median"),
                _fmt(st.get("ate_rmse_m"), "std"),
                _fmt(st.get("ate_pct_of_path"), digits=3),
                _fmt(st.get(f"rpe_{d}m_rmse_m")),
                _fmt(st.get("kitti_trans_pct"), digits=3),
                _fmt(st.get("kitti_rot_deg_per_m"), digits=4),
            ]
            + [_fmt(st.get(k), digits=3) for k in extra]
        )
    return header, rows


def paired_table(summary: Summary) -> tuple[list[str], list[list[str]]]:
    header = [
        "context",
        "A",
        "B",
        "pairs",
        "mean A−B [m]",
        "median A−B [m]",
        "A lower",
        "B lower",
        "Wilcoxon p",
    ]
    rows = []
    for p in summary.paired:
        ctx = " · ".join(v for k, v in p["context"].items() if k != "perturb" or v != "none")
        rows.append(
            [
                ctx,
                p["a"],
                p["b"],
                str(p["n"]),
                f"{p['mean_diff']:+.4f}",
                f"{p['median_diff']:+.4f}",
                str(p["wins_a"]),
                str(p["wins_b"]),
                "n/a" if p["wilcoxon_p"] is None else f"{p['wilcoxon_p']:.3g}",
            ]
        )
    return header, rows


_TEX = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "_": r"\_",
    "#": r"\#",
    "$": r"\$",
    "{": r"\{",
    "}": r"\}",
    "·": r"$\cdot$",
    "−": "-",
    "~": r"\~{}",
    "^": r"\^{}",
}


def _tex_escape(text: str) -> str:
    return "".join(_TEX.get(ch, ch) for ch in text)


def summary_tex(summary: Summary) -> str:
    header, rows = table(summary)
    header, rows = header[:10], [r[:10] for r in rows]
    lines = [
        "% vimu sweep summary: ATE/RPE over seeds, mean with 95 % CI (Student t)",
        r"\begin{tabular}{l" + "r" * (len(header) - 1) + "}",
        r"\hline",
        " & ".join(_tex_escape(h) for h in header) + r" \\",
        r"\hline",
    ]
    lines += [" & ".join(_tex_escape(c) for c in r) + r" \\" for r in rows]
    lines += [r"\hline", r"\end{tabular}", ""]
    return "\n".join(lines)


def plot_boxplot(summary: Summary, path: Path) -> Path:
    from matplotlib.figure import Figure

    confs = summary.configurations
    by = {
        c["configuration"]: [
            r["values"]["ate_rmse_m"]
            for r in summary.runs
            if tuple(r["axes"][a] for a in summary.axes) == tuple(c["axes"][a] for a in summary.axes)
        ]
        for c in confs
    }
    labels = [c["configuration"] for c in confs]
    fig = Figure(figsize=(max(6.0, 0.7 * len(labels) + 2), 5.0))
    ax = fig.add_subplot()
    data = [[v for v in by[k] if v is not None] or [np.nan] for k in labels]
    ax.boxplot(data, widths=0.6)
    for k, vals in enumerate(data, start=1):
        ax.plot(
            np.full(len(vals), k) + np.linspace(-0.12, 0.12, len(vals)),
            vals,
            "o",
            ms=3,
            color="C1",
            alpha=0.8,
        )
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("ATE RMSE [m]")
    ax.set_title(f"ATE per configuration over seeds ({summary.name})")
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def plot_scaling(summary: Summary, path: Path) -> Path:
    """Mean ATE with its 95 % CI against the number of fused IMUs, one colour per context."""
    from matplotlib.figure import Figure

    others = [a for a in summary.axes if a not in ("imu_source",)]
    contexts: dict[tuple, list[dict]] = {}
    for c in summary.configurations:
        contexts.setdefault(tuple(c["axes"][a] for a in others), []).append(c)
    varying = [a for a in others if len({c["axes"][a] for c in summary.configurations}) > 1]
    fig = Figure(figsize=(7.5, 5.0))
    ax = fig.add_subplot()
    for k, (ctx, confs) in enumerate(contexts.items()):
        color = f"C{k % 10}"
        pts = [(c["n_imus"], c["stats"].get("ate_rmse_m")) for c in confs if c["stats"].get("ate_rmse_m")]
        if not pts:
            continue
        ns = np.array([n for n, _ in pts], dtype=float)
        # Configurations with the same N (e.g. every single IMU) side by side, not on top of each other.
        rank = np.array([np.sum(ns[:i] == n) for i, n in enumerate(ns)])
        count = np.array([np.sum(ns == n) for n in ns])
        x = ns + 0.08 * (rank - (count - 1) / 2)
        mean = np.array([s["mean"] for _, s in pts])
        lo = np.array([s["mean"] if s["ci95_lo"] is None else s["ci95_lo"] for _, s in pts])
        hi = np.array([s["mean"] if s["ci95_hi"] is None else s["ci95_hi"] for _, s in pts])
        name = " · ".join(dict(zip(others, ctx, strict=True))[a] for a in varying) or "mean over seeds"
        ax.errorbar(
            x,
            mean,
            yerr=[mean - lo, hi - mean],
            fmt="o",
            color=color,
            capsize=3,
            ms=5,
            label=name + " (95% CI)",
        )
        uniq = np.unique(ns)
        ax.plot(uniq, [mean[ns == n].mean() for n in uniq], "-", color=color, lw=1, alpha=0.7)
    ax.set_xlabel("number of fused IMUs N")
    ax.set_ylabel("ATE RMSE [m]")
    ax.set_xticks(sorted({c["n_imus"] for c in summary.configurations}))
    ax.set_title("ATE against the number of fused IMUs")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def _html_table(header: list[str], rows: list[list[str]]) -> str:
    out = [
        '<div class="scroll"><table>',
        "<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>",
    ]
    out += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows]
    return "".join(out) + "</table></div>"


def report_html(summary: Summary, pngs: dict[str, Path], command: str | None = None) -> str:
    header, rows = table(summary)
    parts = [
        f"<h1>Sweep: {html.escape(summary.name)}</h1>",
        f"<p>{len(summary.runs)} runs done, {len(summary.failed)} failed, "
        f"{len(summary.configurations)} configurations. ATE = RMSE of the translation error after "
        f"alignment; statistics over seeds (mean with the 95&nbsp;% confidence interval of the mean, "
        f"Student t); KITTI-style error = mean relative error over segments of "
        f"{', '.join(f'{d:g}' for d in summary.deltas)} m of ground-truth travel.</p>",
        "<h2>Configurations</h2>",
        _html_table(header, rows),
    ]
    if summary.paired:
        parts += ["<h2>Paired comparisons (same dataset and seed)</h2>", _html_table(*paired_table(summary))]
    if summary.failed:
        items = "".join(
            f"<li><b>{html.escape(f['label'])}</b> ({html.escape(f['run_id'])}): "
            f"{html.escape(str(f.get('error') or ''))}"
            + (f"<pre>{html.escape(f['stderr_tail'])}</pre>" if f.get("stderr_tail") else "")
            + "</li>"
            for f in summary.failed
        )
        parts += ["<h2>Failed runs</h2>", f"<ul>{items}</ul>"]
    titles = {
        "boxplot": "ATE per configuration over seeds",
        "scaling": "ATE against the number of fused IMUs",
    }
    for key, path in pngs.items():
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        parts.append(
            f'<figure><img alt="{titles[key]}" src="data:image/png;base64,{data}">'
            f"<figcaption>{titles[key]}</figcaption></figure>"
        )
    if command:
        parts.append(f"<p>Produced by: <code>{html.escape(command)}</code></p>")
    parts.append(f"<p><small>vimu {__version__}</small></p>")
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
        ".scroll{overflow-x:auto;max-width:100%}table{border-collapse:collapse;font-size:0.85em}"
        "th,td{border:1px solid #bbb;padding:0.3em 0.5em;text-align:right}"
        "th:first-child,td:first-child{text-align:left}th{background:#eee}"
        "img{max-width:100%;height:auto}figure{margin:1.5em 0}figcaption{color:#555}"
        "pre{white-space:pre-wrap;word-break:break-all;background:#f6f6f6;padding:0.5em}"
        "code{word-break:break-all}"
    )
    csp = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<meta http-equiv="Content-Security-Policy" content="{csp}">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>vimu sweep {html.escape(summary.name)}</title><style>{style}</style></head><body>"
        + "".join(parts)
        + "</body></html>\n"
    )


@dataclass(frozen=True)
class SummaryFiles:
    summary_csv: Path
    summary_tex: Path
    metrics_json: Path
    report_html: Path
    plots: dict[str, Path]


def write_summary(summary: Summary, out: str | PathLike, command: str | None = None) -> SummaryFiles:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.csv").write_text(summary_csv(summary))
    (out / "summary.tex").write_text(summary_tex(summary))
    (out / "metrics.json").write_text(json.dumps(summary.as_dict(), indent=1) + "\n")
    pngs = {}
    if summary.runs:
        pngs["boxplot"] = plot_boxplot(summary, out / PLOTS["boxplot"])
        pngs["scaling"] = plot_scaling(summary, out / PLOTS["scaling"])
    (out / "report.html").write_text(report_html(summary, pngs, command))
    return SummaryFiles(
        out / "summary.csv", out / "summary.tex", out / "metrics.json", out / "report.html", pngs
    )
