"""The fork server behind sweep runs: each run still gets a process of its own, with exit codes,
signals, output files and timeouts as a fresh process would report them."""

from __future__ import annotations

import json
import os
import sys
import textwrap
from pathlib import Path

import pytest

from vimu.eval.forkserver import ForkServer, ServerGone
from vimu.eval.sweep_engine import execute_run

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="fork servers need os.fork")

# A server whose "run" does what the folder's name says.
SERVER = textwrap.dedent(
    """
    import os, signal, sys, threading, time
    from pathlib import Path
    from vimu.eval.forkserver import serve

    def run(folder: Path) -> int:
        kind = folder.name.split("-")[0]
        print(f"out of {os.getpid()}"); print("err line", file=sys.stderr)
        if kind == "ok":
            (folder / "done.txt").write_text(str(os.getppid()))
            return 0
        if kind == "exit":
            sys.exit(7)
        if kind == "raise":
            raise RuntimeError("boom in the run")
        if kind == "segv":
            os.kill(os.getpid(), signal.SIGSEGV)
        time.sleep(60)

    if "--threads" in sys.argv:
        threading.Thread(target=time.sleep, args=(30,), daemon=True).start()
    sys.exit(serve(run, ["json"]))
    """
)


@pytest.fixture
def server_command(tmp_path) -> list[str]:
    script = tmp_path / "server.py"
    script.write_text(SERVER)
    return [sys.executable, str(script)]


def _folder(tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    path.mkdir()
    return path


def test_each_run_is_a_process_of_its_own_with_its_exit_status(server_command, tmp_path):
    server = ForkServer(server_command, dict(os.environ))
    try:
        ok = _folder(tmp_path, "ok-1")
        assert server.run(ok, 30) == 0
        assert (ok / "done.txt").read_text() == str(server.proc.pid)  # forked by the server
        out = (ok / "stdout.txt").read_text()
        assert out.startswith("out of ") and int(out.split()[2]) != server.proc.pid
        assert (ok / "stderr.txt").read_text() == "err line\n"
        assert server.run(_folder(tmp_path, "exit-1"), 30) == 7
        raised = _folder(tmp_path, "raise-1")
        assert server.run(raised, 30) == 1
        assert "RuntimeError: boom in the run" in (raised / "stderr.txt").read_text()
        assert server.run(_folder(tmp_path, "segv-1"), 30) == -11  # as subprocess reports a signal
        # Killed at the timeout; the server goes on serving.
        assert server.run(_folder(tmp_path, "sleep-1"), 1.0) is None
        assert server.run(_folder(tmp_path, "ok-2"), 30) == 0
    finally:
        server.close()
    assert server.proc.returncode == 0  # the end of its stdin ended it


def test_server_with_threads_refuses_to_fork(server_command):
    with pytest.raises(ServerGone, match="refused: 2 threads"):
        ForkServer([*server_command, "--threads"], dict(os.environ))


def test_refused_server_falls_back_to_a_fresh_process(tmp_path):
    """A command that cannot serve (here a shell) still runs: each run in a process afresh."""
    command = ["/bin/sh", "-c", 'test "$1" = --serve && exit 5; echo ran >&2; exit 3', "sh"]
    result = execute_run(
        {
            "out": str(tmp_path),
            "run_id": "r",
            "spec": {},
            "command": command,
            "timeout_s": 30,
            "fork_server": True,
        }
    )
    assert result["process"] == "fresh" and result["returncode"] == 3
    assert result["error"] == "exit code 3: ran"
    assert json.loads((tmp_path / "runs" / "r" / "result.json").read_text())["process"] == "fresh"
