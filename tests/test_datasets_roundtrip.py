"""A small synthetic Sequence written as EuRoC/ASL, ROS1 and ROS2 (sqlite3, mcap) reads back identical."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.sequence import CameraModel, CameraStream, PoseTrajectory, Sequence
from vimu.core.types import ImuCalibration, ImuSamples, NoiseDensities
from vimu.datasets.euroc import read_euroc, write_asl
from vimu.datasets.rosbag import CameraTopics, TopicMap, read_bag, write_bag

T0 = 1_713_722_594_131_355_047  # a real-looking Unix stamp with every ns digit in use


class ArrayLoader:
    def __init__(self, frames: np.ndarray):
        self.frames = frames

    def __len__(self) -> int:
        return len(self.frames)

    def __call__(self, i: int) -> np.ndarray:
        return self.frames[i]


def synthetic_sequence(seed: int = 0) -> Sequence:
    rng = np.random.default_rng(seed)
    seq = Sequence(metadata={"generator": "test", "seed": seed})
    # Camera 0: grayscale with odd width (row padding cases), camera 1: colour (channel order).
    for name, shape, rate in (("cam0", (24, 37), 20.0), ("cam1", (16, 20, 3), 15.0)):
        n = 6
        t = T0 + np.round(np.arange(n) * 1e9 / rate).astype(np.int64) + rng.integers(0, 999, n)
        frames = rng.integers(0, 256, size=(n, *shape), dtype=np.uint8)
        model = CameraModel(
            fx=300.0 + rng.random(), fy=301.0 + rng.random(), cx=shape[1] / 2, cy=shape[0] / 2,
            width=shape[1], height=shape[0], distortion_model="radtan",
            distortion=tuple(rng.normal(scale=0.01, size=4)), R_body_cam=Rotation.random(rng=rng).as_matrix(),
            p_body_cam=rng.normal(scale=0.1, size=3), rate_hz=rate,
        )  # fmt: skip
        seq.cameras[name] = CameraStream(name, t, ArrayLoader(frames), model)
    for k, n in ((0, 200), (3, 150)):
        name = f"imu{k}"
        t = T0 - 5_000_000 + np.cumsum(rng.integers(4_000_000, 6_000_000, n))
        seq.imus[name] = ImuSamples(
            t, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) + [0, 0, 9.81], name, name
        )
        seq.calibrations[name] = ImuCalibration(
            name, Rotation.random(rng=rng).as_matrix(), rng.normal(scale=0.1, size=3),
            noise=NoiseDensities(1e-3, 1e-5, 1e-2, 1e-4), rate_hz=200.0,
        )  # fmt: skip
    n = 40
    t = T0 + np.cumsum(rng.integers(9_000_000, 11_000_000, n))
    seq.ground_truth = PoseTrajectory(
        t, rng.normal(size=(n, 3)), Rotation.random(n, rng=rng).as_quat(), world="world", body="body"
    )
    return seq


def assert_same(a: Sequence, b: Sequence, *, calibration_detail: bool) -> None:
    assert set(a.cameras) == set(b.cameras) and set(a.imus) == set(b.imus)
    for name, cam in a.cameras.items():
        other = b.cameras[name]
        np.testing.assert_array_equal(other.t_ns, cam.t_ns)
        assert len(other) == len(cam)
        for i in range(len(cam)):
            got = other.image(i)
            assert got.dtype == np.uint8 and got.shape == cam.image(i).shape
            np.testing.assert_array_equal(got, cam.image(i))
        m, o = cam.model, other.model
        assert (o.fx, o.fy, o.cx, o.cy, o.width, o.height) == (m.fx, m.fy, m.cx, m.cy, m.width, m.height)
        assert o.distortion_model == m.distortion_model
        np.testing.assert_array_equal(o.distortion, m.distortion)
        np.testing.assert_allclose(o.R_body_cam, m.R_body_cam, atol=1e-12)
        np.testing.assert_allclose(o.p_body_cam, m.p_body_cam, atol=1e-12)
    for name, imu in a.imus.items():
        other = b.imus[name]
        np.testing.assert_array_equal(other.t_ns, imu.t_ns)
        # float64 in both CSV (round-trip repr) and sensor_msgs/Imu: bit-exact.
        np.testing.assert_array_equal(other.gyro, imu.gyro)
        np.testing.assert_array_equal(other.accel, imu.accel)
        ca, cb = a.calibrations[name], b.calibrations[name]
        np.testing.assert_allclose(cb.R_imu_body, ca.R_imu_body, atol=1e-12)
        np.testing.assert_allclose(cb.p_body_imu, ca.p_body_imu, atol=1e-12)
        if calibration_detail:
            assert cb.noise == ca.noise and cb.rate_hz == ca.rate_hz
    ga, gb = a.ground_truth, b.ground_truth
    np.testing.assert_array_equal(gb.t_ns, ga.t_ns)
    np.testing.assert_array_equal(gb.p_world_body, ga.p_world_body)
    np.testing.assert_allclose(gb.q_world_body_xyzw, ga.q_world_body_xyzw, rtol=0, atol=1e-15)
    assert (gb.world, gb.body) == (ga.world, ga.body)


def test_asl_round_trip(tmp_path):
    seq = synthetic_sequence()
    seq.cameras["cam1"].time_offset_s = 0.0042
    mav0 = write_asl(seq, tmp_path / "asl", progress=False)
    back = read_euroc(mav0.parent)
    assert_same(seq, back, calibration_detail=True)
    assert back.cameras["cam1"].time_offset_s == 0.0042 and back.cameras["cam0"].time_offset_s == 0.0
    assert back.metadata["seed"] == 0
    assert (
        sorted(p.name for p in (mav0 / "cam1" / "data").iterdir())[0] == f"{seq.cameras['cam1'].t_ns[0]}.png"
    )


ROS_CASES = [
    pytest.param({"ros": 1}, "x.bag", id="ros1"),
    pytest.param({"ros": 1, "color_encoding": "bgr8"}, "x.bag", id="ros1-bgr8"),
    pytest.param({"ros": 1, "compressed": True}, "x.bag", id="ros1-compressed-png"),
    pytest.param({"ros": 2, "storage": "sqlite3"}, "x_db3", id="ros2-sqlite3"),
    pytest.param({"ros": 2, "storage": "mcap", "color_encoding": "bgr8"}, "x_mcap", id="ros2-mcap"),
]

TOPICS = TopicMap(
    cameras={"cam0": CameraTopics("/camera/color/image_raw", "/camera/color/camera_info"),
             "cam1": CameraTopics("/cam1/image_raw", "/cam1/camera_info")},
    imus={"imu0": "/camera/imu", "imu3": "/imu_chatter_B3"},
)  # fmt: skip


@pytest.mark.parametrize(("options", "name"), ROS_CASES)
def test_bag_round_trip(tmp_path, options, name):
    seq = synthetic_sequence(1)
    path = write_bag(seq, tmp_path / name, topics=TOPICS, progress=False, **options)
    back = read_bag(path, TOPICS, progress=False)
    assert_same(seq, back, calibration_detail=False)


@pytest.mark.parametrize("suffix", [".db3", ".mcap"])
def test_ros2_storage_file_directly(tmp_path, suffix):
    seq = synthetic_sequence(2)
    folder = write_bag(
        seq,
        tmp_path / "bag",
        ros=2,
        storage="mcap" if suffix == ".mcap" else "sqlite3",
        topics=TOPICS,
        progress=False,
    )
    storage = next(folder.glob(f"*{suffix}"))
    back = read_bag(storage, TOPICS, progress=False)
    assert_same(seq, back, calibration_detail=False)


def test_default_topics_read_what_is_there(tmp_path):
    seq = synthetic_sequence(3)
    del seq.cameras["cam1"]
    path = write_bag(seq, tmp_path / "d.bag", progress=False)  # defaults: RealSense + rig topics
    back = read_bag(path, progress=False)
    assert set(back.imus) == {"imu0", "imu3"} and set(back.cameras) == {"cam0"}
    assert back.cameras["cam0"].topic == "/camera/color/image_raw"
    np.testing.assert_array_equal(back.imus["imu3"].gyro, seq.imus["imu3"].gyro)


def test_euroc_groundtruth_csv_has_w_first(tmp_path):
    seq = synthetic_sequence(12)
    mav0 = write_asl(seq, tmp_path / "asl", progress=False)
    gt = seq.ground_truth
    folder = mav0 / "state_groundtruth_estimate0"
    (folder / "groundtruth_tum.txt").unlink()
    q = gt.q_world_body_xyzw
    rows = [
        f"{t},{p[0]!r},{p[1]!r},{p[2]!r},{qq[3]!r},{qq[0]!r},{qq[1]!r},{qq[2]!r},0,0,0,0,0,0,0,0,0"
        for t, p, qq in zip(gt.t_ns.tolist(), gt.p_world_body.tolist(), q.tolist(), strict=True)
    ]
    header = (
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"
    )
    (folder / "data.csv").write_text(header + ", v..., b...\n" + "\n".join(rows) + "\n")
    back = read_euroc(mav0.parent).ground_truth
    np.testing.assert_array_equal(back.t_ns, gt.t_ns)
    np.testing.assert_allclose(back.q_world_body_xyzw, q, atol=1e-15)
