"""``vimu array``: the array geometry seen from the virtual frame, and its noise gains."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

from vimu.core.errors import VimuError
from vimu.fusion import DEFAULT_RANK_TOL
from vimu.fusion.fdir_config import FdirConfig
from vimu.terminal import add_wide, paragraph, warning_line

# The reader, the array and the detectability are imported where they run: `vimu array --help`
# needs none of them (they bring numpy and scipy, ~0.6 s).


def register(sub) -> None:
    p = sub.add_parser("array")
    p.add_argument("--calib", required=True, type=Path, help="Kalibr IMU-chain YAML")
    p.add_argument("--reference", default="centroid", help="'centroid' or a member IMU name")
    p.add_argument(
        "--imus", default=None, help="comma-separated members (default: all but imu0 if others exist)"
    )
    p.add_argument("--rank-tol", type=float, default=DEFAULT_RANK_TOL)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument(
        "--far",
        type=float,
        default=FdirConfig().far_per_hour,
        metavar="PER_HOUR",
        help="FDIR false alarms per hour for the minimum detectable bias (default %(default)s)",
    )
    p.add_argument(
        "--window",
        type=float,
        default=FdirConfig().window_s,
        metavar="S",
        help="FDIR window in s for the minimum detectable bias (default %(default)s)",
    )
    add_wide(p)
    p.set_defaults(run=run)


def default_members(names: list[str]) -> list[str]:
    """Kalibr's imu0 is the chain's body reference (on MagPIE the RealSense IMU, no CSV): left out."""
    return [n for n in names if n != "imu0"] if len(names) > 2 and "imu0" in names else names


def run(args) -> int:
    import numpy as np
    from scipy.spatial.transform import Rotation

    from vimu.datasets.kalibr import read_imu_chain
    from vimu.fusion.array import build_array
    from vimu.fusion.fdir import detectability

    calibs = read_imu_chain(args.calib)
    members = args.imus.split(",") if args.imus else default_members(list(calibs))
    unknown = [m for m in members if m not in calibs]
    if unknown:
        raise VimuError(
            f"no entry '{unknown[0]}' (it has {', '.join(calibs)})", source=args.calib, field="--imus"
        )
    array = build_array([calibs[m] for m in members], args.reference, rank_tol=args.rank_tol)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        maps = array.check_observability()
    gains = array.gains()
    quats = Rotation.from_matrix(
        np.transpose(array.R_imu_virtual, (0, 2, 1))
    ).as_quat()  # R_virtual_imu, xyzw
    doc = {
        "reference": array.reference,
        "rank_tol": array.rank_tol,
        "p_body_virtual_m": array.p_body_virtual.tolist(),
        "imus": [
            {"name": n, "p_virtual_imu_m": p.tolist(), "q_virtual_imu_xyzw": q.tolist()}
            for n, p, q in zip(array.names, array.p_virtual_imu, quats, strict=True)
        ],
        "singular_values_Y_m": maps.singular_values.tolist(),
        "rank_Y": maps.rank,
        "unobservable_alpha_axes": maps.unobservable_axes.tolist(),
        "gain_gyro": gains["gyro"].tolist(),
        "gain_accel": gains["accel"].tolist(),
        "warnings": [str(w.message) for w in caught],
    }
    rate = next((calibs[m].rate_hz for m in members if calibs[m].rate_hz), None) or 100.0
    noise = [calibs[m].noise for m in members]
    if len(members) >= 2 and all(n is not None for n in noise):
        doc["fdir"] = detectability(
            array,
            np.array([n.gyro_white for n in noise]) * np.sqrt(rate),
            np.array([n.accel_white for n in noise]) * np.sqrt(rate),
            FdirConfig(far_per_hour=args.far, window_s=args.window),
            rate,
        )
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"virtual frame: {array.reference} (origin at {np.round(array.p_body_virtual, 4)} m in body)")
    print(f"{'imu':>6} {'x [m]':>9} {'y [m]':>9} {'z [m]':>9}   q_virtual_imu (x, y, z, w)")
    for d in doc["imus"]:
        p, q = d["p_virtual_imu_m"], d["q_virtual_imu_xyzw"]
        print(
            f"{d['name']:>6} {p[0]:9.4f} {p[1]:9.4f} {p[2]:9.4f}   "
            f"({q[0]:+.4f}, {q[1]:+.4f}, {q[2]:+.4f}, {q[3]:+.4f})"
        )
    print(
        f"singular values of Y [m]: {np.array2string(maps.singular_values, precision=5)}, "
        f"rank {maps.rank} at relative tolerance {array.rank_tol:g}"
    )
    for w in doc["warnings"]:
        print(warning_line(w, wide=args.wide, pointer="(see --json)"))
    print(f"noise gain gyro:  {np.array2string(gains['gyro'], precision=3)}")
    print(f"noise gain accel: {np.array2string(gains['accel'], precision=3)}")
    fd = doc.get("fdir")
    if fd is None:
        print("FDIR: no noise densities in the calibration, no minimum detectable bias")
        return 0
    text = (
        f"FDIR at {fd['rate_hz']:g} Hz, window {fd['window_epochs']} epochs, {fd['far_per_hour']:g} "
        f"false alarms/h (calibration densities): minimum detectable bias (Pd {fd['pd']:g}) per axis "
        "x, y, z of each IMU's frame; "
        "isolability 1 = orthogonal to every other IMU's fault, 0 = indistinguishable"
    )
    print(paragraph(text, wide=args.wide))
    for sensor, unit in (("gyro", "rad/s"), ("accel", "m/s^2")):
        s = fd[sensor]
        print(f"  {sensor}: parity dof {s['dof']}, {s['test']} test threshold {s['threshold']:.1f}")
        for i, name in enumerate(array.names):
            mdb, iso = np.array(s["mdb"][i]), np.array(s["isolability"][i])
            print(
                f"    {name:>6} MDB {np.array2string(mdb, precision=4)} {unit}  isolability "
                f"{np.array2string(iso, precision=2)}"
            )
    return 0
