"""Ray-cast grayscale images of a ``World`` through a pinhole + radial-tangential camera.

Every pixel's ray is cast: the distorted pixel grid is undistorted once per camera (Newton
iterations on OpenCV's radtan model, checked to converge), and each frame rotates the rays
into the world, intersects them with the world's axis-aligned rectangles (vectorized over
pixels, one numpy pass per visible rectangle, only inside that rectangle's screen bounds,
nearest first so hidden rectangles are skipped), and samples the texture atlas trilinearly
(``cv2.remap`` bilinear at the two mip levels around each pixel's texel footprint).

Pixel convention: OpenCV's — pixel (col, row) has its centre at image coordinates
(col, row), so ``cv2.projectPoints`` of a world point lands on the pixel that shows it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vimu.core.errors import VimuError
from vimu.core.sequence import CameraModel
from vimu.datasets.synth.world import PLANE_AXES, World

NEAR = 0.02  # m: surfaces closer than this to the camera centre are not drawn


def radtan_coefficients(camera: CameraModel) -> np.ndarray:
    """(5,) OpenCV order k1, k2, p1, p2, k3 (missing ones zero) for ``camera``."""
    if camera.distortion_model == "none":
        return np.zeros(5)
    if camera.distortion_model != "radtan":
        raise VimuError(
            f"the renderer supports radtan or none, not {camera.distortion_model!r}",
            source="camera",
            field="distortion_model",
        )
    if len(camera.distortion) not in (4, 5):
        raise VimuError(
            f"radtan needs 4 or 5 coefficients (k1 k2 p1 p2 [k3]), got {len(camera.distortion)}",
            source="camera",
            field="distortion",
        )
    return np.array(tuple(camera.distortion) + (0.0,) * (5 - len(camera.distortion)))


def distort(x: np.ndarray, y: np.ndarray, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV radtan on normalized coordinates: (x, y) undistorted → (xd, yd) distorted."""
    k1, k2, p1, p2, k3 = coeffs
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def undistort(xd: np.ndarray, yd: np.ndarray, coeffs: np.ndarray, iterations: int = 20):
    """Invert ``distort`` by Newton's method with the closed-form 2×2 Jacobian.

    Returns (x, y, residual) with residual the max |distort(x, y) − (xd, yd)| (normalized)."""
    k1, k2, p1, p2, k3 = coeffs
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations if np.any(coeffs) else 0):
        fx, fy = distort(x, y, coeffs)
        ex, ey = fx - xd, fy - yd
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2))  # d(radial)/d(r2) * 2
        j11 = radial + x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
        j12 = x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        j21 = x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        j22 = radial + y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
        det = j11 * j22 - j12 * j21
        x = x - (j22 * ex - j12 * ey) / det
        y = y - (-j21 * ex + j11 * ey) / det
        if max(np.abs(ex).max(), np.abs(ey).max()) < 1e-13:
            break  # converged (quadratically): further steps change nothing
    fx, fy = distort(x, y, coeffs)
    residual = float(max(np.abs(fx - xd).max(), np.abs(fy - yd).max()))
    return x, y, residual


COARSE = 4  # px between the samples of the coarse visibility pass (images >= 320 px wide)


@dataclass(frozen=True)
class _RayGrid:
    """Camera rays of a pixel grid and the screen-space tables to bound a rectangle on it.

    rays: (3, h·w) float32 (x, y, 1) in the camera, rays_hw3 the same as (h, w, 3);
    shape: (h, w); frustum: (x_min, x_max,
    y_min, y_max) normalized; row_ymax/row_ymin/col_xmax/col_xmin: monotone envelopes of the
    rows' and columns' y and x, so ``searchsorted`` gives the rows/columns an interval can hit."""

    rays: np.ndarray
    rays_hw3: np.ndarray
    shape: tuple[int, int]
    frustum: tuple[float, float, float, float]
    row_ymax: np.ndarray
    row_ymin: np.ndarray
    col_xmax: np.ndarray
    col_xmin: np.ndarray

    @classmethod
    def of(cls, x: np.ndarray, y: np.ndarray) -> _RayGrid:
        x, y = np.ascontiguousarray(x), np.ascontiguousarray(y)
        xyz = np.stack([x, y, np.ones_like(x)]).astype(np.float32)
        return cls(
            xyz.reshape(3, -1),
            np.ascontiguousarray(xyz.transpose(1, 2, 0)),
            x.shape,
            (x.min(), x.max(), y.min(), y.max()),
            np.maximum.accumulate(y.max(axis=1)),
            np.minimum.accumulate(y.min(axis=1)[::-1])[::-1],
            np.maximum.accumulate(x.max(axis=0)),
            np.minimum.accumulate(x.min(axis=0)[::-1])[::-1],
        )


class Renderer:
    """Renders ``world`` as seen by ``camera``: 8-bit grayscale, ``camera.height × camera.width``.

    noise_sigma: std of additive Gaussian pixel noise, grey levels (0 disables it).
    falloff: relative brightness lost with distance (``1 − falloff·t²/(t² + 36 m²)``, t the
        depth) and vignetting toward the image corners, both mild like a real lens and sensor.
    seed: makes the pixel noise reproducible (frame ``i`` of a run always gets the same noise).
    """

    def __init__(
        self, world: World, camera: CameraModel, noise_sigma: float = 1.5, falloff: float = 0.3, seed: int = 0
    ):
        self.world = world
        self.camera = camera
        self.coeffs = radtan_coefficients(camera)
        h, w = camera.height, camera.width
        cols, rows = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        xd = (cols - camera.cx) / camera.fx
        yd = (rows - camera.cy) / camera.fy
        x, y, residual = undistort(xd, yd, self.coeffs)
        # 1e-7 normalized is ~6e-5 px: the ray grid is exact for all practical purposes.
        if not residual < 1e-7 or not np.all(np.isfinite(x)):
            raise VimuError(
                f"distortion {tuple(self.coeffs)} cannot be inverted over the image"
                f" (residual {residual:.2g})",
                source="camera",
                field="distortion",
            )
        # Rays (x, y, 1) in the camera frame: the hit parameter along them is the depth z.
        self.rays = np.stack([x, y, np.ones_like(x)]).reshape(3, -1).astype(np.float32)
        self._grid = _RayGrid.of(x, y)
        self.frustum = self._grid.frustum
        # Large images are cast in two passes: which rectangle every COARSE-th pixel sees,
        # then each visible rectangle only over the pixels around its coarse samples (the
        # screen bounds of a rectangle seen at a slant cover far more than it shows).
        self._coarse = _RayGrid.of(x[::COARSE, ::COARSE], y[::COARSE, ::COARSE]) if w >= 4 * 80 else None
        self.focal = 0.5 * (camera.fx + camera.fy)
        self.noise_sigma = float(noise_sigma)
        self.seed = int(seed)
        r2 = ((cols - camera.cx) / w) ** 2 + ((rows - camera.cy) / w) ** 2
        self._vignette = (1.0 - 0.6 * falloff * r2 / 0.3125).astype(np.float32)  # 0.3125: corner r2 at 4:3
        self.falloff = float(falloff)
        self._corners = np.stack([r.corners() for r in world.rects])  # (R, 4, 3) world
        self._a_of = np.array([PLANE_AXES[ax][0] for ax in world.axis])
        self._b_of = np.array([PLANE_AXES[ax][1] for ax in world.axis])
        extent = (world.hi - world.lo) * world.density
        org = world.tile_origin
        bounds = (org[:, 0], org[:, 0] + extent[:, 0], org[:, 1], org[:, 1] + extent[:, 1])
        self._tile_bounds = tuple(v.astype(np.float32) for v in bounds)  # comparisons stay float32
        # All mip levels stacked in one image (level k below level k-1), so one remap samples
        # any level: a level-0 texel coordinate c maps to c·2⁻ᵏ + (first row of level k).
        levels = world.atlas
        if any(a.shape[0] * 2**k != levels[0].shape[0] for k, a in enumerate(levels)):
            raise ValueError("atlas pyramid heights must halve exactly per level")
        self._mip = np.zeros((sum(a.shape[0] for a in levels), levels[0].shape[1]), np.uint8)
        starts = np.cumsum([0] + [a.shape[0] for a in levels[:-1]])
        for level, start in zip(levels, starts, strict=True):
            self._mip[start : start + level.shape[0], : level.shape[1]] = level
        self._levels = len(levels)
        self._rows0 = np.float32(levels[0].shape[0])
        self._footprint = np.float32(world.density / self.focal)
        if self.noise_sigma > 0:
            # A bank of noise twice a frame; each frame reads it at a random offset (drawing
            # 300k normals per frame would cost more than the ray casting).
            bank_rng = np.random.default_rng([self.seed, 104729])
            # +0.5: the final truncation to uint8 then rounds.
            self._noise = (bank_rng.standard_normal(2 * h * w) * self.noise_sigma + 0.5).astype(np.float32)

    # -----------------------------------------------------------------------------------
    def _screen_bounds(self, R_world_cam: np.ndarray, p_world_cam: np.ndarray, grid: _RayGrid | None = None):
        """Per rectangle: pixel rows/columns of ``grid`` (default: the image) that may see it
        and its nearest depth (m).

        Returns (visible indices sorted near to far, r0, r1, c0, c1, zmin) for those."""
        grid = grid or self._grid
        pts = (self._corners - p_world_cam) @ R_world_cam  # (R, 4, 3) camera frame
        nxt = np.roll(pts, -1, axis=1)
        z, zn = pts[..., 2], nxt[..., 2]
        # Clip each quad against the near plane: keep corners in front plus edge crossings.
        cross = (z - NEAR) * (zn - NEAR) < 0
        s = np.where(cross, (NEAR - z) / np.where(cross, zn - z, 1.0), 0.0)
        edge = pts + s[..., None] * (nxt - pts)
        cand = np.concatenate([pts, edge], axis=1)  # (R, 8, 3)
        ok = np.concatenate([z >= NEAR, cross], axis=1)
        depth = np.maximum(cand[..., 2], NEAR)
        xn, yn = cand[..., 0] / depth, cand[..., 1] / depth
        big = np.inf
        x0 = np.where(ok, xn, big).min(axis=1)
        x1 = np.where(ok, xn, -big).max(axis=1)
        y0 = np.where(ok, yn, big).min(axis=1)
        y1 = np.where(ok, yn, -big).max(axis=1)
        zmin = np.where(ok, cand[..., 2], big).min(axis=1)
        fx0, fx1, fy0, fy1 = grid.frustum
        vis = ok.any(axis=1) & (x1 >= fx0) & (x0 <= fx1) & (y1 >= fy0) & (y0 <= fy1)
        idx = np.flatnonzero(vis)
        r0 = np.searchsorted(grid.row_ymax, y0[idx], side="left")
        r1 = np.searchsorted(grid.row_ymin, y1[idx], side="right")
        c0 = np.searchsorted(grid.col_xmax, x0[idx], side="left")
        c1 = np.searchsorted(grid.col_xmin, x1[idx], side="right")
        keep = (r1 > r0) & (c1 > c0)
        idx, r0, r1, c0, c1 = idx[keep], r0[keep], r1[keep], c0[keep], c1[keep]
        order = np.argsort(zmin[idx], kind="stable")
        return idx[order], r0[order], r1[order], c0[order], c1[order], zmin[idx][order]

    def cast(self, R_world_cam: np.ndarray, p_world_cam: np.ndarray):
        """Ray-cast one pose. Returns (depth (h, w) m along the optical axis, map_x, map_y
        (h, w) texel edge coordinates in atlas level 0, normal_rate (h, w): |n · ray| of the
        surface hit, with ray = R_world_cam (x, y, 1)); depth is inf where no surface is hit."""
        R = np.asarray(R_world_cam, dtype=float)
        p = np.asarray(p_world_cam, dtype=float)
        bounds = self._screen_bounds(R, p)
        if self._coarse is not None:
            bounds = self._refine_bounds(
                bounds, self._trace(R, p, self._coarse, self._screen_bounds(R, p, self._coarse), True)
            )
        return self._trace(R, p, self._grid, bounds)

    def _refine_bounds(self, bounds, coarse_ids: np.ndarray):
        """Shrink each rectangle's pixel window to its coarse samples' box, dilated by one
        coarse cell; drop rectangles no coarse sample sees (ones under ~COARSE px)."""
        from scipy.ndimage import find_objects

        boxes = find_objects(coarse_ids + 1)
        keep = []
        h, w = self._grid.shape
        for i, (k, ra, rb, ca, cb) in enumerate(zip(*bounds[:5], strict=True)):
            box = boxes[k] if k < len(boxes) else None
            if box is None:
                continue
            rs, cs = box
            ra = max(int(ra), (rs.start - 1) * COARSE)
            rb = min(int(rb), rs.stop * COARSE + 1, h)
            ca = max(int(ca), (cs.start - 1) * COARSE)
            cb = min(int(cb), cs.stop * COARSE + 1, w)
            if rb > ra and cb > ca:
                keep.append((i, ra, rb, ca, cb))
        if not keep:
            return tuple(b[:0] for b in bounds)
        sel, ra, rb, ca, cb = (np.array(v) for v in zip(*keep, strict=True))
        return bounds[0][sel], ra, rb, ca, cb, bounds[5][sel]

    def _trace(self, R: np.ndarray, p: np.ndarray, grid: _RayGrid, bounds, ids: bool = False):
        """The per-rectangle hit tests over ``grid`` within ``bounds`` (see ``_screen_bounds``).

        Returns (depth, map_x, map_y, normal_rate) (see ``cast``), or with ``ids`` only the
        (h, w) int32 index of the rectangle each ray hits (−1: none)."""
        h, w = grid.shape
        # Ray directions in the world, in texels per metre of depth (cv2.transform is ~3x
        # faster than a (3, 3) @ (3, n) matmul here).
        dd = cv2.split(cv2.transform(grid.rays_hw3, (R * self.world.density).astype(np.float32)))
        depth = np.full((h, w), np.inf, np.float32)
        rect_id = np.full((h, w), -1, np.int32) if ids else None
        map_x = np.full((h, w), -1e4, np.float32)  # off-atlas: remap's border (0)
        map_y = np.full((h, w), -1e4, np.float32)
        normal_rate = np.ones((h, w), np.float32)
        world = self.world
        idx, r0, r1, c0, c1, zmin = bounds
        # The camera centre's offset per rectangle, in atlas texels, so that a hit's atlas
        # coordinate is t·(ray·density) + offset with no further arithmetic.
        org = world.tile_origin
        offset_u = ((p[self._a_of] - world.lo[:, 0]) * world.density + org[:, 0]).astype(np.float32)
        offset_v = ((p[self._b_of] - world.lo[:, 1]) * world.density + org[:, 1]).astype(np.float32)
        ox, ux, oy, vy = self._tile_bounds
        with np.errstate(invalid="ignore", over="ignore"):
            for k, ra, rb, ca, cb, zk in zip(idx, r0, r1, c0, c1, zmin, strict=True):
                win = (slice(ra, rb), slice(ca, cb))
                best = depth[win]
                if zk >= best.max():
                    continue  # everything in its bounds is already covered by nearer surfaces
                ax = int(world.axis[k])
                a, b = PLANE_AXES[ax]
                # Depth of the hit (the density cancels; u and v come out in texels).
                t = np.float32((world.coord[k] - p[ax]) * world.density) / dd[ax][win]
                u0, v0 = offset_u[k], offset_v[k]
                u = t * dd[a][win]
                u += u0
                v = t * dd[b][win]
                v += v0
                hit = (u >= ox[k]) & (u <= ux[k]) & (v >= oy[k]) & (v <= vy[k]) & (t > NEAR) & (t < best)
                np.copyto(best, t, where=hit)
                if ids:
                    rect_id[win][hit] = k
                    continue
                np.copyto(map_x[win], u, where=hit)
                np.copyto(map_y[win], v, where=hit)
                np.copyto(normal_rate[win], dd[ax][win], where=hit)
        if ids:
            return rect_id
        np.abs(normal_rate, out=normal_rate)
        normal_rate *= np.float32(1.0 / self.world.density)
        return depth, map_x, map_y, normal_rate

    def render(self, R_world_cam: np.ndarray, p_world_cam: np.ndarray, frame: int = 0) -> np.ndarray:
        """(h, w) uint8 image of the world from the camera pose ``T_world_cam``.

        R_world_cam: (3, 3) camera → world; p_world_cam: (3,) m, the camera centre in world.
        frame: selects the pixel noise, so re-rendering a frame reproduces it exactly."""
        img, _ = self.radiance(R_world_cam, p_world_cam)
        if self.noise_sigma > 0:
            n = img.size
            start = int(np.random.default_rng([self.seed, int(frame)]).integers(0, n))
            img += self._noise[start : start + n].reshape(img.shape)
        else:
            img += 0.5
        np.clip(img, 0.0, 255.0, out=img)
        return img.astype(np.uint8)  # truncation after the +0.5: rounding

    def radiance(self, R_world_cam: np.ndarray, p_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The noise-free image before quantization, (h, w) float32 grey levels (not clipped),
        and the depth (h, w) m along the optical axis (inf where nothing is hit)."""
        depth, map_x, map_y, normal_rate = self.cast(R_world_cam, p_world_cam)
        # Texel footprint per pixel (geometric mean of its ellipse's axes) picks the mip level.
        # A pixel spans depth/f metres on a fronto-parallel plane anywhere in a pinhole image;
        # a surface at incidence θ stretches that by 1/cos θ along one axis, and with
        # ray = (x, y, 1) in the camera the geometric mean works out to depth/(f·√|n·ray|).
        # Pixels that hit nothing get an infinite footprint (the coarsest level; they stay black).
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            np.sqrt(normal_rate, out=normal_rate)
            footprint = depth * self._footprint
            footprint /= normal_rate
        # Level = floor(log2 footprint) from the float's exponent (footprint = m·2ᵉ, m in
        # [0.5, 1)), and the blend weight between the two levels linear in the footprint
        # (2m − 1) rather than in its logarithm: smooth across levels, and no log2/exp2
        # over a megapixel. Footprints below one texel use level 0, beyond the pyramid its top.
        mant, expo = np.frexp(footprint)
        level = expo - 1
        frac = mant * np.float32(2.0)
        frac -= np.float32(1.0)
        low = level < 0
        high = level > self._levels - 2
        frac[low] = 0.0
        frac[high] = 1.0
        np.clip(level, 0, self._levels - 2, out=level)
        # Trilinear: bilinear samples at the two levels around the footprint, blended by frac.
        # Level L sits below the levels before it: rows start at 2·H0·(1 − 2⁻ᴸ), scale 2⁻ᴸ.
        scale = np.ldexp(np.float32(1.0), -level)
        rows = self._rows0
        img = None
        for _ in range(2):
            mx = map_x * scale
            mx -= 0.5
            my = map_y - 2.0 * rows
            my *= scale
            my += 2.0 * rows - 0.5
            sample = cv2.remap(self._mip, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            if img is None:
                img = sample.astype(np.float32)
                scale *= 0.5
            else:
                img += frac * (sample - img)
        # Distance falloff 1 − f·t²/(t² + 36 m²), written so t = inf gives a finite 1 − f.
        t2 = depth * depth
        t2 += 36.0
        shade = np.divide(np.float32(36.0 * self.falloff), t2)
        shade += np.float32(1.0 - self.falloff)
        shade *= self._vignette
        img *= shade
        return img, depth
