"""Layout of the second scene family (geometry stream): the conductors of the
phase configuration, the neutral and crossing lines, poles with crossarms and
insulators, and the scenery description (`family2_scenery.Scenery`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .family2_scenery import Building, Crown, Room, Scenery
from .layout import _box, _Convex, _prism
from .truth import Catenary, _Cam, _horizontal_perp, catenary_from_sag

if TYPE_CHECKING:
    from .family2 import Family2Spec


# ----------------------------------------------------------------------------
# Conductors and poles (geometry stream).


@dataclass(frozen=True)
class _Conductor:
    kind: str  # "main", "phase", "neutral", "crossing"
    cat: Catenary
    diameter_m: float
    haze: float = 0.0


@dataclass
class _Layout2:
    conductors: list[_Conductor] = field(default_factory=list)
    bodies: list[_Convex] = field(default_factory=list)
    scenery: Scenery | None = None


_INSULATOR_M = 0.25  # pin insulator: crossarm top to conductor


def _phase_offsets(spec: Family2Spec) -> list[tuple[float, float]]:
    """(along n away from the camera, up) of every phase of the configuration,
    metres, before shifting the measured one to (0, 0)."""
    s = spec.phase_spacing_m
    if spec.configuration == "flat":
        return [(-s, 0.0), (0.0, 0.0), (s, 0.0)]
    if spec.configuration == "vertical":
        return [(0.35, 0.0), (-0.35, -s), (0.35, -2 * s)]
    if spec.configuration == "delta":
        return [(0.0, 0.8 * s), (-s, 0.0), (s, 0.0)]
    return [(0.0, 0.0)]


def _layout2(spec: Family2Spec, cam: _Cam, main: Catenary, rng: np.random.Generator) -> _Layout2:
    lay = _Layout2()
    C = cam.C
    u = main.direction
    n = _horizontal_perp(u)
    ea, eb = np.asarray(main.end_a_m), np.asarray(main.end_b_m)
    mid = 0.5 * (ea + eb)
    if np.dot(mid - C, n) < 0:
        n = -n
    up = np.array([0.0, 0.0, 1.0])
    lab = spec.kind == "lab"
    lay.conductors.append(_Conductor("main", main, spec.diameter_m))
    offs = _phase_offsets(spec)
    k_t = int(spec.target_phase) % len(offs)
    a_t, b_t = offs[k_t]
    rel = [(a - a_t, b - b_t) for a, b in offs]
    sag = main.sag_m
    for k, (a, b) in enumerate(rel):
        if k == k_t:
            continue
        off = a * n + b * up
        cat = catenary_from_sag(ea + off, eb + off, sag * (1 + rng.normal(0.0, spec.sag_spread)))
        lay.conductors.append(_Conductor("phase", cat, spec.diameter_m))
    # Pole axis: beside the middle of the configuration (a flat crossarm's
    # middle phase sits off the pole top).
    a_pole = (0.3 if spec.configuration == "flat" else 0.0) - a_t
    low = min(b for _, b in rel)
    neutral_tie = None
    if spec.neutral:
        off = (a_pole - 0.2) * n + (low - spec.neutral_drop_m) * up
        cat = catenary_from_sag(ea + off, eb + off, sag * (1 + rng.uniform(-0.12, 0.12)))
        lay.conductors.append(
            _Conductor("neutral", cat, (0.6 if not lab else 1.0) * spec.diameter_m)
        )
        neutral_tie = off
    d_main = float(np.linalg.norm((mid - C)[:2]))

    def target_at(t: float) -> np.ndarray:
        return main.points_m(np.array([t * main.span_m]))[0]

    # Crossing lines: behind the span, or between the camera and the span;
    # each crosses the measured wire in the image at 20-80 % of its span.
    for front in [True] * spec.n_crossing_front + [False] * spec.n_crossing_behind:
        t = rng.uniform(0.2, 0.8)
        p = target_at(t)
        ray = p - C
        dist = np.linalg.norm(ray[:2])
        f = rng.uniform(0.4, 0.75) if front else rng.uniform(1.5, 3.5)
        centre = C + f * ray  # on the line of sight through the wire point
        centre[2] += rng.uniform(-0.02, 0.02) * f * dist  # just above or below it
        view = ray[:2] / dist
        # receding lines: perspective makes them cross the span steeply in the image
        ang = math.radians(rng.uniform(60.0, 85.0)) * rng.choice([-1.0, 1.0])
        perp = np.array([-view[1], view[0]])
        ldir = np.cos(ang) * perp + np.sin(ang) * view
        ldir3 = np.array([ldir[0], ldir[1], 0.0])
        half = rng.uniform(60.0, 150.0)
        s_c = rng.uniform(0.3, 0.7)  # where along its span the line passes the sight line
        a3 = centre - 2 * half * s_c * ldir3
        b3 = centre + 2 * half * (1 - s_c) * ldir3
        ratio = rng.uniform(0.01, 0.04)
        cat = catenary_from_sag(a3, b3, ratio * 2 * half)
        # Lift the line so that it passes exactly through `centre` (its sag dips it).
        dz = centre[2] - cat.points_m(np.array([s_c * cat.span_m]))[0, 2]
        cat = catenary_from_sag(a3 + [0, 0, dz], b3 + [0, 0, dz], ratio * 2 * half)
        haze = 0.0 if front else 1.0 - math.exp(-f * dist / 3000.0)
        diam = spec.diameter_m * rng.uniform(0.7, 1.6)
        lay.conductors.append(_Conductor("crossing", cat, diam, haze))
        for end in (cat.end_a_m, cat.end_b_m):  # its poles, where they are in view
            grey = (115.0, 118.0, 122.0)
            lay.bodies.append(
                _prism([end[0], end[1], 0.0], 0.18, 0.11, end[2] + 0.4, grey, "back", C)
            )

    if spec.poles and not lab:
        wood = rng.random() < 0.5
        pole_col = (55.0, 80.0, 105.0) if wood else (150.0, 150.0, 148.0)
        ins_col = [(110.0, 140.0, 120.0), (60.0, 80.0, 150.0), (190.0, 195.0, 195.0)][
            int(rng.integers(3))
        ]
        for e in (ea, eb):
            lay.bodies += _pole(e, u, n, rel, a_pole, neutral_tie, pole_col, ins_col, C)
    if lab:
        post = (70.0, 80.0, 90.0) if rng.random() < 0.5 else (160.0, 165.0, 170.0)
        for e in (ea, eb):
            o = e - 0.015 * u - 0.015 * n
            o[2] = 0.0
            lay.bodies.append(_box(o, 0.03 * u, 0.03 * n, e[2] * up, post, "back", C))
    lay.scenery = _scenery(spec, cam, main, rng, d_main, n)
    return lay


def _pole(e, u, n, rel, a_pole, neutral_tie, pole_col, ins_col, C) -> list[_Convex]:
    """Pole, crossarms or brackets and pin insulators at one end."""
    up = np.array([0.0, 0.0, 1.0])
    top = max(b for _, b in rel)
    axis = e + a_pole * n
    on_cap = [a for a, b in rel if abs(b - top) < 1e-6]
    cap = len(on_cap) == 1 and abs(on_cap[0] - a_pole) < 0.05 and len(rel) > 1
    z_top = e[2] + top - (_INSULATOR_M if cap else -0.35)
    bodies = [_prism([axis[0], axis[1], 0.0], 0.17, 0.11, z_top, pole_col, "back", C)]
    levels: dict[float, list[float]] = {}
    for a, b in rel:
        levels.setdefault(round(b, 3), []).append(a)
    for b, arm in levels.items():
        if cap and abs(b - top) < 1e-6:
            # a single phase on the pole top (delta): an insulator on the pole cap
            p = e + arm[0] * n + (b - _INSULATOR_M) * up
            bodies.append(_prism(p, 0.05, 0.04, _INSULATOR_M, ins_col, "back", C, 8))
            continue
        lo, hi = min(arm + [a_pole]) - 0.25, max(arm + [a_pole]) + 0.25
        z_arm = e[2] + b - _INSULATOR_M
        o = e + lo * n - 0.05 * u + (z_arm - 0.1 - e[2]) * up
        bodies.append(_box(o, (hi - lo) * n, 0.1 * u, 0.1 * up, (95.0, 100.0, 105.0), "back", C))
        for a in arm:
            p = e + a * n + (z_arm - e[2]) * up
            bodies.append(_prism(p, 0.05, 0.035, _INSULATOR_M, ins_col, "back", C, 8))
            bodies.append(_prism(p + 0.12 * up, 0.085, 0.085, 0.03, ins_col, "back", C, 8))
    if neutral_tie is not None:
        p = e + neutral_tie - np.array([0.05, 0.05, 0.08])
        bodies.append(_box(p, [0.1, 0, 0], [0, 0.1, 0], 0.12 * up, (60.0, 60.0, 62.0), "back", C))
    return bodies


def _scenery(
    spec: Family2Spec, cam: _Cam, main: Catenary, rng, d_main: float, n: np.ndarray
) -> Scenery:
    """Buildings, trees, occluders, ground and sky: outlines that cross the
    wire's path (behind it) and crowns in front of part of it."""
    C = cam.C
    sun_az = rng.uniform(0, 2 * np.pi)
    sun_el = rng.uniform(0.25, 1.2)
    sun = (
        math.cos(sun_az) * math.cos(sun_el),
        math.sin(sun_az) * math.cos(sun_el),
        math.sin(sun_el),
    )
    if spec.kind == "lab":
        mid = 0.5 * (np.asarray(main.end_a_m) + np.asarray(main.end_b_m))
        wall_d = rng.uniform(0.4, 2.0)
        wall_p = mid + wall_d * n
        wall = str(
            rng.choice(["plaster", "brick", "panels", "wallpaper"], p=[0.4, 0.15, 0.2, 0.25])
        )
        wall_col = {
            "plaster": (180.0, 185.0, 190.0),
            "brick": (60.0, 80.0, 140.0),
            "panels": (70.0, 110.0, 150.0),
            "wallpaper": (150.0, 170.0, 175.0),
        }[wall]
        floor = str(rng.choice(["planks", "tiles"]))
        floor_col = (60.0, 95.0, 140.0) if floor == "planks" else (140.0, 140.0, 135.0)
        scale = rng.uniform(0.55, 1.05)
        room = Room(
            tuple(wall_p),
            tuple(-n),
            wall,
            tuple(np.array(wall_col) * scale),
            floor,
            tuple(np.array(floor_col) * scale),
            tuple(mid + [rng.uniform(-1, 1), -1.0, 1.5]),
        )
        return Scenery(
            "lab", "overcast", "grass", (0, 0, 0), 0.0, 1e9, math.inf, 0.0, room=room, sun=sun
        )
    ground = spec.ground
    ground_col = {
        "grass": (60.0, 120.0, 85.0),
        "paving": (120.0, 130.0, 145.0),
        "asphalt": (95.0, 95.0, 98.0),
        "gravel": (130.0, 140.0, 150.0),
        "rows": (70.0, 100.0, 130.0),
    }[ground]
    sc = Scenery(
        "field",
        spec.sky,
        ground,
        tuple(np.array(ground_col) * rng.uniform(0.8, 1.15)),
        rng.uniform(0, np.pi),
        rng.uniform(800.0, 4000.0),
        rng.uniform(250.0, 1500.0) if spec.treeline else math.inf,
        rng.uniform(8.0, 25.0),
        sun=sun,
        lane_lines=ground == "asphalt" and rng.random() < 0.6,
    )

    def wire_point(t: float):
        p = main.points_m(np.array([t * main.span_m]))[0]
        v = p - C
        dh = float(np.linalg.norm(v[:2]))
        return v[:2] / dh, dh, math.atan2(v[2], dh)

    for _ in range(spec.n_buildings):
        dirn, dh, elev = wire_point(rng.uniform(0.0, 1.0))
        dist = dh * rng.uniform(1.25, 3.0)
        pos = C[:2] + dist * dirn
        top = float(np.clip(C[2] + dist * math.tan(elev) * rng.uniform(0.8, 1.2), 3.5, 30.0))
        roof = rng.uniform(1.0, 4.0) if rng.random() < 0.65 else 0.0
        h = max(top - roof, 2.8)
        wdt, dep = rng.uniform(8.0, 30.0), rng.uniform(6.0, 14.0)
        ang = math.atan2(dirn[1], dirn[0]) + math.radians(rng.uniform(-40, 40))
        ex = np.array([-math.sin(ang), math.cos(ang), 0.0]) * wdt
        ey = np.array([math.cos(ang), math.sin(ang), 0.0]) * dep
        o = np.array([pos[0], pos[1], 0.0]) - 0.5 * ex
        wall = str(rng.choice(["brick", "plaster", "siding"]))
        wall_col = {
            "brick": (55.0, 75.0, 135.0),
            "plaster": (185.0, 200.0, 210.0),
            "siding": (170.0, 160.0, 140.0),
        }[wall]
        roof_col = [(50.0, 60.0, 125.0), (70.0, 72.0, 78.0), (45.0, 70.0, 95.0)][
            int(rng.integers(3))
        ]
        sc.buildings.append(
            Building(
                tuple(o),
                tuple(ex),
                tuple(ey),
                h,
                roof,
                wall,
                tuple(np.array(wall_col) * rng.uniform(0.75, 1.1)),
                roof_col,
                (90.0, 70.0, 50.0),
                max(1, int(h // 3.0)),
            )
        )
    greens = [(50.0, 95.0, 70.0), (40.0, 80.0, 60.0), (60.0, 110.0, 95.0), (45.0, 85.0, 85.0)]
    for _ in range(spec.n_trees):
        dirn, dh, elev = wire_point(rng.uniform(-0.1, 1.1))
        dist = dh * rng.uniform(1.2, 3.2)
        pos = C[:2] + dist * dirn
        top = float(np.clip(C[2] + dist * math.tan(elev) * rng.uniform(0.8, 1.25), 5.0, 30.0))
        r = top * rng.uniform(0.2, 0.35)
        sc.crowns.append(
            Crown(
                (pos[0], pos[1], top - r),
                r,
                rng.uniform(0.8, 1.3),
                tuple(np.array(greens[int(rng.integers(4))]) * rng.uniform(0.7, 1.2)),
                rng.uniform(0.2, 0.9),
                0.03 * r + 0.12,
            )
        )
    for _ in range(spec.n_occluders):
        t = rng.uniform(0.25, 0.75)
        p = main.points_m(np.array([t * main.span_m]))[0]
        f = rng.uniform(0.45, 0.8)
        centre = C + f * (p - C)
        z = float(np.linalg.norm(centre - C))
        chord = np.linalg.norm(np.asarray(main.end_b_m) - np.asarray(main.end_a_m))
        r = rng.uniform(0.03, 0.07) * chord * f
        centre[2] -= rng.uniform(0.3, 0.9) * r  # the crown's top part covers the wire
        del z
        sc.crowns.append(
            Crown(
                tuple(centre),
                r,
                rng.uniform(0.8, 1.2),
                greens[int(rng.integers(4))],
                rng.uniform(0.4, 0.9),
                0.03 * r + 0.08,
            )
        )
    return sc
