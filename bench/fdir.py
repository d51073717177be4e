"""FDIR Monte Carlo: detection, isolation, delay and false alarms per fault kind, two geometries.

    python bench/fdir.py [--runs 200] [--hours 10] [--persistence 15/20] [--seed 0] [--test bias]
                          [--also-10x] [--also-1of1]

Each run: 25 s at 105 Hz of a rigid body rotating and accelerating smoothly (random sinusoids),
measured by every IMU of the array through the fusion's own model (ω_m = N ω,
a_m = N a + Y α + S(ω)) with white noise (MagPIE: each rig IMU's own Allan fit, cube: the ``mems``
preset) and a random constant bias per IMU and axis (the baseline must absorb it). One fault per
run on a random IMU and axis, starting at a random time in [12, 18] s, injected with
``vimu.fusion.faults``. Bias steps are 5× that channel's per-sample parity σ. FDIR whitens with the
true σ. Then a fault-free record of ``--hours`` per geometry (and with --also-10x at 10× the target) gives
the false-alarm rate per sensor (latched episodes per hour), printed as one table at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings

import numpy as np
from tqdm import tqdm

from vimu.core.types import ImuSamples
from vimu.fusion import fdir
from vimu.fusion.array import build_array
from vimu.fusion.faults import CHANNELS, apply_fault, parse_fault
from vimu.fusion.presets import get_preset, magpie_allan_presets, magpie_calibrations
from vimu.fusion.simulate import cube_layout, ideal_intrinsics

RATE = 105.0
DURATION = 25.0
KINDS = ("bias-gyro", "bias-accel", "ramp", "stuck", "spikes", "noise", "scale", "saturation", "dropout")


def geometry(name: str):
    if name == "magpie":
        calibs = [ideal_intrinsics(c) for c in magpie_calibrations(5)]
        pres = magpie_allan_presets()
        sg = np.array([pres[c.name].gyro.white for c in calibs]) * np.sqrt(RATE)
        sa = np.array([pres[c.name].accel.white for c in calibs]) * np.sqrt(RATE)
    else:
        calibs = cube_layout(6, 0.1)
        p = get_preset("mems")
        sg = np.tile(p.gyro.white, (6, 1)) * np.sqrt(RATE)
        sa = np.tile(p.accel.white, (6, 1)) * np.sqrt(RATE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        array = build_array(calibs, "centroid")
        array.check_observability()
    return array, sg, sa


def motion(t: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ω, α, a) (n, 3) smooth random motion: sinusoids of 0.1–1 Hz."""
    f = rng.uniform(0.1, 1.0, (3, 3))
    ph = rng.uniform(0, 2 * np.pi, (3, 3))
    amp_w, amp_a = rng.uniform(0.1, 0.6, 3), rng.uniform(0.2, 1.5, 3)
    arg = 2 * np.pi * f[0] * t[:, None] + ph[0]
    w = amp_w * np.sin(arg)
    alpha = amp_w * 2 * np.pi * f[0] * np.cos(arg)
    a = amp_a * np.sin(2 * np.pi * f[1] * t[:, None] + ph[1]) + np.array([0.0, 0.0, 9.81])
    return w, alpha, a


def measurements(array, sg, sa, n: int, rng) -> fdir.Stacks:
    t = np.arange(n) / RATE
    w, alpha, a = motion(t, rng)
    N = len(array)
    R = array.R_imu_virtual
    Y = array.Y.reshape(N, 3, 3)
    S = array.centripetal(w)
    G = np.einsum("kij,nj->nki", R, w) + rng.standard_normal((n, N, 3)) * sg + rng.normal(0, 0.01, (N, 3))
    A = (
        np.einsum("kij,nj->nki", R, a)
        + np.einsum("kij,nj->nki", Y, alpha)
        + S
        + rng.standard_normal((n, N, 3)) * sa
        + rng.normal(0, 0.05, (N, 3))
    )
    t_ns = np.round(t * 1e9).astype(np.int64)
    return fdir.Stacks(t_ns, G, A, np.ones((n, N), dtype=bool), np.ones(N))


def fault_spec(kind: str, imu: str, ch: str, start: float, sigma_p: float, sigma: float, st, i, c) -> str:
    if kind.startswith("bias"):
        return f"{imu}:bias:{ch}:{5 * sigma_p}@{start}"
    if kind == "ramp":
        return f"{imu}:ramp:{ch}:{5 * sigma_p}@{start}"  # 5 σp per second
    if kind == "stuck":
        return f"{imu}:stuck:{ch}:0@{start}"
    if kind == "spikes":
        return f"{imu}:spikes:{ch}:{20 * sigma_p}@{start}"
    if kind == "noise":
        return f"{imu}:noise:{ch}:{3 * sigma}@{start}"
    if kind == "scale":
        return f"{imu}:scale:{ch}:0.05@{start}"
    if kind == "saturation":
        values = (st.gyro if c < 3 else st.accel)[:, i, c % 3]
        return f"{imu}:saturation:{ch}:{0.6 * np.abs(values).max()}@{start}"
    return f"{imu}:dropout:all:0@{start}-{start + 1}"


def one_run(array, sg, sa, kind: str, rng, config) -> dict:
    n = int(DURATION * RATE)
    st = measurements(array, sg, sa, n, rng)
    i = int(rng.integers(len(array)))
    c = {"bias-gyro": int(rng.integers(3)), "bias-accel": 3 + int(rng.integers(3))}.get(
        kind, int(rng.integers(6))
    )
    imu, ch = array.names[i], CHANNELS[c]
    sensor = "gyro" if c < 3 else "accel"
    model = fdir.parity_model(array, sensor, sg if c < 3 else sa)
    sigma_p = float(model.parity_sigma()[i, c % 3])
    start = float(np.round(rng.uniform(12, 18), 3))
    spec = parse_fault(
        fault_spec(kind, imu, ch, start, sigma_p, float((sg if c < 3 else sa)[i, c % 3]), st, i, c)
    )
    smp = ImuSamples(st.t_ns, st.gyro[:, i].copy(), st.accel[:, i].copy(), imu, imu)
    out, truth = apply_fault(smp, spec, int(st.t_ns[0]), seed=int(rng.integers(1 << 30)))
    keep = np.isin(st.t_ns, out.t_ns)
    st.gyro[keep, i], st.accel[keep, i] = out.gyro, out.accel
    st.gyro[~keep, i] = st.accel[~keep, i] = np.nan
    st.valid[~keep, i] = False
    res = fdir.run_fdir(array, st, sg, sa, config)
    t0 = truth["start_ns"]
    faults = [e for e in res.events if e.kind == "fault"]
    false = [e for e in faults if e.t_ns < t0]
    hits = [e for e in faults if e.t_ns >= t0]
    first = hits[0] if hits else None
    return {
        "kind": kind,
        "detected": first is not None,
        "delay": None if first is None else (first.t_ns - t0) * 1e-9,
        "correct": first is not None and first.imu == imu,
        "right_sensor": first is not None and first.sensor == sensor,
        "false": len(false),
    }


def far_hours(array, sg, sa, hours: float, config, rng) -> dict:
    """Latched-alarm episodes per hour per sensor on a fault-free record (full array throughout)."""
    n = int(hours * 3600 * RATE)
    L = max(1, int(round(config.window_s * RATE)))
    Bn, Bmin = int(round(config.baseline_s * RATE)), int(round(config.min_baseline_s * RATE))
    k, m = config.persistence
    chunk = 1 << 18
    everyone = np.ones(len(array), dtype=bool)
    counts = dict.fromkeys(fdir.SENSORS, 0)
    last = dict.fromkeys(fdir.SENSORS, False)
    for lo in tqdm(range(0, n, chunk), desc="fault-free", unit="chunk"):
        hi = min(n, lo + chunk)
        st = measurements(array, sg, sa, hi - lo + L + Bn, rng)  # its own motion, history included
        for sensor, sig in (("gyro", sg), ("accel", sa)):
            model = fdir.parity_model(array, sensor, sig)
            th = fdir.Thresholds.make(
                config.far_per_hour, RATE, L, model.dof, config.tests, config.persistence, model
            )
            p, ok = fdir._parity(model, array, everyone, st, 0, st.t_ns.shape[0], everyone)
            s = fdir.statistic(model, th, p, ok, Bn, Bmin, adaptive=config.adaptive)
            r = s.ratio()[L + Bn :]
            latched = fdir._windowed((r > 1).astype(np.int64), m) >= k
            edges = np.flatnonzero(latched[1:] & ~latched[:-1]).size + int(latched[0] and not last[sensor])
            counts[sensor] += edges
            last[sensor] = bool(latched[-1])
    return {s: c / hours for s, c in counts.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--hours", type=float, default=10.0)
    ap.add_argument("--far", type=float, default=1.0)
    ap.add_argument("--persistence", default=None, help="K/N (default: the library default)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--test", default=None, help="bias, chi2, both or variance (default: bias)")
    ap.add_argument("--also-10x", action="store_true", help="false alarms at 10× the target too")
    ap.add_argument("--also-1of1", action="store_true", help="false alarms without persistence too")
    args = ap.parse_args()
    base = fdir.FdirConfig(far_per_hour=args.far)
    if args.persistence:
        k, m = (int(v) for v in args.persistence.split("/"))
        base = dataclasses.replace(base, persistence=(k, m))
    if args.test:
        base = dataclasses.replace(base, tests=args.test)
    print(f"config: {base}")
    rng = np.random.default_rng(args.seed)
    far_rows: list[str] = []
    for geo in ("magpie", "cube6"):
        array, sg, sa = geometry(geo)
        print(f"\n## {geo}: {len(array)} IMUs, {args.runs} runs per kind, {DURATION:g} s at {RATE:g} Hz")
        head = "| fault | Pd | Pd ≤ 0.2 s | right IMU | right sensor | median delay s | 95% delay s"
        print(head + " | false alarms |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        t_start = time.perf_counter()
        for kind in filter(None, args.kinds.split(",")):
            rows = [
                one_run(array, sg, sa, kind, rng, base)
                for _ in tqdm(range(args.runs), desc=kind, leave=False)
            ]
            det = np.array([r["detected"] for r in rows])
            delays = np.array([r["delay"] for r in rows if r["delay"] is not None])
            fast = np.array([r["delay"] is not None and r["delay"] <= 0.2 for r in rows])
            cor = np.array([r["correct"] for r in rows])
            sen = np.array([r["right_sensor"] for r in rows])
            med = f"{np.median(delays):.3f}" if delays.size else "-"
            q95 = f"{np.quantile(delays, 0.95):.3f}" if delays.size else "-"
            print(
                f"| {kind} | {det.mean():.3f} | {fast.mean():.3f} | "
                f"{cor[det].mean() if det.any() else 0:.3f} | {sen[det].mean() if det.any() else 0:.3f} | "
                f"{med} | {q95} | {sum(r['false'] for r in rows)} |"
            )
        print(f"({time.perf_counter() - t_start:.0f} s)")
        if args.hours > 0:
            far_rows.extend(false_alarm_rows(geo, array, sg, sa, args, base, rng))
    if far_rows:
        print(
            f"\n## False alarms, fault-free, {args.hours:g} h per row (latched episodes per hour per sensor)"
        )
        print("| geometry | persistence | target /h | gyro /h | gyro / target | accel /h | accel / target |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for row in far_rows:
            print(row)


def false_alarm_rows(geo, array, sg, sa, args, base, rng) -> list[str]:
    rows = []
    for persistence in dict.fromkeys([base.persistence, *([(1, 1)] if args.also_1of1 else [])]):
        for far in (args.far, *([10 * args.far] if args.also_10x else [])):
            cfg = dataclasses.replace(base, far_per_hour=far, persistence=persistence)
            t_start = time.perf_counter()
            rates = far_hours(array, sg, sa, args.hours, cfg, rng)
            g, a = rates["gyro"], rates["accel"]
            rows.append(
                f"| {geo} | {persistence[0]} of {persistence[1]} | {far:g} | {g:.2f} | {g / far:.2f} | "
                f"{a:.2f} | {a / far:.2f} |"
            )
            print(rows[-1], f"({time.perf_counter() - t_start:.0f} s)")
    return rows


if __name__ == "__main__":
    main()
