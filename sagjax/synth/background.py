"""Backgrounds of the first family: procedural textures (value noise,
illumination), anti-aliased drawing primitives, sky/ground/hills, the lab,
trees, and the painter's-order compositing of the layout's bodies."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import cv2
import numpy as np

from .layout import _box, _Convex, _Layout, _Tree
from .spec import SceneSpec
from .truth import _Z_NEAR_M, Catenary, _Cam, _horizontal_perp, _project_polygon

# ============================================================================
# Procedural textures.


class _Noise:
    """2D value noise on a random lattice (smoothstep interpolation)."""

    def __init__(self, rng: np.random.Generator, size: int = 256):
        self.table = rng.random((size, size)).astype(np.float32)
        self.offsets = rng.random((8, 2)) * size

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        n = self.table.shape[0]
        xi, yi = np.floor(x), np.floor(y)
        fx, fy = (x - xi).astype(np.float32), (y - yi).astype(np.float32)
        fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
        xi, yi = xi.astype(np.int64) % n, yi.astype(np.int64) % n
        x1, y1 = (xi + 1) % n, (yi + 1) % n
        t = self.table
        a, b, c, d = t[yi, xi], t[yi, x1], t[y1, xi], t[y1, x1]
        return a + (b - a) * fx + (c - a) * fy + (a - b - c + d) * fx * fy

    def fbm(self, x: np.ndarray, y: np.ndarray, octaves: int, weights=None) -> np.ndarray:
        """Sum of octaves (each twice the frequency, half the amplitude),
        normalised to about [0, 1]; `weights` (octaves, ...) can fade octaves."""
        out = np.zeros(np.shape(x), np.float32)
        norm = np.zeros(np.shape(x), np.float32)
        for k in range(octaves):
            ox, oy = self.offsets[k % 8]
            amp = 0.5**k * (1.0 if weights is None else weights[k])
            out += amp * self(x * 2**k + ox, y * 2**k + oy)
            norm += amp
        return out / np.maximum(norm, 1e-6)


def _illumination(rng: np.random.Generator, H: int, W: int, cells: int = 6) -> np.ndarray:
    """Smooth gain (H, W) float32 around 1: uneven lighting and vignetting.

    Built on a coarse grid and upsampled bilinearly (smooth at that scale),
    which keeps a 25 MP frame cheap.
    """
    g = rng.random((cells, max(2, round(cells * W / H)))).astype(np.float32)
    h_l, w_l = max(2, H // 16), max(2, W // 16)
    low = cv2.resize(g, (w_l, h_l), interpolation=cv2.INTER_CUBIC)
    yy, xx = np.mgrid[0:h_l, 0:w_l].astype(np.float32)
    r2 = ((xx - w_l / 2) / (w_l / 2)) ** 2 + ((yy - h_l / 2) / (h_l / 2)) ** 2
    low = (0.92 + 0.16 * low) * (1.0 - rng.uniform(0.025, 0.1) * r2)
    return cv2.resize(low, (W, H), interpolation=cv2.INTER_LINEAR)


def _lowres_grid(cam: _Cam, target_px: int = 80_000) -> tuple[np.ndarray, int, int]:
    """Pixel coordinates (h*w, 2) of a coarse grid covering the image, and (h, w)."""
    q = max(1.0, math.sqrt(cam.width * cam.height / target_px))
    w, h = max(2, int(round(cam.width / q))), max(2, int(round(cam.height / q)))
    xs = (np.arange(w) + 0.5) * cam.width / w - 0.5  # cv2.resize's centre alignment
    ys = (np.arange(h) + 0.5) * cam.height / h - 0.5
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], 1), h, w


def _upsample_u8(img: np.ndarray, W: int, H: int) -> np.ndarray:
    return cv2.resize(np.clip(img, 0, 255).astype(np.uint8), (W, H), interpolation=cv2.INTER_LINEAR)


# ============================================================================
# Drawing primitives (uint8 BGR canvas, anti-aliased, 1/16 px precision).

_SHIFT = 4


def _fix(px: np.ndarray) -> np.ndarray:
    # Keep coordinates inside int32 after the shift even for wild projections.
    return np.round(np.clip(px, -1e6, 1e6) * (1 << _SHIFT)).astype(np.int32)


def _fill(layers: list[np.ndarray], masks: list[np.ndarray], poly_px, color) -> None:
    if poly_px is None or len(poly_px) < 3:
        return
    pts = [_fix(poly_px).reshape(-1, 1, 2)]
    for img in layers:
        cv2.fillPoly(img, pts, tuple(float(c) for c in color), cv2.LINE_AA, _SHIFT)
    for m in masks:
        cv2.fillPoly(m, pts, 255, cv2.LINE_AA, _SHIFT)


def _disc(layers, masks, centre_px, radius_px, color) -> None:
    c = tuple(int(v) for v in _fix(np.asarray(centre_px)))
    r = int(round(max(radius_px, 0.3) * (1 << _SHIFT)))
    for img in layers:
        cv2.circle(img, c, r, tuple(float(v) for v in color), -1, cv2.LINE_AA, _SHIFT)
    for m in masks:
        cv2.circle(m, c, r, 255, -1, cv2.LINE_AA, _SHIFT)


def _draw_convex(img, masks, cam: _Cam, obj: _Convex, sun: np.ndarray) -> None:
    # Visible faces of a convex body never overlap: back-face cull and draw.
    for face, n in zip(obj.faces, obj.normals, strict=True):
        if np.dot(n, cam.C - face.mean(0)) <= 0:
            continue
        shade = 0.55 + 0.45 * max(0.0, float(np.dot(n, sun)))
        _fill([img], masks, _project_polygon(cam, face), np.asarray(obj.color) * shade)


# ============================================================================
# Backgrounds (uint8 BGR, full resolution).


def _sky_and_ground(cam: _Cam, rng: np.random.Generator, with_ground: bool) -> np.ndarray:
    """Sky gradient with perspective clouds; textured ground and distant hills
    below a sharp, anti-aliased horizon when `with_ground`."""
    W, H = cam.width, cam.height
    grid, h, w = _lowres_grid(cam)
    d = cam.rays_world(grid)
    noise = _Noise(rng)
    elev = np.arcsin(np.clip(d[:, 2], -1, 1))
    t = (np.clip(elev, 0, np.pi / 2) / (np.pi / 2)) ** 0.6
    overcast = rng.random() < 0.3
    if overcast:
        horizon_col = np.array([205.0, 205.0, 200.0]) * rng.uniform(0.85, 1.1)
        zenith_col = np.array([175.0, 172.0, 168.0]) * rng.uniform(0.85, 1.1)
    else:
        horizon_col = np.array([235.0, 220.0, 205.0]) * rng.uniform(0.9, 1.05)
        zenith_col = np.array([200.0, 150.0, 105.0]) * rng.uniform(0.85, 1.1)
    sky = horizon_col * (1 - t[:, None]) + zenith_col * t[:, None]
    dz = np.maximum(d[:, 2], 0.02)
    cx, cy = d[:, 0] / dz * 1000.0 / 900.0, d[:, 1] / dz * 1000.0 / 900.0
    dens = noise.fbm(cx, cy, 5)
    cover = rng.uniform(0.45, 0.7)
    dens = np.clip((dens - cover) / 0.2, 0, 1) * np.clip(d[:, 2] / 0.05, 0, 1)
    cloud_col = np.array([245.0, 245.0, 245.0]) * rng.uniform(0.85, 1.0)
    sky = sky * (1 - 0.8 * dens[:, None]) + cloud_col * 0.8 * dens[:, None]
    out = _upsample_u8(sky.reshape(h, w, 3), W, H)
    if not with_ground or cam.C[2] <= 0:
        return out

    # Ground: texture in ground coordinates (finer towards the camera), hazier
    # with distance. Rays above the horizon continue the texture smoothly so
    # the upsampled field has no seam; the sharp horizon is drawn separately.
    dzg = np.minimum(d[:, 2], -2e-4)
    dist = cam.C[2] / -dzg
    gx, gy = cam.C[0] + dist * d[:, 0], cam.C[1] + dist * d[:, 1]
    foot = dist / cam.f_px * math.sqrt(cam.width * cam.height / (h * w)) / np.maximum(-dzg, 0.02)
    scales = (60.0, 30.0, 15.0, 7.5, 3.7)
    weights = [np.clip(s / (3 * foot) - 1, 0, 1) for s in scales]
    tex = noise.fbm(gx / scales[0], gy / scales[0], len(scales), np.stack(weights))
    base = np.array(
        rng.choice([[80, 120, 140], [60, 100, 90], [100, 140, 165], [70, 110, 120]]), float
    )
    ground = base * (0.35 + 1.3 * tex[:, None])
    haze = (1 - np.exp(-dist / 3000.0))[:, None]
    ground = ground * (1 - haze) + horizon_col * 0.92 * haze
    ground_u8 = _upsample_u8(ground.reshape(h, w, 3), W, H)
    mask = np.zeros((H, W), np.uint8)
    C = cam.C
    sq = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float) * 8000.0
    sq[:, :2] += C[:2]
    _fill([], [mask], _project_polygon(cam, sq), 255)
    full = mask == 255
    out[full] = ground_u8[full]
    part = np.nonzero((mask > 0) & ~full)
    a = (mask[part] / 255.0)[:, None]
    out[part] = np.clip(out[part] * (1 - a) + ground_u8[part] * a + 0.5, 0, 255).astype(np.uint8)
    del ground_u8, mask, full

    # Distant hills: a hazy silhouette a little above the horizon.
    yaw = math.atan2(cam.R[2, 1], cam.R[2, 0])
    az = yaw + np.linspace(-1.9, 1.9, 400)
    dh = rng.uniform(3000, 6000)
    prof = noise.fbm(az * 3.0, np.full_like(az, 7.5), 4)
    hgt = rng.uniform(20, 250) * np.clip(prof - 0.3, 0, None) / 0.7
    top = np.stack([C[0] + dh * np.cos(az), C[1] + dh * np.sin(az), hgt], 1)
    bottom = top[::-1].copy()
    bottom[:, 2] = 0.0
    hill_col = base * 0.6 * 0.4 + horizon_col * 0.85 * 0.6
    _fill([out], [], _project_polygon(cam, np.concatenate([top, bottom])), hill_col)
    return out


def _lab_background(
    cam: _Cam, main: Catenary, rng: np.random.Generator, sun: np.ndarray
) -> np.ndarray:
    """Darker lab: wall with posters, tiled floor, a table whose top front
    edge carries the higher thread end (both, for a level span) and a post
    under the lower end of an inclined span."""
    W, H = cam.width, cam.height
    C = cam.C
    a, b = np.asarray(main.end_a_m), np.asarray(main.end_b_m)
    u = main.direction
    n = _horizontal_perp(u)
    if np.dot(0.5 * (a + b) - C, n) < 0:
        n = -n
    up = np.array([0.0, 0.0, 1.0])
    z_t = max(a[2], b[2])
    S = main.span_m
    edge0 = np.array([a[0], a[1], z_t]) + 0.004 * n  # table face just behind the thread
    wall_col = np.array([95.0, 100.0, 108.0]) * rng.uniform(0.75, 1.15)
    img = np.empty((H, W, 3), np.uint8)
    img[:] = np.clip(wall_col, 0, 255).astype(np.uint8)
    wall_d = rng.uniform(1.2, 2.2)
    wall_o = edge0 + wall_d * n - 6 * u
    wall_o[2] = 0.0
    floor_col = np.array([70.0, 78.0, 85.0]) * rng.uniform(0.7, 1.2)
    floor = np.array([wall_o, wall_o + 12 * u, wall_o + 12 * u - 8 * n, wall_o - 8 * n])
    _fill([img], [], _project_polygon(cam, floor), floor_col)
    # Floor tile joints and the skirting board: long straight edges.
    tile = rng.uniform(0.3, 0.6)
    for k in range(1, int(8 / tile)):
        p0 = wall_o - k * tile * n
        seg = np.array([p0, p0 + 12 * u, p0 + 12 * u + 0.006 * n, p0 + 0.006 * n])
        _fill([img], [], _project_polygon(cam, seg), floor_col * 0.75)
    for k in range(1, int(12 / tile)):
        p0 = wall_o + k * tile * u
        seg = np.array([p0, p0 + 0.006 * u, p0 + 0.006 * u - 8 * n, p0 - 8 * n])
        _fill([img], [], _project_polygon(cam, seg), floor_col * 0.75)
    skirt = (
        np.array([wall_o, wall_o + 12 * u, wall_o + 12 * u + 0.1 * up, wall_o + 0.1 * up])
        - 0.01 * n
    )
    _fill([img], [], _project_polygon(cam, skirt), wall_col * 0.6)
    for _ in range(int(rng.integers(1, 4))):  # posters, a door frame
        s0 = rng.uniform(-1.5, S + 1.5)
        wdt, hgt, z0 = rng.uniform(0.3, 1.0), rng.uniform(0.4, 1.2), rng.uniform(0.6, 1.6)
        p0 = wall_o + (s0 + 6) * u + z0 * up - 0.005 * n
        rect = np.array([p0, p0 + wdt * u, p0 + wdt * u + hgt * up, p0 + hgt * up])
        _fill([img], [], _project_polygon(cam, rect), wall_col * rng.uniform(0.4, 1.6))
    table_col = tuple(np.array([70.0, 110.0, 150.0]) * rng.uniform(0.8, 1.2))
    leg_col = (45.0, 45.0, 50.0)
    thick, depth = 0.03, 0.8
    top_o = edge0 - 0.35 * u - thick * up
    bodies = [_box(top_o, (S + 0.7) * u, depth * n, thick * up, table_col, "back", C)]
    for su in (-0.3, S + 0.25):
        for sn in (0.05, depth - 0.1):
            o = edge0 + su * u + sn * n
            o[2] = 0.0
            bodies.append(_box(o, 0.05 * u, 0.05 * n, (z_t - thick) * up, leg_col, "back", C))
    lo_end = a if a[2] < b[2] else b
    if abs(b[2] - a[2]) > 0.005:
        o = np.array([lo_end[0], lo_end[1], 0.0]) - 0.02 * u + 0.004 * n
        bodies.append(_box(o, 0.04 * u, 0.04 * n, lo_end[2] * up, (60.0, 75.0, 95.0), "back", C))
    for body in sorted(bodies, key=lambda o: -o.depth_m):
        _draw_convex(img, [], cam, body, sun)
    return img


def _draw_tree(img, masks, cam: _Cam, tree: _Tree, rng: np.random.Generator, sun) -> None:
    _draw_convex(img, masks, cam, tree.trunk, sun)
    pc = cam.to_cam(tree.crown_centre_m[None])[0]
    if pc[2] <= _Z_NEAR_M:
        return
    centre = cam.project_cam(pc[None])[0]
    r_px = tree.crown_radius_m * cam.f_px / pc[2]
    if r_px < 0.5:
        return
    base = np.array([45.0, 80.0, 60.0]) * rng.uniform(0.6, 1.2)
    # Irregular silhouette: overlapping lobes; texture: leaf clusters.
    for _ in range(int(rng.integers(10, 22))):
        off = rng.normal(0, 0.38, 2) * r_px
        _disc(
            [img], masks, centre + off, r_px * rng.uniform(0.35, 0.6), base * rng.uniform(0.8, 1.1)
        )
    n_leaf = int(np.clip(r_px * 1.5, 20, 400))
    offs = rng.normal(0, 0.4, (n_leaf, 2)) * r_px
    rads = r_px * rng.uniform(0.04, 0.12, n_leaf)
    shades = rng.uniform(0.55, 1.45, n_leaf)
    for o, r, s in zip(offs, rads, shades, strict=True):
        _disc([img], masks, centre + o, r, base * s)


def _background(spec: SceneSpec, cam: _Cam, lay: _Layout, rng: np.random.Generator):
    """Full-resolution uint8 background and the occlusion masks {layer: (H, W) uint8}."""
    sun = lay.sun
    if spec.background == "lab":
        return _lab_background(cam, lay.wires[0].cat, rng, sun), {}
    img = _sky_and_ground(cam, rng, spec.background == "field")
    layers = {o.layer for o in lay.bodies} | {t.layer for t in lay.trees}
    masks = {
        k: np.zeros((cam.height, cam.width), np.uint8) for k in ("mid", "front") if k in layers
    }
    items: list[tuple[float, Callable[[], None]]] = []
    for body in lay.bodies:
        m = [masks[body.layer]] if body.layer in masks else []
        items.append((body.depth_m, functools.partial(_draw_convex, img, m, cam, body, sun)))
    for tree in lay.trees:
        m = [masks[tree.layer]] if tree.layer in masks else []
        tr = np.random.default_rng(rng.integers(2**63))
        items.append((tree.depth_m, functools.partial(_draw_tree, img, m, cam, tree, tr, sun)))
    for _, draw in sorted(items, key=lambda it: -it[0]):  # painter's: far first
        draw()
    return img, masks
