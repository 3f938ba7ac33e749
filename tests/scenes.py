"""Shared scene builders for the tests (one place, not copied into each test)."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from sagjax import synth


def decode(scene) -> np.ndarray:
    """The scene's JPEG decoded exactly as a user's photo file would be."""
    return scene.gray()


@functools.cache
def paper_view(row: int, image_scale: float = 0.3):
    """(scene, gray image, record dict) of one paper-table row at reduced size."""
    v = synth.paper_table_views(image_scale=image_scale)[row]
    scene = synth.render(v.spec, seed=row)
    rec = dict(scene.record, image="scene.jpg")
    return scene, decode(scene), rec


def padded_view(row: int, extra_px: tuple[int, int] = (48, 40)):
    """`paper_view(row)` with its photo extended by `extra_px` (columns, rows)
    of replicated border at the right and bottom: another image size, the
    same camera geometry (the principal point does not move). 48 x 40 px more
    keeps every shape jitted code sees in the same bucket as the original's
    (`_evidence.bucket_px`, `_refine.padded_count`)."""
    scene, img, rec = paper_view(row)
    dx, dy = extra_px
    big = cv2.copyMakeBorder(img, 0, dy, 0, dx, cv2.BORDER_REPLICATE)
    camera = dict(rec["camera"], width=img.shape[1] + dx, height=img.shape[0] + dy)
    return scene, big, dict(rec, camera=camera)


# One field span of a single wire, 700 x 525 px (scale 0.35 of the default
# SceneSpec): what test_uncertainty.py and test_engineering.py both measure
# (render seed 5), so JAX compiles once for the two.
FIELD_SPAN_SPEC = synth.with_image_scale(
    synth.SceneSpec(
        n_trees=1,
        n_buildings=0,
        n_neighbour_phases=0,
        n_crossing_lines=0,
        diameter_m=0.02,
        wire_contrast=70.0,
    ),
    0.35,
)


# A field span whose wire runs over its pin insulators: 0.5 m above the
# catenary over the 4 m next to each support (`synth.SceneSpec.end_zone_m`),
# 700 x 525 px; the end-zone tests of test_fit.py.
END_ZONE_SPEC = synth.with_image_scale(
    synth.SceneSpec(
        n_neighbour_phases=0,
        n_crossing_lines=0,
        n_buildings=1,
        n_trees=2,
        end_zone_m=(4.0, 4.0),
        end_zone_rise_m=0.5,
    ),
    0.35,
)


def curve_rms_px(curve_px: np.ndarray, truth_px: np.ndarray, n: int = 800) -> float:
    """RMS distance from (up to n evenly chosen) fitted-curve points to the true
    centreline polyline (point-to-segment distance)."""
    truth = np.asarray(truth_px, np.float64)
    curve = np.asarray(curve_px, np.float64)
    curve = curve[np.unique(np.linspace(0, len(curve) - 1, min(n, len(curve))).astype(int))]
    a, ab = truth[:-1], np.diff(truth, axis=0)
    L2 = np.maximum(np.sum(ab**2, axis=1), 1e-12)
    d2 = np.empty(len(curve))
    for i0 in range(0, len(curve), 64):
        p = curve[i0 : i0 + 64, None, :]
        t = np.clip(np.sum((p - a) * ab, axis=2) / L2, 0, 1)
        d2[i0 : i0 + 64] = np.min(np.sum((p - (a + t[..., None] * ab)) ** 2, axis=2), axis=1)
    return float(np.sqrt(np.mean(d2)))


# A 700 x 525 px photo (the size tests/test_uncertainty.py and test_engineering
# share, so JAX compiles once) of three phases stacked vertically on one pole
# pair, seen broadside: sky gradient, Gaussian line-spread wires, sensor noise.
# The curves come from `sagjax.synth`'s own physics (its Catenary and OpenCV
# projection), not from the package's geometry, so the truth is independent.
THREE_PHASE_HEIGHTS_M = (9.0, 10.5, 12.0)
THREE_PHASE_SAGS_M = (1.20, 1.26, 1.32)
CAMERA_HEIGHT_M = 1.5


def _splat_lines(curves_px, W, H, contrast=60.0, lsf_px=1.0, noise=2.0, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    img = 205.0 - 25.0 * yy / H + 6.0 * xx / W
    dark = np.zeros((H, W), np.float64)
    offs = np.arange(-4, 5)
    for c in curves_px:
        c = np.asarray(c, np.float64)
        step = float(np.median(np.linalg.norm(np.diff(c, axis=0), axis=1)))
        x0, y0 = np.rint(c[:, 0]).astype(int), np.rint(c[:, 1]).astype(int)
        for dy in offs:
            for dx in offs:
                xs, ys = x0 + dx, y0 + dy
                ok = (xs >= 0) & (xs < W) & (ys >= 0) & (ys < H)
                g = np.exp(-0.5 * ((xs - c[:, 0]) ** 2 + (ys - c[:, 1]) ** 2) / lsf_px**2)
                # Points `step` px apart: scale so a line has a Gaussian profile of
                # peak `contrast` across it.
                np.add.at(
                    dark, (ys[ok], xs[ok]), contrast * g[ok] * step / (np.sqrt(2 * np.pi) * lsf_px)
                )
    img = img - dark + rng.normal(0.0, noise, (H, W))
    return np.clip(img, 0, 255).astype(np.float32)


@functools.cache
def three_phase():
    """(gray image, multi-conductor record dict, truths per conductor) of a
    three-phase span; truths hold sag_m, catenary_c_m and clearance_m."""
    from sagjax.synth.truth import _centreline, _make_cam

    spec = synth.with_image_scale(synth.SceneSpec(position_m=(20.0, -40.0, CAMERA_HEIGHT_M)), 0.35)
    cam = _make_cam(spec)
    entries, truths, curves = [], [], []
    for i, (z, sag) in enumerate(zip(THREE_PHASE_HEIGHTS_M, THREE_PHASE_SAGS_M, strict=True)):
        cat = synth.catenary_from_sag((0.0, 0.0, z), (40.0, 0.0, z), sag)
        ((_, px),) = _centreline(cam, cat, clip=False)
        curves.append(px)
        ends = np.array([cat.end_a_m, cat.end_b_m])
        entries.append(
            {
                "name": "ABC"[i],
                "ends_px": cam.project(ends).tolist(),
                "ranges_m": np.linalg.norm(ends - cam.C, axis=1).tolist(),
            }
        )
        s_low = float(np.clip(cat.s0_m, 0.0, cat.span_m))
        truths.append(
            {
                "sag_m": cat.sag_m,
                "catenary_c_m": cat.c_m,
                "clearance_m": float(cat.points_m(np.array([s_low]))[0, 2]),
            }
        )
    from sagjax.synth.truth import _levelling_deg

    roll, pitch = _levelling_deg(cam.R)
    record = {
        "image": "three_phase.png",
        "camera": dict(spec.camera),
        "roll_deg": roll,
        "pitch_deg": pitch,
        "click_sigma_px": 2.0,
        "conductors": entries,
    }
    return _splat_lines(curves, cam.width, cam.height), record, truths
