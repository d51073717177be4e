"""Open a dataset by format name: what a run configuration's ``dataset:`` section names.

``asl`` (EuRoC/ASL folder), ``magpie`` (a MagPIE drive folder) or ``bag`` (ROS1/ROS2 bag). The
Kalibr IMU chain is the one given, else ``kalibr_imu_chain.yaml`` in (or beside) the dataset.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.core.sequence import Sequence
from vimu.datasets.magpie import CHAIN_FILE

FORMATS = ("asl", "magpie", "bag")


def find_imu_chain(path: Path, imu_chain: Path | None = None) -> Path | None:
    """``imu_chain`` (which must exist), else ``kalibr_imu_chain.yaml`` in or beside ``path``, else None."""
    if imu_chain is not None:
        if not imu_chain.is_file():
            raise VimuError("file not found", source=imu_chain, field="dataset.imu_chain")
        return imu_chain
    for folder in (path, path.parent) if path.is_dir() else (path.parent,):
        if (folder / CHAIN_FILE).is_file():
            return folder / CHAIN_FILE
    return None


def load_dataset(
    path: str | PathLike, fmt: str, *, imu_chain: str | PathLike | None = None, progress: bool = True
) -> Sequence:
    """Read the dataset at ``path`` in format ``fmt`` (one of :data:`FORMATS`) into a ``Sequence``."""
    from vimu.datasets.kalibr import read_imu_chain

    path = Path(path)
    if fmt not in FORMATS:
        raise VimuError(f"expected one of {', '.join(FORMATS)}", source=path, field="dataset.format")
    if not path.exists():
        raise VimuError("dataset not found", source=path, field="dataset.path")
    chain = find_imu_chain(path, None if imu_chain is None else Path(imu_chain))
    if fmt == "magpie":
        from vimu.datasets.magpie import read_magpie

        return read_magpie(path, imu_chain=chain)
    calibrations = read_imu_chain(chain) if chain is not None else None
    if fmt == "asl":
        from vimu.datasets.euroc import read_euroc

        seq = read_euroc(path)
        if calibrations:
            # An ASL folder's sensor.yaml has no intrinsics; the Kalibr chain does.
            seq.calibrations.update(calibrations)
        return seq
    from vimu.datasets.rosbag import read_bag

    return read_bag(path, calibrations=calibrations, progress=progress)
