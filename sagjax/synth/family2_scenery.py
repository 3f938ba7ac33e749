"""Procedural, photographic-looking scenery for the second scene family.

Written independently of the first family's `background` module, on purpose:
the second family exists to test thresholds chosen on the first, so its
appearance must not share the first family's texture statistics. Everything is
procedural (multi-octave value noise sampled with `cv2.remap` from tileable
tiles, brick and paving bonds, planks, crop rows, foliage with sky holes,
window grids); nothing is downloaded.

The backdrop is ray-cast at a working resolution (at most about 4 MP; the
caller upsamples it and adds full-resolution grain): every pixel's world ray
meets the sky (gradient, sun glow, clouds on a cloud deck), a distant tree
line, the ground plane (its material anti-aliased by the pixel's footprint and
hazed with distance), building faces (brick, plaster, siding, windows, roof
tiles) and tree crowns, painted far to near with a depth buffer that the
caller uses to hide wires behind nearer objects.

Frames: world X east, Y north, Z up (metres); colours BGR floats 0..255.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from .truth import _Cam, _project_polygon

_MAX_REMAP = 16384  # cv2.remap wants maps narrower than SHRT_MAX: flat inputs go in rows


def _smooth(e0, e1, x):
    """Smoothstep from 0 at e0 to 1 at e1 (element-wise; e1 < e0 gives a falling step)."""
    den = np.asarray(e1 - e0, np.float64)
    den = np.where(np.abs(den) < 1e-9, 1e-9, den)
    t = np.clip((x - e0) / den, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _lerp(a, b, t):
    return a + (b - a) * t


class _Tile:
    """Tileable smooth value noise (512 x 512 texels, 8 texels per cell) with
    per-octave rotations and offsets, sampled bilinearly with wrap-around."""

    SIZE = 512
    CELL = 8

    def __init__(self, rng: np.random.Generator):
        n = self.SIZE // self.CELL
        g = rng.random((n, n)).astype(np.float32)
        big = cv2.resize(np.tile(g, (3, 3)), (3 * self.SIZE,) * 2, interpolation=cv2.INTER_CUBIC)
        t = big[self.SIZE : 2 * self.SIZE, self.SIZE : 2 * self.SIZE]
        lo, hi = np.percentile(t, [0.5, 99.5])
        self.t = np.ascontiguousarray(np.clip((t - lo) / (hi - lo), 0.0, 1.0), np.float32)
        self.rot = rng.uniform(0.0, 2 * np.pi, 16)
        self.off = rng.uniform(0.0, self.SIZE, (16, 2))

    def sample(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Noise in [0, 1] at cell coordinates (u, v) (any shape, same shape out)."""
        shape = np.broadcast(u, v).shape
        n = int(np.prod(shape))
        if n == 0:
            return np.zeros(shape, np.float32)
        cols = min(n, _MAX_REMAP)
        rows = -(-n // cols)
        maps = []
        for a in (u, v):
            m = np.empty(rows * cols, np.float32)
            m[:n] = np.broadcast_to(a, shape).ravel()
            m[n:] = 0.0
            m *= np.float32(self.CELL)
            # into [0, SIZE): remap converts maps to 16-bit fixed point
            m -= np.floor(m * np.float32(1.0 / self.SIZE)) * np.float32(self.SIZE)
            maps.append(m.reshape(rows, cols))
        out = cv2.remap(self.t, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        return out.ravel()[:n].reshape(shape)

    def fbm(self, u, v, octaves: int, footprint=None, gain: float = 0.5, first: int = 0):
        """Fractal sum of `octaves` octaves (each twice the frequency), about [0, 1].

        `footprint` (cell units, broadcastable): octaves whose cells are
        smaller than two footprints fade to their mean, so a distant texture
        does not alias into moire."""
        u = np.asarray(u, np.float32)
        v = np.asarray(v, np.float32)
        out = np.zeros(np.broadcast(u, v).shape, np.float32)
        norm = 0.0
        for k in range(first, first + octaves):
            c, s = math.cos(self.rot[k]), math.sin(self.rot[k])
            f = 2.0**k
            ox, oy = self.off[k] / self.CELL
            n = self.sample(f * (c * u - s * v) + ox, f * (s * u + c * v) + oy)
            amp = gain ** (k - first)
            if footprint is not None:
                w = np.clip(1.0 / (f * 2.0 * footprint) - 1.0, 0.0, 1.0).astype(np.float32)
                n = 0.5 + w * (n - 0.5)
            out += amp * n
            norm += amp
        return out / norm


# ----------------------------------------------------------------------------
# Scene description (drawn by the family's geometry stream, rendered here).


@dataclass(frozen=True)
class Building:
    """A box on the ground: corner `origin_m`, horizontal edges `ex_m`,
    `ey_m`, wall height; an optional gable roof of height `roof_m` along ex;
    wall material "brick" | "plaster" | "siding"; colours BGR."""

    origin_m: tuple[float, float, float]
    ex_m: tuple[float, float, float]
    ey_m: tuple[float, float, float]
    height_m: float
    roof_m: float
    wall: str
    wall_bgr: tuple[float, float, float]
    roof_bgr: tuple[float, float, float]
    window_bgr: tuple[float, float, float]
    floors: int


@dataclass(frozen=True)
class Crown:
    """A tree: crown centre and radius (m), trunk to the ground, foliage
    colour (BGR), `density` 0..1 (share of sky holes inverse)."""

    centre_m: tuple[float, float, float]
    radius_m: float
    squash: float  # vertical / horizontal radius
    bgr: tuple[float, float, float]
    density: float
    trunk_m: float  # trunk radius


@dataclass(frozen=True)
class Room:
    """An indoor scene: a wall plane (point, inward normal towards the camera)
    and the floor Z = 0; materials and colours."""

    wall_point_m: tuple[float, float, float]
    wall_normal: tuple[float, float, float]
    wall: str  # "plaster" | "brick" | "panels" | "wallpaper"
    wall_bgr: tuple[float, float, float]
    floor: str  # "planks" | "tiles"
    floor_bgr: tuple[float, float, float]
    light_m: tuple[float, float, float]


@dataclass
class Scenery:
    """Everything behind and below the conductors, in world coordinates."""

    kind: str  # "field" | "lab"
    sky: str  # "clear" | "cumulus" | "overcast" | "hazy" | "dusk"
    ground: str  # "grass" | "paving" | "asphalt" | "gravel" | "rows"
    ground_bgr: tuple[float, float, float]
    ground_angle: float  # orientation of bonds, rows, lane markings (rad)
    haze_m: float
    treeline_m: float  # distance of the tree line (inf: none)
    treeline_height_m: float
    buildings: list[Building] = field(default_factory=list)
    crowns: list[Crown] = field(default_factory=list)
    room: Room | None = None
    sun: tuple[float, float, float] = (0.3, 0.3, 0.9)
    lane_lines: bool = False


# ----------------------------------------------------------------------------
# Materials: colour (n, 3) and full-resolution grain amplitude (n,) at plane
# coordinates (metres) with the pixel's footprint fp (metres).


def _jitter(tile: _Tile, i, j, salt: float) -> np.ndarray:
    """A per-cell random value in [0, 1] (bricks, slabs, planks)."""
    return tile.sample(i * 7.31 + salt, j * 3.17 + 0.37 * salt)


def _bond(u, v, fp, unit_w, unit_h, joint, stagger=0.5):
    """Running bond: per-pixel (joint coverage 0..1, course i, unit j).

    The joint is anti-aliased by the footprint and fades to its mean share
    where a unit is smaller than about two footprints."""
    i = np.floor(v / unit_h)
    shift = stagger * unit_w * np.mod(i, 2.0)
    j = np.floor((u + shift) / unit_w)
    du = (u + shift) - j * unit_w
    dv = v - i * unit_h
    dist = np.minimum(np.minimum(du, unit_w - du), np.minimum(dv, unit_h - dv))
    sharp = 1.0 - _smooth(0.5 * joint - 0.5 * fp, 0.5 * joint + 0.5 * fp, dist)
    mean = min(1.0, joint / unit_h + joint / unit_w)
    resolved = np.clip(unit_h / (3.0 * fp) - 1.0, 0.0, 1.0)
    return _lerp(mean, sharp, resolved), i, j, resolved


def material(name: str, tile: _Tile, u, v, fp, base_bgr) -> tuple[np.ndarray, np.ndarray]:
    """Colour (n, 3) and grain amplitude (n,) of material `name` at plane
    coordinates (u, v) metres with footprint fp metres."""
    base = np.asarray(base_bgr, np.float32)
    u = np.asarray(u, np.float32)
    v = np.asarray(v, np.float32)
    fp = np.broadcast_to(np.asarray(fp, np.float32), u.shape)
    big = tile.fbm(u / 6.0, v / 6.0, 3, fp / 6.0)  # metre-scale patches
    if name == "grass":
        fine = tile.fbm(u / 0.25, v / 0.25, 4, fp / 0.25, first=2)
        dry = _smooth(0.55, 0.75, tile.fbm(u / 15.0 + 31.0, v / 15.0, 3, fp / 15.0))
        col = base * (0.65 + 0.7 * big[:, None]) * (0.75 + 0.5 * fine[:, None])
        col = _lerp(
            col,
            np.array([70.0, 135.0, 160.0], np.float32) * (0.7 + 0.5 * fine[:, None]),
            0.6 * dry[:, None],
        )
        return col, np.full(u.shape, 9.0, np.float32)
    if name == "gravel":
        fine = tile.fbm(u / 0.05, v / 0.05, 3, fp / 0.05)
        col = base * (0.8 + 0.3 * big[:, None]) * (0.6 + 0.8 * fine[:, None])
        return col, np.full(u.shape, 12.0, np.float32)
    if name == "asphalt":
        fine = tile.fbm(u / 0.08, v / 0.08, 3, fp / 0.08)
        col = base * (0.85 + 0.25 * big[:, None]) * (0.85 + 0.3 * fine[:, None])
        return col, np.full(u.shape, 6.0, np.float32)
    if name == "rows":
        period = 0.75
        x = u / period
        d = np.abs(x - np.round(x)) * period  # distance to the row centre line
        row = 1.0 - _smooth(0.12 - 0.5 * fp, 0.12 + 0.5 * fp, d)
        row = _lerp(0.3, row, np.clip(period / (3 * fp) - 1, 0, 1))
        soil = base * (0.75 + 0.45 * big[:, None])
        crop = np.array([55.0, 120.0, 85.0], np.float32) * (0.7 + 0.5 * big[:, None])
        return _lerp(soil, crop, row[:, None]), np.full(u.shape, 8.0, np.float32)
    if name in ("paving", "tiles"):
        w, h = (0.40, 0.20) if name == "paving" else (0.30, 0.30)
        joint, i, j, res = _bond(u, v, fp, w, h, 0.012, 0.5 if name == "paving" else 0.0)
        shade = 0.8 + 0.35 * _jitter(tile, i, j, 11.0)
        shade = _lerp(1.0, shade, res)
        col = base * (shade * (0.85 + 0.3 * big))[:, None]
        col = _lerp(col, base * 0.45, joint[:, None])
        return col, np.full(u.shape, 6.0, np.float32)
    if name == "brick":
        joint, i, j, res = _bond(u, v, fp, 0.225, 0.075, 0.011)
        shade = _lerp(1.0, 0.7 + 0.55 * _jitter(tile, i, j, 5.0), res)
        col = base * (shade * (0.85 + 0.3 * big))[:, None]
        mortar = np.array([175.0, 185.0, 190.0], np.float32)
        return _lerp(col, mortar, joint[:, None]), np.full(u.shape, 7.0, np.float32)
    if name == "plaster":
        fine = tile.fbm(u / 0.4, v / 0.4, 4, fp / 0.4)
        stain = _smooth(0.6, 0.9, tile.fbm(u / 3.0 + 7.0, v / 1.5, 3, fp / 3.0))
        col = base * ((0.9 + 0.15 * big) * (0.93 + 0.14 * fine) * (1.0 - 0.25 * stain))[:, None]
        return col, np.full(u.shape, 3.0, np.float32)
    if name == "siding":
        board = 0.2
        y = v / board
        d = np.abs(y - np.round(y)) * board
        groove = 1.0 - _smooth(0.006 - 0.5 * fp, 0.006 + 0.5 * fp, d)
        groove = _lerp(0.06, groove, np.clip(board / (3 * fp) - 1, 0, 1))
        col = base * (0.9 + 0.2 * big)[:, None]
        return _lerp(col, base * 0.5, groove[:, None]), np.full(u.shape, 3.0, np.float32)
    if name == "planks":
        joint, i, j, res = _bond(v, u, fp, 1.8, 0.14, 0.004, 0.37)
        grain = tile.fbm(u / 0.02, v / 0.6, 3, np.maximum(fp / 0.02, fp / 0.6))
        shade = _lerp(1.0, 0.75 + 0.5 * _jitter(tile, i, j, 2.0), res)
        col = base * (shade * (0.8 + 0.35 * grain))[:, None]
        return _lerp(col, base * 0.4, joint[:, None]), np.full(u.shape, 5.0, np.float32)
    if name == "panels":
        joint, i, j, res = _bond(v, u, fp, 2.4, 0.6, 0.006, 0.0)
        grain = tile.fbm(u / 0.6, v / 0.015, 3, np.maximum(fp / 0.6, fp / 0.015))
        col = base * (0.8 + 0.35 * grain)[:, None]
        return _lerp(col, base * 0.45, joint[:, None]), np.full(u.shape, 4.0, np.float32)
    if name == "wallpaper":
        x = u / 0.53
        stripe = 0.5 + 0.5 * np.cos(2 * np.pi * x)
        stripe = _lerp(0.5, stripe, np.clip(0.53 / (4 * fp) - 1, 0, 1))
        motif = tile.fbm(u / 0.08, v / 0.08, 2, fp / 0.08)
        col = base * (0.85 + 0.15 * stripe + 0.1 * motif)[:, None]
        return col, np.full(u.shape, 3.0, np.float32)
    if name == "roof":
        joint, i, j, res = _bond(u, v, fp, 0.3, 0.25, 0.03, 0.5)
        shade = _lerp(1.0, 0.75 + 0.45 * _jitter(tile, i, j, 3.0), res)
        col = base * (shade * (0.8 + 0.35 * big))[:, None]
        return _lerp(col, base * 0.35, joint[:, None]), np.full(u.shape, 6.0, np.float32)
    raise ValueError(f"unknown material {name!r}")


# ----------------------------------------------------------------------------
# Sky.

_SKIES = {
    # horizon BGR, zenith BGR, cloud cover 0..1, cloud colour, cloud contrast
    "clear": ((232.0, 222.0, 212.0), (205.0, 150.0, 95.0), 0.15, (250.0, 250.0, 250.0)),
    "cumulus": ((228.0, 218.0, 210.0), (200.0, 150.0, 100.0), 0.45, (245.0, 245.0, 245.0)),
    "overcast": ((212.0, 212.0, 208.0), (185.0, 184.0, 180.0), 0.9, (225.0, 225.0, 225.0)),
    "hazy": ((236.0, 234.0, 230.0), (215.0, 200.0, 185.0), 0.3, (242.0, 242.0, 242.0)),
    "dusk": ((150.0, 190.0, 240.0), (150.0, 115.0, 90.0), 0.35, (170.0, 200.0, 235.0)),
}


def _sky(tile: _Tile, d: np.ndarray, kind: str, sun: np.ndarray, fpix: float, rng) -> np.ndarray:
    """Sky colour (n, 3) along unit rays d (n, 3): gradient, sun glow, clouds."""
    horizon, zenith, cover, cloud = _SKIES[kind]
    horizon, zenith = np.asarray(horizon, np.float32), np.asarray(zenith, np.float32)
    cloud = np.asarray(cloud, np.float32)
    gain = rng.uniform(0.88, 1.06)
    el = np.clip(d[:, 2], 0.0, 1.0)
    t = el ** rng.uniform(0.4, 0.8)
    col = _lerp(horizon, zenith, t[:, None]) * gain
    glow = np.clip(d @ np.asarray(sun, np.float32), 0.0, 1.0) ** 12
    col += (np.array([40.0, 45.0, 50.0], np.float32) * glow[:, None]) * rng.uniform(0.3, 1.0)
    # Clouds on a deck 1.5 km up: perspective shrinks them towards the horizon.
    dz = np.maximum(d[:, 2], 0.015)
    tt = 1500.0 / dz
    cu, cv_ = d[:, 0] * tt / 700.0, d[:, 1] * tt / 700.0
    fp = tt * fpix / dz / 700.0  # the deck's footprint (cells) grows at grazing angles
    if kind == "hazy":  # cirrus: stretched streaks
        dens = tile.fbm(cu * 0.4, cv_ * 3.0, 5, fp * 3.0)
    else:
        dens = tile.fbm(cu, cv_, 6, fp)
    c = _smooth(1.0 - cover - 0.1, 1.0 - cover + 0.25, dens)
    c *= _smooth(0.0, 0.08, d[:, 2])
    shade = 0.8 + 0.25 * tile.fbm(cu * 2.0 + 9.0, cv_ * 2.0, 3, fp * 2.0)
    col = _lerp(col, cloud[None] * shade[:, None] * gain, (0.85 * c)[:, None])
    return col


# ----------------------------------------------------------------------------
# The backdrop at working resolution.


def _working_rays(cam: _Cam) -> np.ndarray:
    """World ray directions (H, W, 3) float32 of every pixel of `cam`, from an
    exact 1/8 grid interpolated bilinearly (rays vary smoothly, distortion too)."""
    W, H = cam.width, cam.height
    gw, gh = max(2, W // 8 + 2), max(2, H // 8 + 2)
    xs = np.linspace(0.0, W - 1.0, gw)
    ys = np.linspace(0.0, H - 1.0, gh)
    gx, gy = np.meshgrid(xs, ys)
    d = cam.rays_world(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(gh, gw, 3)
    d = cv2.resize(d.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
    return d / np.linalg.norm(d, axis=2, keepdims=True)


def _mask_of(
    cam: _Cam, poly_world: np.ndarray
) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
    """Anti-aliased coverage (h, w) float32 of a planar world polygon in the
    image, and its bounding box (x0, y0, x1, y1); None if unseen."""
    px = _project_polygon(cam, np.asarray(poly_world, np.float64))
    if px is None:
        return None
    x0 = int(max(0, math.floor(px[:, 0].min()) - 1))
    y0 = int(max(0, math.floor(px[:, 1].min()) - 1))
    x1 = int(min(cam.width, math.ceil(px[:, 0].max()) + 2))
    y1 = int(min(cam.height, math.ceil(px[:, 1].max()) + 2))
    if x1 <= x0 or y1 <= y0:
        return None
    m = np.zeros((y1 - y0, x1 - x0), np.uint8)
    pts = np.round((np.clip(px, -1e6, 1e6) - [x0, y0]) * 16).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(m, [pts], 255, cv2.LINE_AA, 4)
    return m.astype(np.float32) / 255.0, (x0, y0, x1, y1)


class _Canvas:
    """Working-resolution colour, depth (m; inf = sky) and grain amplitude."""

    def __init__(self, cam: _Cam):
        self.cam = cam
        H, W = cam.height, cam.width
        self.rgb = np.zeros((H, W, 3), np.float32)
        self.depth = np.full((H, W), np.inf, np.float32)
        self.grain = np.zeros((H, W), np.float32)
        self.rays = _working_rays(cam)
        self.C = cam.C.astype(np.float64)
        self.fpix = 1.0 / cam.f_px  # angular size of a pixel, rad

    def paint(self, ys, xs, alpha, col, depth, grain):
        """Alpha-blend colours (n, 3) at pixels (ys, xs); nearer-than-before
        pixels with alpha > 0.5 take the new depth."""
        a = alpha[:, None].astype(np.float32)
        self.rgb[ys, xs] = self.rgb[ys, xs] * (1.0 - a) + col * a
        self.grain[ys, xs] = self.grain[ys, xs] * (1.0 - alpha) + grain * alpha
        cover = alpha > 0.5
        self.depth[ys[cover], xs[cover]] = np.minimum(
            self.depth[ys[cover], xs[cover]], depth[cover]
        )


def _plane_hits(cv: _Canvas, ys, xs, p0, normal, d=None):
    """Distance along the ray and the hit points (n, 3) on a plane (rays `d`
    (n, 3) if given, else those of pixels (ys, xs))."""
    d = cv.rays[ys, xs] if d is None else d
    n = np.asarray(normal, np.float64)
    den = d @ n
    den = np.where(np.abs(den) < 1e-6, 1e-6, den)
    t = ((np.asarray(p0, np.float64) - cv.C) @ n) / den
    return t, cv.C + t[:, None] * d, np.abs(den)


def _face(
    cv: _Canvas, tile: _Tile, poly: np.ndarray, e_u, e_v, mat: str, bgr, light: float, windows=None
):
    """Paint a planar face: material in face coordinates (metres from poly[0]
    along unit vectors e_u, e_v); `windows` (floors, bgr) adds a window grid."""
    mm = _mask_of(cv.cam, poly)
    if mm is None:
        return
    m, (x0, y0, x1, y1) = mm
    yy, xx = np.nonzero(m > 0.0)
    if len(yy) == 0:
        return
    alpha = m[yy, xx]
    ys, xs = yy + y0, xx + x0
    normal = np.cross(e_u, e_v)
    t, hit, cosi = _plane_hits(cv, ys, xs, poly[0], normal)
    rel = hit - poly[0]
    u, v = rel @ np.asarray(e_u), rel @ np.asarray(e_v)
    fp = (t * cv.fpix / np.maximum(cosi, 0.08)).astype(np.float32)
    col, grain = material(mat, tile, u, v, fp, bgr)
    col *= light
    if windows is not None:
        floors, wbgr = windows
        height = float(np.max((poly - poly[0]) @ np.asarray(e_v)))
        width = float(np.max((poly - poly[0]) @ np.asarray(e_u)))
        fh = height / max(floors, 1)
        bay = 3.0
        nb = max(1, int(width // bay))
        bw = width / nb
        fu = np.mod(u, bw) / bw
        fv = np.mod(v, fh) / fh
        inside = (fu > 0.3) & (fu < 0.7) & (fv > 0.3) & (fv < 0.8) & (u > 0.5) & (u < width - 0.5)
        inside &= v < floors * fh
        frame = (fu > 0.27) & (fu < 0.73) & (fv > 0.27) & (fv < 0.83) & ~inside & (u > 0.5)
        frame &= (u < width - 0.5) & (v < floors * fh)
        glass = np.asarray(wbgr, np.float32) * (0.6 + 0.6 * fv[:, None]) * light
        col = np.where(inside[:, None], glass, col)
        col = np.where(frame[:, None], np.float32(215.0 * light), col)
    cv.paint(ys, xs, alpha, col, t.astype(np.float32), grain)


def _building(cv: _Canvas, tile: _Tile, b: Building, sun: np.ndarray):
    o, ex, ey = (np.asarray(x, np.float64) for x in (b.origin_m, b.ex_m, b.ey_m))
    up = np.array([0.0, 0.0, b.height_m])
    centre = o + 0.5 * (ex + ey) + 0.5 * up
    faces = []
    for a, e, side in ((o, ex, ey), (o + ey, ex, -ey), (o, ey, ex), (o + ex, ey, -ex)):
        # wall from corner a along e, its outward normal is -side (side points inside)
        poly = np.array([a, a + e, a + e + up, a + up])
        nrm = -side / np.linalg.norm(side)
        faces.append((poly, e / np.linalg.norm(e), np.array([0.0, 0.0, 1.0]), nrm))
    faces = [f for f in faces if np.dot(f[3], cv.C - f[0].mean(0)) > 0]
    for poly, eu, ev, nrm in sorted(faces, key=lambda f: -np.linalg.norm(f[0].mean(0) - cv.C)):
        light = 0.6 + 0.45 * max(0.0, float(nrm @ sun))
        _face(cv, tile, poly, eu, ev, b.wall, b.wall_bgr, light, (b.floors, b.window_bgr))
    if b.roof_m > 0.2:
        top = o + up
        ridge0, ridge1 = top + 0.5 * ey + [0, 0, b.roof_m], top + ex + 0.5 * ey + [0, 0, b.roof_m]
        slopes = [
            np.array([top, top + ex, ridge1, ridge0]),
            np.array([top + ey, top + ex + ey, ridge1, ridge0]),
        ]
        gables = [np.array([top, top + ey, ridge0]), np.array([top + ex, top + ex + ey, ridge1])]
        for poly in slopes:
            eu = ex / np.linalg.norm(ex)
            ev = (poly[3] - poly[0]) / np.linalg.norm(poly[3] - poly[0])
            nrm = np.cross(eu, ev)
            if np.dot(nrm, poly.mean(0) - centre) < 0:
                nrm = -nrm
            if np.dot(nrm, cv.C - poly.mean(0)) > 0:
                light = 0.55 + 0.5 * max(0.0, float(nrm @ sun))
                _face(cv, tile, poly, eu, ev, "roof", b.roof_bgr, light)
        for poly in gables:
            eu = ey / np.linalg.norm(ey)
            nrm = np.cross(eu, [0, 0, 1.0])
            if np.dot(nrm, poly.mean(0) - centre) < 0:
                nrm = -nrm
            if np.dot(nrm, cv.C - poly.mean(0)) > 0:
                light = 0.6 + 0.45 * max(0.0, float(nrm @ sun))
                _face(cv, tile, poly, eu, np.array([0.0, 0.0, 1.0]), b.wall, b.wall_bgr, light)


def _crown(cv: _Canvas, tile: _Tile, c: Crown, sun: np.ndarray, salt: float):
    """A tree crown with sky holes (foliage as thresholded multi-scale noise)
    and its trunk; depth = distance to the crown centre."""
    cam = cv.cam
    centre = np.asarray(c.centre_m, np.float64)
    pc = cam.to_cam(centre[None])[0]
    if pc[2] <= 0.5:
        return
    ctr = cam.project_cam(pc[None])[0]
    r_px = c.radius_m * cam.f_px / pc[2]
    depth = float(np.linalg.norm(centre - cv.C))
    # Trunk: a vertical quad from the ground into the crown.
    base = centre.copy()
    base[2] = 0.0
    side = np.cross(centre - cv.C, [0.0, 0.0, 1.0])
    side = side / max(np.linalg.norm(side), 1e-9) * c.trunk_m
    top = centre - [0.0, 0.0, 0.3 * c.radius_m * c.squash]
    trunk = np.array([base - side, base + side, top + 0.6 * side, top - 0.6 * side])
    mm = _mask_of(cam, trunk)
    if mm is not None:
        m, (x0, y0, _, _) = mm
        yy, xx = np.nonzero(m > 0)
        ys, xs = yy + y0, xx + x0
        shade = 0.6 + 0.4 * tile.sample(xs * 0.3 + salt, ys * 0.02)
        col = np.array([45.0, 60.0, 75.0], np.float32) * shade[:, None]
        cv.paint(
            ys,
            xs,
            m[yy, xx],
            col,
            np.full(len(ys), depth, np.float32),
            np.full(len(ys), 8.0, np.float32),
        )
    if r_px < 1.0:
        return
    ry = r_px * c.squash
    x0 = int(max(0, math.floor(ctr[0] - 1.4 * r_px)))
    x1 = int(min(cam.width, math.ceil(ctr[0] + 1.4 * r_px) + 1))
    y0 = int(max(0, math.floor(ctr[1] - 1.4 * ry)))
    y1 = int(min(cam.height, math.ceil(ctr[1] + 1.4 * ry) + 1))
    if x1 <= x0 or y1 <= y0:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    ys, xs = yy.ravel(), xx.ravel()
    qx = (xs - ctr[0]) / r_px
    qy = (ys - ctr[1]) / ry
    rho = np.sqrt(qx * qx + qy * qy)
    keep = rho < 1.4
    ys, xs, qx, qy, rho = ys[keep], xs[keep], qx[keep], qy[keep], rho[keep]
    # Lobed outline, then leaf clusters of a few pixels to a tenth of the crown.
    lobes = tile.fbm(qx * 2.0 + salt, qy * 2.0, 3)
    edge = 0.75 + 0.5 * lobes
    clump_px = float(np.clip(r_px / 12.0, 1.5, 14.0))
    leaves = tile.fbm(xs / clump_px + salt, ys / clump_px, 4, 0.5 / clump_px)
    thr = 0.62 - 0.25 * c.density - 0.35 * np.clip(1.0 - rho / edge, 0.0, 1.0)
    soft = 0.06
    alpha = _smooth(thr - soft, thr + soft, leaves) * _smooth(edge + 0.05, edge - 0.1, rho)
    # Lit from above and from one side (the sun's side in the image).
    lit = 0.75 + 0.25 * np.clip(-0.8 * qy + 0.6 * qx * np.sign(sun[0] + 1e-9), -1.0, 1.0)
    lit *= 0.65 + 0.7 * leaves
    col = np.asarray(c.bgr, np.float32)[None] * lit[:, None]
    a = alpha.astype(np.float32)
    cv.paint(
        ys, xs, a, col, np.full(len(ys), depth, np.float32), np.full(len(ys), 14.0, np.float32)
    )


def _treeline(cv: _Canvas, tile: _Tile, sc: Scenery, ys, xs, d):
    """Distant tree line (and hazy hills behind it) as a silhouette in azimuth."""
    if not math.isfinite(sc.treeline_m):
        return
    L = sc.treeline_m
    el = d[:, 2] / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)  # tan(elevation)
    px_tan = cv.fpix * 1.0
    ground = -cv.C[2] / L
    band = (el > ground - 2 * px_tan) & (
        el < (1.6 * sc.treeline_height_m - cv.C[2]) / L + 2 * px_tan
    )
    ys, xs, d, el = ys[band], xs[band], d[band], el[band]
    az = np.arctan2(d[:, 1], d[:, 0])
    prof = 0.7 * tile.fbm(az * L / 40.0, np.full_like(az, 3.3), 3) + 0.3 * tile.fbm(
        az * L / 4.0, np.full_like(az, 8.1), 3
    )
    h = sc.treeline_height_m * (0.45 + 1.1 * prof)
    top = (h - cv.C[2]) / L
    a = _smooth(top + px_tan, top - px_tan, el)
    sel = a > 0
    if not np.any(sel):
        return
    leaves = tile.fbm(az[sel] * L / 1.5, el[sel] * L / 1.5, 4, cv.fpix * L / 1.5)
    haze = 1.0 - math.exp(-L / sc.haze_m)
    col = np.array([55.0, 85.0, 65.0], np.float32) * (0.6 + 0.7 * leaves[:, None])
    sky_col = np.array(_SKIES[sc.sky][0], np.float32)
    col = _lerp(col, sky_col * 0.9, haze)
    cv.paint(
        ys[sel],
        xs[sel],
        a[sel].astype(np.float32),
        col,
        np.full(sel.sum(), L, np.float32),
        np.full(sel.sum(), 5.0, np.float32),
    )


def backdrop(cam: _Cam, sc: Scenery, rng: np.random.Generator):
    """Colour (H, W, 3) float32, depth (H, W) float32 (m; inf = open sky) and
    grain amplitude (H, W) float32 of the scenery seen by `cam` (the working
    resolution camera)."""
    tile = _Tile(rng)
    cv = _Canvas(cam)
    H, W = cam.height, cam.width
    d = cv.rays.reshape(-1, 3)
    ys, xs = np.divmod(np.arange(H * W), W)
    sun = np.asarray(sc.sun, np.float64)
    sun = sun / np.linalg.norm(sun)
    if sc.kind == "lab":
        _room(cv, tile, sc.room, rng)
    else:
        # The sky is smooth: ray-cast it on a coarse grid and upsample.
        q = max(1, int(round(math.sqrt(H * W / 2.5e5))))
        hs, ws = max(2, H // q), max(2, W // q)
        small = cv2.resize(cv.rays, (ws, hs), interpolation=cv2.INTER_AREA).reshape(-1, 3)
        small /= np.linalg.norm(small, axis=1, keepdims=True)
        sky = _sky(tile, small, sc.sky, sun.astype(np.float32), cv.fpix * q, rng)
        cv.rgb[:] = cv2.resize(sky.reshape(hs, ws, 3), (W, H), interpolation=cv2.INTER_LINEAR)
        cv.grain[:] = 0.6
        _treeline(cv, tile, sc, ys, xs, d)
        below = d[:, 2] < -1e-4
        if np.any(below) and cv.C[2] > 0:
            yb, xb, db = ys[below], xs[below], d[below]
            t = cv.C[2] / -db[:, 2]
            gx, gy = cv.C[0] + t * db[:, 0], cv.C[1] + t * db[:, 1]
            ca, sa = math.cos(sc.ground_angle), math.sin(sc.ground_angle)
            u, v = ca * gx + sa * gy, -sa * gx + ca * gy
            fp = t * cv.fpix / np.maximum(-db[:, 2], 1e-3)
            col, grain = material(sc.ground, tile, u, v, fp, sc.ground_bgr)
            if sc.lane_lines:
                x = u / 3.5
                dist = np.abs(x - np.round(x)) * 3.5
                line = 1.0 - _smooth(0.06 - 0.5 * fp, 0.06 + 0.5 * fp, dist)
                line *= np.clip(0.12 / (2 * fp), 0, 1) * (np.mod(v, 9.0) < 3.0)
                col = _lerp(col, np.float32(225.0), line[:, None])
            col *= 0.75 + 0.35 * max(0.0, float(sun[2]))
            haze = (1.0 - np.exp(-t / sc.haze_m)).astype(np.float32)
            col = _lerp(col, np.array(_SKIES[sc.sky][0], np.float32) * 0.92, haze[:, None])
            # The ground is in front of the tree line where it is nearer.
            nearer = t < cv.depth[yb, xb]
            a = _smooth(-1e-4, -2.5 * cv.fpix, db[:, 2]) * nearer
            cv.paint(yb, xb, a.astype(np.float32), col, t.astype(np.float32), grain * (1 - haze))
    items = [
        (
            np.linalg.norm(
                np.asarray(b.origin_m) + 0.5 * (np.asarray(b.ex_m) + np.asarray(b.ey_m)) - cv.C
            ),
            "b",
            b,
        )
        for b in sc.buildings
    ]
    items += [(np.linalg.norm(np.asarray(c.centre_m) - cv.C), "c", c) for c in sc.crowns]
    for k, (_, what, obj) in enumerate(sorted(items, key=lambda it: -it[0])):
        if what == "b":
            _building(cv, tile, obj, sun)
        else:
            _crown(cv, tile, obj, sun, 17.0 * k + 3.0)
    return cv.rgb, cv.depth, cv.grain


def _room(cv: _Canvas, tile: _Tile, room: Room, rng):
    """Wall and floor of an indoor scene (every pixel is one or the other)
    with a soft light fall-off."""
    d = cv.rays.reshape(-1, 3)
    n = np.asarray(room.wall_normal, np.float64)
    t_w, hit_w, cos_w = _plane_hits(cv, None, None, room.wall_point_m, n, d)
    away = t_w <= 0  # looking away from the wall: far, flat
    t_w[away] = 1e4
    hit_w[away] = cv.C + 1e4 * d[away]
    t_f = np.where(d[:, 2] < -1e-6, cv.C[2] / np.maximum(-d[:, 2], 1e-6), np.inf)
    wall = t_w <= t_f
    light = np.asarray(room.light_m, np.float64)
    eu = np.cross([0.0, 0.0, 1.0], n)
    eu /= np.linalg.norm(eu)
    rgb = cv.rgb.reshape(-1, 3)
    depth = cv.depth.reshape(-1)
    grain_all = cv.grain.reshape(-1)
    for sel, is_wall in ((wall, True), (~wall, False)):
        if not np.any(sel):
            continue
        if is_wall:
            t = t_w[sel]
            hit = hit_w[sel]
            u, v = (hit - room.wall_point_m) @ eu, hit[:, 2]
            fp = t * cv.fpix / np.maximum(cos_w[sel], 0.08)
            col, grain = material(room.wall, tile, u, v, fp, room.wall_bgr)
        else:
            t = np.minimum(t_f[sel], 1e4)
            hit = cv.C + t[:, None] * d[sel]
            u, v = hit @ eu, hit @ np.array([n[0], n[1], 0.0])
            fp = t * cv.fpix / np.maximum(-d[sel, 2], 0.05)
            col, grain = material(room.floor, tile, u, v, fp, room.floor_bgr)
        r2 = np.sum((hit - light) ** 2, axis=1)
        fall = (0.55 + 0.6 / (1.0 + r2 / 6.0)).astype(np.float32)
        rgb[sel] = col * fall[:, None]
        depth[sel] = t
        grain_all[sel] = grain
