"""Reading a YAML file whose top level must be a mapping, with errors that name the file.

YAML forbids tabs in indentation, but hand-edited calibration files (Kalibr camchains, EuRoC
``sensor.yaml``) often hold them. :func:`load_yaml_text` accepts such a file when its tabs have
one reading: leading tabs are expanded at widths 8, 4 and 2 and tabs inside a line become one
space; if every width that parses gives the same document, that document is returned.
Otherwise the error names the first line with a tab.

OpenCV's ``FileStorage`` writes a first line ``%YAML:1.0`` (EuRoC's ``sensor.yaml``, the Kalibr
files of OpenVINS and VINS-Fusion), which is not a YAML directive (YAML's is ``%YAML 1.1``) and
makes every YAML parser stop. The line is read as a comment; nothing else in the file changes.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from os import PathLike
from pathlib import Path

import yaml

from vimu.core.errors import VimuError

_TAB_WIDTHS = (8, 4, 2)
_OPENCV_DIRECTIVE = re.compile(r"\A(\s*)(%YAML:)", re.MULTILINE)
_UNPARSED = object()


def _untabbed(text: str, width: int) -> str:
    lines = []
    for line in text.splitlines():
        body = line.lstrip(" \t")
        lead = line[: len(line) - len(body)].expandtabs(width)
        lines.append(lead + body.replace("\t", " "))
    return "\n".join(lines)


def load_yaml_text(text: str, source: str | PathLike):
    """``yaml.safe_load(text)``, tolerating tabs and OpenCV's ``%YAML:1.0`` first line as
    described in the module docstring."""
    text = _OPENCV_DIRECTIVE.sub(r"\1# \2", text, count=1)  # same line numbers in errors
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        first_error = str(err).splitlines()[0]
        if "\t" not in text:
            raise VimuError(f"not valid YAML ({first_error})", source=source) from None
    parsed = []
    for width in _TAB_WIDTHS:
        try:
            parsed.append(yaml.safe_load(_untabbed(text, width)))
        except yaml.YAMLError:
            parsed.append(_UNPARSED)
    line = next(i for i, row in enumerate(text.splitlines(), start=1) if "\t" in row)
    if all(doc is _UNPARSED for doc in parsed):
        raise VimuError(
            f"not valid YAML: line {line} holds a tab, which YAML does not allow for indentation "
            f"({first_error}); replace the tabs with spaces",
            source=source,
            field=f"line {line}",
        )
    if any(doc is _UNPARSED or doc != parsed[0] for doc in parsed):
        raise VimuError(
            f"line {line} holds a tab whose indentation is ambiguous (it reads differently at tab "
            "widths 8, 4 and 2); replace the tabs with spaces",
            source=source,
            field=f"line {line}",
        )
    return parsed[0]


def read_yaml_mapping(path: str | PathLike, what: str) -> Mapping:
    """The parsed top-level mapping of ``path``; ``what`` describes the expected entries."""
    path = Path(path)
    if not path.is_file():
        raise VimuError("file not found", source=path)
    doc = load_yaml_text(path.read_text(), path)
    if not isinstance(doc, Mapping) or not doc:
        raise VimuError(f"expected a mapping of {what}", source=path)
    return doc
