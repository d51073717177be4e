"""Camera geometry for the visual front end: lift raw (distorted) pixels to an ideal pinhole.

The front end tracks features on the *raw* image and undistorts only the tracked points
(``cv2.undistortPoints``) into the undistorted pinhole camera ``K_undistorted``. Why points and
not whole images:

- cost: remapping a 752×480 frame costs ~1 ms per frame and scales with pixels; lifting ~200
  points costs ~0.1 ms and scales with features;
- fidelity: an image remap interpolates (blurs) the periphery where radtan stretches most, and
  either crops field of view or leaves black borders whose edges the corner detector would pick
  up as features; tracking on raw pixels keeps the sensor's noise where KLT expects it;
- exactness: the lifted points are the exact inverse of the distortion model (solved to
  ~1e-8 px here, see below), not a resampled approximation.

``cv2.undistortPoints``' default stopping rule (5 fixed-point iterations) leaves up to ~0.3 px
error in the corners of the EuRoC camera (k1 = −0.28); vimu passes explicit criteria
(``_UNDISTORT_CRITERIA``) so the round trip through ``cv2.projectPoints`` closes to < 1e-6 px.

Supported models: ``radtan`` (OpenCV plumb-bob k1, k2, p1, p2[, k3]), ``equidistant``
(Kannala-Brandt k1..k4, OpenCV's fisheye model) and ``none``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from vimu.core.errors import VimuError

# (type, max iterations, epsilon): iterate the inverse distortion to convergence, not 5 steps.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-12)


class CameraLike(Protocol):
    """What the front end needs of a camera (``vimu.core.sequence.CameraModel`` fits).

    fx, fy, cx, cy: px; width, height: px; distortion: coefficients of ``distortion_model``
    (``"radtan"`` if the object has no such attribute).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...]


@dataclass(frozen=True)
class PinholeIntrinsics:
    """An ideal pinhole (no distortion), px. The back end builds ``gtsam.Cal3_S2(fx, fy, 0, cx, cy)``."""

    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix, px."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


class Undistorter:
    """Maps raw pixels of ``camera`` to normalized bearings and to the undistorted pinhole.

    ``K_undistorted`` keeps the camera's own fx, fy, cx, cy (an undistorted point keeps the
    pixel scale of the raw image, so pixel thresholds mean the same on both sides); points near
    the borders of a barrel-distorted image map slightly outside ``width``×``height``, which a
    projection model does not mind.
    """

    def __init__(self, camera: CameraLike):
        self.width = int(camera.width)
        self.height = int(camera.height)
        self.model = str(getattr(camera, "distortion_model", "radtan"))
        intr = np.array([camera.fx, camera.fy, camera.cx, camera.cy], dtype=float)
        if not np.all(np.isfinite(intr)) or intr[0] <= 0 or intr[1] <= 0:
            raise VimuError(f"invalid intrinsics {intr.tolist()}", source="camera", field="intrinsics")
        if self.width <= 0 or self.height <= 0:
            raise VimuError(
                f"invalid resolution {self.width}x{self.height}", source="camera", field="resolution"
            )
        dist = np.asarray(tuple(camera.distortion), dtype=float)
        if not np.all(np.isfinite(dist)):
            raise VimuError("distortion contains NaN or inf", source="camera", field="distortion")
        expected = {"radtan": (0, 4, 5), "equidistant": (4,), "none": (0,)}
        if self.model not in expected:
            raise VimuError(
                f"unknown distortion model {self.model!r} (expected radtan, equidistant or none)",
                source="camera",
                field="distortion_model",
            )
        if dist.size not in expected[self.model]:
            raise VimuError(
                f"{self.model} takes {' or '.join(map(str, expected[self.model]))} coefficients, "
                f"got {dist.size}",
                source="camera",
                field="distortion",
            )
        self.K = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
        self.D = dist
        self.K_undistorted = PinholeIntrinsics(*map(float, intr))

    def normalized(self, uv_raw: np.ndarray) -> np.ndarray:
        """(n, 2) raw pixels → (n, 2) normalized image coordinates ``x = X/Z, y = Y/Z`` (camera frame)."""
        uv_raw = np.asarray(uv_raw, dtype=np.float64).reshape(-1, 1, 2)
        if uv_raw.shape[0] == 0:
            return np.zeros((0, 2))
        # Zero radtan coefficients are a pinhole; zero equidistant ones are not (r = θ, not tan θ).
        if self.model == "none" or (self.model == "radtan" and not np.any(self.D)):
            k = self.K_undistorted
            return (uv_raw.reshape(-1, 2) - [k.cx, k.cy]) / [k.fx, k.fy]
        if self.model == "equidistant":
            xy = cv2.fisheye.undistortPoints(uv_raw, self.K, self.D, criteria=_UNDISTORT_CRITERIA)
        else:
            xy = cv2.undistortPoints(uv_raw, self.K, self.D, criteria=_UNDISTORT_CRITERIA)
        return xy.reshape(-1, 2)

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) normalized coordinates → (n, 2) px in the undistorted pinhole ``K_undistorted``."""
        k = self.K_undistorted
        return np.asarray(xy, dtype=np.float64).reshape(-1, 2) * [k.fx, k.fy] + [k.cx, k.cy]

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) normalized coordinates → (n, 2) raw (distorted) pixels: the forward camera model."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if xy.shape[0] == 0:
            return np.zeros((0, 2))
        if self.model == "equidistant":
            return cv2.fisheye.distortPoints(xy.reshape(-1, 1, 2), self.K, self.D).reshape(-1, 2)
        pts = np.c_[xy, np.ones(len(xy))]
        D = self.D if self.D.size else np.zeros(4)
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, D)
        return uv.reshape(-1, 2)
