"""``vimu simulate``: a simulated multi-IMU recording in the MagPIE layout.

Writes ``imu1.csv .. imuN.csv`` (``t,gx,gy,gz,ax,ay,az``, t int ns, raw readings in each IMU's
frame), ``kalibr_imu_chain.yaml`` (the calibration the readings were made with, noise densities
from the preset), ``gt.txt`` (exact body pose in the world, TUM) and ``simulation.json`` (the
resolved configuration, the preset and its sources), so ``vimu fuse`` and ``vimu allan`` run on
the folder unchanged.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from vimu.argtypes import positive
from vimu.core.errors import VimuError
from vimu.fusion.presets import PRESETS  # numpy (the presets' values), not scipy

if TYPE_CHECKING:
    from vimu.core.types import ImuCalibration
    from vimu.fusion.motion import Motion

# The simulator, the motions and the writers are imported where they run: `vimu simulate
# --help` needs none of them (they bring scipy, ~0.7 s).

# A Unix-like epoch (2023-11-14) so stamps look like a recording's and stress float conversions.
DEFAULT_START_NS = 1_700_000_000_000_000_000
_DEFAULT_N = {"axes": 6, "cube": 8, "magpie": 5}


def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        description="Simulate an IMU array following the Kalibr IMU-chain model with white noise, bias "
        "random walk, bias instability, turn-on bias and quantization from a preset. LAYOUT is axes "
        "(the paper's code: IMUs 0.1 m apart along +-x,+-y,+-z), cube (corners, face centres, edge "
        "midpoints of a cube), "
        "magpie (the real rig's Kalibr calibration), or a FILE: a Kalibr IMU-chain YAML or a CSV with "
        "columns name,px,py,pz,qx,qy,qz,qw (p_body_imu in m, quaternion of R_body_imu).",
    )
    p.add_argument("--preset", default="mems", choices=sorted(PRESETS), help="IMU noise model (default mems)")
    p.add_argument(
        "--n",
        type=int,
        default=None,
        help="number of IMUs (default: 6 axes, 8 cube, 5 magpie, all of a file)",
    )
    p.add_argument("--layout", default="axes", help="axes | cube | magpie | FILE (default axes)")
    p.add_argument("--spacing", type=float, default=0.1, help="axes spacing / cube edge in m (default 0.1)")
    p.add_argument("--duration", type=positive("s"), default=60.0, help="seconds of data (default 60)")
    p.add_argument(
        "--rate", type=positive("Hz"), default=None, help="sample rate in Hz (default: the preset's)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed; the same seed reproduces every number")
    p.add_argument(
        "--motion",
        default="static",
        choices=("static", "twist", "spline", "handheld"),
        help="static; twist (constant body twist, see --twist); spline (ground robot on a hallway "
        "loop, 2 s still at the start); handheld (6-DoF walk on the loop)",
    )
    p.add_argument(
        "--twist",
        default="0,0,0.3,0.5,0,0",
        metavar="WX,WY,WZ,VX,VY,VZ",
        help="body-frame rad/s and m/s for --motion twist (default: a 1.67 m circle)",
    )
    p.add_argument(
        "--intrinsics",
        default="layout",
        choices=("layout", "ideal", "random"),
        help="scale-misalignment/C_gyro/g-sensitivity: as the layout gives them (ideal for axes/cube, "
        "Kalibr's for magpie/YAML), ideal, or random from the preset's tolerances",
    )
    p.add_argument(
        "--timing",
        default="sync",
        choices=("sync", "independent"),
        help="sync: ideal common clock; independent: random phase, clock ppm error and jitter per IMU",
    )
    p.add_argument("--jitter-ms", type=float, default=0.5, help="stamp jitter sigma for --timing independent")
    p.add_argument(
        "--ppm", type=float, default=20.0, help="clock-rate error sigma (ppm) for --timing independent"
    )
    p.add_argument(
        "--no-noise", action="store_true", help="exact readings (no stochastic errors, no quantization)"
    )
    p.add_argument("--start-ns", type=int, default=DEFAULT_START_NS, help="first stamp in ns")
    p.add_argument(
        "--truth-rate", type=float, default=200.0, help="ground-truth rate in Hz (> 0, capped at --rate)"
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="inject a fault IMU:KIND:CHANNELS:MAGNITUDE@START[-END] (repeatable; truth in faults.json)",
    )
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.set_defaults(run=run)


def _calibrations(args) -> tuple[list[ImuCalibration], str]:
    from vimu.datasets.simulation import read_layout_file
    from vimu.fusion import simulate as sim

    name = args.layout
    if name in sim.LAYOUTS:
        n = args.n or _DEFAULT_N[name]
        return sim.layout(name, n, spacing=args.spacing), name
    path = Path(name)
    calibs = read_layout_file(path)
    if args.n is not None:
        if not 1 <= args.n <= len(calibs):
            raise VimuError(f"has {len(calibs)} IMUs, asked for {args.n}", source=path, field="--n")
        calibs = calibs[: args.n]
    return calibs, str(path)


def _motion(args, start_ns: int) -> tuple[Motion, dict]:
    import numpy as np

    from vimu.fusion.motion import ConstantTwist, Static, ground_robot, hallway_loop, handheld

    if args.motion == "static":
        return Static(t0_ns=start_ns), {"kind": "static"}
    if args.motion == "twist":
        try:
            values = [float(v) for v in args.twist.split(",")]
        except ValueError:
            values = []
        if len(values) != 6:
            raise VimuError(f"expected 6 comma-separated numbers, got '{args.twist}'", field="--twist")
        return ConstantTwist(values[:3], values[3:], t0_ns=start_ns), {
            "kind": "constant twist",
            "omega_body_rad_s": values[:3],
            "v_body_m_s": values[3:],
        }
    # About 0.6 m/s around a 37 m hallway loop, as many laps as the duration needs.
    lap = hallway_loop()
    lap_length = float(np.sum(np.linalg.norm(np.diff(lap, axis=0), axis=1)))
    laps = max(1, int(round(0.6 * max(args.duration - 7.0, 0.0) / lap_length)))
    loop = hallway_loop(laps=laps)
    if args.motion == "spline":
        motion = ground_robot(loop, speed=None, duration_s=args.duration, t0_ns=start_ns)
    else:
        xyz = np.column_stack([loop, 1.3 + 0.08 * np.sin(np.arange(len(loop)) * 1.1)])
        motion = handheld(xyz, speed=None, duration_s=args.duration, t0_ns=start_ns)
    return motion, {
        "kind": f"{args.motion} on a hallway loop",
        "laps": laps,
        "nominal_speed_m_s": motion.law.cruise,
        "still_start_s": motion.law.still_start_s,
        "ramp_s": motion.law.ramp_s,
    }


def run(args) -> int:
    from vimu.core.constants import GRAVITY_WORLD
    from vimu.datasets.fault_truth import write_json
    from vimu.datasets.simulation import write_simulation
    from vimu.fusion import simulate as sim
    from vimu.fusion.faults import check_fault, inject, parse_fault
    from vimu.fusion.presets import get_preset

    preset = get_preset(args.preset)
    if not args.truth_rate > 0:
        raise VimuError(f"must be > 0, got {args.truth_rate}", field="--truth-rate")
    if args.n is not None and args.n < 1:
        raise VimuError("need at least one IMU", field="--n")
    calibs, layout_name = _calibrations(args)
    if args.intrinsics == "ideal":
        calibs = [sim.ideal_intrinsics(c) for c in calibs]
    elif args.intrinsics == "random":
        calibs = sim.randomize_intrinsics(calibs, preset, args.seed)
    faults = [parse_fault(s) for s in args.fault]
    for f in faults:  # checked before the (long) simulation
        check_fault(f, [c.name for c in calibs], dict.fromkeys([c.name for c in calibs], args.duration))
    motion, motion_info = _motion(args, args.start_ns)
    timing = (
        sim.Timing()
        if args.timing == "sync"
        else sim.Timing.independent(clock_ppm_sigma=args.ppm, stamp_jitter_s=args.jitter_ms * 1e-3)
    )
    result = sim.simulate_array(
        motion,
        calibs,
        preset,
        args.duration,
        args.rate,
        args.seed,
        timing=timing,
        start_ns=args.start_ns,
        noise=not args.no_noise,
        truth_rate_hz=args.truth_rate,
        progress=True,
    )
    truth = None
    if faults:
        result.imus, truth = inject(result.imus, faults, args.seed)
    config = {
        "preset": sim.preset_summary(preset),
        "layout": layout_name,
        "imus": {n: c.p_body_imu.tolist() for n, c in result.calibrations.items()},
        "intrinsics": args.intrinsics,
        "motion": motion_info,
        "duration_s": args.duration,
        "rate_hz": result.rate_hz,
        "seed": args.seed,
        "noise": not args.no_noise,
        "timing": {
            "mode": args.timing,
            "clock_ppm_sigma": timing.clock_ppm_sigma,
            "stamp_jitter_s": timing.stamp_jitter_s,
        },
        "start_ns": args.start_ns,
        "gravity_world_m_s2": GRAVITY_WORLD.tolist(),
        "faults": args.fault,
    }
    out = write_simulation(args.out, result, config)
    if truth is not None:
        write_json(out / "faults.json", truth)
    n = len(next(iter(result.imus.values())))
    d = preset.densities()
    print(
        f"simulated {len(result.imus)} x {preset.name} IMUs ({layout_name} layout), {n} samples each at "
        f"{result.rate_hz:g} Hz over {args.duration:g} s, motion {motion_info['kind']}, seed {args.seed}"
    )
    print(
        f"noise densities: gyro white {d.gyro_white:.3e} rad/sqrt(s), walk {d.gyro_walk:.3e} rad/s/sqrt(s); "
        f"accel white {d.accel_white:.3e} m/s/sqrt(s), walk {d.accel_walk:.3e} m/s^2/sqrt(s)"
    )
    print(
        f"wrote {', '.join(f'{n}.csv' for n in result.imus)}, kalibr_imu_chain.yaml, gt.txt, "
        f"simulation.json{', faults.json' if faults else ''} to {out}"
    )
    return 0
