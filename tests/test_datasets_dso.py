"""The TUM-VI/DSO text layout: round trip, TUM-VI's own conventions, repairs and bad input."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation
from test_datasets_roundtrip import assert_same, synthetic_sequence

from vimu.core.errors import VimuError
from vimu.datasets.dso import RepeatedSampleWarning, read_camera_txt, read_dso, write_dso
from vimu.datasets.kalibr import read_imu_chain
from vimu.main import main


def _one_imu(seed: int = 0):
    """The shared synthetic sequence with its imu0 as the body (the layout holds one IMU)."""
    seq = synthetic_sequence(seed)
    del seq.imus["imu3"], seq.calibrations["imu3"]
    seq.calibrations["imu0"] = dataclasses.replace(
        seq.calibrations["imu0"], R_imu_body=np.eye(3), p_body_imu=np.zeros(3)
    )
    return seq


def test_round_trip_is_identical(tmp_path):
    seq = _one_imu()
    seq.cameras["cam1"].time_offset_s = -0.0031
    seq.metadata["exposure_ms"] = {"cam0": [1.5, 2.0, 2.5, 3.0, 0.25, 8.0]}
    out = write_dso(seq, tmp_path / "dso", progress=False)
    back = read_dso(out)
    assert_same(seq, back, calibration_detail=True)
    assert back.cameras["cam1"].time_offset_s == -0.0031
    assert back.metadata["exposure_ms"] == {"cam0": [1.5, 2.0, 2.5, 3.0, 0.25, 8.0]}
    assert back.metadata["seed"] == 0 and back.metadata["reader"] == "dso"
    first = seq.cameras["cam0"].t_ns[0]
    assert (out / "cam0" / "images" / f"{first}.png").is_file()
    assert (out / "cam0" / "times.txt").read_text().splitlines()[1].startswith(f"{first} {first // 10**9}.")


def test_writer_reexpresses_a_non_body_imu(tmp_path):
    """Writing imu3 makes it the body: the camera and ground truth are re-expressed in its frame."""
    seq = synthetic_sequence(5)
    out = write_dso(seq, tmp_path / "d", imu="imu3", progress=False)
    back = read_dso(out)
    c = seq.calibrations["imu3"]
    m = seq.cameras["cam0"].model
    got = back.cameras["cam0"].model
    # T_body_cam = T_body_imu3 ∘ T_imu3_cam
    np.testing.assert_allclose(c.R_body_imu @ got.R_body_cam, m.R_body_cam, atol=1e-12)
    np.testing.assert_allclose(c.R_body_imu @ got.p_body_cam + c.p_body_imu, m.p_body_cam, atol=1e-12)
    gt = seq.ground_truth.then(c.R_body_imu, c.p_body_imu, "imu3")
    np.testing.assert_allclose(back.ground_truth.p_world_body, gt.p_world_body, atol=1e-12)
    assert back.ground_truth.body == "imu3"
    np.testing.assert_array_equal(back.imus["imu0"].gyro, seq.imus["imu3"].gyro)


R_CAM_IMU = Rotation.from_rotvec([1.2, -1.1, 1.3]).as_matrix()


def _tumvi_folder(root, n_frames=4):
    """A folder as TUM-VI's dso/ export lays it out: relative EquiDistant intrinsics, tabs in the
    camchain, ns-named images, exposure in times.txt, EuRoC-ordered gt_imu.csv."""
    dso = root / "dataset-room1_512_16" / "dso"
    (dso / "cam0" / "images").mkdir(parents=True)
    t0 = 1520530308199447626
    t = t0 + np.arange(n_frames) * 50_000_000
    rows = []
    for i, ti in enumerate(t.tolist()):
        img = np.full((8, 8), 10 * i, dtype=np.uint8)
        cv2.imwrite(str(dso / "cam0" / "images" / f"{ti}.png"), img)
        rows.append(f"{ti} {ti // 10**9}.{ti % 10**9:09d} 1.3")
    (dso / "cam0" / "times.txt").write_text(
        "# timestamp [ns] timestamp [s] exposure [ms]\n" + "\n".join(rows)
    )
    (dso / "cam0" / "camera.txt").write_text(
        "EquiDistant 0.373004838186 0.372994740336 0.498890050897 0.502729380663 "
        "0.00348238940225 0.000715034845216 -0.00205323614187 0.000202936735918\n512 512\n"
        "0.193 0.193 0.5 0.5 0\n512 512\n"
    )
    T = np.eye(4)
    T[:3, :3] = R_CAM_IMU
    T[:3, 3] = [0.0474, -0.0474, -0.0681]
    rows = "".join(f"\t- {row}\n" for row in T.tolist())
    (dso / "camchain.yaml").write_text(
        f"cam0:\n\tT_cam_imu:\n{rows}"
        "\tcamera_model:\tpinhole\n"
        "\tdistortion_coeffs: [0.0034, 0.0007, -0.0021, 0.0002]\n"
        "\tdistortion_model: equidistant\n"
        "\tintrinsics: [190.97, 190.97, 254.93, 256.90]\n"
        "\tresolution: [512, 512]\n"
        "\ttimeshift_cam_imu: 0.00012\n"
    )
    ti = t0 - 10_000_000 + np.arange(60) * 5_000_000
    imu = [f"{s},{0.01 * k},{-0.02},{0.03},{0.1},{9.8},{-0.2}" for k, s in enumerate(ti.tolist())]
    imu.insert(20, imu[19].replace(str(ti[19]), str(ti[19] + 1000), 1))  # repeated 1 µs later
    imu.insert(41, imu[40].replace(str(ti[39]), str(ti[39] + 1200), 1))
    (dso / "imu.txt").write_text("#timestamp [ns],w.x,w.y,w.z,a.x,a.y,a.z\n" + "\n".join(imu) + "\n")
    tg = t0 + np.arange(10) * 10_000_000
    gt = [
        f"{s},1.0,2.0,{0.1 * k},0.7071067811865476,0.0,0.0,0.7071067811865476"
        for k, s in enumerate(tg.tolist())
    ]
    (dso / "gt_imu.csv").write_text("#timestamp [ns],p_RS_R_x [m],...\n" + "\n".join(gt) + "\n")
    return dso.parent, t


def test_tumvi_layout_relative_intrinsics_tabs_and_repeats(tmp_path):
    root, t = _tumvi_folder(tmp_path)
    with pytest.warns(RepeatedSampleWarning, match=r"2 samples repeated the previous one within 1\.2 µs"):
        seq = read_dso(root)  # the dataset folder: its dso/ sub-folder is found
    assert len(seq.imus["imu0"]) == 60 and seq.metadata["repairs"]["imu.txt"]["repeated_samples_dropped"] == 2
    m = seq.cameras["cam0"].model
    assert m.distortion_model == "equidistant"
    assert m.fx == pytest.approx(0.373004838186 * 512) and m.cx == pytest.approx(0.498890050897 * 512 - 0.5)
    np.testing.assert_array_equal(seq.cameras["cam0"].t_ns, t)
    assert seq.cameras["cam0"].time_offset_s == 0.00012
    assert seq.metadata["exposure_ms"]["cam0"] == [1.3] * 4
    # camchain T_cam_imu (read through its tabs) inverted into T_body_cam.
    np.testing.assert_allclose(m.R_body_cam, R_CAM_IMU.T, atol=1e-15)
    q = seq.ground_truth.q_world_body_xyzw[0]
    np.testing.assert_allclose(q, [0, 0, 0.7071067811865476, 0.7071067811865476])  # w first in the csv
    assert seq.cameras["cam0"].image(2)[0, 0] == 20


def test_dso_frame_ids_and_legacy_models(tmp_path):
    (tmp_path / "camera.txt").write_text("300 301 160 120 0.9\n320 240\ncrop\n320 240\n")
    assert read_camera_txt(tmp_path / "camera.txt").model == "fov"
    (tmp_path / "camera.txt").write_text("Pinhole 300 301 160 120 0\n320 240\nnone\n320 240\n")
    c = read_camera_txt(tmp_path / "camera.txt")
    assert (c.model, c.fx, c.cy, c.coefficients) == ("pinhole", 300.0, 120.0, ())
    # DSO's own times.txt: frame ids, stamps in seconds.
    seq = _one_imu(3)
    del seq.cameras["cam1"]
    out = write_dso(seq, tmp_path / "d", progress=False)
    cam = out / "cam0"
    stamps = seq.cameras["cam0"].t_ns
    for i, p in enumerate(sorted((cam / "images").iterdir())):
        p.rename(cam / "images" / f"{i:05d}.png")
    lines = [f"{i:05d} {t // 10**9}.{t % 10**9:09d} 3.0" for i, t in enumerate(stamps.tolist())]
    (cam / "times.txt").write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(read_dso(out).cameras["cam0"].t_ns, stamps)


def test_kalibr_chain_with_tabs_is_read(tmp_path):
    path = tmp_path / "chain.yaml"
    rows = "".join(f"\t- {row}\n" for row in np.eye(4).tolist())
    path.write_text(f"imu0:\n\tT_i_b:\n{rows}\tupdate_rate:\t200.0\n")
    assert read_imu_chain(path)["imu0"].rate_hz == 200.0
    # Tabs mixed with spaces at one level: no single reading, so the line is named.
    path.write_text("imu0:\n  update_rate: 200.0\n\ttime_offset: 0.0\n")
    with pytest.raises(VimuError, match="line 3") as err:
        read_imu_chain(path)
    assert str(path) in str(err.value)


@pytest.fixture
def written(tmp_path):
    seq = _one_imu(7)
    return write_dso(seq, tmp_path / "d", progress=False)


def _run_exit(tmp_path, folder, capsys, fmt="dso"):
    config = tmp_path / "c.yaml"
    config.write_text(
        yaml.safe_dump({"dataset": {"path": str(folder), "format": fmt}, "imu_source": {"single": "imu0"}})
    )
    code = main(["run", str(config), "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    return code, err


def test_missing_times_txt_exits_2(written, tmp_path, capsys):
    (written / "cam1" / "times.txt").unlink()
    code, err = _run_exit(tmp_path, written, capsys)
    assert code == 2 and len(err.splitlines()) == 1
    assert "cam1/times.txt" in err and "field 'times.txt'" in err


def test_image_list_not_matching_the_files_exits_2(written, tmp_path, capsys):
    images = sorted((written / "cam0" / "images").iterdir())
    images[3].rename(tmp_path / images[3].name)
    code, err = _run_exit(tmp_path, written, capsys)
    assert code == 2 and "cam0/times.txt" in err and "field 'timestamp'" in err
    assert f"line 5: no image {images[3].stem}" in err
    (tmp_path / images[3].name).rename(images[3])
    # An image times.txt does not list.
    lines = (written / "cam1" / "times.txt").read_text().splitlines()
    (written / "cam1" / "times.txt").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(VimuError, match="1 image\\(s\\) have no line in times.txt") as e:
        read_dso(written)
    assert e.value.field == "times.txt" and "cam1/images" in str(e.value)


@pytest.mark.parametrize(
    ("text", "field", "match"),
    [
        ("hello world\n37 24\n", "model", "unknown camera model 'hello'"),
        ("RadTan 300 300 10 10 0.1\n37 24\n", "model", "RadTan takes 8 parameters, got 5"),
        ("Pinhole 300 300 10 10 0\n37\n", "resolution", "expected 'width height'"),
        ("EquiDistant 300 abc 10 10 0 0 0 0\n37 24\n", "model", "expected numbers"),
        ("", "model", "expected a model line"),
    ],
)
def test_garbage_camera_txt_exits_2(written, tmp_path, capsys, text, field, match):
    (written / "cam0" / "camera.txt").write_text(text)
    code, err = _run_exit(tmp_path, written, capsys)
    assert code == 2 and "cam0/camera.txt" in err and f"field '{field}'" in err and match in err


def test_fov_needs_camchain_intrinsics(written):
    (written / "cam0" / "camera.txt").write_text("FOV 300 300 18 12 0.9\n37 24\n")
    seq = read_dso(written)  # camchain.yaml holds the pinhole intrinsics: used instead
    assert seq.cameras["cam0"].model.distortion_model == "radtan"
    (written / "camchain.yaml").unlink()
    with pytest.raises(VimuError, match="FOV") as err:
        read_dso(written)
    assert err.value.field == "model"


def test_format_is_detected_and_a_wrong_one_named(written, tmp_path, capsys):
    code, err = _run_exit(tmp_path, written, capsys, fmt="asl")
    assert code == 2 and "dataset.format" in err and "format: dso" in err
    from vimu.datasets.detect import detect_format

    assert detect_format(written) == "dso"


def test_nan_in_imu_txt_names_line_and_field(written):
    lines = (written / "imu.txt").read_text().splitlines()
    parts = lines[4].split()
    parts[5] = "nan"
    lines[4] = " ".join(parts)
    (written / "imu.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(VimuError, match="line 5: NaN or inf") as err:
        read_dso(written)
    assert err.value.field == "ay"


def test_bad_exposure_names_its_line(written):
    lines = (written / "cam0" / "times.txt").read_text().splitlines()
    lines = [lines[0]] + [f"{ln} 2.0" for ln in lines[1:]]
    lines[3] = lines[3][:-3] + "fast"
    (written / "cam0" / "times.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(VimuError, match="line 4: expected numbers, got 'fast'") as err:
        read_dso(written)
    assert err.value.field == "exposure_ms"


def test_a_folder_with_both_layouts_reads_either(written, tmp_path):
    """TUM-VI ships mav0/ and dso/ side by side: asl and dso both fit, auto takes asl."""
    from vimu.datasets.detect import detected_formats, resolve_format
    from vimu.datasets.euroc import write_asl

    root = tmp_path / "tumvi"
    root.mkdir()
    written.rename(root / "dso")
    write_asl(_one_imu(8), root, progress=False)
    assert detected_formats(root) == ["asl", "dso"]
    assert resolve_format(root, "dso") == "dso" and resolve_format(root, "auto") == "asl"
    with pytest.raises(VimuError, match="set format: asl"):
        resolve_format(root, "magpie")
