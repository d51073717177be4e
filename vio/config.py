"""Run configuration: a YAML mapping, defaults filled in, ``--set key=value`` overrides.

Schema (every key but ``dataset.path`` and ``imu_source`` has a default)::

    name: virtual5                      # optional label for reports
    dataset:
      path: /data/hallway               # folder (asl, magpie) or bag file
      format: auto                      # auto (detected) | asl | magpie | dso | bag
      camera: cam0                      # camera stream to use (ignored without images)
      imu_chain: null                   # Kalibr IMU chain (default: kalibr_imu_chain.yaml in or beside it)
    imu_source:
      virtual: [imu1, imu2, imu3, imu4, imu5]   # or  single: imu3  (vimu.vio.imu_source registry;
                                                # virtual: {imus: [...], reference, weighted, rank_tol})
    noise: allan                        # allan | calibration | preset:NAME | file:IMU.yaml
    init:
      window_s: 1.0                     # stationary window before the first keyframe
      align_window_s: 2.0               # frames a moving start's visual-inertial alignment uses (null: none)
    run:
      start_s: 0.0                      # skip this much of the recording
      duration_s: null                  # process at most this much (null: all)
      max_keyframe_interval_s: 0.5      # IMU-only keyframe when the camera gives none
      reinitialize: true                # rebuild the visual part when the camera stops constraining
      skip_bad_frames: false            # drop camera frames that cannot be decoded (counted in run.json)
    frontend: {...}                     # vimu.vio.frontend.FrontEndParams fields
    backend: {...}                      # vimu.vio.backend.BackendParams fields

``config.resolved.yaml`` in a run folder is this mapping after defaults and overrides.
"""

from __future__ import annotations

import copy
import dataclasses
import re
from os import PathLike
from pathlib import Path
from typing import Any

import yaml

from vimu.core.errors import VimuError
from vimu.core.yamlfile import read_yaml_mapping
from vimu.vio.backend import BackendParams
from vimu.vio.frontend import FrontEndParams
from vimu.vio.imu_source import SourceSpec, parse_noise, parse_source
from vimu.vio.initializer import ReinitPolicy

FORMATS = ("auto", "asl", "magpie", "dso", "bag")

DEFAULTS: dict[str, Any] = {
    "name": None,
    "dataset": {"path": None, "format": "auto", "camera": "cam0", "imu_chain": None},
    "imu_source": None,
    "noise": "allan",
    "init": {"window_s": 1.0, "align_window_s": 2.0},
    "run": {
        "start_s": 0.0,
        "duration_s": None,
        "max_keyframe_interval_s": 0.5,
        "reinitialize": True,
        "skip_bad_frames": False,
    },
    # At most 4 keyframes/s: the front end's own default (every 10 px of parallax) gives ~7/s
    # on the hallway, which doubles the back end's cost for no measurable accuracy (docs/vio.md).
    "frontend": {"kf_min_interval_s": 0.25},
    "backend": {},
}


_SECTIONS = ("dataset", "init", "run")  # fixed keys
_PARAMS = ("frontend", "backend")  # keys checked against the parameter dataclasses


def _assign(config: dict, path: list[str], value: Any, source: str) -> None:
    key = ".".join(path)
    top = path[0]
    if top not in DEFAULTS:
        raise VimuError(f"unknown key (expected one of {', '.join(DEFAULTS)})", source=source, field=key)
    if len(path) == 1:
        if top in _SECTIONS + _PARAMS:
            if value is None and top in _PARAMS:
                value = {}
            if top in _PARAMS:
                config[top] = dict(DEFAULTS[top])
            if not isinstance(value, dict):
                raise VimuError("expected a mapping", source=source, field=key)
            for k, v in value.items():
                _assign(config, [top, str(k)], v, source)
            return
        config[top] = value
        return
    if len(path) != 2 or top not in _SECTIONS + _PARAMS:
        raise VimuError("no such setting", source=source, field=key)
    if top in _SECTIONS and path[1] not in DEFAULTS[top]:
        raise VimuError(f"unknown key (expected one of {', '.join(DEFAULTS[top])})", source=source, field=key)
    config[top][path[1]] = value


def _set(config: dict, assignment: str) -> None:
    """Apply one ``key.sub=value`` override; the value is parsed as YAML (numbers, lists, ...)."""
    key, sep, text = assignment.partition("=")
    if not sep or not key:
        raise VimuError(f"expected key=value, got {assignment!r}", source="--set")
    _assign(config, key.strip().split("."), yaml.safe_load(text) if text else None, "--set")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """The validated configuration; ``resolved`` is the mapping written back to YAML."""

    resolved: dict
    dataset_path: Path
    dataset_format: str
    camera: str
    imu_chain: Path | None
    source: SourceSpec  # the parsed imu_source: entry
    noise: str
    init_window_s: float
    align_window_s: float | None
    start_s: float
    duration_s: float | None
    max_keyframe_interval_s: float
    reinitialize: bool
    frontend: FrontEndParams
    backend: BackendParams
    skip_bad_frames: bool = False

    def vio_kwargs(self) -> dict:
        """The keyword arguments of :func:`vimu.vio.pipeline.run_vio` this configuration sets."""
        return {
            "frontend": self.frontend,
            "backend": self.backend,
            "init_window_s": self.init_window_s,
            "align_window_s": self.align_window_s,
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "max_keyframe_interval_s": self.max_keyframe_interval_s,
            "reinit": ReinitPolicy() if self.reinitialize else None,
        }

    @property
    def label(self) -> str:
        if self.resolved.get("name"):
            return str(self.resolved["name"])
        return self.source.label


_NUMBER = re.compile(r"(float|int)( \| None)?")


def _check_types(cls, values: dict, source: str, section: str, overridden: frozenset[str]) -> None:
    """Numbers and booleans where the parameter dataclass declares them, before it compares them."""
    for f in dataclasses.fields(cls):
        if f.name not in values:
            continue
        value, key = values[f.name], f"{section}.{f.name}"
        where = "--set" if key in overridden else source
        kind = str(f.type)
        if kind == "bool" and not isinstance(value, bool):
            raise VimuError(f"expected true or false, got {value!r}", source=where, field=key)
        number = _NUMBER.fullmatch(kind)
        if number and not (value is None and number.group(2)):
            if isinstance(value, bool) or not isinstance(value, int | float):
                example = (
                    f" (e.g. {key}={f.default}, the default)" if isinstance(f.default, int | float) else ""
                )
                raise VimuError(f"expected a number, got {value!r}{example}", source=where, field=key)


def _params(cls, values: dict, source: str, section: str, overridden: frozenset[str] = frozenset()):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise VimuError(
            f"unknown parameter(s) {', '.join(unknown)}", source=source, field=f"{section}.{unknown[0]}"
        )
    _check_types(cls, values, source, section, overridden)
    try:
        return cls(**values)
    except (TypeError, ValueError) as err:
        raise VimuError(str(err), source=source, field=section) from err


def resolve(raw: dict, overrides: list[str] | tuple[str, ...] = (), source: str = "config") -> RunConfig:
    """Defaults ← ``raw`` ← ``overrides``; validate and build the typed configuration."""
    if not isinstance(raw, dict):
        raise VimuError("expected a YAML mapping at the top level", source=source)
    config = copy.deepcopy(DEFAULTS)
    for key, value in raw.items():
        _assign(config, [str(key)], value, source)
    for assignment in overrides:
        _set(config, assignment)
    overridden = frozenset(a.partition("=")[0].strip() for a in overrides)
    ds = config["dataset"]
    if not ds.get("path"):
        raise VimuError("missing (the dataset folder or bag)", source=source, field="dataset.path")
    if ds.get("format") not in FORMATS:
        raise VimuError(f"expected one of {', '.join(FORMATS)}", source=source, field="dataset.format")
    imu_source = parse_source(config["imu_source"], source)
    config["imu_source"] = imu_source.to_config()
    parse_noise(str(config["noise"]))
    run = config["run"]
    path = Path(ds["path"]).expanduser()
    return RunConfig(
        resolved=config,
        dataset_path=path,
        dataset_format=ds["format"],
        camera=str(ds.get("camera") or "cam0"),
        imu_chain=None if not ds.get("imu_chain") else Path(ds["imu_chain"]).expanduser(),
        source=imu_source,
        noise=str(config["noise"]),
        init_window_s=float(config["init"]["window_s"]),
        align_window_s=None
        if config["init"].get("align_window_s") is None
        else float(config["init"]["align_window_s"]),
        start_s=float(run.get("start_s") or 0.0),
        duration_s=None if run.get("duration_s") is None else float(run["duration_s"]),
        max_keyframe_interval_s=float(run.get("max_keyframe_interval_s") or 0.5),
        reinitialize=bool(run.get("reinitialize", True)),
        frontend=_params(FrontEndParams, config["frontend"] or {}, source, "frontend", overridden),
        backend=_params(BackendParams, config["backend"] or {}, source, "backend", overridden),
        skip_bad_frames=bool(run.get("skip_bad_frames", False)),
    )


def load(path: str | PathLike, overrides: list[str] | tuple[str, ...] = ()) -> RunConfig:
    """Read a YAML run configuration (relative dataset paths are relative to the file)."""
    path = Path(path)
    raw = dict(read_yaml_mapping(path, "run settings (dataset:, imu_source:, ...)"))
    if isinstance(raw.get("dataset"), dict) and raw["dataset"].get("path"):
        p = Path(str(raw["dataset"]["path"])).expanduser()
        if not p.is_absolute():
            raw["dataset"]["path"] = str((path.parent / p).resolve())
        noise = str(raw.get("noise", ""))
        if noise.startswith("file:") and not Path(noise[5:]).expanduser().is_absolute():
            raw["noise"] = "file:" + str((path.parent / noise[5:]).resolve())
        chain = raw["dataset"].get("imu_chain")
        if chain and not Path(str(chain)).expanduser().is_absolute():
            raw["dataset"]["imu_chain"] = str((path.parent / str(chain)).resolve())
    return resolve(raw, overrides, source=str(path))


def dump(config: RunConfig, path: str | PathLike) -> Path:
    path = Path(path)
    resolved = copy.deepcopy(config.resolved)
    resolved["frontend"] = dataclasses.asdict(config.frontend)
    resolved["backend"] = dataclasses.asdict(config.backend)
    resolved["dataset"]["path"] = str(config.dataset_path)
    path.write_text(yaml.safe_dump(resolved, sort_keys=False))
    return path
