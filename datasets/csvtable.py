"""Numeric CSV tables with a header line: stamps in integer ns plus float columns.

One reader for the IMU and Tango CSVs: named columns in any order (extra columns ignored),
numpy's C parser, and every failure reworded to name the file, the data row and the field.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError


class _CellError(ValueError):
    """One unparsable cell: which column and what went wrong."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field, self.message = field, message


def _column_names(header: str, aliases: Mapping[str, str]) -> list[str]:
    names = [raw.strip() for raw in header.split(",")]
    return [aliases.get(name, name.lstrip("#").strip()) for name in names]


def _load(path: Path, columns: list[str], wanted: tuple[str, ...], dtype) -> np.ndarray:
    idx = [columns.index(c) for c in wanted]
    try:
        return np.loadtxt(path, delimiter=",", skiprows=1, usecols=idx, dtype=dtype, ndmin=2)
    except ValueError as err:
        text = str(err)
        bad = re.search(r"could not convert string '(.*)' to \w+ at row (\d+), column (\d+)", text)
        if bad:
            row, field = int(bad.group(2)) + 1, columns[int(bad.group(3)) - 1]
            raise _CellError(field, f"data row {row}: not a number: '{bad.group(1)}'") from None
        width = re.search(r"number of columns changed from \d+ to (\d+) at row (\d+)", text) or re.search(
            r"invalid column index \d+ at row (?P<row>\d+) with (?P<n>\d+) columns", text
        )
        if width:
            n, row = (width.group("n"), width.group("row")) if "n" in width.groupdict() else width.groups()
            raise VimuError(
                f"data row {row} has {n} fields, the header has {len(columns)}", source=path
            ) from None
        raise VimuError(f"cannot parse ({text})", source=path) from None


def read_table(
    path: Path, columns: tuple[str, ...], *, aliases: Mapping[str, str] | None = None, what: str = "rows"
) -> tuple[np.ndarray, np.ndarray]:
    """(t_ns (n,) int64, values (n, len(columns) − 1) float64) from a CSV whose first column
    named in ``columns`` is the stamp. Stamps written as floats (``1.7e18``) are accepted,
    rounded to ns (they carry only ~0.2 µs precision). NaN/inf anywhere is an error."""
    if not path.is_file():
        raise VimuError("file not found", source=path)
    with path.open() as fh:
        header = fh.readline()
        has_data = any(line.strip() for line in fh)
    if not header.strip():
        raise VimuError(f"empty file: expected a header '{','.join(columns)}' and {what}", source=path)
    names = _column_names(header, aliases or {})
    missing = [c for c in columns if c not in names]
    if missing:
        raise VimuError(
            f"missing column(s) {', '.join(missing)}; header has {', '.join(names)}",
            source=path,
            field=missing[0],
        )
    if not has_data:
        raise VimuError(f"no {what} after the header", source=path)
    stamp = columns[0]
    try:
        values = _load(path, names, columns[1:], np.float64)
        try:
            with warnings.catch_warnings():
                # numpy < 2.3 parses '1.7e18' or 'nan' as an integer through a float, with only a
                # DeprecationWarning; take the float path below, as newer numpy does.
                warnings.simplefilter("error", DeprecationWarning)
                t_ns = _load(path, names, (stamp,), np.int64)[:, 0]
        except (_CellError, DeprecationWarning):
            t = _load(path, names, (stamp,), np.float64)[:, 0]
            if not np.all(np.isfinite(t)):
                raise _CellError(
                    stamp, f"data row {int(np.argmax(~np.isfinite(t))) + 1}: NaN or inf stamp"
                ) from None
            t_ns = np.round(t).astype(np.int64)
    except _CellError as err:
        raise VimuError(err.message, source=path, field=err.field) from None
    bad = ~np.isfinite(values)
    if bad.any():
        row, k = np.argwhere(bad)[0]
        raise VimuError(
            f"NaN or inf at data row {row + 1} ({int(bad.sum())} bad values in all)",
            source=path,
            field=columns[1 + k],
        )
    return t_ns, values
