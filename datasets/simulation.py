"""A simulated multi-IMU recording as a folder in the MagPIE layout, and array layout files.

The folder ``vimu simulate`` writes: ``imu1.csv .. imuN.csv`` (``t,gx,gy,gz,ax,ay,az``, t int ns,
raw readings in each IMU's frame), ``kalibr_imu_chain.yaml`` (the calibration the readings were
made with), ``gt.txt`` (exact body pose in the world, TUM) and ``simulation.json`` (how it was
simulated), so ``vimu fuse`` and ``vimu allan`` run on it unchanged.

Layout files (an array's geometry): a Kalibr IMU chain (``.yaml``) or a CSV with columns
``name,px,py,pz,qx,qy,qz,qw`` (the IMU's position in the body, m, and R_body_imu as a quaternion).
"""

from __future__ import annotations

import csv
import json
from os import PathLike
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration
from vimu.datasets.imu_csv import write_imu_csv
from vimu.datasets.kalibr import read_imu_chain, write_imu_chain
from vimu.datasets.tum import write_tum
from vimu.fusion import simulate as sim

LAYOUT_CSV_COLUMNS = ("name", "px", "py", "pz", "qx", "qy", "qz", "qw")
CHAIN_FILE = "kalibr_imu_chain.yaml"
TRUTH_FILE = "gt.txt"
DESCRIPTION_FILE = "simulation.json"


def read_layout_csv(path: Path) -> list[ImuCalibration]:
    """Ideal calibrations at the poses a layout CSV lists (see the module docstring)."""
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in LAYOUT_CSV_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise VimuError(
                f"missing columns {missing}; expected {','.join(LAYOUT_CSV_COLUMNS)}", source=path
            )
        rows = list(reader)
    if not rows:
        raise VimuError("no IMU rows", source=path)
    try:
        values = np.array([[float(r[c]) for c in LAYOUT_CSV_COLUMNS[1:]] for r in rows])
    except ValueError as err:
        raise VimuError(f"not a number: {err}", source=path) from None
    if not np.all(np.isfinite(values)):
        raise VimuError("contains NaN or inf", source=path)
    return sim.layout_from_poses([r["name"] for r in rows], values[:, :3], values[:, 3:], source=str(path))


def read_layout_file(path: str | PathLike, field: str = "--layout") -> list[ImuCalibration]:
    """An array's calibrations from a Kalibr YAML or a layout CSV."""
    path = Path(path)
    if not path.is_file():
        raise VimuError(
            f"not a layout name ({', '.join(sim.LAYOUTS)}) nor an existing file", source=path, field=field
        )
    if path.suffix.lower() in (".yaml", ".yml"):
        return list(read_imu_chain(path).values())
    if path.suffix.lower() == ".csv":
        return read_layout_csv(path)
    raise VimuError("layout file must be a Kalibr YAML (.yaml) or a CSV (.csv)", source=path, field=field)


def write_simulation(
    out: str | PathLike, result: sim.Simulation, description: dict, *, progress: bool = True
) -> Path:
    """Write the simulated recording ``result`` and ``description`` (→ ``simulation.json``, with
    the file list added) into the folder ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in tqdm(list(result.imus), desc="write", unit="file", disable=not progress):
        write_imu_csv(out / f"{name}.csv", result.imus[name])
    write_imu_chain(out / CHAIN_FILE, result.calibrations)
    write_tum(out / TRUTH_FILE, sim.to_pose_trajectory(result.truth))
    files = {
        "imus": [f"{n}.csv" for n in result.imus],
        "calibration": CHAIN_FILE,
        "ground_truth": f"{TRUTH_FILE} (TUM, body in world)",
    }
    (out / DESCRIPTION_FILE).write_text(json.dumps({**description, "files": files}, indent=2))
    return out
