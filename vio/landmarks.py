"""Landmarks from tracks: triangulation robust to one bad view, an acceptance gate that widens
with the pose's uncertainty, and geometry from the images when the IMU prediction is off.

The back end used to triangulate a track from the IMU-propagated keyframe poses and accept
it only if every reprojection was within 3 px. On real IMUs that prediction is a few pixels
off after a fraction of a second without visual updates, and then no landmark is ever
created again: the run stays IMU-only. Three things here keep it from locking up:

- ``gate_px``: the acceptance gate of a view grows with the time since the last keyframe the
  camera constrained (OpenVINS and Kimera gate on the measurement's covariance; the time
  since the last visual update is the cheap stand-in: position error grows with it).
- ``triangulate``: DLT + Gauss–Newton over all views; if one view misses its gate (an
  IMU-only keyframe, a KLT slip), it is left out and the rest triangulated again.
- ``pnp``: the new keyframe's camera pose from live landmarks (OpenCV's P3P in RANSAC, then
  iterative refinement of the inliers), used instead of the IMU prediction when that
  prediction disagrees with the landmarks (VINS-Mono's PnP of a new frame against the map).

Poses are GTSAM ``Pose3`` ``T_world_cam``; uv are undistorted pinhole pixels; K (3, 3) px.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import gtsam
import numpy as np


@dataclass
class Track:
    """Keyframe observations of one front-end track waiting to become a landmark:
    (keyframe index, uv (2,) px); ``landmark`` its landmark index once it is one."""

    observations: list[tuple[int, np.ndarray]] = field(default_factory=list)
    landmark: int | None = None


def gate_px(base_px: float, since_visual_s: float, growth_s: float, max_px: float) -> float:
    """Acceptance gate of a view whose pose has had no visual update for ``since_visual_s``:
    ``base_px`` right after one, growing linearly (one ``base_px`` per ``growth_s``), capped."""
    return float(min(base_px * (1.0 + max(since_visual_s, 0.0) / growth_s), max(max_px, base_px)))


@dataclass(frozen=True)
class Triangulated:
    """point (3,) m in world; kept (n,) bool, the views it was triangulated from (all but at
    most one); errors (n,) px, reprojection in every view."""

    point: np.ndarray
    kept: np.ndarray
    errors: np.ndarray


def _solve(cams: list[gtsam.Pose3], cal: gtsam.Cal3_S2, zs: list[np.ndarray]) -> np.ndarray | None:
    try:
        return np.asarray(
            gtsam.triangulatePoint3(gtsam.Pose3Vector(cams), cal, gtsam.Point2Vector(zs), 1e-9, True)
        )
    except RuntimeError:
        return None


def _errors(cams, cal, zs, point, min_depth, max_depth) -> np.ndarray:
    """Reprojection error per view, px; inf where the point is outside the depth range."""
    out = np.empty(len(cams))
    for k, (c, z) in enumerate(zip(cams, zs, strict=True)):
        depth = c.transformTo(point)[2]
        if not min_depth <= depth <= max_depth:
            out[k] = np.inf
        else:
            out[k] = np.linalg.norm(gtsam.PinholeCameraCal3_S2(c, cal).project(point) - z)
    return out


def triangulate(
    cams: list[gtsam.Pose3],
    cal: gtsam.Cal3_S2,
    zs: list[np.ndarray],
    gates: np.ndarray,
    min_depth: float,
    max_depth: float,
) -> Triangulated | None:
    """Triangulate one track from ``cams`` (``T_world_cam``) and pixels ``zs``; accept it if
    every kept view is within its gate (px, (n,)) and depth range. With three or more views,
    one view that misses its gate is left out and the point triangulated from the rest."""
    gates = np.asarray(gates, dtype=float)
    point = _solve(cams, cal, zs)
    if point is None:
        return None
    err = _errors(cams, cal, zs, point, min_depth, max_depth)
    kept = np.ones(len(cams), bool)
    if np.all(err <= gates):
        return Triangulated(point, kept, err)
    if len(cams) < 3:
        return None
    worst = int(np.argmax(err / gates))
    kept[worst] = False
    idx = np.flatnonzero(kept)
    point = _solve([cams[k] for k in idx], cal, [zs[k] for k in idx])
    if point is None:
        return None
    err = _errors(cams, cal, zs, point, min_depth, max_depth)
    if np.all(err[kept] <= gates[kept]):
        return Triangulated(point, kept, err)
    return None


@dataclass(frozen=True)
class PnpResult:
    """The camera pose ``T_world_cam`` from landmarks, its inliers (n,) bool and their median
    reprojection error [px]."""

    pose: gtsam.Pose3
    inliers: np.ndarray
    median_px: float


def reprojection_px(pose: gtsam.Pose3, K: np.ndarray, points: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Errors (n,) px of world ``points`` (n, 3) seen at ``uv`` (n, 2) from ``T_world_cam``;
    inf behind the camera."""
    R = pose.rotation().matrix()
    pc = (points - pose.translation()) @ R  # world → camera: Rᵀ (p − t), row-wise
    z = pc[:, 2]
    proj = (pc[:, :2] / np.where(z > 1e-6, z, 1.0)[:, None]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    err = np.linalg.norm(proj - uv, axis=1)
    return np.where(z > 1e-6, err, np.inf)


def pnp(
    points: np.ndarray, uv: np.ndarray, K: np.ndarray, threshold_px: float, min_inliers: int
) -> PnpResult | None:
    """Camera pose from ``points`` (n, 3) m in world seen at ``uv`` (n, 2) px: P3P in RANSAC
    (OpenCV), refined on the inliers. None with fewer than ``min_inliers`` inliers."""
    if len(points) < max(min_inliers, 4):
        return None
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        points.astype(np.float64),
        uv.astype(np.float64),
        K,
        None,
        reprojectionError=threshold_px,
        iterationsCount=100,
        confidence=0.999,
        flags=cv2.SOLVEPNP_AP3P,
    )
    if not ok or inl is None or len(inl) < min_inliers:
        return None
    inl = inl.ravel()
    rvec, tvec = cv2.solvePnPRefineLM(points[inl], uv[inl].astype(np.float64), K, None, rvec, tvec)
    R_cam_world = cv2.Rodrigues(rvec)[0]
    pose = gtsam.Pose3(gtsam.Rot3(R_cam_world.T), -R_cam_world.T @ tvec.ravel())
    err = reprojection_px(pose, K, points, uv)
    inliers = err <= threshold_px
    if inliers.sum() < min_inliers:
        return None
    return PnpResult(pose, inliers, float(np.median(err[inliers])))
