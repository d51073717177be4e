"""A textured indoor world like the paper's test site: a ring of hallways with rooms.

The world is a set of axis-aligned rectangles (walls, floor, ceiling, doors, pillars, boxes,
ceiling lights). Each rectangle carries its own procedural texture, precomputed once per seed
as a grayscale tile (value noise at several scales, posters, checker patches, dots, floor and
ceiling tile grids, world-fixed lighting baked in) so that a renderer only does bilinear
lookups. Every texture is unique: repeated patterns would make feature matching ambiguous.

Frames: ``world`` is gravity-aligned with Z up (CONVENTIONS: frames); the floor is ``z = 0``.
The hallway centre line is the rectangle (0, 0)–(14, 8) m, corridors are 2.2 m wide and
2.8 m high.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from vimu.core.sequence import CameraModel
from vimu.fusion.motion import hallway_loop

# In-plane axes (u, v) for a rectangle whose normal is along axis 0, 1 or 2 (x, y, z).
PLANE_AXES: tuple[tuple[int, int], ...] = ((1, 2), (0, 2), (0, 1))

HALL_LENGTH = 14.0  # m, centre-line extent along x
HALL_DEPTH = 8.0  # m, centre-line extent along y
HALL_WIDTH = 2.2  # m, corridor width
CEILING = 2.8  # m
DOOR_HEIGHT = 2.1  # m
MAX_PANEL = 6.0  # m: longer surfaces are split so no texture tile gets huge

# Texels per metre: ~8 mm texels; at 640x480 (f ≈ 615 px) a texel spans one pixel at ~5 m.
TEXEL_DENSITY = 128.0
# Atlas width in texels; cv2.remap needs source images below 32767 px per side.
ATLAS_WIDTH = 8192
LIGHT_RANGE = 12.0  # m, see _lighting
# Texel budget of a world's level-0 atlas (bytes, grayscale): bounds memory and build time.
MAX_TEXELS = 48_000_000
# Each tile is padded by replicated texels so bilinear lookups at a rectangle's edge (and
# at the coarser pyramid levels) never bleed into the neighbouring tile.
TILE_PAD = 8
# Grey level gain: puts a typical lit wall near mid-grey, with posters clipping at white.
EXPOSURE = 1.5


@dataclass(frozen=True)
class Rect:
    """One axis-aligned textured rectangle.

    axis: the normal's axis (0 = x, 1 = y, 2 = z); coord: the plane ``X[axis] = coord``, m.
    lo, hi: (2,) m, bounds along the in-plane axes ``PLANE_AXES[axis]`` (u, v).
    kind: ``"wall"``, ``"floor"``, ``"ceiling"``, ``"door"``, ``"box"``, ``"pillar"``, ``"light"``.
    albedo: reflectance scale in (0, 1].
    """

    axis: int
    coord: float
    lo: tuple[float, float]
    hi: tuple[float, float]
    kind: str
    albedo: float = 0.85

    @property
    def size(self) -> tuple[float, float]:
        return self.hi[0] - self.lo[0], self.hi[1] - self.lo[1]

    def corners(self) -> np.ndarray:
        """(4, 3) m, the corners in the world frame (u-major order)."""
        a, b = PLANE_AXES[self.axis]
        out = np.zeros((4, 3))
        out[:, self.axis] = self.coord
        out[:, a] = [self.lo[0], self.hi[0], self.hi[0], self.lo[0]]
        out[:, b] = [self.lo[1], self.lo[1], self.hi[1], self.hi[1]]
        return out


@dataclass
class World:
    """Rectangles and their textures packed into one atlas (with a mip pyramid).

    rects: the geometry. axis (R,) int, coord (R,) m, lo/hi (R, 2) m: the same as arrays.
    atlas: list of uint8 images, level 0 full resolution, level k downsampled by 2**k.
    tile_origin: (R, 2) float, texel position (x, y) in level 0 of each rectangle's (lo_u, lo_v)
        corner; a world point with in-plane coordinates (u, v) samples the atlas at
        ``tile_origin + (u - lo_u, v - lo_v) * density``.
    density: texels per metre.
    lights: (L, 3) m, the ceiling-light positions used for the baked lighting.
    """

    rects: list[Rect]
    axis: np.ndarray
    coord: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    atlas: list[np.ndarray]
    tile_origin: np.ndarray
    density: float
    lights: np.ndarray

    def __len__(self) -> int:
        return len(self.rects)


def _texels(length_m: float, density: float) -> int:
    return max(2, int(np.ceil(length_m * density)))


# ---------------------------------------------------------------------------------------
# Geometry


def _split(lo: float, hi: float, max_len: float = MAX_PANEL) -> list[tuple[float, float]]:
    n = max(1, int(np.ceil((hi - lo) / max_len - 1e-9)))
    edges = np.linspace(lo, hi, n + 1)
    return list(zip(edges[:-1], edges[1:], strict=True))


def _wall(axis: int, coord: float, a0: float, a1: float, openings=(), kind="wall", albedo=0.85) -> list[Rect]:
    """A vertical wall from a0 to a1 along its horizontal axis, floor to ceiling, with door
    openings ``(s0, s1)`` (a lintel spans each opening above the door height)."""
    rects: list[Rect] = []
    cursor = a0
    for s0, s1 in sorted(openings):
        for u0, u1 in _split(cursor, s0):
            rects.append(Rect(axis, coord, (u0, 0.0), (u1, CEILING), kind, albedo))
        rects.append(Rect(axis, coord, (s0, DOOR_HEIGHT), (s1, CEILING), kind, albedo))
        cursor = s1
    for u0, u1 in _split(cursor, a1):
        rects.append(Rect(axis, coord, (u0, 0.0), (u1, CEILING), kind, albedo))
    return rects


def _slab(z: float, x0: float, x1: float, y0: float, y1: float, kind: str, albedo: float) -> list[Rect]:
    """A horizontal surface (floor or ceiling) split into panels."""
    return [
        Rect(2, z, (u0, v0), (u1, v1), kind, albedo) for u0, u1 in _split(x0, x1) for v0, v1 in _split(y0, y1)
    ]


def _box(lo, hi, kind: str, albedo: float) -> list[Rect]:
    """An axis-aligned box standing on the floor: its four sides and its top."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    rects = []
    for axis in range(3):
        a, b = PLANE_AXES[axis]
        for coord in (lo[axis], hi[axis]):
            if axis == 2 and coord <= 0.0:
                continue  # the bottom face rests on the floor and is never seen
            rects.append(Rect(axis, float(coord), (lo[a], lo[b]), (hi[a], hi[b]), kind, albedo))
    return rects


def _room(x0: float, x1: float, y0: float, y1: float, open_side: str) -> list[Rect]:
    """A room's floor, ceiling and the three walls other than the corridor side ``open_side``."""
    rects = _slab(0.0, x0, x1, y0, y1, "floor", 0.7) + _slab(CEILING, x0, x1, y0, y1, "ceiling", 0.95)
    sides = {
        "south": (1, y0, x0, x1),
        "north": (1, y1, x0, x1),
        "west": (0, x0, y0, y1),
        "east": (0, x1, y0, y1),
    }
    for name, (axis, coord, a0, a1) in sides.items():
        if name != open_side:
            rects += _wall(axis, coord, a0, a1, albedo=0.8)
    return rects


def hallway_geometry(rng: np.random.Generator) -> tuple[list[Rect], np.ndarray]:
    """The rectangles of the hallway ring with three rooms, and the ceiling-light positions.

    Returns (rects, lights (L, 3) m in world)."""
    h = HALL_WIDTH / 2
    L, D = HALL_LENGTH, HALL_DEPTH
    xo0, xo1, yo0, yo1 = -h, L + h, -h, D + h  # outer walls
    xi0, xi1, yi0, yi1 = h, L - h, h, D - h  # the inner block
    rects: list[Rect] = []
    # Outer walls, with doors into three rooms.
    rects += _wall(1, yo0, xo0, xo1, openings=[(6.0, 7.0)])
    rects += _wall(1, yo1, xo0, xo1, openings=[(3.5, 4.5)])
    rects += _wall(0, xo0, yo0, yo1)
    rects += _wall(0, xo1, yo0, yo1, openings=[(4.0, 5.0)])
    # The inner block's four outward faces.
    rects += _wall(1, yi0, xi0, xi1)
    rects += _wall(1, yi1, xi0, xi1)
    rects += _wall(0, xi0, yi0, yi1)
    rects += _wall(0, xi1, yi0, yi1)
    # Corridor floor and ceiling: the south and north strips run the full length.
    for z, kind, albedo in ((0.0, "floor", 0.7), (CEILING, "ceiling", 0.95)):
        rects += _slab(z, xo0, xo1, yo0, yi0, kind, albedo)
        rects += _slab(z, xo0, xo1, yi1, yo1, kind, albedo)
        rects += _slab(z, xo0, xi0, yi0, yi1, kind, albedo)
        rects += _slab(z, xi1, xo1, yi0, yi1, kind, albedo)
    # Rooms behind the doors.
    rects += _room(4.0, 9.0, yo0 - 4.0, yo0, "north")
    rects += _room(1.5, 6.5, yo1, yo1 + 3.5, "south")
    rects += _room(xo1, xo1 + 4.0, 2.5, 6.5, "west")
    # Closed doors on the inner block, standing 3 cm proud of the wall.
    eps = 0.03
    for x in (3.0, 9.5):
        rects.append(Rect(1, yi0 - eps, (x, 0.0), (x + 0.95, DOOR_HEIGHT), "door", 0.6))
        rects.append(Rect(1, yi1 + eps, (x + 1.0, 0.0), (x + 1.95, DOOR_HEIGHT), "door", 0.6))
    for y in (2.5,):
        rects.append(Rect(0, xi0 - eps, (y, 0.0), (y + 0.95, DOOR_HEIGHT), "door", 0.6))
        rects.append(Rect(0, xi1 + eps, (y + 1.5, 0.0), (y + 2.45, DOOR_HEIGHT), "door", 0.6))
    # Pillars against the outer walls.
    for x in (2.0, 11.0):
        rects += _box((x, yo0, 0.0), (x + 0.35, yo0 + 0.3, CEILING), "pillar", 0.8)
        rects += _box((x + 1.0, yo1 - 0.3, 0.0), (x + 1.35, yo1, CEILING), "pillar", 0.8)
    # Boxes and cabinets along the walls, placed at random but clear of the centre line.
    spots = [(1, yo0, 0.0, L), (1, yo1, 0.0, L), (0, xo0, 0.0, D), (0, xo1, 0.0, D)]
    for axis, wall, a0, a1 in spots:
        for s in rng.uniform(a0 + 0.5, a1 - 0.5, size=3):
            width, depth, height = rng.uniform(0.3, 0.8), rng.uniform(0.25, 0.5), rng.uniform(0.3, 1.2)
            inward = 1.0 if wall < 1.0 else -1.0
            lo = np.zeros(3)
            hi = np.array([0.0, 0.0, height])
            lo[1 - axis], hi[1 - axis] = s, s + width
            lo[axis], hi[axis] = sorted((wall, wall + inward * depth))
            rects += _box(lo, hi, "box", float(rng.uniform(0.5, 1.0)))
    # Ceiling lights every ~3 m along the centre line, 1 cm below the ceiling.
    lights = []
    for x in np.arange(0.5, L, 3.0):
        lights += [(x, 0.0), (x, D)]
    for y in np.arange(2.5, D - 1.0, 3.0):
        lights += [(0.0, y), (L, y)]
    lights += [(6.5, yo0 - 2.0), (4.0, yo1 + 1.75), (xo1 + 2.0, 4.5)]
    light_pos = np.array([(x, y, CEILING - 0.01) for x, y in lights])
    for x, y, z in light_pos:
        rects.append(Rect(2, z, (x - 0.6, y - 0.15), (x + 0.6, y + 0.15), "light", 1.0))
    return rects, light_pos


# ---------------------------------------------------------------------------------------
# Textures


def _value_noise(h: int, w: int, cell: int, rng: np.random.Generator) -> np.ndarray:
    """(h, w) float32 smooth noise in [0, 1] with features of ``cell`` texels."""
    gh, gw = h // cell + 3, w // cell + 3
    grid = rng.random((gh, gw), dtype=np.float32)
    big = cv2.resize(grid, (gw * cell, gh * cell), interpolation=cv2.INTER_CUBIC)
    oy, ox = rng.integers(0, cell, size=2)
    return big[oy : oy + h, ox : ox + w]


def _draw_posters(img: np.ndarray, rng: np.random.Generator, count: int, density: float) -> None:
    h, w = img.shape
    for _ in range(count):
        pw = int(rng.uniform(0.08, 0.7) * density)
        ph = int(rng.uniform(0.08, 0.9) * density)
        x, y = int(rng.integers(-pw // 2, w)), int(rng.integers(-ph // 2, h))
        level = float(rng.uniform(0.0, 1.0))
        cv2.rectangle(img, (x, y), (x + pw, y + ph), level, thickness=-1)
        if rng.random() < 0.6:  # an inner panel or stripes: more corners per poster
            m = max(2, pw // 6)
            inner = 1.0 - level if rng.random() < 0.5 else float(rng.uniform(0, 1))
            if rng.random() < 0.5:
                cv2.rectangle(img, (x + m, y + m), (x + pw - m, y + ph // 2), inner, thickness=-1)
            else:
                step = max(4, ph // int(rng.integers(3, 7)))
                for yy in range(y + m, y + ph - m, 2 * step):
                    cv2.rectangle(img, (x + m, yy), (x + pw - m, yy + step), inner, thickness=-1)
        if rng.random() < 0.5:
            cv2.rectangle(img, (x, y), (x + pw, y + ph), float(rng.uniform(0, 1)), thickness=max(1, pw // 25))


def _draw_checkers(img: np.ndarray, rng: np.random.Generator, count: int, density: float) -> None:
    h, w = img.shape
    for _ in range(count):
        sq = max(3, int(rng.uniform(0.03, 0.1) * density))
        nx, ny = rng.integers(3, 7, size=2)
        x0, y0 = int(rng.integers(0, max(1, w - sq))), int(rng.integers(0, max(1, h - sq)))
        dark, light = sorted(rng.uniform(0, 1, size=2))
        light = max(light, dark + 0.4)
        for i in range(ny):
            for j in range(nx):
                level = light if (i + j) % 2 else dark
                p = (x0 + j * sq, y0 + i * sq)
                cv2.rectangle(img, p, (p[0] + sq - 1, p[1] + sq - 1), level, thickness=-1)


def _draw_dots(img: np.ndarray, rng: np.random.Generator, count: int, density: float) -> None:
    h, w = img.shape
    xs, ys = rng.integers(0, w, size=count), rng.integers(0, h, size=count)
    radii = (rng.uniform(0.01, 0.04, size=count) * density).astype(int) + 1
    levels = rng.uniform(0, 1, size=count)
    for x, y, r, v in zip(xs, ys, radii, levels, strict=True):
        cv2.circle(img, (int(x), int(y)), int(r), float(v), thickness=-1)


def _draw_text(img: np.ndarray, rng: np.random.Generator, count: int, density: float) -> None:
    """Blocks of "text": lines of small dark or light word-rectangles (1–6 cm), the detail
    that gives corners when the camera is within a metre or two of a wall."""
    h, w = img.shape
    for _ in range(count):
        lines, x0, y0 = int(rng.integers(3, 9)), int(rng.integers(0, w)), int(rng.integers(0, h))
        height = max(2, int(rng.uniform(0.008, 0.015) * density))
        width = int(rng.uniform(0.15, 0.5) * density)
        level = 0.05 if rng.random() < 0.7 else 0.95
        for line in range(lines):
            y = y0 + line * 2 * height
            x = x0
            while x < x0 + width:
                word = max(2, int(rng.uniform(0.01, 0.06) * density))
                cv2.rectangle(img, (x, y), (x + word - 1, y + height - 1), level, thickness=-1)
                x += word + max(2, int(0.008 * density))


def _draw_grid(img: np.ndarray, rng: np.random.Generator, spacing: float, density: float) -> None:
    """Floor or ceiling tiles: a line grid with a slightly different shade per tile."""
    h, w = img.shape
    step = int(spacing * density)
    for y in range(0, h, step):
        for x in range(0, w, step):
            img[y : y + step, x : x + step] *= float(rng.uniform(0.8, 1.2))
    line = 0.15 if rng.random() < 0.5 else 0.9
    for y in range(0, h, step):
        img[y : y + 2, :] = line
    for x in range(0, w, step):
        img[:, x : x + 2] = line


def _lighting(rect: Rect, h: int, w: int, lights: np.ndarray) -> np.ndarray:
    """(h, w) float32 world-fixed illumination of ``rect`` from point lights (no shadows).

    Baked into the texture so the rendered brightness of a surface point does not change
    with the viewpoint (constant brightness helps feature tracking, as in a real hallway)."""
    if rect.kind == "light":
        return np.full((h, w), 1.0, np.float32)
    a, b = PLANE_AXES[rect.axis]
    corners = rect.corners()
    gap = np.maximum(np.maximum(corners.min(0) - lights, 0.0), lights - corners.max(0))
    # Lights beyond LIGHT_RANGE add < 1 % of the normalization each: skip them (a big hall
    # holds hundreds, and the cost is per light and rectangle).
    lights = lights[np.linalg.norm(gap, axis=1) < LIGHT_RANGE]
    n = 32  # irradiance is smooth: evaluate coarsely, then upsample
    u = np.linspace(rect.lo[0], rect.hi[0], n)
    v = np.linspace(rect.lo[1], rect.hi[1], n)
    pts = np.zeros((n, n, 3))
    pts[..., rect.axis] = rect.coord
    pts[..., a] = u[None, :]
    pts[..., b] = v[:, None]
    d = lights[None, None, :, :] - pts[:, :, None, :]
    dist = np.linalg.norm(d, axis=-1) + 0.3
    cos = np.abs(d[..., rect.axis]) / dist  # two-sided surfaces
    irradiance = (cos / dist**2).sum(axis=-1)
    light = 0.45 + 0.55 * np.clip(irradiance / 0.25, 0.0, 1.4)  # ambient (bounce) + direct
    return cv2.resize(light.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)


def rect_texture(rect: Rect, rng: np.random.Generator, lights: np.ndarray, density: float = TEXEL_DENSITY):
    """(h, w) uint8 texture for ``rect``: rows along its v axis, columns along u, ``density``
    texels per metre."""
    su, sv = rect.size
    w, h = _texels(su, density), _texels(sv, density)
    area = su * sv
    if rect.kind == "light":
        img = np.full((h, w), 1.0, np.float32)
        cv2.rectangle(img, (0, 0), (w - 1, h - 1), 0.55, thickness=max(2, int(0.03 * density)))
        return np.clip(img * 255.0, 0, 255).astype(np.uint8)
    img = 0.45 * _value_noise(h, w, int(0.8 * density), rng)
    img += 0.3 * _value_noise(h, w, int(0.2 * density), rng)
    img += 0.25 * _value_noise(h, w, max(2, int(0.04 * density)), rng)
    img = np.ascontiguousarray(img)
    if rect.kind in ("floor", "ceiling"):
        _draw_grid(img, rng, 0.6 if rect.kind == "ceiling" else 0.5, density)
        _draw_dots(img, rng, int(15 * area), density)
        _draw_checkers(img, rng, int(0.4 * area), density)
        _draw_posters(img, rng, int(0.3 * area), density)
    else:
        _draw_posters(img, rng, int(2.5 * area) + 1, density)
        _draw_checkers(img, rng, int(0.6 * area) + 1, density)
        _draw_text(img, rng, int(0.8 * area) + 1, density)
        _draw_dots(img, rng, int(20 * area) + 2, density)
    if rect.kind == "door":
        cv2.rectangle(img, (0, 0), (w - 1, h - 1), 0.1, thickness=int(0.05 * density))
        hx, hy = int(0.8 * w), int(0.48 * h)
        cv2.rectangle(img, (hx, hy), (hx + int(0.12 * density), hy + int(0.03 * density)), 0.95, thickness=-1)
    img *= EXPOSURE * rect.albedo * _lighting(rect, h, w, lights)
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------------------
# Atlas


def _pack(tiles: list[np.ndarray], width: int, pad: int) -> tuple[np.ndarray, np.ndarray]:
    """Shelf-pack padded tiles into one image. Returns (atlas, (R, 2) texel origin x, y)."""
    order = sorted(range(len(tiles)), key=lambda i: -tiles[i].shape[0])
    origins = np.zeros((len(tiles), 2))
    x = y = shelf = 0
    placed = []
    for i in order:
        th, tw = tiles[i].shape[0] + 2 * pad, tiles[i].shape[1] + 2 * pad
        if tw > width:
            raise ValueError(f"texture tile {tw} texels wide exceeds the atlas width {width}")
        if x + tw > width:
            x, y, shelf = 0, y + shelf, 0
        placed.append((i, x, y))
        origins[i] = (x + pad, y + pad)
        x += tw
        shelf = max(shelf, th)
    height = y + shelf
    # Heights and widths that are multiples of 2**levels keep the pyramid's texel grid aligned.
    height = int(np.ceil(height / 16) * 16)
    atlas = np.zeros((height, width), np.uint8)
    for i, x0, y0 in placed:
        padded = cv2.copyMakeBorder(tiles[i], pad, pad, pad, pad, cv2.BORDER_REPLICATE)
        atlas[y0 : y0 + padded.shape[0], x0 : x0 + padded.shape[1]] = padded
    if height >= 32767:
        raise ValueError(f"texture atlas of {height} rows exceeds what cv2.remap can sample")
    return atlas, origins


def _pyramid(atlas: np.ndarray, levels: int) -> list[np.ndarray]:
    out = [atlas]
    for _ in range(levels - 1):
        h, w = out[-1].shape
        out.append(cv2.resize(out[-1], (w // 2, h // 2), interpolation=cv2.INTER_AREA))
    return out


def world_from_tiles(
    rects: list[Rect], tiles: list[np.ndarray], lights: np.ndarray, density: float = TEXEL_DENSITY
) -> World:
    """Pack given textures into a ``World`` with its atlas pyramid: one uint8 tile per
    rectangle, rows along v and columns along u, ``density`` texels per metre, shaped
    ``(ceil(size_v·density), ceil(size_u·density))`` (at least 2 × 2)."""
    for i, (rect, tile) in enumerate(zip(rects, tiles, strict=True)):
        want = (_texels(rect.size[1], density), _texels(rect.size[0], density))
        if tile.shape != want or tile.dtype != np.uint8:
            raise ValueError(f"tile {i} is {tile.shape} {tile.dtype}, expected {want} uint8")
    atlas, origins = _pack(tiles, ATLAS_WIDTH, TILE_PAD)
    return World(
        rects=rects,
        axis=np.array([r.axis for r in rects], dtype=np.int64),
        coord=np.array([r.coord for r in rects]),
        lo=np.array([r.lo for r in rects]),
        hi=np.array([r.hi for r in rects]),
        atlas=_pyramid(atlas, 4),
        tile_origin=origins,
        density=density,
        lights=np.asarray(lights, dtype=float).reshape(-1, 3),
    )


def build_world(rects: list[Rect], lights: np.ndarray, seed: int, density: float = TEXEL_DENSITY) -> World:
    """Texture every rectangle (deterministic per ``seed``) and pack the atlas pyramid."""
    tiles = [rect_texture(r, np.random.default_rng([seed, i]), lights, density) for i, r in enumerate(rects)]
    return world_from_tiles(rects, tiles, lights, density)


def hallway_world(seed: int = 0, density: float = TEXEL_DENSITY) -> World:
    """The default world: the hallway ring with rooms, boxes, doors, pillars and lights."""
    rects, lights = hallway_geometry(np.random.default_rng([seed, 7919]))
    return build_world(rects, lights, seed, density)


# ---------------------------------------------------------------------------------------
# Rig and paths

#: Rotation body → robot base. The base is what the motion builders move (x forward, y left,
#: z up); the body is the rig's frame, which (as in the paper's Kalibr calibration) is the
#: RealSense IMU ``imu0``: x right, y down, z forward, like the camera it sits next to.
R_BASE_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
ROBOT_HEIGHT = 0.45  # m, body origin above the floor on the ground robot (the IMU column spans ±0.15 m)
HANDHELD_HEIGHT = 1.35  # m, a rig held at chest height


def realsense_color_camera(rate_hz: float = 20.0) -> CameraModel:
    """A RealSense D435i colour camera at 640×480 (pinhole + radtan), mounted in the body.

    The colour camera shares the D435i housing with its IMU (the body, ``imu0``): it looks
    forward along body z, about 1.5 cm to the side of the IMU, with a small residual
    rotation as a factory calibration leaves it. The MagPIE IMU column (imu1..imu5) then
    sits 0.0–0.16 m from the camera along body y."""
    return CameraModel(
        fx=615.3,
        fy=615.7,
        cx=321.4,
        cy=243.1,
        width=640,
        height=480,
        distortion_model="radtan",
        distortion=(0.12, -0.25, 0.0010, -0.0005),
        R_body_cam=Rotation.from_rotvec([0.003, -0.002, 0.0015]).as_matrix(),
        p_body_cam=np.array([0.0148, -0.0004, 0.0032]),
        rate_hz=rate_hz,
    )


def hallway_drive_waypoints(laps: int = 1, spacing: float = 1.0) -> np.ndarray:
    """(n, 2) m, world x, y: the hallway ring's centre line with 1 m-radius corners,
    counter-clockwise from the middle of the east corridor (≈ 42 m per lap), a waypoint
    every ~``spacing`` m."""
    loop = hallway_loop(HALL_LENGTH, HALL_DEPTH, laps=laps, corner=1.0, spacing=spacing)
    return loop + [HALL_LENGTH / 2, HALL_DEPTH / 2]


def arc_length(points: np.ndarray) -> np.ndarray:
    """(n,) m, distance along a polyline (n, d) from its first point."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def handheld_waypoints(laps: int = 1, spacing: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A walk around the ring at chest height: waypoints (n, 3) m weaving ±0.25 m across the
    corridor and bobbing ±5 cm, and attitudes (n, 3) rad (yaw offset from the heading, pitch,
    roll) swaying by up to ±0.15 rad, all as functions of the distance walked so the motion
    does not depend on ``spacing``."""
    xy = hallway_drive_waypoints(laps, spacing)
    s = arc_length(xy)
    tangent = np.gradient(xy, axis=0)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    xy = xy + 0.25 * np.sin(0.7 * s)[:, None] * normal
    z = HANDHELD_HEIGHT + 0.05 * np.sin(1.9 * s)
    attitudes = 0.15 * np.column_stack([0.5 * np.sin(1.3 * s), np.cos(2.1 * s), np.sin(2.9 * s + 0.5)])
    return np.column_stack([xy, z]), attitudes


def _raised(rect: Rect, dz: float) -> Rect:
    """``rect`` moved up by ``dz`` m."""
    if rect.axis == 2:
        return Rect(2, rect.coord + dz, rect.lo, rect.hi, rect.kind, rect.albedo)
    lo, hi = (rect.lo[0], rect.lo[1] + dz), (rect.hi[0], rect.hi[1] + dz)
    return Rect(rect.axis, rect.coord, lo, hi, rect.kind, rect.albedo)


def room_geometry(
    path_xy: np.ndarray, floor_z: float, rng: np.random.Generator, margin: float = 2.5, clearance: float = 1.0
) -> tuple[list[Rect], np.ndarray]:
    """A hall around a given path: one axis-aligned room enclosing ``path_xy`` (n, 2) m with
    ``margin`` m to spare, its floor at ``floor_z``, with pillars on a 3 m grid and boxes
    scattered wherever they keep ``clearance`` m from the path. Used to render images along a
    real recording's trajectory, whose building vimu cannot know. Returns (rects, lights)."""
    x0, y0 = path_xy.min(axis=0) - margin
    x1, y1 = path_xy.max(axis=0) + margin
    rects = _slab(0.0, x0, x1, y0, y1, "floor", 0.7) + _slab(CEILING, x0, x1, y0, y1, "ceiling", 0.95)
    rects += _wall(1, y0, x0, x1) + _wall(1, y1, x0, x1) + _wall(0, x0, y0, y1) + _wall(0, x1, y0, y1)
    # Dense samples of the path, to keep objects off it.
    seg = np.linalg.norm(np.diff(path_xy, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, along[-1], max(2, int(along[-1] / 0.1)))
    dense = np.column_stack([np.interp(s, along, path_xy[:, k]) for k in range(2)])

    def clear(cx: float, cy: float, half: float) -> bool:
        return bool(np.min(np.hypot(dense[:, 0] - cx, dense[:, 1] - cy)) > clearance + half)

    gx, gy = np.arange(x0 + 1.5, x1 - 1.0, 3.0), np.arange(y0 + 1.5, y1 - 1.0, 3.0)
    for cx in gx:
        for cy in gy:
            if clear(cx, cy, 0.25):
                rects += _box((cx - 0.2, cy - 0.2, 0.0), (cx + 0.2, cy + 0.2, CEILING), "pillar", 0.8)
    for _ in range(int((x1 - x0) * (y1 - y0) / 6.0)):
        cx, cy = rng.uniform(x0 + 0.5, x1 - 0.5), rng.uniform(y0 + 0.5, y1 - 0.5)
        size = rng.uniform(0.3, 0.8, size=2)
        if clear(cx, cy, 0.5 * float(size.max()) * np.sqrt(2)):
            lo = (cx - size[0] / 2, cy - size[1] / 2, 0.0)
            hi = (cx + size[0] / 2, cy + size[1] / 2, rng.uniform(0.3, 1.2))
            rects += _box(lo, hi, "box", float(rng.uniform(0.5, 1.0)))
    lights = np.array([(x, y, CEILING - 0.01) for x in gx for y in gy])
    for x, y, z in lights:
        rects.append(Rect(2, z, (x - 0.6, y - 0.15), (x + 0.6, y + 0.15), "light", 1.0))
    return [_raised(r, floor_z) for r in rects], lights + [0.0, 0.0, floor_z]


def room_world(path_xy: np.ndarray, floor_z: float, seed: int = 0, density: float = TEXEL_DENSITY) -> World:
    """The textured hall of :func:`room_geometry` (deterministic per ``seed``).

    A long recording makes a big hall: the texel density is lowered as needed to keep the
    atlas within ``MAX_TEXELS`` (the density used is ``World.density``)."""
    rects, lights = room_geometry(
        np.asarray(path_xy, float), float(floor_z), np.random.default_rng([seed, 7920])
    )
    area = sum(r.size[0] * r.size[1] for r in rects)
    return build_world(rects, lights, seed, min(density, float(np.sqrt(MAX_TEXELS / area))))


def realsense_walk_keys(
    duration_s: float, seed: int, dt: float = 0.05
) -> tuple[np.ndarray, np.ndarray, dict]:
    """A slow hand-held walk around the hallway ring with pauses that pan the camera.

    The key poses are sampled every ``dt`` s of *motion time* u (the time law adds the still
    start and the speed ramps around it): walks of 4–8 s at a speed drawn from 0.3–0.8 m/s
    alternate with pauses of 2.5–3.5 s in which the walker stands and pans the camera to one
    side and back (peak rate 0.9–1.4 rad/s: a pure-rotation stretch), then walks on. The rig
    is held at chest height, weaves ±0.15 m across the corridor, bobs ±1.5 cm at the step
    frequency (1.8 Hz) while walking, looks around slowly (±0.12 rad yaw, ±0.08 rad pitch) and
    carries a hand tremor (3–7 Hz, ~3 mrad).

    Returns (positions (n, 3) m world, attitudes (n, 3) rad (yaw, pitch, roll) of the robot
    base, see ``R_BASE_BODY``), the key time spacing being ``dt``, and a dict describing the
    schedule (walk and pause intervals in motion time, speeds)."""
    rng = np.random.default_rng([seed, 0xD435])
    n = int(np.ceil(duration_s / dt)) + 1
    u = np.arange(n) * dt
    speed = np.zeros(n)
    pan = np.zeros(n)
    schedule = {"walks": [], "pauses": []}
    t = 0.0
    while t < u[-1]:
        walk = float(rng.uniform(4.0, 8.0))
        v = float(rng.uniform(0.3, 0.8))
        speed[(u >= t) & (u < t + walk)] = v
        schedule["walks"].append([round(t, 3), round(min(t + walk, u[-1]), 3), round(v, 3)])
        t += walk
        if t >= u[-1]:
            break
        pause = float(rng.uniform(2.5, 3.5))
        peak = float(rng.uniform(0.9, 1.4))  # rad/s
        amplitude = peak * pause / np.pi  # yaw = A (1 − cos(2πτ/D))/2 peaks at A·π/D
        side = 1.0 if rng.random() < 0.5 else -1.0
        sel = (u >= t) & (u < t + pause)
        pan[sel] = side * amplitude * 0.5 * (1.0 - np.cos(2.0 * np.pi * (u[sel] - t) / pause))
        schedule["pauses"].append([round(t, 3), round(min(t + pause, u[-1]), 3), round(side * peak, 3)])
        t += pause
    # Smooth the speed steps (σ 0.4 s) so walking starts and stops within about a second.
    kernel = np.exp(-0.5 * (np.arange(-30, 31) * dt / 0.4) ** 2)
    kernel /= kernel.sum()
    pad = np.pad(speed, 30, mode="edge")
    speed = np.convolve(pad, kernel, mode="same")[30:-30]
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)])
    loop = hallway_drive_waypoints(laps=int(s[-1] // 40.0) + 2, spacing=0.05)
    along = arc_length(loop)
    xy = np.column_stack([np.interp(s, along, loop[:, k]) for k in range(2)])
    tangent = np.column_stack([np.interp(s + 0.05, along, loop[:, k]) for k in range(2)]) - xy
    heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
    # The walker turns the corners smoothly: heading low-passed over ~1 m of walking.
    hk = np.exp(-0.5 * (np.arange(-40, 41) * dt / 0.6) ** 2)
    hk /= hk.sum()
    heading = np.convolve(np.pad(heading, 40, mode="edge"), hk, mode="same")[40:-40]
    normal = np.column_stack([-np.sin(heading), np.cos(heading)])
    walking = speed / 0.8
    xy = xy + (0.15 * np.sin(0.45 * s))[:, None] * normal
    step = 2.0 * np.pi * 1.8 * u
    z = HANDHELD_HEIGHT + 0.015 * walking * np.sin(step)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=(3, 3))
    freqs = np.array([3.1, 4.7, 6.3])

    def tremor(axis: int) -> np.ndarray:
        return 0.003 * np.sin(freqs[None, :] * 2 * np.pi * u[:, None] + phases[axis]).sum(axis=1) / np.sqrt(3)

    yaw = heading + pan + 0.12 * np.sin(0.21 * u + phases[0, 0]) + tremor(0)
    pitch = -0.06 + 0.08 * np.sin(0.17 * u + phases[1, 0]) + 0.01 * walking * np.sin(step + 1.0) + tremor(1)
    roll = 0.04 * np.sin(0.13 * u + phases[2, 0]) + 0.008 * walking * np.sin(0.5 * step) + tremor(2)
    schedule["distance_m"] = round(float(s[-1]), 3)
    return np.column_stack([xy, z]), np.column_stack([yaw, pitch, roll]), schedule
