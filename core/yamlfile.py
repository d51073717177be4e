"""Reading a YAML file whose top level must be a mapping, with errors that name the file."""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from pathlib import Path

import yaml

from vimu.core.errors import VimuError


def read_yaml_mapping(path: str | PathLike, what: str) -> Mapping:
    """The parsed top-level mapping of ``path``; ``what`` describes the expected entries."""
    path = Path(path)
    if not path.is_file():
        raise VimuError("file not found", source=path)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise VimuError(f"not valid YAML ({str(err).splitlines()[0]})", source=path) from None
    if not isinstance(doc, Mapping) or not doc:
        raise VimuError(f"expected a mapping of {what}", source=path)
    return doc
