"""TUM trajectory files: one pose per line, ``t[s] x y z qx qy qz qw``, ``#`` comments.

Stamps are parsed from their decimal text straight into int64 nanoseconds, so a stamp such
as ``1713722594.131355047`` survives a round trip exactly (a float64 would keep only ~0.2 µs).

Repair (documented, reported in ``PoseTrajectory.repairs``): rows that repeat the previous
row exactly (a logger writing the same pose twice, as Tango does) are dropped and counted under
``"duplicate_rows_dropped"``. Anything else that breaks strictly increasing stamps is an error.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory

_COLUMNS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
_STAMP = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_FLOAT = re.compile(r"[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|inf|nan)", re.IGNORECASE)


def decimal_seconds_to_ns(text: np.ndarray, *, source: str | PathLike, lines: np.ndarray) -> np.ndarray:
    """Decimal strings of seconds (e.g. ``"1403715273.26214"``) → int64 ns, without float rounding.

    text: (n,) str; lines: (n,) file line numbers for error messages. Exponent notation falls
    back to float parsing (already rounded by whoever wrote it). Digits beyond ns are rounded.
    """
    text = np.char.strip(np.asarray(text, dtype=str))
    out = np.empty(text.shape[0], dtype=np.int64)
    has_exp = np.char.find(np.char.lower(text), "e") >= 0
    plain = ~has_exp
    if np.any(plain):
        t = text[plain]
        neg = np.char.startswith(t, "-")
        t = np.char.lstrip(t, "+-")
        whole, _, frac = np.char.partition(t, ".").T
        frac10 = np.char.ljust(frac, 10, "0").astype("U10")
        try:
            sec = np.where(whole == "", "0", whole).astype(np.int64)
            frac_int = np.where(frac10 == "", "0", frac10).astype(np.int64)
        except ValueError:
            _raise_bad_number(text[plain], lines[plain], source, "t")
        # Round to the nearest ns using the tenth fractional digit.
        ns = sec * 1_000_000_000 + (frac_int + 5) // 10
        out[plain] = np.where(neg, -ns, ns)
    if np.any(has_exp):
        try:
            out[has_exp] = np.round(text[has_exp].astype(float) * 1e9).astype(np.int64)
        except ValueError:
            _raise_bad_number(text[has_exp], lines[has_exp], source, "t")
    return out


def ns_to_decimal_seconds(t_ns: np.ndarray) -> np.ndarray:
    """int64 ns → exact decimal second strings with 9 fractional digits, (n,) str."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    sign = np.where(t_ns < 0, "-", "")
    mag = np.abs(t_ns)
    whole = (mag // 1_000_000_000).astype(str)
    frac = np.char.zfill((mag % 1_000_000_000).astype(str), 9)
    return np.char.add(np.char.add(np.char.add(sign, whole), "."), frac)


def _raise_bad_number(text: np.ndarray, lines: np.ndarray, source, field: str):
    # Only on the error path: find the first offending cell for the message.
    pattern = _STAMP if field == "t" else _FLOAT
    for value, line in zip(text, lines, strict=True):
        if not pattern.fullmatch(value.strip()):
            raise VimuError(f"line {line}: {str(value)!r} is not a number", source=source, field=field)
    raise VimuError("unparseable number", source=source, field=field)


def read_tum(path: str | PathLike, *, world: str = "world", body: str = "body") -> PoseTrajectory:
    """Read a TUM trajectory into ``T_world_body(t)``.

    Accepts whitespace or comma separators. Errors (``VimuError`` naming file, line and field):
    missing file, no poses, a row without 8 columns, non-numeric or NaN/inf values, a zero or
    far-from-unit quaternion, stamps that are not strictly increasing after the duplicate-row
    repair described in the module docstring.
    """
    path = Path(path)
    if path.is_dir():
        raise VimuError("is a folder, not a TUM file (t x y z qx qy qz qw)", source=path)
    if not path.is_file():
        raise VimuError("file not found", source=path)
    raw = path.read_text().splitlines()
    lines: list[int] = []
    rows: list[list[str]] = []
    for number, line in enumerate(raw, start=1):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if line:
            lines.append(number)
            rows.append(line.split())
    if not rows:
        raise VimuError("no poses (empty or only comments)", source=path)
    widths = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    if np.any(widths != 8):
        i = int(np.flatnonzero(widths != 8)[0])
        raise VimuError(
            f"line {lines[i]}: {widths[i]} columns, expected 8 (t x y z qx qy qz qw)",
            source=path,
            field="columns",
        )
    cells = np.array(rows, dtype=str)
    line_no = np.asarray(lines)

    # Exact repeats of the previous row: the documented repair.
    dup = np.zeros(len(rows), dtype=bool)
    dup[1:] = np.all(cells[1:] == cells[:-1], axis=1)
    cells, line_no = cells[~dup], line_no[~dup]

    t_ns = decimal_seconds_to_ns(cells[:, 0], source=path, lines=line_no)
    try:
        values = cells[:, 1:].astype(float)
    except ValueError:
        for k in range(1, 8):
            try:
                cells[:, k].astype(float)
            except ValueError:
                _raise_bad_number(cells[:, k], line_no, path, _COLUMNS[k])
        raise
    bad = ~np.isfinite(values)
    if np.any(bad):
        r, c = np.argwhere(bad)[0]
        raise VimuError(f"line {line_no[r]}: value is {values[r, c]}", source=path, field=_COLUMNS[c + 1])
    step = np.diff(t_ns)
    if np.any(step <= 0):
        i = int(np.flatnonzero(step <= 0)[0])
        what = "repeated" if step[i] == 0 else "goes backwards"
        raise VimuError(
            f"line {line_no[i + 1]}: stamp {what} (previous line {line_no[i]}) and the row is not an exact "
            "duplicate; stamps must be strictly increasing",
            source=path,
            field="t",
        )
    norm = np.linalg.norm(values[:, 3:], axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-2):
        i = int(np.flatnonzero(np.abs(norm - 1.0) > 1e-2)[0])
        raise VimuError(
            f"line {line_no[i]}: quaternion norm {norm[i]:.4g}, expected 1", source=path, field="q"
        )
    repairs = {"duplicate_rows_dropped": int(dup.sum())} if dup.any() else {}
    return PoseTrajectory(t_ns, values[:, :3], values[:, 3:], world, body, repairs, str(path))


def write_tum(path: str | PathLike, traj: PoseTrajectory, *, header: bool = True) -> Path:
    """Write ``traj`` as TUM: exact ns stamps as decimal seconds, floats in shortest round-trip form."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = [ns_to_decimal_seconds(traj.t_ns)]
    values = np.hstack([traj.p_world_body, traj.q_world_body_xyzw])
    cols += [values[:, k].astype(str) for k in range(7)]
    text = "\n".join(" ".join(row) for row in np.stack(cols, axis=1)) if len(traj) else ""
    with path.open("w") as f:
        if header:
            f.write(f"# timestamp[s] x y z qx qy qz qw  ({traj.body} in {traj.world})\n")
        f.write(text + ("\n" if text else ""))
    return path
