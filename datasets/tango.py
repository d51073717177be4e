"""Google Tango pose CSVs (MagPIE layout) and the area ← start ← device composition.

``tango_start.csv``: ``t,px,py,pz,rx,ry,rz,rw`` (t int ns; m; quaternion x, y, z, w), the device
pose in the start-of-service frame, ``T_start_device(t)``. ``tango_area.csv``: the same columns,
the start-of-service frame in the gravity-aligned area-description frame, ``T_area_start(t)``
(nearly constant). Ground truth is the device in the area frame:
``T_area_device(t) = T_area_start(first row) ∘ T_start_device(t)``.

Repair (documented, counted in ``PoseTrajectory.repairs``): rows that repeat the previous row
exactly (Tango's logger writes ~5% of poses twice) are dropped. A repeated stamp with a
different pose, or a stamp going backwards, is an error.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory, compose_fixed
from vimu.datasets.csvtable import read_table

COLUMNS = ("t", "px", "py", "pz", "rx", "ry", "rz", "rw")
START_FILE = "tango_start.csv"
AREA_FILE = "tango_area.csv"


def read_tango_csv(path: str | PathLike, *, world: str, body: str) -> PoseTrajectory:
    """One Tango CSV → ``T_world_body(t)`` (see the module docstring for the repair)."""
    path = Path(path)
    t_ns, values = read_table(path, COLUMNS, what="poses")
    table = np.column_stack([t_ns.astype(np.float64), values])
    dup = np.zeros(t_ns.shape[0], dtype=bool)
    dup[1:] = (t_ns[1:] == t_ns[:-1]) & np.all(table[1:] == table[:-1], axis=1)
    t_ns, values = t_ns[~dup], values[~dup]
    row_of = np.flatnonzero(~dup) + 1  # data-row numbers in the file for messages
    step = np.diff(t_ns)
    if np.any(step <= 0):
        i = int(np.flatnonzero(step <= 0)[0])
        what = "repeats with a different pose" if step[i] == 0 else "goes backwards"
        raise VimuError(f"stamp at data row {row_of[i + 1]} {what}", source=path, field="t")
    repairs = {"duplicate_rows_dropped": int(dup.sum())} if dup.any() else {}
    return PoseTrajectory(t_ns, values[:, :3], values[:, 3:], world, body, repairs, str(path))


def compose_area_device(area_start: PoseTrajectory, start_device: PoseTrajectory) -> PoseTrajectory:
    """``T_area_device(t) = T_area_start(first pose) ∘ T_start_device(t)``.

    The area transform is Tango's (nearly constant) relocalization; its first pose is used, as
    the MagPIE ground truth does. ``repairs`` adds both inputs' counts and
    ``area_drift_mm``: how far the later area poses move the start frame's origin (a check that
    "nearly constant" holds).
    """
    R0 = area_start.rotations[0].as_matrix()
    p0 = area_start.p_world_body[0]
    out = compose_fixed(R0, p0, start_device, frame=area_start.world)
    drift = float(np.max(np.linalg.norm(area_start.p_world_body - p0, axis=1))) * 1e3
    out.repairs = {
        "start_duplicate_rows_dropped": start_device.repairs.get("duplicate_rows_dropped", 0),
        "area_duplicate_rows_dropped": area_start.repairs.get("duplicate_rows_dropped", 0),
        "area_drift_mm": round(drift, 3),
    }
    return out


def read_tango(folder: str | PathLike) -> PoseTrajectory:
    """MagPIE ``tango_start.csv`` + ``tango_area.csv`` → device pose in the area frame."""
    folder = Path(folder)
    start = read_tango_csv(folder / START_FILE, world="start", body="device")
    area = read_tango_csv(folder / AREA_FILE, world="area", body="start")
    out = compose_area_device(area, start)
    out.source = str(folder / START_FILE)
    return out
