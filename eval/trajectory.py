"""Trajectories for evaluation: vimu trajectories to evo's, and stamp association.

Evaluation works on evo's ``PoseTrajectory3D`` (poses ``T_world_body`` as 4×4 SE(3)
matrices, stamps as absolute float seconds), because alignment and metrics come from evo.
:func:`to_evo` is the one place where vimu's ``PoseTrajectory`` (int64 ns) crosses into evo's
convention. Absolute float seconds keep ~0.25 µs resolution at Unix-epoch stamps, far below
any association window.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike

import numpy as np
from evo.core import sync
from evo.core.trajectory import PoseTrajectory3D

from vimu.core.errors import VimuError
from vimu.core.sequence import PoseTrajectory

# Fewest associated poses an evaluation accepts: below this, Umeyama and statistics are noise.
MIN_MATCHES = 10


def to_evo(traj: PoseTrajectory, name: str | None = None) -> PoseTrajectory3D:
    """vimu ``PoseTrajectory`` (int64 ns, quaternions x,y,z,w) -> evo ``PoseTrajectory3D``.

    Stamps become absolute float seconds (evo's convention, as its TUM reader gives them),
    split into whole and fractional seconds so the conversion rounds once. Quaternions become
    evo's w-first order. ``meta`` carries ``source`` and the reader's ``repairs``.
    """
    whole, frac = np.divmod(traj.t_ns, 1_000_000_000)
    stamps = whole.astype(np.float64) + frac.astype(np.float64) * 1e-9
    quat_wxyz = np.roll(traj.q_world_body_xyzw, 1, axis=1)
    meta = {"source": traj.source, "repairs": dict(traj.repairs)}
    return PoseTrajectory3D(traj.p_world_body.copy(), quat_wxyz, stamps, meta=meta, name=name)


@dataclass(frozen=True)
class AssociatedPair:
    """Ground truth and estimate reduced to the same n stamps (evo nearest-time association).

    ``ref`` and ``est`` are evo trajectories with n poses each (each keeps its own stamps);
    ``n_ref``/``n_est`` are the pose counts before association, ``max_diff_s`` the largest
    accepted stamp difference [s], ``t_offset_est_gt_s`` the clock offset used:
    ``t_gt = t_est + t_offset_est_gt_s``.
    """

    ref: PoseTrajectory3D
    est: PoseTrajectory3D
    n_ref: int
    n_est: int
    max_diff_s: float
    t_offset_est_gt_s: float = 0.0

    @property
    def n_matched(self) -> int:
        return self.ref.num_poses


def associate(
    ref: PoseTrajectory3D,
    est: PoseTrajectory3D,
    max_diff_s: float = 0.01,
    *,
    ref_source: str | PathLike = "ground truth",
    est_source: str | PathLike = "estimate",
    min_matches: int = MIN_MATCHES,
    t_offset_est_gt_s: float = 0.0,
) -> AssociatedPair:
    """Associate stamps exactly as ``evo_ape``/``evo_rpe`` do (``traj_ref.sync_with(traj_est)``).

    ``t_offset_est_gt_s`` [s] is the estimate's clock offset, ``t_gt = t_est + offset``
    (evo's ``--t_offset``). Raises :class:`VimuError` naming the estimate when fewer than
    ``min_matches`` poses match within ``max_diff_s`` [s], with :func:`match_advice`.
    """
    try:
        ref_m, est_m = sync.associate_trajectories(ref, est, max_diff=max_diff_s, offset_2=t_offset_est_gt_s)
    except sync.SyncException as err:
        advice = match_advice(ref, est, 0, max_diff_s, t_offset_est_gt_s, min_matches)
        raise VimuError(
            f"no stamps match the ground truth within {max_diff_s} s ({ref_source}): {advice}",
            source=est_source,
            field="timestamp",
        ) from err
    if ref_m.num_poses < min_matches:
        advice = match_advice(ref, est, ref_m.num_poses, max_diff_s, t_offset_est_gt_s, min_matches)
        raise VimuError(
            f"only {ref_m.num_poses} of {est.num_poses} poses match the ground truth within "
            f"{max_diff_s} s, need >= {min_matches}: {advice}",
            source=est_source,
            field="timestamp",
        )
    return AssociatedPair(ref_m, est_m, ref.num_poses, est.num_poses, max_diff_s, t_offset_est_gt_s)


def match_advice(
    ref: PoseTrajectory3D,
    est: PoseTrajectory3D,
    n_matched: int,
    max_diff_s: float,
    t_offset_est_gt_s: float,
    min_matches: int = MIN_MATCHES,
) -> str:
    """What the count of matched poses says, and what would raise it.

    Three causes are told apart from the stamps (s): every pose of the sparser trajectory matched
    (too few poses: only a longer run helps), the estimate lies outside the ground truth's time
    span (a clock offset: ``--t-offset``), or its stamps fall between the ground truth's (the
    ``--max-diff`` that would match ``min_matches`` poses is computed).
    """
    t_est = est.timestamps + t_offset_est_gt_s
    t_ref = ref.timestamps
    n_sparse = min(est.num_poses, ref.num_poses)
    span = f"estimate {t_est[0]:.3f}..{t_est[-1]:.3f} s, ground truth {t_ref[0]:.3f}..{t_ref[-1]:.3f} s" + (
        f" with --t-offset {t_offset_est_gt_s:g}" if t_offset_est_gt_s else ""
    )
    if n_matched >= n_sparse:
        who, t = ("estimated", t_est) if est.num_poses <= ref.num_poses else ("ground-truth", t_ref)
        return (
            f"all {n_sparse} {who} poses matched, so --max-diff would not help; the {who} trajectory "
            f"holds too few poses ({n_sparse} over {t[-1] - t[0]:.1f} s): evaluate a longer run"
        )
    inside = int(np.count_nonzero((t_est >= t_ref[0] - max_diff_s) & (t_est <= t_ref[-1] + max_diff_s)))
    if inside < min_matches:
        return (
            f"{inside} of {est.num_poses} estimated poses fall within the ground truth's time span "
            f"({span}): the clocks differ; pass --t-offset (t_gt = t_est + S), "
            f"e.g. {t_ref[0] - est.timestamps[0]:.3f} to start both together"
        )
    # Distance of every estimated stamp to its nearest ground-truth stamp.
    k = np.clip(np.searchsorted(t_ref, t_est), 1, t_ref.size - 1)
    nearest = np.minimum(np.abs(t_est - t_ref[k - 1]), np.abs(t_ref[k] - t_est))
    need = float(np.sort(nearest)[min_matches - 1])
    return (
        f"{inside} estimated poses lie within the ground truth's span but their stamps fall between its "
        f"poses (nearest ground-truth stamp: median {np.median(nearest):.3g} s away); --max-diff "
        f"{need * 1.01:.3g} would match at least {min_matches} ({span})"
    )
