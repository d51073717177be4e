"""Predicted virtual-IMU noise from the member IMUs' noise fits and the fusion's linear maps.

The fusion is linear in the member measurements (``vimu.fusion.array``): ``ω_v = G ω`` with
``G = N⁺`` and ``a_v = T (a − S(ω_v))``. Independent per-IMU noise with per-axis densities
``σ_i`` therefore gives the virtual covariance ``Σ_v = G diag(σ²) Gᵀ`` (3 × 3, density² in,
density² out), for white noise and for the bias random walk alike (a linear map of
independent Wiener processes is a Wiener process with that covariance). The centripetal term
``S(ω_v)`` is quadratic in the rate and carries gyro noise only at second order, zero at
rest: it is left out, so the prediction is exact for a static array and first-order otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from vimu.core.errors import VimuError
from vimu.fusion.array import FusionMaps, ImuArray
from vimu.fusion.noise_fit import ACCEL_CHANNELS, GYRO_CHANNELS, NoiseFit

QUANTITIES: dict[str, tuple[str, tuple[str, ...], str, str]] = {
    # name: (sensor, channels, fit term, unit)
    "gyro_white": ("gyro", GYRO_CHANNELS, "white", "rad/sqrt(s)"),
    "gyro_walk": ("gyro", GYRO_CHANNELS, "random_walk", "rad/s/sqrt(s)"),
    "accel_white": ("accel", ACCEL_CHANNELS, "white", "m/s/sqrt(s)"),
    "accel_walk": ("accel", ACCEL_CHANNELS, "random_walk", "m/s^2/sqrt(s)"),
}


@dataclass(frozen=True)
class VirtualNoisePrediction:
    """Predicted noise of the virtual IMU, per virtual axis.

    ``density[q]`` (3,) and ``covariance[q]`` (3, 3) for each ``q`` of :data:`QUANTITIES`
    (units there; covariances in unit²). ``members[q]`` (N, 3): the member densities used.
    """

    names: tuple[str, ...]
    density: dict[str, np.ndarray]
    covariance: dict[str, np.ndarray]
    members: dict[str, np.ndarray]


def member_densities(
    fits: Mapping[str, Mapping[str, NoiseFit]], names: Sequence[str]
) -> dict[str, np.ndarray]:
    """(N, 3) member densities per quantity from per-IMU fits (``fits[imu][channel]``).

    A term that was not identified contributes its upper bound (and the prediction is then an
    upper bound too).
    """
    out = {}
    for q, (_, channels, term, _) in QUANTITIES.items():
        rows = []
        for name in names:
            if name not in fits:
                raise VimuError("no noise fit for this IMU", source="noise prediction", field=name)
            coefs = [fits[name][c][term] for c in channels]
            rows.append([k.value if k.value is not None else k.upper_bound for k in coefs])
        out[q] = np.array(rows, dtype=float)
    return out


def predict_virtual_noise(
    array: ImuArray, members: Mapping[str, np.ndarray], maps: FusionMaps | None = None
) -> VirtualNoisePrediction:
    """Σ_v = G diag(σ²) Gᵀ for each quantity; ``members[q]`` is (N,) or (N, 3) densities of the
    array's IMUs in their own frames, in the array's order."""
    maps = maps or array.maps()
    density, covariance, used = {}, {}, {}
    for q, (sensor, _, _, _) in QUANTITIES.items():
        if q not in members:
            continue
        sigma = np.broadcast_to(np.asarray(members[q], dtype=float).reshape(len(array), -1), (len(array), 3))
        if not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
            raise VimuError("member densities must be finite and >= 0", source="noise prediction", field=q)
        cov = array.covariance(sigma, sensor, maps)
        covariance[q] = cov
        density[q] = np.sqrt(np.diag(cov))
        used[q] = np.array(sigma)
    return VirtualNoisePrediction(tuple(array.names), density, covariance, used)


def compare(prediction: VirtualNoisePrediction, virtual_fits: Mapping[str, NoiseFit]) -> dict[str, dict]:
    """Predicted vs fitted per virtual axis: ``{q: {"predicted", "fitted", "ratio", "unit"}}``.

    ``fitted`` is ``None`` on an axis where the virtual IMU's fit did not identify the term;
    ``ratio`` = fitted / predicted.
    """
    out = {}
    for q, (_, channels, term, unit) in QUANTITIES.items():
        if q not in prediction.density:
            continue
        fitted = [virtual_fits[c][term].value for c in channels]
        pred = prediction.density[q]
        ratio = [None if f is None else f / p for f, p in zip(fitted, pred, strict=True)]
        out[q] = {"predicted": pred.tolist(), "fitted": fitted, "ratio": ratio, "unit": unit}
    return out


# --------------------------------------------------------------------------------------------
# The paper's scaling study: a static array of N IMUs, fused, against one IMU and a tactical IMU


@dataclass(frozen=True)
class StudyRow:
    """One line of the scaling table. Per quantity ``q`` (see :data:`QUANTITIES`), per axis (3,):

    ``fitted[q]``: the Allan fit of the simulated output (NaN where not identified);
    ``upper[q]``: the fit's upper bound (for unidentified terms); ``predicted[q]``: from the
    member IMUs' fits and the fusion map (``None`` for a single IMU); ``injected[q]``: the
    simulated truth (the preset's densities through the fusion map).
    """

    label: str
    kind: str  # "mems", "tactical" or "virtual"
    n_imus: int
    fitted: dict[str, np.ndarray]
    upper: dict[str, np.ndarray]
    predicted: dict[str, np.ndarray] | None
    injected: dict[str, np.ndarray]
    reduced_chi2: float
    rank_Y: int | None = None


@dataclass(frozen=True)
class ScalingStudy:
    """The study's configuration and rows (single MEMS IMU, tactical IMU, virtual IMU per N)."""

    rows: list[StudyRow]
    config: dict


def _row_from_fits(label, kind, n_imus, fits: Mapping[str, NoiseFit], predicted, injected, rank=None):
    fitted, upper = {}, {}
    for q, (_, channels, term, _) in QUANTITIES.items():
        coefs = [fits[c][term] for c in channels]
        fitted[q] = np.array([np.nan if k.value is None else k.value for k in coefs])
        upper[q] = np.array([np.nan if k.upper_bound is None else k.upper_bound for k in coefs])
    chi2 = float(max(f.reduced_chi2 for f in fits.values()))
    return StudyRow(label, kind, n_imus, fitted, upper, predicted, injected, chi2, rank)


def _fit_record(gyro: np.ndarray, accel: np.ndarray, rate_hz: float, source: str) -> dict[str, NoiseFit]:
    from vimu.fusion.allan import allan_deviation
    from vimu.fusion.noise_fit import fit_all

    allan = allan_deviation(
        np.column_stack([gyro, accel]), rate_hz, channels=GYRO_CHANNELS + ACCEL_CHANNELS, source=source
    )
    return fit_all(allan)


def _preset_densities(preset) -> dict[str, np.ndarray]:
    return {
        "gyro_white": preset.gyro.white,
        "gyro_walk": preset.gyro.walk,
        "accel_white": preset.accel.white,
        "accel_walk": preset.accel.walk,
    }


def scaling_study(
    n_values: Sequence[int],
    *,
    layout_name: str = "axes",
    spacing: float = 0.1,
    reference: str = "centroid",
    mems_preset: str = "mems-datasheet",
    tactical_preset: str = "tactical",
    full_noise: bool = False,
    duration_s: float = 3600.0,
    tactical_duration_s: float = 21600.0,
    rate_hz: float = 100.0,
    seed: int = 0,
    progress: bool = False,
) -> ScalingStudy:
    """Simulate a static array of ``max(n_values)`` IMUs once, then for each N fuse its first N
    members (``vimu.fusion.virtual.fuse_stacked``) and fit the output's Allan deviation.

    By default the simulated noise is the paper's model, white noise plus bias random walk
    (``full_noise`` adds the preset's bias instability, turn-on bias and quantization). The
    tactical IMU is simulated alone for ``tactical_duration_s`` (its rate random walk needs
    hours to show). One seed, documented, makes the study reproducible. ``reference`` is the
    virtual frame (``build_array``): with aligned IMUs and the centroid, both maps average
    the members, so a static study does not depend on the layout; a member reference
    (``imu1``) extrapolates the specific force over the lever arms and raises the VRW.
    """
    from tqdm import tqdm

    from vimu.fusion.array import build_array
    from vimu.fusion.motion import Static
    from vimu.fusion.presets import get_preset
    from vimu.fusion.simulate import layout, simulate_array
    from vimu.fusion.virtual import fuse_stacked

    ns = sorted({int(n) for n in n_values})
    if not ns or ns[0] < 1:
        raise VimuError(f"N values must be >= 1, got {list(n_values)}", source="study", field="n")
    mems = get_preset(mems_preset)
    tactical = get_preset(tactical_preset)
    if not full_noise:
        mems, tactical = mems.white_and_walk(), tactical.white_and_walk()
    n_max = ns[-1]
    calibs = layout(layout_name, n_max, spacing=spacing)
    steps = tqdm(total=3 + n_max + len(ns), desc="scaling study", unit="step", disable=not progress)

    steps.set_postfix_str(f"simulating {n_max} x {mems.name}")
    sim = simulate_array(Static(), calibs, mems, duration_s, rate_hz, seed, truth_rate_hz=0)
    names = [c.name for c in calibs]
    gyro = np.stack([sim.imus[n].gyro for n in names], axis=1)
    accel = np.stack([sim.imus[n].accel for n in names], axis=1)
    steps.update()
    steps.set_postfix_str(f"simulating {tactical.name}")
    tsim = simulate_array(
        Static(), calibs[:1], tactical, tactical_duration_s, rate_hz, seed + 1, truth_rate_hz=0
    )
    steps.update()

    member_fits = {}
    for k, name in enumerate(names):
        steps.set_postfix_str(f"fitting {name}")
        member_fits[name] = _fit_record(gyro[:, k], accel[:, k], rate_hz, f"simulated {name}")
        steps.update()
    steps.set_postfix_str("fitting tactical")
    timu = tsim.imus[names[0]]
    tactical_fits = _fit_record(timu.gyro, timu.accel, rate_hz, "simulated tactical IMU")
    steps.update()

    truth = _preset_densities(mems)
    rows = [
        _row_from_fits(f"MEMS ({mems_preset}, one IMU)", "mems", 1, member_fits[names[0]], None, truth),
        _row_from_fits(
            f"tactical ({tactical_preset})", "tactical", 1, tactical_fits, None, _preset_densities(tactical)
        ),
    ]
    members = member_densities(member_fits, names)
    for n in ns:
        steps.set_postfix_str(f"virtual IMU, N = {n}")
        if n == 1:
            fits, predicted, injected, rank = member_fits[names[0]], None, truth, None
        else:
            array = build_array(calibs[:n], reference)
            maps = array.maps()
            omega, a_v, _ = fuse_stacked(array, gyro[:, :n], accel[:, :n], maps)
            fits = _fit_record(omega, a_v, rate_hz, f"virtual IMU of {n}")
            sub = {q: v[:n] for q, v in members.items()}
            predicted = predict_virtual_noise(array, sub, maps).density
            injected = predict_virtual_noise(
                array, {q: np.tile(v, (n, 1)) for q, v in truth.items()}, maps
            ).density
            rank = maps.rank
        rows.append(_row_from_fits(f"virtual N={n}", "virtual", n, fits, predicted, injected, rank))
        steps.update()
    steps.close()
    config = {
        "n_values": ns,
        "layout": layout_name,
        "spacing_m": spacing,
        "reference": reference,
        "mems_preset": mems_preset,
        "tactical_preset": tactical_preset,
        "noise": "full preset" if full_noise else "white noise + bias random walk",
        "duration_s": duration_s,
        "tactical_duration_s": tactical_duration_s,
        "rate_hz": rate_hz,
        "seed": seed,
        "positions_m": [c.p_body_imu.tolist() for c in calibs],
        "mems_sources": list(mems.sources),
        "tactical_sources": list(tactical.sources),
    }
    return ScalingStudy(rows, config)


def compare_rows(study: ScalingStudy) -> list[dict]:
    """Per virtual row (N ≥ 2): fitted / predicted per quantity and axis (``None`` where the
    fit did not identify the term)."""
    out = []
    for r in study.rows:
        if r.kind != "virtual" or r.predicted is None:
            continue
        ratios = {}
        for q in QUANTITIES:
            ratio = r.fitted[q] / r.predicted[q]
            ratios[q] = [None if not np.isfinite(v) else float(v) for v in ratio]
        out.append({"n_imus": r.n_imus, "fitted_over_predicted": ratios})
    return out
