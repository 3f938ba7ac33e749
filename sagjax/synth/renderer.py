"""The first family's renderer: every conductor as a partial-coverage
profile of its physical width, Gaussian PSF, luminance noise, JPEG; and
`write_scene` (photo, record, truth files)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from .background import _background, _illumination
from .layout import _layout
from .spec import Scene, SceneSpec
from .truth import (
    _Z_NEAR_M,
    EndZoneWire,
    _centreline,
    _inside,
    _levelling_deg,
    _make_cam,
    _spec_catenary,
    _wire_px_width,
)

# ============================================================================
# The wire: partial-coverage profile in a band around the projection.

_N_SEGMENTS = 16  # visibility is judged per 1/16 of the span (support.supportability)
_FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))  # a Gaussian's FWHM / sigma


def _wire_coverage(px: np.ndarray, width_px: np.ndarray, H: int, W: int):
    """Flat pixel indices (k,) and coverage fractions (k,) of a polyline wire.

    Each pixel's coverage is the overlap of the wire's cross-section (a box of
    width w centred on the polyline) with the pixel's unit footprint along the
    local normal, at the pixel's exact distance to the polyline (max over
    segments, so joints are not counted twice). Total ink = w per unit length.
    """
    p0, p1 = px[:-1], px[1:]
    w = 0.5 * (width_px[:-1] + width_px[1:])
    mid = 0.5 * (p0 + p1)
    inside = (mid[:, 0] > -8) & (mid[:, 0] < W + 7) & (mid[:, 1] > -8) & (mid[:, 1] < H + 7)
    p0, p1, w, mid = p0[inside], p1[inside], w[inside], mid[inside]
    if len(p0) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    seg = p1 - p0
    L2 = np.maximum(np.sum(seg**2, 1), 1e-12)
    R = int(math.ceil(0.5 * math.sqrt(L2.max()) + 0.5 * w.max() + 1.0))
    oy, ox = np.mgrid[-R : R + 1, -R : R + 1]
    ox, oy = ox.ravel(), oy.ravel()
    base = np.rint(mid).astype(np.int64)
    chunk = max(1, 2_000_000 // len(ox))
    flats, covs = [], []
    for i in range(0, len(p0), chunk):
        sl = slice(i, i + chunk)
        gx = base[sl, 0:1] + ox[None]
        gy = base[sl, 1:2] + oy[None]
        vx, vy = gx - p0[sl, 0:1], gy - p0[sl, 1:2]
        t = np.clip((vx * seg[sl, 0:1] + vy * seg[sl, 1:2]) / L2[sl, None], 0.0, 1.0)
        d = np.hypot(vx - t * seg[sl, 0:1], vy - t * seg[sl, 1:2])
        hw = 0.5 * w[sl, None]
        cov = np.minimum(d + hw, 0.5) - np.maximum(d - hw, -0.5)
        keep = (cov > 0) & (gx >= 0) & (gx < W) & (gy >= 0) & (gy < H)
        flats.append((gy * W + gx)[keep])
        covs.append(cov[keep])
    flat = np.concatenate(flats)
    cov = np.concatenate(covs)
    uniq, inv = np.unique(flat, return_inverse=True)
    out = np.zeros(len(uniq))
    np.maximum.at(out, inv, cov)
    return uniq, np.minimum(out, 1.0)


def _composite_wire(canvas, flat, cov, level, occ_masks) -> None:
    """canvas[pixel] <- B + a (level - B), a = coverage x (1 - occluder alpha)."""
    H, W = canvas.shape[:2]
    ys, xs = np.divmod(flat, W)
    a = cov.astype(np.float32)
    for m in occ_masks:
        a *= 1.0 - m[ys, xs].astype(np.float32) / 255.0
    B = canvas[ys, xs]
    canvas[ys, xs] = B + a[:, None] * (np.asarray(level, np.float32)[None, :] - B)


# ============================================================================
# render


def render(spec: SceneSpec, seed: int = 0) -> Scene:
    """Render `spec` to a JPEG-degraded photo with its record and exact truth.

    Pipeline: background (sky/ground/hills or lab, clutter drawn far to near,
    anti-aliased) -> smooth illumination -> every conductor as a partial-
    coverage profile of width diameter x focal / depth in a band around its
    dense projection (occluders in front cut it) -> PSF blur -> luminance
    noise -> 8-bit -> JPEG encode/decode.

    `record` (JSON-ready, exact, no noise): image (None until `write_scene`),
    camera, ends_px (end 1 = image-left), ranges_m (camera centre to the
    attachment points), click_sigma_px, range_sigma_m, roll_deg, pitch_deg.

    `truth` (JSON-ready): sag_m, span_m (horizontal), height_difference_m
    (end 2 minus end 1), catenary_c_m, sag_ratio, ends_world_m, ends_px,
    ranges_m, sag_point_world_m/_px, lowest_point_height_m, centreline_px
    (n, 2; the exact projection at <= 0.5 px spacing, in-image points only),
    centreline_s_m (horizontal distance from end 1 of each point),
    wire_fully_in_frame, centreline_occluded (n,), occluded_fraction,
    wire_width_px [min, max], wire_gray and background_gray_median (luma),
    roll_deg, pitch_deg, camera_pose {position_m, yaw_deg, pitch_deg,
    roll_deg, R_world_to_cam}, image_shape, clutter_conductors (list of
    {kind: neighbour|neutral|crossing, sag_m, catenary_c_m, ends_world_m,
    centreline_px}), seed, family (1), lsf_fwhm_px (the Gaussian PSF's FWHM),
    noise_std_gray, segment_contrast_gray (|wire - background| luma per 1/16
    of the span where the wire is not hidden).

    Deterministic for a given (spec, seed): clutter geometry, textures and
    sensor noise come from three independent streams of `seed` (the measured
    conductor does not depend on the seed at all). Raises ValueError if an
    attachment point is behind the camera or outside the image.
    """
    seed = int(seed)
    ss = np.random.SeedSequence([seed, 0x5A6])
    rng_geo, rng_tex, rng_noise = (np.random.default_rng(s) for s in ss.spawn(3))
    cam = _make_cam(spec)
    W, H = cam.width, cam.height

    # Ends in image order: end 1 = smaller x.
    e = np.array([spec.end1_m, spec.end2_m])
    ec = cam.to_cam(e)
    if np.any(ec[:, 2] <= _Z_NEAR_M):
        raise ValueError("An attachment point is behind the camera: check yaw_deg/position_m.")
    epx = cam.project_cam(ec)
    zones = spec.end_zone_m
    if epx[0, 0] > epx[1, 0]:
        e, epx = e[::-1].copy(), epx[::-1].copy()
        zones = zones[::-1]
    for k in range(2):
        x, y = epx[k]
        if not (0 <= x <= W - 1 and 0 <= y <= H - 1):
            raise ValueError(
                f"End {k + 1} projects outside the image at ({x:.1f}, {y:.1f}) px "
                f"(image {W} x {H}); turn the camera (yaw/pitch) or step back."
            )
    main = _spec_catenary(spec, e[0], e[1])
    runs = _centreline(cam, main, clip=True)
    s_main = np.concatenate([s for s, _ in runs])
    px_main = np.concatenate([px for _, px in runs])
    in_img = _inside(px_main, W, H)
    fully_in_frame = len(runs) == 1 and bool(in_img.all())
    s_main, px_main = s_main[in_img], px_main[in_img]
    widths = _wire_px_width(cam, main, s_main, spec.diameter_m)
    # The painted conductor: the catenary, or off it in the end zones.
    painted_runs = runs
    if spec.end_zone_rise_m != 0 and any(z > 0 for z in zones):
        painted_runs = _centreline(cam, EndZoneWire(main, zones, spec.end_zone_rise_m), clip=True)

    lay = _layout(spec, cam, main, rng_geo)
    img_u8, masks = _background(spec, cam, lay, rng_tex)

    # Float canvas with smooth illumination (vignetting, lighting falloff).
    canvas = np.multiply(img_u8, _illumination(rng_tex, H, W)[..., None], dtype=np.float32)
    del img_u8

    # Wire radiance: fixed, set against the median background along the main
    # wire (so it genuinely loses contrast where it crosses darker clutter).
    ci = np.clip(np.rint(px_main).astype(np.int64), [0, 0], [W - 1, H - 1])
    bg_along = canvas[ci[:, 1], ci[:, 0]]
    ref = np.median(bg_along, axis=0)
    gray_ref = float(ref @ np.array([0.114, 0.587, 0.299]))  # luma, as cv2's BGR2GRAY
    sgn = -1.0 if spec.polarity == "dark" else 1.0
    wire_gray = float(np.clip(gray_ref + sgn * spec.wire_contrast, 2.0, 253.0))
    level = np.full(3, wire_gray, np.float32)

    clutter_truth = []
    # Far wires first so nearer ones are painted over them.
    order = sorted(
        lay.wires,
        key=lambda wr: -float(np.linalg.norm(np.mean([wr.cat.end_a_m, wr.cat.end_b_m], 0) - cam.C)),
    )
    for wire in order:
        wruns = painted_runs if wire.kind == "main" else _centreline(cam, wire.cat, clip=True)
        lvl = level + wire.haze * (ref.astype(np.float32) - level)
        occ = [masks[k] for k in wire.occluded_by if k in masks]
        for s, px in wruns:
            wpx = _wire_px_width(cam, wire.cat, s, wire.diameter_m)
            flat, cov = _wire_coverage(px, wpx, H, W)
            _composite_wire(canvas, flat, cov, lvl, occ)
        if wire.kind != "main":
            vis = [px[_inside(px, W, H)] for _, px in wruns]
            vis = [v for v in vis if len(v)]
            clutter_truth.append(
                {
                    "kind": wire.kind,
                    "sag_m": wire.cat.sag_m,
                    "catenary_c_m": wire.cat.c_m,
                    "ends_world_m": [list(wire.cat.end_a_m), list(wire.cat.end_b_m)],
                    "centreline_px": (np.concatenate(vis) if vis else np.zeros((0, 2))).tolist(),
                }
            )

    occluded = np.zeros(len(px_main), bool)
    if "front" in masks:
        occluded = masks["front"][ci[:, 1], ci[:, 0]] > 127
    del masks
    # |wire - background| (luma) per 1/16 of the span, where the wire is not
    # hidden: the truth `support.supportability` judges visibility by.
    bg_luma = bg_along @ np.array([0.114, 0.587, 0.299], np.float32)
    seg = np.minimum((s_main / main.span_m * _N_SEGMENTS).astype(int), _N_SEGMENTS - 1)
    seg_contrast = []
    for k in range(_N_SEGMENTS):
        sel = (seg == k) & ~occluded
        seg_contrast.append(
            float(np.median(np.abs(wire_gray - bg_luma[sel]))) if sel.any() else 0.0
        )

    image, jpeg = _sensor(canvas, spec, rng_noise)
    del canvas

    # Truth and record.
    ranges = np.linalg.norm(e - cam.C, axis=1)
    roll, pitch = _levelling_deg(cam.R)
    s_sag = main.s_sag_m
    p_sag = main.points_m(np.array([s_sag]))[0]
    s_low = float(np.clip(main.s0_m, 0.0, main.span_m))
    camera = dict(spec.camera)
    record = {
        "image": None,
        "camera": camera,
        "ends_px": epx.tolist(),
        "ranges_m": ranges.tolist(),
        "click_sigma_px": float(spec.click_sigma_px),
        "range_sigma_m": float(spec.range_sigma_m),
        "roll_deg": roll,
        "pitch_deg": pitch,
    }
    truth = {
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
        "occluded_fraction": float(occluded.mean()),
        "wire_width_px": [float(widths.min()), float(widths.max())],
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
        "family": 1,
        "lsf_fwhm_px": _FWHM_PER_SIGMA * float(spec.psf_sigma_px),
        "noise_std_gray": float(spec.noise_std),
        "segment_contrast_gray": seg_contrast,
    }
    if painted_runs is not runs:
        truth["wire_centreline_px"] = np.concatenate([px for _, px in painted_runs]).tolist()
    return Scene(image=image, jpeg_bytes=jpeg, record=record, truth=truth, spec=spec, seed=seed)


def _sensor(
    canvas: np.ndarray, spec: SceneSpec, rng: np.random.Generator
) -> tuple[np.ndarray, bytes]:
    """PSF blur, sensor noise, 8-bit quantisation, JPEG round trip."""
    if not spec.color:
        canvas = cv2.cvtColor(canvas, cv2.COLOR_BGR2GRAY)
    if spec.psf_sigma_px > 0:
        canvas = cv2.GaussianBlur(canvas, (0, 0), float(spec.psf_sigma_px), dst=canvas)
    H, W = canvas.shape[:2]
    if spec.noise_std > 0:
        # Luminance noise, shared by the channels (what a phone's pipeline
        # leaves after chroma denoising); one draw per pixel keeps 25 MP fast.
        noise = rng.standard_normal((H, W), dtype=np.float32)
        noise *= np.float32(spec.noise_std)
        canvas += noise[..., None] if canvas.ndim == 3 else noise
        del noise
    np.clip(canvas, 0, 255, out=canvas)
    np.rint(canvas, out=canvas)
    img8 = canvas.astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img8, [cv2.IMWRITE_JPEG_QUALITY, int(spec.jpeg_quality)])
    if not ok:
        raise RuntimeError("OpenCV failed to encode the JPEG.")
    del img8
    jpeg = buf.tobytes()
    image = cv2.imdecode(buf, cv2.IMREAD_COLOR if spec.color else cv2.IMREAD_GRAYSCALE)
    return image, jpeg


# ============================================================================
# Files.


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def write_scene(scene: Scene, folder: str | Path, name: str, *, overwrite: bool = False) -> Path:
    """Write `<name>.jpg` (the encoded bytes, verbatim: no second compression),
    `<name>.json` (the record; its "image" is the file name, relative to the
    record's folder) and `<name>.truth.json`. Returns the record's path.

    Raises FileExistsError, naming the files, if any exists and not `overwrite`.
    """
    folder = Path(folder)
    if not name or "/" in name or "\\" in name:
        raise ValueError(f"name must be a plain file stem, got {name!r}.")
    paths = [folder / f"{name}.jpg", folder / f"{name}.json", folder / f"{name}.truth.json"]
    existing = [str(p) for p in paths if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(
            f"{', '.join(existing)} already exist(s); pass overwrite=True to replace."
        )
    folder.mkdir(parents=True, exist_ok=True)
    record = dict(scene.record, image=paths[0].name)
    paths[0].write_bytes(scene.jpeg_bytes)
    paths[1].write_text(
        json.dumps(record, indent=1, default=_json_default) + "\n", encoding="utf-8"
    )
    truth = dict(scene.truth, record=paths[1].name)
    paths[2].write_text(json.dumps(truth, default=_json_default) + "\n", encoding="utf-8")
    return paths[1]
