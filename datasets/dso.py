"""The TUM-VI / DSO / DM-VIO / Basalt text layout ⇄ ``Sequence``.

Layout (``ROOT``, or ``ROOT/dso`` as TUM-VI ships it)::

    cam0/images/*.png|jpg   one file per frame, named by its stamp in ns (TUM-VI) or frame id (DSO)
    cam0/times.txt          ns s [exposure ms] per line (TUM-VI); DSO's "id s [exposure ms]" too
    cam0/camera.txt         DSO geometric calibration (see ``read_camera_txt``)
    cam1/...                further cameras alike
    imu.txt                 ns wx wy wz ax ay az (rad/s, m/s² specific force); spaces or commas; '#' comments
    camchain.yaml           Kalibr camchain (``camchain-imucam.yaml`` also found): ``T_cam_imu``,
                            ``timeshift_cam_imu``; intrinsics when a camera has no camera.txt
    imu_config.yaml         optional Kalibr IMU file (densities, ``update_rate``, Kalibr intrinsics)
    gt_imu.csv              optional ground truth of the IMU, EuRoC columns (quaternion w first)
    groundtruth.txt         or TUM (``t[s] x y z qx qy qz qw``), if there is no gt_imu.csv
    vimu.yaml               written by vimu: ground-truth frame names and the sequence's metadata

The body frame is the IMU of ``imu.txt`` (Kalibr's ``imu0``, read as ``imu0``), so camchain's
``T_cam_imu`` is ``T_cam_body`` and its ``timeshift_cam_imu`` the camera's ``time_offset_s``.

Repair (documented, reported): a sample that repeats the previous one's values within
``REPEAT_FRACTION`` of a sample period (loggers that write one reading twice, ~1 µs apart) is
dropped, counted in ``metadata["repairs"]`` and announced with a ``RepeatedSampleWarning``.
Exactly repeated stamps and small backwards steps are cleaned as in every IMU reader
(``vimu.fusion.timealign.clean_stamps``).
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel, CameraStream, PoseTrajectory, Sequence
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.core.yamlfile import read_yaml_mapping
from vimu.datasets.camchain import CamchainEntry, read_camchain, write_camchain
from vimu.datasets.euroc import PngFolderLoader, _yaml_safe, read_euroc_groundtruth
from vimu.datasets.kalibr import imu_entry, parse_imu_entry
from vimu.datasets.tum import decimal_seconds_to_ns, ns_to_decimal_seconds, read_tum
from vimu.fusion.timealign import clean_stamps

IMU_FILE = "imu.txt"
IMU_CONFIG = "imu_config.yaml"
CAMCHAINS = ("camchain.yaml", "camchain-imucam.yaml")
GT_CSV = "gt_imu.csv"
GT_TUMS = ("groundtruth.txt", "gt.tum", "gt.txt")
META = "vimu.yaml"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
BODY_IMU = "imu0"
#: A repeated sample is one whose values equal the previous one's within this fraction of a period.
REPEAT_FRACTION = 0.05
_IMU_FIELDS = ("t", "wx", "wy", "wz", "ax", "ay", "az")
_CAMERA_FOLDER = re.compile(r"cam\d+")
# DSO camera.txt first line: model name → number of parameters after it.
_DSO_MODELS = {"pinhole": 5, "radtan": 8, "equidistant": 8, "kannalabrandt": 8, "fov": 5}


class RepeatedSampleWarning(UserWarning):
    """IMU samples written twice (same values, stamps ~1 µs apart) were dropped."""


@dataclass(frozen=True)
class DsoCalibration:
    """A DSO ``camera.txt``: model, pixel intrinsics (absolute), coefficients, input resolution.

    model: ``pinhole``, ``radtan`` (k1 k2 p1 p2), ``equidistant`` (k1..k4; DSO's ``EquiDistant``
    and ``KannalaBrandt``) or ``fov`` (ω, the ATAN model). fx, fy, cx, cy: px, OpenCV's
    convention (pixel centres at integers; relative values in the file are converted as DSO does).
    """

    model: str
    fx: float
    fy: float
    cx: float
    cy: float
    coefficients: tuple[float, ...]
    width: int
    height: int

    def camera_model(
        self, R_body_cam: np.ndarray, p_body_cam: np.ndarray, rate_hz: float | None, *, source
    ) -> CameraModel:
        if self.model == "fov":
            raise VimuError(
                "the FOV (ATAN) model has no equivalent in vimu's camera models (radtan, equidistant, "
                "none); give the camera's intrinsics in camchain.yaml instead",
                source=source,
                field="model",
            )
        name = {"pinhole": "none", "radtan": "radtan", "equidistant": "equidistant"}[self.model]
        coeffs = () if name == "none" else self.coefficients
        return CameraModel(
            self.fx, self.fy, self.cx, self.cy, self.width, self.height, name, coeffs,
            R_body_cam, p_body_cam, rate_hz,
        )  # fmt: skip


def _floats(tokens: list[str], *, source, field: str, line: int) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        raise VimuError(
            f"line {line}: expected numbers, got {' '.join(tokens)!r}", source=source, field=field
        ) from None
    if not np.all(np.isfinite(values)):
        raise VimuError(f"line {line}: NaN or inf", source=source, field=field)
    return values


def read_camera_txt(path: str | PathLike) -> DsoCalibration:
    """Read a DSO ``camera.txt``.

    Line 1: ``Pinhole fx fy cx cy 0``, ``RadTan fx fy cx cy k1 k2 p1 p2``, ``EquiDistant fx fy cx cy
    k1 k2 k3 k4``, ``KannalaBrandt ...`` (the same model), ``FOV fx fy cx cy ω``; without a name, 5
    numbers are FOV and 8 RadTan (DSO's legacy forms). Line 2: input ``width height``. Lines 3-4
    (output rectification) are DSO's business and not read. With ``cx < 1`` and ``cy < 1`` the
    intrinsics are relative to the image size: ``fx·w``, ``cx·w − 0.5`` (DSO's conversion).
    """
    path = Path(path)
    if not path.is_file():
        raise VimuError("file not found", source=path)
    lines = [(i, ln.split()) for i, ln in enumerate(path.read_text().splitlines(), start=1) if ln.strip()]
    if len(lines) < 2:
        raise VimuError(
            "expected a model line ('Pinhole|RadTan|EquiDistant|FOV fx fy cx cy ...') and 'width height'",
            source=path,
            field="model",
        )
    (n1, first), (n2, size) = lines[0], lines[1]
    if re.fullmatch(r"[A-Za-z]+", first[0]):
        model = first[0].lower()
        if model not in _DSO_MODELS:
            raise VimuError(
                f"line {n1}: unknown camera model {first[0]!r} (Pinhole, RadTan, EquiDistant, "
                "KannalaBrandt, FOV)",
                source=path,
                field="model",
            )
        params = first[1:]
    else:
        params = first
        model = {5: "fov", 8: "radtan"}.get(len(params), "")
        if not model:
            raise VimuError(
                f"line {n1}: {len(params)} numbers without a model name (expected 5 for FOV, 8 for RadTan)",
                source=path,
                field="model",
            )
    expected = _DSO_MODELS[model]
    if len(params) != expected:
        raise VimuError(
            f"line {n1}: {first[0]} takes {expected} parameters, got {len(params)}",
            source=path,
            field="model",
        )
    values = _floats(params, source=path, field="model", line=n1)
    if len(size) != 2 or not all(t.isdigit() and int(t) > 0 for t in size):
        raise VimuError(
            f"line {n2}: expected 'width height' in px, got {' '.join(size)!r}",
            source=path,
            field="resolution",
        )
    width, height = int(size[0]), int(size[1])
    fx, fy, cx, cy = values[:4]
    if cx < 1 and cy < 1:
        fx, fy, cx, cy = fx * width, fy * height, cx * width - 0.5, cy * height - 0.5
    if fx <= 0 or fy <= 0:
        raise VimuError(
            f"line {n1}: focal lengths must be positive, got {fx}, {fy}", source=path, field="model"
        )
    if model == "kannalabrandt":
        model = "equidistant"
    if model == "pinhole" and values[4] != 0:
        raise VimuError(
            f"line {n1}: Pinhole's fifth parameter must be 0, got {values[4]}", source=path, field="model"
        )
    coeffs = () if model == "pinhole" else tuple(values[4:])
    return DsoCalibration(model, fx, fy, cx, cy, coeffs, width, height)


def camera_txt(model: CameraModel) -> str:
    """DSO ``camera.txt`` text for ``model`` (absolute pixel intrinsics, round-trip exact floats)."""
    k = [repr(float(v)) for v in (model.fx, model.fy, model.cx, model.cy)]
    coeffs = list(model.distortion)
    if model.distortion_model == "none":
        line, out = f"Pinhole {' '.join(k)} 0", "none"
    elif model.distortion_model == "radtan":
        if len(coeffs) == 5 and coeffs[4] == 0.0:
            coeffs = coeffs[:4]
        if len(coeffs) != 4:
            raise VimuError(
                "DSO's RadTan takes k1 k2 p1 p2; this camera has a non-zero k3",
                source="camera",
                field="distortion",
            )
        line, out = f"RadTan {' '.join(k)} {' '.join(repr(float(c)) for c in coeffs)}", "crop"
    else:
        line, out = f"EquiDistant {' '.join(k)} {' '.join(repr(float(c)) for c in coeffs)}", "crop"
    size = f"{int(model.width)} {int(model.height)}"
    return f"{line}\n{size}\n{out}\n{size}\n"


def _rows(path: Path, what: str) -> tuple[list[int], list[list[str]]]:
    """Non-comment lines split on whitespace or commas, with their line numbers."""
    numbers, rows = [], []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if line:
            numbers.append(number)
            rows.append(line.split())
    if not rows:
        raise VimuError(f"no {what} (empty or only comments)", source=path)
    return numbers, rows


def _int_column(cells: np.ndarray, numbers: list[int], *, source, field: str) -> np.ndarray:
    ok = np.char.isdigit(np.char.lstrip(cells, "-"))
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise VimuError(f"line {numbers[i]}: {cells[i]!r} is not an integer", source=source, field=field)
    return cells.astype(np.int64)


@dataclass(frozen=True)
class FrameTimes:
    """A ``times.txt``: the key naming each image (ns or frame id), stamps and exposures.

    keys: (n,) int64, the file-name stems; t_ns: (n,) int64 ns; exposure_ms: (n,) ms or None;
    lines: (n,) line numbers in the file.
    """

    keys: np.ndarray
    t_ns: np.ndarray
    exposure_ms: np.ndarray | None
    lines: np.ndarray


def read_times(path: str | PathLike) -> FrameTimes:
    """``ns s [exposure ms]`` (TUM-VI) or ``id s [exposure ms]`` (DSO) per line."""
    path = Path(path)
    if not path.is_file():
        raise VimuError(
            "file not found (expected one line 'ns seconds [exposure_ms]' per image)", source=path
        )
    numbers, rows = _rows(path, "frames")
    widths = np.array([len(r) for r in rows])
    if np.any((widths < 2) | (widths > 3)) or len(set(widths.tolist())) > 1:
        i = int(np.flatnonzero((widths < 2) | (widths > 3) | (widths != widths[0]))[0])
        raise VimuError(
            f"line {numbers[i]}: {widths[i]} columns, expected 2 or 3 (ns s [exposure_ms]) on all lines",
            source=path,
            field="columns",
        )
    cells = np.array(rows, dtype=str)
    keys = _int_column(cells[:, 0], numbers, source=path, field="timestamp")
    seconds = decimal_seconds_to_ns(cells[:, 1], source=path, lines=np.asarray(numbers))
    # TUM-VI: the first column is the stamp in ns (equal to the seconds); DSO: a frame id.
    t_ns = keys if np.all(np.abs(keys - seconds) < 1_000_000) else seconds
    step = np.diff(t_ns)
    if np.any(step <= 0):
        i = int(np.flatnonzero(step <= 0)[0])
        raise VimuError(
            f"line {numbers[i + 1]}: stamps not strictly increasing", source=path, field="timestamp"
        )
    exposure = None
    if cells.shape[1] == 3:
        exposure = np.array(
            [
                _floats([c], source=path, field="exposure_ms", line=n)[0]
                for c, n in zip(cells[:, 2], numbers, strict=True)
            ]
        )
    return FrameTimes(keys, t_ns, exposure, np.asarray(numbers))


def read_imu_txt(path: str | PathLike, *, name: str = BODY_IMU) -> tuple[ImuSamples, dict]:
    """``imu.txt`` → cleaned ``ImuSamples`` and the repairs made (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise VimuError("file not found", source=path)
    numbers, rows = _rows(path, "samples")
    widths = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    if np.any(widths != 7):
        i = int(np.flatnonzero(widths != 7)[0])
        raise VimuError(
            f"line {numbers[i]}: {widths[i]} columns, expected 7 (ns wx wy wz ax ay az)",
            source=path,
            field="columns",
        )
    cells = np.array(rows, dtype=str)
    t = _int_column(cells[:, 0], numbers, source=path, field="t")
    try:
        values = cells[:, 1:].astype(float)
    except ValueError:
        for k in range(1, 7):
            for i, v in enumerate(cells[:, k]):
                try:
                    float(v)
                except ValueError:
                    raise VimuError(
                        f"line {numbers[i]}: {v!r} is not a number", source=path, field=_IMU_FIELDS[k]
                    ) from None
        raise
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise VimuError(f"line {numbers[r]}: NaN or inf", source=path, field=_IMU_FIELDS[c + 1])
    report = clean_stamps(t, source=str(path))
    idx = report.index
    ts, vs = t[idx], values[idx]
    repairs: dict = {}
    if len(idx) > 2:
        period = float(np.median(np.diff(ts)))
        step = np.diff(ts)
        repeated = (step < REPEAT_FRACTION * period) & np.all(vs[1:] == vs[:-1], axis=1)
        if repeated.any():
            keep = np.ones(len(idx), dtype=bool)
            keep[1:] = ~repeated
            repairs = {
                "repeated_samples_dropped": int(repeated.sum()),
                "largest_repeat_gap_ns": int(step[repeated].max()),
            }
            warnings.warn(
                f"{path}: {repairs['repeated_samples_dropped']} samples repeated the previous one within "
                f"{repairs['largest_repeat_gap_ns'] / 1e3:.1f} µs and were dropped",
                RepeatedSampleWarning,
                stacklevel=2,
            )
            idx = idx[keep]
            report = dataclasses.replace(
                report, index=idx, n_duplicates=report.n_duplicates + repairs["repeated_samples_dropped"]
            )
    samples = ImuSamples(t[idx], values[idx, :3], values[idx, 3:], frame=name, name=name, cleaning=report)
    return samples, repairs


def dso_root(path: str | PathLike) -> Path:
    """The folder holding the layout: ``path`` itself, or its ``dso`` sub-folder (TUM-VI)."""
    path = Path(path)
    if not path.is_dir():
        raise VimuError("folder not found", source=path)
    if not (path / IMU_FILE).is_file() and (path / "dso").is_dir():
        return path / "dso"
    return path


def looks_like_dso(path: str | PathLike) -> bool:
    """Whether ``path`` holds this layout (an ``imu.txt`` or a ``camK/times.txt``)."""
    path = Path(path)
    if not path.is_dir():
        return False
    root = path / "dso" if (path / "dso").is_dir() and not (path / IMU_FILE).is_file() else path
    return (root / IMU_FILE).is_file() or any(root.glob("cam*/times.txt"))


def _images(folder: Path, times: FrameTimes, times_path: Path) -> list[Path]:
    """The image file of every ``times.txt`` line; every image must be listed."""
    if not folder.is_dir():
        raise VimuError("no images folder next to times.txt", source=folder)
    files = {}
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        if not p.stem.isdigit():
            raise VimuError("image name is not a stamp in ns or a frame number", source=p, field="images")
        files[int(p.stem)] = p
    missing = [i for i, k in enumerate(times.keys.tolist()) if k not in files]
    if missing:
        i = missing[0]
        raise VimuError(
            f"line {times.lines[i]}: no image {times.keys[i]}.png or .jpg in {folder.name}/ "
            f"({len(missing)} of {len(times.keys)} listed frames missing)",
            source=times_path,
            field="timestamp",
        )
    unlisted = sorted(set(files) - set(times.keys.tolist()))
    if unlisted:
        raise VimuError(
            f"{len(unlisted)} image(s) have no line in times.txt, first {files[unlisted[0]].name}",
            source=folder,
            field="times.txt",
        )
    return [files[k] for k in times.keys.tolist()]


def _camchain(root: Path) -> tuple[Path | None, dict[str, CamchainEntry]]:
    for name in CAMCHAINS:
        if (root / name).is_file():
            return root / name, read_camchain(root / name)
    return None, {}


def _imu_calibration(root: Path) -> ImuCalibration:
    path = root / IMU_CONFIG
    if not path.is_file():
        return ImuCalibration(BODY_IMU, np.eye(3), np.zeros(3))
    doc = read_yaml_mapping(path, "Kalibr IMU keys (accelerometer_noise_density, ...)")
    entry = doc.get(BODY_IMU, doc)  # a one-IMU chain or Kalibr's flat imu.yaml
    return parse_imu_entry(BODY_IMU, entry, source=path)


def _read_camera(
    folder: Path, calib: ImuCalibration, chain: dict[str, CamchainEntry], chain_path: Path | None,
    *, require_intrinsics: bool,
) -> tuple[CameraStream, np.ndarray | None]:  # fmt: skip
    times_path = folder / "times.txt"
    times = read_times(times_path)
    paths = _images(folder / "images", times, times_path)
    entry = chain.get(folder.name)
    rate = float(1e9 / np.median(np.diff(times.t_ns))) if len(times.t_ns) > 1 else None
    if entry is not None:
        # T_body_cam = T_body_imu ∘ T_imu_cam (identity T_body_imu unless imu_config says otherwise).
        R_body_cam = calib.R_body_imu @ entry.model.R_body_cam
        p_body_cam = calib.R_body_imu @ entry.model.p_body_cam + calib.p_body_imu
        offset = entry.offset_cam_imu_s
    else:
        R_body_cam, p_body_cam, offset = np.eye(3), np.zeros(3), 0.0
    txt = folder / "camera.txt"
    model = None
    if txt.is_file():
        dso = read_camera_txt(txt)
        if dso.model == "fov" and entry is not None:
            model = dataclasses.replace(entry.model, R_body_cam=R_body_cam, p_body_cam=p_body_cam)
        else:
            model = dso.camera_model(R_body_cam, p_body_cam, rate, source=txt)
    elif entry is not None:
        model = dataclasses.replace(entry.model, R_body_cam=R_body_cam, p_body_cam=p_body_cam)
    elif require_intrinsics:
        raise VimuError(
            f"no camera.txt and no {folder.name} entry in a camchain.yaml: no intrinsics",
            source=txt,
            field="intrinsics",
        )
    if model is not None and entry is None and (folder.parent / IMU_FILE).is_file():
        raise VimuError(
            f"{folder.name}: no camchain.yaml entry, so the camera's pose relative to the IMU is unknown",
            source=chain_path or folder.parent / CAMCHAINS[0],
            field=f"{folder.name}.T_cam_imu",
        )
    stream = CameraStream(folder.name, times.t_ns, PngFolderLoader(paths), model, time_offset_s=offset)
    return stream, times.exposure_ms


def read_dso(root: str | PathLike, *, require_intrinsics: bool = True) -> Sequence:
    """Read the layout in the module docstring into a ``Sequence`` (IMU ``imu0`` = body)."""
    root = dso_root(root)
    seq = Sequence(metadata={"reader": "dso", "source": str(root)})
    meta_path = root / META
    meta = dict(read_yaml_mapping(meta_path, "vimu keys")) if meta_path.is_file() else {}
    if isinstance(meta.get("metadata"), dict):
        seq.metadata.update({k: v for k, v in meta["metadata"].items() if k not in seq.metadata})
    calib = _imu_calibration(root)
    chain_path, chain = _camchain(root)
    if (root / IMU_FILE).is_file():
        samples, repairs = read_imu_txt(root / IMU_FILE)
        seq.imus[BODY_IMU], seq.calibrations[BODY_IMU] = samples, calib
        seq.metadata["cleaning"] = {BODY_IMU: samples.cleaning.describe()}
        if repairs:
            seq.metadata["repairs"] = {IMU_FILE: repairs}
    folders = sorted(
        (p for p in root.iterdir() if p.is_dir() and _CAMERA_FOLDER.fullmatch(p.name)),
        key=lambda p: int(p.name[3:]),
    )
    exposures = {}
    for folder in folders:
        if not (folder / "times.txt").is_file():
            raise VimuError(
                "camera folder has no times.txt (expected one line 'ns seconds [exposure_ms]' per image)",
                source=folder / "times.txt",
                field="times.txt",
            )
        cam, exposure = _read_camera(folder, calib, chain, chain_path, require_intrinsics=require_intrinsics)
        seq.cameras[folder.name] = cam
        if exposure is not None:
            exposures[folder.name] = exposure.tolist()
    if exposures:
        seq.metadata["exposure_ms"] = exposures
    world, body = str(meta.get("world_frame", "world")), str(meta.get("body_frame", "body"))
    if (root / GT_CSV).is_file():
        seq.ground_truth = read_euroc_groundtruth(root / GT_CSV, world=world, body=body)
    else:
        tum = next((root / n for n in GT_TUMS if (root / n).is_file()), None)
        if tum is not None:
            seq.ground_truth = read_tum(tum, world=world, body=body)
    if not seq.imus and not seq.cameras:
        raise VimuError(
            f"no {IMU_FILE} and no camK/times.txt (the TUM-VI/DSO layout)", source=root, field=IMU_FILE
        )
    return seq


def _body_imu(seq: Sequence, imu: str | None) -> str:
    if imu is not None:
        if imu not in seq.imus:
            raise VimuError(f"no IMU {imu!r}; the sequence has {', '.join(seq.imus) or 'none'}", field="imu")
        return imu
    if BODY_IMU in seq.imus:
        return BODY_IMU
    if len(seq.imus) == 1:
        return next(iter(seq.imus))
    raise VimuError(f"the layout holds one IMU; choose one of {', '.join(seq.imus)}", field="imu")


def _write_imu_txt(path: Path, samples: ImuSamples) -> None:
    cols = [samples.t_ns.astype(str)] + [
        np.asarray(v, float).astype(str) for v in (*samples.gyro.T, *samples.accel.T)
    ]
    rows = [" ".join(r) for r in np.stack(cols, axis=1)] if len(samples) else []
    path.write_text(
        "# timestamp[ns] w.x[rad/s] w.y[rad/s] w.z[rad/s] a.x[m/s^2] a.y[m/s^2] a.z[m/s^2]\n"
        + "".join(r + "\n" for r in rows)
    )


def _write_gt_csv(path: Path, gt: PoseTrajectory) -> None:
    values = np.hstack([gt.p_world_body, gt.q_world_body_xyzw[:, [3, 0, 1, 2]]])
    cols = [gt.t_ns.astype(str)] + [values[:, k].astype(str) for k in range(7)]
    path.write_text(
        "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n"
        + "".join(",".join(r) + "\n" for r in np.stack(cols, axis=1))
    )


def _to_bgr(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 and image.shape[2] == 3 else image


def write_dso(
    sequence: Sequence,
    out_dir: str | PathLike,
    *,
    imu: str | None = None,
    image_format: str = "png",
    progress: bool = True,
) -> Path:
    """Write ``sequence`` in the layout of the module docstring; returns ``out_dir``.

    The layout has one IMU, which becomes the body: ``imu`` (default ``imu0``, or the only one).
    Its stamps are moved onto the body clock (its ``time_offset_s`` added); camera extrinsics and
    the ground truth are re-expressed in its frame (``T_imu_cam = T_imu_body ∘ T_body_cam``,
    ``T_world_imu = T_world_body ∘ T_body_imu``), so reading back gives a sequence whose body is
    that IMU. Its Kalibr model (noise, rate, intrinsics) goes to ``imu_config.yaml``. Images are
    written losslessly as PNG unless ``image_format="jpg"``. Refuses a non-empty ``out_dir``.
    """
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise VimuError("output folder exists and is not empty; choose a new one", source=out)
    if image_format not in ("png", "jpg"):
        raise VimuError(f"expected png or jpg, got {image_format!r}", field="image_format")
    out.mkdir(parents=True, exist_ok=True)
    name = _body_imu(sequence, imu) if sequence.imus else None
    calib = sequence.calibrations.get(name) if name else None
    if calib is None:
        calib = ImuCalibration(name or BODY_IMU, np.eye(3), np.zeros(3))
    R_imu_body, p_body_imu = calib.R_imu_body, calib.p_body_imu
    if name is not None:
        samples = sequence.imus[name]
        shift = np.int64(round(calib.time_offset_s * 1e9))
        _write_imu_txt(out / IMU_FILE, dataclasses.replace(samples, t_ns=samples.t_ns + shift))
        body = dataclasses.replace(
            calib, name=BODY_IMU, R_imu_body=np.eye(3), p_body_imu=np.zeros(3), time_offset_s=0.0
        )
        entry = imu_entry(body)
        del entry["T_i_b"]  # this IMU is the body
        (out / IMU_CONFIG).write_text(
            f"# Kalibr IMU model of {name} (written by vimu; the body frame is this IMU)\n"
            + yaml.safe_dump(entry, sort_keys=False, default_flow_style=None)
        )
    chain = {}
    exposures = sequence.metadata.get("exposure_ms") or {}
    for cam_name, cam in sequence.cameras.items():
        if cam.model is None:
            raise VimuError("camera has no intrinsics to write to camera.txt", source=cam_name, field="model")
        folder = out / cam_name
        (folder / "images").mkdir(parents=True)
        for i in tqdm(range(len(cam)), desc=f"writing {cam_name}", unit="frame", disable=not progress):
            image = cam.image(i)
            target = folder / "images" / f"{cam.t_ns[i]}.{image_format}"
            if not cv2.imwrite(str(target), _to_bgr(image)):
                raise VimuError(f"cannot write frame {i} (shape {image.shape}, {image.dtype})", source=target)
        exposure = exposures.get(cam_name)
        if exposure is not None and len(exposure) != len(cam):
            exposure = None
        stamps = ns_to_decimal_seconds(cam.t_ns)
        lines = [
            f"{t} {s}" + (f" {float(exposure[i])!r}" if exposure is not None else "")
            for i, (t, s) in enumerate(zip(cam.t_ns.tolist(), stamps, strict=True))
        ]
        header = "# timestamp[ns] timestamp[s]" + (" exposure_time[ms]" if exposure is not None else "")
        (folder / "times.txt").write_text(header + "\n" + "\n".join(lines) + "\n")
        m = cam.model
        R_imu_cam = R_imu_body @ m.R_body_cam
        p_imu_cam = R_imu_body @ (m.p_body_cam - p_body_imu)
        in_imu = dataclasses.replace(m, R_body_cam=R_imu_cam, p_body_cam=p_imu_cam)
        (folder / "camera.txt").write_text(camera_txt(in_imu))
        chain[cam_name] = CamchainEntry(cam_name, in_imu, cam.time_offset_s, cam.topic)
    if chain:
        write_camchain(out / CAMCHAINS[0], chain)
    gt = sequence.ground_truth
    meta: dict = {"comment": "vimu sequence in the TUM-VI/DSO layout"}
    if gt is not None:
        identity = np.allclose(R_imu_body, np.eye(3), atol=0) and not np.any(p_body_imu)
        gt_imu = gt if identity else gt.then(R_imu_body.T, p_body_imu, name or BODY_IMU)
        _write_gt_csv(out / GT_CSV, gt_imu)
        meta.update({"world_frame": gt_imu.world, "body_frame": gt_imu.body})

    meta["metadata"] = _yaml_safe({k: v for k, v in sequence.metadata.items() if k != "exposure_ms"})
    (out / META).write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
    return out
