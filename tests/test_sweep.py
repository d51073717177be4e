"""`vimu sweep`: a real Dask scheduler and workers against the local cluster, resume after a kill,
a dying run, the synthetic cache, bad sweep files. Runs are IMU-only dead reckoning on short
simulated drives, so each costs seconds."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from vimu.core.errors import VimuError
from vimu.main import main

VIMU = [sys.executable, "-m", "vimu"]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
SWEEP = {
    "name": "sources",
    "base": {"noise": "calibration", "dataset": {"format": "magpie"}},
    "axes": {
        "dataset": [{"path": f"sim{k}", "name": "sim", "seed": k} for k in range(3)],
        "imu_source": [
            {"generate": {"imus": ["imu1", "imu2", "imu3"], "prefixes": [1, 2, 3]}},
            {"single": "imu2"},
        ],
    },
    "eval": {"rpe_deltas_m": [1, 2]},
    "timeout_s": 300,
}


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sweep")
    for k in range(3):
        args = ["simulate", "--layout", "magpie", "--motion", "spline", "--duration", "8", "--seed", str(k)]
        assert main([*args, "--out", str(root / f"sim{k}")]) == 0
    path = root / "sweep.yaml"
    path.write_text(yaml.safe_dump(SWEEP))
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster():
    """A `dask scheduler` and two `dask worker` processes on 127.0.0.1, each in a process group
    of its own that is killed afterwards (nanny, worker and the runs' fork servers at once)."""
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [str(Path(sys.executable).with_name("dask"))]
    quiet = {
        "env": ENV,
        "stdout": subprocess.DEVNULL,
        "stderr": subprocess.DEVNULL,
        "start_new_session": True,
    }
    procs = [
        subprocess.Popen(
            [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], **quiet
        )
    ]
    try:
        for _ in range(2):
            worker = [*dask, "worker", address, "--nthreads", "1", "--memory-limit", "2GiB", "--no-dashboard"]
            procs.append(subprocess.Popen(worker, **quiet))
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for p in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _index(out: Path) -> dict:
    return json.loads((out / "sweep.json").read_text())


def _finished_on_disk(out: Path, run_id: str) -> bool:
    path = out / "runs" / run_id / "result.json"
    return path.is_file() and json.loads(path.read_text())["status"] == "done"


def _done(out: Path) -> set[str]:
    try:
        return {r["run_id"] for r in _index(out)["runs"] if r["status"] == "done"}
    except (FileNotFoundError, json.JSONDecodeError):
        return set()


@pytest.mark.acceptance
def test_sweep_on_scheduler_matches_local_cluster_and_resumes_after_kill(
    sweep_file, dask_cluster, tmp_path, capsys
):
    # In this process, except the sweep that is killed (the runs are child processes either way).
    sweep = ["sweep", str(sweep_file), "--no-progress"]
    remote = tmp_path / "remote"
    code = main([*sweep, "--out", str(remote), "--scheduler", dask_cluster])
    out, err = capsys.readouterr()
    assert code == 0, err[-2000:]
    assert "12 runs: 0 done, 12 to run" in out
    assert len(_done(remote)) == 12
    # Each run in a process of its own, forked from the worker's warm fork server.
    assert {r["process"] for r in _index(remote)["runs"]} == {"forked"}

    # The same sweep on the default local cluster, killed (whole process group) midway.
    local = tmp_path / "local"
    proc = subprocess.Popen(
        [*VIMU, *sweep, "--out", str(local), "--workers", "2"],
        env=ENV,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 900
    while len(_done(local)) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    # What a resume sees: the run folders on disk. A worker moves a finished run into place before
    # the sweep records it in sweep.json, so at the kill the index can be one run behind.
    finished = {r["run_id"] for r in _index(local)["runs"] if _finished_on_disk(local, r["run_id"])}
    assert _done(local) <= finished
    assert 3 <= len(finished) < 12, "the sweep was not killed midway"
    stamps = {r: (local / "runs" / r / "result.json").stat().st_mtime_ns for r in finished}

    code = main([*sweep, "--out", str(local), "--workers", "2"])
    out, err = capsys.readouterr()
    assert code == 0, err[-2000:]
    assert f"12 runs: {len(finished)} done, {12 - len(finished)} to run" in out
    assert len(_done(local)) == 12
    # Finished runs were not executed again; nothing half-written is left.
    assert {r: (local / "runs" / r / "result.json").stat().st_mtime_ns for r in finished} == stamps
    assert not [p for p in (local / "runs").iterdir() if ".tmp-" in p.name]

    # Identical metrics, run by run and aggregated.
    assert {r["run_id"] for r in _index(remote)["runs"]} == {r["run_id"] for r in _index(local)["runs"]}
    for run_id in _done(remote):
        a = json.loads((remote / "runs" / run_id / "eval.json").read_text())
        b = json.loads((local / "runs" / run_id / "eval.json").read_text())
        assert a == b
        assert np.isfinite(a["ate_rmse_m"]) and a["ate_rmse_m"] > 0
    assert (remote / "metrics.json").read_text() == (local / "metrics.json").read_text()
    assert (remote / "summary.csv").read_text() == (local / "summary.csv").read_text()

    # Four configurations (sources) of three seeds; the CI is the Student t interval of the seeds.
    summary = json.loads((local / "metrics.json").read_text())
    assert len(summary["configurations"]) == 4
    for conf in summary["configurations"]:
        assert conf["n_runs"] == 3 and sorted(conf["seeds"]) == [0, 1, 2]
        ate = [r["values"]["ate_rmse_m"] for r in summary["runs"] if r["axes"] == conf["axes"]]
        s = conf["stats"]["ate_rmse_m"]
        half = 4.302652729749464 * np.std(ate, ddof=1) / np.sqrt(3)  # t(0.975, 2)
        assert s["mean"] == pytest.approx(np.mean(ate), rel=1e-12)
        assert s["ci95_hi"] - s["mean"] == pytest.approx(half, rel=1e-9)
    # imu1 alone against the three fused: three pairs on the same drives and seeds.
    pair = next(p for p in summary["paired"] if p["a"] == "imu1" and p["b"] == "virtual(imu1+imu2+imu3)")
    assert pair["n"] == 3 and pair["wins_a"] + pair["wins_b"] + pair["ties"] == 3
    assert (local / "ate_vs_imus.png").stat().st_size > 0 and (local / "report.html").is_file()
    assert {"imu1", "imu2", "virtual(imu1+imu2)", "virtual(imu1+imu2+imu3)"} == {
        row.split(",")[0] for row in (local / "summary.csv").read_text().splitlines()[1:]
    }


@pytest.mark.acceptance
def test_dying_run_is_recorded_failed_and_the_rest_finish(tmp_path, capsys):
    """One of three runs exits with 139; a synthetic sequence shared by all is generated once."""
    doc = {
        "name": "crash",
        "base": {"noise": "calibration", "dataset": {"camera": "none"}},  # no camera: dead reckoning
        "axes": {
            "dataset": [{"synthetic": "hallway", "duration_s": 4, "seeds": [0], "camera_rate_hz": 5}],
            "imu_source": [{"single": "imu1"}, {"single": "imu2"}, {"virtual": ["imu1", "imu2"]}],
            "perturb": [None, None, {"name": "crash", "process_exit": 139}],
        },
        "zip": [["imu_source", "perturb"]],
        # The first seconds of the hallway are a straight line: no alignment (it would be degenerate).
        "eval": {"align": "none", "rpe_deltas_m": [0.5]},
    }
    path = tmp_path / "crash.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2", "--no-progress"]) == 1
    stdout, stderr = capsys.readouterr()
    # The summary table fits a terminal (median and std are in summary.csv).
    assert "ATE mean [m] (95% CI)" in stdout and "ATE std" not in stdout
    table = [line for line in stdout.splitlines() if not line.startswith(("report:", "summary:", "index:"))]
    assert max(len(line) for line in table) <= 100, stdout
    assert "1 of 3 runs failed" in stderr and "crash" in stderr and "exit code 139" in stderr
    runs = {r["label"]: r for r in _index(out)["runs"]}
    crashed = next(r for label, r in runs.items() if "crash" in label)
    assert crashed["status"] == "failed" and crashed["returncode"] == 139
    assert sum(r["status"] == "done" for r in runs.values()) == 2
    assert len(list((out / "cache").glob("synth-*"))) == 1
    assert "exit code 139" in (out / "report.html").read_text()
    summary = json.loads((out / "metrics.json").read_text())
    assert [f["run_id"] for f in summary["failed"]] == [crashed["run_id"]]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d["axes"].update({"bogus": [1, 2]}), "axes.bogus"),
        (lambda d: d["axes"].update({"backend.no_such": [1]}), "axes.backend.no_such"),
        (lambda d: d["axes"].update({"noise": []}), "axes.noise"),
        (
            lambda d: d["axes"]["imu_source"][0]["generate"].update({"subsets": [4]}),
            "axes.imu_source[0].generate.subsets",
        ),
        (lambda d: d.update({"colour": "red"}), "colour"),
        (
            lambda d: d["axes"].update({"perturb": [{"camera_blackout": {"start_s": 1}}]}),
            "axes.perturb[0].camera_blackout.duration_s",
        ),
    ],
)
def test_bad_sweep_file_exits_2_naming_the_key(sweep_file, tmp_path, capsys, change, field):
    doc = yaml.safe_load(sweep_file.read_text())
    change(doc)
    path = sweep_file.parent / f"bad-{abs(hash(field))}.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert f"field '{field}'" in err, err
    assert not (tmp_path / "o").exists()


def test_dry_run_lists_runs_and_status(sweep_file, tmp_path, capsys):
    assert main(["sweep", str(sweep_file), "--out", str(tmp_path / "o"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "12 runs: 0 done, 12 to run" in out and out.count("pending") == 12
    assert "virtual(imu1+imu2+imu3)" in out


def test_vio_scaling_study_is_a_sweep_of_the_first_n_imus_over_seeds(tmp_path):
    from vimu.commands.study import vio_scaling_sweep
    from vimu.commands.sweep import resolve_config
    from vimu.eval.sweep import plan

    p = plan(
        vio_scaling_sweep("hallway", 3, 20.0, 4, "calibration"), tmp_path, resolve_config, source="study"
    )
    assert len(p.runs) == 12 and {r.seed for r in p.runs} == {0, 1, 2}
    assert sorted({(r.n_imus, r.axes["imu_source"]) for r in p.runs}) == [
        (1, "imu1"),
        (2, "virtual(imu1+imu2)"),
        (3, "virtual(imu1+imu2+imu3)"),
        (4, "virtual(imu1+imu2+imu3+imu4)"),
    ]
    # One configuration per N (the seed is not part of it); one rendered sequence per seed.
    assert len({r.group for r in p.runs}) == 4
    assert len(p.synthetic) == 3
    assert all(
        ds.synthetic["n_imus"] == 4 and ds.synthetic["duration_s"] == 20.0 for ds in p.synthetic.values()
    )
    with pytest.raises(VimuError) as err:
        plan(
            vio_scaling_sweep("hallway", 1, 20.0, 6, "calibration"), tmp_path, resolve_config, source="study"
        )
    assert err.value.field == "axes.dataset[0].n_imus"
