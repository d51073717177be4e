"""The Sequence model's own behaviour: pose algebra, validation, summaries."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel, CameraStream, PoseTrajectory, Sequence, compose_fixed
from vimu.core.types import ImuSamples


def _traj() -> PoseTrajectory:
    t = np.array([0, 1_000_000_000, 3_000_000_000], dtype=np.int64) + 10**18
    R = Rotation.from_euler("z", [[0], [90], [90]], degrees=True)
    return PoseTrajectory(t, [[0, 0, 0], [1, 0, 0], [1, 2, 0]], R.as_quat(), "world", "body")


def test_interpolate_is_linear_and_slerp():
    mid = _traj().interpolate(np.array([10**18 + 500_000_000, 10**18 + 2_000_000_000]))
    np.testing.assert_allclose(mid.p_world_body, [[0.5, 0, 0], [1, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(mid.rotations.as_euler("zyx", degrees=True)[:, 0], [45, 90], atol=1e-9)
    with pytest.raises(VimuError, match="outside the trajectory span"):
        _traj().interpolate(np.array([0]))


def test_composition_with_fixed_transforms():
    traj = _traj()
    # The IMU 10 cm along body x, rotated 180° about body z: T_world_imu = T_world_body ∘ T_body_imu.
    imu = traj.then(Rotation.from_euler("z", 180, degrees=True).as_matrix(), [0.1, 0, 0], "imu")
    np.testing.assert_allclose(imu.p_world_body[1], [1.0, 0.1, 0.0], atol=1e-12)  # body x = world y at 90°
    np.testing.assert_allclose(imu.rotations[1].as_euler("zyx", degrees=True)[0], -90.0, atol=1e-9)
    assert (imu.world, imu.body) == ("world", "imu")
    moved = compose_fixed(np.eye(3), [0, 0, 5.0], traj, frame="map")
    np.testing.assert_allclose(moved.p_world_body[:, 2], 5.0)
    assert moved.world == "map" and moved.shifted(7).t_ns[0] == traj.t_ns[0] + 7


@pytest.mark.parametrize(
    ("t", "q", "needle"),
    [
        ([0, 0], [[0, 0, 0, 1.0]] * 2, "strictly increasing"),
        ([0, 1], [[0, 0, 0, 1.0], [0, 0, 0, 2.0]], "norm 2"),
        ([0, 1], [[0, 0, 0, 1.0], [0, 0, np.nan, 1.0]], "NaN"),
    ],
)
def test_trajectory_validation(t, q, needle):
    with pytest.raises(VimuError, match=needle):
        PoseTrajectory(np.array(t), np.zeros((2, 3)), np.array(q))


def test_camera_model_and_stream_validation():
    with pytest.raises(VimuError, match="unknown distortion model"):
        CameraModel(300, 300, 160, 120, 320, 240, "kannala")
    with pytest.raises(VimuError, match="not a proper rotation"):
        CameraModel(300, 300, 160, 120, 320, 240, "none", (), -np.eye(3))
    m = CameraModel(300, 301, 160, 120, 320, 240)
    np.testing.assert_array_equal(m.K, [[300, 0, 160], [0, 301, 120], [0, 0, 1]])
    m2 = CameraModel(
        300,
        301,
        160,
        120,
        320,
        240,
        "none",
        (),
        Rotation.from_euler("x", 30, degrees=True).as_matrix(),
        [1.0, 2, 3],
    )
    np.testing.assert_allclose(m2.T_cam_body @ m2.T_body_cam, np.eye(4), atol=1e-12)
    with pytest.raises(VimuError, match="not strictly increasing at frame 2"):
        CameraStream("cam0", np.array([0, 10, 10]), lambda i: np.zeros((2, 2)), m)


def test_sequence_span_and_summary():
    imu = ImuSamples(np.array([5, 15, 25]), np.zeros((3, 3)), np.zeros((3, 3)), "imu1", "imu1")
    cam = CameraStream("cam0", np.array([0, 20]), lambda i: np.zeros((2, 2), np.uint8))
    seq = Sequence(imus={"imu1": imu}, cameras={"cam0": cam}, ground_truth=_traj())
    assert seq.time_span_ns() == (0, 25)
    s = seq.summary()
    assert s["imus"]["imu1"]["samples"] == 3 and s["cameras"]["cam0"]["frames"] == 2
    assert s["ground_truth"]["poses"] == 3 and cam.rate_hz == pytest.approx(5e7)
    with pytest.raises(VimuError, match="camera has no intrinsics"):
        seq.require_camera_model("cam0")
    with pytest.raises(VimuError, match="cameras present: \\['cam0'\\]"):
        seq.require_camera_model("cam9")
    with pytest.raises(VimuError, match="no IMU or camera"):
        Sequence().time_span_ns()
