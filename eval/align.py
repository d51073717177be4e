"""Align an estimated trajectory to ground truth: SE(3), Sim(3) (evo's Umeyama), position + yaw, or
the first pose (evo's ``--align_origin``).

Every alignment is a similarity ``p_gt = s·R·p_est + t`` from the estimate's world frame into
the ground truth's, applied from the left to the estimate's poses, as ``evo_ape -a`` / ``-as``
do. Position + yaw (4-DoF: translation and a rotation about the gravity-aligned world Z axis)
is the right choice for visual-inertial odometry, whose roll and pitch are observable through
gravity; evo has no such constraint, so :func:`umeyama_posyaw` supplies it and evo applies it.
It is ``vimu eval``'s default. Origin alignment maps the estimate's first pose onto the ground
truth's (``T = T_gt,0 · T_est,0⁻¹``): nothing is fitted, so the error grows from zero at the start
as the drift of a dead-reckoned or odometry track does.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from enum import Enum

import numpy as np
from evo.core import geometry, lie_algebra
from evo.core.trajectory import PoseTrajectory3D

from vimu.core.errors import VimuError


class Alignment(str, Enum):
    """Which transform is estimated between estimate and ground truth."""

    NONE = "none"  # estimate already in the ground-truth frame
    SE3 = "se3"  # rotation + translation (evo_ape -a)
    SIM3 = "sim3"  # rotation + translation + scale (evo_ape -as)
    POSYAW = "posyaw"  # translation + rotation about world Z (4-DoF)
    ORIGIN = "origin"  # first estimated pose onto the first matched ground-truth pose (evo --align_origin)


@dataclass(frozen=True)
class AlignmentResult:
    """The transform that maps estimate positions into the ground-truth world: ``p ↦ s·R·p + t``.

    method: the :class:`Alignment` used; R: (3, 3) rotation; t: (3,) m; scale: unitless
    (1 unless Sim(3)); n_used: poses that entered the fit.
    """

    method: Alignment
    R: np.ndarray
    t: np.ndarray
    scale: float
    n_used: int

    @property
    def yaw_rad(self) -> float:
        """Rotation about world Z, rad (the full rotation's heading part)."""
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))

    @property
    def sim3(self) -> np.ndarray:
        """(4, 4) similarity matrix, the form evo stores as ``alignment_transformation_sim3``."""
        return lie_algebra.sim3(self.R, self.t, self.scale)


def umeyama_posyaw(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``R_z(ψ), t`` minimizing ``Σ‖y_i − (R_z(ψ) x_i + t)‖²``.

    x, y: (3, n) m, estimate and reference points (column per point, evo's Umeyama layout).
    Returns (R (3, 3), t (3,)). Closed form: with centred points the z part of the cost does
    not depend on ψ, and the xy part is maximized by ``ψ = atan2(Σ x×y, Σ x·y)`` over the
    planar components.
    """
    if x.shape != y.shape or x.shape[0] != 3:
        raise ValueError(f"need two (3, n) point sets, got {x.shape} and {y.shape}")
    mean_x = x.mean(axis=1)
    mean_y = y.mean(axis=1)
    xc = x - mean_x[:, None]
    yc = y - mean_y[:, None]
    dot = float(np.sum(xc[0] * yc[0] + xc[1] * yc[1]))
    cross = float(np.sum(xc[0] * yc[1] - xc[1] * yc[0]))
    # Both sums vanish when the estimate has no planar extent: the heading is unobservable.
    scale = max(np.sum(xc[:2] ** 2), np.sum(yc[:2] ** 2))
    if np.hypot(dot, cross) <= 1e-12 * max(scale, 1e-300):
        raise geometry.GeometryException("no horizontal motion: yaw alignment is not possible")
    yaw = np.arctan2(cross, dot)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R, mean_y - R @ mean_x


def align(
    ref: PoseTrajectory3D,
    est: PoseTrajectory3D,
    method: Alignment | str = Alignment.SE3,
    *,
    source: str = "estimate",
) -> tuple[PoseTrajectory3D, AlignmentResult]:
    """Return a copy of ``est`` aligned to ``ref`` (same length, associated) and the transform.

    SE(3)/Sim(3) call evo's ``PosePath3D.align`` (Umeyama), exactly like ``evo_ape -a [-s]``;
    position + yaw fits :func:`umeyama_posyaw` and applies it with evo's ``transform``; origin is
    evo's ``align_origin`` (``evo_ape --align_origin``).
    Degenerate geometry (e.g. a standing or straight-line estimate) raises :class:`VimuError`.
    """
    method = Alignment(method)
    aligned = copy.deepcopy(est)
    n = est.num_poses
    try:
        if method is Alignment.NONE:
            R, t, s = np.eye(3), np.zeros(3), 1.0
        elif method is Alignment.ORIGIN:
            T = aligned.align_origin(ref)
            R, t, s = T[:3, :3], T[:3, 3], 1.0
        elif method is Alignment.POSYAW:
            R, t = umeyama_posyaw(est.positions_xyz.T, ref.positions_xyz.T)
            s = 1.0
            aligned.transform(lie_algebra.se3(R, t))
        else:
            R, t, s = aligned.align(ref, correct_scale=method is Alignment.SIM3)
    except geometry.GeometryException as err:
        raise VimuError(
            f"{method.value} alignment failed on {n} matched poses: {err} (the path needs extent "
            f"in more than one direction)",
            source=source,
        ) from err
    return aligned, AlignmentResult(method, np.asarray(R), np.asarray(t), float(s), n)
