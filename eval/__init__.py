"""Evaluation against ground truth, built on evo.

Core (no file I/O): :mod:`vimu.eval.trajectory` (evo trajectories, stamp association),
:mod:`vimu.eval.align` (SE(3), Sim(3), position + yaw, first pose), :mod:`vimu.eval.metrics`
(APE/ATE, RPE over travelled distance, KITTI-style segment errors, metric dataclasses);
:mod:`vimu.eval.frames` (which frame estimate and ground truth describe, the extrinsic between).
I/O and presentation: :mod:`vimu.eval.runs`
(run folders and their labels), :mod:`vimu.eval.plots` (PNG figures), :mod:`vimu.eval.report`
(``metrics.json``, ``report.md``, ``report.html``), :mod:`vimu.eval.compare` (all of it in one
call: :func:`evaluate_runs`). The ``vimu eval`` and ``vimu demo`` commands sit on top.
"""


def __getattr__(name: str):
    # ``vimu.eval.evaluate_runs`` without importing evo and matplotlib with the package.
    if name in ("evaluate_runs", "Comparison"):
        from vimu.eval import compare

        return getattr(compare, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
