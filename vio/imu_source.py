"""The IMU source plug-in: what the VIO back end integrates, with its own noise model.

An :class:`ImuSource` is samples in one frame ``src`` (rad/s, m/s² specific force, stamps on
the body clock), that frame's pose in the body (``T_body_src``), continuous noise densities
and where they came from. Two implementations:

- :class:`SingleImu`: one IMU of a ``Sequence``, intrinsically corrected with its Kalibr model
  (``vimu.fusion.correction.correct``) and moved onto the body clock; ``src`` = ``imuK``.
- :class:`VirtualImu`: the virtual IMU (``vimu.fusion.virtual``) over any subset of two or
  more IMUs; ``src`` = ``virtual``, whose pose in the body comes from the fusion's reference.

Noise (``noise=``):
- ``"allan"``: Allan fit of the source's *own* samples over a static segment of at least
  ``MIN_ALLAN_STATIC_S``; a random walk the short record cannot identify is taken from the
  predicted model (reported per term). Without such a segment it falls back to the
  prediction and says so in ``noise_origin``.
- ``"calibration"`` (predicted): the Kalibr densities; for the virtual IMU the per-IMU
  densities propagated through the fusion's linear maps (``ImuArray.covariance``).
- ``"preset:NAME"``: a named model from ``vimu.fusion.presets`` (for the virtual IMU, applied
  to every member and propagated).

The registry: a run configuration's ``imu_source:`` is a one-key mapping whose key names a
source kind and whose value is that kind's spec. Each kind is one :class:`SourceSpec` class
registered with :func:`register_source`; it parses its own spec, names its own label and builds
the source from a ``Sequence``::

    imu_source: {single: imu3}
    imu_source: {virtual: [imu1, imu2, imu3]}                 # short form: all defaults
    imu_source: {virtual: {imus: [imu1, imu2, imu3], reference: imu2, weighted: true, rank_tol: 0.05}}

:func:`parse_source` turns such a mapping into a spec, :func:`source_label` names it for
reports, :func:`build_source` builds it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field, fields
from typing import ClassVar, Protocol

import numpy as np

from vimu.core.errors import VimuError
from vimu.core.sequence import Sequence
from vimu.core.types import ImuCalibration, ImuSamples, NoiseDensities
from vimu.fusion import DEFAULT_RANK_TOL
from vimu.fusion.allan import allan_from_stamps
from vimu.fusion.array import CENTROID
from vimu.fusion.correction import correct, detect_static_window
from vimu.fusion.fdir import fdir_fusion
from vimu.fusion.noise_fit import fit_all, imu_noise
from vimu.fusion.presets import get_preset
from vimu.fusion.timealign import cleaned, shift_clock
from vimu.fusion.virtual import FusionConfig, virtual_imu

# An Allan fit of white noise needs τ up to a tenth of the record over several octaves.
MIN_ALLAN_STATIC_S = 10.0
NOISE_SOURCES = ("allan", "calibration", "preset", "file")


@dataclass
class ImuSource:
    """Samples in frame ``frame`` plus the frame's pose in the body and a noise model.

    samples: (n,) int64 ns stamps on the body clock, gyro (n, 3) rad/s, accel (n, 3) m/s².
    R_body_src: (3, 3) rotation src → body; p_body_src: (3,) m, the src origin in the body.
    noise: continuous densities (CONVENTIONS: noise). noise_origin: how they were obtained.
    details: JSON-ready provenance (fit values, fallbacks, fusion summary).
    """

    name: str
    frame: str
    samples: ImuSamples
    R_body_src: np.ndarray
    p_body_src: np.ndarray
    noise: NoiseDensities
    noise_origin: str
    description: str
    details: dict = field(default_factory=dict)
    # (t_ns, densities) from t_ns on, after ``noise`` (FDIR re-fusing without an isolated IMU)
    noise_schedule: list = field(default_factory=list)

    def camera_in_source(
        self, R_body_cam: np.ndarray, p_body_cam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(R_src_cam, p_src_cam): the camera in this source's frame, ``T_src_body ∘ T_body_cam``."""
        R_src_body = self.R_body_src.T
        return R_src_body @ R_body_cam, R_src_body @ (np.asarray(p_body_cam) - self.p_body_src)

    def summary(self) -> dict:
        return {
            "name": self.name,
            "frame": self.frame,
            "samples": len(self.samples),
            "rate_hz": round(rate_hz(self.samples), 3),
            "noise": self.noise.__dict__,
            "noise_origin": self.noise_origin,
            "description": self.description,
            "R_body_src": self.R_body_src.tolist(),
            "p_body_src": self.p_body_src.tolist(),
            **self.details,
        }


def rate_hz(samples: ImuSamples) -> float:
    if len(samples) < 2:
        raise VimuError("fewer than 2 samples", source=samples.name, field="t")
    return float(1e9 / np.median(np.diff(samples.t_ns)))


@dataclass(frozen=True)
class GivenNoise:
    """Densities read from a file (``noise: file:imu.yaml``, e.g. what ``vimu allan`` wrote), for the
    source as a whole (for the virtual IMU: its own fit, not the members' through the fusion)."""

    densities: NoiseDensities
    origin: str


def parse_noise(noise: str | GivenNoise) -> tuple[str, str | None]:
    """``"allan"``, ``"calibration"``, ``"preset:NAME"`` or ``"file:PATH"`` → (kind, argument);
    a :class:`GivenNoise` (the file already read) → ("given", None)."""
    if isinstance(noise, GivenNoise):
        return "given", None
    kind, _, arg = noise.partition(":")
    if kind not in NOISE_SOURCES or (kind in ("preset", "file")) != bool(arg):
        raise VimuError(
            f"unknown noise source {noise!r} (expected allan, calibration, preset:NAME or file:IMU.yaml)",
            source="config",
            field="noise",
        )
    return kind, arg or None


def _calibrated(seq: Sequence, name: str) -> tuple[ImuSamples, ImuCalibration]:
    if name not in seq.imus:
        raise VimuError(
            f"no IMU {name!r}; the sequence has {', '.join(seq.imus) or 'none'}", source="imu_source"
        )
    if name not in seq.calibrations:
        raise VimuError(f"no calibration for IMU {name!r}", source="imu_source", field=name)
    return seq.imus[name], seq.calibrations[name]


def _allan(samples: ImuSamples, predicted: NoiseDensities | None) -> tuple[NoiseDensities, dict] | None:
    """Allan fit over the first static segment of ≥ MIN_ALLAN_STATIC_S, or None if there is none."""
    window = detect_static_window(samples, min_duration_s=MIN_ALLAN_STATIC_S)
    if window is None:
        return None
    sel = (samples.t_ns >= window.start_ns) & (samples.t_ns <= window.stop_ns)
    data = np.hstack([samples.gyro[sel], samples.accel[sel]])
    allan = allan_from_stamps(
        samples.t_ns[sel],
        data,
        resample=True,
        source=samples.name,
        channels=("gx", "gy", "gz", "ax", "ay", "az"),
    )
    fit = imu_noise(fit_all(allan), allan.sampling.rate_hz)
    d = fit.fitted
    notes = {}
    gyro_walk, accel_walk = d.gyro_walk, d.accel_walk
    # A walk hidden in a short record is only an upper bound: use the prediction instead.
    if not fit.gyro_walk_identified.all() and predicted is not None:
        gyro_walk, notes["gyro_walk"] = predicted.gyro_walk, "not identified: predicted value"
    if not fit.accel_walk_identified.all() and predicted is not None:
        accel_walk, notes["accel_walk"] = predicted.accel_walk, "not identified: predicted value"
    noise = NoiseDensities(d.gyro_white, gyro_walk, d.accel_white, accel_walk)
    return noise, {
        "allan_static_s": round(window.duration_s, 3),
        "allan_fit": fit.as_dict(),
        "allan_notes": notes,
    }


def _noise_model(
    kind: str, samples: ImuSamples, predicted: NoiseDensities | None, what: str
) -> tuple[NoiseDensities, str, dict]:
    if kind == "file":  # read by the caller (vimu.runs), which hands over a GivenNoise
        raise VimuError("a noise file must be read first (vimu run reads it)", field="noise")
    if kind == "allan":
        got = _allan(samples, predicted)
        if got is not None:
            return got[0], "allan", got[1]
        if predicted is None:
            raise VimuError(
                f"no static segment of {MIN_ALLAN_STATIC_S:g} s for an Allan fit"
                f" and no {what} to fall back on",
                source=samples.name,
                field="noise",
            )
        why = f"noise 'allan' found no static segment of {MIN_ALLAN_STATIC_S:g} s to fit"
        return predicted, f"{what} ({why})", {}
    if predicted is None:
        raise VimuError(f"no {what} noise densities available", source=samples.name, field="noise")
    return predicted, what, {}


def _intrinsics_note(calib) -> str:
    """What the correction did: a Kalibr model inverted, or nothing (an identity model)."""
    identity = (
        np.allclose(calib.accel_M, np.eye(3))
        and np.allclose(calib.gyro_M, np.eye(3))
        and np.allclose(calib.C_gyro_imu, np.eye(3))
        and np.allclose(calib.gyro_A, 0.0)
    )
    return "no intrinsics to correct (identity model)" if identity else "Kalibr intrinsics inverted"


class SingleImu(ImuSource):
    """One calibrated IMU of a sequence (see the module docstring)."""

    @classmethod
    def from_sequence(cls, seq: Sequence, name: str, noise: str | GivenNoise = "allan") -> SingleImu:
        kind, preset = parse_noise(noise)
        raw, calib = _calibrated(seq, name)
        s = raw if raw.cleaning is not None else cleaned(raw)
        samples = shift_clock(correct(s, calib), calib.time_offset_s)
        if kind == "given":
            densities, origin, details = noise.densities, noise.origin, {}
        else:
            predicted = get_preset(preset).densities() if kind == "preset" else calib.noise
            what = f"preset {preset}" if kind == "preset" else "calibration"
            densities, origin, details = _noise_model(kind, samples, predicted, what)
        return cls(
            name=name,
            frame=name,
            samples=samples,
            R_body_src=calib.R_body_imu,
            p_body_src=calib.p_body_imu,
            noise=densities,
            noise_origin=origin,
            description=f"{name} alone, {_intrinsics_note(calib)}, clock offset {calib.time_offset_s:g} s",
            details=details,
        )


class VirtualImu(ImuSource):
    """The virtual IMU over ``names`` (two or more IMUs of the sequence)."""

    @classmethod
    def from_sequence(
        cls,
        seq: Sequence,
        names: Seq[str],
        noise: str | GivenNoise = "allan",
        config: FusionConfig | None = None,
        fdir: bool = False,
    ) -> VirtualImu:
        """``config`` sets the fusion (reference, weighting, rank tolerance); default: centroid,
        equal weights. ``fdir``: detect and isolate faulty IMUs (:mod:`vimu.fusion.fdir`) and
        re-fuse without them from each detection on; the noise model follows (``noise_schedule``)."""
        kind, preset = parse_noise(noise)
        names = list(names)
        for n in names:
            _calibrated(seq, n)
        fd = fdir_fusion(seq.imus, seq.calibrations, config, names=names) if fdir else None
        result = fd.fusion if fd is not None else virtual_imu(seq.imus, seq.calibrations, config, names=names)
        array = result.array
        if kind == "preset":
            member = [get_preset(preset).densities()] * len(names)
        else:
            member = [seq.calibrations[n].noise for n in names]
        predicted = None
        if all(m is not None for m in member):
            # Independent per-IMU noise through the fusion's linear maps (largest axis).
            def through(attr: str, sensor: str) -> float:
                sig = np.array([getattr(m, attr) for m in member])
                return float(np.sqrt(np.diag(array.covariance(sig, sensor)).max()))

            predicted = NoiseDensities(
                through("gyro_white", "gyro"),
                through("gyro_walk", "gyro"),
                through("accel_white", "accel"),
                through("accel_walk", "accel"),
            )
        what = f"preset {preset} through the fusion" if kind == "preset" else "calibration through the fusion"
        if kind == "given":
            densities, origin, details = noise.densities, noise.origin, {}
        else:
            densities, origin, details = _noise_model(kind, result.samples, predicted, what)
        schedule = []
        if fd is not None:
            details["fdir"] = fd.summary()
            if predicted is not None:
                full = {
                    s: float(np.sqrt(np.diag(array.covariance(np.ones(len(names)), s)).max()))
                    for s in ("gyro", "accel")
                }
                for seg in fd.segments[1:]:
                    g = array.subset(np.isin(array.names, seg.gyro_imus))
                    a = array.subset(np.isin(array.names, seg.accel_imus))
                    # The densities scale as the reduced array's noise gain over the full one's.
                    rg = float(np.sqrt(np.diag(g.covariance(np.ones(len(g)), "gyro")).max())) / full["gyro"]
                    ra = float(np.sqrt(np.diag(a.covariance(np.ones(len(a)), "accel")).max())) / full["accel"]
                    schedule.append(
                        (
                            seg.t_ns,
                            NoiseDensities(
                                densities.gyro_white * rg,
                                densities.gyro_walk * rg,
                                densities.accel_white * ra,
                                densities.accel_walk * ra,
                            ),
                        )
                    )
                details["fdir"]["noise_schedule"] = [{"t_ns": t, **n.__dict__} for t, n in schedule]
        summary = result.summary
        details["fusion"] = {
            "imus": names,
            "reference": summary.reference,
            "epochs_written": summary.epochs_written,
            "epochs_dropped": summary.epochs_dropped,
            "gain_gyro": summary.gain_gyro,
            "gain_accel": summary.gain_accel,
            "rank_Y": summary.rank_Y,
        }
        return cls(
            name=virtual_label(names),
            frame="virtual",
            samples=result.samples,
            R_body_src=array.R_body_virtual,
            p_body_src=array.p_body_virtual,
            noise=densities,
            noise_origin=origin,
            description=f"virtual IMU over {', '.join(names)} (reference {summary.reference})"
            + (", FDIR" if fdir else ""),
            details=details,
            noise_schedule=schedule,
        )


def virtual_label(names: Seq[str]) -> str:
    """The report label of the virtual IMU over ``names``: ``virtual(imu1+imu2)``."""
    return "virtual(" + "+".join(str(n) for n in names) + ")"


# --- the registry: one SourceSpec class per ``imu_source:`` key -------------------------------


class SourceSpec(Protocol):
    """A parsed ``imu_source:`` entry. ``kind`` is its YAML key."""

    kind: ClassVar[str]

    @classmethod
    def parse(cls, value: object, source: str) -> SourceSpec:
        """The spec from the YAML value under ``kind``; :class:`VimuError` naming ``imu_source``."""
        ...

    @property
    def label(self) -> str:
        """The name reports give this source."""
        ...

    @property
    def imus(self) -> tuple[str, ...]:
        """The sequence's IMUs this source reads."""
        ...

    def to_config(self) -> dict:
        """The ``imu_source:`` mapping this spec parses back from (``config.resolved.yaml``)."""
        ...

    def build(self, seq: Sequence, noise: str | GivenNoise) -> ImuSource:
        """The source over ``seq`` with noise model ``noise`` (see the module docstring)."""
        ...


_REGISTRY: dict[str, type[SourceSpec]] = {}


def register_source(cls: type[SourceSpec]) -> type[SourceSpec]:
    """Class decorator: make ``cls`` the parser of ``imu_source: {cls.kind: ...}``."""
    if cls.kind in _REGISTRY:
        raise ValueError(f"IMU source kind {cls.kind!r} registered twice")
    _REGISTRY[cls.kind] = cls
    return cls


def source_kinds() -> tuple[str, ...]:
    """The registered ``imu_source:`` keys."""
    return tuple(_REGISTRY)


def _expected() -> str:
    return " or ".join(f"{{{k}: ...}}" for k in _REGISTRY)


def parse_source(spec: object, source: str = "config") -> SourceSpec:
    """``{KIND: VALUE}`` → the registered kind's spec; errors name ``imu_source``."""
    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise VimuError(f"expected {_expected()}", source=source, field="imu_source")
    ((kind, value),) = spec.items()
    if kind not in _REGISTRY:
        raise VimuError(
            f"unknown IMU source {kind!r} (expected {_expected()})", source=source, field="imu_source"
        )
    return _REGISTRY[kind].parse(value, source)


def source_label(spec: object) -> str | None:
    """The label of an ``imu_source:`` mapping, or None when it does not parse."""
    try:
        return parse_source(spec).label
    except VimuError:
        return None


def build_source(seq: Sequence, spec: object, noise: str | GivenNoise = "allan") -> ImuSource:
    """Build an ``imu_source:`` mapping (or a parsed spec) over ``seq``."""
    parsed = spec if hasattr(spec, "build") else parse_source(spec)
    return parsed.build(seq, noise)


def _options(
    cls: type, value: Mapping, source: str, checks: Mapping[str, Callable[[object], object]]
) -> dict:
    """The spec mapping's keys checked against ``cls``'s fields and converted by ``checks``."""
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(map(str, value)) - set(names))
    if unknown:
        raise VimuError(
            f"unknown option {unknown[0]!r} (expected {', '.join(names)})",
            source=source,
            field=f"imu_source.{cls.kind}.{unknown[0]}",
        )
    out = {}
    for key, raw in value.items():  # every key is a field: checked above
        try:
            out[key] = checks[key](raw)
        except (TypeError, ValueError) as err:
            raise VimuError(str(err), source=source, field=f"imu_source.{cls.kind}.{key}") from err
    return out


@register_source
@dataclass(frozen=True)
class SingleSpec:
    """``single: NAME``: one calibrated IMU of the sequence."""

    kind: ClassVar[str] = "single"
    imu: str

    @classmethod
    def parse(cls, value: object, source: str) -> SingleSpec:
        if not isinstance(value, str) or not value:
            raise VimuError("expected {single: NAME}", source=source, field="imu_source")
        return cls(value)

    @property
    def label(self) -> str:
        return self.imu

    @property
    def imus(self) -> tuple[str, ...]:
        return (self.imu,)

    def to_config(self) -> dict:
        return {self.kind: self.imu}

    def build(self, seq: Sequence, noise: str | GivenNoise) -> ImuSource:
        return SingleImu.from_sequence(seq, self.imu, noise)


def _names(value: object) -> tuple[str, ...]:
    if not isinstance(value, list | tuple) or not all(isinstance(n, str) for n in value):
        raise TypeError("expected a list of IMU names")
    if len(value) < 2 or len(set(value)) != len(value):
        raise ValueError("a virtual IMU needs two or more distinct IMUs")
    return tuple(value)


def _flag(value: object) -> bool:
    if not isinstance(value, bool):
        raise TypeError(f"expected true or false, got {value!r}")
    return value


def _positive(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ValueError(f"expected a positive number, got {value!r}")
    return float(value)


@register_source
@dataclass(frozen=True)
class VirtualSpec:
    """``virtual: [NAME, ...]`` or ``virtual: {imus: [...], reference, weighted, rank_tol, fdir}``: the
    virtual IMU over two or more IMUs, fused as :class:`vimu.fusion.virtual.FusionConfig` says."""

    kind: ClassVar[str] = "virtual"
    imus: tuple[str, ...]
    reference: str = CENTROID
    weighted: bool = False
    rank_tol: float = DEFAULT_RANK_TOL
    fdir: bool = False

    @classmethod
    def parse(cls, value: object, source: str) -> VirtualSpec:
        if isinstance(value, list | tuple):  # the short form: every option at its default
            value = {"imus": value}
        if not isinstance(value, Mapping) or "imus" not in value:
            raise VimuError(
                "expected {virtual: [NAME, NAME, ...]} or {virtual: {imus: [NAME, ...], ...}}",
                source=source,
                field="imu_source",
            )
        try:
            imus = _names(value["imus"])
        except (TypeError, ValueError) as err:
            raise VimuError(str(err), source=source, field="imu_source") from err
        options = {k: v for k, v in value.items() if k != "imus"}
        checks = {"reference": str, "weighted": _flag, "rank_tol": _positive, "fdir": _flag}
        spec = cls(imus, **_options(cls, options, source, checks))
        if spec.reference not in (CENTROID, *spec.imus):
            raise VimuError(
                f"expected {CENTROID} or one of {', '.join(spec.imus)}, got {spec.reference!r}",
                source=source,
                field="imu_source.virtual.reference",
            )
        return spec

    @property
    def label(self) -> str:
        return virtual_label(self.imus)

    def fusion_config(self) -> FusionConfig:
        return FusionConfig(reference=self.reference, weighted=self.weighted, rank_tol=self.rank_tol)

    def to_config(self) -> dict:
        options = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "imus"}
        defaults = {f.name: f.default for f in fields(self) if f.name != "imus"}
        if options == defaults:
            return {self.kind: list(self.imus)}
        return {self.kind: {"imus": list(self.imus), **options}}

    def build(self, seq: Sequence, noise: str | GivenNoise) -> ImuSource:
        return VirtualImu.from_sequence(seq, self.imus, noise, self.fusion_config(), fdir=self.fdir)
