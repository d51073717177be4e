"""Which dataset layout a path holds: ``asl``, ``magpie``, ``dso`` or ``bag``.

``detect_format`` looks only at file names (nothing is parsed), so it is cheap and never fails;
``resolve_format`` turns a configured format (``auto`` or a name) into the one to read, and
refuses a configured format the path does not hold when another one fits, naming that one.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.datasets.dso import looks_like_dso

FORMATS = ("asl", "magpie", "dso", "bag")
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
_EXPECTS = {
    "asl": "mav0/ with camK/data.csv or imuK/data.csv (EuRoC/ASL)",
    "magpie": "imuK.csv files (MagPIE drive)",
    "dso": "imu.txt or camK/times.txt (TUM-VI/DSO layout)",
    "bag": "a .bag, .db3 or .mcap file, or a ROS2 bag folder with metadata.yaml",
}


def _looks_like_asl(path: Path) -> bool:
    root = path / "mav0" if (path / "mav0").is_dir() else path
    return any(root.glob("*/data.csv"))


def _looks_like_magpie(path: Path) -> bool:
    return any(re.fullmatch(r"imu\d+\.csv", p.name) for p in path.iterdir())


def detected_formats(path: str | PathLike) -> list[str]:
    """Every layout ``path`` holds, most specific first (TUM-VI folders hold both ``mav0/`` and ``dso/``)."""
    path = Path(path)
    if path.is_file():
        return ["bag"] if path.suffix in BAG_SUFFIXES else []
    if not path.is_dir():
        return []
    found = []
    if (path / "metadata.yaml").is_file() and any(p.suffix in BAG_SUFFIXES for p in path.iterdir()):
        found.append("bag")
    if _looks_like_asl(path):
        found.append("asl")
    if looks_like_dso(path):
        found.append("dso")
    if _looks_like_magpie(path):
        found.append("magpie")
    return found


def detect_format(path: str | PathLike) -> str | None:
    """The layout at ``path`` (one of ``FORMATS``; the first of several), or None when none fits."""
    found = detected_formats(path)
    return found[0] if found else None


def resolve_format(path: str | PathLike, configured: str, *, field: str = "dataset.format") -> str:
    """``configured`` if the path holds it (or nothing recognisable), the detected one for ``auto``."""
    found = detected_formats(path)
    if configured == "auto":
        if not found:
            expected = "; ".join(f"{k}: {v}" for k, v in _EXPECTS.items())
            raise VimuError(f"no known dataset layout here (expected {expected})", source=path, field=field)
        return found[0]
    if configured not in FORMATS:
        raise VimuError(
            f"unknown format {configured!r} (auto, {', '.join(FORMATS)})", source=path, field=field
        )
    if found and configured not in found:
        raise VimuError(
            f"is set to {configured!r}, but the path holds no {_EXPECTS[configured]}; it holds "
            f"{_EXPECTS[found[0]]}: set format: {found[0]} (or auto)",
            source=path,
            field=field,
        )
    return configured
