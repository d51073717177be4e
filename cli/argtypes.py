"""Argument types shared by the commands: a wrong value is an argparse error naming the option,
the valid range and the value given (one line, exit 2)."""

from __future__ import annotations

import argparse
import math


def positive(unit: str):
    """A float > 0 (``unit`` names what it measures in the message, e.g. ``"s"``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number of {unit}, got {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"must be > 0 {unit}, got {text}")
        return value

    parse.__name__ = f"positive {unit}"
    return parse
