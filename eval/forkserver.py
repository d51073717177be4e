"""Warm processes for sweep runs: a fork server per worker thread.

Starting a run's process afresh (``python -m vimu.commands.sweep RUN_DIR``) spends about a
second of CPU importing numpy, GTSAM, OpenCV and evo, half of a short dead-reckoning run. A fork
server imports them once and forks one process per run, so every run still has a process of its
own (a crash, a timeout or a memory limit stays in it) that starts with the imports done and
nothing else: the server never runs a run itself.

Protocol, one line each way on the server's stdin and stdout: the server says ``ready`` once its
imports are done; the worker sends a run folder; the server answers with the run's pid, then,
when it has ended, its exit code (negative: killed by that signal, as ``subprocess`` reports it).
The run's stdout and stderr go to ``stdout.txt`` and ``stderr.txt`` in its folder.

The server forks only while it has a single OS thread: fork copies the calling thread alone, so a
lock another thread held would stay locked in the child. With more it says ``refused: …`` instead
of ``ready`` and the worker starts each run's process afresh.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

SERVE_FLAG = "--serve"
READY = "ready"
STDOUT_FILE = "stdout.txt"
STDERR_FILE = "stderr.txt"
START_TIMEOUT_S = 120.0  # imports on a loaded machine
REPLY_TIMEOUT_S = 30.0  # a pid after a fork, an exit code after a kill


# --- the server (the child command's process) ----------------------------------------------


def serve(run: Callable[[Path], int], modules: Sequence[str]) -> int:
    """Import ``modules``, then fork a process per run folder read from stdin that calls
    ``run(folder)`` and exits with what it returns. Ends at the end of stdin."""
    for name in modules:
        importlib.import_module(name)
    threads = _os_threads()
    if threads != 1:
        _reply(f"refused: {threads} threads after the imports, so fork would be unsafe")
        return 3
    _reply(READY)
    for line in sys.stdin:
        if not line.strip():
            continue
        folder = Path(line.rstrip("\n"))
        pid = os.fork()
        if pid == 0:
            _run_child(run, folder)
        _reply(str(pid))
        _, status = os.waitpid(pid, 0)
        _reply(str(os.waitstatus_to_exitcode(status)))
    return 0


def _reply(text: str) -> None:
    sys.stdout.write(text + "\n")
    sys.stdout.flush()  # also: nothing buffered is copied into the next fork


def _os_threads() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:  # no procfs: Python's own threads are the ones it knows of
        return threading.active_count()


def _run_child(run: Callable[[Path], int], folder: Path) -> NoReturn:
    code = 1
    try:
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
        os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
        os.dup2(os.open(folder / STDOUT_FILE, flags, 0o644), 1)
        os.dup2(os.open(folder / STDERR_FILE, flags, 0o644), 2)
        code = run(folder)
    except SystemExit as stop:  # what the interpreter would make of it
        if isinstance(stop.code, int) or stop.code is None:
            code = stop.code or 0
        else:
            print(stop.code, file=sys.stderr)
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


# --- the client (in a Dask worker) ---------------------------------------------------------


class ServerGone(OSError):
    """The fork server exited or stopped answering before it forked the run."""


class RunLost(OSError):
    """The fork server exited or stopped answering once the run may have started (its process,
    if known, is killed)."""


class ForkServer:
    """A running fork server: ``command + [SERVE_FLAG]`` started with ``env``."""

    def __init__(self, command: Sequence[str], env: dict[str, str]):
        self.proc = subprocess.Popen(
            [*command, SERVE_FLAG],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=env,
        )
        self._buffer = b""
        try:
            first = self._line(START_TIMEOUT_S)
        except ServerGone:
            first = None
        if first != READY:
            self.close()
            raise ServerGone(first or "the fork server did not start")

    def run(self, folder: Path, timeout_s: float) -> int | None:
        """Run ``folder`` in a forked process: its exit code, or None if it was killed at
        ``timeout_s``. Raises ServerGone when the server could not take the run (the caller may
        start it afresh), RunLost when the run may have started and its outcome is unknown."""
        try:
            self.proc.stdin.write(f"{folder}\n".encode())
            self.proc.stdin.flush()
        except OSError as err:
            raise ServerGone(str(err)) from None
        pid = self._line(REPLY_TIMEOUT_S)
        if pid is None:  # it may have forked: fail the run rather than start it twice
            self.proc.kill()
            raise RunLost(f"no pid from the fork server in {REPLY_TIMEOUT_S:g} s")
        try:
            code = self._line(timeout_s)
            if code is None:
                os.kill(int(pid), signal.SIGKILL)
                self._line(REPLY_TIMEOUT_S)  # the server reaps it
                return None
        except ServerGone as gone:
            with contextlib.suppress(OSError):
                os.kill(int(pid), signal.SIGKILL)
            raise RunLost(str(gone)) from None
        return int(code)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()  # end of stdin ends the server
        try:
            self.proc.wait(timeout=REPLY_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def _line(self, timeout_s: float) -> str | None:
        """The next line from the server, or None after ``timeout_s``."""
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            if select.select([fd], [], [], left)[0]:
                chunk = os.read(fd, 4096)
                if not chunk:
                    raise ServerGone(f"the fork server exited ({self.proc.wait()})")
                self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return line.decode()


_SERVERS: dict[int, tuple[tuple, ForkServer | None]] = {}


def server_for(command: Sequence[str], env: dict[str, str], sweep: str) -> ForkServer | None:
    """This thread's fork server for ``command`` in ``sweep`` (one per sweep, so a long-lived
    worker does not keep serving modules imported for an earlier one), or None where one cannot
    run (no fork, or it refused)."""
    if not hasattr(os, "fork"):
        return None
    key = (tuple(command), sweep)
    held = _SERVERS.get(threading.get_ident())
    if held is not None:
        held_key, server = held
        if held_key == key and (server is None or server.alive()):
            return server
        if server is not None:
            server.close()
    try:
        server = ForkServer(command, env)
    except ServerGone as err:
        # Not again for this sweep: each run starts its process afresh, slower, same results.
        logging.getLogger(__name__).warning("no fork server (%s): runs start afresh", err)
        server = None
    _SERVERS[threading.get_ident()] = (key, server)
    return server
