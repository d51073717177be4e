"""`vimu allan` end to end: a simulated static IMU against its injected noise, the real MagPIE
and EuRoC records (dynamic: reported as upper bounds), and bad input as one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vimu.core.types import ImuSamples
from vimu.datasets.imu_csv import write_imu_csv
from vimu.datasets.noise_yaml import read_kalibr_imu_yaml
from vimu.fusion.motion import Static
from vimu.fusion.presets import get_preset
from vimu.fusion.simulate import simulate_array
from vimu.main import main

RATE = 100.0


def _load(path: Path) -> dict:
    """Strict JSON: NaN/Infinity are not JSON, vimu must write null."""

    def refuse(token):
        raise ValueError(f"{path} holds {token}")

    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.fixture(scope="module")
def static_csv(tmp_path_factory) -> tuple[Path, object]:
    """20 min of one static MEMS IMU (the paper's white noise and bias walk) at 100 Hz."""
    preset = get_preset("mems").white_and_walk()
    sim = simulate_array(Static(), "axes", preset, 1200.0, RATE, seed=4, n_imus=1)
    path = tmp_path_factory.mktemp("allan") / "imu1.csv"
    write_imu_csv(path, sim.imus["imu1"])
    return path, preset


@pytest.mark.slow
def test_static_record_recovers_injected_white_noise(static_csv, tmp_path, capsys):
    path, preset = static_csv
    assert main(["allan", str(path), "--out", str(tmp_path), "--inflation", "2"]) == 0
    out = capsys.readouterr().out
    assert "NOT A STATIC" not in out
    doc = _load(tmp_path / "allan.json")
    assert doc["static_check"]["static"] and doc["trustworthy"]
    assert doc["sampling"]["uniform"] and not doc["sampling"]["resampled"]
    for k, name in enumerate(("gx", "gy", "gz")):
        ch = doc["channels"][name]
        assert ch["white"]["unit"] == "rad/sqrt(s)"
        assert ch["white"]["value"] == pytest.approx(preset.gyro.white[k], rel=0.03)
        assert ch["random_walk"]["unit"] == "rad/s/sqrt(s)"
        assert len(ch["taus"]) == len(ch["adev"]) == len(ch["ci_low"]) == len(ch["ci_high"])
        assert all(lo <= a <= hi for lo, a, hi in zip(ch["ci_low"], ch["adev"], ch["ci_high"], strict=True))
    for k, name in enumerate(("ax", "ay", "az")):
        ch = doc["channels"][name]
        assert ch["white"]["unit"] == "m/s/sqrt(s)" and ch["bias_instability"]["unit"] == "m/s^2"
        assert ch["white"]["value"] == pytest.approx(preset.accel.white[k], rel=0.03)
    # Kalibr file: inflated densities, fitted values and the factor kept alongside.
    densities, rate = read_kalibr_imu_yaml(tmp_path / "imu.yaml")
    model = doc["noise_model"]
    assert rate == pytest.approx(RATE) and model["inflation"] == 2.0
    assert densities.gyro_white == pytest.approx(2 * model["fitted"]["gyro_white"], rel=1e-12)
    assert densities.accel_walk == pytest.approx(2 * model["fitted"]["accel_walk"], rel=1e-12)
    assert "vimu_inflation: 2.0" in (tmp_path / "imu.yaml").read_text()
    gtsam = model["gtsam_continuous_covariance_diagonal"]
    assert gtsam["gyroscope_covariance"] == pytest.approx(densities.gyro_white**2, rel=1e-12)
    per_sample = model["discrete_per_sample"]
    assert per_sample["gyro_white"] == pytest.approx(densities.gyro_white * np.sqrt(RATE), rel=1e-12)
    assert per_sample["accel_walk"] == pytest.approx(densities.accel_walk / np.sqrt(RATE), rel=1e-12)
    assert (tmp_path / "allan.png").stat().st_size > 20_000


def test_magpie_drive_refused_then_resampled_and_flagged(magpie_dir, tmp_path, capsys):
    path = magpie_dir / "talbot_ugv_1" / "imu1.csv"
    assert main(["allan", str(path), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "imu1.csv" in err and "field 't'" in err
    assert "non-uniform sampling" in err and "--resample" in err
    assert main(["allan", str(path), "--out", str(tmp_path), "--resample"]) == 0
    out = capsys.readouterr().out
    assert "NOT A STATIC RECORD" in out
    doc = _load(tmp_path / "allan.json")
    assert doc["sampling"]["resampled"] and doc["sampling"]["n_gaps"] >= 1
    assert doc["sampling"]["n_output"] > doc["n_samples_read"]
    assert not doc["static_check"]["static"] and not doc["trustworthy"]
    assert any(
        w.startswith("not a static record: every fitted value is an upper bound") for w in doc["warnings"]
    )
    # The driving record's "white noise" is far above the authors' static fit (4.7e-5 rad/√s).
    assert doc["channels"]["gx"]["white"]["value"] > 10 * 4.723e-05


@pytest.mark.slow
def test_euroc_imu_runs_and_is_flagged_dynamic(euroc_dir, tmp_path):
    path = euroc_dir / "mav0" / "imu0" / "data.csv"
    assert main(["allan", str(path), "--out", str(tmp_path)]) == 0
    doc = _load(tmp_path / "allan.json")
    assert doc["rate_hz"] == pytest.approx(200.0, rel=1e-6)
    assert doc["sampling"]["uniform"]
    assert not doc["static_check"]["static"]
    assert (tmp_path / "imu.yaml").exists() and (tmp_path / "allan.png").exists()


@pytest.mark.slow
def test_time_window_selects_samples(static_csv, tmp_path, capsys):
    path, _ = static_csv
    assert main(["allan", str(path), "--out", str(tmp_path), "--start", "100", "--stop", "700"]) == 0
    doc = _load(tmp_path / "allan.json")
    assert doc["window_s"] == [100.0, 700.0] and doc["sampling"]["n_samples"] == 60_001
    assert main(["allan", str(path), "--out", str(tmp_path), "--start", "5000"]) == 2
    assert "holds 0 samples" in capsys.readouterr().err


@pytest.mark.slow
def test_fused_output_against_prediction_from_members(tmp_path, capsys):
    """simulate -> fuse -> allan --members: the virtual IMU's noise is what the map predicts."""
    sim = tmp_path / "sim"
    assert main(["simulate", "--preset", "mems", "--n", "3", "--duration", "600", "--rate", "100",
                 "--seed", "8", "--out", str(sim)]) == 0  # fmt: skip
    members = sorted(str(p) for p in sim.glob("imu*.csv"))
    calib = str(sim / "kalibr_imu_chain.yaml")
    fused = str(tmp_path / "fused.csv")
    assert main(["fuse", "--calib", calib, "--out", fused, *members]) == 0
    out = tmp_path / "allan"
    assert main(["allan", fused, "--out", str(out), "--members", *members, "--calib", calib]) == 0
    assert "predicted from 3 members" in capsys.readouterr().out
    pred = _load(out / "allan.json")["prediction"]
    assert pred["members"] == ["imu1", "imu2", "imu3"] and all(pred["members_static"].values())
    for q in ("gyro_white", "accel_white"):
        assert all(abs(r - 1) < 0.03 for r in pred["comparison"][q]["ratio"]), pred["comparison"][q]
    assert main(["allan", fused, "--out", str(out), "--members", *members]) == 2
    assert "--members needs --calib" in capsys.readouterr().err


def _write(path: Path, t_ns, gyro, accel) -> Path:
    write_imu_csv(path, ImuSamples(np.asarray(t_ns), gyro, accel))
    return path


@pytest.mark.parametrize(
    "case, message",
    [
        ("nan", "NaN"),
        ("constant", "constant"),
        ("short", "too short"),
        ("jitter", "non-uniform sampling"),
    ],
)
def test_bad_input_is_one_line_exit_2(case, message, tmp_path, capsys):
    rng = np.random.default_rng(0)
    n = 5000
    t = np.arange(n, dtype=np.int64) * 10_000_000
    gyro, accel = rng.normal(size=(n, 3)) * 1e-3, rng.normal(size=(n, 3)) * 1e-2 + [0, 0, 9.81]
    path = tmp_path / "imu.csv"
    if case == "nan":
        path.write_text("t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n10000000,nan,2,3,4,5,6\n")
    elif case == "constant":
        gyro[:, 1] = 0.0
        _write(path, t, gyro, accel)
    elif case == "short":
        _write(path, t[:40], gyro[:40], accel[:40])
    else:
        _write(path, t + rng.integers(-3_000_000, 3_000_000, n), gyro, accel)
    assert main(["allan", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err and "imu.csv" in err, err


def test_unidentified_walk_is_marked_an_upper_bound_everywhere(tmp_path, capsys):
    """Two minutes of a static MEMS IMU hide its gyro walk: the value written for it is a bound,
    and stdout, imu.yaml and allan.json say so; one unit spelling, 100 columns, rate rounded."""
    preset = get_preset("mems").white_and_walk()
    sim = simulate_array(Static(), "axes", preset, 120.0, RATE, seed=5, n_imus=1)
    path = _write(tmp_path / "imu1.csv", sim.imus["imu1"].t_ns, sim.imus["imu1"].gyro, sim.imus["imu1"].accel)
    assert main(["allan", str(path), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    doc = _load(tmp_path / "a" / "allan.json")
    assert "gyro_walk" in doc["noise_model"]["used_upper_bounds"]
    bound = doc["noise_model"]["used"]["gyro_walk"]
    assert bound > max(preset.gyro.walk)  # a bound, above the injected walk
    assert f"K <= {bound:.3e} rad/s/sqrt(s) (upper bound: not identified on xyz)" in out
    yaml_text = (tmp_path / "a" / "imu.yaml").read_text()
    assert "# rad/s/sqrt(s), an UPPER BOUND (not identified)" in yaml_text
    assert "update_rate: 100.0   # Hz" in yaml_text
    for text in (out, yaml_text):
        assert "sqrt(Hz)" not in text and "U*sqrt" not in text
    assert [line for line in out.splitlines() if len(line) > 100 and not line.startswith("wrote")] == []
