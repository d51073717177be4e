"""ATE/APE and RPE of one estimated trajectory against ground truth, computed with evo.

evo associates, aligns, picks the RPE pairs and builds the error poses (``evo.core.metrics``);
vimu only takes the rotation angles of those error poses in one vectorized call instead of
evo's per-pose loop. The numbers therefore agree with evo's command-line tools::

    evo_ape tum GT EST -a [-s] [-r angle_rad] --t_max_diff MAX_DIFF
    evo_rpe tum GT EST -a [-s] [-r angle_rad] --t_max_diff MAX_DIFF \\
        --delta D --delta_unit m --all_pairs --pairs_from_reference

RPE pairs are chosen on the ground truth's travelled distance (``--pairs_from_reference``):
every pose i is paired with the later pose whose travelled distance from i is closest to D,
within evo's default tolerance of 10 % of D. Choosing them on the reference makes every
configuration use the same segments, whatever its own scale error. Translations are in m,
rotations in rad (degrees only in the human-facing report).

KITTI-style relative error (:func:`segment_errors`): the same RPE over segments of 10, 20, 30, 40
and 50 % of the matched ground-truth path, each pair's error divided by its length: translation in
% and rotation in deg/100 m, averaged over all pairs of that length (the KITTI odometry benchmark's
definition, on segments scaled to the path instead of its fixed 100..800 m). A percentage of a
path shorter than :data:`MIN_PATH_PCT_M` measures alignment and noise, not drift: neither the ATE
in % of path nor the segment errors are given for one, with the reason.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from evo.core import lie_algebra
from evo.core import metrics as evo_metrics
from evo.core.trajectory import PoseTrajectory3D

from vimu.eval.align import Alignment, AlignmentResult, align
from vimu.eval.frames import Frames
from vimu.eval.trajectory import AssociatedPair, associate

DEFAULT_DELTAS_M: tuple[float, ...] = (1.0, 5.0, 10.0)
# evo's default relative tolerance on the travelled distance of an RPE pair.
RPE_REL_TOL = 0.1
#: Shortest matched ground-truth path [m] whose percentages are reported (ATE % of path, segments).
MIN_PATH_PCT_M = 10.0
#: KITTI-style segment lengths as fractions of the matched ground-truth path.
SEGMENT_FRACTIONS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5)


@dataclass(frozen=True)
class ErrorStats:
    """Summary of an error series (evo's statistics), in the unit the field name states."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    n: int

    @classmethod
    def of(cls, errors: np.ndarray) -> ErrorStats:
        """Statistics of an (n,) error series, with evo's definitions (population std)."""
        e = np.asarray(errors, dtype=float)
        return cls(
            rmse=float(np.sqrt(np.mean(e**2))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            n=int(e.size),
        )


@dataclass(frozen=True)
class RpeStats:
    """RPE over pose pairs about ``delta_m`` of travelled ground-truth distance apart.

    trans_m: translation error [m]; rot_rad: rotation angle error [rad]. Both are ``None``
    (and ``note`` says why) when the matched path holds no pair of that length.
    """

    delta_m: float
    n_pairs: int
    trans_m: ErrorStats | None
    rot_rad: ErrorStats | None
    note: str = ""


@dataclass(frozen=True)
class SegmentError:
    """KITTI-style error over segments of ``length_m`` (``fraction`` of the matched path).

    trans_pct: mean of ‖t(E)‖ / length, %; rot_deg_per_100m: mean of angle(E) / length, deg/100 m
    (None when the frames do not allow rotations to be compared); n_pairs: pose pairs used.
    """

    fraction: float
    length_m: float
    n_pairs: int
    trans_pct: float
    rot_deg_per_100m: float | None


@dataclass(frozen=True)
class ConfigurationMetrics:
    """Everything ``metrics.json`` reports for one configuration (one run folder).

    Counts are poses; ``duration_s`` and ``gt_path_length_m`` cover the matched ground truth.
    ``align_*`` describe ``p_ref = s·R·p_est + t`` (``align_sim3`` the 4×4 matrix, row-major);
    ``est_repairs`` the documented repairs the estimate's reader applied;
    ``ate_rmse_pct_of_path`` the ATE RMSE in % of ``gt_path_length_m`` (NaN if it is 0), with
    ``pct_note`` saying why it (and ``segments``) is not meaningful for a path shorter than
    :data:`MIN_PATH_PCT_M`; ``frames`` the frames compared (:class:`vimu.eval.frames.Frames`), whose
    ``rotation_comparable`` false means ``ape_rot_rad`` and ``rpe`` measure the mounting, not the
    estimate; ``segments`` the KITTI-style errors.
    """

    label: str
    source: str
    n_gt: int
    n_est: int
    n_matched: int
    max_diff_s: float
    t_offset_est_gt_s: float
    duration_s: float
    gt_path_length_m: float
    alignment: str
    align_scale: float
    align_yaw_rad: float
    align_t_m: list[float]
    align_sim3: list[list[float]]
    est_repairs: dict[str, int]
    ape_trans_m: ErrorStats
    ape_rot_rad: ErrorStats
    ate_rmse_pct_of_path: float | None
    rpe: list[RpeStats] = field(default_factory=list)
    pct_note: str = ""
    frames: dict = field(default_factory=lambda: Frames().to_dict())
    segments: list[SegmentError] = field(default_factory=list)

    @property
    def rotation_comparable(self) -> bool:
        return bool(self.frames.get("rotation_comparable", True))

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Evaluation:
    """Metrics plus the series that plots need (all over the n matched poses).

    t_s: (n,) s since the ground truth's first stamp; gt_xyz, est_xyz: (n, 3) m, ground truth and
    aligned estimate in the ground-truth world; ape_trans_m: (n,) m; ape_rot_rad: (n,) rad;
    rpe_trans_m / rpe_rot_rad: delta [m] -> (pairs,) errors, for deltas that had pairs;
    distance_m: (n,) m, ground-truth distance travelled since the first matched pose;
    ref, est_aligned: the matched ground truth and the aligned estimate (evo, ``T_world_frame``);
    segment_trans_pct / segment_rot_deg_per_100m: segment length [m] -> (pairs,) KITTI-style errors.
    """

    metrics: ConfigurationMetrics
    alignment: AlignmentResult
    t_s: np.ndarray
    gt_xyz: np.ndarray
    est_xyz: np.ndarray
    ape_trans_m: np.ndarray
    ape_rot_rad: np.ndarray
    rpe_trans_m: dict[float, np.ndarray]
    rpe_rot_rad: dict[float, np.ndarray]
    distance_m: np.ndarray | None = None
    ref: PoseTrajectory3D | None = None
    est_aligned: PoseTrajectory3D | None = None
    segment_trans_pct: dict[float, np.ndarray] = field(default_factory=dict)
    segment_rot_deg_per_100m: dict[float, np.ndarray] = field(default_factory=dict)


def segment_lengths(path_m: float, fractions: Sequence[float] = SEGMENT_FRACTIONS) -> list[float]:
    """Segment lengths [m]: ``fractions`` of ``path_m``, rounded to two significant digits."""
    return [float(f"{f * path_m:.2g}") for f in fractions]


def rotation_angles(R: np.ndarray) -> np.ndarray:
    """Angles [rad] of (n, 3, 3) rotations: evo's ``so3_log_angle``, vectorized over n."""
    return np.linalg.norm(lie_algebra.sst_rotation_from_matrix(R).as_rotvec(), axis=-1)


def ape(ref: PoseTrajectory3D, est_aligned: PoseTrajectory3D) -> tuple[np.ndarray, np.ndarray]:
    """APE of an aligned, associated pair: (n,) translation [m] and (n,) rotation angle [rad].

    Translation is evo's ``APE(translation_part)``; the rotation is the angle of evo's error
    pose ``E_i = P_i⁻¹ Q_i`` (``rotation_angle_rad``), whose rotation part is ``R_Pᵀ R_Q``.
    """
    trans = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    trans.process_data((ref, est_aligned))
    R_ref = np.asarray(ref.poses_se3)[:, :3, :3]
    R_est = np.asarray(est_aligned.poses_se3)[:, :3, :3]
    return trans.error, rotation_angles(np.swapaxes(R_est, 1, 2) @ R_ref)


def _se3_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of (n, 4, 4) SE(3) matrices."""
    R_t = np.swapaxes(T[:, :3, :3], 1, 2)
    out = np.zeros_like(T)
    out[:, :3, :3] = R_t
    out[:, :3, 3] = -np.einsum("nij,nj->ni", R_t, T[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def pairs_by_path(xyz: np.ndarray, delta: float, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """evo's ``filter_pairs_by_path(..., all_pairs=True)`` without its O(n²) loop: (pairs,) index
    arrays i < j, j the first pose after i whose travelled distance from i is closest to
    ``delta`` [m], kept when within ``tol`` [m]. xyz: (n, 3) m.

    The travelled distance d is non-decreasing, so the closest j is next to
    ``searchsorted(d, d_i + delta)``; a few neighbours are compared exactly as evo compares
    them (``|d_j − d_i − delta|``, first index on ties, a run of equal d mapped to its first).
    """
    d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))])
    n = d.size
    if n < 2:
        return np.zeros(0, int), np.zeros(0, int)
    i = np.arange(n - 1)
    k = np.searchsorted(d, d[i] + delta)
    cands = np.clip(k[:, None] + np.arange(-2, 2)[None, :], i[:, None] + 1, n - 1)
    # A run of equal distances: evo's argmin picks its first index after i.
    cands = np.maximum(np.searchsorted(d, d[cands], side="left"), i[:, None] + 1)
    err = np.abs(d[cands] - d[i][:, None] - delta)
    best = np.min(err, axis=1)
    # Earliest candidate among the minima (evo's argmin over increasing j).
    j = np.where(err == best[:, None], cands, n).min(axis=1)
    keep = best <= tol
    return i[keep], j[keep]


def rpe(
    ref: PoseTrajectory3D, est_aligned: PoseTrajectory3D, delta_m: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """RPE over ``delta_m`` of travelled ground-truth distance, all pairs (evo's pairing).

    Returns (pairs,) translation [m] and (pairs,) rotation angle [rad] of evo's relative error
    poses ``E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)``, or ``None`` if no pair exists. The pairs are evo's
    (``id_pairs_from_delta`` on the reference); the error poses are evo's ``rpe_base`` products,
    computed for all pairs at once instead of evo's per-pair loop.
    """
    i, j = pairs_by_path(ref.positions_xyz, delta_m, RPE_REL_TOL * delta_m)
    if i.size == 0:
        return None
    Q = np.asarray(ref.poses_se3)
    P = np.asarray(est_aligned.poses_se3)
    Q_rel = _se3_inverse(Q[i]) @ Q[j]
    P_rel = _se3_inverse(P[i]) @ P[j]
    E = _se3_inverse(Q_rel) @ P_rel
    return np.linalg.norm(E[:, :3, 3], axis=1), rotation_angles(E[:, :3, :3])


def evaluate(
    gt: PoseTrajectory3D,
    est: PoseTrajectory3D,
    *,
    label: str,
    alignment: Alignment | str = Alignment.SE3,
    max_diff_s: float = 0.01,
    t_offset_est_gt_s: float = 0.0,
    deltas_m: Sequence[float] = DEFAULT_DELTAS_M,
    gt_source: str = "ground truth",
    est_source: str = "estimate",
    frames: Frames | None = None,
) -> Evaluation:
    """Associate, align and measure one estimate against the ground truth.

    gt, est: evo trajectories (``T_world_body``, float s stamps); ``t_gt = t_est +
    t_offset_est_gt_s`` relates their clocks. A delta
    longer than the matched path yields an ``RpeStats`` without numbers and a warning.
    frames: the frames compared (default: both unknown, i.e. taken as the same); a known
    extrinsic in it is applied to ``est`` first, and frames that differ without one leave the RPE
    without numbers (``frames.note`` says why).
    """
    frames = frames or Frames()
    if frames.R_est_gt is not None:
        # Move the estimate into the ground truth's frame before anything is matched or aligned.
        est = copy.deepcopy(est)
        est.transform(lie_algebra.se3(frames.R_est_gt, frames.p_est_gt), right_mul=True)
    pair: AssociatedPair = associate(
        gt, est, max_diff_s, ref_source=gt_source, est_source=est_source, t_offset_est_gt_s=t_offset_est_gt_s
    )
    ref = pair.ref
    est_aligned, result = align(ref, pair.est, alignment, source=est_source)
    ape_trans, ape_rot = ape(ref, est_aligned)
    comparable = frames.comparable

    rpe_stats: list[RpeStats] = []
    rpe_trans: dict[float, np.ndarray] = {}
    rpe_rot: dict[float, np.ndarray] = {}
    path_m = float(ref.path_length)
    for delta in deltas_m:
        delta = float(delta)
        got = rpe(ref, est_aligned, delta)
        if got is None:
            note = f"no pose pair {delta:g} m apart on the {path_m:.2f} m matched ground-truth path"
            warnings.warn(f"{est_source}: RPE at {delta:g} m skipped: {note}", stacklevel=2)
            rpe_stats.append(RpeStats(delta, 0, None, None, note))
            continue
        if not comparable:
            rpe_stats.append(RpeStats(delta, got[0].size, None, None, "frames differ (see frames.note)"))
            continue
        rpe_trans[delta], rpe_rot[delta] = got
        rpe_stats.append(RpeStats(delta, got[0].size, ErrorStats.of(got[0]), ErrorStats.of(got[1])))

    pct_note = ""
    segments: list[SegmentError] = []
    seg_trans: dict[float, np.ndarray] = {}
    seg_rot: dict[float, np.ndarray] = {}
    if path_m < MIN_PATH_PCT_M:
        pct_note = (
            f"the matched ground-truth path is {path_m:.3g} m, shorter than {MIN_PATH_PCT_M:g} m: a "
            f"percentage of it measures alignment and noise, not drift"
        )
    elif comparable:
        for fraction, length in zip(SEGMENT_FRACTIONS, segment_lengths(path_m), strict=True):
            got = rpe(ref, est_aligned, length)
            if got is None:
                continue
            seg_trans[length] = 100.0 * got[0] / length
            seg_rot[length] = 100.0 * np.rad2deg(got[1]) / length
            segments.append(
                SegmentError(
                    fraction,
                    length,
                    got[0].size,
                    float(np.mean(seg_trans[length])),
                    float(np.mean(seg_rot[length])),
                )
            )

    step = np.linalg.norm(np.diff(ref.positions_xyz, axis=0), axis=1)
    metrics = ConfigurationMetrics(
        label=label,
        source=str(est_source),
        n_gt=pair.n_ref,
        n_est=pair.n_est,
        n_matched=pair.n_matched,
        max_diff_s=max_diff_s,
        t_offset_est_gt_s=t_offset_est_gt_s,
        duration_s=float(ref.timestamps[-1] - ref.timestamps[0]),
        gt_path_length_m=path_m,
        alignment=result.method.value,
        align_scale=result.scale,
        align_yaw_rad=result.yaw_rad,
        align_t_m=[float(v) for v in result.t],
        align_sim3=result.sim3.tolist(),
        est_repairs=dict(est.meta.get("repairs", {})),
        ape_trans_m=ErrorStats.of(ape_trans),
        ape_rot_rad=ErrorStats.of(ape_rot),
        # NaN, not inf, for a standing ground truth: json writes it and nobody reads it as huge.
        ate_rmse_pct_of_path=100.0 * float(np.sqrt(np.mean(ape_trans**2))) / path_m
        if path_m > 0
        else float("nan"),
        rpe=rpe_stats,
        pct_note=pct_note,
        frames=frames.to_dict(),
        segments=segments,
    )
    return Evaluation(
        metrics=metrics,
        alignment=result,
        t_s=ref.timestamps - gt.timestamps[0],
        gt_xyz=ref.positions_xyz.copy(),
        est_xyz=est_aligned.positions_xyz.copy(),
        ape_trans_m=ape_trans,
        ape_rot_rad=ape_rot,
        rpe_trans_m=rpe_trans,
        rpe_rot_rad=rpe_rot,
        distance_m=np.concatenate([[0.0], np.cumsum(step)]),
        ref=ref,
        est_aligned=est_aligned,
        segment_trans_pct=seg_trans,
        segment_rot_deg_per_100m=seg_rot,
    )
