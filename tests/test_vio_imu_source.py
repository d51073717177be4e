"""IMU sources: frames, camera extrinsic in the source frame, and each source's own noise model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import Sequence
from vimu.core.types import ImuCalibration, ImuSamples, NoiseDensities
from vimu.fusion.array import UnobservableWarning
from vimu.vio.imu_source import SingleImu, VirtualImu

RATE = 200.0
TRUE = NoiseDensities(gyro_white=1e-3, gyro_walk=0.0, accel_white=1e-2, accel_walk=0.0)
CALIB_NOISE = NoiseDensities(gyro_white=5e-3, gyro_walk=1e-4, accel_white=5e-2, accel_walk=1e-3)


def _static_sequence(duration_s: float, seed: int = 0) -> Sequence:
    """Two IMUs at rest, 0.1 m apart, with white noise of density TRUE."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * RATE)
    t = (np.arange(n) * (1e9 / RATE)).astype(np.int64)
    imus, calibs = {}, {}
    for k, (rotvec, p) in enumerate([([0, 0, 0], [0, 0, 0]), ([0, 0, np.pi / 2], [0.1, 0, 0])], start=1):
        R_body_imu = Rotation.from_rotvec(rotvec).as_matrix()
        f = R_body_imu.T @ np.array([0.0, 0.0, 9.81])
        gyro = rng.normal(0, TRUE.gyro_white * np.sqrt(RATE), (n, 3))
        accel = f + rng.normal(0, TRUE.accel_white * np.sqrt(RATE), (n, 3))
        name = f"imu{k}"
        imus[name] = ImuSamples(t, gyro, accel, frame=name, name=name)
        calibs[name] = ImuCalibration(name, R_body_imu.T, np.array(p, float), noise=CALIB_NOISE, rate_hz=RATE)
    return Sequence(imus=imus, calibrations=calibs)


def test_allan_noise_of_the_sources_own_samples():
    seq = _static_sequence(60.0)
    src = SingleImu.from_sequence(seq, "imu1", "allan")
    assert src.noise_origin == "allan"
    assert src.noise.gyro_white == pytest.approx(TRUE.gyro_white, rel=0.15)
    assert src.noise.accel_white == pytest.approx(TRUE.accel_white, rel=0.15)
    # The walks are not identifiable in 60 s of white noise: the calibration's are used, and said so.
    assert src.noise.gyro_walk == CALIB_NOISE.gyro_walk and "gyro_walk" in src.details["allan_notes"]


def test_allan_falls_back_to_calibration_without_a_static_segment():
    seq = _static_sequence(5.0)
    src = SingleImu.from_sequence(seq, "imu2", "allan")
    assert src.noise == CALIB_NOISE
    assert src.noise_origin.startswith("calibration (noise 'allan' found no static segment")


def test_virtual_source_frame_noise_and_camera_extrinsic():
    seq = _static_sequence(5.0)
    with pytest.warns(UnobservableWarning, match=r"about axis \[\+1\.000, \+0\.000, \+0\.000\]"):
        v = VirtualImu.from_sequence(seq, ["imu1", "imu2"], "calibration")  # two IMUs on the x axis
    assert v.frame == "virtual" and v.samples.frame == "virtual"
    np.testing.assert_allclose(v.p_body_src, [0.05, 0, 0], atol=1e-12)  # centroid
    # Two equal gyros: the fused white noise is 1/√2 of one.
    assert v.noise.gyro_white == pytest.approx(CALIB_NOISE.gyro_white / np.sqrt(2), rel=1e-6)
    assert v.noise.accel_white < CALIB_NOISE.accel_white
    R_body_cam = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    p_body_cam = np.array([0.2, 0.0, 0.1])
    R_src_cam, p_src_cam = v.camera_in_source(R_body_cam, p_body_cam)
    np.testing.assert_allclose(v.R_body_src @ R_src_cam, R_body_cam, atol=1e-12)
    np.testing.assert_allclose(v.R_body_src @ p_src_cam + v.p_body_src, p_body_cam, atol=1e-12)
    # At rest the fused specific force is gravity in the virtual frame.
    up = v.R_body_src.T @ np.array([0.0, 0.0, 9.81])
    np.testing.assert_allclose(v.samples.accel.mean(axis=0), up, atol=0.02)


def test_unknown_imu_and_noise_source_are_errors():
    seq = _static_sequence(2.0)
    with pytest.raises(VimuError, match="no IMU 'imu9'"):
        SingleImu.from_sequence(seq, "imu9")
    with pytest.raises(VimuError) as err:
        SingleImu.from_sequence(seq, "imu1", "kalibr")
    assert err.value.field == "noise"


# --- the registry ----------------------------------------------------------------------------


def test_registry_parses_short_and_long_forms_and_names_labels():
    from vimu.vio.imu_source import SingleSpec, VirtualSpec, parse_source, source_kinds, source_label

    assert set(source_kinds()) >= {"single", "virtual"}
    assert parse_source({"single": "imu3"}) == SingleSpec("imu3")
    short = parse_source({"virtual": ["imu1", "imu2"]})
    assert short == VirtualSpec(("imu1", "imu2")) and short.to_config() == {"virtual": ["imu1", "imu2"]}
    long = parse_source({"virtual": {"imus": ["imu1", "imu2"], "reference": "imu2", "weighted": True}})
    assert long.fusion_config().reference == "imu2" and long.fusion_config().weighted
    assert parse_source(long.to_config()) == long
    assert source_label({"virtual": ["imu1", "imu2"]}) == "virtual(imu1+imu2)"
    assert source_label({"single": "imu3"}) == "imu3" and source_label("imu3") is None


@pytest.mark.parametrize(
    ("spec", "field"),
    [
        ({"virtual": {"imus": ["imu1", "imu2"], "weigthed": True}}, "imu_source.virtual.weigthed"),
        ({"virtual": {"imus": ["imu1", "imu2"], "reference": "imu7"}}, "imu_source.virtual.reference"),
        ({"virtual": {"imus": ["imu1", "imu2"], "rank_tol": -1}}, "imu_source.virtual.rank_tol"),
        ({"virtual": {"imus": ["imu1", "imu1"]}}, "imu_source"),
        ({"virtual": {"reference": "imu1"}}, "imu_source"),
        ({"fancy": "imu1"}, "imu_source"),
        ({"single": ["imu1"]}, "imu_source"),
    ],
)
def test_registry_errors_name_the_field(spec, field):
    from vimu.vio.imu_source import parse_source

    with pytest.raises(VimuError) as err:
        parse_source(spec, "run.yaml")
    assert err.value.field == field and err.value.source == "run.yaml"


def test_virtual_spec_reaches_the_fusion_config():
    """reference and weighting from the spec change the built source (frame origin, noise)."""
    from vimu.vio.imu_source import build_source

    seq = _static_sequence(5.0)
    with pytest.warns(UnobservableWarning):
        ref2 = build_source(seq, {"virtual": {"imus": ["imu1", "imu2"], "reference": "imu2"}}, "calibration")
    np.testing.assert_allclose(ref2.p_body_src, [0.1, 0, 0], atol=1e-12)  # imu2's origin, not the centroid
    assert ref2.details["fusion"]["reference"] == "imu2" and ref2.name == "virtual(imu1+imu2)"
