"""The one user-facing error type (see CONVENTIONS: errors and output)."""

from __future__ import annotations

from os import PathLike


class VimuError(Exception):
    """A failure caused by the user's input, not by a bug in vimu.

    Carries where the problem is (``source``: a file path or a logical name such as
    ``"calibration"``), which ``field`` is wrong, and what was expected. The CLI prints
    ``str(err)`` as one line on stderr and exits with code 2.
    """

    def __init__(self, message: str, *, source: str | PathLike | None = None, field: str | None = None):
        self.message = message
        self.source = None if source is None else str(source)
        self.field = field
        super().__init__(message)

    def __str__(self) -> str:
        where = self.source or ""
        if self.field:
            where = f"{where}: field '{self.field}'" if where else f"field '{self.field}'"
        text = f"{where}: {self.message}" if where else self.message
        return " ".join(text.split())  # one line, always
