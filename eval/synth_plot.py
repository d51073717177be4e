"""The floor plan of a synthetic world with the path driven through it (``floorplan.png``)."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from vimu.core.sequence import PoseTrajectory
from vimu.datasets.synth.world import World


def plot_floorplan(path: str | PathLike, world: World, traj: PoseTrajectory, title: str) -> Path:
    """PNG at ``path``: what stands on the floor of ``world`` (walls, doors, boxes, pillars) seen
    from above, and the body path of ``traj`` (world x, y in m) with its start."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 6))
    floor = min(r.coord for r in world.rects if r.kind == "floor")
    for r in world.rects:
        if r.axis == 2 or r.lo[1] > floor + 0.5:
            continue  # floors, ceilings, tops, lintels: the plan shows what stands on the floor
        c = r.corners()
        color = {"wall": "0.2", "door": "tab:brown", "box": "tab:orange", "pillar": "tab:gray"}[r.kind]
        ax.plot(c[:2, 0], c[:2, 1], color=color, lw=1.5 if r.kind == "wall" else 1.0)
    p = traj.p_world_body
    ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=1.2, label=f"{traj.body} path")
    ax.plot(*p[0, :2], "o", color="tab:green", label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("world x [m]")
    ax.set_ylabel("world y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
