"""The ``vimu`` command line: a thin dispatcher over ``vimu.commands.*``."""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from vimu import __version__
from vimu.core.errors import VimuError

# Subcommand modules in vimu.commands, in the order `vimu --help` lists them.
COMMANDS: tuple[str, ...] = (
    "fuse",
    "array",
    "eval",
    "sweep",
    "simulate",
    "allan",
    "study",
    "synth",
    "align-gt",
    "run",
    "demo",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vimu",
        description="Fuse several MEMS IMUs into a virtual IMU and evaluate it in visual-inertial odometry.",
    )
    parser.add_argument("--version", action="version", version=f"vimu {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"vimu.commands.{name.replace('-', '_')}")
        module.register(sub)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    # Library warnings (e.g. an unobservable direction) are for the user: no source line dump.
    print(f"warning: {message}", file=sys.stderr if file is None else file)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _one_line_warning
    try:
        return int(args.run(args) or 0)
    except VimuError as err:
        print(f"vimu {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vimu {args.command}: interrupted", file=sys.stderr)
        return 130
