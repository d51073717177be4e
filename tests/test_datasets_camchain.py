"""Kalibr camchain YAML: T_cam_imu, intrinsics, distortion, timeshift; round trip and errors."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.datasets.camchain import CamchainEntry, read_camchain, write_camchain

# A Kalibr-style entry: camera looking along body +x (optical z = body x), 3 cm ahead of the IMU.
T_CAM_IMU = [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, -0.03], [0.0, 0.0, 0.0, 1.0]]
ENTRY = {
    "T_cam_imu": T_CAM_IMU,
    "camera_model": "pinhole",
    "intrinsics": [615.0, 616.0, 320.5, 240.5],
    "distortion_model": "radtan",
    "distortion_coeffs": [0.1, -0.2, 0.001, 0.002],
    "resolution": [640, 480],
    "rostopic": "/camera/color/image_raw",
    "timeshift_cam_imu": 0.0125,
}


def _write(tmp_path, doc) -> object:
    path = tmp_path / "camchain.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_reads_kalibr_entry_as_body_to_camera(tmp_path):
    cam = read_camchain(_write(tmp_path, {"cam0": ENTRY}))["cam0"]
    m = cam.model
    assert (m.fx, m.fy, m.cx, m.cy, m.width, m.height) == (615.0, 616.0, 320.5, 240.5, 640, 480)
    assert m.distortion == (0.1, -0.2, 0.001, 0.002) and m.distortion_model == "radtan"
    # The optical axis (camera z) is body +x, and the camera sits 3 cm ahead along body x.
    np.testing.assert_allclose(m.R_body_cam @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(m.p_body_cam, [0.03, 0, 0], atol=1e-15)
    assert cam.offset_cam_imu_s == 0.0125 and cam.topic == "/camera/color/image_raw"


def test_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    model = CameraModel(
        400.1, 401.2, 319.7, 239.9, 640, 480, "equidistant", (0.01, -0.002, 0.0003, -0.00004),
        Rotation.random(rng=rng).as_matrix(), rng.normal(size=3), 30.0,
    )  # fmt: skip
    cams = {"cam0": CamchainEntry("cam0", model, -0.004, "/cam0/image_raw")}
    back = read_camchain(write_camchain(tmp_path / "c.yaml", cams))["cam0"]
    b = back.model
    assert (b.fx, b.fy, b.cx, b.cy, b.distortion, b.distortion_model, b.rate_hz) == (
        400.1, 401.2, 319.7, 239.9, model.distortion, "equidistant", 30.0,
    )  # fmt: skip
    np.testing.assert_allclose(b.R_body_cam, model.R_body_cam, atol=1e-14)
    np.testing.assert_allclose(b.p_body_cam, model.p_body_cam, atol=1e-14)
    assert back.offset_cam_imu_s == -0.004 and back.topic == "/cam0/image_raw"


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"intrinsics": None}, "cam0.intrinsics"),
        ({"intrinsics": [1.0, 2.0, 3.0]}, "expected 4 finite numbers"),
        ({"distortion_model": "rational_polynomial"}, "unsupported distortion model"),
        ({"distortion_coeffs": [0.1]}, "cam0.distortion_coeffs"),
        ({"T_cam_imu": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "not a proper rotation"),
        ({"T_cam_imu": None}, "T_cam_imu"),
        ({"camera_model": "omni"}, "unsupported camera model"),
        ({"intrinsics": [-5.0, 600.0, 320.0, 240.0]}, "invalid focal lengths"),
    ],
)
def test_bad_entries_name_the_field(tmp_path, change, needle):
    entry = {**ENTRY, **change}
    entry = {k: v for k, v in entry.items() if v is not None}
    with pytest.raises(VimuError, match=needle) as err:
        read_camchain(_write(tmp_path, {"cam0": entry}))
    assert "camchain.yaml" in str(err.value)


def test_no_cameras(tmp_path):
    with pytest.raises(VimuError, match="no camK entries"):
        read_camchain(_write(tmp_path, {"imu0": {}}))
