"""Fault injection into raw IMU readings: the faults FDIR must catch, with their truth.

Spec ``IMU:KIND:CHANNELS:MAGNITUDE@START[-END]``, e.g. ``imu3:bias:gx:0.05@20`` (a 0.05 rad/s
bias on imu3's x gyro from 20 s on) or ``imu2:noise:accel:0.2@10-15``. START and END are seconds
from the record's first sample; without END the fault lasts to the end. CHANNELS: ``gx gy gz ax ay
az`` joined by ``+`` or ``,``, or ``gyro`` (``g``), ``accel`` (``a``), ``all``. Units are SI, those of the
channel (rad/s, m/s²) unless the kind says otherwise:

| kind | effect over the span | MAGNITUDE |
| --- | --- | --- |
| ``bias`` | + m | rad/s or m/s² |
| ``ramp`` | + m·(t − START) | per second |
| ``stuck`` | frozen at the last reading before START | ignored |
| ``spikes`` | ± m on random samples, ``SPIKE_RATE_HZ`` on average | rad/s or m/s² |
| ``noise`` | + white noise of per-sample σ m | rad/s or m/s² |
| ``scale`` | × (1 + m) | unitless |
| ``saturation`` | clipped to ± m | rad/s or m/s² |
| ``dropout`` | samples removed (CHANNELS must be ``all``) | ignored |

Faults act on the readings as recorded (raw, in the IMU's frame, before any calibration), so a
raw gyro bias b shows as ``(M_g C_gyro)⁻¹ b`` after the Kalibr model is inverted.
Randomness (spikes, noise) comes from a seed and the spec text: the same spec reproduces the same fault.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from vimu.core.errors import VimuError
from vimu.core.types import ImuSamples

KINDS = ("bias", "ramp", "stuck", "spikes", "noise", "scale", "saturation", "dropout")
CHANNELS = ("gx", "gy", "gz", "ax", "ay", "az")
GROUPS = {"gyro": CHANNELS[:3], "g": CHANNELS[:3], "accel": CHANNELS[3:], "a": CHANNELS[3:], "all": CHANNELS}
SPIKE_RATE_HZ = 2.0
_SPEC = re.compile(r"^(?P<imu>[^:]+):(?P<kind>[^:]+):(?P<ch>[^:]+):(?P<mag>[^@]*)@(?P<span>.+)$")
_UNITS = {"gyro": "rad/s", "accel": "m/s^2"}


@dataclass(frozen=True)
class FaultSpec:
    """One fault. channels: indices into ``CHANNELS``; start_s/end_s from the record's first sample."""

    spec: str
    imu: str
    kind: str
    channels: tuple[int, ...]
    magnitude: float
    start_s: float
    end_s: float | None

    @property
    def sensors(self) -> list[str]:
        return sorted({"gyro" if c < 3 else "accel" for c in self.channels}, key=["gyro", "accel"].index)


def parse_fault(text: str, *, source: str = "--fault") -> FaultSpec:
    """Parse ``IMU:KIND:CHANNELS:MAGNITUDE@START[-END]``; a bad part raises VimuError naming it."""
    m = _SPEC.match(text.strip())
    if m is None:
        raise VimuError(
            f"fault spec {text!r} is not IMU:KIND:CHANNELS:MAGNITUDE@START[-END]", source=source, field="spec"
        )
    kind = m["kind"].lower()
    if kind not in KINDS:
        raise VimuError(
            f"unknown fault kind {m['kind']!r} in {text!r}; one of {', '.join(KINDS)}",
            source=source,
            field="KIND",
        )
    chans: list[int] = []
    for part in re.split(r"[+,]", m["ch"].lower()):
        names = GROUPS.get(part, (part,))
        for c in names:
            if c not in CHANNELS:
                raise VimuError(
                    f"unknown channel {part!r} in {text!r}; use {', '.join(CHANNELS)}, gyro, accel or all",
                    source=source,
                    field="CHANNELS",
                )
            if CHANNELS.index(c) not in chans:
                chans.append(CHANNELS.index(c))
    if kind == "dropout" and len(chans) != 6:
        raise VimuError(
            f"a dropout removes whole samples: CHANNELS must be 'all' in {text!r}",
            source=source,
            field="CHANNELS",
        )
    mag_text = m["mag"].strip()
    if kind in ("stuck", "dropout") and mag_text in ("", "-"):
        mag = 0.0
    else:
        try:
            mag = float(mag_text)
        except ValueError:
            raise VimuError(
                f"magnitude {mag_text!r} in {text!r} is not a number", source=source, field="MAGNITUDE"
            ) from None
        positive = kind in ("spikes", "noise", "saturation")
        if not np.isfinite(mag) or (positive and mag <= 0):
            raise VimuError(
                f"magnitude {mag_text!r} in {text!r} must be finite{' and > 0' if positive else ''}",
                source=source,
                field="MAGNITUDE",
            )
    span = m["span"].split("-")
    try:
        start = float(span[0])
        end = float(span[1]) if len(span) == 2 and span[1] != "" else None
        if len(span) > 2:
            raise ValueError
    except ValueError:
        raise VimuError(
            f"span {m['span']!r} in {text!r} is not START or START-END seconds", source=source, field="START"
        ) from None
    if start < 0 or (end is not None and end <= start):
        raise VimuError(
            f"span {m['span']!r} in {text!r} needs 0 <= START < END",
            source=source,
            field="START" if start < 0 else "END",
        )
    return FaultSpec(text.strip(), m["imu"], kind, tuple(chans), mag, start, end)


def check_fault(
    f: FaultSpec, imus: Sequence[str], duration_s: dict[str, float], source: str = "--fault"
) -> None:
    """The fault names a known IMU and starts inside its record."""
    if f.imu not in imus:
        raise VimuError(
            f"unknown IMU {f.imu!r} in {f.spec!r}; the record has {', '.join(imus)}",
            source=source,
            field="IMU",
        )
    if f.start_s >= duration_s[f.imu]:
        raise VimuError(
            f"START {f.start_s:g} s in {f.spec!r} is past the end of {f.imu}'s record "
            f"({duration_s[f.imu]:.3f} s)",
            source=source,
            field="START",
        )


def apply_fault(samples: ImuSamples, fault: FaultSpec, t0_ns: int, seed: int = 0) -> tuple[ImuSamples, dict]:
    """``samples`` with ``fault`` injected (a copy) and the truth record of what was done.

    t0_ns: the stamp START and END count from (the record's first sample).
    """
    t = samples.t_ns
    start_ns = t0_ns + int(round(fault.start_s * 1e9))
    end_ns = None if fault.end_s is None else t0_ns + int(round(fault.end_s * 1e9))
    span = (t >= start_ns) & (t < end_ns if end_ns is not None else True)
    values = np.hstack([samples.gyro, samples.accel])
    ch = list(fault.channels)
    rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(fault.spec.encode())]))
    rows = np.flatnonzero(span)
    extra: dict = {}
    keep = np.ones(len(t), dtype=bool)
    sub = values[np.ix_(rows, ch)]
    if fault.kind == "bias":
        sub += fault.magnitude
    elif fault.kind == "ramp":
        sub += fault.magnitude * ((t[rows] - start_ns) * 1e-9)[:, None]
    elif fault.kind == "stuck":
        before = rows[0] - 1 if rows.size and rows[0] > 0 else (rows[0] if rows.size else 0)
        sub[:] = values[before, ch]
        extra["stuck_at"] = values[before, ch].tolist()
    elif fault.kind == "spikes":
        rate = len(t) / max(samples.duration_s, 1e-9)
        hit = rng.random(rows.size) < SPIKE_RATE_HZ / rate
        sign = rng.choice([-1.0, 1.0], size=(rows.size, len(ch)))
        sub += hit[:, None] * sign * fault.magnitude
        extra["spike_t_ns"] = t[rows[hit]].tolist()
    elif fault.kind == "noise":
        sub += rng.standard_normal(sub.shape) * fault.magnitude
    elif fault.kind == "scale":
        sub *= 1.0 + fault.magnitude
    elif fault.kind == "saturation":
        np.clip(sub, -fault.magnitude, fault.magnitude, out=sub)
    elif fault.kind == "dropout":
        keep = ~span
    values[np.ix_(rows, ch)] = sub
    out = ImuSamples(
        t[keep], values[keep, :3], values[keep, 3:], samples.frame, samples.name, samples.cleaning
    )
    if fault.kind == "dropout":
        out.cleaning = None  # indices no longer refer to these rows
    sensors = fault.sensors
    truth = {
        **asdict(fault),
        "channels": [CHANNELS[c] for c in fault.channels],
        "sensors": sensors,
        "unit": {"ramp": "per s", "scale": "1", "stuck": None, "dropout": None}.get(
            fault.kind, " / ".join(_UNITS[s] for s in sensors)
        ),
        "start_ns": start_ns,
        "end_ns": end_ns,
        "samples_affected": int(rows.size),
        **extra,
    }
    return out, truth


def inject(
    streams: dict[str, ImuSamples], faults: Sequence[FaultSpec], seed: int = 0, *, source: str = "--fault"
) -> tuple[dict[str, ImuSamples], dict]:
    """Every fault applied to its IMU (checked first); returns the new streams and the truth document.

    START counts from each faulty IMU's own first sample.
    """
    dur = {n: s.duration_s for n, s in streams.items()}
    for f in faults:
        check_fault(f, list(streams), dur, source)
    out = dict(streams)
    records = []
    for f in faults:
        t0 = int(streams[f.imu].t_ns[0])
        out[f.imu], rec = apply_fault(out[f.imu], f, t0, seed)
        rec["record_start_ns"] = t0
        records.append(rec)
    return out, {"faults": records, "seed": seed}
