"""IMU CSV reading and writing: round trip, EuRoC header, float stamps, and each bad cell named."""

from __future__ import annotations

import numpy as np
import pytest

from vimu.core.errors import VimuError
from vimu.core.types import ImuSamples
from vimu.datasets.imu_csv import read_imu_csv, write_imu_csv

HEADER = "t,gx,gy,gz,ax,ay,az\n"


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    s = ImuSamples(
        10**18 + np.arange(500, dtype=np.int64) * 9_523_810,
        rng.normal(size=(500, 3)),
        rng.normal(size=(500, 3)),
    )
    back = read_imu_csv(write_imu_csv(tmp_path / "imu7.csv", s))
    assert back.name == "imu7" and np.array_equal(back.t_ns, s.t_ns)
    assert np.array_equal(back.gyro, s.gyro) and np.array_equal(back.accel, s.accel)
    assert back.cleaning.n_duplicates == 0 and back.cleaning.n_reordered == 0


def test_euroc_header_and_column_order(tmp_path):
    p = tmp_path / "data.csv"
    p.write_text(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
        "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n"
        "1403715273262142976,-0.099,0.14,0.02,8.1,-1.9,-0.1\n"
    )
    s = read_imu_csv(p, name="imu0")
    assert s.t_ns[0] == 1403715273262142976 and s.gyro[0, 1] == 0.14 and s.accel[0, 0] == 8.1
    q = tmp_path / "shuffled.csv"
    q.write_text("ax,ay,az,t,gx,gy,gz,temp\n1,2,3,100,4,5,6,25\n")
    r = read_imu_csv(q)
    assert r.t_ns[0] == 100 and list(r.gyro[0]) == [4, 5, 6] and list(r.accel[0]) == [1, 2, 3]


def test_float_stamps_are_rounded_to_ns(tmp_path):
    p = tmp_path / "f.csv"
    p.write_text(HEADER + "1.5e3,0,0,0,0,0,9.8\n2500.4,0,0,0,0,0,9.8\n")
    assert list(read_imu_csv(p).t_ns) == [1500, 2500]


def test_duplicates_and_small_backsteps_are_repaired_and_counted(tmp_path):
    p = tmp_path / "d.csv"
    rows = [0, 10, 20, 20, 40, 30, 50, 60]
    p.write_text(HEADER + "".join(f"{t * 10**6},{t},0,0,0,0,9.8\n" for t in rows))
    s = read_imu_csv(p)
    assert list(s.t_ns // 10**6) == [0, 10, 20, 30, 40, 50, 60]
    assert list(s.gyro[:, 0]) == [0, 10, 20, 30, 40, 50, 60]  # each value stays with its stamp
    assert s.cleaning.n_duplicates == 1 and s.cleaning.n_reordered == 1
    assert s.cleaning.max_backstep_ns == 10 * 10**6


@pytest.mark.parametrize(
    "body, field, needle",
    [
        ("1,0,x,0,0,0,0\n", "gy", "data row 1: not a number: 'x'"),
        ("1,0,0,0,0,0,0\n2,0,0,0,0,0,0\nabc,0,0,0,0,0,0\n", "t", "data row 3: not a number: 'abc'"),
        ("nan,0,0,0,0,0,0\n", "t", "NaN or inf stamp"),
        ("1,0,0,0,0,0,0\n2,0,0,0,0,-inf,0\n", "ay", "NaN or inf at data row 2"),
        ("1,0,0,0,0,0\n", None, "data row 1 has 6 fields, the header has 7"),
        ("1,0,0,0,0,0,0\n2,0,0,0,0,0\n", None, "data row 2 has 6 fields"),
    ],
)
def test_bad_cells_are_named(tmp_path, body, field, needle):
    p = tmp_path / "bad.csv"
    p.write_text(HEADER + body)
    with pytest.raises(VimuError) as err:
        read_imu_csv(p)
    assert needle in str(err.value) and str(p) in str(err.value)
    assert err.value.field == field


def test_missing_file(tmp_path):
    with pytest.raises(VimuError, match="file not found"):
        read_imu_csv(tmp_path / "nope.csv")
