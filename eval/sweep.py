"""Evaluation sweeps: a base run configuration × axes, planned into content-addressed runs.

A sweep file (YAML, docs/sweep.md)::

    name: imu-sources
    base: {noise: calibration, run: {duration_s: 20}}      # a run configuration (docs/vio.md)
    axes:
      dataset:                                            # paths, or synthetic presets with seeds
        - {synthetic: hallway, duration_s: 20, seeds: [0, 1, 2]}
        - {path: ../data/talbot_ugv_1, format: magpie, name: talbot}
      imu_source:                                         # explicit, or generated
        - {single: imu3}
        - {generate: {imus: [imu1, imu2, imu3], singles: true, subsets: [2], all: true}}
      noise: [calibration, "preset:mems"]
      perturb: [null, {camera_blackout: {start_s: 10, duration_s: 2}}]
      backend.lag_s: [2.0, 3.0]                           # any `vimu run --set` key
    zip: [[noise, backend.lag_s]]                         # these axes pair up; the rest multiply
    eval: {align: posyaw, rpe_deltas_m: [1, 5, 10], max_diff_s: 0.01}
    timeout_s: 3600                                       # per run
    memory_limit: 4GiB                                    # address space of each run's process

:func:`plan` expands it into :class:`PlannedRun` s. A run's id (its folder name) is a hash of
its resolved configuration (the dataset path replaced by the dataset's fingerprint), the
perturbation, the evaluation settings and the vimu version, so an unchanged run is found
again and skipped (:mod:`vimu.eval.sweep_engine` executes them). The run configuration is
validated by a ``resolve`` callable the caller passes in (the run-configuration module sits
above this layer): ``resolve(raw, overrides, source) -> (resolved mapping, IMU-source label,
number of IMUs)``, raising :class:`VimuError`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from vimu.core.errors import VimuError
from vimu.core.version import __version__
from vimu.core.yamlfile import read_yaml_mapping

TOP_KEYS = ("name", "base", "axes", "zip", "eval", "timeout_s", "memory_limit")
FIXED_AXES = ("dataset", "imu_source", "noise", "perturb")
DATASET_RUN_KEYS = ("path", "format", "camera", "imu_chain")
GENERATE_KEYS = ("imus", "singles", "subsets", "prefixes", "all")
PERTURB_KEYS = ("name", "camera_blackout", "imu_fault", "calibration_error", "process_exit")
EVAL_DEFAULTS: dict[str, Any] = {"align": "posyaw", "rpe_deltas_m": [1.0, 5.0, 10.0], "max_diff_s": 0.01}
ALIGNMENTS = ("se3", "sim3", "posyaw", "none")
DEFAULT_TIMEOUT_S = 3600.0
DEFAULT_MEMORY = "4GiB"

Resolver = Callable[[dict, list[str], str], tuple[dict, str, int]]


def _no_unknown(mapping: dict, allowed: set, message: str, source: str, where: str | None) -> None:
    """A VimuError naming the first key of ``mapping`` not in ``allowed`` (under ``where``)."""
    unknown = sorted(set(mapping) - allowed)
    if unknown:
        raise VimuError(
            message, source=source, field=unknown[0] if where is None else f"{where}.{unknown[0]}"
        )


def stable_hash(obj: Any, n: int = 16) -> str:
    """Hex digest (first ``n`` characters) of the canonical JSON of ``obj``."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def parse_bytes(text: str | int | float, source: str, key: str) -> int:
    """``4GiB``, ``512MB``, ``2e9`` -> bytes."""
    if isinstance(text, int | float) and not isinstance(text, bool):
        return int(text)
    m = re.fullmatch(r"\s*([0-9.]+(?:e[0-9]+)?)\s*([kmgt]?i?b?)\s*", str(text), re.IGNORECASE)
    if not m:
        raise VimuError(f"expected a size such as 4GiB or 500MB, got {text!r}", source=source, field=key)
    unit = m[2].lower().rstrip("b")
    scale = {"": 1, "k": 1e3, "m": 1e6, "g": 1e9, "t": 1e12, "ki": 2**10, "mi": 2**20, "gi": 2**30}
    scale["ti"] = 2**40
    if unit not in scale:
        raise VimuError(f"unknown size unit in {text!r}", source=source, field=key)
    return int(float(m[1]) * scale[unit])


@dataclass(frozen=True)
class Dataset:
    """One value of the ``dataset`` axis.

    name: label in reports (the seed is separate); seed: the synthetic seed (or the seed a
    path dataset was made with), None if none; run_keys: what goes into the run config's
    ``dataset:`` section (``path`` filled in); synthetic: ``SynthConfig`` fields when vimu
    generates it (into the sweep's cache); fingerprint: content identity of the data.
    """

    name: str
    seed: int | None
    run_keys: dict
    fingerprint: str
    synthetic: dict | None = None

    @property
    def path(self) -> Path:
        return Path(self.run_keys["path"])


@dataclass(frozen=True)
class PlannedRun:
    """One run of the sweep: ``run_id`` (folder name), its axis values and everything it needs.

    axes: axis name -> display value (``dataset``, ``imu_source``, ``noise``, ``perturb`` and
    each ``--set`` key); config: the resolved run configuration (dataset path included);
    perturb: the perturbation mapping (empty: none); n_imus: IMUs the source fuses.
    """

    run_id: str
    label: str
    axes: dict[str, str]
    seed: int | None
    n_imus: int
    config: dict
    perturb: dict
    dataset: Dataset

    @property
    def group(self) -> tuple[tuple[str, str], ...]:
        """The configuration this run is a seed of: every axis value but the seed."""
        return tuple(sorted(self.axes.items()))


@dataclass
class SweepPlan:
    name: str
    source: str
    runs: list[PlannedRun]
    eval: dict
    timeout_s: float
    memory_limit_bytes: int
    set_axes: list[str] = field(default_factory=list)

    @property
    def synthetic(self) -> dict[str, Dataset]:
        """Synthetic datasets by fingerprint (each generated once)."""
        return {r.dataset.fingerprint: r.dataset for r in self.runs if r.dataset.synthetic is not None}


def _fingerprint_path(path: Path, extra: list[Path]) -> str:
    """Names, sizes and modification times of every file of a dataset (and its calibration files).

    Cheap on a folder of thousands of images, and it changes whenever a file is rewritten."""
    entries = []
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for p in [*files, *extra]:
        st = p.stat()
        rel = p.relative_to(path) if p.is_relative_to(path) and p != path else Path(p.name)
        entries.append((str(rel), st.st_size, st.st_mtime_ns))
    return stable_hash(entries, 24)


def _synth_fields() -> dict[str, Any]:
    from vimu.datasets.synth.sequence import SynthConfig

    return {f.name: f.default for f in dataclasses.fields(SynthConfig)}


def synthetic_config(values: dict):
    from vimu.datasets.synth.sequence import SynthConfig

    return SynthConfig(**values)


def _datasets(items: list, source: str, base_dir: Path, cache: Path) -> list[Dataset]:
    out = []
    for i, item in enumerate(items):
        where = f"axes.dataset[{i}]"
        if isinstance(item, str):
            item = {"path": item}
        if not isinstance(item, dict):
            raise VimuError(
                "expected {path: ...} or {synthetic: PRESET, seeds: [...]}", source=source, field=where
            )
        item = dict(item)
        name = item.pop("name", None)
        if "synthetic" in item:
            fields = _synth_fields()
            synth = item.pop("synthetic")
            settings = dict(synth) if isinstance(synth, dict) else {"preset": synth}
            seeds = item.pop("seeds", None)
            if seeds is None:
                seeds = [item.pop("seed", settings.pop("seed", 0))]
            if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
                raise VimuError(
                    "expected a non-empty list of integer seeds", source=source, field=f"{where}.seeds"
                )
            run_keys = {k: item.pop(k) for k in ("camera",) if k in item}
            settings.update(item)
            _no_unknown(
                settings,
                set(fields) - {"seed"},
                f"unknown synthetic setting (expected one of {', '.join(fields)})",
                source,
                where,
            )
            for seed in seeds:
                values = {**{k: v for k, v in fields.items() if k != "t0_ns"}, **settings, "seed": int(seed)}
                try:
                    synthetic_config(values)
                except VimuError as err:
                    raise VimuError(err.message, source=source, field=f"{where}.{err.field}") from None
                except TypeError as err:
                    raise VimuError(str(err), source=source, field=where) from None
                fp = "synth-" + stable_hash({"synthetic": values, "vimu": __version__})
                label = name or f"{values['preset']}-{values['duration_s']:g}s"
                keys = {"path": str(cache / fp), "format": "asl", **run_keys}
                out.append(Dataset(str(label), int(seed), keys, fp, values))
            continue
        if "path" not in item:
            raise VimuError("expected 'path' or 'synthetic'", source=source, field=where)
        seed = item.pop("seed", None)
        _no_unknown(
            item,
            set(DATASET_RUN_KEYS),
            f"unknown dataset key (expected name, seed, {', '.join(DATASET_RUN_KEYS)} or synthetic)",
            source,
            where,
        )
        path = Path(str(item["path"])).expanduser()
        path = path if path.is_absolute() else (base_dir / path).resolve()
        if not path.exists():
            raise VimuError(f"dataset not found: {path}", source=source, field=f"{where}.path")
        item["path"] = str(path)
        extra = []
        if item.get("imu_chain"):
            chain = Path(str(item["imu_chain"])).expanduser()
            chain = chain if chain.is_absolute() else (base_dir / chain).resolve()
            item["imu_chain"] = str(chain)
            extra.append(chain)
        beside = path.parent / "kalibr_imu_chain.yaml"
        if beside.is_file() and not beside.is_relative_to(path):
            extra.append(beside)
        out.append(Dataset(str(name or path.name), seed, item, "data-" + _fingerprint_path(path, extra)))
    return out


def _one_source(imus: list[str]) -> dict:
    return {"single": imus[0]} if len(imus) == 1 else {"virtual": list(imus)}


def _sizes(value: Any, n: int, source: str, key: str) -> list[int]:
    sizes = value if isinstance(value, list) else [value]
    if not all(isinstance(k, int) and not isinstance(k, bool) for k in sizes):
        raise VimuError("expected integer sizes", source=source, field=key)
    for k in sizes:
        if not 1 <= k <= n:
            raise VimuError(
                f"size {k} is outside 1..{n} (the number of IMUs listed)", source=source, field=key
            )
    return sizes


def _imu_sources(items: list, source: str) -> list[dict]:
    out: list[dict] = []
    for i, item in enumerate(items):
        where = f"axes.imu_source[{i}]"
        if not isinstance(item, dict):
            raise VimuError(
                "expected {single: IMU}, {virtual: [...]} or {generate: {...}}", source=source, field=where
            )
        if "generate" not in item:
            out.append(item)  # checked by the run configuration
            continue
        gen = item["generate"]
        where += ".generate"
        if not isinstance(gen, dict):
            raise VimuError("expected a mapping", source=source, field=where)
        _no_unknown(
            gen,
            set(GENERATE_KEYS),
            f"unknown key (expected one of {', '.join(GENERATE_KEYS)})",
            source,
            where,
        )
        imus = gen.get("imus")
        if not isinstance(imus, list) or not imus or len(set(map(str, imus))) != len(imus):
            raise VimuError("expected a list of distinct IMU names", source=source, field=f"{where}.imus")
        imus = [str(n) for n in imus]
        if gen.get("singles"):
            out += [{"single": n} for n in imus]
        for k in _sizes(gen.get("subsets", []), len(imus), source, f"{where}.subsets"):
            out += [_one_source(list(c)) for c in itertools.combinations(imus, k)]
        for k in _sizes(gen.get("prefixes", []), len(imus), source, f"{where}.prefixes"):
            out.append(_one_source(imus[:k]))
        if gen.get("all"):
            if len(imus) < 2:
                raise VimuError("fusing all needs two or more IMUs", source=source, field=f"{where}.all")
            out.append(_one_source(imus))
    seen, unique = set(), []
    for spec in out:
        key = json.dumps(spec, sort_keys=True, default=str)
        if key not in seen:
            seen.add(key)
            unique.append(spec)
    return unique


def _perturbs(items: list, source: str) -> list[dict]:
    out = []
    for i, item in enumerate(items):
        where = f"axes.perturb[{i}]"
        if item is None:
            out.append({})
            continue
        if not isinstance(item, dict):
            raise VimuError("expected a mapping or null", source=source, field=where)
        _no_unknown(
            item,
            set(PERTURB_KEYS),
            f"unknown perturbation (expected one of {', '.join(PERTURB_KEYS)})",
            source,
            where,
        )
        from vimu.eval.sweep_perturb import check_perturb

        check_perturb(item, source, where)
        out.append(dict(item))
    return out


def perturb_label(p: dict) -> str:
    if not p:
        return "none"
    if p.get("name"):
        return str(p["name"])
    parts = []
    for k, v in p.items():
        if isinstance(v, dict):
            parts.append(k + "(" + ",".join(f"{a}={b}" for a, b in v.items()) + ")")
        else:
            parts.append(f"{k}={v}")
    return " ".join(parts)


def _values(value: Any, source: str, key: str) -> list:
    if not isinstance(value, list):
        raise VimuError("expected a list of values", source=source, field=key)
    if not value:
        raise VimuError("empty axis: the product of the axes has no run", source=source, field=key)
    return value


def _combinations(axes: dict[str, list], zips: list[list[str]], source: str) -> list[dict[str, Any]]:
    """Axis name -> value for every run: zipped groups pair up, the groups multiply."""
    grouped: list[list[str]] = []
    used: set[str] = set()
    for g, group in enumerate(zips):
        if not isinstance(group, list) or len(group) < 2:
            raise VimuError("expected a list of two or more axis names", source=source, field=f"zip[{g}]")
        for name in group:
            if name not in axes:
                raise VimuError(f"no axis {name!r} to zip", source=source, field=f"zip[{g}]")
            if name in used:
                raise VimuError(f"axis {name!r} zipped twice", source=source, field=f"zip[{g}]")
            used.add(name)
        lengths = {len(axes[n]) for n in group}
        if len(lengths) != 1:
            raise VimuError(
                "zipped axes must have the same length ("
                + ", ".join(f"{n}: {len(axes[n])}" for n in group)
                + ")",
                source=source,
                field=f"zip[{g}]",
            )
        grouped.append(group)
    grouped += [[n] for n in axes if n not in used]
    factors = [
        [dict(zip(g, vals, strict=True)) for vals in zip(*(axes[n] for n in g), strict=True)] for g in grouped
    ]
    return [{k: v for part in combo for k, v in part.items()} for combo in itertools.product(*factors)]


def _eval_settings(doc: Any, source: str) -> dict:
    settings = dict(EVAL_DEFAULTS)
    if doc is None:
        return settings
    if not isinstance(doc, dict):
        raise VimuError("expected a mapping", source=source, field="eval")
    for k, v in doc.items():
        if k not in EVAL_DEFAULTS:
            raise VimuError(
                f"unknown key (expected one of {', '.join(EVAL_DEFAULTS)})", source=source, field=f"eval.{k}"
            )
        settings[k] = v
    if settings["align"] not in ALIGNMENTS:
        raise VimuError(f"expected one of {', '.join(ALIGNMENTS)}", source=source, field="eval.align")
    deltas = settings["rpe_deltas_m"]
    if (
        not isinstance(deltas, list)
        or not deltas
        or not all(isinstance(d, int | float) and d > 0 for d in deltas)
    ):
        raise VimuError("expected a list of positive metres", source=source, field="eval.rpe_deltas_m")
    settings["rpe_deltas_m"] = [float(d) for d in deltas]
    settings["max_diff_s"] = float(settings["max_diff_s"])
    return settings


def read_sweep(path: str | PathLike) -> dict:
    return dict(read_yaml_mapping(path, "sweep settings (base:, axes:, ...)"))


def plan(
    doc: dict,
    out: str | PathLike,
    resolve: Resolver,
    *,
    source: str = "sweep",
    base_dir: str | PathLike = ".",
) -> SweepPlan:
    """Validate a sweep mapping and expand it into runs (synthetic data goes to ``OUT/cache``)."""
    out, base_dir = Path(out), Path(base_dir)
    _no_unknown(doc, set(TOP_KEYS), f"unknown key (expected one of {', '.join(TOP_KEYS)})", source, None)
    base = doc.get("base") or {}
    if not isinstance(base, dict):
        raise VimuError("expected a run configuration mapping", source=source, field="base")
    axes_doc = doc.get("axes") or {}
    if not isinstance(axes_doc, dict):
        raise VimuError("expected a mapping of axis -> values", source=source, field="axes")
    axes: dict[str, list] = {}
    set_axes: list[str] = []
    dummy = copy.deepcopy(base)
    dummy.setdefault("dataset", {})
    dummy["dataset"] = {**(dummy["dataset"] or {}), "path": dummy.get("dataset", {}).get("path") or "-"}
    dummy.setdefault("imu_source", {"virtual": ["imu1", "imu2"]})
    for key, value in axes_doc.items():
        key = str(key)
        values = _values(value, source, f"axes.{key}")
        if key == "dataset":
            axes[key] = _datasets(values, source, base_dir, out / "cache")
        elif key == "imu_source":
            axes[key] = _imu_sources(values, source)
        elif key == "perturb":
            axes[key] = _perturbs(values, source)
        elif key == "noise":
            axes[key] = [str(v) for v in values]
        else:
            if key.split(".")[0] in ("dataset", "imu_source", "noise"):
                raise VimuError("use the axis of that name", source=source, field=f"axes.{key}")
            try:
                resolve(copy.deepcopy(dummy), [f"{key}={json.dumps(values[0])}"], source)
            except VimuError as err:
                raise VimuError(f"unknown axis: {err.message}", source=source, field=f"axes.{key}") from None
            axes[key] = values
            set_axes.append(key)
    if "dataset" not in axes:
        if not isinstance(base.get("dataset"), dict) or not base["dataset"].get("path"):
            raise VimuError(
                "no dataset: give base.dataset.path or a dataset axis", source=source, field="axes.dataset"
            )
        axes["dataset"] = _datasets([base["dataset"]], source, base_dir, out / "cache")
    if "imu_source" not in axes and not base.get("imu_source"):
        raise VimuError(
            "no IMU source: give base.imu_source or an imu_source axis",
            source=source,
            field="axes.imu_source",
        )
    for name, values in axes.items():
        if not values:
            raise VimuError(
                "empty axis: the product of the axes has no run", source=source, field=f"axes.{name}"
            )
    zips = doc.get("zip") or []
    if not isinstance(zips, list):
        raise VimuError("expected a list of axis-name lists", source=source, field="zip")
    if zips and not isinstance(zips[0], list):
        zips = [zips]
    settings = _eval_settings(doc.get("eval"), source)
    timeout = float(doc.get("timeout_s", DEFAULT_TIMEOUT_S))
    if not timeout > 0:
        raise VimuError("must be a positive number of seconds", source=source, field="timeout_s")
    memory = parse_bytes(doc.get("memory_limit", DEFAULT_MEMORY), source, "memory_limit")

    runs: list[PlannedRun] = []
    ids: set[str] = set()
    for combo in _combinations(axes, zips, source):
        ds: Dataset = combo["dataset"]
        raw = copy.deepcopy(base)
        raw["dataset"] = {**(raw.get("dataset") or {}), **ds.run_keys}
        if "imu_source" in combo:
            raw["imu_source"] = combo["imu_source"]
        if "noise" in combo:
            raw["noise"] = combo["noise"]
        overrides = [f"{k}={json.dumps(combo[k])}" for k in set_axes]
        config, source_label, n_imus = resolve(raw, overrides, source)
        perturb = combo.get("perturb", {})
        hashed = copy.deepcopy(config)
        hashed["dataset"] = {k: v for k, v in hashed["dataset"].items() if k not in ("path", "imu_chain")}
        hashed["name"] = None  # a label, not a setting
        run_id = stable_hash(
            {
                "config": hashed,
                "dataset": ds.fingerprint,
                "perturb": {k: v for k, v in perturb.items() if k != "name"},
                "eval": settings,
                "vimu": __version__,
            }
        )
        if run_id in ids:
            continue  # two axis values that resolve to the same run
        ids.add(run_id)
        shown = {
            "dataset": ds.name,
            "imu_source": source_label,
            "noise": str(config["noise"]),
            "perturb": perturb_label(perturb),
            **{k: json.dumps(combo[k]) if not isinstance(combo[k], str) else combo[k] for k in set_axes},
        }
        seed = "" if ds.seed is None else f" seed {ds.seed}"
        label = " · ".join(v for k, v in shown.items() if k != "perturb" or v != "none") + seed
        runs.append(PlannedRun(run_id, label, shown, ds.seed, n_imus, config, perturb, ds))
    if not runs:
        raise VimuError("the product of the axes has no run", source=source, field="axes")
    return SweepPlan(
        str(doc.get("name") or Path(source).stem), source, runs, settings, timeout, memory, set_axes
    )
