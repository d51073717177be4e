"""The installed distribution: one import name, every source module inside it, one CLI."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {
    "cli": "vimu",
    "core": "vimu.core",
    "fusion": "vimu.fusion",
    "datasets": "vimu.datasets",
    "vio": "vimu.vio",
    "eval": "vimu.eval",
}


def test_every_package_folder_is_listed_in_pyproject():
    text = (ROOT / "pyproject.toml").read_text()
    block = re.search(r"^packages = \[(.*?)\]", text, re.S | re.M).group(1)
    listed = set(re.findall(r'"([\w.]+)"', block))
    assert "vimu.fusion" in listed
    for folder, name in FOLDERS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            dotted = ".".join([name, *rel.parts]) if rel.parts else name
            assert dotted in listed, f"{init.parent} is not installed: add '{dotted}' to pyproject packages"


def test_every_module_imports_under_vimu():
    for folder, name in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if parts == ["__main__"]:
                continue
            importlib.import_module(".".join([name, *parts]))


def test_one_version():
    from vimu.core.version import __version__

    text = (ROOT / "pyproject.toml").read_text()
    assert re.search(r'^version = "([^"]+)"', text, re.M).group(1) == __version__
    assert importlib.import_module("vimu").__version__ == __version__
