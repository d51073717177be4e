"""Bad recordings fail with one clear VimuError naming the file and what is wrong."""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np
import pytest
from test_datasets_roundtrip import TOPICS, synthetic_sequence

from vimu.core.errors import VimuError
from vimu.datasets.euroc import read_euroc, write_asl
from vimu.datasets.rosbag import CameraTopics, TopicMap, decode_image, read_bag, write_bag
from vimu.datasets.tango import read_tango_csv


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """One good bag per format, written once for the module."""
    root = tmp_path_factory.mktemp("bags")
    seq = synthetic_sequence(4)
    return {
        "bag": write_bag(seq, root / "x.bag", topics=TOPICS, progress=False),
        "db3": next(write_bag(seq, root / "s", ros=2, topics=TOPICS, progress=False).glob("*.db3")),
        "mcap": next(
            write_bag(seq, root / "m", ros=2, storage="mcap", topics=TOPICS, progress=False).glob("*.mcap")
        ),
    }


@pytest.mark.parametrize("kind", ["bag", "db3", "mcap"])
@pytest.mark.parametrize("damage", ["truncated", "junk"])
def test_corrupt_or_truncated_bag(bags, tmp_path, kind, damage):
    data = bags[kind].read_bytes()
    bad = tmp_path / f"bad.{kind}"
    bad.write_bytes(data[: len(data) // 2] if damage == "truncated" else os.urandom(4096))
    with pytest.raises(VimuError, match="corrupt or truncated") as err:
        read_bag(bad, TOPICS, progress=False)
    assert str(bad) in str(err.value)


def test_missing_bag_and_unknown_suffix(tmp_path):
    with pytest.raises(VimuError, match="bag not found"):
        read_bag(tmp_path / "nope.bag", progress=False)
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(VimuError, match="unknown bag type"):
        read_bag(tmp_path / "x.txt", progress=False)


def test_missing_topics_list_the_topics_present(bags):
    wanted = TopicMap(
        cameras={"cam0": CameraTopics("/camera/infra1/image_rect_raw")}, imus={"imu0": "/camera/imu"}
    )
    with pytest.raises(VimuError) as err:
        read_bag(bags["bag"], wanted, progress=False)
    text = str(err.value)
    assert "missing topics: /camera/infra1/image_rect_raw" in text
    assert "/camera/imu [sensor_msgs/msg/Imu]" in text and "/cam1/image_raw [sensor_msgs/msg/Image]" in text


def test_default_topics_absent_lists_the_topics_present(tmp_path):
    seq = synthetic_sequence(5)
    seq.cameras.clear()
    path = write_bag(
        seq,
        tmp_path / "other.bag",
        topics=TopicMap(imus={"imu0": "/mav/imu", "imu3": "/mav/imu3"}),
        progress=False,
    )
    with pytest.raises(
        VimuError, match=r"none of the mapped camera/IMU topics; topics present: .*/mav/imu \["
    ):
        read_bag(path, progress=False)


def test_wrong_message_type_on_a_mapped_topic(bags):
    wrong = TopicMap(imus={"imu0": "/cam1/image_raw"})
    with pytest.raises(VimuError, match="has type sensor_msgs/msg/Image, expected sensor_msgs/msg/Imu"):
        read_bag(bags["bag"], wrong, progress=False)


def test_camera_without_intrinsics(tmp_path):
    seq = synthetic_sequence(6)
    seq.cameras["cam0"].model = None
    path = write_bag(seq, tmp_path / "noinfo.bag", topics=TOPICS, progress=False)
    with pytest.raises(VimuError, match="cam0 .* has no intrinsics"):
        read_bag(path, TOPICS, progress=False)
    lenient = read_bag(path, TOPICS, require_intrinsics=False, progress=False)
    assert lenient.cameras["cam0"].model is None and lenient.cameras["cam1"].model is not None
    with pytest.raises(VimuError, match="camera has no intrinsics"):
        lenient.require_camera_model("cam0")
    # The same camera in an ASL folder: sensor.yaml without intrinsics.
    mav0 = write_asl(seq, tmp_path / "asl", progress=False)
    with pytest.raises(VimuError, match="no intrinsics") as err:
        read_euroc(mav0.parent)
    assert "cam0" in str(err.value) and "sensor.yaml" in str(err.value)


def test_asl_folder_without_data_csv(tmp_path):
    mav0 = write_asl(synthetic_sequence(7), tmp_path / "asl", progress=False)
    (mav0 / "cam1" / "data.csv").unlink()
    with pytest.raises(VimuError, match="no data.csv") as err:
        read_euroc(mav0.parent)
    assert "cam1" in str(err.value)
    (mav0 / "imu3" / "data.csv").unlink()
    (mav0 / "cam1" / "sensor.yaml").unlink()
    (mav0 / "cam1").rename(mav0 / "notes")  # not a sensor any more
    with pytest.raises(VimuError, match="IMU folder has no data.csv"):
        read_euroc(mav0.parent)


def test_asl_missing_image_and_empty_folder(tmp_path):
    mav0 = write_asl(synthetic_sequence(8), tmp_path / "asl", progress=False)
    first = sorted((mav0 / "cam0" / "data").iterdir())[0]
    first.unlink()
    with pytest.raises(VimuError, match=f"1 listed image.*missing, first {first.name}"):
        read_euroc(mav0.parent)
    (tmp_path / "empty" / "mav0").mkdir(parents=True)
    with pytest.raises(VimuError, match="no camera or IMU folders"):
        read_euroc(tmp_path / "empty")
    with pytest.raises(VimuError, match="not empty"):
        write_asl(synthetic_sequence(8), tmp_path / "asl", progress=False)


def test_tango_repeated_stamp_with_a_different_pose(tmp_path):
    rows = [
        "t,px,py,pz,rx,ry,rz,rw",
        "10,0,0,0,0,0,0,1",
        "10,0,0,0,0,0,0,1",
        "20,1,0,0,0,0,0,1",
        "20,2,0,0,0,0,0,1",
    ]
    (tmp_path / "tango_start.csv").write_text("\n".join(rows) + "\n")
    with pytest.raises(VimuError, match="data row 4 repeats with a different pose"):
        read_tango_csv(tmp_path / "tango_start.csv", world="start", body="device")
    (tmp_path / "t.csv").write_text("t,px,py,pz,rx,ry,rz\n10,0,0,0,0,0,0\n")
    with pytest.raises(VimuError, match="missing column.*rw"):
        read_tango_csv(tmp_path / "t.csv", world="start", body="device")


def _image_msg(encoding: str, h: int, w: int, step: int, data: np.ndarray, bigendian: int = 0):
    return SimpleNamespace(encoding=encoding, height=h, width=w, step=step, data=data, is_bigendian=bigendian)


def test_image_decoding_channel_order_padding_and_depth():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (3, 5, 3), dtype=np.uint8)
    padded = np.zeros((3, 16), dtype=np.uint8)  # 15 bytes of pixels + 1 byte of row padding
    padded[:, :15] = rgb[..., ::-1].reshape(3, 15)
    out = decode_image(_image_msg("bgr8", 3, 5, 16, padded.ravel()), "sensor_msgs/msg/Image", source="x")
    np.testing.assert_array_equal(out, rgb)
    depth = rng.integers(0, 65535, (2, 4), dtype=np.uint16)
    be = np.frombuffer(depth.astype(">u2").tobytes(), dtype=np.uint8)
    out16 = decode_image(_image_msg("mono16", 2, 4, 8, be, bigendian=1), "sensor_msgs/msg/Image", source="x")
    np.testing.assert_array_equal(out16, depth)
    with pytest.raises(VimuError, match="unsupported image encoding 'yuv422'.*supported: mono8"):
        decode_image(_image_msg("yuv422", 2, 4, 8, be), "sensor_msgs/msg/Image", source="x")
    with pytest.raises(VimuError, match="too short"):
        decode_image(_image_msg("mono8", 4, 4, 4, be[:8]), "sensor_msgs/msg/Image", source="x")
