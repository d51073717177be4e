"""Which frame an estimate and its ground truth describe, and what follows for their errors.

A run's ``trajectory.tum`` holds the rig body in the VIO world (``run.json`` ``trajectory_frame``).
A ground truth holds the frame its dataset says:

- EuRoC/ASL ``mav0/state_groundtruth_estimate0/``: ``mav0/body.yaml``'s ``body_frame``, default
  ``body`` (EuRoC's body is ``imu0``; vimu's synthetic and semi-synthetic sequences write ``body``);
- a MagPIE drive's ``gt.txt`` or Tango CSVs: the Tango phone, ``device``, mounted on the robot
  with a rotation of ~170° from the rig body and an unmeasured lever arm (~0.1 m);
- any other TUM file: ``unknown``, taken to be the estimate's frame (as evo does).

When the frames differ, a known extrinsic ``T_body_gt`` (``--gt-extrinsic``) is applied to the
estimate from the right, ``T_world_gt = T_world_body · T_body_gt``, and every error is between like
frames. Without one only the ATE translation compares like with like (up to the lever arm): the ATE
rotation would measure the mounting, and the RPE compares increments expressed in two frames, so
those numbers are withheld with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from vimu.core.errors import VimuError
from vimu.core.yamlfile import read_yaml_mapping

UNKNOWN = "unknown"


@dataclass(frozen=True)
class Frames:
    """The frames of estimate and ground truth for one configuration.

    est, gt: frame names (``body``, ``device``, ``imu3`` ..., or ``unknown``); gt_origin: how the
    ground truth's frame was found; extrinsic: where the applied ``T_body_gt`` came from ("" when
    none is applied); R_est_gt: (3, 3) rotation, p_est_gt: (3,) m, the ground truth's frame in the
    estimate's (applied as ``T_world_est · T_est_gt``), ``None`` when not applied.
    """

    est: str = UNKNOWN
    gt: str = UNKNOWN
    gt_origin: str = "not known from the file"
    extrinsic: str = ""
    R_est_gt: np.ndarray | None = None
    p_est_gt: np.ndarray | None = None

    @property
    def comparable(self) -> bool:
        """True when rotations and relative errors compare like frames."""
        return bool(self.extrinsic) or UNKNOWN in (self.est, self.gt) or self.est == self.gt

    @property
    def note(self) -> str:
        """Why rotation errors are withheld, or which extrinsic made them comparable; "" if neither."""
        if self.extrinsic:
            lever = (
                ""
                if self.p_est_gt is not None and np.any(self.p_est_gt)
                else (" with lever arm 0 (unknown), so translation errors include it")
            )
            return (
                f"estimate ({self.est}) moved into the ground truth's {self.gt} frame by {self.extrinsic}"
                + lever
            )
        if self.comparable:
            return ""
        return (
            f"the ground truth is the {self.gt} frame ({self.gt_origin}) and the estimate the {self.est} "
            f"frame, and the rotation between them is not known: the ATE rotation would measure the "
            f"mounting, not the estimate, and RPE would compare increments in two different frames, so "
            f"they are not shown (ATE translation is kept; it includes the lever arm between the frames). "
            f"Pass --gt-extrinsic with the rotation (a YAML with R_body_gt, or `vimu align-gt --calib "
            f"--out` of one IMU) to compare them"
        )

    def to_dict(self) -> dict:
        return {
            "estimate": self.est,
            "ground_truth": self.gt,
            "ground_truth_origin": self.gt_origin,
            "extrinsic": self.extrinsic,
            "R_est_gt": None if self.R_est_gt is None else np.asarray(self.R_est_gt).tolist(),
            "p_est_gt_m": None if self.p_est_gt is None else np.asarray(self.p_est_gt).tolist(),
            "rotation_comparable": self.comparable,
            "note": self.note,
        }


def ground_truth_frame(gt_path: str | PathLike) -> tuple[str, str]:
    """(frame, how it is known) of a ground-truth file, from the dataset it sits in."""
    from vimu.datasets.detect import detected_formats

    path = Path(gt_path).resolve()
    folder = path.parent
    if path.name in ("gt.txt", "tango_start.csv", "tango_area.csv") and "magpie" in detected_formats(folder):
        return "device", "MagPIE's gt.txt and Tango CSVs hold the pose of the Tango phone on the robot"
    if folder.name == "state_groundtruth_estimate0" and folder.parent.name == "mav0":
        body_yaml = folder.parent / "body.yaml"
        frame = "body"
        if body_yaml.is_file():
            from vimu.datasets.euroc import load_sensor_yaml

            frame = str(load_sensor_yaml(body_yaml).get("body_frame", "body"))
        return frame, "the ASL dataset's state_groundtruth_estimate0 (mav0/body.yaml body_frame)"
    return UNKNOWN, "not known from the file"


def estimate_frame(run_record: dict) -> str:
    """The frame of a run's ``trajectory.tum``, from its ``run.json`` (``unknown`` without one)."""
    frame = str(run_record.get("trajectory_frame", ""))
    return "body" if frame.startswith("body") else UNKNOWN


def read_extrinsic(path: str | PathLike) -> tuple[np.ndarray, np.ndarray, str]:
    """``(R_body_gt (3, 3), p_body_gt (3,) m, description)`` from ``--gt-extrinsic FILE``.

    Either ``R_body_gt`` (3×3, rows) with an optional ``p_body_gt`` [m], or the YAML of
    ``vimu align-gt --calib CHAIN --out FILE`` (``R_imu_gt`` of IMU ``imu_name``), combined with
    that IMU's Kalibr ``C_i_b``: ``R_body_gt = C_i_bᵀ · R_imu_gt`` (lever arm unknown, 0).
    """
    path = Path(path)
    doc = read_yaml_mapping(path, "R_body_gt, or the output of vimu align-gt --out")

    def matrix(key: str) -> np.ndarray:
        try:
            R = np.asarray(doc[key], dtype=float)
        except (TypeError, ValueError) as err:
            raise VimuError(f"expected a 3×3 list of numbers: {err}", source=path, field=key) from None
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise VimuError("expected a 3×3 rotation matrix (orthonormal, det +1)", source=path, field=key)
        return R

    if "R_body_gt" in doc:
        p = np.asarray(doc.get("p_body_gt", [0.0, 0.0, 0.0]), dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise VimuError("expected 3 numbers, m", source=path, field="p_body_gt")
        return matrix("R_body_gt"), p, f"R_body_gt from {path}"
    if "R_imu_gt" not in doc:
        raise VimuError(
            "holds neither R_body_gt nor R_imu_gt (vimu align-gt --out)", source=path, field="R_body_gt"
        )
    chain = doc.get("calibration")
    if not chain:
        raise VimuError(
            "vimu align-gt ran without --calib: the IMU's rotation to the body is unknown; re-run it "
            "with --calib KALIBR_CHAIN",
            source=path,
            field="calibration",
        )
    from vimu.datasets.kalibr import read_imu_chain

    name = str(doc.get("imu_name"))
    calibs = read_imu_chain(chain)
    if name not in calibs:
        raise VimuError(f"no entry {name!r} (entries: {', '.join(calibs)})", source=chain, field="imu_name")
    R = calibs[name].R_imu_body.T @ matrix("R_imu_gt")
    return R, np.zeros(3), f"vimu align-gt's R_imu_gt of {name} ({path}) with its Kalibr C_i_b"


def resolve_frames(
    gt_path: str | PathLike,
    run_record: dict,
    *,
    gt_frame: str | None = None,
    extrinsic: tuple[np.ndarray, np.ndarray, str] | None = None,
) -> Frames:
    """The :class:`Frames` of one run against ``gt_path`` (``gt_frame`` overrides detection)."""
    if gt_frame:
        gt, origin = gt_frame, "given with --gt-frame"
    else:
        gt, origin = ground_truth_frame(gt_path)
    est = estimate_frame(run_record)
    if extrinsic is not None and not (gt == est != UNKNOWN):
        R, p, what = extrinsic
        return Frames(est, gt, origin, what, R, p)
    return Frames(est, gt, origin)
