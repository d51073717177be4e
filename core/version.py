"""The package version, here so every layer can name it (reports, ``vimu --version``).

pyproject.toml's ``version`` is this value (tests/test_packaging.py checks the two agree).
"""

__version__ = "0.1.0"
