"""``vimu sweep SWEEP.yaml --out DIR``: many runs (datasets × IMU sources × noise × perturbations ×
settings × seeds) on Dask, resumable, aggregated with confidence intervals. See docs/sweep.md."""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import shlex
import sys
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.terminal import WIDTH, add_wide

#: The child process a worker starts for one run (the run folder is appended): this module run
#: as a script, which imports only what one run needs (not every command's dependencies).
CHILD_COMMAND = [sys.executable, "-m", "vimu.commands.sweep"]
#: What :func:`child` imports as a run goes, imported once by each worker's fork server
#: (``CHILD_COMMAND + ["--serve"]``, ``vimu.eval.forkserver``) before it forks the runs.
RUN_MODULES = (
    "vimu.eval.aggregate",
    "vimu.eval.sweep_perturb",
    "vimu.runs",
    "vimu.vio.config",
    "vimu.vio.pipeline",
    "vimu.datasets.load",
    "vimu.eval.metrics",
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a sweep of configurations × seeds on Dask and aggregate ATE/RPE with confidence intervals",
        description=(
            "Expand SWEEP.yaml (a base run configuration and axes: dataset, imu_source, noise, perturb, "
            "any --set key) into runs, execute those not yet done on a local Dask cluster (or the "
            "scheduler at --scheduler), each in its own process, and write DIR/sweep.json, DIR/runs/, "
            "summary.csv, summary.tex, metrics.json, PNG plots and report.html."
        ),
    )
    p.add_argument("sweep", nargs="?", metavar="SWEEP.yaml", help="sweep file (see docs/sweep.md)")
    p.add_argument("--out", metavar="DIR", help="sweep folder (re-running it resumes)")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="local worker processes (default 2)")
    p.add_argument(
        "--scheduler", metavar="ADDRESS", help="use the Dask cluster at ADDRESS, e.g. tcp://host:8786"
    )
    p.add_argument(
        "--worker-memory",
        default="2GiB",
        metavar="SIZE",
        help="memory limit of each local worker (default 2GiB)",
    )
    p.add_argument(
        "--dry-run", action="store_true", help="list the runs and which are already done; run nothing"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_wide(p)
    p.set_defaults(run=run)


def resolve_config(raw: dict, overrides: list[str], source: str) -> tuple[dict, str, int]:
    """(the run configuration with every default filled in, what the run id hashes; the IMU
    source's label; the number of IMUs it reads)."""
    from vimu.vio.config import resolve

    config = resolve(raw, overrides, source)
    resolved = copy.deepcopy(config.resolved)
    resolved["imu_source"] = config.source.to_config()
    resolved["frontend"] = dataclasses.asdict(config.frontend)
    resolved["backend"] = dataclasses.asdict(config.backend)
    resolved["dataset"]["path"] = str(config.dataset_path)
    return resolved, config.source.label, len(config.source.imus)


def run(args: argparse.Namespace) -> int:
    if not args.sweep:
        raise VimuError("missing SWEEP.yaml", field="sweep")
    if not args.out:
        raise VimuError("missing --out DIR", field="--out")
    if args.workers < 1:
        raise VimuError("must be at least 1", field="--workers")
    from vimu.eval.report import text_table
    from vimu.eval.sweep import plan, read_sweep
    from vimu.eval.sweep_engine import INDEX_FILE, run_sweep, status_records

    out = Path(args.out).resolve()
    sweep_path = Path(args.sweep)
    p = plan(read_sweep(sweep_path), out, resolve_config, source=str(sweep_path), base_dir=sweep_path.parent)
    if args.dry_run:
        records = status_records(p, out)
        rows = [[rec["status"], run_id, rec["label"]] for run_id, rec in records.items()]
        print(text_table(["status", "run", "label"], rows))
        done = sum(rec["status"] == "done" for rec in records.values())
        print(f"{len(rows)} runs: {done} done, {len(rows) - done} to run")
        return 0

    def started(skipped: int, todo: int) -> None:
        print(f"{skipped + todo} runs: {skipped} done, {todo} to run", flush=True)

    outcome = run_sweep(
        p,
        out,
        command=CHILD_COMMAND,
        fork_server=True,
        workers=args.workers,
        scheduler=args.scheduler,
        worker_memory=args.worker_memory,
        progress=not args.no_progress,
        on_start=started,
    )
    from vimu.eval.aggregate import summarize, table, write_summary

    command = shlex.join(["vimu", "sweep", str(sweep_path), "--out", str(args.out)])
    summary = summarize(json.loads((out / INDEX_FILE).read_text()), out)
    files = write_summary(summary, out, command)
    header, rows = table(summary)
    if not args.wide:  # median and std stay in summary.csv: a terminal shows mean, CI and % of path
        keep = [k for k, h in enumerate(header[:8]) if h not in ("ATE median [m]", "ATE std [m]")]
        header, rows = [header[k] for k in keep], [[r[k] for k in keep] for r in rows]
    print(text_table(header, rows, max_width=None if args.wide else WIDTH))
    # Paths on lines of their own: a long folder name must not widen the table's lines.
    print(f"report: {files.report_html}")
    print(f"summary: {files.summary_csv}")
    print(f"index: {out / INDEX_FILE}")
    if outcome.failed:
        print(f"vimu sweep: {len(outcome.failed)} of {len(p.runs)} runs failed:", file=sys.stderr)
        for run_id in outcome.failed:
            rec = outcome.records[run_id]
            print(f"  {rec['label']} ({run_id}): {rec.get('error', '')}", file=sys.stderr)
        return 1
    return 0


def child(run_dir: Path) -> int:
    """One run of a sweep, in its own process: load, perturb, run, write the folder, evaluate."""
    import resource

    from vimu.eval.sweep_engine import EVAL_FILE, SPEC_FILE

    spec = json.loads((run_dir / SPEC_FILE).read_text())
    limit = spec.get("memory_limit_bytes")
    if limit:
        resource.setrlimit(resource.RLIMIT_AS, (int(limit), int(limit)))
    perturb = spec.get("perturb") or {}
    if "process_exit" in perturb:
        sys.stdout.flush()
        os._exit(int(perturb["process_exit"]))

    from vimu.eval.aggregate import run_metrics
    from vimu.eval.sweep_perturb import apply_to_sequence, blackout_filter
    from vimu.runs import build_source, execute, load_sequence, write_run
    from vimu.vio.config import resolve
    from vimu.vio.pipeline import run_vio

    config = resolve(spec["config"], (), source=str(run_dir / SPEC_FILE))
    seq = apply_to_sequence(load_sequence(config, progress=False), perturb)
    if seq.ground_truth is None:
        raise VimuError("the dataset has no ground truth to evaluate against", source=config.dataset_path)
    source = build_source(seq, config)
    image_filter = blackout_filter(seq, config.camera, perturb)
    if image_filter is not None:
        result = run_vio(
            seq, source, config.camera, progress=False, image_filter=image_filter, **config.vio_kwargs()
        )
    else:
        result = execute(seq, source, config, progress=False)
    write_run(run_dir, config, source, result)
    run_json = json.loads((run_dir / "run.json").read_text())
    ev = run_metrics(
        seq.ground_truth, result.trajectory, label=spec["label"], settings=spec["eval"], run_json=run_json
    )
    (run_dir / EVAL_FILE).write_text(json.dumps(ev, indent=1) + "\n")
    print(f"{spec['label']}: ATE {ev['ate_rmse_m']:.4f} m")
    return 0


def run_folder(run_dir: Path) -> int:
    """:func:`child` as a process's whole work: a VimuError is a message and exit code 2."""
    import warnings

    warnings.simplefilter("ignore")
    try:
        return child(run_dir)
    except VimuError as err:
        print(f"vimu sweep: run failed: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # inside a worker: CHILD_COMMAND + [RUN_DIR], or + [--serve]
    from vimu.eval.forkserver import SERVE_FLAG, serve

    if sys.argv[1:] == [SERVE_FLAG]:
        sys.exit(serve(run_folder, RUN_MODULES))
    sys.exit(run_folder(Path(sys.argv[1])))
