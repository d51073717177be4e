"""The suite's scheduling list names files that exist: a renamed or deleted test file would
otherwise drop out of the longest-first order without a word."""

from __future__ import annotations

from pathlib import Path

from conftest import LONGEST_FIRST


def test_longest_first_names_existing_test_files_once():
    here = Path(__file__).parent
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    missing = [name for name in LONGEST_FIRST if not (here / name).is_file()]
    assert not missing, f"tests/conftest.py LONGEST_FIRST names files that do not exist: {missing}"
