"""`vimu export`: configs per estimator read back with their own readers (cv2.FileStorage,
vimu's Kalibr readers, rosbags, Basalt's schema), extrinsics per target, noise conventions,
bad input, and the round trip through VIO on a short synthetic hallway."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation
from test_datasets_roundtrip import ArrayLoader, synthetic_sequence

from vimu.core.types import NoiseDensities
from vimu.datasets.camchain import read_camchain
from vimu.datasets.dso import read_dso
from vimu.datasets.euroc import write_asl
from vimu.datasets.export import TARGETS, ExportImu, export
from vimu.datasets.kalibr import read_imu_chain
from vimu.main import main

NOISE = NoiseDensities(gyro_white=2e-4, gyro_walk=3e-6, accel_white=2e-3, accel_walk=4e-5)
INFLATION = 2.0


def _source(seq, name="imu3") -> ExportImu:
    """imu3 of the shared synthetic sequence standing in for an IMU source (pose ≠ identity)."""
    c = seq.calibrations[name]
    return ExportImu(
        "test-source",
        "imu3 as a source",
        seq.imus[name],
        c.R_body_imu,
        c.p_body_imu,
        NOISE,
        "test",
        INFLATION,
    )


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    seq = synthetic_sequence(21)
    seq.cameras["cam0"].time_offset_s = 0.0025
    out = tmp_path_factory.mktemp("export") / "out"
    result = export(seq, _source(seq), out, fmt="bag", camera="cam0", progress=False)
    return seq, result


def _fs(path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened(), path
    return fs


def _rate(seq):
    return float(1e9 / np.median(np.diff(seq.imus["imu3"].t_ns)))


def test_opencv_yaml_configs_open_and_give_the_numbers(exported):
    seq, result = exported
    out, cam = result.out, seq.cameras["cam0"].model
    f = _rate(seq)
    vins = _fs(out / "vins-fusion" / "config.yaml")
    assert vins.getNode("acc_n").real() == pytest.approx(
        INFLATION * NOISE.accel_white * np.sqrt(f), rel=1e-15
    )
    assert vins.getNode("gyr_w").real() == pytest.approx(INFLATION * NOISE.gyro_walk * np.sqrt(f), rel=1e-15)
    assert vins.getNode("imu_topic").string() == "/imu0" and vins.getNode("td").real() == 0.0
    assert vins.getNode("image_width").real() == cam.width and vins.getNode("body_T_cam0").mat().shape == (
        4,
        4,
    )
    vcam = _fs(out / "vins-fusion" / "cam0.yaml")
    assert vcam.getNode("model_type").string() == "PINHOLE"
    assert vcam.getNode("projection_parameters").getNode("fx").real() == cam.fx
    assert vcam.getNode("distortion_parameters").getNode("p2").real() == cam.distortion[3]
    orb = _fs(out / "orbslam3" / "mono_inertial.yaml")
    assert orb.getNode("Camera.type").string() == "PinHole" and orb.getNode("Camera.fx").isReal()
    assert orb.getNode("Camera.cy").real() == cam.cy and orb.getNode("Camera.k2").real() == cam.distortion[1]
    # ORB-SLAM3 discretizes itself: the continuous densities, inflated.
    assert orb.getNode("IMU.NoiseGyro").real() == INFLATION * NOISE.gyro_white
    assert orb.getNode("IMU.AccWalk").real() == INFLATION * NOISE.accel_walk
    assert orb.getNode("IMU.Frequency").isInt() and orb.getNode("IMU.Frequency").real() == round(f)
    assert orb.getNode("Tbc").mat().dtype == np.float32  # ORB-SLAM3 reads it as float
    times = (out / "orbslam3" / "times.txt").read_text().split()
    assert [int(t) for t in times] == (seq.cameras["cam0"].t_ns + 2_500_000).tolist()
    imu = _fs(out / "kimera" / "ImuParams.yaml")
    assert imu.getNode("gyroscope_noise_density").real() == INFLATION * NOISE.gyro_white
    assert imu.getNode("accelerometer_random_walk").real() == INFLATION * NOISE.accel_walk
    assert imu.getNode("rate_hz").real() == pytest.approx(f)
    left = _fs(out / "kimera" / "LeftCameraParams.yaml")
    assert [left.getNode("intrinsics").at(i).real() for i in range(4)] == [cam.fx, cam.fy, cam.cx, cam.cy]
    assert left.getNode("distortion_model").string() == "radial-tangential"
    ov = _fs(out / "openvins" / "estimator_config.yaml")
    assert ov.getNode("relative_config_imucam").string() == "kalibr_imucam_chain.yaml"
    assert ov.getNode("max_cameras").real() == 1


def test_kalibr_files_read_back_with_vimus_readers(exported):
    seq, result = exported
    for folder, imu_name, cam_name in (
        (result.out, "kalibr_imu_chain.yaml", "camchain-imucam.yaml"),
        (result.out / "openvins", "kalibr_imu_chain.yaml", "kalibr_imucam_chain.yaml"),
    ):
        calib = read_imu_chain(folder / imu_name)["imu0"]
        assert calib.noise == NoiseDensities(*(INFLATION * v for v in dataclasses.astuple(NOISE)))
        assert calib.rate_hz == pytest.approx(_rate(seq)) and calib.topic == "/imu0"
        np.testing.assert_array_equal(calib.R_imu_body, np.eye(3))
        entry = read_camchain(folder / cam_name)["cam0"]
        assert entry.offset_cam_imu_s == 0.0 and entry.topic == "/cam0/image_raw"
        assert entry.model.fx == seq.cameras["cam0"].model.fx


def test_bag_reads_back_with_rosbags(exported):
    seq, result = exported
    f = _rate(seq)
    got: dict[str, list] = {}
    with AnyReader([result.out / "dataset.bag"]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        for conn, _, raw in reader.messages():
            got.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    assert topics["/imu0"] == "sensor_msgs/msg/Imu" and topics["/cam0/image_raw"] == "sensor_msgs/msg/Image"
    assert {"/cam0/camera_info", "/ground_truth", "/tf_static"} <= set(topics)
    imu, cam = seq.imus["imu3"], seq.cameras["cam0"]
    assert len(got["/imu0"]) == len(imu) and len(got["/cam0/image_raw"]) == len(cam)
    assert len(got["/ground_truth"]) == len(seq.ground_truth)

    def stamp(m):
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    np.testing.assert_array_equal([stamp(m) for m in got["/imu0"]], imu.t_ns)
    np.testing.assert_array_equal([stamp(m) for m in got["/cam0/image_raw"]], cam.t_ns + 2_500_000)
    np.testing.assert_array_equal([m.angular_velocity.x for m in got["/imu0"]], imu.gyro[:, 0])
    m0 = got["/imu0"][0]
    # Per-sample variances of the inflated densities: (k N)² f on the diagonal.
    np.testing.assert_allclose(
        m0.angular_velocity_covariance,
        np.eye(3).ravel() * (INFLATION * NOISE.gyro_white) ** 2 * f,
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        m0.linear_acceleration_covariance,
        np.eye(3).ravel() * (INFLATION * NOISE.accel_white) ** 2 * f,
        rtol=1e-12,
    )
    assert m0.orientation_covariance[0] == -1.0  # no orientation
    # Ground truth moved to the source: T_world_imu0 = T_world_body ∘ T_body_src.
    c = seq.calibrations["imu3"]
    expected = seq.ground_truth.then(c.R_body_imu, c.p_body_imu, "imu0")
    g = got["/ground_truth"][5].transform.translation
    np.testing.assert_allclose([g.x, g.y, g.z], expected.p_world_body[5], atol=1e-12)


def test_basalt_json_matches_its_schema(exported):
    _, result = exported
    doc = json.loads((result.out / "basalt" / "calibration.json").read_text())
    v = doc["value0"]
    schema = {
        "T_imu_cam": list, "intrinsics": list, "resolution": list, "vignette": list, "calib_accel_bias": list,
        "calib_gyro_bias": list, "imu_update_rate": float, "accel_noise_std": float, "gyro_noise_std": float,
        "accel_bias_std": float, "gyro_bias_std": float, "T_mocap_world": dict, "T_imu_marker": dict,
        "mocap_time_offset_ns": int, "mocap_to_imu_offset_ns": int, "cam_time_offset_ns": int,
    }  # fmt: skip
    assert set(v) == set(schema) and all(isinstance(v[k], t) for k, t in schema.items())
    assert set(v["T_imu_cam"][0]) == {"px", "py", "pz", "qx", "qy", "qz", "qw"}
    assert len(v["calib_accel_bias"]) == 9 and len(v["calib_gyro_bias"]) == 12
    intr = v["intrinsics"][0]
    assert intr["camera_type"] == "pinhole-radtan8"
    assert set(intr["intrinsics"]) == {
        "fx",
        "fy",
        "cx",
        "cy",
        "k1",
        "k2",
        "p1",
        "p2",
        "k3",
        "k4",
        "k5",
        "k6",
        "rpmax",
    }
    assert v["resolution"] == [[37, 24]]
    assert v["gyro_noise_std"] == INFLATION * NOISE.gyro_white  # continuous: Basalt discretizes


def _T(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _camera_in_imu0(out, target: str) -> np.ndarray:
    """T_imu0_cam as each target's file states it."""
    if target in ("kalibr", "openvins"):
        name = "camchain-imucam.yaml" if target == "kalibr" else "openvins/kalibr_imucam_chain.yaml"
        T_cam_imu = np.array(yaml.safe_load((out / name).read_text().split("\n", 1)[1])["cam0"]["T_cam_imu"])
        return np.linalg.inv(T_cam_imu)
    if target == "vins-fusion":
        fs = _fs(out / "vins-fusion" / "config.yaml")
        return fs.getNode("body_T_cam0").mat()
    if target in ("orbslam3", "kimera"):
        # ORB-SLAM3's Tbc is float32 to OpenCV: its text holds every digit, read here as doubles.
        fs = _fs(
            out / "orbslam3" / "mono_inertial.yaml"
            if target == "orbslam3"
            else out / "kimera" / "LeftCameraParams.yaml"
        )
        node = fs.getNode("Tbc" if target == "orbslam3" else "T_BS").getNode("data")
        return np.array([node.at(i).real() for i in range(16)]).reshape(4, 4)
    pose = json.loads((out / "basalt" / "calibration.json").read_text())["value0"]["T_imu_cam"][0]
    R = Rotation.from_quat([pose[k] for k in ("qx", "qy", "qz", "qw")]).as_matrix()
    return _T(R, [pose["px"], pose["py"], pose["pz"]])


@pytest.mark.parametrize("target", ["kalibr", *TARGETS])
def test_extrinsics_composed_with_the_source_give_the_camera_in_the_body(exported, target):
    seq, result = exported
    c, m = seq.calibrations["imu3"], seq.cameras["cam0"].model
    T_body_cam = _T(c.R_body_imu, c.p_body_imu) @ _camera_in_imu0(result.out, target)
    np.testing.assert_allclose(T_body_cam, m.T_body_cam, atol=1e-9, rtol=0)


@pytest.fixture
def dataset(tmp_path):
    seq = synthetic_sequence(22)
    write_asl(seq, tmp_path / "data", progress=False)
    config = tmp_path / "virtual.yaml"
    config.write_text(
        yaml.safe_dump({"dataset": {"path": "data"}, "imu_source": {"virtual": ["imu0", "imu3"]}})
    )
    return seq, config


@pytest.mark.parametrize(
    ("extra", "field", "match"),
    [
        (["--for", "openvins,rovio"], "--for", "unknown target 'rovio'"),
        (["--set", "imu_source={single: imu9}"], "imu_source", "no IMU 'imu9'"),
        (["--format", "csv"], None, None),
    ],
)
def test_bad_input_exits_2_naming_the_field(dataset, tmp_path, capsys, extra, field, match):
    _, config = dataset
    if field is None:  # argparse refuses an unknown --format itself
        with pytest.raises(SystemExit) as err:
            main(["export", str(config), "--out", str(tmp_path / "o"), *extra])
        assert err.value.code == 2 and "invalid choice: 'csv'" in capsys.readouterr().err
        return
    code = main(["export", str(config), "--out", str(tmp_path / "o"), "--no-progress", *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and f"field '{field}'" in err and match in err
    assert not (tmp_path / "o").exists()


@pytest.mark.shared_data
def test_magpie_virtual_imu_exports_without_a_camera(magpie_dir, tmp_path, capsys):
    """A real drive (no camera): the fused samples are imu0, Tango's device pose kept as recorded."""
    config = tmp_path / "magpie.yaml"
    drive = {"path": str(magpie_dir / "talbot_ugv_1"), "format": "magpie"}
    config.write_text(yaml.safe_dump({"dataset": drive, "imu_source": {"virtual": ["imu1", "imu2", "imu3"]}}))
    out = tmp_path / "o"
    args = ["export", str(config), "--out", str(out), "--no-progress", "--set", "noise=calibration"]
    assert main(args) == 0
    assert "is not observable" in capsys.readouterr().err  # three IMUs of one column, said on stderr
    summary = json.loads((out / "export.json").read_text())
    assert summary["targets"] == [] and summary["frames"] == 0 and "device in area" in summary["ground_truth"]
    from vimu.datasets.euroc import read_euroc

    back = read_euroc(out)
    assert len(back.imus["imu0"]) == summary["samples"] > 5000 and not back.cameras
    assert back.calibrations["imu0"].noise.gyro_white == summary["noise_written"]["gyro_white"]


def test_non_empty_output_folder_exits_2(dataset, tmp_path, capsys):
    _, config = dataset
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "keep.txt").write_text("mine")
    assert main(["export", str(config), "--out", str(tmp_path / "o")]) == 2
    assert "field '--out'" in capsys.readouterr().err and (tmp_path / "o" / "keep.txt").read_text() == "mine"


def test_cli_export_in_the_dso_layout_reads_back(dataset, tmp_path, capsys):
    seq, config = dataset
    out = tmp_path / "o"
    assert (
        main(
            ["export", str(config), "--out", str(out), "--format", "dso", "--for", "basalt", "--no-progress"]
        )
        == 0
    )
    assert "configs for basalt" in capsys.readouterr().out
    back = read_dso(out / "dso")
    assert len(back.cameras["cam0"]) == len(seq.cameras["cam0"]) and set(back.imus) == {"imu0"}
    summary = json.loads((out / "export.json").read_text())
    assert summary["targets"] == ["basalt"] and not (out / "orbslam3").exists()
    assert yaml.safe_load((out / "vimu_run.yaml").read_text().split("\n", 1)[1])["dataset"]["format"] == "dso"


# The round trip through VIO: render the hallway once (8 s, 5 Hz), run the virtual source on it,
# export with the virtual source, read the export back and run {single: imu0} on it (~35 s).
ROUND_TRIP_S, ROUND_TRIP_HZ = 8.0, 5.0


@pytest.mark.slow
def test_round_trip_through_vio_gives_the_same_trajectory(tmp_path):
    from vimu.datasets.synth.sequence import SynthConfig, synthesize
    from vimu.eval.metrics import evaluate
    from vimu.eval.trajectory import to_evo
    from vimu.fusion.array import UnobservableWarning
    from vimu.runs import build_source, load_sequence
    from vimu.vio.config import load, resolve
    from vimu.vio.imu_source import VirtualImu
    from vimu.vio.pipeline import run_vio

    seq = synthesize(SynthConfig("hallway", ROUND_TRIP_S, seed=3, camera_rate_hz=ROUND_TRIP_HZ)).sequence
    cam = seq.cameras["cam0"]
    frames = np.stack([cam.image(i) for i in range(len(cam))])  # render once, for both runs
    seq.cameras["cam0"] = dataclasses.replace(cam, images=ArrayLoader(frames))
    names = ["imu1", "imu2", "imu3", "imu4", "imu5"]
    config = resolve(
        {"dataset": {"path": "synthetic"}, "imu_source": {"virtual": names}, "noise": "calibration"}
    )
    with pytest.warns(UnobservableWarning):  # the column is flat
        virtual = VirtualImu.from_sequence(seq, names, "calibration")
    direct = run_vio(seq, virtual, progress=False, **config.vio_kwargs())
    v = virtual
    imu = ExportImu(
        v.name, v.description, v.samples, v.R_body_src, v.p_body_src, v.noise, v.noise_origin, 1.0
    )
    export(seq, imu, tmp_path / "x", progress=False, run_config=config.resolved)

    back_config = load(tmp_path / "x" / "vimu_run.yaml")
    back = load_sequence(back_config, progress=False)
    single = build_source(back, back_config)
    assert single.noise == virtual.noise and np.array_equal(single.samples.t_ns, virtual.samples.t_ns)
    again = run_vio(back, single, progress=False, **back_config.vio_kwargs())

    # The same keyframes, and the same source-frame trajectory (the export's body is the source).
    np.testing.assert_array_equal(again.trajectory.t_ns, direct.trajectory_src.t_ns)
    assert again.stats["keyframes"] == direct.stats["keyframes"] >= 12
    gt_src = seq.ground_truth.then(virtual.R_body_src, virtual.p_body_src, "virtual")
    ate = [
        evaluate(to_evo(gt), to_evo(traj), label="x", alignment="se3", deltas_m=(1.0,)).metrics
        for gt, traj in ((gt_src, direct.trajectory_src), (back.ground_truth, again.trajectory))
    ]
    assert ate[0].gt_path_length_m > 2.0 and ate[0].ate_rmse_pct_of_path < 3.0
    assert ate[1].ate_rmse_pct_of_path == pytest.approx(ate[0].ate_rmse_pct_of_path, rel=0.01)
    step = np.linalg.norm(again.trajectory.p_world_body - direct.trajectory_src.p_world_body, axis=1)
    assert step.max() < 0.01 * ate[0].gt_path_length_m


def test_ros2_bag_holds_the_same_topics(tmp_path):
    seq = synthetic_sequence(23)
    result = export(seq, _source(seq), tmp_path / "o", fmt="ros2", targets=(), progress=False)
    with AnyReader([result.out / "dataset_ros2"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/imu0"] == len(seq.imus["imu3"]) and counts["/cam0/image_raw"] == len(seq.cameras["cam0"])
    assert counts["/ground_truth"] == len(seq.ground_truth)
    config = yaml.safe_load((result.out / "vimu_run.yaml").read_text().split("\n", 1)[1])
    assert config["dataset"] == {"path": "dataset_ros2", "format": "bag", "camera": "cam0"}
    # vimu's own loader finds the camera on /cam0/image_raw through the export's camchain.
    from vimu.runs import load_sequence
    from vimu.vio.config import load

    back = load_sequence(load(result.out / "vimu_run.yaml"), progress=False)
    np.testing.assert_array_equal(back.cameras["cam0"].t_ns, seq.cameras["cam0"].t_ns)
    np.testing.assert_array_equal(back.imus["imu0"].accel, seq.imus["imu3"].accel)
