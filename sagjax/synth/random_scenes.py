"""The broad synthetic set of the first family: random, solvable scene specs."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .spec import SceneSpec
from .truth import (
    _Z_NEAR_M,
    _distortion_is_monotonic,
    _horizontal_perp,
    _make_cam,
    _spec_catenary,
    catenary_from_sag,
)

# ============================================================================
# The broad synthetic set.

_PHONE_SIZES = (
    (1600, 1200),
    (2000, 1500),
    (2304, 1728),
    (2560, 1920),
    (3000, 2250),
    (3264, 2448),
    (4000, 3000),
)

_DIFFICULTY: dict[str, dict[str, Any]] = {
    # counts are inclusive ranges; probabilities in [0, 1]
    "easy": dict(
        p_lab=0.1,
        p_dist=0.0,
        oblique_deg=20,
        level=True,
        contrast=(40, 90),
        ink=8.0,
        trees=(0, 1),
        buildings=(0, 0),
        p_poles=0.5,
        neighbours=(0, 0),
        p_neutral=0.0,
        crossing=(0, 0),
        p_occluder=0.0,
        noise=(1, 2),
        psf=(0.6, 1.0),
        jpeg=(90, 95),
        p_field=0.3,
    ),
    "broad": dict(
        p_lab=0.15,
        p_dist=0.4,
        oblique_deg=55,
        level=False,
        contrast=(10, 90),
        ink=3.0,
        trees=(0, 4),
        buildings=(0, 3),
        p_poles=0.8,
        neighbours=(0, 3),
        p_neutral=0.4,
        crossing=(0, 2),
        p_occluder=0.25,
        noise=(1, 4),
        psf=(0.6, 1.5),
        jpeg=(82, 95),
        p_field=0.6,
    ),
    "hard": dict(
        p_lab=0.1,
        p_dist=0.6,
        oblique_deg=60,
        level=False,
        contrast=(6, 25),
        ink=1.5,
        trees=(2, 6),
        buildings=(1, 4),
        p_poles=0.9,
        neighbours=(2, 4),
        p_neutral=0.7,
        crossing=(1, 3),
        p_occluder=0.5,
        noise=(2, 5),
        psf=(1.0, 1.8),
        jpeg=(75, 88),
        p_field=0.8,
    ),
}


def _random_intrinsics(
    rng: np.random.Generator, p_dist: float, image_size: tuple[int, int] | None = None
) -> dict[str, Any]:
    W, H = _PHONE_SIZES[int(rng.integers(len(_PHONE_SIZES)))]
    if image_size is not None:
        # The draw above still happens, so every other property of the scene
        # is the one the default set has.
        W, H = (int(v) for v in image_size)
    hfov = math.radians(rng.uniform(55.0, 75.0))
    fx = (W / 2) / math.tan(hfov / 2)
    cam = {
        "fx": fx,
        "fy": fx * (1 + rng.normal(0, 0.002)),
        "cx": (W - 1) / 2 + rng.normal(0, 0.008 * W),
        "cy": (H - 1) / 2 + rng.normal(0, 0.008 * H),
        "width": W,
        "height": H,
        "dist": [0.0] * 5,
    }
    if rng.random() < p_dist:
        dist = [
            rng.uniform(-0.12, 0.08),
            rng.uniform(-0.05, 0.05),
            rng.normal(0, 3e-4),
            rng.normal(0, 3e-4),
            0.0,
        ]
        cand = dict(cam, dist=dist)
        if _distortion_is_monotonic(cand):
            cam = cand
    return cam


def _subtended_deg(cam_xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    va, vb = a[:2] - cam_xy, b[:2] - cam_xy
    c = np.dot(va, vb) / (np.linalg.norm(va) * np.linalg.norm(vb))
    return math.degrees(math.acos(np.clip(c, -1, 1)))


def _scene_ok(spec: SceneSpec, margin_frac: float) -> bool:
    """Both ends and the whole wire inside the frame with a margin."""
    cam = _make_cam(spec)
    e = np.array([spec.end1_m, spec.end2_m])
    if np.any(cam.to_cam(e)[:, 2] <= 1.0 * _Z_NEAR_M):
        return False
    px_e = cam.project(e)
    a, b = e if px_e[0, 0] <= px_e[1, 0] else e[::-1]
    cat = _spec_catenary(spec, a, b)
    s = np.linspace(0.0, cat.span_m, 512)
    pc = cam.to_cam(cat.points_m(s))
    if not np.all(cam.in_frustum(pc)):
        return False
    px = cam.project_cam(pc)
    m = margin_frac * cam.width
    return bool(
        np.all(
            (px[:, 0] >= m)
            & (px[:, 0] <= cam.width - 1 - m)
            & (px[:, 1] >= m)
            & (px[:, 1] <= cam.height - 1 - m)
        )
    )


def _horizon_in_view(spec: SceneSpec) -> bool:
    """True if some image border pixel looks at or below the horizon."""
    cam = _make_cam(spec)
    W, H = cam.width, cam.height
    t = np.linspace(0.0, 1.0, 33)
    border = np.concatenate(
        [
            np.stack([t * (W - 1), np.full_like(t, H - 1)], 1),
            np.stack([np.zeros_like(t), t * (H - 1)], 1),
            np.stack([np.full_like(t, W - 1), t * (H - 1)], 1),
        ]
    )
    return bool(np.min(cam.rays_world(border)[:, 2]) < math.sin(math.radians(0.5)))


def _count(rng: np.random.Generator, lo_hi: tuple[int, int]) -> int:
    return int(rng.integers(lo_hi[0], lo_hi[1] + 1))


def random_scene_spec(
    rng: np.random.Generator,
    *,
    difficulty: str = "broad",
    image_size: tuple[int, int] | None = None,
) -> SceneSpec:
    """A random, solvable scene: both ends inside the frame with margin, the
    whole wire in view (perhaps partly occluded), and enough "ink"
    (contrast x projected width) to be findable in principle.

    Spans 20-150 m (or lab scale ~1 m), sag/span 1-20 %, inclined spans,
    oblique views, cameras slightly pitched up and rolled (the record states
    it), phone sizes 1600x1200-4000x3000, some with lens distortion, faint
    sub-pixel wires and clutter. `difficulty`: "easy", "broad" or "hard".
    `image_size` (W, H) fixes the photo size (field of view and everything
    else as drawn), e.g. (4032, 3024) for a 12 MP phone.
    """
    if difficulty not in _DIFFICULTY:
        raise ValueError(f"difficulty must be one of {sorted(_DIFFICULTY)}, got {difficulty!r}.")
    p = _DIFFICULTY[difficulty]
    for _ in range(200):
        camera = _random_intrinsics(rng, p["p_dist"], image_size)
        lab = rng.random() < p["p_lab"]
        hfov = 2 * math.degrees(math.atan(camera["width"] / 2 / camera["fx"]))
        vfov = 2 * math.degrees(math.atan(camera["height"] / 2 / camera["fy"]))
        ratio = rng.uniform(0.01, 0.20)
        if lab:
            S = rng.uniform(0.8, 1.5)
            z1 = rng.uniform(0.7, 1.0)
            dz = 0.0 if rng.random() < 0.5 else S * rng.uniform(-0.2, 0.2)
            diameter = rng.uniform(0.0005, 0.002)
            cam_h = rng.uniform(0.3, 1.2)
        else:
            S = rng.uniform(20.0, 150.0)
            z1 = rng.uniform(7.0, 25.0)
            dz = 0.0 if rng.random() < 0.3 else S * rng.uniform(-0.15, 0.15)
            diameter = rng.uniform(0.006, 0.03)
            cam_h = rng.uniform(1.2, 1.8)
        theta = rng.uniform(0, 2 * np.pi)
        u = np.array([math.cos(theta), math.sin(theta), 0.0])
        a = np.array([0.0, 0.0, z1])
        b = a + S * u + np.array([0.0, 0.0, dz])
        cat = catenary_from_sag(a, b, ratio * S)
        low = float(cat.points_m(np.array([np.clip(cat.s0_m, 0, S)]))[0, 2])
        clearance = 0.2 if lab else 3.0
        if low < clearance:  # lift the span so that it clears the ground
            a[2] += clearance - low
            b[2] += clearance - low
        # Camera: at an oblique bearing from the midspan, at the distance that
        # makes the span fill a chosen fraction of the horizontal field of view.
        n = _horizontal_perp(u)
        beta = math.radians(rng.uniform(-p["oblique_deg"], p["oblique_deg"]))
        away = -(math.cos(beta) * n + math.sin(beta) * u)
        mid = 0.5 * (a + b)
        target = rng.uniform(0.35, 0.85) * hfov
        lo, hi = 0.02 * S, 50.0 * S
        for _ in range(60):
            D = math.sqrt(lo * hi)
            if _subtended_deg(mid[:2] + D * away[:2], a, b) > target:
                lo = D
            else:
                hi = D
        pos = np.array([*(mid[:2] + D * away[:2]), cam_h])
        dl, dr = (a - pos)[:2], (b - pos)[:2]
        bis = dl / np.linalg.norm(dl) + dr / np.linalg.norm(dr)
        yaw = math.degrees(math.atan2(bis[1], bis[0]))
        s = np.linspace(0, S, 64)
        pts = cat.points_m(s) + (a - np.asarray(cat.end_a_m))
        elev = np.degrees(
            np.arctan2(pts[:, 2] - cam_h, np.linalg.norm(pts[:, :2] - pos[:2], axis=1))
        )
        centre = 0.5 * (elev.max() + elev.min())
        if p["level"]:
            pitch = roll = 0.0
        else:
            pitch = 0.0 if rng.random() < 0.3 else centre + rng.normal(0, 0.12 * vfov)
            pitch = float(np.clip(pitch, 0.0, 30.0) if not lab else np.clip(pitch, -15.0, 15.0))
            roll = 0.0 if rng.random() < 0.3 else float(np.clip(rng.normal(0, 1.5), -4, 4))
        r_far = float(np.max(np.linalg.norm(pts - pos, axis=1)))
        w_min = diameter * camera["fx"] / r_far
        contrast = math.exp(rng.uniform(*np.log(p["contrast"])))
        if lab:
            polarity, background, contrast = "bright", "lab", contrast + 60.0
        else:
            polarity = "bright" if rng.random() < 0.15 else "dark"
            background = "field"
        if contrast * min(w_min, 1.0) < p["ink"]:
            continue
        spec = SceneSpec(
            camera=camera,
            position_m=tuple(pos),
            yaw_deg=yaw,
            pitch_deg=pitch,
            roll_deg=roll,
            end1_m=tuple(a),
            end2_m=tuple(b),
            sag_m=ratio * S,
            diameter_m=diameter,
            polarity=polarity,
            wire_contrast=contrast,
            background=background,
            n_trees=0 if lab else _count(rng, p["trees"]),
            n_buildings=0 if lab else _count(rng, p["buildings"]),
            poles=(not lab) and rng.random() < p["p_poles"],
            n_neighbour_phases=0 if lab else _count(rng, p["neighbours"]),
            neutral_cable=(not lab) and rng.random() < p["p_neutral"],
            n_crossing_lines=0 if lab else _count(rng, p["crossing"]),
            n_occluders=int((not lab) and rng.random() < p["p_occluder"]),
            psf_sigma_px=rng.uniform(*p["psf"]),
            noise_std=rng.uniform(*p["noise"]),
            jpeg_quality=_count(rng, p["jpeg"]),
            color=bool(rng.random() < 0.8),
            click_sigma_px=2.0,
            range_sigma_m=0.005 if lab else 0.05,
        )
        if not _scene_ok(spec, 0.03):
            continue
        if not lab and rng.random() > p["p_field"]:
            # Looking up at the line: tilt until the horizon leaves the frame
            # (if the wire still fits), leaving nothing but sky behind it.
            for extra in np.arange(0.0, 30.0, 1.0):
                up = dataclasses.replace(spec, pitch_deg=spec.pitch_deg + extra, background="sky")
                if not _horizon_in_view(up):
                    if _scene_ok(up, 0.03):
                        spec = up
                    break
        return spec
    raise RuntimeError("random_scene_spec: no solvable scene in 200 draws (this is a bug).")


def broad_set(
    n: int,
    seed: int = 0,
    *,
    difficulty: str = "broad",
    image_size: tuple[int, int] | None = None,
) -> list[SceneSpec]:
    """`n` random specs; spec i depends only on (seed, i), so a prefix of a
    longer set is the shorter set. `image_size`: see `random_scene_spec`."""
    children = np.random.SeedSequence(int(seed)).spawn(int(n))
    return [
        random_scene_spec(np.random.default_rng(c), difficulty=difficulty, image_size=image_size)
        for c in children
    ]
