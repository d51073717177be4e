"""EuRoC/ASL folders: read into a ``Sequence`` and write one (the layout synthetic sequences use).

Layout (``ROOT/mav0/...``; ROOT may also be the ``mav0`` folder itself)::

    camK/data.csv        #timestamp [ns],filename
    camK/data/*.png      8-bit grayscale or colour (read as RGB), 16-bit kept as is
    camK/sensor.yaml     sensor_type: camera, T_BS (camera → body), rate_hz, resolution,
                         intrinsics [fu, fv, cu, cv], distortion_model, distortion_coefficients
    NAME/data.csv        #timestamp [ns],w_RS_S_x [rad s^-1],...,a_RS_S_z [m s^-2]
    NAME/sensor.yaml     sensor_type: imu, T_BS (IMU → body), rate_hz, noise densities
    state_groundtruth_estimate0/
        data.csv         EuRoC ground truth: #timestamp, p_RS_R_xyz [m], q_RS_wxyz, ... (w first!)
        *.txt            or TUM (t[s] x y z qx qy qz qw)

Any sub-folder whose ``sensor.yaml`` says ``sensor_type: imu`` (or named ``imuK`` without one)
is an IMU and keeps its folder name; cameras likewise. EuRoC's own ``sensor.yaml`` files
start with the non-standard directive ``%YAML:1.0``, which is skipped.

vimu writes a few extra keys that other readers ignore: ``vimu_calibration`` in an IMU's
``sensor.yaml`` (Kalibr's scale-misalignment, C_gyro, g-sensitivity, time offset),
``time_offset_s`` in a camera's (``t_body = t_cam + time_offset_s``), ``world_frame`` and
``body_frame`` for the ground truth, and ``metadata`` in ``body.yaml``.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Mapping
from os import PathLike
from pathlib import Path

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel, CameraStream, PoseTrajectory, Sequence
from vimu.core.types import ImuCalibration, ImuSamples, NoiseDensities
from vimu.core.yamlfile import read_yaml_mapping
from vimu.datasets.camchain import distortion_model_name, homogeneous, split_homogeneous
from vimu.datasets.imu_csv import read_imu_csv
from vimu.datasets.kalibr import rounded_rate
from vimu.datasets.tum import read_tum, write_tum

IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
GT_FOLDER = "state_groundtruth_estimate0"
GT_TUM = "groundtruth_tum.txt"
_GT_CSV_COLUMNS = 8  # timestamp, p xyz, q wxyz (velocity and biases follow and are ignored)
_GT_NAMES = ("p_RS_R_x", "p_RS_R_y", "p_RS_R_z", "q_RS_w", "q_RS_x", "q_RS_y", "q_RS_z")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def load_sensor_yaml(path: Path) -> dict:
    """A ``sensor.yaml`` as a dict (its OpenCV ``%YAML:1.0`` line is skipped by the reader)."""
    return dict(read_yaml_mapping(path, "sensor keys (T_BS:, rate_hz:, ...)"))


def _T_BS(doc: Mapping, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(R_body_sensor, p_body_sensor) from ``T_BS`` (a 4×4 ``{rows, cols, data}`` or nested list)."""
    if "T_BS" not in doc:
        return np.eye(3), np.zeros(3)
    T = doc["T_BS"]
    data = T.get("data") if isinstance(T, Mapping) else T
    return split_homogeneous(data, source=path, field="T_BS")


def read_csv_table(path: Path, min_columns: int) -> np.ndarray:
    """A comma-separated file without ``#`` lines as an (n, k) str array (k = the first row's width)."""
    rows = [
        [cell.strip() for cell in line.split(",")]
        for line in path.read_text().splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows:
        return np.empty((0, min_columns), dtype=str)
    widths = {len(r) for r in rows}
    if len(widths) > 1 or rows[0].__len__() < min_columns:
        bad = next(i for i, r in enumerate(rows) if len(r) != len(rows[0]) or len(r) < min_columns)
        raise VimuError(
            f"data row {bad + 1} has {len(rows[bad])} fields, expected {max(len(rows[0]), min_columns)}",
            source=path,
        )
    return np.array(rows, dtype=str)


def _mav0(root: Path) -> Path:
    root = Path(root)
    if not root.is_dir():
        raise VimuError("folder not found", source=root)
    return root / "mav0" if (root / "mav0").is_dir() else root


class PngFolderLoader:
    """Lazy image access for one ASL camera: ``loader(i)`` reads frame ``i`` from disk.

    Returns (h, w) for grayscale files, (h, w, 3) RGB for colour ones (OpenCV's BGR is
    converted), in the file's bit depth.
    """

    def __init__(self, paths: list[Path]):
        self.paths = paths

    def __len__(self) -> int:
        return len(self.paths)

    def __call__(self, index: int) -> np.ndarray:
        path = self.paths[index]
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise VimuError("cannot decode image", source=path)
        if image.ndim == 3 and image.shape[2] == 4:
            return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
        if image.ndim == 3:
            return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        return image


def _stamps(table: np.ndarray, source: Path) -> np.ndarray:
    """(n,) int64 ns from the first column of an ASL table of strings."""
    try:
        return table[:, 0].astype(np.int64)
    except ValueError:
        raise VimuError("timestamps must be integer ns", source=source, field="timestamp") from None


def _read_camera(folder: Path, *, require_intrinsics: bool) -> CameraStream:
    csv = folder / "data.csv"
    if not csv.is_file():
        raise VimuError("camera folder has no data.csv (expected '#timestamp [ns],filename')", source=csv)
    table = read_csv_table(csv, 2)
    if table.shape[0] == 0:
        raise VimuError("no frames listed", source=csv)
    t_ns = _stamps(table, csv)
    paths = [folder / "data" / name for name in table[:, 1]]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise VimuError(
            f"{len(missing)} listed image(s) missing, first {missing[0].name}", source=folder / "data"
        )
    step = np.diff(t_ns)
    if np.any(step <= 0):
        i = int(np.flatnonzero(step <= 0)[0])
        raise VimuError(
            f"frame stamps not strictly increasing at data row {i + 2}", source=csv, field="timestamp"
        )
    model = _camera_model(folder / "sensor.yaml", require_intrinsics=require_intrinsics)
    offset = 0.0
    if (folder / "sensor.yaml").is_file():
        offset = float(load_sensor_yaml(folder / "sensor.yaml").get("time_offset_s", 0.0))
    return CameraStream(folder.name, t_ns, PngFolderLoader(paths), model, time_offset_s=offset)


def _camera_model(path: Path, *, require_intrinsics: bool) -> CameraModel | None:
    if not path.is_file():
        if require_intrinsics:
            raise VimuError("camera has no sensor.yaml, so no intrinsics", source=path)
        return None
    doc = load_sensor_yaml(path)
    if "intrinsics" not in doc or "resolution" not in doc:
        if require_intrinsics:
            raise VimuError("camera has no intrinsics/resolution", source=path, field="intrinsics")
        return None
    try:
        fx, fy, cx, cy = (float(v) for v in doc["intrinsics"])
        width, height = (int(v) for v in doc["resolution"])
    except (TypeError, ValueError):
        raise VimuError("expected intrinsics [fu, fv, cu, cv] and resolution [w, h]", source=path) from None
    model_name = distortion_model_name(doc.get("distortion_model", "none"), source=path)
    coeffs = tuple(float(v) for v in doc.get("distortion_coefficients") or ())
    R, p = _T_BS(doc, path)
    rate = doc.get("rate_hz")
    try:
        return CameraModel(
            fx, fy, cx, cy, width, height, model_name, coeffs, R, p, None if rate is None else float(rate)
        )
    except VimuError as err:
        raise VimuError(err.message, source=path, field=err.field) from None


def _read_imu(folder: Path, doc: Mapping) -> tuple[ImuSamples, ImuCalibration]:
    name = folder.name
    samples = read_imu_csv(folder / "data.csv", name=name)
    path = folder / "sensor.yaml"
    R_body_imu, p_body_imu = _T_BS(doc, path)
    keys = (
        "gyroscope_noise_density",
        "gyroscope_random_walk",
        "accelerometer_noise_density",
        "accelerometer_random_walk",
    )
    noise = None
    if all(k in doc for k in keys):
        noise = NoiseDensities(*(float(doc[k]) for k in keys))
    extra = doc.get("vimu_calibration") or {}
    matrices = {
        k: np.asarray(extra[k], dtype=float)
        for k in ("accel_M", "gyro_M", "C_gyro_imu", "gyro_A")
        if k in extra
    }
    rate = doc.get("rate_hz")
    calib = ImuCalibration(
        name=name,
        R_imu_body=R_body_imu.T,
        p_body_imu=p_body_imu,
        time_offset_s=float(extra.get("time_offset_s", 0.0)),
        noise=noise,
        rate_hz=None if rate is None else float(rate),
        topic=extra.get("topic"),
        **matrices,
    )
    return samples, calib


def _read_ground_truth(folder: Path) -> PoseTrajectory | None:
    doc = load_sensor_yaml(folder / "sensor.yaml") if (folder / "sensor.yaml").is_file() else {}
    world, body = str(doc.get("world_frame", "world")), str(doc.get("body_frame", "body"))
    csv = folder / "data.csv"
    if csv.is_file():
        return read_euroc_groundtruth(csv, world=world, body=body)
    tums = sorted(folder.glob("*.txt")) + sorted(folder.glob("*.tum"))
    if tums:
        return read_tum(tums[0], world=world, body=body)
    return None


def read_euroc_groundtruth(
    path: str | PathLike, *, world: str = "world", body: str = "body"
) -> PoseTrajectory:
    """EuRoC ``state_groundtruth_estimate0/data.csv`` (quaternion stored w, x, y, z) → ``T_world_body``."""
    path = Path(path)
    if not path.is_file():
        raise VimuError("file not found", source=path)
    table = read_csv_table(path, _GT_CSV_COLUMNS)
    if table.shape[0] == 0:
        raise VimuError("no poses", source=path)
    t_ns = _stamps(table, path)
    try:
        values = table[:, 1:_GT_CSV_COLUMNS].astype(float)
    except ValueError:
        bad = next(
            (r, c)
            for r, row in enumerate(table[:, 1:_GT_CSV_COLUMNS])
            for c, v in enumerate(row)
            if not _is_float(v)
        )
        raise VimuError(
            f"data row {bad[0] + 1}: {str(table[bad[0], bad[1] + 1])!r} is not a number",
            source=path,
            field=_GT_NAMES[bad[1]],
        ) from None
    if not np.all(np.isfinite(values)):
        row = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise VimuError(f"NaN or inf at data row {row + 1}", source=path)
    q_xyzw = values[:, [4, 5, 6, 3]]
    return PoseTrajectory(t_ns, values[:, :3], q_xyzw, world, body, {}, str(path))


def read_euroc(
    root: str | PathLike, *, ground_truth: str | PathLike | None = None, require_intrinsics: bool = True
) -> Sequence:
    """Read an EuRoC/ASL folder into a ``Sequence``.

    root: the folder holding ``mav0`` (or ``mav0`` itself). ground_truth: a TUM or EuRoC csv
    file overriding ``state_groundtruth_estimate0``. require_intrinsics: a camera without
    intrinsics is an error (default) or kept with ``model=None``.
    """
    mav0 = _mav0(Path(root))
    seq = Sequence(metadata={"reader": "euroc", "source": str(mav0)})
    body_yaml = mav0 / "body.yaml"
    if body_yaml.is_file():
        meta = load_sensor_yaml(body_yaml).get("metadata")
        if isinstance(meta, dict):
            seq.metadata.update({k: v for k, v in meta.items() if k not in seq.metadata})
    folders = sorted(p for p in mav0.iterdir() if p.is_dir())
    for folder in folders:
        doc = load_sensor_yaml(folder / "sensor.yaml") if (folder / "sensor.yaml").is_file() else {}
        kind = str(doc.get("sensor_type", "")).lower()
        if kind == "camera" or (not kind and folder.name.startswith("cam")):
            seq.cameras[folder.name] = _read_camera(folder, require_intrinsics=require_intrinsics)
        elif kind == "imu" or (not kind and folder.name.startswith("imu")):
            if not (folder / "data.csv").is_file():
                raise VimuError("IMU folder has no data.csv", source=folder / "data.csv")
            seq.imus[folder.name], seq.calibrations[folder.name] = _read_imu(folder, doc)
        elif folder.name == GT_FOLDER and ground_truth is None:
            seq.ground_truth = _read_ground_truth(folder)
    if ground_truth is not None:
        gt = Path(ground_truth)
        seq.ground_truth = read_tum(gt) if gt.suffix != ".csv" else read_euroc_groundtruth(gt)
    if not seq.imus and not seq.cameras:
        raise VimuError(
            f"no camera or IMU folders (found: {', '.join(p.name for p in folders) or 'nothing'})",
            source=mav0,
        )
    return seq


def _float_text(values: np.ndarray) -> np.ndarray:
    """Shortest round-trip decimal text of float64 values (same shape)."""
    return np.asarray(values, dtype=float).astype(str)


def write_imu_euroc_csv(path: Path, samples: ImuSamples) -> Path:
    """EuRoC ``imuK/data.csv`` with int ns stamps and round-trip exact floats."""
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = [samples.t_ns.astype(str)] + [_float_text(v) for v in (*samples.gyro.T, *samples.accel.T)]
    rows = [",".join(r) for r in np.stack(cols, axis=1)] if len(samples) else []
    path.write_text(IMU_HEADER + "\n" + "".join(r + "\n" for r in rows))
    return path


def _yaml_safe(value):
    """Metadata → YAML-safe plain types (numpy scalars/arrays unwrapped, the rest as text)."""
    if isinstance(value, Mapping):
        return {str(k): _yaml_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_yaml_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)


def _T_BS_entry(R: np.ndarray, p: np.ndarray) -> dict:
    return {"cols": 4, "rows": 4, "data": [float(v) for v in homogeneous(R, p).ravel()]}


def _camera_yaml(cam: CameraStream) -> dict:
    doc: dict = {
        "sensor_type": "camera",
        "comment": f"vimu camera {cam.name}",
        "time_offset_s": cam.time_offset_s,
    }
    m = cam.model
    if m is not None:
        doc.update(
            {
                "T_BS": _T_BS_entry(m.R_body_cam, m.p_body_cam),
                "rate_hz": rounded_rate(cam.rate_hz) if cam.rate_hz else None,
                "resolution": [int(m.width), int(m.height)],
                "camera_model": "pinhole",
                "intrinsics": [float(m.fx), float(m.fy), float(m.cx), float(m.cy)],
                "distortion_model": {"radtan": "radial-tangential", "equidistant": "equidistant"}.get(
                    m.distortion_model, "none"
                ),
                "distortion_coefficients": [float(v) for v in m.distortion],
            }
        )
    return doc


def _imu_yaml(name: str, samples: ImuSamples, calib: ImuCalibration | None) -> dict:
    doc: dict = {"sensor_type": "imu", "comment": f"vimu IMU {name}"}
    if calib is None:
        return doc
    doc["T_BS"] = _T_BS_entry(calib.R_body_imu, calib.p_body_imu)
    if calib.rate_hz:
        doc["rate_hz"] = rounded_rate(calib.rate_hz)
    if calib.noise is not None:
        n = calib.noise
        doc.update(
            {
                "gyroscope_noise_density": float(n.gyro_white),
                "gyroscope_random_walk": float(n.gyro_walk),
                "accelerometer_noise_density": float(n.accel_white),
                "accelerometer_random_walk": float(n.accel_walk),
            }
        )
    doc["vimu_calibration"] = {
        "accel_M": calib.accel_M.tolist(),
        "gyro_M": calib.gyro_M.tolist(),
        "C_gyro_imu": calib.C_gyro_imu.tolist(),
        "gyro_A": calib.gyro_A.tolist(),
        "time_offset_s": float(calib.time_offset_s),
        "topic": calib.topic,
    }
    return doc


def _write_yaml(path: Path, doc: dict) -> None:
    path.write_text("%YAML:1.0\n" + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


def _to_bgr(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    return image


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:  # another file system, or links not allowed
        shutil.copyfile(src, dst)


def write_asl(
    sequence: Sequence,
    out_dir: str | PathLike,
    *,
    progress: bool = True,
    link_images: bool = False,
    encoded: Mapping[str, tuple[str, Callable[[int], bytes]]] | None = None,
    png_params: tuple[int, ...] = (),
) -> Path:
    """Write ``sequence`` as an EuRoC/ASL folder ``out_dir/mav0`` (lossless PNG, exact stamps).

    Cameras keep their names (``cam0``...), IMUs their names (``imu0``... or e.g. ``virtual``);
    ground truth goes to ``state_groundtruth_estimate0/groundtruth_tum.txt`` (TUM, exact ns).
    With ``link_images``, frames that are PNG files already (a folder reader's loader) are
    hard-linked (or copied) instead of decoded and encoded again. ``encoded``: per camera name,
    (file extension, frame index → the file's bytes) for frames that come already encoded
    (e.g. a camera's JPEGs), written as they are instead of PNG. ``png_params``: ``cv2.imwrite``
    flags of the PNGs written (default: OpenCV's, zlib level 1).
    Returns the ``mav0`` path. Refuses to write into a non-empty ``mav0``.
    """
    mav0 = Path(out_dir) / "mav0"
    if mav0.exists() and any(mav0.iterdir()):
        raise VimuError("output folder exists and is not empty; choose a new one", source=mav0)
    mav0.mkdir(parents=True, exist_ok=True)
    _write_yaml(mav0 / "body.yaml", {"comment": "vimu sequence", "metadata": _yaml_safe(sequence.metadata)})
    for name, cam in sequence.cameras.items():
        folder = mav0 / name
        (folder / "data").mkdir(parents=True)
        ext, raw = (encoded or {}).get(name, (".png", None))
        names = [f"{t}{ext}" for t in cam.t_ns.tolist()]
        files = getattr(cam.images, "paths", None) if link_images and raw is None else None
        for i in tqdm(range(len(cam)), desc=f"writing {name}", unit="frame", disable=not progress):
            if raw is not None:
                (folder / "data" / names[i]).write_bytes(raw(i))
                continue
            if files is not None and Path(files[i]).suffix.lower() == ".png":
                _link_or_copy(Path(files[i]), folder / "data" / names[i])
                continue
            image = cam.image(i)
            if not cv2.imwrite(str(folder / "data" / names[i]), _to_bgr(image), list(png_params)):
                raise VimuError(
                    f"cannot write frame {i} (shape {image.shape}, {image.dtype})", source=folder / "data"
                )
        (folder / "data.csv").write_text(
            "#timestamp [ns],filename\n"
            + "".join(f"{t},{n}\n" for t, n in zip(cam.t_ns.tolist(), names, strict=True))
        )
        _write_yaml(folder / "sensor.yaml", _camera_yaml(cam))
    for name, samples in sequence.imus.items():
        folder = mav0 / name
        write_imu_euroc_csv(folder / "data.csv", samples)
        _write_yaml(folder / "sensor.yaml", _imu_yaml(name, samples, sequence.calibrations.get(name)))
    gt = sequence.ground_truth
    if gt is not None:
        folder = mav0 / GT_FOLDER
        write_tum(folder / GT_TUM, gt)
        _write_yaml(
            folder / "sensor.yaml",
            {
                "sensor_type": "visual-inertial",
                "comment": "vimu ground truth (TUM)",
                "world_frame": gt.world,
                "body_frame": gt.body,
            },
        )
    return mav0
