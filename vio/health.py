"""Vision health of a VIO run: how much of the track the camera actually supported.

A monocular VIO that loses its landmarks keeps producing poses from the IMU alone; those
poses look like VIO in a trajectory file. ``VisionHealth`` says, per run, how many keyframes
had visual factors, how long the longest IMU-only stretch was, how often the visual part was
rebuilt or the smoother reset, and a ``status``:

- ``vio``: the camera constrained the run (IMU-only keyframes ≤ ``degraded_fraction``, no
  smoother reset, no IMU-only stretch longer than ``max_gap_s``);
- ``degraded``: it did for most of the run, not all of it;
- ``imu_only``: more than ``imu_only_fraction`` of the keyframes had no visual support — the
  output is dead reckoning, not VIO.

A keyframe is *visually supported* when it has at least ``min_factors`` projection factors,
or when it is a zero-velocity keyframe (the image confirmed the vehicle stands still: a still
start has no parallax and so no landmarks, but the camera does constrain it). Everything
else is IMU-only. ``run.json``'s ``vision`` block is ``to_dict()``; ``from_dict`` reads it back.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

STATUSES = ("vio", "degraded", "imu_only")


class VisionHealthWarning(UserWarning):
    """A run whose camera did not constrain enough of the track (status not ``vio``)."""


@dataclass(frozen=True)
class HealthThresholds:
    """min_factors: projection factors that make a keyframe visual. degraded_fraction /
    imu_only_fraction: IMU-only keyframe fractions above which a run is degraded / IMU-only.
    max_gap_s: s, an IMU-only stretch longer than this makes the run degraded."""

    min_factors: int = 10
    degraded_fraction: float = 0.2
    imu_only_fraction: float = 0.5
    max_gap_s: float = 2.0


@dataclass(frozen=True)
class VisionHealth:
    """keyframes: count. visual_fraction: keyframes with ≥ ``min_factors`` projection factors.
    imu_only_fraction: keyframes neither visual nor zero-velocity. landmarks_min /
    landmarks_median: live landmarks (in the smoother's window) per keyframe.
    longest_imu_only_s: s, longest run of consecutive IMU-only keyframes (first to the next
    supported one). reinitializations, smoother_resets: counts. status: see module docstring.
    """

    keyframes: int
    visual_fraction: float
    imu_only_fraction: float
    landmarks_min: int
    landmarks_median: float
    longest_imu_only_s: float
    reinitializations: int
    smoother_resets: int
    status: str

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"unknown vision status {self.status!r}")

    @classmethod
    def from_keyframes(
        cls,
        t_ns: np.ndarray,
        factors: np.ndarray,
        still: np.ndarray,
        landmarks: np.ndarray,
        reinitializations: int,
        smoother_resets: int,
        thresholds: HealthThresholds | None = None,
    ) -> VisionHealth:
        """From per-keyframe records: stamps (n,) int64 ns, projection factors on each keyframe
        (n,), zero-velocity flags (n,) bool and live landmarks after each update (n,)."""
        th = thresholds or HealthThresholds()
        t_ns = np.asarray(t_ns, dtype=np.int64)
        n = t_ns.size
        visual = np.asarray(factors) >= th.min_factors
        imu_only = ~(visual | np.asarray(still, dtype=bool))
        gap = _longest_run_s(t_ns, imu_only)
        frac_imu = float(imu_only.mean()) if n else 1.0
        if frac_imu > th.imu_only_fraction:
            status = "imu_only"
        elif frac_imu > th.degraded_fraction or smoother_resets > 0 or gap > th.max_gap_s:
            status = "degraded"
        else:
            status = "vio"
        lm = np.asarray(landmarks)
        return cls(
            keyframes=int(n),
            visual_fraction=float(visual.mean()) if n else 0.0,
            imu_only_fraction=frac_imu,
            landmarks_min=int(lm.min()) if n else 0,
            landmarks_median=float(np.median(lm)) if n else 0.0,
            longest_imu_only_s=gap,
            reinitializations=int(reinitializations),
            smoother_resets=int(smoother_resets),
            status=status,
        )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> VisionHealth:
        names = {f.name for f in fields(cls)}
        missing = names - set(data)
        if missing:
            raise ValueError(f"vision block lacks {', '.join(sorted(missing))}")
        return cls(**{k: data[k] for k in names})

    def summary(self) -> str:
        """One line for the console."""
        return (
            f"vision: {self.status}; {100 * self.visual_fraction:.0f}% of {self.keyframes} keyframes with "
            f"visual factors, {100 * self.imu_only_fraction:.0f}% IMU-only (longest "
            f"{self.longest_imu_only_s:.1f} s), landmarks/keyframe min {self.landmarks_min} median "
            f"{self.landmarks_median:.0f}, {self.reinitializations} re-initializations, "
            f"{self.smoother_resets} smoother resets"
        )


def _longest_run_s(t_ns: np.ndarray, flag: np.ndarray) -> float:
    """Longest stretch of consecutive flagged keyframes, from the keyframe before the first
    flagged one to the first unflagged one after it (the time the camera gave nothing), s."""
    best, start = 0.0, None
    for k in range(flag.size):
        if flag[k] and start is None:
            start = max(k - 1, 0)
        if start is not None and (not flag[k] or k == flag.size - 1):
            best = max(best, (int(t_ns[k]) - int(t_ns[start])) * 1e-9)
            start = None
    return best
