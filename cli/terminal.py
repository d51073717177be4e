"""Text for a terminal: tables and warnings that fit ``WIDTH`` columns unless ``--wide`` is given.

Everything cut here is kept whole in the command's JSON/CSV/report files; a cut warning ends
with a pointer to where its full text is.
"""

from __future__ import annotations

import re
import sys
import textwrap

WIDTH = 100


def add_wide(parser) -> None:
    """The ``--wide`` option: every column and the full warnings, whatever the width."""
    parser.add_argument(
        "--wide",
        action="store_true",
        help=f"print every column and full warnings (default: fit {WIDTH} columns; files keep all)",
    )


_PARENTHETICAL = re.compile(r"\s*\([^()]*\)")
# "warning: /a/b/run/trajectory.tum: ..." -> the path's last two parts ("run/trajectory.tum").
_LEADING_PATH = re.compile(r"^(?P<prefix>(?:warning: )?)[^\s:]*/(?P<name>[^\s:/]+/[^\s:/]+): ")


def short(text: str, width: int = WIDTH, pointer: str = "") -> str:
    """``text`` on one line of at most ``width`` characters. If it is longer, parenthesized
    details go first (the last one first), then the end; a cut line ends with ``…`` and then
    ``pointer`` (where the full text is)."""
    text = " ".join(text.split())
    if len(text) <= width:
        return text
    # A leading file path gives way to its name first: what is wrong with it matters more.
    text = _LEADING_PATH.sub(lambda m: f"{m['prefix']}…/{m['name']}: ", text, count=1)
    if len(text) <= width:
        return text
    tail = f"… {pointer}" if pointer else "…"
    room = max(width - len(tail), 10)
    while len(text) > room:
        details = list(_PARENTHETICAL.finditer(text))
        if not details:
            break
        last = details[-1]
        text = text[: last.start()] + text[last.end() :]
    cut = text[:room]
    if len(text) > room and " " in cut[room // 2 :]:
        cut = cut[: cut.rfind(" ")]
    return cut.rstrip(",;:( ") + tail


def warning_line(text: str, *, wide: bool = False, pointer: str = "") -> str:
    """``warning: text``, cut to one line of ``WIDTH`` (``pointer`` says where the rest is)."""
    line = f"warning: {' '.join(text.split())}"
    return line if wide else short(line, WIDTH, pointer)


def print_warnings(texts: list[str], *, pointer: str = "", wide: bool = False) -> None:
    """Each of ``texts`` as one :func:`warning_line` on stderr."""
    for text in texts:
        print(warning_line(text, wide=wide, pointer=pointer), file=sys.stderr)


def paragraph(text: str, *, wide: bool = False, indent: str = "") -> str:
    """Prose wrapped at ``WIDTH``, continuation lines starting with ``indent`` (left as one
    line with ``wide``)."""
    text = " ".join(text.split())
    return text if wide else textwrap.fill(text, WIDTH, subsequent_indent=indent)


def table(headers: list[str], rows: list[list[str]], *, right: tuple[int, ...] = ()) -> str:
    """Columns padded to their widest cell, two spaces apart; ``right`` columns right-aligned."""
    widths = [max(len(str(c)) for c in col) for col in zip(headers, *rows, strict=True)]

    def line(cells) -> str:
        return "  ".join(
            str(c).rjust(w) if i in right else str(c).ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    return "\n".join([line(headers), line(["-" * w for w in widths]), *(line(r) for r in rows)])
