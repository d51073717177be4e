"""A small writer of OpenCV ``FileStorage`` YAML (``%YAML:1.0``), the format of VINS-Fusion,
ORB-SLAM3 and Kimera-VIO configs.

``cv2.FileStorage`` itself refuses the dotted keys those projects use (``Camera.fx``,
``IMU.NoiseGyro``), though it reads them, so the text is written here and the tests read it
back with ``cv2.FileStorage``. Floats are written in their shortest round-trip form and always
with a decimal point or exponent (ORB-SLAM3 checks ``isReal()``); matrices as ``!!opencv-matrix``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from vimu.core.errors import VimuError


@dataclass(frozen=True)
class Matrix:
    """An ``!!opencv-matrix``: ``dt`` ``d`` (float64) or ``f`` (float32; the text keeps every digit)."""

    value: np.ndarray
    dt: str = "d"


@dataclass(frozen=True)
class Comment:
    text: str


def real(value: float) -> str:
    value = float(value)
    if not np.isfinite(value):
        raise VimuError(f"cannot write {value} to an OpenCV YAML file", field="value")
    text = repr(value)
    return text if any(c in text for c in ".e") else text + ".0"


def _scalar(value) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return real(value)
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {type(value).__name__}")


def _lines(doc: Mapping, indent: int) -> list[str]:
    pad = " " * indent
    out = []
    for key, value in doc.items():
        if isinstance(value, Comment):
            out.append(f"{pad}# {value.text}")
        elif isinstance(value, Matrix):
            m = np.atleast_2d(np.asarray(value.value, dtype=float))
            data = ", ".join(real(v) for v in m.ravel())
            out += [
                f"{pad}{key}: !!opencv-matrix",
                f"{pad}   rows: {m.shape[0]}",
                f"{pad}   cols: {m.shape[1]}",
                f"{pad}   dt: {value.dt}",
                f"{pad}   data: [{data}]",
            ]
        elif isinstance(value, Mapping):
            out.append(f"{pad}{key}:")
            out += _lines(value, indent + 3)
        elif isinstance(value, list | tuple):
            out.append(f"{pad}{key}: [{', '.join(_scalar(v) for v in value)}]")
        else:
            out.append(f"{pad}{key}: {_scalar(value)}")
    return out


def dumps(doc: Mapping) -> str:
    """``doc`` (keys → scalars, lists, mappings, ``Matrix``, ``Comment``) as OpenCV YAML text."""
    return "%YAML:1.0\n---\n" + "\n".join(_lines(doc, 0)) + "\n"
