"""TUM trajectory reading/writing: exact ns stamps, repairs and errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory
from vimu.datasets.tum import decimal_seconds_to_ns, read_tum, write_tum


def _traj(n: int = 50, seed: int = 0) -> PoseTrajectory:
    rng = np.random.default_rng(seed)
    t = 1_713_722_594_131_355_047 + np.cumsum(rng.integers(1, 10_000_000, n))
    return PoseTrajectory(
        t, rng.normal(size=(n, 3)) * 10, Rotation.random(n, rng=rng).as_quat(), "area", "device"
    )


def test_round_trip_is_exact(tmp_path):
    traj = _traj()
    path = write_tum(tmp_path / "gt.txt", traj)
    back = read_tum(path, world="area", body="device")
    np.testing.assert_array_equal(back.t_ns, traj.t_ns)
    np.testing.assert_array_equal(back.p_world_body, traj.p_world_body)
    # Normalization on read may move the last bit only.
    np.testing.assert_allclose(back.q_world_body_xyzw, traj.q_world_body_xyzw, rtol=0, atol=1e-15)
    assert (back.world, back.body, back.repairs) == ("area", "device", {})


def test_decimal_stamps_keep_nanoseconds():
    text = np.array(
        ["1713722594.131355047", "1403715273.26214", "12", "-0.5", "1.4037152732621429e9", "3.0000000005"]
    )
    ns = decimal_seconds_to_ns(text, source="x", lines=np.arange(6))
    # The last value has a tenth fractional digit: rounded half up to the nearest ns.
    expected = [
        1713722594131355047,
        1403715273262140000,
        12_000_000_000,
        -500_000_000,
        1403715273262142976,
        3_000_000_001,
    ]
    # Exponent form goes through float64: within 256 ns at 1.4e18 ns.
    assert list(ns[:4]) == expected[:4] and ns[5] == expected[5]
    assert abs(int(ns[4]) - expected[4]) <= 256


def test_exact_repeats_are_dropped_and_counted(tmp_path):
    rows = [
        "# comment",
        "1.0 0 0 0 0 0 0 1",
        "1.0 0 0 0 0 0 0 1",
        "",
        "1.5 1 2 3 0 0 0 1",
        "1.5 1 2 3 0 0 0 1",
        "2.0 1 2 3 0 0 1 0",
    ]
    (tmp_path / "a.txt").write_text("\n".join(rows) + "\n")
    traj = read_tum(tmp_path / "a.txt")
    assert traj.repairs == {"duplicate_rows_dropped": 2}
    assert list(traj.t_ns) == [1_000_000_000, 1_500_000_000, 2_000_000_000]
    np.testing.assert_array_equal(traj.p_world_body[1], [1, 2, 3])


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("", "no poses"),
        ("# only a comment\n", "no poses"),
        ("1.0 0 0 0 0 0 1\n", "line 1: 7 columns"),
        ("1.0 0 0 0 0 0 0 1\n2.0 0 nan 0 0 0 0 1\n", "line 2"),
        ("1.0 0 0 0 0 0 0 1\n2.0 0 abc 0 0 0 0 1\n", "'abc' is not a number"),
        ("1.0 0 0 0 0 0 0 1\nx.0 0 0 0 0 0 0 1\n", "'x.0' is not a number"),
        ("1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n", "line 2: stamp goes backwards"),
        ("1.0 0 0 0 0 0 0 1\n1.0 1 0 0 0 0 0 1\n", "line 2: stamp repeated"),
        ("1.0 0 0 0 0 0 0 0\n", "quaternion norm 0"),
    ],
)
def test_bad_files_name_file_and_line(tmp_path, content, needle):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(VimuError) as err:
        read_tum(path)
    assert needle in str(err.value) and "bad.txt" in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(VimuError, match="file not found"):
        read_tum(tmp_path / "nope.txt")


def test_real_tango_gt(magpie_dir):
    traj = read_tum(magpie_dir / "talbot_ugv_1" / "gt.txt")
    # tango_start.csv has 9189 rows of which 431 repeat the previous row exactly.
    assert traj.repairs == {"duplicate_rows_dropped": 431}
    assert len(traj) == 9189 - 431
    assert traj.t_ns[0] == 1713722594131355300


def test_a_folder_is_not_a_tum_file(tmp_path):
    from vimu.core.errors import VimuError
    from vimu.datasets.tum import read_tum

    with pytest.raises(VimuError, match=r"is a folder, not a TUM file \(t x y z qx qy qz qw\)"):
        read_tum(tmp_path)
