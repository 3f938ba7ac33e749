"""Scene layout of the first family: clutter geometry in world coordinates
(poles, crossarms and insulators, neighbour phases, a neutral, crossing
lines, background trees and buildings, occluding crowns), drawn from the
geometry random stream only."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .spec import SceneSpec
from .truth import Catenary, _Cam, _chord_px, _horizontal_perp, catenary_from_sag


@dataclass(frozen=True)
class _Convex:
    """A convex polyhedron: faces (list of (m, 3) world polygons, outward order
    irrelevant) with outward normals, a base colour (BGR) and a layer tag."""

    faces: tuple[np.ndarray, ...]
    normals: tuple[np.ndarray, ...]
    color: tuple[float, float, float]
    layer: str  # "back" (behind all wires), "mid" (hides crossing lines), "front" (hides all)
    depth_m: float


def _box(origin, ax, ay, az, color, layer, cam_C) -> _Convex:
    """Box spanned by edge vectors ax, ay, az (world, metres) from `origin`."""
    o, ax, ay, az = (np.asarray(v, dtype=np.float64) for v in (origin, ax, ay, az))
    corners = {
        (i, j, k): o + i * ax + j * ay + k * az for i in (0, 1) for j in (0, 1) for k in (0, 1)
    }
    centre = o + 0.5 * (ax + ay + az)
    faces, normals = [], []
    for axis in range(3):
        for side in (0, 1):
            quad = []
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)):
                key = [0, 0, 0]
                key[axis] = side
                key[(axis + 1) % 3], key[(axis + 2) % 3] = a, b
                quad.append(corners[tuple(key)])
            quad = np.array(quad)
            n = quad.mean(0) - centre
            faces.append(quad)
            normals.append(n / np.linalg.norm(n))
    return _Convex(
        tuple(faces), tuple(normals), color, layer, float(np.linalg.norm(centre - cam_C))
    )


def _prism(
    base_centre, radius_bottom, radius_top, height, color, layer, cam_C, sides=10
) -> _Convex:
    """Vertical (possibly tapered) regular prism: poles, trunks, insulators."""
    b = np.asarray(base_centre, dtype=np.float64)
    ang = np.arange(sides) * 2 * np.pi / sides
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(sides)], 1)
    bottom = b + radius_bottom * ring
    top = b + radius_top * ring + np.array([0, 0, height])
    faces, normals = [], []
    for i in range(sides):
        j = (i + 1) % sides
        faces.append(np.array([bottom[i], bottom[j], top[j], top[i]]))
        n = 0.5 * (ring[i] + ring[j])
        normals.append(n / np.linalg.norm(n))
    faces.append(top[::-1])
    normals.append(np.array([0.0, 0.0, 1.0]))
    faces.append(bottom)
    normals.append(np.array([0.0, 0.0, -1.0]))
    depth = float(np.linalg.norm(b + np.array([0, 0, height / 2]) - cam_C))
    return _Convex(tuple(faces), tuple(normals), color, layer, depth)


# ============================================================================
# Scene layout: clutter geometry in world coordinates (geometry RNG only, so
# the same spec and seed give the same 3D scene at every image scale).


@dataclass(frozen=True)
class _Wire:
    kind: str  # "main", "neighbour", "neutral", "crossing"
    cat: Catenary
    diameter_m: float
    occluded_by: tuple[str, ...]  # mask layers in front of it
    haze: float = 0.0  # 0 = full contrast, 1 = invisible (aerial perspective)


@dataclass(frozen=True)
class _Tree:
    trunk: _Convex
    crown_centre_m: np.ndarray
    crown_radius_m: float
    layer: str
    depth_m: float


@dataclass
class _Layout:
    wires: list[_Wire] = field(default_factory=list)
    bodies: list[_Convex] = field(default_factory=list)
    trees: list[_Tree] = field(default_factory=list)
    sun: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))


def _layout(spec: SceneSpec, cam: _Cam, main: Catenary, rng: np.random.Generator) -> _Layout:
    lay = _Layout()
    C = cam.C
    u = main.direction
    n = _horizontal_perp(u)
    mid = 0.5 * (np.asarray(main.end_a_m) + np.asarray(main.end_b_m))
    if np.dot(mid - C, n) < 0:
        n = -n  # n points away from the camera
    lay.wires.append(_Wire("main", main, spec.diameter_m, ("front",)))
    ends = [np.asarray(main.end_a_m), np.asarray(main.end_b_m)]
    field_like = spec.background != "lab"
    sag = main.sag_m

    # --- phases on a crossarm / pole top, neutral below -------------------
    # a = position along n relative to the main attachment, b = height offset.
    sign = rng.choice([-1.0, 1.0])
    a_pole = sign * rng.uniform(0.6, 1.0)  # pole axis relative to main attachment
    phases: list[tuple[float, float]] = []
    for k in range(spec.n_neighbour_phases):
        if k == 0:
            phases.append((sign * rng.uniform(0.5, 1.5), 0.0))  # same crossarm
        elif k == 1:
            phases.append((a_pole, rng.uniform(0.5, 1.2)))  # on the pole top
        else:  # a lower crossarm
            phases.append((rng.uniform(-1.5, 1.5), -rng.uniform(0.8, 1.2)))
    for a, b in phases:
        off = a * n + np.array([0.0, 0.0, b])
        cat = catenary_from_sag(ends[0] + off, ends[1] + off, sag * (1 + rng.normal(0, 0.03)))
        lay.wires.append(_Wire("neighbour", cat, spec.diameter_m, ("front",)))
    if spec.neutral_cable:
        b = -rng.uniform(1.0, 2.0)
        off = (a_pole - sign * 0.15) * n + np.array([0.0, 0.0, b])
        cat = catenary_from_sag(ends[0] + off, ends[1] + off, sag * (1 + rng.uniform(-0.15, 0.15)))
        lay.wires.append(_Wire("neutral", cat, 0.7 * spec.diameter_m, ("front",)))

    sun_az = rng.uniform(0, 2 * np.pi)
    if spec.poles and field_like:
        pole_col = (150.0, 152.0, 155.0) if rng.random() < 0.6 else (60.0, 85.0, 110.0)
        ins_col = (70.0, 95.0, 140.0) if rng.random() < 0.5 else (200.0, 205.0, 200.0)
        neutral = next((w.cat for w in lay.wires if w.kind == "neutral"), None)
        for k, e in enumerate(ends):
            tie = None if neutral is None else (neutral.end_a_m, neutral.end_b_m)[k]
            lay.bodies += _pole_bodies(e, u, n, a_pole, phases, tie, pole_col, ins_col, C)

    # --- crossing lines: other spans further away --------------------------
    d_main = float(np.linalg.norm((mid - C)[:2]))
    cross_depths = []
    for _ in range(spec.n_crossing_lines if field_like else 0):
        t = rng.uniform(0.1, 0.9)
        target = ends[0] + t * (ends[1] - ends[0])
        dirn = (target - C)[:2]
        dirn /= np.linalg.norm(dirn)
        dist = d_main * rng.uniform(1.6, 4.0)
        centre = C[:2] + dist * dirn
        view_perp = np.array([-dirn[1], dirn[0]])
        ang = np.deg2rad(rng.uniform(10, 45)) * rng.choice([-1, 1])
        line_dir = np.cos(ang) * view_perp + np.sin(ang) * dirn
        # Keep the whole line well behind the main span (1.3x its distance).
        span = min(rng.uniform(60, 200), 2 * (dist - 1.3 * d_main) / abs(math.sin(ang)))
        h0 = rng.uniform(8, 30)
        heights = (h0, h0 + rng.uniform(-2, 2))
        ends_xy = (centre - span / 2 * line_dir, centre + span / 2 * line_dir)
        for xy, h in zip(ends_xy, heights, strict=True):
            grey = (120.0, 125.0, 130.0)
            lay.bodies.append(_prism([xy[0], xy[1], 0.0], 0.2, 0.12, h + 0.8, grey, "back", C))
        ncond = int(rng.integers(1, 4))
        spacing = rng.uniform(1.0, 2.0)
        lperp = np.array([-line_dir[1], line_dir[0]])
        ratio = rng.uniform(0.015, 0.05)
        haze = 1 - math.exp(-dist / 2500.0)
        diameter = spec.diameter_m * rng.uniform(0.8, 2.0)
        for k in range(ncond):
            shift = (k - (ncond - 1) / 2) * spacing * lperp
            a3 = np.array([*(ends_xy[0] + shift), heights[0]])
            b3 = np.array([*(ends_xy[1] + shift), heights[1]])
            cat = catenary_from_sag(a3, b3, ratio * span)
            lay.wires.append(_Wire("crossing", cat, diameter, ("front", "mid"), haze))
        cross_depths.append(dist)
    d_cross = min(cross_depths) if cross_depths else np.inf

    def wire_target(t: float) -> tuple[np.ndarray, float, float]:
        """Horizontal direction from the camera to the main wire at fraction t,
        its horizontal distance and elevation angle."""
        p = main.points_m(np.array([t * main.span_m]))[0]
        v = p - C
        dh = float(np.linalg.norm(v[:2]))
        return v[:2] / dh, dh, math.atan2(v[2], dh)

    # --- background trees and buildings, outlines crossing the wire --------
    if field_like:
        for _ in range(spec.n_trees):
            dirn, dh, elev = wire_target(rng.uniform(-0.1, 1.1))
            dist = dh * rng.uniform(1.3, 3.5)
            pos = C[:2] + dist * dirn
            top = float(np.clip(C[2] + dist * math.tan(elev) * rng.uniform(0.75, 1.25), 4.0, 30.0))
            rad = top * rng.uniform(0.2, 0.35)
            trunk_h = max(top - 1.6 * rad, 1.0)
            layer = "mid" if dist < d_cross else "back"
            trunk = _prism(
                [pos[0], pos[1], 0.0],
                0.05 * rad + 0.1,
                0.03 * rad + 0.06,
                trunk_h + 0.5 * rad,
                (40.0, 55.0, 70.0),
                layer,
                C,
                6,
            )
            lay.trees.append(_Tree(trunk, np.array([pos[0], pos[1], top - rad]), rad, layer, dist))
        for _ in range(spec.n_buildings):
            dirn, dh, elev = wire_target(rng.uniform(0.0, 1.0))
            dist = dh * rng.uniform(1.3, 3.0)
            pos = C[:2] + dist * dirn
            top = float(np.clip(C[2] + dist * math.tan(elev) * rng.uniform(0.8, 1.2), 3.5, 14.0))
            ridge = rng.uniform(1.0, 3.5) if rng.random() < 0.7 else 0.0
            wall_h = max(top - ridge, 2.5)
            wdt, dep = rng.uniform(8, 25), rng.uniform(6, 12)
            ang = math.atan2(dirn[1], dirn[0]) + np.deg2rad(rng.uniform(-35, 35))
            ex = np.array([-math.sin(ang), math.cos(ang), 0.0]) * wdt
            ey = np.array([math.cos(ang), math.sin(ang), 0.0]) * dep
            o = np.array([pos[0], pos[1], 0.0]) - 0.5 * ex
            layer = "mid" if dist < d_cross else "back"
            wall = tuple(
                rng.choice(
                    [[200, 215, 225], [120, 140, 170], [170, 175, 180], [90, 110, 150]]
                ).astype(float)
            )
            lay.bodies.append(_box(o, ex, ey, [0, 0, wall_h], wall, layer, C))
            if ridge > 0.3:
                roof = tuple(rng.choice([[60, 60, 120], [70, 70, 75], [50, 80, 110]]).astype(float))
                lay.bodies.append(_gable(o + [0, 0, wall_h], ex, ey, ridge, roof, layer, C))

    # --- occluders: tree crowns between camera and wire ---------------------
    for _ in range(spec.n_occluders):
        t = rng.uniform(0.25, 0.75)
        p = main.points_m(np.array([t * main.span_m]))[0]
        f = rng.uniform(0.45, 0.8)
        centre = C + f * (p - C) + np.array([0, 0, rng.uniform(-0.5, 0.5)])
        length_px = _chord_px(cam, main)
        z = cam.to_cam(centre[None])[0, 2]
        rad = rng.uniform(0.025, 0.06) * length_px * z / cam.f_px
        trunk_h = max(centre[2] - 0.6 * rad, 0.5)
        trunk = _prism(
            [centre[0], centre[1], 0.0], 0.15, 0.1, trunk_h, (40.0, 55.0, 70.0), "front", C, 6
        )
        lay.trees.append(_Tree(trunk, centre, rad, "front", float(np.linalg.norm(centre - C))))

    lay.sun = np.array([math.cos(sun_az), math.sin(sun_az), 1.0]) / math.sqrt(2.0)
    return lay


_INSULATOR_M = 0.22  # pin insulator height: crossarm top to conductor


def _pole_bodies(end, u, n, a_pole, phases, neutral_tie, pole_col, ins_col, cam_C) -> list[_Convex]:
    """Pole, crossarms and pin insulators at one end of the span.

    `end` is the main conductor's attachment (on top of its insulator); the
    pole axis stands at `a_pole` along n; `phases` are the neighbours' (a, b)
    offsets (along n, up). Phases within 0.3 m of the main height share its
    crossarm, higher ones sit on the pole top, lower ones get their own arm.
    """
    e = np.asarray(end, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0])
    levels: dict[float, list[float]] = {0.0: [0.0]}
    top = []
    for a, b in phases:
        if b >= 0.3:
            top.append((a, b))
        else:
            levels.setdefault(0.0 if abs(b) < 0.3 else round(b, 3), []).append(a)
    z_top = e[2] + (max(b for _, b in top) - _INSULATOR_M if top else 0.35 - _INSULATOR_M)
    axis = e + a_pole * n
    bodies = [_prism([axis[0], axis[1], 0.0], 0.16, 0.10, z_top, pole_col, "back", cam_C)]
    for b, arm in levels.items():
        lo, hi = min(arm + [a_pole]) - 0.2, max(arm + [a_pole]) + 0.2
        z_arm = e[2] + b - _INSULATOR_M
        o = e + lo * n - 0.05 * u + (z_arm - 0.1 - e[2]) * up
        bodies.append(
            _box(o, (hi - lo) * n, 0.1 * u, 0.1 * up, (110.0, 112.0, 115.0), "back", cam_C)
        )
        for a in arm:
            p = e + a * n + (z_arm - e[2]) * up
            bodies.append(_prism(p, 0.05, 0.04, _INSULATOR_M, ins_col, "back", cam_C, 8))
            bodies.append(_prism(p + 0.1 * up, 0.09, 0.09, 0.025, ins_col, "back", cam_C, 8))
    for a, b in top:
        p = e + a * n + (b - _INSULATOR_M) * up
        bodies.append(_prism(p, 0.05, 0.04, _INSULATOR_M, ins_col, "back", cam_C, 8))
    if neutral_tie is not None:  # a bracket on the pole
        p = np.asarray(neutral_tie) - np.array([0.04, 0.04, 0.06])
        bodies.append(
            _box(p, [0.08, 0, 0], [0, 0.08, 0], 0.1 * up, (60.0, 60.0, 60.0), "back", cam_C)
        )
    return bodies


def _gable(o, ex, ey, ridge, color, layer, cam_C) -> _Convex:
    """Gable roof (triangular prism) on the rectangle o, o+ex, o+ex+ey, o+ey."""
    o, ex, ey = (np.asarray(v, dtype=np.float64) for v in (o, ex, ey))
    up = np.array([0.0, 0.0, ridge])
    r0, r1 = o + 0.5 * ey + up, o + ex + 0.5 * ey + up
    a0, a1, b0, b1 = o, o + ex, o + ey, o + ex + ey
    centre = (a0 + a1 + b0 + b1) / 4 + up / 3
    faces = [
        np.array([a0, a1, r1, r0]),
        np.array([b0, r0, r1, b1]),
        np.array([a0, r0, b0]),
        np.array([a1, b1, r1]),
        np.array([a0, b0, b1, a1]),
    ]
    normals = []
    for f in faces:
        nrm = np.cross(f[1] - f[0], f[2] - f[0])
        nrm /= np.linalg.norm(nrm)
        if np.dot(nrm, f.mean(0) - centre) < 0:
            nrm = -nrm
        normals.append(nrm)
    return _Convex(
        tuple(faces), tuple(normals), color, layer, float(np.linalg.norm(centre - cam_C))
    )
