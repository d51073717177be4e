"""The evaluation report folder: ``metrics.json``, ``report.md``, ``report.html``, tables, plots, TUMs.

``metrics.json`` is machine-readable and SI (m, rad, s); ``report.md`` and ``report.html`` are
for people (rotations in degrees, labelled). ``report.html`` embeds its images as base64 so the
one file can be mailed or archived on its own. ``table.csv`` and ``table.tex`` hold the
comparison table, ``aligned/LABEL.tum`` each aligned estimate (and ``aligned/ground_truth.tum``
the matched ground truth), so any other tool can re-plot them.

A number that would mislead is not printed: a percentage of a path shorter than
:data:`vimu.eval.metrics.MIN_PATH_PCT_M`, rotations and RPE between frames that differ
(:mod:`vimu.eval.frames`). Their cells read "—" with a numbered footnote giving the reason.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import re
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.version import __version__
from vimu.eval import plots
from vimu.eval.metrics import ConfigurationMetrics, Evaluation

#: Width of the default terminal table, columns.
TERMINAL_WIDTH = 100
#: Longest configuration label in the terminal table before it is shortened.
LABEL_WIDTH = 28
DASH = "—"
_SUPERSCRIPT = str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹")

PLOT_FILES = {
    "trajectories": "trajectories_xy.png",
    "error_map": "trajectory_error_xy.png",
    "error_over_time": "ape_over_time.png",
    "error_over_distance": "ape_over_distance.png",
    "xyz": "xyz_over_time.png",
    "rpy": "rpy_over_time.png",
    "rpe": "rpe_boxplots.png",
    "segments": "rpe_segments.png",
}
PLOT_TITLES = {
    "trajectories": "Trajectories, top view",
    "error_map": "Trajectory coloured by absolute position error",
    "error_over_time": "Absolute pose error over time",
    "error_over_distance": "Absolute position error along the travelled distance",
    "xyz": "Position x, y, z over time",
    "rpy": "Roll, pitch, yaw over time",
    "rpe": "Relative pose error",
    "segments": "KITTI-style relative error over segment lengths",
}


@dataclass(frozen=True)
class ReportFiles:
    """Paths of everything :func:`write_report` wrote."""

    metrics_json: Path
    report_md: Path
    report_html: Path
    plots: dict[str, Path]
    table_csv: Path | None = None
    table_tex: Path | None = None
    aligned_tum: dict[str, Path] | None = None


class _Footnotes:
    """Numbered reasons for withheld cells, numbered in order of first use."""

    def __init__(self) -> None:
        self.texts: list[str] = []

    def mark(self, text: str) -> str:
        if text not in self.texts:
            self.texts.append(text)
        return DASH + str(self.texts.index(text) + 1).translate(_SUPERSCRIPT)

    def lines(self) -> list[str]:
        return [f"{str(k + 1).translate(_SUPERSCRIPT)} {t}" for k, t in enumerate(self.texts)]


def _mean_segment(m: ConfigurationMetrics, key: str) -> float | None:
    values = [getattr(s, key) for s in m.segments if getattr(s, key) is not None]
    weights = [s.n_pairs for s in m.segments if getattr(s, key) is not None]
    return float(np.average(values, weights=weights)) if values else None


def comparison_table(
    metrics: Sequence[ConfigurationMetrics], deltas_m: Sequence[float], *, compact: bool = False
) -> tuple[list[str], list[list[str]], list[str]]:
    """Header, rows and footnotes of the configuration comparison (human units: m, deg, %).

    ``compact`` keeps the columns a terminal needs (ATE, its % of path and rotation, RPE
    translation per delta, the KITTI-style mean); the full table adds ATE mean/max, RPE rotation
    and the Sim(3) scale. Withheld cells read "—" with a footnote mark.
    """
    notes = _Footnotes()
    show_scale = any(m.alignment == "sim3" for m in metrics)
    if compact:
        header = ["configuration", "matched", "ATE [m]", "ATE [%]", "rot [deg]"]
        header += [f"RPE {d:g}m [m]" for d in deltas_m]
        header += ["KITTI t [%]", "KITTI r [deg/100m]"]
    else:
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
        header += ["KITTI t [%]", "KITTI r [deg/100 m]"]
        if show_scale:
            header.append("Sim3 scale")
    best = min(m.ape_trans_m.rmse for m in metrics) if metrics else None
    rows = []
    for m in metrics:
        frames_note = m.frames.get("note", "") if not m.rotation_comparable else ""
        ate = f"{m.ape_trans_m.rmse:.4f}"
        if len(metrics) > 1 and m.ape_trans_m.rmse == best:
            ate = f"**{ate}**"
        pct = notes.mark(m.pct_note) if m.pct_note else f"{m.ate_rmse_pct_of_path:.3f}"
        rot = notes.mark(frames_note) if frames_note else f"{np.rad2deg(m.ape_rot_rad.rmse):.3f}"
        row = [m.label, f"{m.n_matched}/{m.n_est}", ate, pct]
        if not compact:
            row += [f"{m.ape_trans_m.mean:.4f}", f"{m.ape_trans_m.max:.4f}"]
        row.append(rot)
        by_delta = {r.delta_m: r for r in m.rpe}
        for d in deltas_m:
            r = by_delta.get(float(d))
            if r is not None and r.trans_m is not None:
                cells = [f"{r.trans_m.rmse:.4f}", f"{np.rad2deg(r.rot_rad.rmse):.3f}"]
            else:
                reason = frames_note if frames_note else (r.note if r is not None else "not computed")
                cells = [notes.mark(reason)] * 2
            row += cells[:1] if compact else cells
        if m.pct_note:
            row += [notes.mark(m.pct_note)] * 2
        elif frames_note:
            row += [notes.mark(frames_note)] * 2
        else:
            t, r = _mean_segment(m, "trans_pct"), _mean_segment(m, "rot_deg_per_100m")
            row += [DASH if t is None else f"{t:.3f}", DASH if r is None else f"{r:.3f}"]
        if show_scale and not compact:
            row.append(f"{m.align_scale:.4f}")
        rows.append(row)
    return header, rows, notes.lines()


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def text_table(
    header: list[str], rows: list[list[str]], notes: Sequence[str] = (), *, max_width: int | None = None
) -> str:
    """Plain aligned columns for a terminal, then the footnotes.

    With ``max_width`` the labels are shortened to :data:`LABEL_WIDTH` characters and columns
    are dropped from the right until every line fits; a last line says how many were dropped.
    """
    cells = [header] + [[c.replace("**", "") for c in row] for row in rows]
    if max_width is not None:
        cells = [[_shorten(r[0], LABEL_WIDTH)] + r[1:] for r in cells]
    widths = [max(len(r[k]) for r in cells) for k in range(len(header))]
    keep = len(header)
    if max_width is not None:
        while keep > 2 and widths[0] + sum(w + 2 for w in widths[1:keep]) > max_width:
            keep -= 1
    fmt = [
        r[0].ljust(widths[0])
        + "  "
        + "  ".join(c.rjust(w) for c, w in zip(r[1:keep], widths[1:keep], strict=True))
        for r in cells
    ]
    out = [fmt[0], "-" * len(fmt[0])] + fmt[1:]
    wrap = max_width or 10_000
    if keep < len(header):
        dropped = ", ".join(header[keep:])
        more = f"({len(header) - keep} more columns: {dropped}; see --wide, table.csv, report.html)"
        out += textwrap.wrap(more, width=wrap, subsequent_indent="  ", break_on_hyphens=False)
    # A footnote whose cell was dropped is kept: it still explains the JSON.
    for n in notes:
        out += textwrap.wrap(n, width=wrap, subsequent_indent="  ", break_on_hyphens=False)
    return "\n".join(out)


def _shorten(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 1] + "…"


def table_csv(header: list[str], rows: list[list[str]], notes: Sequence[str]) -> str:
    """The comparison table as CSV (footnote marks kept in the cells, footnotes as ``#`` lines)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([[c.replace("**", "") for c in row] for row in rows])
    return buf.getvalue() + "".join(f"# {n}\n" for n in notes)


_TEX = {
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "\\": r"\textbackslash{}",
}


def _tex(text: str) -> str:
    out = "".join(_TEX.get(ch, ch) for ch in text)
    out = re.sub(r"—([⁰¹²³⁴⁵⁶⁷⁸⁹]+)", lambda m: r"---\textsuperscript{" + _digits(m[1]) + "}", out)
    return out.replace("—", "---")


def _digits(sup: str) -> str:
    return sup.translate(str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹", "0123456789"))


def table_tex(header: list[str], rows: list[list[str]], notes: Sequence[str]) -> str:
    """The comparison table as a LaTeX ``tabular`` (booktabs rules), lowest ATE in bold."""

    def cell(c: str) -> str:
        if c.startswith("**") and c.endswith("**"):
            return r"\textbf{" + _tex(c[2:-2]) + "}"
        return _tex(c)

    lines = [
        r"% vimu eval comparison table; needs \usepackage{booktabs}",
        r"\begin{tabular}{l" + "r" * (len(header) - 1) + "}",
        r"\toprule",
        " & ".join(_tex(h) for h in header) + r" \\",
        r"\midrule",
    ]
    lines += [" & ".join(cell(c) for c in row) + r" \\" for row in rows]
    lines += [r"\bottomrule", r"\end{tabular}"]
    lines += [r"% " + _digits(n[0]) + n[1:] for n in notes]
    return "\n".join(lines) + "\n"


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+-]+", "_", label).strip("_") or "run"


def _notes(metrics: Sequence[ConfigurationMetrics]) -> list[str]:
    notes = []
    for m in metrics:
        if m.n_matched < m.n_est:
            notes.append(
                f"{m.label}: {m.n_matched} of {m.n_est} estimated poses are evaluated: evo pairs each pose "
                f"of the sparser trajectory with the nearest stamp of the other within {m.max_diff_s} s."
            )
        if m.frames.get("extrinsic"):
            notes.append(f"{m.label}: {m.frames['note']}.")
        notes += [f"{m.label}: RPE {r.delta_m:g} m: {r.note}." for r in m.rpe if r.note and r.n_pairs == 0]
        notes += [f"{m.label}: {k.replace('_', ' ')}: {v}." for k, v in m.est_repairs.items()]
    return notes


def _noise_text(source: dict) -> str:
    noise = source.get("noise") or {}
    origin = source.get("noise_origin", "unknown origin")
    if not noise:
        return f"({origin})"
    short = {
        "gyro_white": "gyro white",
        "gyro_walk": "gyro walk",
        "accel_white": "accel white",
        "accel_walk": "accel walk",
    }
    parts = [f"{short.get(k, k)} {v:.3g}" for k, v in noise.items() if isinstance(v, int | float)]
    return f"{origin}: " + ", ".join(parts)


def run_info(ev: Evaluation, run) -> dict:
    """What the report says about one configuration beyond its errors (``run``: a
    :class:`vimu.runs.RunFolder`, or ``None`` for a bare TUM file)."""
    m = ev.metrics
    record = run.run if run is not None else {}
    source = record.get("imu_source") or {}
    timing = run.timing if run is not None else {}
    rtf = timing.get("realtime_factor_total")
    if run is not None and record:
        from vimu.runs import vision_summary

        vision = vision_summary(run)
    else:
        vision = "unknown (no run.json)"
    return {
        "label": m.label,
        "mode": record.get("mode", "unknown"),
        "imu_source": source.get("description") or source.get("name") or "unknown (no run.json)",
        "noise": _noise_text(source) if source else "unknown (no run.json)",
        "vision": vision.removeprefix("vision: "),
        "path_m": m.gt_path_length_m,
        "duration_s": m.duration_s,
        "realtime_factor": rtf if isinstance(rtf, int | float) else None,
        "frames": f"{m.frames.get('estimate', '?')} vs {m.frames.get('ground_truth', '?')}",
    }


INFO_HEADER = [
    "configuration",
    "mode",
    "IMU source",
    "noise model (densities, SI) and origin",
    "vision health",
    "path [m]",
    "duration [s]",
    "real-time factor",
    "frames (estimate vs ground truth)",
]


def _info_rows(infos: Sequence[dict]) -> list[list[str]]:
    return [
        [
            i["label"],
            i["mode"],
            i["imu_source"],
            i["noise"],
            i["vision"],
            f"{i['path_m']:.2f}",
            f"{i['duration_s']:.1f}",
            DASH if i["realtime_factor"] is None else f"{i['realtime_factor']:.2f}",
            i["frames"],
        ]
        for i in infos
    ]


def _segment_rows(metrics: Sequence[ConfigurationMetrics]) -> tuple[list[str], list[list[str]]]:
    header = ["configuration", "segment [m]", "of path [%]", "pairs", "t err [%]", "r err [deg/100 m]"]
    rows = []
    for m in metrics:
        for s in m.segments:
            rows.append(
                [
                    m.label,
                    f"{s.length_m:g}",
                    f"{100 * s.fraction:.0f}",
                    str(s.n_pairs),
                    f"{s.trans_pct:.3f}",
                    DASH if s.rot_deg_per_100m is None else f"{s.rot_deg_per_100m:.3f}",
                ]
            )
    return header, rows


def write_aligned(out_dir: Path, evaluations: Sequence[Evaluation]) -> dict[str, Path]:
    """``aligned/LABEL.tum`` per configuration (aligned estimate at its matched stamps) and
    ``aligned/ground_truth.tum`` (the first configuration's matched ground truth)."""
    from evo.tools import file_interface

    folder = out_dir / "aligned"
    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    for ev in evaluations:
        if ev.est_aligned is None:
            continue
        path = folder / f"{_slug(ev.metrics.label)}.tum"
        file_interface.write_tum_trajectory_file(str(path), ev.est_aligned)
        out[ev.metrics.label] = path
    if evaluations and evaluations[0].ref is not None:
        path = folder / "ground_truth.tum"
        file_interface.write_tum_trajectory_file(str(path), evaluations[0].ref)
        out["ground truth"] = path
    return out


def write_report(
    out_dir: str | PathLike,
    *,
    gt_source: str | PathLike,
    gt_xyz: np.ndarray,
    evaluations: Sequence[Evaluation],
    deltas_m: Sequence[float],
    gt_repairs: dict[str, int] | None = None,
    command: str | None = None,
    runs: Sequence | None = None,
) -> ReportFiles:
    """Write the report folder for ``evaluations`` (all with the same alignment and ground truth).

    gt_xyz: (m, 3) m, the full ground-truth path, drawn under the estimates; runs: the run folders
    (:class:`vimu.runs.RunFolder`, in the order of ``evaluations``) for source, noise, vision
    health and real-time factor.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = [ev.metrics for ev in evaluations]
    alignment = metrics[0].alignment
    deltas = [float(d) for d in deltas_m]
    infos = [
        run_info(ev, run) for ev, run in zip(evaluations, runs or [None] * len(evaluations), strict=True)
    ]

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
        "units": {"trans": "m", "rot": "rad", "time": "s", "segments": "% and deg/100 m"},
        "configurations": [m.to_dict() | {"run": info} for m, info in zip(metrics, infos, strict=True)],
    }
    metrics_json = out / "metrics.json"
    metrics_json.write_text(json.dumps(summary, indent=2) + "\n")

    pngs = {
        "trajectories": plots.plot_trajectories(gt_xyz, evaluations, out / PLOT_FILES["trajectories"]),
        "error_map": plots.plot_error_map(gt_xyz, evaluations, out / PLOT_FILES["error_map"]),
        "error_over_time": plots.plot_error_over_time(evaluations, out / PLOT_FILES["error_over_time"]),
        "error_over_distance": plots.plot_error_over_distance(
            evaluations, out / PLOT_FILES["error_over_distance"]
        ),
        "xyz": plots.plot_xyz(evaluations, out / PLOT_FILES["xyz"]),
        "rpy": plots.plot_rpy(evaluations, out / PLOT_FILES["rpy"]),
        "rpe": plots.plot_rpe_boxplots(evaluations, deltas, out / PLOT_FILES["rpe"]),
        "segments": plots.plot_segments(evaluations, out / PLOT_FILES["segments"]),
    }
    aligned = write_aligned(out, evaluations)

    header, rows, footnotes = comparison_table(metrics, deltas)
    table_csv_path = out / "table.csv"
    table_csv_path.write_text(table_csv(header, rows, footnotes))
    table_tex_path = out / "table.tex"
    table_tex_path.write_text(table_tex(header, rows, footnotes))
    seg_header, seg_rows = _segment_rows(metrics)

    intro = (
        f"Ground truth: `{gt_source}`. Alignment: **{alignment}** "
        f"(applied to each estimate separately). Stamps associated within "
        f"{metrics[0].max_diff_s} s (estimate clock offset {metrics[0].t_offset_est_gt_s:g} s). "
        f"ATE = APE of the translation after alignment; RPE over "
        f"{', '.join(f'{d:g}' for d in deltas)} m of travelled ground-truth distance, all pairs; "
        f"KITTI = mean relative error over segments of 10–50 % of the path. "
        f"Lowest ATE in bold."
    )
    notes = _notes(metrics)
    notes += [f"ground truth: {k.replace('_', ' ')}: {v}." for k, v in (gt_repairs or {}).items()]
    md = ["# Trajectory evaluation", "", intro, "", markdown_table(header, rows), ""]
    md += [f"{n}  " for n in footnotes] + ([""] if footnotes else [])
    md += ["## Configurations", "", markdown_table(INFO_HEADER, _info_rows(infos)), ""]
    if seg_rows:
        md += ["## Relative error over segments (KITTI-style)", "", markdown_table(seg_header, seg_rows), ""]
    if notes:
        md += ["Notes:", ""] + [f"- {n}" for n in notes] + [""]
    for key in pngs:
        md += [f"![{PLOT_TITLES[key]}]({PLOT_FILES[key]})", ""]
    md += [
        "Files: `metrics.json` (SI), `table.csv`, `table.tex`, "
        + ", ".join(f"`{p.relative_to(out)}`" for p in aligned.values())
        + " (TUM, aligned).",
        "",
    ]
    if command:
        md += ["Produced by:", "", f"    {command}", ""]
    report_md = out / "report.md"
    report_md.write_text("\n".join(md) + "\n")

    report_html = out / "report.html"
    report_html.write_text(
        _html(
            intro,
            (header, rows, footnotes),
            (INFO_HEADER, _info_rows(infos)),
            (seg_header, seg_rows),
            notes,
            pngs,
            [p.relative_to(out).as_posix() for p in aligned.values()],
            command,
        )
    )
    return ReportFiles(metrics_json, report_md, report_html, pngs, table_csv_path, table_tex_path, aligned)


def _html(
    intro: str,
    main: tuple[list[str], list[list[str]], list[str]],
    info: tuple[list[str], list[list[str]]],
    segments: tuple[list[str], list[list[str]]],
    notes: list[str],
    pngs: dict[str, Path],
    aligned: list[str],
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

    def table(header: list[str], rows: list[list[str]], cls: str) -> str:
        out = [
            f'<table class="{cls}">',
            "<thead><tr>" + "".join(cell(h, "th") for h in header) + "</tr></thead>",
        ]
        out += ["<tr>" + "".join(cell(c, "td") for c in row) + "</tr>" for row in rows]
        out.append("</table>")
        return "".join(out)

    header, rows, footnotes = main
    parts = [f"<h1>Trajectory evaluation</h1><p>{inline(intro)}</p>", table(header, rows, "metrics")]
    if footnotes:
        parts.append(
            '<ol class="footnotes">'
            + "".join(f"<li>{html.escape(n[1:].strip())}</li>" for n in footnotes)
            + "</ol>"
        )
    parts += ["<h2>Configurations</h2>", table(*info, "info")]
    if segments[1]:
        parts += ["<h2>Relative error over segments (KITTI-style)</h2>", table(*segments, "segments")]
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>")
    for key, path in pngs.items():
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        parts.append(
            f'<figure><img alt="{PLOT_TITLES[key]}" src="data:image/png;base64,{data}">'
            f"<figcaption>{PLOT_TITLES[key]}</figcaption></figure>"
        )
    files = ", ".join(f"<code>{html.escape(a)}</code>" for a in aligned)
    parts.append(
        "<p>Beside this file: <code>metrics.json</code> (SI units), <code>table.csv</code>, "
        f"<code>table.tex</code>, the PNGs, and the aligned trajectories (TUM) {files}.</p>"
    )
    if command:
        parts.append(f"<p>Produced by: <code>{html.escape(command)}</code></p>")
    # Tables wrap inside the page so no width needs sideways scroll: numbers stay whole, headers
    # wrap at spaces, labels and text anywhere.
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:0.85em;width:100%;margin:0.5em 0}"
        "th,td{border:1px solid #bbb;padding:0.25em 0.35em;text-align:right;vertical-align:top}"
        "td{white-space:nowrap}th{overflow-wrap:break-word;background:#eee;font-weight:600}"
        "th:first-child,td:first-child{text-align:left}td:first-child{white-space:normal;overflow-wrap:anywhere}"
        "table.info td{white-space:normal;overflow-wrap:anywhere}table.info td,table.info th{text-align:left}"
        "code{overflow-wrap:anywhere}"
        "img{max-width:100%;height:auto}figure{margin:1.5em 0}figcaption{color:#555}"
        "ol.footnotes{font-size:0.85em;color:#444}"
        "@media (max-width:900px){body{padding:0 0.5em}table{font-size:0.7em}th,td{padding:0.2em}}"
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>vimu trajectory evaluation</title><style>{style}</style></head><body>"
        f"{''.join(parts)}<p><small>vimu {__version__}</small></p></body></html>\n"
    )
