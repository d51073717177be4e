"""The ``realsense`` preset: what a hand-held RealSense D435i recording in a hallway looks like.

Everything the default hallway leaves ideal is made as a real device makes it, scaled by one
``difficulty`` knob ``d`` (0 = ideal pixels, exact calibration and an ideal imu0; 1 = the
default, a D435i as it comes; up to 2 for stress ramps):

Camera (the D435i's left infrared imager: global shutter, 1280×720 mono, ~90° horizontal FOV)
    - true lens: radtan (k1 −0.030, k2 0.008, p1 3e-4, p2 −2e-4); the *written* calibration
      keeps ``1 − d/2`` of k1 and ``1 − d`` of the rest (at d = 1 half of k1 is modelled);
    - written intrinsics off by 0.5–1 %·d (fx, fy, independent signs), principal point by
      1–3 px·d; camera–IMU rotation off by 0.3–0.5°·d about a random axis, translation by
      1–3 mm·d; the frame stamps are off the IMU clock by 5–15 ms·d while the written time
      offset is 0;
    - auto exposure: a lagged loop (gain 0.5 per frame) on the scene brightness toward mean
      grey 110 (metered through the vignetting) that hunts (a log-normal error of σ 0.04 per
      update), brightness factor ``F = F_AE^d``; exposure ``20 ms·F``
      capped at 20 ms (the auto-exposure limit), the rest as analogue gain in 1/16 steps;
    - motion blur over ``d ×`` the exposure: the image is averaged along each pixel's motion
      field (from the true angular and linear velocity and the rendered depth) with 1–9 taps;
    - vignetting ``1 − 0.35·d·ρ²`` (ρ = 1 at the corners) on top of the renderer's lens falloff;
    - photometric noise: read noise 1.2·d DN × gain and shot noise (variance 0.08·d·gain·DN);
    - JPEG at quality ``100 − 20·d`` (80 at d = 1), which is what ``cam0/data/*.jpg`` holds;
    - frame stamps with 0.2 ms·d jitter and 2 %·d of the frames dropped (USB at 720p).

imu0 (Bosch BMI055, ``fusion.presets`` ``bmi055``)
    white noise and bias walk as the preset (not scaled), turn-on biases σ 0.01·d rad/s and
    0.1·d m/s², scale-misalignment 1 %·d (accel and gyro, with the gyro's own axes) while the
    written calibration is ideal, 200 Hz with stamp jitter σ 0.3 ms·d (kept within ±1.2 ms)
    and 1 %·d of the samples repeated 1–3 µs later (as RealSense drivers do when merging the
    accelerometer and gyro streams).

:func:`realism` draws these (deterministic per seed) as a :class:`Realism`; its
:meth:`Realism.truth` is the truth JSON with the true and written values side by side.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.datasets.synth.render import Renderer, radtan_coefficients, undistort
from vimu.fusion.presets import ImuPreset, get_preset
from vimu.fusion.simulate import randomize_intrinsics

MAX_DIFFICULTY = 2.0
AE_TARGET = 110.0  # grey level the auto exposure aims the frame mean at
EXPOSURE_UNIT_S = 0.020  # the renderer's grey levels are what a 20 ms exposure at gain 1 gives
EXPOSURE_MAX_S = 0.020  # the auto-exposure limit; darker scenes get analogue gain instead
THUMB = 16  # the auto exposure meters on a 1/16-scale render
VIGNETTING = 0.35  # brightness lost at the corners at difficulty 1


def realsense_ir_camera(rate_hz: float = 20.0) -> CameraModel:
    """The D435i's left infrared imager as it truly is: 1280×720, pinhole + radtan.

    The imager sits about 5 mm from the IMU in the same housing, looking forward along body z,
    with a 0.2° residual rotation."""
    return CameraModel(
        fx=641.2,
        fy=640.6,
        cx=638.7,
        cy=361.4,
        width=1280,
        height=720,
        distortion_model="radtan",
        distortion=(-0.030, 0.008, 3.0e-4, -2.0e-4),
        R_body_cam=Rotation.from_rotvec([0.002, -0.0025, 0.001]).as_matrix(),
        p_body_cam=np.array([0.0052, 0.0049, -0.0118]),
        rate_hz=rate_hz,
    )


def _magnitude(rng: np.random.Generator, lo: float, hi: float, d: float) -> float:
    """A value of random sign with |value| uniform in [lo, hi], scaled by the difficulty."""
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi) * d)


@dataclass(frozen=True)
class CalibrationError:
    """Written minus true, for the camera handed to the VIO.

    fx_rel, fy_rel: relative focal errors (written/true − 1); cx_px, cy_px: px.
    rotvec_body_cam: (3,) rad, ``R_written = R_true · exp(rotvec)``; p_body_cam_m: (3,) m.
    time_offset_s: the true ``t_body = t_stamp + time_offset_s`` (the written one is 0).
    distortion_kept: (5,) the fraction of each radtan coefficient the written model keeps."""

    fx_rel: float
    fy_rel: float
    cx_px: float
    cy_px: float
    rotvec_body_cam: np.ndarray
    p_body_cam_m: np.ndarray
    time_offset_s: float
    distortion_kept: np.ndarray

    @property
    def rotation_deg(self) -> float:
        return float(np.degrees(np.linalg.norm(self.rotvec_body_cam)))


def draw_calibration_error(rng: np.random.Generator, d: float) -> CalibrationError:
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    direction = rng.standard_normal(3)
    direction /= np.linalg.norm(direction)
    kept = np.clip(1.0 - d * np.array([0.5, 1.0, 1.0, 1.0, 1.0]), 0.0, 1.0)
    return CalibrationError(
        fx_rel=_magnitude(rng, 0.005, 0.010, d),
        fy_rel=_magnitude(rng, 0.005, 0.010, d),
        cx_px=_magnitude(rng, 1.0, 3.0, d),
        cy_px=_magnitude(rng, 1.0, 3.0, d),
        rotvec_body_cam=axis * np.radians(rng.uniform(0.3, 0.5) * d),
        p_body_cam_m=direction * rng.uniform(0.001, 0.003) * d,
        time_offset_s=_magnitude(rng, 0.005, 0.015, d),
        distortion_kept=kept,
    )


def written_camera(true: CameraModel, err: CalibrationError) -> CameraModel:
    """The calibration a user would hand to the VIO: ``true`` with ``err`` applied."""
    coeffs = radtan_coefficients(true) * err.distortion_kept
    return replace(
        true,
        fx=true.fx * (1.0 + err.fx_rel),
        fy=true.fy * (1.0 + err.fy_rel),
        cx=true.cx + err.cx_px,
        cy=true.cy + err.cy_px,
        distortion=tuple(float(c) for c in (coeffs if coeffs[4] else coeffs[:4])),
        R_body_cam=true.R_body_cam @ Rotation.from_rotvec(err.rotvec_body_cam).as_matrix(),
        p_body_cam=true.p_body_cam + err.p_body_cam_m,
    )


def reprojection_error_px(true: CameraModel, written: CameraModel, step: int = 16) -> dict[str, float]:
    """How far the written model puts each pixel's ray from the true one, px (on a grid).

    ``distortion_only`` compares the two distortions with the true intrinsics;
    ``intrinsics_and_distortion`` the full written model. Median, 95th percentile and max."""
    cols, rows = np.meshgrid(np.arange(0, true.width, step, float), np.arange(0, true.height, step, float))

    def rays(m: CameraModel, coeffs: np.ndarray) -> np.ndarray:
        x, y, _ = undistort((cols - m.cx) / m.fx, (rows - m.cy) / m.fy, coeffs)
        return np.stack([x, y])

    ref = rays(true, radtan_coefficients(true))
    out = {}
    for name, m in (
        ("distortion_only", replace(true, distortion=written.distortion)),
        ("intrinsics_and_distortion", written),
    ):
        e = np.linalg.norm(rays(m, radtan_coefficients(m)) - ref, axis=0).ravel() * true.fx
        out[name] = {
            "median_px": round(float(np.median(e)), 3),
            "p95_px": round(float(np.percentile(e, 95)), 3),
            "max_px": round(float(e.max()), 3),
        }
    return out


@dataclass(frozen=True)
class ImuErrors:
    """imu0 as simulated (``true``) and as written (``written``), and its stamp defects."""

    true: ImuCalibration
    written: ImuCalibration
    preset: ImuPreset
    jitter_s: float
    duplicate_fraction: float


def imu0_errors(base: ImuCalibration, d: float, seed: int) -> ImuErrors:
    """The BMI055 with turn-on biases and scale-misalignment scaled by ``d``."""
    bmi = get_preset("bmi055")
    preset = replace(
        bmi,
        gyro=replace(bmi.gyro, turn_on_bias=bmi.gyro.turn_on_bias * d),
        accel=replace(bmi.accel, turn_on_bias=bmi.accel.turn_on_bias * d),
        scale_sigma=bmi.scale_sigma * d,
        misalignment_sigma_rad=bmi.misalignment_sigma_rad * d,
    )
    (true,) = randomize_intrinsics([base], preset, seed)
    written = replace(base, noise=bmi.densities(), rate_hz=bmi.rate_hz)
    return ImuErrors(true, written, preset, 0.3e-3 * d, 0.01 * d)


def stamp_defects(
    samples: ImuSamples, errors: ImuErrors, rng: np.random.Generator
) -> tuple[ImuSamples, dict]:
    """``samples`` with jittered stamps and near-duplicate samples 1–3 µs after some of them."""
    n = len(samples)
    period = np.median(np.diff(samples.t_ns))
    jitter = np.clip(rng.standard_normal(n) * errors.jitter_s * 1e9, -0.24 * period, 0.24 * period)
    t = samples.t_ns + np.round(jitter).astype(np.int64)
    dup = np.flatnonzero(rng.random(n) < errors.duplicate_fraction)
    dup = dup[dup < n - 1]
    index = np.sort(np.concatenate([np.arange(n), dup]))
    t_out = t[index]
    # The repeated sample comes right after its original: 1–3 µs later.
    first = np.concatenate([[True], index[1:] != index[:-1]])
    t_out[~first] += rng.integers(1_000, 3_001, size=int((~first).sum()))
    out = replace(samples, t_ns=t_out, gyro=samples.gyro[index], accel=samples.accel[index])
    return out, {
        "stamp_jitter_sigma_s": errors.jitter_s,
        "stamp_jitter_measured_s": float(np.std(jitter)) * 1e-9,
        "near_duplicates": int(dup.size),
        "near_duplicate_spacing_us": [1, 3],
    }


@dataclass(frozen=True)
class Photometric:
    """Per-frame exposure and the pixel-chain settings (all arrays (n_frames,)).

    exposure_s: exposure time; gain: analogue gain (≥ 1); brightness: the total factor
    ``exposure/20 ms × gain`` applied to the renderer's grey levels; blur_fraction: the part
    of the exposure the motion blur integrates (``d``, capped at 1)."""

    exposure_s: np.ndarray
    gain: np.ndarray
    brightness: np.ndarray
    blur_fraction: float
    vignetting: float
    read_noise_dn: float
    shot_noise: float
    jpeg_quality: int

    def summary(self) -> dict:
        def stats(v: np.ndarray, scale: float = 1.0) -> dict:
            return {
                k: round(float(f(v)) * scale, 4)
                for k, f in (("min", np.min), ("median", np.median), ("max", np.max))
            }

        step = np.abs(np.diff(np.log(self.brightness))) if self.brightness.size > 1 else np.zeros(1)
        return {
            "exposure_ms": stats(self.exposure_s, 1e3),
            "gain": stats(self.gain),
            "brightness_factor": stats(self.brightness),
            "largest_frame_to_frame_brightness_change": round(float(np.expm1(step.max())), 4),
            "blur_fraction_of_exposure": self.blur_fraction,
            "vignetting_at_corner": self.vignetting,
            "read_noise_dn": self.read_noise_dn,
            "shot_noise_dn_per_dn": self.shot_noise,
            "jpeg_quality": self.jpeg_quality,
        }


def auto_exposure(scene_mean: np.ndarray, d: float, rng: np.random.Generator) -> Photometric:
    """Exposure and gain per frame from the metered scene brightness (grey levels at 20 ms)."""
    n = scene_mean.size
    log_f = np.zeros(n)
    f = AE_TARGET / max(float(scene_mean[0]), 1.0)  # settled during the still start
    hunt = np.exp(rng.standard_normal(n) * 0.04)
    for k in range(n):
        log_f[k] = np.log(f)
        # Lagged loop: frame k's metering sets frame k+1's exposure, half-way to the target,
        # with a hunting error the loop itself then corrects (log σ ≈ 0.05 in steady state).
        f *= (AE_TARGET / max(f * float(scene_mean[k]), 1.0)) ** 0.5 * hunt[k]
    brightness = np.exp(d * log_f)
    needed = brightness * EXPOSURE_UNIT_S
    exposure = np.minimum(needed, EXPOSURE_MAX_S)
    gain = np.maximum(1.0, np.round(needed / exposure * 16.0) / 16.0)
    return Photometric(
        exposure_s=exposure,
        gain=gain,
        brightness=exposure / EXPOSURE_UNIT_S * gain,
        blur_fraction=min(1.0, d),
        vignetting=VIGNETTING * d,
        read_noise_dn=1.2 * d,
        shot_noise=0.08 * d,
        jpeg_quality=int(round(np.clip(100.0 - 20.0 * d, 40.0, 100.0))),
    )


def thumbnail_camera(camera: CameraModel) -> CameraModel:
    """``camera`` scaled down by ``THUMB`` (for metering)."""
    s = 1.0 / THUMB
    return replace(
        camera,
        fx=camera.fx * s,
        fy=camera.fy * s,
        cx=(camera.cx + 0.5) * s - 0.5,
        cy=(camera.cy + 0.5) * s - 0.5,
        width=max(8, camera.width // THUMB),
        height=max(8, camera.height // THUMB),
    )


def vignette(camera: CameraModel, strength: float) -> np.ndarray:
    """(h, w) float32 ``1 − strength·ρ²``, ρ the distance from the principal point over the
    farthest corner's."""
    h, w = camera.height, camera.width
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    corner = max(camera.cx, w - camera.cx) ** 2 + max(camera.cy, h - camera.cy) ** 2
    rho2 = ((cols - camera.cx) ** 2 + (rows - camera.cy) ** 2) / corner
    return (1.0 - strength * rho2).astype(np.float32)


class Degrader:
    """The pixel chain after ray casting: blur, vignetting, exposure, noise, 8 bits, JPEG.

    renderer: renders the true camera. photometric: per-frame exposure (see
    :func:`auto_exposure`). omega_cam (n, 3) rad/s and v_cam (n, 3) m/s: the camera's angular
    and linear velocity in its own frame at each frame's true mid-exposure instant."""

    def __init__(self, renderer: Renderer, photometric: Photometric, omega_cam, v_cam, seed: int):
        self.renderer = renderer
        self.ph = photometric
        self.omega_cam = np.asarray(omega_cam, float)
        self.v_cam = np.asarray(v_cam, float)
        self.seed = int(seed)
        cam = renderer.camera
        h, w = cam.height, cam.width
        self._x = renderer.rays[0].reshape(h, w)
        self._y = renderer.rays[1].reshape(h, w)
        cols, rows = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        self._cols, self._rows = cols, rows
        self._vignette = vignette(cam, photometric.vignetting)
        bank = np.random.default_rng([self.seed, 0x1A5E])
        self._noise = bank.standard_normal(2 * h * w).astype(np.float32)

    def blur_vectors(self, index: int, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(bx, by) (h, w) px: each pixel's image motion over the blurred part of the exposure.

        Motion field of a static point seen by a camera turning at ω and moving at v (both in
        the camera frame), in normalized coordinates (x, y) at depth Z:
        ẋ = −ω_y + ω_z y + ω_x x y − ω_y x² + (x v_z − v_x)/Z, and likewise for y; scaled by
        the focal lengths (the distortion's Jacobian, a few % here, is neglected)."""
        wx, wy, wz = (np.float32(c) for c in self.omega_cam[index])
        vx, vy, vz = (np.float32(c) for c in self.v_cam[index])
        x, y = self._x, self._y
        with np.errstate(divide="ignore"):
            inv_z = np.where(np.isfinite(depth), 1.0 / depth, 0.0).astype(np.float32)
        xy = x * y
        xdot = -wy + wz * y + wx * xy - wy * x * x + (x * vz - vx) * inv_z
        ydot = wx - wz * x + wx * y * y - wy * xy + (y * vz - vy) * inv_z
        t = np.float32(self.ph.exposure_s[index] * self.ph.blur_fraction)
        cam = self.renderer.camera
        return xdot * np.float32(cam.fx) * t, ydot * np.float32(cam.fy) * t

    def image(self, R_world_cam: np.ndarray, p_world_cam: np.ndarray, index: int) -> np.ndarray:
        """Frame ``index`` as 8-bit pixels before JPEG, (h, w) uint8."""
        img, depth = self.renderer.radiance(R_world_cam, p_world_cam)
        if self.ph.blur_fraction > 0:
            bx, by = self.blur_vectors(index, depth)
            length = float(np.sqrt(bx * bx + by * by).max())
            taps = int(np.clip(np.ceil(length / 1.5) + 1, 1, 9))
            if taps > 1:
                acc = np.zeros_like(img)
                for s in np.linspace(-0.5, 0.5, taps, dtype=np.float32):
                    acc += cv2.remap(
                        img,
                        self._cols + s * bx,
                        self._rows + s * by,
                        cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REFLECT,
                    )
                img = acc
                img *= np.float32(1.0 / taps)
        img *= self._vignette
        img *= np.float32(self.ph.brightness[index])
        var = np.float32(self.ph.shot_noise * self.ph.gain[index]) * np.maximum(img, 0.0)
        var += np.float32((self.ph.read_noise_dn * self.ph.gain[index]) ** 2)
        n = img.size
        start = int(np.random.default_rng([self.seed, int(index)]).integers(0, n))
        img += np.sqrt(var) * self._noise[start : start + n].reshape(img.shape)
        img += 0.5
        np.clip(img, 0.0, 255.0, out=img)
        return img.astype(np.uint8)

    def jpeg(self, image: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.ph.jpeg_quality])
        if not ok:
            raise VimuError("JPEG encoding failed", source="camera", field="jpeg_quality")
        return buf.tobytes()


def check_difficulty(d: float) -> float:
    if not 0.0 <= d <= MAX_DIFFICULTY:
        raise VimuError(
            f"difficulty must be within 0..{MAX_DIFFICULTY:g}, got {d}", source="synth", field="difficulty"
        )
    return float(d)
