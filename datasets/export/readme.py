"""The README.md of an export: what is in it, the noise each target got, and how to run each."""

from __future__ import annotations

from vimu.datasets.export.common import IMAGE_TOPIC, IMU_TOPIC, TargetInput
from vimu.datasets.export.noise import continuous, vins_fusion

_RUN = {
    "openvins": """### OpenVINS

`openvins/estimator_config.yaml` (monocular settings; merge with your OpenVINS version's template
for anything it lacks), `openvins/kalibr_imu_chain.yaml`, `openvins/kalibr_imucam_chain.yaml`.
With the ROS bag (`--format bag` or `ros2`), start OpenVINS' subscriber with this config
(`config_path:=$PWD/openvins/estimator_config.yaml` in `ov_msckf`'s `subscribe` launch file) and
play the bag; topics `{imu}` and `{image}`.
""",
    "vins-fusion": """### VINS-Fusion

`vins-fusion/config.yaml` + `vins-fusion/cam0.yaml`:

    rosrun vins vins_node $PWD/vins-fusion/config.yaml
    rosbag play dataset.bag          # --format bag
""",
    "kimera": """### Kimera-VIO

`kimera/ImuParams.yaml` and `kimera/LeftCameraParams.yaml`: copy Kimera-VIO's `params/Euroc`
folder, replace those two files with these, and run its EuRoC data provider on this folder
(`--format asl`: `mav0/cam0`, `mav0/imu0`) with that params folder, monocular.
""",
    "orbslam3": """### ORB-SLAM3

`orbslam3/mono_inertial.yaml` and `orbslam3/times.txt` (`--format asl`):

    ./Examples/Monocular-Inertial/mono_inertial_euroc Vocabulary/ORBvoc.txt \\
        $PWD/orbslam3/mono_inertial.yaml $PWD $PWD/orbslam3/times.txt
""",
    "basalt": """### Basalt

`basalt/calibration.json` (one camera), with Basalt's own VIO config (e.g. its
`data/euroc_config.json`):

    basalt_vio --dataset-path $PWD --dataset-type euroc --cam-calib $PWD/basalt/calibration.json \\
        --config-path /usr/etc/basalt/euroc_config.json --show-gui 0 --save-trajectory tum

Basalt's VIO does not apply `cam_time_offset_ns`; it is 0 here, the stamps carry the offset.
""",
}


def _noise_table(t: TargetInput, targets: list[str]) -> str:
    c = continuous(t.noise)
    v = vins_fusion(t.noise, t.rate_hz)
    rows = [
        "| target | convention | gyro white | gyro walk | accel white | accel walk |",
        "|---|---|---|---|---|---|",
        f"| Kalibr, OpenVINS, Kimera, ORB-SLAM3, Basalt | {c.convention} (rad/s/√Hz, rad/s²/√Hz, m/s²/√Hz, "
        f"m/s³/√Hz) | {c.gyro_white:.6g} | {c.gyro_walk:.6g} | {c.accel_white:.6g} | {c.accel_walk:.6g} |",
    ]
    if "vins-fusion" in targets:
        rows.append(
            f"| VINS-Fusion (`gyr_n`, `gyr_w`, `acc_n`, `acc_w`) | {v.convention}: {v.formula} | "
            f"{v.gyro_white:.6g} | {v.gyro_walk:.6g} | {v.accel_white:.6g} | {v.accel_walk:.6g} |"
        )
    return "\n".join(rows)


def readme(summary: dict, t: TargetInput | None, data_path: str) -> str:
    targets = summary["targets"]
    p = summary["p_body_imu0"]
    lines = [
        f"# vimu export: {summary['imu_source']} as imu0",
        "",
        f"{summary['description']}; {summary['samples']} samples at {summary['rate_hz']:.3f} Hz, "
        f"{summary['frames']} frames. Data: `{data_path}` ({summary['format']}).",
        "",
        "- Frames: the body of every file here is the IMU source's frame, `imu0`. It sits in the original "
        f"body at p = [{p[0]:.6g}, {p[1]:.6g}, {p[2]:.6g}] m with R_body_imu0 in `export.json`; camera "
        "extrinsics are relative to imu0.",
        "- Time: one clock, the IMU's; the camera's time offset is already added to the frame stamps, so "
        "every time-offset key is 0.",
        f"- Ground truth: {summary['ground_truth'] or 'none'} (`groundtruth.tum`).",
        f"- Noise: {summary['noise_origin']}; inflation {summary['noise_inflation']:g} applied to all.",
        f"- ROS topics (bag formats): `{IMU_TOPIC}` (sensor_msgs/Imu, covariance = per-sample variance "
        f"N²·f), `{IMAGE_TOPIC}`, `/cam0/camera_info`, `/ground_truth`, `/tf_static`.",
        "",
    ]
    if t is not None:
        lines += ["## Noise per target", "", _noise_table(t, targets), ""]
    lines += [
        "## Running",
        "",
        "### vimu",
        "",
        "    vimu run vimu_run.yaml --out run_imu0",
        "",
        "### Kalibr",
        "",
        "`kalibr_imu_chain.yaml` and `camchain-imucam.yaml` (imu0 the reference, `T_cam_imu` imu0 → cam0).",
        "",
    ]
    lines += [_RUN[name].format(imu=IMU_TOPIC, image=IMAGE_TOPIC) for name in targets]
    lines += [
        "The configs hold the keys each project documents; check them against the version you run.",
        "",
    ]
    return "\n".join(lines)
