"""Executing a sweep plan on Dask: a local cluster by default, or an existing one by address.

Layout of the output folder::

    OUT/sweep.json           the index: every run's id, axes, status (done, failed, pending)
    OUT/runs/<run_id>/       one run folder (vimu run's files, eval.json, result.json)
    OUT/cache/synth-<hash>/  synthetic sequences, generated once per settings and seed

Each run executes in a child process of its Dask worker (``child_command + [RUN_DIR]``, or forked
from a warm process that has the imports done, ``vimu.eval.forkserver``), so a run that crashes
(a segfault in a native library, an ``os._exit``) or exceeds its timeout kills only that process;
the worker records it failed with the tail of its stderr. The child limits its own address space
(``memory_limit``); the workers' memory is bounded by Dask's ``memory_limit``. A run writes into
``runs/<run_id>.tmp-*`` and is renamed into place when it is finished, so a sweep killed midway
leaves no half-written run that looks finished: re-running it skips every run whose
``result.json`` says ``done`` and executes the others.

With ``scheduler``, OUT must be on a filesystem every worker sees at the same path.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import textwrap
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.core.version import __version__
from vimu.eval.forkserver import STDERR_FILE, STDOUT_FILE, RunLost, ServerGone, server_for
from vimu.eval.sweep import PlannedRun, SweepPlan, synthetic_config

RESULT_FILE = "result.json"
SPEC_FILE = "run_spec.json"
EVAL_FILE = "eval.json"
INDEX_FILE = "sweep.json"
STDERR_TAIL_LINES = 20
DEFAULT_WORKER_MEMORY = "2GiB"
#: What the index copies from a run's result.json ("process": forked or fresh).
RESULT_KEYS = ("returncode", "error", "stderr_tail", "seconds", "process")
# A run's environment on top of the worker's: one thread per run, since the workers fill the
# cores and a BLAS pool or a frame-decoding thread on top only contends (docs/vio.md,
# "Decoding ahead").
RUN_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VIMU_DECODE_AHEAD": "0",
    "MPLBACKEND": "Agg",
}


@dataclass(frozen=True)
class SweepOutcome:
    """What one call of :func:`run_sweep` did: ids executed now, skipped as done, failed."""

    executed: list[str]
    skipped: list[str]
    failed: list[str]
    records: dict[str, dict]


def run_dir(out: Path, run_id: str) -> Path:
    return out / "runs" / run_id


def read_result(out: Path, run_id: str) -> dict | None:
    path = run_dir(out, run_id) / RESULT_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # a torn file from a killed sweep: run it again


def _write_json(path: Path, doc: dict) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}")
    tmp.write_text(json.dumps(doc, indent=1, default=str) + "\n")
    os.replace(tmp, path)


def status_records(plan: SweepPlan, out: Path) -> dict[str, dict]:
    """Run id -> index record, with the status found on disk."""
    records = {}
    for r in plan.runs:
        result = read_result(out, r.run_id) or {}
        records[r.run_id] = {
            "run_id": r.run_id,
            "label": r.label,
            "axes": r.axes,
            "seed": r.seed,
            "n_imus": r.n_imus,
            "folder": f"runs/{r.run_id}",
            "status": result.get("status", "pending"),
            **{k: result[k] for k in RESULT_KEYS if k in result},
        }
    return records


def write_index(plan: SweepPlan, out: Path, records: dict[str, dict]) -> Path:
    counts: dict[str, int] = {}
    for rec in records.values():
        counts[rec["status"]] = counts.get(rec["status"], 0) + 1
    doc = {
        "name": plan.name,
        "source": plan.source,
        "vimu_version": __version__,
        "counts": counts,
        "eval": plan.eval,
        "runs": [records[r.run_id] for r in plan.runs],
    }
    path = out / INDEX_FILE
    _write_json(path, doc)
    return path


def generate_synthetic(values: dict, path: str) -> str:
    """Render a synthetic sequence into ``path`` unless it is there (a Dask task)."""
    from vimu.datasets.synth.sequence import write_synthetic

    target = Path(path)
    if (target / "synth.json").is_file():
        return path
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f"{target.name}.tmp-{uuid.uuid4().hex[:8]}")
    write_synthetic(synthetic_config(values), tmp, progress=False)
    try:
        os.replace(tmp, target)
    except OSError:  # another sweep finished it first
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def _tail(path: Path, lines: int = STDERR_TAIL_LINES) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.strip().splitlines()[-lines:])


def _exit_text(code: int | None) -> str:
    if code is None:
        return "timed out"
    if code < 0:
        import signal

        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def execute_run(task: dict, *_dependencies) -> dict:
    """Run one planned run in a child process and record its result (a Dask task).

    ``task``: ``out``, ``run_id``, ``spec`` (written to ``run_spec.json``), ``command``
    (the child, given the run folder as last argument), ``timeout_s``.
    """
    out = Path(task["out"])
    final = run_dir(out, task["run_id"])
    done = read_result(out, task["run_id"])
    if done and done.get("status") == "done":
        return done
    tmp = final.with_name(f"{final.name}.tmp-{uuid.uuid4().hex[:8]}")
    tmp.mkdir(parents=True)
    (tmp / SPEC_FILE).write_text(json.dumps(task["spec"], indent=1, default=str))
    env = {**os.environ, **RUN_ENV}
    wall = time.perf_counter()
    timeout_s = float(task["timeout_s"])
    lost = None
    server = server_for(task["command"], env, task["out"]) if task.get("fork_server") else None
    process = "forked" if server else "fresh"
    try:
        code = server.run(tmp, timeout_s) if server else _fresh_process(task["command"], tmp, env, timeout_s)
    except ServerGone:  # before the fork: this run in a process of its own after all
        process, code = "fresh", _fresh_process(task["command"], tmp, env, timeout_s)
    except RunLost as err:
        code, lost = 1, f"the fork server exited during the run ({err})"
    seconds = time.perf_counter() - wall
    ok = code == 0 and (tmp / EVAL_FILE).is_file()
    result = {
        "run_id": task["run_id"],
        "status": "done" if ok else "failed",
        "returncode": code,
        "seconds": seconds,
        "process": process,
    }
    if not ok:
        why = lost or (_exit_text(code) if code != 0 else f"exit code 0 but no {EVAL_FILE}")
        if code is None:
            why += f" after {timeout_s:g} s"
        tail = _tail(tmp / STDERR_FILE)
        last = tail.splitlines()[-1].strip() if tail else ""
        result["error"] = f"{why}: {last[:300]}" if last else why
        result["stderr_tail"] = tail
    _write_json(tmp / RESULT_FILE, result)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return result


def _fresh_process(command: Sequence[str], folder: Path, env: dict, timeout_s: float) -> int | None:
    """``command + [folder]`` in a new process: its exit code, None if killed at the timeout."""
    with open(folder / STDOUT_FILE, "wb") as so, open(folder / STDERR_FILE, "wb") as se:
        proc = subprocess.Popen(
            [*command, str(folder)], stdout=so, stderr=se, stdin=subprocess.DEVNULL, env=env
        )
        try:
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return None


def _clean_stale(out: Path) -> None:
    """Temporary run folders left by a killed sweep."""
    runs = out / "runs"
    if runs.is_dir():
        for p in runs.iterdir():
            if ".tmp-" in p.name:
                shutil.rmtree(p, ignore_errors=True)


def _task(plan: SweepPlan, run: PlannedRun, out: Path, command: Sequence[str], fork_server: bool) -> dict:
    spec = {
        "run_id": run.run_id,
        "label": run.label,
        "axes": run.axes,
        "seed": run.seed,
        "config": run.config,
        "perturb": run.perturb,
        "eval": plan.eval,
        "memory_limit_bytes": plan.memory_limit_bytes,
    }
    return {
        "out": str(out),
        "run_id": run.run_id,
        "spec": spec,
        "command": list(command),
        "fork_server": fork_server,
        "timeout_s": plan.timeout_s,
    }


def run_sweep(
    plan: SweepPlan,
    out: str | os.PathLike,
    *,
    command: Sequence[str],
    fork_server: bool = False,
    workers: int = 2,
    scheduler: str | None = None,
    worker_memory: str = DEFAULT_WORKER_MEMORY,
    progress: bool = True,
    on_start: Callable[[int, int], None] | None = None,
) -> SweepOutcome:
    """Execute every run of ``plan`` not yet done, on a local cluster of ``workers`` processes
    or on the Dask scheduler at ``scheduler``; keep ``OUT/sweep.json`` up to date.

    ``command + [RUN_DIR]`` runs one run; with ``fork_server``, ``command`` also serves
    (``vimu.eval.forkserver``) and each worker forks its runs from one warm process."""
    from distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    out = Path(out).resolve()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    _clean_stale(out)
    records = status_records(plan, out)
    skipped = [r.run_id for r in plan.runs if records[r.run_id]["status"] == "done"]
    todo = [r for r in plan.runs if records[r.run_id]["status"] != "done"]
    for r in todo:
        records[r.run_id]["status"] = "pending"
        for k in RESULT_KEYS:
            records[r.run_id].pop(k, None)
    write_index(plan, out, records)
    if on_start:
        on_start(len(skipped), len(todo))
    executed, failed = [], []
    if not todo:
        return SweepOutcome(executed, skipped, failed, records)

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError, ValueError) as err:
            raise VimuError(
                f"cannot reach the Dask scheduler at {scheduler}: {err}", field="--scheduler"
            ) from None
    else:
        # The scheduler's HTTP server falls back to a free port when 8787 is taken: not news.
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            memory_limit=worker_memory,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    try:
        synth_futures = {}
        needed = {r.dataset.fingerprint for r in todo}
        for fp, ds in plan.synthetic.items():
            if fp in needed:
                synth_futures[fp] = client.submit(
                    generate_synthetic,
                    ds.synthetic,
                    str(out / "cache" / fp),
                    key=f"synth-{fp}",
                    priority=10,
                    pure=False,
                )
        futures = {}
        for r in todo:
            deps = [synth_futures[r.dataset.fingerprint]] if r.dataset.fingerprint in synth_futures else []
            fut = client.submit(
                execute_run,
                _task(plan, r, out, command, fork_server),
                *deps,
                key=f"run-{r.run_id}",
                pure=False,
            )
            futures[fut] = r.run_id
        bar = tqdm(total=len(todo), desc="runs", unit="run", disable=not progress)
        for fut in as_completed(futures):
            run_id = futures[fut]
            try:
                result = fut.result()
            except Exception as err:  # a synthetic sequence that could not be made, a lost worker
                result = {"status": "failed", "error": f"{type(err).__name__}: {err}"}
            rec = records[run_id]
            rec["status"] = result.get("status", "failed")
            for k in RESULT_KEYS:
                if k in result:
                    rec[k] = result[k]
            (executed if rec["status"] == "done" else failed).append(run_id)
            write_index(plan, out, records)
            bar.update(1)
            if rec["status"] != "done":
                # One terminal line; the sweep's summary on stderr and sweep.json have it whole.
                line = f"failed: {run_id} {rec.get('error', '')} ({rec['label']})"
                bar.write(textwrap.shorten(line, 100, placeholder="…)"))
        bar.close()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return SweepOutcome(executed, skipped, failed, records)


def outcome_dict(outcome: SweepOutcome) -> dict:
    return asdict(outcome)
