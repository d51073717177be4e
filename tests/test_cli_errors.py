"""Each user mistake found by trying vimu as a new user: exit 2 and one stderr line naming the file
and field, with the fix where one exists (each test starts from the input that used to fail)."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from vimu.main import main


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def _config(tmp_path: Path, dataset: dict, **extra) -> Path:
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump({"dataset": dataset, "imu_source": {"single": "imu1"}, **extra}))
    return path


@pytest.mark.shared_data
def test_set_with_a_word_for_a_number(magpie_dir, tmp_path, capsys):
    config = _config(tmp_path, {"path": str(magpie_dir / "talbot_ugv_1"), "format": "magpie"})
    assert main(["run", str(config), "--out", str(tmp_path / "r"), "--set", "backend.lag_s=abc"]) == 2
    err = _one_error_line(capsys)
    assert err == (
        "vimu run: error: --set: field 'backend.lag_s': expected a number, got 'abc' "
        "(e.g. backend.lag_s=3.0, the default)"
    )


@pytest.mark.shared_data
def test_misspelt_imu_csv_is_named_missing(magpie_dir, tmp_path, capsys):
    drive = magpie_dir / "talbot_ugv_1"
    argv = ["fuse", "--calib", str(magpie_dir / "kalibr_imu_chain.yaml"), "--out", str(tmp_path / "v.csv")]
    assert main([*argv, str(drive / "imu1.csv"), str(drive / "imu9.csv")]) == 2
    err = _one_error_line(capsys)
    assert f"{drive / 'imu9.csv'}: field 'IMU_CSV': file not found; {drive} has imu1.csv, imu2.csv" in err
    assert main(["allan", str(drive / "imu9.csv"), "--out", str(tmp_path / "a")]) == 2
    assert "field 'IN.csv': file not found" in _one_error_line(capsys)


def test_simulate_negative_duration_names_the_option_and_range(tmp_path, capsys):
    assert main_exit(["simulate", "--duration", "-5", "--out", str(tmp_path / "s")]) == 2
    err = _one_error_line(capsys)
    assert (
        err == "vimu simulate: error: argument --duration: must be > 0 s, got -5 (see vimu simulate --help)"
    )


@pytest.mark.shared_data
def test_format_asl_on_a_magpie_folder_names_magpie(magpie_dir, tmp_path, capsys):
    config = _config(tmp_path, {"path": str(magpie_dir / "talbot_ugv_1"), "format": "asl"})
    assert main(["run", str(config), "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = _one_error_line(capsys)
    assert "field 'dataset.format'" in err and err.endswith("set format: magpie (or auto)")


def test_argparse_errors_are_one_line_with_a_pointer(capsys):
    assert main_exit(["fuse", "--calib", "x.yaml"]) == 2
    assert _one_error_line(capsys) == (
        "vimu fuse: error: the following arguments are required: --out, IMU_CSV (see vimu fuse --help)"
    )
    assert main_exit(["allan", "in.csv", "--out", "o", "--rate", "fast"]) == 2
    assert _one_error_line(capsys).endswith("invalid float value: 'fast' (see vimu allan --help)")
    assert main_exit(["allan", "in.csv", "--out", "o", "--colour"]) == 2  # unknown options: the top parser
    assert _one_error_line(capsys) == (
        "vimu allan: error: unrecognized arguments: --colour (see vimu allan --help)"
    )


def main_exit(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as done:
        main(argv)
    return done.value.code


@pytest.mark.slow
def test_study_leaks_no_numpy_warning(tmp_path, capsys):
    """A short record leaves the walks unidentified (all axes NaN): the plot must not warn."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        argv = ["study", "scaling", "--n", "1,2", "--duration", "120", "--tactical-duration", "240"]
        assert main([*argv, "--out", str(tmp_path / "st")]) == 0
    captured = capsys.readouterr()
    assert "All-NaN" not in captured.err and "warning" not in captured.err
    assert [
        line for line in captured.out.splitlines() if len(line) > 100 and not line.startswith("wrote")
    ] == []
    assert "gyro RRW" in captured.out and "<" in captured.out  # SI columns; unidentified walks as bounds


@pytest.mark.shared_data
def test_no_kalibr_claims_and_no_request_the_user_did_not_make(euroc_dir, magpie_dir, tmp_path, capsys):
    """EuRoC's imu0 has no Kalibr intrinsics; MagPIE with no `noise:` set uses the default."""
    from vimu.datasets.load import load_dataset
    from vimu.vio.imu_source import SingleImu

    seq = load_dataset(euroc_dir, "asl")
    src = SingleImu.from_sequence(seq, "imu0", "calibration")
    assert "Kalibr" not in src.description and "no intrinsics to correct (identity model)" in src.description
    magpie = load_dataset(magpie_dir / "talbot_ugv_1", "magpie")
    imu1 = SingleImu.from_sequence(magpie, "imu1")  # the default noise model
    assert "Kalibr intrinsics inverted" in imu1.description
    assert "requested" not in imu1.noise_origin
    assert imu1.noise_origin == "calibration (noise 'allan' found no static segment of 10 s to fit)"


def _euroc_copy(euroc_dir: Path, tmp_path: Path, corrupt: int) -> Path:
    """The EuRoC excerpt linked into tmp_path, with frame ``corrupt`` replaced by junk bytes."""
    root = tmp_path / "euroc" / "mav0"
    (root / "cam0" / "data").mkdir(parents=True)
    src = euroc_dir / "mav0"
    for name in ("imu0", "state_groundtruth_estimate0", "body.yaml"):
        os.symlink(src / name, root / name)
    for name in ("data.csv", "sensor.yaml"):
        os.symlink(src / "cam0" / name, root / "cam0" / name)
    frames = sorted((src / "cam0" / "data").iterdir())
    for i, frame in enumerate(frames):
        if i == corrupt:
            (root / "cam0" / "data" / frame.name).write_bytes(b"\x89PNG\r\n\x1a\n truncated")
        else:
            os.symlink(frame, root / "cam0" / "data" / frame.name)
    return tmp_path / "euroc"


@pytest.mark.slow
@pytest.mark.shared_data
def test_skip_bad_frames_drops_and_counts_undecodable_frames(euroc_dir, tmp_path, capsys):
    data = _euroc_copy(euroc_dir, tmp_path, corrupt=40)
    config = tmp_path / "run.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "dataset": {"path": str(data), "format": "asl"},
                "imu_source": {"single": "imu0"},
                "noise": "calibration",
            }  # fmt: skip
        )
    )
    assert main(["run", str(config), "--out", str(tmp_path / "r0"), "--no-progress"]) == 2
    err = _one_error_line(capsys)
    assert "cannot decode image" in err and err.endswith(
        "vimu run --skip-bad-frames drops such frames and counts them"
    )
    out = tmp_path / "r1"
    assert main(["run", str(config), "--out", str(out), "--no-progress", "--skip-bad-frames"]) == 0
    assert "skipped 1 undecodable frames (first: frame 40" in capsys.readouterr().out
    info = json.loads((out / "run.json").read_text())
    skipped = info["stats"]["frames_skipped"]
    assert skipped["count"] == 1 and skipped["frames"][0]["frame"] == 40
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["run"]["skip_bad_frames"] is True
    assert np.isfinite(info["stats"]["final_gyro_bias"]).all()
