"""Ground truth in any format vimu reads, detected from the path.

- a folder: a MagPIE drive (``tango_start.csv`` + ``tango_area.csv``, composed into the area frame),
  else its ``gt.txt`` or ``groundtruth.txt`` (TUM);
- a ``.csv`` file: a Tango CSV (header with ``px`` .. ``rw``: the device in the start frame),
  else EuRoC ground truth (``state_groundtruth_estimate0/data.csv``);
- any other file: TUM (``t[s] x y z qx qy qz qw``).
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory
from vimu.datasets.euroc import read_euroc_groundtruth
from vimu.datasets.tango import AREA_FILE, START_FILE, read_tango, read_tango_csv
from vimu.datasets.tum import read_tum


def read_ground_truth(path: str | PathLike) -> PoseTrajectory:
    """Any ground-truth format vimu reads, chosen by what ``path`` is (see the module docstring)."""
    path = Path(path)
    if path.is_dir():
        if (path / START_FILE).is_file() and (path / AREA_FILE).is_file():
            return read_tango(path)
        for candidate in ("gt.txt", "groundtruth.txt"):
            if (path / candidate).is_file():
                return read_tum(path / candidate)
        raise VimuError(f"folder holds neither {START_FILE} + {AREA_FILE} nor gt.txt", source=path)
    if not path.is_file():
        raise VimuError("file not found", source=path)
    if path.suffix == ".csv":
        header = path.open().readline()
        if "px" in header and "rw" in header:
            return read_tango_csv(path, world="start", body="device")
        return read_euroc_groundtruth(path)
    return read_tum(path)
