"""Running evo's own command-line tools from tests, to compare vimu's numbers with theirs."""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path


@dataclass(frozen=True)
class EvoRun:
    """What one evo program did: its exit code (0 when it finished) and its console output."""

    returncode: int
    log: str


def evo(tool: str, args: list[str], zip_path: Path) -> EvoRun:
    """``tool tum ARGS --save_results zip_path --no_warnings`` (evo_ape or evo_rpe), in this process:
    the parser and ``run`` its console script calls, without starting an interpreter per call.
    evo's logger is put back afterwards (its console handler would hold this call's stdout)."""
    app = tool.removeprefix("evo_")
    parser = import_module(f"evo.cli.{app}_parser").parser()
    args_ns = parser.parse_args(["tum", *args, "--save_results", str(zip_path), "--no_warnings"])
    logger = logging.getLogger("evo")
    saved = (logger.handlers[:], logger.propagate, logger.level)
    out = io.StringIO()
    code = 0
    try:
        with contextlib.redirect_stdout(out), warnings.catch_warnings():
            import_module(f"evo.cli.{app}").run(args_ns)
    except Exception as err:  # evo's console script reports these and exits 1
        out.write(f"\n{type(err).__name__}: {err}")
        code = 1
    finally:
        logger.handlers[:], logger.propagate = saved[0], saved[1]
        logger.setLevel(saved[2])
    return EvoRun(code, out.getvalue())
