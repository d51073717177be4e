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
