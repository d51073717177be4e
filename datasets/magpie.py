"""MagPIE recordings (the paper's multi-IMU rig): ``imuK.csv`` + Kalibr IMU chain + Tango ground truth.

Layout (``../shared/data/magpie``)::

    kalibr_imu_chain.yaml        Kalibr IMU-chain calibration (one level above the drives)
    talbot_ugv_1/imu1.csv ...    raw IMU samples, t,gx,gy,gz,ax,ay,az (int ns, rad/s, m/s²)
    talbot_ugv_1/tango_start.csv, tango_area.csv   Tango poses (see ``vimu.datasets.tango``)
    talbot_ugv_1/gt.txt          the same ground truth as TUM (used when the Tango CSVs are absent)

The IMU streams stay raw (uncalibrated, each in its own frame ``imuK``); their calibrations
come from the chain. ``imuv.csv`` (the authors' own virtual IMU, known to be wrong) is not read.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.core.sequence import Sequence
from vimu.datasets.imu_csv import read_imu_csv
from vimu.datasets.kalibr import read_imu_chain
from vimu.datasets.tango import AREA_FILE, START_FILE, read_tango
from vimu.datasets.tum import read_tum

CHAIN_FILE = "kalibr_imu_chain.yaml"
_IMU_FILE = re.compile(r"imu(\d+)\.csv")


def find_imu_chain(folder: Path) -> Path | None:
    """The Kalibr chain next to the drive or one level up, if there is one."""
    for candidate in (folder / CHAIN_FILE, folder.parent / CHAIN_FILE):
        if candidate.is_file():
            return candidate
    return None


def read_magpie(
    folder: str | PathLike, *, imu_chain: str | PathLike | None = None, require_calibration: bool = True
) -> Sequence:
    """Read one MagPIE drive into a ``Sequence`` (IMUs ``imu1``.., Tango ground truth).

    imu_chain: the Kalibr IMU-chain YAML (default: ``kalibr_imu_chain.yaml`` in the folder or its
    parent). With ``require_calibration`` every IMU file must have a chain entry.
    Ground truth: Tango CSVs composed area ← device; else ``gt.txt``; else none.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise VimuError("folder not found", source=folder)
    files = sorted(
        (p for p in folder.iterdir() if _IMU_FILE.fullmatch(p.name)),
        key=lambda p: int(_IMU_FILE.fullmatch(p.name)[1]),
    )
    if not files:
        raise VimuError("no imuK.csv files (expected imu1.csv ... imu5.csv)", source=folder)
    chain_path = Path(imu_chain) if imu_chain is not None else find_imu_chain(folder)
    calibs = {}
    if chain_path is not None:
        calibs = read_imu_chain(chain_path)
    elif require_calibration:
        raise VimuError(f"no {CHAIN_FILE} in the folder or its parent; pass imu_chain", source=folder)
    seq = Sequence(metadata={"reader": "magpie", "source": str(folder), "imu_chain": str(chain_path)})
    for path in files:
        name = path.stem
        if require_calibration and name not in calibs:
            raise VimuError(
                f"no calibration entry for {name} (entries: {', '.join(calibs)})", source=chain_path
            )
        seq.imus[name] = read_imu_csv(path, name=name)
        if name in calibs:
            seq.calibrations[name] = calibs[name]
    if (folder / START_FILE).is_file() and (folder / AREA_FILE).is_file():
        seq.ground_truth = read_tango(folder)
    elif (folder / "gt.txt").is_file():
        seq.ground_truth = read_tum(folder / "gt.txt", world="area", body="device")
    seq.metadata["cleaning"] = {k: v.cleaning.describe() for k, v in seq.imus.items() if v.cleaning}
    if seq.ground_truth is not None:
        seq.metadata["ground_truth_repairs"] = dict(seq.ground_truth.repairs)
    return seq
