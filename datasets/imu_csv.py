"""IMU sample CSVs: the MagPIE layout ``t,gx,gy,gz,ax,ay,az`` and EuRoC/ASL ``imu0/data.csv``.

- MagPIE/vimu: header ``t,gx,gy,gz,ax,ay,az``; ``t`` integer ns; rad/s; m/s² (specific force).
  Columns may come in any order; extra columns are ignored.
- EuRoC/ASL: header ``#timestamp [ns],w_RS_S_x [rad s^-1],...,a_RS_S_z [m s^-2]``; same units.

Reading validates every value (NaN/inf, unparsable, missing columns, empty file) and cleans the
stamps with :func:`vimu.fusion.timealign.clean_stamps` (duplicates dropped, small backwards
steps sorted in — both counted in ``samples.cleaning``).
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.types import ImuSamples
from vimu.datasets.csvtable import read_table
from vimu.fusion.timealign import clean_stamps

COLUMNS = ("t", "gx", "gy", "gz", "ax", "ay", "az")
_EUROC = {
    "#timestamp [ns]": "t",
    "timestamp [ns]": "t",
    "w_RS_S_x [rad s^-1]": "gx",
    "w_RS_S_y [rad s^-1]": "gy",
    "w_RS_S_z [rad s^-1]": "gz",
    "a_RS_S_x [m s^-2]": "ax",
    "a_RS_S_y [m s^-2]": "ay",
    "a_RS_S_z [m s^-2]": "az",
}


def read_imu_csv(path: str | PathLike, *, name: str | None = None, clean: bool = True) -> ImuSamples:
    """Read one IMU's CSV into cleaned :class:`ImuSamples` (frame = the file's IMU frame).

    ``name`` defaults to the file stem (``imu3.csv`` → ``imu3``), the Kalibr entry it matches.
    """
    path = Path(path)
    t_ns, values = read_table(path, COLUMNS, aliases=_EUROC, what="samples")
    name = name or path.stem
    samples = ImuSamples(t_ns, values[:, :3], values[:, 3:], frame=name, name=name)
    if not clean:
        return samples
    report = clean_stamps(t_ns, source=str(path))
    out = samples.slice(report.index)
    out.cleaning = report
    return out


def write_imu_csv(path: str | PathLike, samples: ImuSamples) -> Path:
    """Write ``t,gx,gy,gz,ax,ay,az`` (t int ns; values with round-trip float precision)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        if len(samples):
            body = np.column_stack([samples.gyro, samples.accel])
            lines = [
                f"{t}," + ",".join(repr(float(v)) for v in row)
                for t, row in zip(samples.t_ns.tolist(), body.tolist(), strict=True)
            ]
            fh.write("\n".join(lines) + "\n")
    return path
