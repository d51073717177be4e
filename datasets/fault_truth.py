"""Fault truth and FDIR event files (JSON): what was injected, and what FDIR reported."""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path

from vimu.core.errors import VimuError

_FAULT_KEYS = ("spec", "imu", "kind", "sensors", "start_ns", "end_ns")
EVENT_KEYS = ("t_ns", "imu", "sensor", "kind", "statistic", "threshold")


def write_json(path: str | PathLike, doc) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2))
    return path


def read_fault_truth(path: str | PathLike) -> list[dict]:
    """The ``faults`` list of a truth JSON written by ``vimu inject`` / ``vimu simulate --fault``."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise VimuError("no such file", source=path) from None
    except json.JSONDecodeError as err:
        raise VimuError(f"not JSON: {err}", source=path) from None
    faults = doc.get("faults") if isinstance(doc, dict) else None
    if not isinstance(faults, list):
        raise VimuError("expected an object with a 'faults' list", source=path, field="faults")
    for i, f in enumerate(faults):
        missing = [k for k in _FAULT_KEYS if k not in f]
        if missing:
            raise VimuError(f"fault {i} lacks {', '.join(missing)}", source=path, field="faults")
    return faults


def events_document(events) -> list[dict]:
    """FDIR events as the EVENTS.json list: t_ns, imu, sensor, kind, statistic, threshold (+ isolation)."""
    out = []
    for e in events:
        d = e.to_dict()
        out.append({k: d[k] for k in EVENT_KEYS} | {"isolation": d["isolation"]})
    return out
