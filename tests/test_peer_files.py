"""Calibration files written by other projects (tests/data/peer, verbatim) load, and give the same
calibration as the same numbers written in Kalibr's own form."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from vimu.core.errors import VimuError
from vimu.datasets.camchain import INVERTED, read_camchain
from vimu.datasets.euroc import read_euroc
from vimu.datasets.kalibr import read_imu_chain

PEER = Path(__file__).parent / "data" / "peer" / "openvins"
EUROC_IMU = {  # EuRoC's imu0/sensor.yaml noise model, as Kalibr writes it
    "gyroscope_noise_density": 1.6968e-04,
    "gyroscope_random_walk": 1.9393e-05,
    "accelerometer_noise_density": 2.0e-3,
    "accelerometer_random_walk": 3.0e-3,
}


def _kalibr_imu(tmp_path: Path, noise: dict) -> Path:
    path = tmp_path / "imu.yaml"
    entry = {
        "T_i_b": np.eye(4).tolist(),
        **noise,
        "rostopic": "/imu0",
        "time_offset": 0.0,
        "update_rate": 200.0,
    }
    path.write_text(yaml.safe_dump({"imu0": entry}))
    return path


@pytest.mark.parametrize(
    ("folder", "noise"),
    [
        ("euroc_mav", EUROC_IMU),
        (
            "tum_vi",
            {
                "gyroscope_noise_density": 0.00016,
                "gyroscope_random_walk": 2.2e-05,
                "accelerometer_noise_density": 0.0028,
                "accelerometer_random_walk": 0.00086,
            },
        ),
    ],
)
def test_openvins_imu_chain_equals_kalibr_form(tmp_path, folder, noise):
    ours = read_imu_chain(PEER / folder / "kalibr_imu_chain.yaml")["imu0"]
    kalibr = read_imu_chain(_kalibr_imu(tmp_path, noise))["imu0"]
    assert ours.noise == kalibr.noise and ours.rate_hz == kalibr.rate_hz == 200.0
    assert ours.noise.gyro_white == noise["gyroscope_noise_density"]
    for attr in ("R_imu_body", "p_body_imu", "accel_M", "gyro_M", "C_gyro_imu", "gyro_A"):
        np.testing.assert_array_equal(getattr(ours, attr), getattr(kalibr, attr))


def test_openvins_intrinsics_other_than_identity_are_refused(tmp_path):
    text = (PEER / "euroc_mav" / "kalibr_imu_chain.yaml").read_text()
    bad = tmp_path / "chain.yaml"
    bad.write_text(text.replace("  Ta:\n    - [ 1.0, 0.0, 0.0 ]", "  Ta:\n    - [ 1.01, 0.0, 0.0 ]"))
    with pytest.raises(VimuError, match=r"chain.yaml: field 'imu0.Ta': .*Kalibr's 'accelerometers.M'"):
        read_imu_chain(bad)


def _inverse(T: np.ndarray) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R.T, -R.T @ p
    return out


def test_openvins_euroc_camchain_T_imu_cam_is_inverted_and_said_so(tmp_path):
    peer = read_camchain(PEER / "euroc_mav" / "kalibr_imucam_chain.yaml")
    assert list(peer) == ["cam0", "cam1"]
    assert all(c.extrinsics_from == INVERTED for c in peer.values())
    # The same numbers in Kalibr's form: T_cam_imu = T_imu_cam⁻¹, no %YAML line.
    doc = yaml.safe_load((PEER / "euroc_mav" / "kalibr_imucam_chain.yaml").read_text().split("\n", 1)[1])
    for entry in doc.values():
        entry["T_cam_imu"] = _inverse(np.array(entry.pop("T_imu_cam"))).tolist()
    kalibr_path = tmp_path / "camchain.yaml"
    kalibr_path.write_text(yaml.safe_dump(doc))
    kalibr = read_camchain(kalibr_path)
    for name in peer:
        assert kalibr[name].extrinsics_from == "T_cam_imu"
        a, b = peer[name].model, kalibr[name].model
        np.testing.assert_allclose(a.R_body_cam, b.R_body_cam, atol=1e-12)
        np.testing.assert_allclose(a.p_body_cam, b.p_body_cam, atol=1e-12)
        assert (a.fx, a.fy, a.cx, a.cy, a.distortion) == (b.fx, b.fy, b.cx, b.cy, b.distortion)
    # EuRoC's camera→body: cam0 0.0217 m left of and 0.0647 m behind the IMU.
    np.testing.assert_allclose(
        peer["cam0"].model.p_body_cam, [-0.0216401454975, -0.064676986768, 0.00981073058949]
    )


def test_openvins_euroc_camchain_matches_the_euroc_dataset(euroc_dir):
    """OpenVINS's camchain is EuRoC's cam0/sensor.yaml T_BS (camera → body): same extrinsics."""
    peer = read_camchain(PEER / "euroc_mav" / "kalibr_imucam_chain.yaml")["cam0"].model
    euroc = read_euroc(euroc_dir).cameras["cam0"].model
    np.testing.assert_allclose(peer.R_body_cam, euroc.R_body_cam, atol=1e-9)
    np.testing.assert_allclose(peer.p_body_cam, euroc.p_body_cam, atol=1e-9)
    assert (peer.fx, peer.width, peer.distortion_model) == (euroc.fx, euroc.width, euroc.distortion_model)


def test_tum_vi_camchain_with_commented_directive():
    cams = read_camchain(PEER / "tum_vi" / "kalibr_imucam_chain.yaml")
    cam0 = cams["cam0"]
    assert cam0.extrinsics_from == "T_cam_imu" and cam0.model.distortion_model == "equidistant"
    T_cam_imu = cam0.model.T_cam_body
    np.testing.assert_allclose(
        T_cam_imu[0], [-0.9995250378696743, 0.029615343885863205, -0.008522328211654736, 0.04727988224914392]
    )


def test_disagreeing_T_cam_imu_and_T_imu_cam_are_refused(tmp_path):
    shifted = np.eye(4)
    shifted[0, 3] = 0.1
    cam = {"T_cam_imu": np.eye(4).tolist(), "T_imu_cam": shifted.tolist(), "intrinsics": [1, 1, 0, 0]}
    doc = {"cam0": cam | {"resolution": [2, 2]}}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(VimuError, match=r"field 'cam0.T_imu_cam': .*not each other's inverse"):
        read_camchain(path)
