"""A second scene family whose appearance differs from the first on purpose.

Thresholds chosen on the first family (`render`, `broad_set`) are tested here
on photos that do not share its rendering: the physics is the same (a true
catenary through the two attachment points, `truth.Catenary`, projected with
the same camera model, `truth._make_cam` / `truth._centreline`), the
appearance is not.

Differences from the first family, one by one:

- **Line-spread function.** The first family rasterises every wire as a
  partial-coverage profile and blurs the whole image with a Gaussian PSF.
  Here the optics is a truncated Cauchy PSF (a Lorentzian line-spread
  function: heavy tails) or a defocus disc convolved with a Gaussian, and each
  wire is drawn analytically after the optics: its cross profile is the
  wire's width convolved with that line-spread function and the pixel
  aperture (`_ProfileTable`), evaluated at each pixel's exact distance to the
  projected centreline. Then optional unsharp-mask sharpening (bright/dark
  ringing beside a wire) and lateral chromatic aberration (red and blue scaled
  about the principal point: a slight, position-dependent asymmetry of the
  gray profile).
- **Scenery.** Ray-cast procedural textures (`family2_scenery`): skies with
  cumulus, cirrus or overcast structure on a cloud deck, a distant tree line,
  ground materials in perspective (grass, paving bond, asphalt with lane
  lines, gravel, crop rows), building faces with brick, plaster or siding,
  window grids and tiled roofs, tree crowns with sky holes, indoor walls
  (plaster, brick, panels, wallpaper) and floors; full-resolution grain.
- **Neighbour layouts.** Three phases on a flat crossarm (photographed
  broadside their separation in the image is perspective alone, plus a few %
  difference in sag), vertical and delta configurations, a lower neutral,
  crossing lines in front of and behind the span, poles with crossarms and
  pin insulators; the measured conductor is any phase of its configuration.
- **Sensor.** Signal-dependent noise (read + shot), spatially correlated
  grain, chroma noise at half resolution, vignetting, JPEG quality 60-96,
  colour or gray; photo sizes 2-25 MP in 4:3, 3:2 and 16:9.
- **Record.** The same format as the first family's; the stated sigmas vary
  (clicks 1-4 px, ranges 2-50 cm in the field), and the inputs are exact (a
  benchmark perturbs them by those sigmas for noisy trials).

Truth: the first family's keys (`sag_m`, `span_m`, `ends_px`,
`centreline_px`, `centreline_s_m`, `centreline_occluded`, `clutter_conductors`,
...) plus `family` (2), `others_centreline_px` (the other conductors' visible
centrelines, px), `lsf_fwhm_px` (FWHM of the optics' line-spread function,
without the wire's width and before sharpening), `profile_fwhm_px` (FWHM of
the target's rendered cross profile at its median width), `noise_std_gray`
(per-pixel std of the added noise in gray levels at the background level along
the target, before JPEG) and `segment_contrast_gray` (|wire - background|
gray levels per 1/16 of the span, for `support.supportability`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from .background import _draw_convex
from .family2_layout import _layout2
from .family2_optics import _grain, _ProfileTable, _sensor2, _vignette, _wire_alpha, psf_kernel
from .family2_scenery import backdrop
from .random_scenes import _scene_ok
from .spec import Scene, _normalise_intrinsics, scale_intrinsics
from .truth import (
    _Z_NEAR_M,
    _Cam,
    _centreline,
    _distortion_is_monotonic,
    _horizontal_perp,
    _inside,
    _levelling_deg,
    _make_cam,
    _spec_catenary,
    _wire_px_width,
    catenary_from_sag,
)

__all__ = ["Family2Spec", "family2_set", "family2_spec", "render_family2"]

N_SEGMENTS = 16  # the span is judged per 1/16 (support.supportability)
_MAX_WORK_PX = 4.2e6  # the backdrop is ray-cast at most at this many pixels


@dataclass(frozen=True)
class Family2Spec:
    """Everything that defines a second-family photo except the random seed.

    **Camera and conductor** as in `SceneSpec`: intrinsics `camera`, pose
    `position_m`, `yaw_deg`, `pitch_deg`, `roll_deg`; the measured conductor's
    attachment points `end1_m`, `end2_m`, its `sag_m` (or `catenary_c_m`) and
    `diameter_m`.

    **Layout:** `kind` "field" or "lab"; `configuration` "flat" (three phases
    on one crossarm), "vertical" (three stacked), "delta" (one on the pole top,
    two on the crossarm) or "single"; `target_phase` which of them is measured
    (0..2); `phase_spacing_m`; `sag_spread` (relative std of the other phases'
    sags); `neutral` with `neutral_drop_m` below the lowest phase;
    `n_crossing_front`, `n_crossing_behind` (other lines between camera and
    span, or beyond it); `poles`.

    **Scenery:** `sky`, `ground`, `n_buildings`, `n_trees` (behind the span),
    `n_occluders` (crowns in front of part of the wire), `treeline`.

    **Wire appearance:** `polarity`, `wire_contrast` (gray levels against the
    median background along the wire), `glint` (relative along-span variation
    of the wire's radiance).

    **Optics and sensor:** `lsf` "cauchy" (`lsf_gamma_px`: half width at half
    maximum of the Lorentzian line-spread function) or "disc"
    (`defocus_radius_px` convolved with a Gaussian `lsf_sigma_px`);
    `sharpen_amount`, `sharpen_sigma_px` (unsharp mask); `chromatic_px`
    (lateral colour shift at the image corner); `read_noise` (gray),
    `shot_noise` (gray^2 per gray level), `grain_px` (noise correlation);
    `vignetting`; `jpeg_quality`; `color`.

    **Record:** `click_sigma_px`, `range_sigma_m`.
    """

    camera: dict[str, Any]
    position_m: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float
    roll_deg: float
    end1_m: tuple[float, float, float]
    end2_m: tuple[float, float, float]
    sag_m: float | None = 1.0
    catenary_c_m: float | None = None
    diameter_m: float = 0.012
    kind: Literal["field", "lab"] = "field"
    configuration: Literal["flat", "vertical", "delta", "single"] = "flat"
    target_phase: int = 0
    phase_spacing_m: float = 0.9
    sag_spread: float = 0.03
    neutral: bool = False
    neutral_drop_m: float = 1.6
    n_crossing_front: int = 0
    n_crossing_behind: int = 0
    poles: bool = True
    sky: str = "cumulus"
    ground: str = "grass"
    n_buildings: int = 1
    n_trees: int = 2
    n_occluders: int = 0
    treeline: bool = True
    polarity: Literal["dark", "bright"] = "dark"
    wire_contrast: float = 50.0
    glint: float = 0.15
    lsf: Literal["cauchy", "disc"] = "cauchy"
    lsf_gamma_px: float = 0.8
    defocus_radius_px: float = 1.0
    lsf_sigma_px: float = 0.5
    sharpen_amount: float = 0.5
    sharpen_sigma_px: float = 1.2
    chromatic_px: float = 0.3
    read_noise: float = 1.5
    shot_noise: float = 0.02
    grain_px: float = 0.5
    vignetting: float = 0.12
    jpeg_quality: int = 88
    color: bool = True
    click_sigma_px: float = 2.0
    range_sigma_m: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "camera", _normalise_intrinsics(self.camera))
        for name in ("position_m", "end1_m", "end2_m"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"Family2Spec.{name} must be 3 finite numbers (metres), got {v}.")
            object.__setattr__(self, name, v)
        if self.catenary_c_m is None and (self.sag_m is None or not self.sag_m > 0):
            raise ValueError("Family2Spec needs sag_m > 0 or catenary_c_m > 0.")
        if self.lsf not in ("cauchy", "disc"):
            raise ValueError(f"Family2Spec.lsf must be 'cauchy' or 'disc', got {self.lsf!r}.")
        if self.configuration not in ("flat", "vertical", "delta", "single"):
            raise ValueError(f"Family2Spec.configuration: unknown {self.configuration!r}.")
        if self.kind not in ("field", "lab"):
            raise ValueError(f"Family2Spec.kind must be 'field' or 'lab', got {self.kind!r}.")
        if not 1 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"Family2Spec.jpeg_quality must be 1..100, got {self.jpeg_quality}.")


# ----------------------------------------------------------------------------
# Render.


def _work_camera(spec: Family2Spec) -> tuple[_Cam, int]:
    """The camera at the backdrop's working resolution and the integer factor."""
    W, H = spec.camera["width"], spec.camera["height"]
    f = max(1, int(math.ceil(math.sqrt(W * H / _MAX_WORK_PX))))
    cam = _make_cam(dataclasses.replace(spec, camera=scale_intrinsics(spec.camera, 1.0 / f)))
    return cam, f


def _glint_fn(rng, span_m: float):
    """A smooth function of span position in [-1, 1]: the wire's radiance varies."""
    k = rng.uniform(0.5, 3.0, 3)
    ph = rng.uniform(0, 2 * np.pi, 3)
    a = rng.uniform(0.3, 1.0, 3)

    def g(s):
        x = np.asarray(s) / max(span_m, 1e-9)
        v = sum(a[i] * np.sin(2 * np.pi * k[i] * x + ph[i]) for i in range(3))
        return np.clip(v / a.sum(), -1.0, 1.0)

    return g


def render_family2(spec: Family2Spec, seed: int = 0) -> Scene:
    """Render a second-family photo with its record and exact truth.

    Pipeline: conductor layout and scenery (geometry stream) -> backdrop
    ray-cast at working resolution (<= ~4 MP) and upsampled, full-resolution
    grain -> poles, crossarms, insulators (anti-aliased polygons) ->
    vignetting -> optics (Cauchy or disc-Gaussian PSF) -> every conductor
    drawn with its analytic profile (width x line-spread function x pixel
    aperture), far to near, hidden where a nearer object stands in front ->
    chromatic aberration -> unsharp mask -> signal-dependent, correlated noise
    -> 8-bit -> JPEG encode/decode.

    The record and truth formats are those of `render` (see the module
    docstring for the added truth keys). Deterministic for (spec, seed).
    Raises ValueError if an attachment point is behind the camera or outside
    the image.
    """
    seed = int(seed)
    ss = np.random.SeedSequence([seed, 0xF2F2])
    rng_geo, rng_tex, rng_noise = (np.random.default_rng(s) for s in ss.spawn(3))
    cam = _make_cam(spec)
    W, H = cam.width, cam.height
    e = np.array([spec.end1_m, spec.end2_m])
    ec = cam.to_cam(e)
    if np.any(ec[:, 2] <= _Z_NEAR_M):
        raise ValueError("An attachment point is behind the camera: check yaw_deg/position_m.")
    epx = cam.project_cam(ec)
    if epx[0, 0] > epx[1, 0]:
        e, epx = e[::-1].copy(), epx[::-1].copy()
    for k in range(2):
        x, y = epx[k]
        if not (0 <= x <= W - 1 and 0 <= y <= H - 1):
            raise ValueError(f"End {k + 1} projects outside the image at ({x:.1f}, {y:.1f}) px.")
    main = _spec_catenary(spec, e[0], e[1])
    lay = _layout2(spec, cam, main, rng_geo)
    table = _ProfileTable.of(spec)

    # Backdrop at working resolution, upsampled, with full-resolution grain.
    cam_w, fw = _work_camera(spec)
    rgb_w, depth_w, grain_w = backdrop(cam_w, lay.scenery, rng_tex)
    canvas = cv2.resize(rgb_w, (W, H), interpolation=cv2.INTER_LINEAR)
    del rgb_w
    amp = cv2.resize(grain_w, (W, H), interpolation=cv2.INTER_LINEAR)
    canvas += (amp * _grain(rng_tex, H, W, rng_tex.uniform(1.2, 2.5)))[..., None]
    del amp, grain_w
    img8 = np.clip(canvas + 0.5, 0, 255).astype(np.uint8)
    del canvas
    sun = np.asarray(lay.scenery.sun, float)
    for body in sorted(lay.bodies, key=lambda b: -b.depth_m):
        _draw_convex(img8, [], cam, body, sun)
    canvas = np.multiply(img8, _vignette(H, W, spec.vignetting)[..., None], dtype=np.float32)
    canvas *= np.float32(rng_tex.uniform(0.9, 1.08))  # exposure
    del img8

    # Optics on everything behind the wires.
    canvas = cv2.filter2D(canvas, -1, psf_kernel(spec), borderType=cv2.BORDER_REFLECT)

    # The measured conductor's truth samples, its background and level.
    runs = _centreline(cam, main, clip=True)
    s_main = np.concatenate([s for s, _ in runs])
    px_main = np.concatenate([p for _, p in runs])
    in_img = _inside(px_main, W, H)
    fully_in_frame = len(runs) == 1 and bool(in_img.all())
    s_main, px_main = s_main[in_img], px_main[in_img]
    widths = _wire_px_width(cam, main, s_main, spec.diameter_m)
    ci = np.clip(np.rint(px_main).astype(np.int64), [0, 0], [W - 1, H - 1])
    luma = np.array([0.114, 0.587, 0.299], np.float32)
    bg_gray = canvas[ci[:, 1], ci[:, 0]] @ luma
    gray_ref = float(np.median(bg_gray))
    sgn = -1.0 if spec.polarity == "dark" else 1.0
    wire_gray = float(np.clip(gray_ref + sgn * spec.wire_contrast, 3.0, 252.0))
    glint = _glint_fn(rng_geo, main.span_m)
    amp_glint = spec.glint * spec.wire_contrast

    def level_at(s, haze):
        lv = np.clip(wire_gray + amp_glint * glint(s), 2.0, 253.0)
        return lv + haze * (gray_ref - lv)

    # Occlusion by nearer scenery: the working depth buffer, per conductor.
    def occlusion(flat, depth_m):
        ys, xs = np.divmod(flat, W)
        ind = (depth_w < depth_m).astype(np.float32)
        mx = ((xs + 0.5) / fw - 0.5).astype(np.float32)[None]
        my = ((ys + 0.5) / fw - 0.5).astype(np.float32)[None]
        out = np.zeros(len(flat), np.float32)
        for c0 in range(0, len(flat), 16384):
            sl = slice(c0, c0 + 16384)
            out[sl] = cv2.remap(
                ind, mx[:, sl], my[:, sl], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )[0]
        return out

    others, clutter_truth = [], []
    order = sorted(
        lay.conductors,
        key=lambda c: -float(np.linalg.norm(np.mean([c.cat.end_a_m, c.cat.end_b_m], 0) - cam.C)),
    )
    main_depth = float(np.median(cam.to_cam(main.points_m(s_main))[:, 2])) if len(s_main) else 1.0
    occluded = np.zeros(len(px_main), bool)
    for cond in order:
        wruns = runs if cond.kind == "main" else _centreline(cam, cond.cat, clip=True)
        for s, p in wruns:
            wpx = _wire_px_width(cam, cond.cat, s, cond.diameter_m)
            flat, alpha, s_near = _wire_alpha(p, wpx, s, table, H, W)
            if len(flat) == 0:
                continue
            depth = float(np.median(cam.to_cam(cond.cat.points_m(s))[:, 2]))
            a = (alpha * (1.0 - occlusion(flat, 0.98 * depth))).astype(np.float32)
            lvl = level_at(s_near, cond.haze).astype(np.float32)
            ys, xs = np.divmod(flat, W)
            B = canvas[ys, xs]
            canvas[ys, xs] = B + a[:, None] * (lvl[:, None] - B)
        if cond.kind != "main":
            vis = [p[_inside(p, W, H)] for _, p in wruns]
            vis = [v for v in vis if len(v)]
            cl = (np.concatenate(vis) if vis else np.zeros((0, 2))).tolist()
            others.append(cl)
            clutter_truth.append(
                {
                    "kind": {"phase": "neighbour"}.get(cond.kind, cond.kind),
                    "sag_m": cond.cat.sag_m,
                    "catenary_c_m": cond.cat.c_m,
                    "ends_world_m": [list(cond.cat.end_a_m), list(cond.cat.end_b_m)],
                    "centreline_px": cl,
                }
            )
    if len(px_main):
        flat_main = ci[:, 1] * W + ci[:, 0]
        occluded = occlusion(flat_main, 0.98 * main_depth) > 0.5

    # Per-segment contrast of the measured wire (truth for supportability).
    seg_idx = np.minimum((s_main / main.span_m * N_SEGMENTS).astype(int), N_SEGMENTS - 1)
    lv_main = level_at(s_main, 0.0)
    seg_contrast = []
    for k in range(N_SEGMENTS):
        sel = (seg_idx == k) & ~occluded
        seg_contrast.append(
            float(np.median(np.abs(lv_main[sel] - bg_gray[sel]))) if sel.any() else 0.0
        )

    # Lateral chromatic aberration: red scaled out, blue in, about (cx, cy).
    if spec.color and spec.chromatic_px > 0:
        cx, cy = cam.K[0, 2], cam.K[1, 2]
        r_corner = math.hypot(max(cx, W - 1 - cx), max(cy, H - 1 - cy))
        for ch, sign in ((2, 1.0), (0, -1.0)):
            m = 1.0 + sign * spec.chromatic_px / r_corner
            A = np.array([[m, 0, (1 - m) * cx], [0, m, (1 - m) * cy]], np.float64)
            canvas[..., ch] = cv2.warpAffine(
                canvas[..., ch], A, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
            )
    if not spec.color:
        canvas = cv2.cvtColor(canvas, cv2.COLOR_BGR2GRAY)
    if spec.sharpen_amount > 0:
        blur = cv2.GaussianBlur(canvas, (0, 0), spec.sharpen_sigma_px)
        canvas += np.float32(spec.sharpen_amount) * (canvas - blur)
        del blur

    image, jpeg, noise_gray = _sensor2(canvas, spec, rng_noise, gray_ref)
    del canvas

    ranges = np.linalg.norm(e - cam.C, axis=1)
    roll, pitch = _levelling_deg(cam.R)
    p_sag = main.points_m(np.array([main.s_sag_m]))[0]
    s_low = float(np.clip(main.s0_m, 0.0, main.span_m))
    record = {
        "image": None,
        "camera": dict(spec.camera),
        "ends_px": epx.tolist(),
        "ranges_m": ranges.tolist(),
        "click_sigma_px": float(spec.click_sigma_px),
        "range_sigma_m": float(spec.range_sigma_m),
        "roll_deg": roll,
        "pitch_deg": pitch,
    }
    w_med = float(np.median(widths)) if len(widths) else spec.diameter_m * cam.f_px / 10.0
    truth = {
        "family": 2,
        "seed": seed,
        "sag_m": main.sag_m,
        "span_m": main.span_m,
        "height_difference_m": main.dh_m,
        "catenary_c_m": main.c_m,
        "sag_ratio": main.sag_m / main.span_m,
        "ends_world_m": e.tolist(),
        "ends_px": epx.tolist(),
        "ranges_m": ranges.tolist(),
        "sag_point_world_m": p_sag.tolist(),
        "sag_point_px": cam.project(p_sag[None])[0].tolist(),
        "lowest_point_height_m": float(main.points_m(np.array([s_low]))[0, 2]),
        "centreline_px": px_main.tolist(),
        "wire_fully_in_frame": fully_in_frame,
        "centreline_s_m": s_main.tolist(),
        "centreline_occluded": occluded.tolist(),
        "occluded_fraction": float(occluded.mean()) if len(occluded) else 0.0,
        "wire_width_px": [float(widths.min()), float(widths.max())] if len(widths) else [0.0, 0.0],
        "wire_gray": wire_gray,
        "background_gray_median": gray_ref,
        "roll_deg": roll,
        "pitch_deg": pitch,
        "camera_pose": {
            "position_m": list(spec.position_m),
            "yaw_deg": float(spec.yaw_deg),
            "pitch_deg": float(spec.pitch_deg),
            "roll_deg": float(spec.roll_deg),
            "R_world_to_cam": cam.R.tolist(),
        },
        "image_shape": list(image.shape),
        "clutter_conductors": clutter_truth,
        "others_centreline_px": others,
        "lsf": spec.lsf,
        "lsf_fwhm_px": table.lsf_fwhm_px,
        "profile_fwhm_px": table.fwhm_with_width(w_med),
        "noise_std_gray": noise_gray,
        "segment_contrast_gray": seg_contrast,
        "configuration": spec.configuration,
        "kind": spec.kind,
    }
    return Scene(image=image, jpeg_bytes=jpeg, record=record, truth=truth, spec=spec, seed=seed)


# ----------------------------------------------------------------------------
# Random specs.

# (W, H): 4:3, 3:2 and 16:9 phone and camera sizes, 2-25 MP.
_SIZES = {
    "2-5": [
        (1680, 1260),
        (2048, 1536),
        (1800, 1200),
        (2400, 1600),
        (1920, 1080),
        (2560, 1440),
        (2560, 1920),
    ],
    "5-12": [(3264, 2448), (3000, 2000), (3840, 2160), (3648, 2736), (3968, 2976)],
    "12-25": [
        (4032, 3024),
        (4500, 3000),
        (5120, 2880),
        (4624, 3468),
        (6000, 4000),
        (5712, 4284),
        (6656, 3744),
    ],
}


def _intrinsics2(rng, image_size) -> dict[str, Any]:
    band = list(_SIZES)[int(rng.integers(3))]
    W, H = _SIZES[band][int(rng.integers(len(_SIZES[band])))]
    if image_size is not None:
        W, H = (int(v) for v in image_size)
    hfov = math.radians(rng.uniform(55.0, 78.0))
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
    if rng.random() < 0.3:
        cand = dict(
            cam,
            dist=[
                rng.uniform(-0.1, 0.06),
                rng.uniform(-0.04, 0.04),
                rng.normal(0, 2e-4),
                rng.normal(0, 2e-4),
                0.0,
            ],
        )
        if _distortion_is_monotonic(cand):
            cam = cand
    return cam


def _subtended(cam_xy, a, b) -> float:
    va, vb = a[:2] - cam_xy, b[:2] - cam_xy
    c = np.dot(va, vb) / (np.linalg.norm(va) * np.linalg.norm(vb))
    return math.degrees(math.acos(np.clip(c, -1, 1)))


def family2_spec(
    rng: np.random.Generator, *, image_size: tuple[int, int] | None = None
) -> Family2Spec:
    """A random, solvable second-family scene.

    Field spans 20-150 m (10 % lab scale, 0.8-1.5 m), sag/span 1-8 %, level
    or inclined; phase configurations flat (45 %, often photographed
    broadside), vertical, delta or single; a lower neutral in half of them;
    up to two crossing lines in front or behind; 2-25 MP photos (a third in
    each of 2-5, 5-12 and 12-25 MP). Both ends and the whole measured wire
    are inside the frame (3 % margin) and it has enough "ink" (contrast x
    projected width) to be findable in principle; whether a photo *supports*
    an answer is `support.supportability`'s call, not this function's.
    `image_size` (W, H) fixes the photo size.
    """
    for _ in range(300):
        camera = _intrinsics2(rng, image_size)
        W, H = camera["width"], camera["height"]
        mp = W * H / 1e6
        lab = rng.random() < 0.1
        hfov = 2 * math.degrees(math.atan(W / 2 / camera["fx"]))
        vfov = 2 * math.degrees(math.atan(H / 2 / camera["fy"]))
        ratio = rng.uniform(0.01, 0.08)
        cfg = str(rng.choice(["flat", "vertical", "delta", "single"], p=[0.3, 0.25, 0.25, 0.2]))
        if lab:
            S = rng.uniform(0.8, 1.5)
            z1 = rng.uniform(0.7, 1.1)
            dz = 0.0 if rng.random() < 0.5 else S * rng.uniform(-0.15, 0.15)
            diameter = rng.uniform(0.0006, 0.0025)
            cam_h = rng.uniform(0.4, 1.3)
            spacing = rng.uniform(0.02, 0.08)
            cfg = "single" if rng.random() < 0.6 else "flat"
        else:
            S = rng.uniform(20.0, 150.0)
            z1 = rng.uniform(7.0, 16.0)
            dz = 0.0 if rng.random() < 0.35 else S * rng.uniform(-0.12, 0.12)
            diameter = rng.uniform(0.007, 0.03)
            cam_h = rng.uniform(1.2, 1.8)
            spacing = rng.uniform(0.6, 1.4)
        theta = rng.uniform(0, 2 * np.pi)
        u = np.array([math.cos(theta), math.sin(theta), 0.0])
        a = np.array([0.0, 0.0, z1])
        b = a + S * u + np.array([0.0, 0.0, dz])
        cat = catenary_from_sag(a, b, ratio * S)
        low = float(cat.points_m(np.array([np.clip(cat.s0_m, 0, S)]))[0, 2])
        clearance = 0.25 if lab else 4.0
        if low < clearance:
            a[2] += clearance - low
            b[2] += clearance - low
        broadside = cfg == "flat" and rng.random() < 0.4
        beta = math.radians(rng.uniform(-10, 10) if broadside else rng.uniform(-55, 55))
        n = _horizontal_perp(u)
        away = -(math.cos(beta) * n + math.sin(beta) * u)
        mid = 0.5 * (a + b)
        target = rng.uniform(0.4, 0.85) * hfov
        lo, hi = 0.02 * S, 50.0 * S
        for _ in range(60):
            D = math.sqrt(lo * hi)
            if _subtended(mid[:2] + D * away[:2], a, b) > target:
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
        pitch = 0.0 if rng.random() < 0.2 else centre + rng.normal(0, 0.12 * vfov)
        pitch = float(np.clip(pitch, -15.0, 15.0) if lab else np.clip(pitch, 0.0, 30.0))
        roll = 0.0 if rng.random() < 0.3 else float(np.clip(rng.normal(0, 1.5), -4, 4))
        r_far = float(np.max(np.linalg.norm(pts - pos, axis=1)))
        w_min = diameter * camera["fx"] / r_far
        contrast = math.exp(rng.uniform(math.log(10.0), math.log(100.0)))
        polarity = "bright" if rng.random() < (0.7 if lab else 0.15) else "dark"
        if lab:
            contrast += 40.0
        if contrast * min(w_min, 1.0) < 4.0:
            continue
        spread = rng.uniform(0.005, 0.03)  # relative sag differences between phases
        # Optics: blur grows with resolution (a 25 MP phone is softer per pixel).
        fwhm = rng.uniform(1.3, 3.0) * (mp / 6.0) ** 0.2
        lsf = "cauchy" if rng.random() < 0.5 else "disc"
        spec = Family2Spec(
            camera=camera,
            position_m=tuple(pos),
            yaw_deg=yaw,
            pitch_deg=pitch,
            roll_deg=roll,
            end1_m=tuple(a),
            end2_m=tuple(b),
            sag_m=ratio * S,
            diameter_m=diameter,
            kind="lab" if lab else "field",
            configuration=cfg,
            target_phase=int(rng.integers(3)),
            # Phases never clash in 3-D: their spacing exceeds four times
            # the expected sag difference (the image is another matter).
            phase_spacing_m=max(spacing, (0.01 if lab else 0.3) + 4.0 * spread * ratio * S),
            sag_spread=spread,
            neutral=(not lab) and rng.random() < 0.5,
            neutral_drop_m=rng.uniform(1.2, 2.5),
            n_crossing_front=0 if lab else int(rng.random() < 0.15),
            n_crossing_behind=0 if lab else int(rng.random() < 0.3),
            poles=not lab,
            sky=str(
                rng.choice(
                    ["clear", "cumulus", "overcast", "hazy", "dusk"], p=[0.2, 0.3, 0.25, 0.15, 0.1]
                )
            ),
            ground=str(
                rng.choice(
                    ["grass", "paving", "asphalt", "gravel", "rows"], p=[0.35, 0.2, 0.2, 0.1, 0.15]
                )
            ),
            n_buildings=0 if lab else int(rng.integers(0, 4)),
            n_trees=0 if lab else int(rng.integers(0, 5)),
            n_occluders=int((not lab) and rng.random() < 0.2),
            treeline=rng.random() < 0.7,
            polarity=polarity,
            wire_contrast=contrast,
            glint=rng.uniform(0.0, 0.35),
            lsf=lsf,
            lsf_gamma_px=0.5 * fwhm,
            defocus_radius_px=rng.uniform(0.35, 0.55) * fwhm,
            lsf_sigma_px=rng.uniform(0.2, 0.35) * fwhm,
            sharpen_amount=0.0 if rng.random() < 0.3 else rng.uniform(0.2, 1.0),
            sharpen_sigma_px=rng.uniform(0.6, 1.2) * fwhm,
            chromatic_px=0.0 if rng.random() < 0.4 else rng.uniform(0.1, 0.8),
            read_noise=rng.uniform(0.8, 3.0),
            shot_noise=rng.uniform(0.003, 0.03),
            grain_px=0.0 if rng.random() < 0.3 else rng.uniform(0.3, 0.9),
            vignetting=rng.uniform(0.03, 0.25),
            jpeg_quality=int(rng.integers(60, 97)),
            color=bool(rng.random() < 0.85),
            click_sigma_px=float(np.round(rng.uniform(1.0, 4.0) * 2) / 2),
            range_sigma_m=float(math.exp(rng.uniform(math.log(0.002), math.log(0.01))))
            if lab
            else float(math.exp(rng.uniform(math.log(0.02), math.log(0.5)))),
        )
        if not _scene_ok(spec, 0.03):
            continue
        return spec
    raise RuntimeError("family2_spec: no solvable scene in 300 draws (this is a bug).")


def family2_set(
    n: int, seed: int = 0, image_size: tuple[int, int] | None = None
) -> list[Family2Spec]:
    """`n` random second-family specs; spec i depends only on (seed, i), so a
    prefix of a longer set is the shorter set."""
    children = np.random.SeedSequence([int(seed), 0xF2]).spawn(int(n))
    return [family2_spec(np.random.default_rng(c), image_size=image_size) for c in children]
