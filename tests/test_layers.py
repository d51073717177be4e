"""The layering: every ``from vimu.``/``import vimu.`` in the installed folders follows the allowed
matrix (docs/architecture.md), so a back-edge fails CI.

    core ← fusion ← {datasets, vio};  runs (the run folder) ← {core, fusion, datasets, vio};
    eval ← {core, fusion, datasets, runs};  commands and the ``vimu`` entry point on top;
    nothing imports ``vimu.commands`` (the entry point loads them by name).
"""

from __future__ import annotations

import ast
from pathlib import Path

from test_packaging import FOLDERS, ROOT

# Layer → the layers its modules may import (its own included).
ALLOWED: dict[str, set[str]] = {
    "core": {"core"},
    "fusion": {"core", "fusion"},
    "datasets": {"core", "fusion", "datasets"},
    "vio": {"core", "fusion", "vio"},
    "runs": {"core", "fusion", "datasets", "vio", "runs"},
    "eval": {"core", "fusion", "datasets", "runs", "eval"},
    "commands": {"core", "fusion", "datasets", "vio", "runs", "eval", "vimu"},
    "vimu": {"core", "fusion", "datasets", "vio", "runs", "eval", "vimu"},
}


def layer(module: str) -> str:
    """``vimu.fusion.virtual`` → ``fusion``; ``vimu``, ``vimu.main`` → ``vimu`` (the entry point)."""
    parts = module.split(".")
    if len(parts) > 1 and parts[1] in ALLOWED:
        return parts[1]
    return "vimu"


def package_dirs(root: Path = ROOT) -> dict[str, Path]:
    """Import name → folder, as pyproject's ``package-dir`` installs them."""
    return {name: root / folder for folder, name in FOLDERS.items()}


def modules(dirs: dict[str, Path]) -> dict[str, Path]:
    """Every module of the packages: dotted name → file (subfolders included)."""
    out: dict[str, Path] = {}
    for package, folder in dirs.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("").parts
            out[".".join((package, *rel)).removesuffix(".__init__")] = path
    return out


def imports(path: Path, module: str, known: set[str]) -> list[tuple[int, str]]:
    """(line, imported vimu module) for every import in the file, function-local ones too."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "vimu"]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolved against the importing package
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            if base.split(".")[0] != "vimu":
                continue
            for alias in node.names:  # `from vimu import runs` imports the module vimu.runs
                sub = f"{base}.{alias.name}"
                found.append((node.lineno, sub if sub in known else base))
    return found


def violations(dirs: dict[str, Path]) -> list[str]:
    mods = modules(dirs)
    bad = []
    for module, path in mods.items():
        for line, target in imports(path, module, set(mods)):
            if target.startswith("vimu.commands") and not module.startswith("vimu.commands."):
                bad.append(f"{path}:{line}: {module} imports {target} (nothing imports vimu.commands)")
            elif module.startswith("vimu.commands.") and target.startswith("vimu.commands"):
                bad.append(f"{path}:{line}: {module} imports {target} (commands share code via the library)")
            elif layer(target) not in ALLOWED[layer(module)]:
                bad.append(f"{path}:{line}: {module} ({layer(module)}) imports {target} ({layer(target)})")
    return bad


def test_every_import_follows_the_layers():
    dirs = package_dirs()
    assert set(dirs) >= {"vimu", "vimu.core", "vimu.fusion", "vimu.vio", "vimu.datasets", "vimu.eval"}
    mods = modules(dirs)
    assert "vimu.runs" in mods and "vimu.commands.run" in mods and "vimu.fusion.virtual" in mods
    assert violations(dirs) == []


def _tree(tmp_path: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    names = {"cli": "vimu", "core": "vimu.core", "fusion": "vimu.fusion", "eval": "vimu.eval"}
    return {name: tmp_path / folder for folder, name in names.items()}


def test_a_back_edge_fails(tmp_path):
    ok = {
        "cli/__init__.py": "",
        "cli/commands/__init__.py": "",
        "cli/commands/eval.py": "from vimu.eval import report\n",
        "core/__init__.py": "",
        "core/errors.py": "",
        "fusion/__init__.py": "",
        "fusion/virtual.py": "from vimu.core.errors import VimuError\nfrom . import array\n",
        "fusion/array.py": "from ..core import errors\n",
        "eval/__init__.py": "",
        "eval/report.py": "def f():\n    from vimu.fusion import virtual\n",
    }
    assert violations(_tree(tmp_path / "ok", ok)) == []
    back = {
        **ok,
        "core/bad.py": "def f():\n    from vimu.fusion.virtual import fuse\n",  # core → fusion
        "fusion/worse.py": "from vimu import __version__\n",  # fusion → the entry point
        "eval/cmd.py": "import vimu.commands.eval\n",  # a library module importing a command
        "fusion/rel.py": "from ..eval import report\n",  # relative back-edge
    }
    found = violations(_tree(tmp_path / "back", back))
    assert len(found) == 4, found
    assert any("vimu.core.bad (core) imports vimu.fusion.virtual (fusion)" in f for f in found)
    assert any("vimu.fusion.worse (fusion) imports vimu (vimu)" in f for f in found)
    assert any("nothing imports vimu.commands" in f for f in found)
    assert any("vimu.fusion.rel (fusion) imports vimu.eval.report (eval)" in f for f in found)
