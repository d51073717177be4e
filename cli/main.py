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
    "fdir",
    "inject",
    "array",
    "eval",
    "sweep",
    "simulate",
    "allan",
    "study",
    "synth",
    "align-gt",
    "run",
    "export",
    "demo",
)


# One line per command for `vimu --help`, so listing them imports none of them (numpy, GTSAM,
# OpenCV, matplotlib): a command module is imported only when it runs. A command without a line
# here is imported to list it.
SUMMARIES: dict[str, str] = {
    "fuse": "fuse several raw IMU CSVs into one virtual IMU",
    "array": "print the IMU array geometry, singular values of Y and noise gains",
    "eval": "ATE/RPE of run folders against ground truth, with plots and a report",
    "sweep": "run a sweep of configurations x seeds on Dask; ATE/RPE over seeds with confidence intervals",
    "simulate": "simulate N IMUs on one rigid body (MagPIE-style CSVs + Kalibr YAML + TUM truth)",
    "allan": "Allan deviation and IEEE 952 noise fit of one IMU CSV (Kalibr imu.yaml out)",
    "study": "reproducible studies (scaling: Table 1 and Figure 1; vio-scaling: VIO ATE against N IMUs)",
    "synth": "render a synthetic visual-inertial sequence (ASL + Kalibr YAMLs + TUM truth [+ ROS1 bag])",
    "align-gt": "estimate the clock offset and rotation between ground truth and an IMU",
    "run": "run VIO (or IMU-only dead reckoning) on a dataset with one IMU or the virtual IMU",
    "demo": "synthetic hallway: VIO with one IMU vs the 5-IMU virtual IMU, evaluated, in one command",
    "export": "write a dataset whose imu0 is any IMU source, with configs for other VIO systems",
    "fdir": "fault detection and isolation on an IMU array's parity residuals",
    "inject": "inject a fault (bias, ramp, stuck, spikes, ...) into an IMU CSV",
}


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line plus where to look (the usage block is --help's)."""

    command: str | None = None  # the top-level parser's named command (unknown options land there)

    def error(self, message: str):
        prog = f"{self.prog} {self.command}" if self.command else self.prog
        self.exit(2, f"{prog}: error: {' '.join(message.split())} (see {prog} --help)\n")


def _named_command(argv: list[str]) -> str | None:
    """The subcommand on the command line (the first non-option word), if it is one."""
    word = next((a for a in argv if not a.startswith("-")), None)
    return word if word in COMMANDS else None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser for ``argv``: the named command's full parser, the others listed by summary."""
    parser = _Parser(
        prog="vimu",
        description="Fuse several MEMS IMUs into a virtual IMU and evaluate it in visual-inertial odometry.",
    )
    parser.add_argument("--version", action="version", version=f"vimu {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    named = _named_command(sys.argv[1:] if argv is None else argv)
    parser.command = named
    for name in COMMANDS:
        if name == named:
            importlib.import_module(f"vimu.commands.{name.replace('-', '_')}").register(sub)
        elif named is None:  # listing only: no command module (and no library) imported
            sub.add_parser(name, help=SUMMARIES[name])
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    # Library warnings (e.g. an unobservable direction) are for the user: no source line dump.
    print(f"warning: {message}", file=sys.stderr if file is None else file)


def main(argv: list[str] | None = None) -> int:
    args = build_parser(argv).parse_args(argv)
    warnings.showwarning = _one_line_warning
    try:
        return int(args.run(args) or 0)
    except VimuError as err:
        print(f"vimu {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vimu {args.command}: interrupted", file=sys.stderr)
        return 130
