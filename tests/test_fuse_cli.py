"""`vimu fuse` / `vimu array` from the command line: real data, and every bad input named in one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from vimu.datasets.imu_csv import read_imu_csv
from vimu.main import main

HEADER = "t,gx,gy,gz,ax,ay,az\n"


@pytest.fixture
def vimu(capsys):
    """``vimu ARGS`` in this process: its exit code, stdout and stderr."""

    def run(*args: str) -> SimpleNamespace:
        capsys.readouterr()
        code = main(list(args))
        out = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err)

    return run


@pytest.fixture
def chain(tmp_path: Path) -> Path:
    path = tmp_path / "chain.yaml"
    lines = []
    for k, (x, y, z) in enumerate(((0.05, 0.0, 0.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.25)), start=1):
        lines += [
            f"imu{k}:",
            "  T_i_b:",
            f"  - [1.0, 0.0, 0.0, {-x}]",
            f"  - [0.0, 1.0, 0.0, {-y}]",
            f"  - [0.0, 0.0, 1.0, {-z}]",
            "  - [0.0, 0.0, 0.0, 1.0]",
            "  time_offset: 0.0",
        ]
    path.write_text("\n".join(lines) + "\n")
    return path


def _csv(path: Path, n: int = 200, start: int = 10**18) -> Path:
    t = start + np.arange(n, dtype=np.int64) * 10_000_000
    rows = [f"{ti},0.1,0.2,0.3,0.0,0.0,9.81" for ti in t]
    path.write_text(HEADER + "\n".join(rows) + "\n")
    return path


def _inputs(tmp_path: Path) -> list[Path]:
    return [_csv(tmp_path / f"imu{k}.csv") for k in (1, 2, 3)]


def test_synthetic_rows_fuse_and_exit_zero(tmp_path, chain, capsys):
    out = tmp_path / "v.csv"
    assert main(["fuse", "--calib", str(chain), "--out", str(out), *map(str, _inputs(tmp_path))]) == 0
    v = read_imu_csv(out)
    np.testing.assert_allclose(v.gyro, [[0.1, 0.2, 0.3]] * len(v), atol=1e-12)
    printed = capsys.readouterr().out
    assert "epochs: 200 on the clock, 200 written" in printed and "noise gains" in printed


@pytest.mark.parametrize(
    "mutate, needle",
    [
        (lambda p: p.write_text(""), "empty file"),
        (lambda p: p.write_text("t,gx,gy,gz,ax,ay\n1,0,0,0,0,0\n"), "field 'az': missing column"),
        (lambda p: p.write_text(HEADER + "1,0,nan,0,0,0,9.8\n2,0,0,0,0,0,9.8\n"), "field 'gy': NaN or inf"),
        (lambda p: p.write_text(HEADER + "1,0,inf,0,0,0,9.8\n"), "NaN or inf"),
        (
            lambda p: p.write_text(
                HEADER + "2000000000,0,0,0,0,0,9.8\n1000000000,0,0,0,0,0,9.8\n"
                "1000000001,0,0,0,0,0,9.8\n1000000002,0,0,0,0,0,9.8\n"
            ),
            "field 't': stamps go backwards",
        ),
        (lambda p: p.write_text(HEADER), "no samples"),
        (lambda p: p.rename(p.with_name("imu9.csv")), "no entry 'imu9'"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, chain, mutate, needle, vimu):
    paths = _inputs(tmp_path)
    mutate(paths[1])
    if not paths[1].exists():
        paths[1] = paths[1].with_name("imu9.csv")
    proc = vimu("fuse", "--calib", str(chain), "--out", str(tmp_path / "v.csv"), *map(str, paths))
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("warning:")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert needle in lines[0] and str(paths[1].name) in lines[0]


def test_fewer_than_two_imus_and_bad_yaml(tmp_path, chain, vimu):
    paths = _inputs(tmp_path)
    proc = vimu("fuse", "--calib", str(chain), "--out", str(tmp_path / "v.csv"), str(paths[0]))
    assert proc.returncode == 2 and "at least 2" in proc.stderr
    broken = tmp_path / "broken.yaml"
    broken.write_text(chain.read_text().replace("  T_i_b:", "  T_x_y:", 2))
    proc = vimu("fuse", "--calib", str(broken), "--out", str(tmp_path / "v.csv"), *map(str, paths))
    assert proc.returncode == 2 and "field 'imu1.T_i_b': missing" in proc.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text(chain.read_text().replace("[1.0, 0.0, 0.0, -0.05]", "[1.0, 0.0, 0.0]", 1))
    proc = vimu("fuse", "--calib", str(bad), "--out", str(tmp_path / "v.csv"), *map(str, paths))
    assert proc.returncode == 2 and "imu1.T_i_b" in proc.stderr and "4x4" in proc.stderr


def test_real_drive_with_backwards_stamps_and_gaps(magpie_dir, tmp_path, vimu):
    """talbot_ugv_2 has backwards stamps in imu1 and imu2 and gaps up to ~76 ms."""
    drive = magpie_dir / "talbot_ugv_2"
    out = tmp_path / "virtual.csv"
    proc = vimu(
        "fuse",
        "--calib",
        str(magpie_dir / "kalibr_imu_chain.yaml"),
        "--out",
        str(out),
        "--summary",
        str(tmp_path / "s.json"),
        *[str(drive / f"imu{k}.csv") for k in range(1, 6)],
    )
    assert proc.returncode == 0, proc.stderr
    assert "not observable" in proc.stderr  # the column axis
    v = read_imu_csv(out, clean=False)
    assert np.all(np.diff(v.t_ns) > 0)
    import json

    summary = json.loads((tmp_path / "s.json").read_text())
    reordered = {r["name"]: r["cleaning"]["n_reordered"] for r in summary["imus"]}
    assert reordered["imu1"] >= 1 and reordered["imu2"] >= 1
    # no output epoch lies inside any member's gap beyond the limit unless it was fused without it
    for k, rep in enumerate(summary["imus"]):
        s = read_imu_csv(drive / f"imu{k + 1}.csv")
        steps = np.diff(s.t_ns)
        limit = rep["period_ms"] * 1e6 * 3
        big = np.flatnonzero(steps > limit)
        for i in big:
            inside = (v.t_ns > s.t_ns[i]) & (v.t_ns < s.t_ns[i + 1])
            assert inside.sum() == 0 or summary["epochs_reduced"] > 0
    assert summary["epochs_written"] + summary["epochs_dropped"] == summary["epochs_total"]


def test_array_gains_on_the_magpie_column(magpie_dir, vimu):
    import json

    calib = str(magpie_dir / "kalibr_imu_chain.yaml")
    centroid = json.loads(vimu("array", "--calib", calib, "--json").stdout)
    assert [d["name"] for d in centroid["imus"]] == ["imu1", "imu2", "imu3", "imu4", "imu5"]
    assert max(centroid["gain_accel"]) <= 0.5
    np.testing.assert_allclose(centroid["gain_gyro"], 1 / np.sqrt(5), rtol=1e-9)
    assert centroid["rank_Y"] == 2 and len(centroid["warnings"]) == 1
    at_imu1 = json.loads(vimu("array", "--calib", calib, "--reference", "imu1", "--json").stdout)
    lateral = sorted(at_imu1["gain_accel"])[1:]
    # extrapolating α over the 15 cm lever arm to the column's end: 1/N + d²/Σd² for a line
    assert all(0.75 <= g <= 0.95 for g in lateral)


def test_module_entry_point_has_help():
    """The one subprocess test here (``python -m vimu``); tests/test_cli.py runs each command once."""
    proc = subprocess.run([sys.executable, "-m", "vimu", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "fuse" in proc.stdout


def test_summary_json_holds_numbers_and_the_bound_is_marked(magpie_dir, tmp_path, vimu):
    """talbot_ugv_1 at 100 Hz: no numpy printout in the JSON; imu5's accel y residual sigma comes
    out of the non-negative fit at exactly 0, which is marked, not shown as a measured zero."""
    drive = magpie_dir / "talbot_ugv_1"
    summary = tmp_path / "s.json"
    proc = vimu(
        "fuse", "--calib", str(magpie_dir / "kalibr_imu_chain.yaml"), "--rate", "100",
        "--out", str(tmp_path / "v.csv"), "--summary", str(summary),
        *[str(drive / f"imu{k}.csv") for k in range(1, 6)],
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    import json

    text = summary.read_text()
    assert '"[' not in text and "..." not in text  # no array printed as a string
    doc = json.loads(text)
    assert doc["imus"][0]["cleaning"] == {
        "n_raw": 7412,
        "n_duplicates": 0,
        "n_reordered": 0,
        "max_backstep_ns": 0,
    }
    bound = {r["name"]: r["sigma_at_bound"] for r in doc["imus"]}
    assert bound["imu5"] == ["accel y"] and doc["imus"][4]["accel_sigma"][1] == 0.0
    assert "0*" in proc.stdout and "at the fit's bound" in proc.stdout
    assert doc["warnings"] and "not observable" in doc["warnings"][0]
    # The terminal: one short warning line pointing at the JSON, every line within 100 columns.
    assert proc.stderr.strip() == (
        "warning: angular acceleration about axis [-0.006, -0.018, +1.000] is not observable… (see s.json)"
    )
    assert max(len(line) for line in proc.stdout.splitlines()) <= 100
