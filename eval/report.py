"""The evaluation report folder: ``metrics.json``, ``report.md``, PNG plots, ``report.html``.

``metrics.json`` is machine-readable and SI (m, rad, s); ``report.md`` and ``report.html``
are for people (rotations in degrees, labelled). ``report.html`` embeds its images as
base64 so the one file can be mailed or archived on its own.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.version import __version__
from vimu.eval import plots
from vimu.eval.metrics import ConfigurationMetrics, Evaluation

PLOT_FILES = {
    "trajectories": "trajectories_xy.png",
    "error_over_time": "ape_over_time.png",
    "rpe": "rpe_boxplots.png",
}


@dataclass(frozen=True)
class ReportFiles:
    """Paths of everything :func:`write_report` wrote."""

    metrics_json: Path
    report_md: Path
    report_html: Path
    plots: dict[str, Path]


def comparison_table(
    metrics: Sequence[ConfigurationMetrics], deltas_m: Sequence[float]
) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the configuration comparison (human units: m, deg)."""
    show_scale = any(m.alignment == "sim3" for m in metrics)
    header = [
        "configuration",
        "matched",
        "ATE RMSE [m]",
        "ATE RMSE [% path]",
        "ATE mean [m]",
        "ATE max [m]",
        "ATE rot RMSE [deg]",
    ]
    for d in deltas_m:
        header += [f"RPE {d:g} m RMSE [m]", f"RPE {d:g} m rot RMSE [deg]"]
    if show_scale:
        header.append("Sim3 scale")
    best = min(m.ape_trans_m.rmse for m in metrics) if metrics else None
    rows = []
    for m in metrics:
        ate = f"{m.ape_trans_m.rmse:.4f}"
        if len(metrics) > 1 and m.ape_trans_m.rmse == best:
            ate = f"**{ate}**"
        row = [
            m.label,
            f"{m.n_matched}/{m.n_est}",
            ate,
            "n/a" if m.ate_rmse_pct_of_path is None else f"{m.ate_rmse_pct_of_path:.3f}",
            f"{m.ape_trans_m.mean:.4f}",
            f"{m.ape_trans_m.max:.4f}",
            f"{np.rad2deg(m.ape_rot_rad.rmse):.3f}",
        ]
        by_delta = {r.delta_m: r for r in m.rpe}
        for d in deltas_m:
            r = by_delta.get(float(d))
            if r is None or r.trans_m is None:
                row += ["n/a", "n/a"]
            else:
                row += [f"{r.trans_m.rmse:.4f}", f"{np.rad2deg(r.rot_rad.rmse):.3f}"]
        if show_scale:
            row.append(f"{m.align_scale:.4f}")
        rows.append(row)
    return header, rows


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def text_table(header: list[str], rows: list[list[str]]) -> str:
    """Plain aligned columns for a terminal."""
    cells = [header] + [[c.replace("**", "") for c in row] for row in rows]
    widths = [max(len(r[k]) for r in cells) for k in range(len(header))]
    fmt = [
        r[0].ljust(widths[0]) + "  " + "  ".join(c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True))
        for r in cells
    ]
    return "\n".join([fmt[0], "-" * len(fmt[0])] + fmt[1:])


def _notes(metrics: Sequence[ConfigurationMetrics]) -> list[str]:
    notes = []
    for m in metrics:
        if m.n_matched < m.n_est:
            notes.append(
                f"{m.label}: {m.n_matched} of {m.n_est} estimated poses are evaluated: evo pairs each pose "
                f"of the sparser trajectory with the nearest stamp of the other within {m.max_diff_s} s."
            )
        notes += [f"{m.label}: RPE {r.delta_m:g} m: {r.note}." for r in m.rpe if r.note]
        notes += [f"{m.label}: {k.replace('_', ' ')}: {v}." for k, v in m.est_repairs.items()]
    return notes


def write_report(
    out_dir: str | PathLike,
    *,
    gt_source: str | PathLike,
    gt_xyz: np.ndarray,
    evaluations: Sequence[Evaluation],
    deltas_m: Sequence[float],
    gt_repairs: dict[str, int] | None = None,
    command: str | None = None,
) -> ReportFiles:
    """Write the report folder for ``evaluations`` (all with the same alignment and ground truth).

    gt_xyz: (m, 3) m, the full ground-truth path, drawn under the estimates.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = [ev.metrics for ev in evaluations]
    alignment = metrics[0].alignment
    deltas = [float(d) for d in deltas_m]

    summary = {
        "vimu_version": __version__,
        "ground_truth": str(gt_source),
        "ground_truth_repairs": dict(gt_repairs or {}),
        "alignment": alignment,
        "max_diff_s": metrics[0].max_diff_s,
        "t_offset_est_gt_s": metrics[0].t_offset_est_gt_s,
        "rpe_deltas_m": deltas,
        "rpe_pairs": "all pairs, chosen on ground-truth travelled distance (evo --all_pairs "
        "--pairs_from_reference, delta tolerance 10 %)",
        "units": {"trans": "m", "rot": "rad", "time": "s"},
        "configurations": [m.to_dict() for m in metrics],
    }
    metrics_json = out / "metrics.json"
    metrics_json.write_text(json.dumps(summary, indent=2) + "\n")

    pngs = {
        "trajectories": plots.plot_trajectories(gt_xyz, evaluations, out / PLOT_FILES["trajectories"]),
        "error_over_time": plots.plot_error_over_time(evaluations, out / PLOT_FILES["error_over_time"]),
        "rpe": plots.plot_rpe_boxplots(evaluations, deltas, out / PLOT_FILES["rpe"]),
    }

    header, rows = comparison_table(metrics, deltas)
    intro = (
        f"Ground truth: `{gt_source}`. Alignment: **{alignment}** "
        f"(applied to each estimate separately). Stamps associated within "
        f"{metrics[0].max_diff_s} s (estimate clock offset {metrics[0].t_offset_est_gt_s:g} s). "
        f"ATE = APE of the translation after alignment; RPE over "
        f"{', '.join(f'{d:g}' for d in deltas)} m of travelled ground-truth distance, all pairs. "
        f"Lowest ATE in bold."
    )
    notes = _notes(metrics)
    notes += [f"ground truth: {k.replace('_', ' ')}: {v}." for k, v in (gt_repairs or {}).items()]
    md = ["# Trajectory evaluation", "", intro, "", markdown_table(header, rows), ""]
    if notes:
        md += ["Notes:", ""] + [f"- {n}" for n in notes] + [""]
    md += [
        "![Trajectories, top view](" + PLOT_FILES["trajectories"] + ")",
        "",
        "![Absolute pose error over time](" + PLOT_FILES["error_over_time"] + ")",
        "",
        "![RPE boxplots](" + PLOT_FILES["rpe"] + ")",
        "",
    ]
    if command:
        md += ["Produced by:", "", f"    {command}", ""]
    report_md = out / "report.md"
    report_md.write_text("\n".join(md) + "\n")

    report_html = out / "report.html"
    report_html.write_text(_html(intro, header, rows, notes, pngs, command))
    return ReportFiles(metrics_json, report_md, report_html, pngs)


def _html(
    intro: str,
    header: list[str],
    rows: list[list[str]],
    notes: list[str],
    pngs: dict[str, Path],
    command: str | None,
) -> str:
    def cell(text: str, tag: str) -> str:
        if text.startswith("**") and text.endswith("**"):
            return f"<{tag}><b>{html.escape(text[2:-2])}</b></{tag}>"
        return f"<{tag}>{html.escape(text)}</{tag}>"

    def inline(text: str) -> str:
        # The intro's only markup is `code` and **bold**.
        out = html.escape(text)
        parts = out.split("`")
        out = "".join(f"<code>{p}</code>" if k % 2 else p for k, p in enumerate(parts))
        parts = out.split("**")
        return "".join(f"<b>{p}</b>" if k % 2 else p for k, p in enumerate(parts))

    table = ["<table>", "<tr>" + "".join(cell(h, "th") for h in header) + "</tr>"]
    table += ["<tr>" + "".join(cell(c, "td") for c in row) + "</tr>" for row in rows]
    table.append("</table>")
    images = []
    titles = {
        "trajectories": "Trajectories, top view",
        "error_over_time": "Absolute pose error over time",
        "rpe": "Relative pose error",
    }
    for key, path in pngs.items():
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        images.append(
            f'<figure><img alt="{titles[key]}" src="data:image/png;base64,{data}">'
            f"<figcaption>{titles[key]}</figcaption></figure>"
        )
    notes_html = ""
    if notes:
        notes_html = "<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>"
    cmd_html = f"<p>Produced by: <code>{html.escape(command)}</code></p>" if command else ""
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:0.9em}"
        "th,td{border:1px solid #bbb;padding:0.3em 0.6em;text-align:right}"
        "th:first-child,td:first-child{text-align:left}th{background:#eee}"
        "img{max-width:100%}figure{margin:1.5em 0}figcaption{color:#555}"
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>vimu trajectory evaluation</title><style>{style}</style></head><body>"
        f"<h1>Trajectory evaluation</h1><p>{inline(intro)}</p>{''.join(table)}{notes_html}"
        f"{''.join(images)}{cmd_html}<p><small>vimu {__version__}</small></p></body></html>\n"
    )
