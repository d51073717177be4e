"""What the semi-synthetic bench scripts share: the IMU sources compared, loading a
`vimu synth --imu-from` folder as `vimu run` does, and ATE after SE(3) and after Sim(3)."""

from __future__ import annotations

import warnings

from vimu.eval.metrics import evaluate
from vimu.eval.trajectory import to_evo
from vimu.runs import build_source, load_sequence
from vimu.vio.config import resolve

SOURCES = {"imu1": {"single": "imu1"}, "virtual": {"virtual": ["imu1", "imu2", "imu3", "imu4", "imu5"]}}


def load(folder: str, spec: dict, sets: list[str] | tuple[str, ...] = ("run.duration_s=null",)):
    """(run config, sequence, IMU source) of ``folder`` (an ASL folder) with source ``spec``."""
    config = resolve({"dataset": {"path": folder, "format": "asl"}, "imu_source": spec}, list(sets))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seq = load_sequence(config, progress=False)
        return config, seq, build_source(seq, config)


def se3_sim3(seq, result, label: str = "estimate"):
    """Metrics of ``result``'s trajectory against ``seq``'s truth after SE(3) and after Sim(3)."""
    gt, est = to_evo(seq.ground_truth), to_evo(result.trajectory)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # RPE distances longer than a short segment
        return (
            evaluate(gt, est, label=label, alignment="se3").metrics,
            evaluate(gt, est, label=label, alignment="sim3").metrics,
        )
