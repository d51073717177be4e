"""The ``vimu`` entry point: `vimu --help` lists every command without importing any of them."""

from __future__ import annotations

import subprocess
import sys

import pytest

from vimu.main import COMMANDS, SUMMARIES, main


def test_help_lists_every_command_without_loading_the_library():
    code = (
        "import sys, contextlib, io\n"
        "from vimu.main import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    try: main(['--help'])\n"
        "    except SystemExit: pass\n"
        "libs = ('numpy', 'scipy', 'gtsam', 'cv2', 'matplotlib', 'evo')\n"
        "heavy = sorted(m for m in libs if m in sys.modules)\n"
        "print(heavy); print(out.getvalue())\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    heavy, _, listing = done.stdout.partition("\n")
    assert heavy == "[]", heavy
    for name in COMMANDS:
        assert name in listing and SUMMARIES[name][:30] in listing, name
    assert set(SUMMARIES) == set(COMMANDS)


# What a command's `--help` must not import: each costs 0.1-1 s to load, and none is needed
# to build a parser (the command modules import them where the command runs).
HEAVY = ("scipy", "gtsam", "cv2", "matplotlib", "evo", "pandas", "dask", "distributed", "rosbags", "pycolmap")
# numpy (~0.1 s) only where a parser's choices or defaults come from a module built on it: the
# IMU preset names (vimu.fusion.presets), the Allan defaults (vimu.fusion.allan), the fault kinds
# (vimu.fusion.faults).
NUMPY_IN_HELP = ("simulate", "synth", "allan", "inject")


def test_each_commands_help_loads_no_heavy_library():
    """One fresh interpreter runs ``main([CMD, '--help'])`` for every command in turn and lists,
    after each, the libraries that entered ``sys.modules`` (one a command loaded stays loaded, so
    it is named at the first command that loaded it; those allowed numpy run last)."""
    assert set(NUMPY_IN_HELP) <= set(COMMANDS)
    code = (
        "import sys, contextlib, io\n"
        "from vimu.main import COMMANDS, main\n"
        f"libs, seen = {('numpy', *HEAVY)!r}, set()\n"
        f"for name in sorted(COMMANDS, key=lambda n: n in {NUMPY_IN_HELP!r}):\n"
        "    with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "        try: main([name, '--help'])\n"
        "        except SystemExit: pass\n"
        "    loaded = [m for m in libs if m in sys.modules and m not in seen]\n"
        "    seen.update(loaded)\n"
        "    print(name, ','.join(loaded) or '-', f'usage: vimu {name}' in out.getvalue())\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    rows = [line.split() for line in done.stdout.splitlines()]
    assert sorted(r[0] for r in rows) == sorted(COMMANDS), done.stdout
    assert all(r[2] == "True" for r in rows), done.stdout  # each printed its own help
    allowed = {name: {"numpy"} if name in NUMPY_IN_HELP else set() for name in COMMANDS}
    loaded = {name: libs for name, libs, _ in rows if set(libs.split(",")) - {"-"} - allowed[name]}
    assert not loaded, f"--help loaded libraries (command: the libraries it loaded first): {loaded}"


def test_version_and_a_commands_help(capsys):
    from vimu import __version__

    with pytest.raises(SystemExit) as end:
        main(["--version"])
    assert end.value.code == 0 and capsys.readouterr().out.strip() == f"vimu {__version__}"
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    assert "--align" in capsys.readouterr().out  # the named command's full parser
    with pytest.raises(SystemExit) as end:
        main(["evall"])
    assert end.value.code == 2 and "invalid choice: 'evall'" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS)
def test_each_command_starts_as_a_program(command):
    """One subprocess per command: ``python -m vimu CMD --help`` imports the command and builds
    its parser in a fresh interpreter (the in-process tests cover what the commands do)."""
    done = subprocess.run([sys.executable, "-m", "vimu", command, "--help"], capture_output=True, text=True)
    assert done.returncode == 0 and f"usage: vimu {command}" in done.stdout, done.stderr
