"""Broad synthetic set: curve accuracy, sag accuracy and refusals (issue 3).

Claims checked, on `synth.broad_set(n, seed)` (spans 20-150 m and lab scale,
sag/span 1-20 %, varied viewpoints, faint sub-pixel wires, clutter, horizon
and roof lines, crossarms, neighbouring phases, neutral cable, crossing lines):

1. the fitted curve (`m.curve_px`) lies within 1 px RMS of the true
   centreline in >= 95 % of all scenes (a refused scene counts as a miss);
2. median |sag error| <= 0.2 % (reported over "ok" scenes and over every
   scene that has a candidate sag);
3. no confident wrong answers: <= 1 % of scenes say "ok" with a curve more
   than 1 px RMS off;
4. step edges (horizon, roofs, table edges) never capture the fit.

Inputs are exact (the record as rendered, clicks on the true ends), the photo
is decoded from the rendered JPEG exactly like a user's file, and both
`method="refine"` (catenary, uncertainty "none") and `method="paper"` run on
the same scenes. Scene i is rendered with seed `RENDER_SEED_STRIDE * seed + i`.

Curve RMS: point-to-segment distance of every fitted-curve point to the true
centreline polyline, RMS over the whole fitted curve ("full"); the "trimmed"
variant drops the first and last 2 % of the fitted curve's arc length, where
insulators and crossarms sit.

Every failure (claim-1 miss or claim-3 confident wrong answer of the refine
method) gets a picture in results/broad_set_failures/<index>.png and an
automatic diagnosis: which clutter conductor the fitted curve follows, whether
it sits on a step edge (one-sided intensity change across the curve rather
than a ridge), whether the deviation is at an occluded part of the wire or
only near the ends.

Run: `python benchmarks/broad_set.py [--n 120] [--seed 0] [--quick]` (about
12-25 min for 120 scenes on 2 busy cores; `--quick` = 12 scenes and overwrites
the same result files). `--only 5,48` reruns single scenes (prints, writes their
pictures, leaves the result files alone); `--report-only` rebuilds the markdown
from the stored JSON, e.g. after adding notes to REVIEWED from looking at the
pictures (notes are tied to the sagjax sources hash in REVIEW_LIBRARY).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import traceback
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, map_scenes, write_results  # noqa: E402

from sagjax import measure, synth  # noqa: E402

NAME = "broad_set"
FAIL_DIR = RESULTS / "broad_set_failures"
RENDER_SEED_STRIDE = 100_003  # scene i of set `seed` renders with seed stride*seed + i
RMS_OK_PX = 1.0  # claim 1 / claim 3 threshold
SAG_MEDIAN_MAX_PCT = 0.2  # claim 2
HIT_RATE_MIN = 0.95  # claim 1
CONFIDENT_WRONG_MAX = 0.01  # claim 3
TRIM_FRAC = 0.02  # arc-length share dropped at each end for the "trimmed" RMS
CAPTURE_PX = 1.5  # a fitted point this close to a clutter wire "follows" it
MAX_SEG_PX = 5.0  # polyline segments longer than this join separate runs: skip them
PNG_MAX_BYTES = 300_000
# A fitted curve 'sits on a step edge' when the one-sided step across it is this
# many times its ridge contrast and at least this many gray levels (sky
# gradients and grass texture stay below; horizons and roofs are far above).
EDGE_STEP_RATIO = 3.0
EDGE_STEP_MIN_GRAY = 12.0
EDGE_SHARE_MIN = 0.3  # share of the off-truth part on an edge that counts as capture
PANEL_W_PX = 1100  # width of the overview panel of a failure picture
ZOOM_HALF_PX = 40  # native half-size of the zoom window at the largest deviation
ZOOM_FACTOR = 3
# Other conductors in the pictures: neighbour phases blue, neutral magenta, crossing lines cyan.
CLUTTER_BGR = {"neighbour": (255, 80, 0), "neutral": (255, 0, 255), "crossing": (255, 255, 0)}

# Visual review of failure pictures, keyed by (set seed, scene index). Each
# note was written by a person looking at the picture of the run with the
# sagjax sources REVIEW_LIBRARY (results did not change between two runs on
# sources bdacb7d4... and 21d2720c...). It is shown only if that scene still
# fails, and flagged as possibly stale when the sources differ.
REVIEW_LIBRARY = "21d2720c247ce5a8"
# Scenes whose (refused) candidate ran along a horizon band or a roof edge.
REVIEW_EDGE_SCENES = {6, 20, 29, 76, 82, 116}
REVIEWED: dict[tuple[int, int], str] = {
    (0, 2): "Wire visible only as a faint line; two neighbour phases within 3-4 px. The fit runs "
    "1-4 px below the truth, pulled onto the roof of the small house at mid-span.",
    (0, 5): "True wire (0.17 px) invisible; candidate is a much flatter curve through open sky "
    "above the tree. Correct refusal; the paper's grid was closer (2.2 px) and said ok.",
    (0, 6): "True wire (0.2 px, a neighbour phase on top of it) invisible; candidate runs inside "
    "the dark horizon band (road/hedge strip) over the middle third. Correct refusal.",
    (0, 15): "Sky scene, wire 0.22 px barely visible; candidate sags 30 px too deep into the tree "
    "crown at mid-span. Correct refusal (the paper raised IndexError here).",
    (0, 17): "Wire 0.09 px, invisible; candidate sags 200 px into the ground bands below the "
    "horizon. Correct refusal.",
    (0, 20): "Wire barely visible between two neighbours; candidate runs along the dark band "
    "under the horizon. Correct refusal.",
    (0, 25): "Correct over most of the span; near the left crossarm the fit bends 2-3 px onto "
    "the crossarm / neighbour insulator. Refused (support 0.56).",
    (0, 29): "Candidate runs just under the dark horizon band (the step between band and ground) "
    "over the middle of the span; wire hidden among three neighbours. Correct refusal.",
    (0, 33): "Correct curve (0.45 px) but +0.8 % sag; refused at support 0.50: neighbours and the "
    "neutral on the same crossarms crowd the station profiles.",
    (0, 39): "Wire 0.15 px invisible in the sky; candidate is a flatter curve on cloud texture. "
    "Correct refusal.",
    (0, 40): "CONFIDENT WRONG: a neighbour phase runs 2.4 px above the wire over the whole span; "
    "the fit lies between the two (merged ridge), status ok with support 0.75, sag -0.8 %.",
    (0, 41): "Fit 1-2 px below the truth, towards a neighbour 3 px away, where the wire crosses "
    "the dark hill; refused (support 0.44).",
    (0, 45): "Wire 0.12 px invisible; candidate is a flat curve through the sky. Correct refusal.",
    (0, 46): "Correct curve (0.17 px, a clear 1.7 px wire); refused at support 0.56 because the "
    "wire loses its contrast where it crosses the big tree crowns.",
    (0, 47): "CONFIDENT WRONG (borderline, 1.04 px): a neighbour 2 px from the wire; fit between "
    "them, status ok with support 0.88, sag +0.6 %.",
    (0, 48): "CONFIDENT WRONG: neighbour 3 px from the wire; fit 1.4 px off towards it, left end "
    "slid 2 px; status ok with support 0.75, sag -1.4 %. The paper method hit 0.19 px here.",
    (0, 51): "Fit 2-4 px above the truth where the wire crosses the tree crown at mid-span "
    "(neighbour 9 px below). Refused no_evidence (support 0.12).",
    (0, 55): "Correct curve (0.20 px); refused ambiguous (rival 0.99): a neighbour leaves the "
    "same crossarm and diverges at mid-span, a genuine second curve through the same ends.",
    (0, 58): "CONFIDENT WRONG: neighbour 2.1 px above the wire over the whole span; fit between "
    "the two, status ok with support 0.62, sag -1.7 %.",
    (0, 60): "Fit 3 px above the truth, between it and a neighbour 3 px away, where the wires "
    "cross the roof at mid-span; the true curve scores 2x higher (search miss).",
    (0, 65): "Correct curve (0.90 px) but sag -1.6 %; refused ambiguous (rival 0.84): "
    "neighbours at +-2 to 5 px all give clear ridges.",
    (0, 69): "Correct curve (0.04 px, sag +0.02 %), no other conductor; refused at support 0.38 "
    "because the 0.3 px wire is faint (ridge about half the noise sigma per pixel).",
    (0, 76): "Wire invisible; candidate sags into the ground under the horizon band. Correct "
    "refusal.",
    (0, 81): "Fit 1-2 px below the truth, towards a neighbour 3 px away, on a faint sky wire; "
    "refused (support 0.50).",
    (0, 82): "Wire 0.10 px invisible; candidate sags to just above the dark ground band. Correct "
    "refusal.",
    (0, 85): "Fit 3 px below the truth, between the wire and a neighbour 6 px away, through the "
    "tree crowns; the true curve scores 1.5x higher (search miss). The paper hit 0.18 px.",
    (0, 88): "Fit 2 px above the truth onto a neighbour 2.6 px away; refused no_evidence.",
    (0, 89): "Fit 1-2 px off among three neighbours and the neutral on a faint sky wire; "
    "refused (rival 0.95).",
    (0, 91): "Fit leaves the truth at the left crossarm and runs 1-2 px above it; refused "
    "(support 0.44).",
    (0, 93): "Wire hidden among three neighbours, faint; candidate is nearly the straight chord "
    "(sag -97 %). Correct refusal.",
    (0, 106): "Correct curve (0.46 px) yet sag +2.4 %; refused at support 0.31 (faint wire, "
    "neighbour 7 px away).",
    (0, 107): "Correct curve (0.23 px) on a faint 0.16 px wire; refused no_evidence at support "
    "0.19.",
    (0, 108): "CONFIDENT WRONG: neighbour 1.9 px from the wire; fit follows it, worst near the "
    "right insulator; status ok, support 0.62, sag +0.4 %.",
    (0, 116): "Wire 0.17 px faint; candidate sags towards the roof edge of the right-hand "
    "building. Correct refusal.",
}


# ----------------------------------------------------------------------------
# Geometry.


def polyline_distance_px(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point to the polyline `poly` (point-to-segment).

    The polyline is dense (<= 0.5 px spacing), so the nearest segment is one
    of those next to the few nearest vertices; segments longer than
    MAX_SEG_PX join separate visible runs and are not part of the wire.
    """
    points = np.asarray(points, float)
    poly = np.asarray(poly, float)
    if len(poly) == 0 or len(points) == 0:
        return np.full(len(points), np.inf)
    if len(poly) == 1:
        return np.linalg.norm(points - poly[0], axis=1)
    k = min(4, len(poly))  # >= 2 here, so query returns (n, k) arrays
    d_vert, idx = cKDTree(poly).query(points, k=k)
    best = d_vert.min(axis=1)
    a_all, b_all = poly[:-1], poly[1:]
    seg_ok = np.linalg.norm(b_all - a_all, axis=1) <= MAX_SEG_PX
    for j in range(k):
        for s in (idx[:, j] - 1, idx[:, j]):
            valid = (s >= 0) & (s < len(poly) - 1)
            s = np.clip(s, 0, len(poly) - 2)
            valid &= seg_ok[s]
            a, b = a_all[s], b_all[s]
            ab = b - a
            t = np.clip(np.sum((points - a) * ab, 1) / np.maximum(np.sum(ab * ab, 1), 1e-12), 0, 1)
            d = np.linalg.norm(points - (a + t[:, None] * ab), axis=1)
            best = np.where(valid, np.minimum(best, d), best)
    return best


def arc_fraction(curve: np.ndarray) -> np.ndarray:
    """Cumulative arc length of each curve point as a fraction of the total."""
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return s / max(s[-1], 1e-12)


def curve_rms(curve: np.ndarray, truth_px: np.ndarray) -> dict:
    """Full and end-trimmed RMS distance of a fitted curve to the truth."""
    curve = np.asarray(curve, float)
    curve = curve[np.all(np.isfinite(curve), axis=1)]
    if len(curve) < 2:
        return {"rms_px": math.inf, "rms_trimmed_px": math.inf, "max_px": math.inf, "d": None}
    d = polyline_distance_px(curve, truth_px)
    f = arc_fraction(curve)
    mid = (f >= TRIM_FRAC) & (f <= 1 - TRIM_FRAC)
    return {
        "rms_px": float(np.sqrt(np.mean(d**2))),
        "rms_trimmed_px": float(np.sqrt(np.mean(d[mid] ** 2))),
        "max_px": float(d.max()),
        "d": d,
    }


def sample_gray(gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples of the image at sub-pixel points (x, y)."""
    m = np.ascontiguousarray(pts[:, 0], np.float32)[None]
    n = np.ascontiguousarray(pts[:, 1], np.float32)[None]
    return cv2.remap(gray, m, n, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]


def edge_vs_ridge(gray: np.ndarray, curve: np.ndarray, offset_px: float = 3.0) -> dict:
    """One-sided step |I(+d) - I(-d)| and ridge |I(0) - mean(I(+-d))| across a
    curve, on a lightly smoothed image: a wire is a ridge (both sides alike),
    a horizon or roof line a step. Returns medians and the share of samples
    that look like a step edge (EDGE_STEP_RATIO, EDGE_STEP_MIN_GRAY)."""
    if len(curve) < 3:
        return {"step": math.nan, "ridge": math.nan, "edge_share": 0.0}
    idx = np.unique(np.linspace(0, len(curve) - 1, min(400, len(curve))).round().astype(int))
    p = curve[idx]
    tang = np.gradient(curve, axis=0)[idx]
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-12)
    nrm = np.stack([-tang[:, 1], tang[:, 0]], 1)
    g = cv2.GaussianBlur(gray, (0, 0), 0.8)
    c = sample_gray(g, p)
    lo, hi = sample_gray(g, p - offset_px * nrm), sample_gray(g, p + offset_px * nrm)
    step, ridge = np.abs(hi - lo), np.abs(c - 0.5 * (lo + hi))
    edge = (step > EDGE_STEP_RATIO * ridge) & (step > EDGE_STEP_MIN_GRAY)
    return {
        "step": float(np.median(step)),
        "ridge": float(np.median(ridge)),
        "edge_share": float(edge.mean()),
    }


# ----------------------------------------------------------------------------
# One scene.


def fitness_truth_over_fit(gray: np.ndarray, truth_px: np.ndarray, curve_px: np.ndarray):
    """The library's own fitness (`_refine.curve_fitness` on a ridge map at its
    station scale, computed densely on a crop around both curves) of the true
    centreline over that of the fitted curve. Above 1 the truth scored higher
    and the search never reached it; below 1 the fitness itself prefers the
    wrong curve. Uses private helpers, so None if they change."""
    try:
        import jax.numpy as jnp

        from sagjax import _evidence as ev
        from sagjax import _refine as rf

        both = np.concatenate([truth_px, curve_px])
        both = both[np.all(np.isfinite(both), axis=1)]
        H, W = gray.shape
        x0, y0 = np.maximum(np.floor(both.min(0)).astype(int) - 20, 0)
        x1, y1 = np.minimum(np.ceil(both.max(0)).astype(int) + 21, [W, H])
        resp = ev.ridge_response(gray[y0:y1, x0:x1], rf.STATION_SIGMA_PX)
        maps = rf.dense_maps(resp, 1.0)
        off = np.array([x0, y0], float)
        jt = float(rf.curve_fitness(maps, jnp.asarray(truth_px - off)))
        jf = float(rf.curve_fitness(maps, jnp.asarray(curve_px - off)))
        return jt / jf if jf > 0 else None
    except Exception:  # private API moved: leave the diagnostic out
        return None


def visibility(truth: dict, gray: np.ndarray, noise_std: float) -> dict:
    """How visible the true wire is in the photo and how close the nearest
    other conductor runs to it (median over the true centreline: within the
    +-8 px station profile it competes for the ridge peak)."""
    tp = np.asarray(truth["centreline_px"], float)
    er = edge_vs_ridge(gray, tp)
    near = []
    for c in truth["clutter_conductors"]:
        cp = np.asarray(c["centreline_px"], float).reshape(-1, 2)
        if len(cp) >= 2:
            near.append((float(np.median(polyline_distance_px(tp, cp))), c["kind"]))
    near.sort()
    return {
        "true_ridge_gray": er["ridge"],
        "true_ridge_over_noise": er["ridge"] / max(noise_std, 1e-6),
        "true_step_gray": er["step"],
        "nearest_conductor": {"kind": near[0][1], "median_px": near[0][0]} if near else None,
    }


def spec_summary(spec: synth.SceneSpec, truth: dict) -> dict:
    """What kind of scene this is (the categories of the breakdown)."""
    w = truth["wire_width_px"]
    return {
        "span_m": truth["span_m"],
        "sag_m": truth["sag_m"],
        "sag_ratio": truth["sag_ratio"],
        "height_difference_m": truth["height_difference_m"],
        "image_px": [spec.camera["width"], spec.camera["height"]],
        "megapixels": spec.camera["width"] * spec.camera["height"] / 1e6,
        "distortion": bool(any(abs(x) > 0 for x in spec.camera["dist"])),
        "background": spec.background,
        "polarity": spec.polarity,
        "n_trees": spec.n_trees,
        "n_buildings": spec.n_buildings,
        "poles": spec.poles,
        "n_neighbour_phases": spec.n_neighbour_phases,
        "neutral_cable": spec.neutral_cable,
        "n_crossing_lines": spec.n_crossing_lines,
        "n_occluders": spec.n_occluders,
        "occluded_fraction": truth["occluded_fraction"],
        "wire_width_px": w,
        "wire_width_mid_px": 0.5 * (w[0] + w[1]),
        "wire_contrast_spec": spec.wire_contrast,
        "wire_contrast_gray": abs(truth["background_gray_median"] - truth["wire_gray"]),
        "psf_sigma_px": spec.psf_sigma_px,
        "noise_std": spec.noise_std,
        "jpeg_quality": spec.jpeg_quality,
        "roll_deg": truth["roll_deg"],
        "pitch_deg": truth["pitch_deg"],
    }


def method_row(m, truth: dict, truth_px: np.ndarray) -> dict:
    """Status, sag error and curve distance of one measurement."""
    dg = m.diagnostics
    cand = dg.get("candidate_sag_m")
    cand = None if cand is None or not np.isfinite(cand) else float(cand)
    # The error of the number a user gets: an ok answer's reported sag
    # (`Measurement.sag_m`, after the joint refit of the points, ranges and
    # camera in `_uncertainty`, which can move it by a few tenths of a per
    # cent from the image fit's); a refused one's candidate.
    reported = cand if m.sag_m is None else float(m.sag_m)
    err = None if reported is None else 100.0 * (reported / truth["sag_m"] - 1.0)
    rms = curve_rms(m.curve_px, truth_px)
    return {
        **grid_at_truth(dg.get("profile"), truth["sag_ratio"]),
        "status": m.status,
        "message": m.message,
        "sag_m": m.sag_m,
        "candidate_sag_m": cand,
        "sag_error_pct": err,
        "candidate_error_pct": None if cand is None else 100.0 * (cand / truth["sag_m"] - 1.0),
        "curve_rms_px": rms["rms_px"],
        "curve_rms_trimmed_px": rms["rms_trimmed_px"],
        "curve_max_px": rms["max_px"],
        "support_fraction": dg.get("support_fraction"),
        "rival_share": dg.get("rival_share"),
        "wire_residual_rms_px": dg.get("wire_residual_rms_px"),
        "prominence_sigmas": dg.get("prominence_sigmas"),
        "end_shift_px": dg.get("end_shift_px"),
        "time_s": dg.get("timings_s", {}).get("total"),
        "timings_s": dict(dg.get("timings_s", {})),
        "_d": rms["d"],
    }


def grid_at_truth(profile, true_ratio: float) -> dict:
    """The method's own grid fitness at the true sag/span against its best:
    below 1 the fitness itself prefers another curve (clutter wins), at or
    above 1 the truth was there to be found (a search or refinement miss)."""
    if not profile or "fitness" not in profile:
        return {"grid_true_over_best": None, "grid_best_ratio": None}
    r = np.asarray(profile["sag_ratio"], float)
    J = np.asarray(profile["fitness"], float)
    ok = np.isfinite(J)
    if not ok.any():
        return {"grid_true_over_best": None, "grid_best_ratio": None}
    r, J = r[ok], J[ok]
    best = float(J.max())
    jt = float(np.interp(true_ratio, r, J))
    return {
        "grid_true_over_best": jt / best if best > 0 else None,
        "grid_best_ratio": float(r[int(np.argmax(J))]),
    }


def error_row(exc: BaseException) -> dict:
    """A scene the library raised on: counts as refused."""
    return {
        "grid_true_over_best": None,
        "grid_best_ratio": None,
        "status": "exception",
        "message": f"{type(exc).__name__}: {exc}",
        "sag_m": None,
        "candidate_sag_m": None,
        "sag_error_pct": None,
        "curve_rms_px": math.inf,
        "curve_rms_trimmed_px": math.inf,
        "curve_max_px": math.inf,
        "support_fraction": None,
        "rival_share": None,
        "wire_residual_rms_px": None,
        "prominence_sigmas": None,
        "end_shift_px": None,
        "time_s": None,
        "timings_s": {},
        "_d": None,
    }


def run_method(record, gray, truth, truth_px, method):
    try:
        m = measure(record, method=method, uncertainty="none", image=gray)
        return m, method_row(m, truth, truth_px)
    except Exception as exc:  # a crash is a refusal here, and is reported
        traceback.print_exc()
        return None, error_row(exc)


def diagnose(m, row: dict, truth: dict, gray: np.ndarray, noise_std: float, vis: dict) -> dict:
    """Automatic account of a failure: what the fitted curve follows."""
    out: dict = {}
    if m is None or row["_d"] is None:
        out["text"] = f"library raised: {row['message']}"
        return out
    curve = np.asarray(m.curve_px, float)
    d = row["_d"]
    f = arc_fraction(curve)
    off = d > RMS_OK_PX
    out["off_share"] = float(off.mean())
    out["off_near_ends_only"] = bool(off.any() and np.all((f[off] < 0.1) | (f[off] > 0.9)))
    i_max = int(np.argmax(d))
    out["max_dev_at_arc"] = float(f[i_max])
    # Which clutter conductor does the curve follow (share of points within
    # CAPTURE_PX), where it leaves the true wire?
    follows = []
    for c in truth["clutter_conductors"]:
        cp = np.asarray(c["centreline_px"], float).reshape(-1, 2)
        if len(cp) < 2:
            continue
        dc = polyline_distance_px(curve, cp)
        share_off = float(np.mean(dc[off] < CAPTURE_PX)) if off.any() else 0.0
        follows.append((share_off, c["kind"], float(np.mean(dc < CAPTURE_PX))))
    follows.sort(reverse=True)
    out["follows"] = [
        {"kind": k, "share_of_off_part": s, "share_of_curve": a} for s, k, a in follows
    ]
    # Occlusion where the curve is off.
    occ = np.asarray(truth["centreline_occluded"], bool)
    tp = np.asarray(truth["centreline_px"], float)
    if off.any() and occ.any():
        _, j = cKDTree(tp).query(curve[off])
        out["off_part_occluded_share"] = float(occ[j].mean())
    else:
        out["off_part_occluded_share"] = 0.0
    er_fit = edge_vs_ridge(gray, curve[off] if off.sum() >= 3 else curve)
    er_true = edge_vs_ridge(gray, tp)
    out["fit_step"], out["fit_ridge"] = er_fit["step"], er_fit["ridge"]
    out["fit_edge_share"] = er_fit["edge_share"]
    out["true_step"], out["true_ridge"] = er_true["step"], er_true["ridge"]
    out["edge_capture"] = bool(
        off.mean() > 0.2
        and er_fit["edge_share"] >= EDGE_SHARE_MIN
        and (not follows or follows[0][0] < 0.5)
    )
    out["nearest_conductor"] = vis["nearest_conductor"]
    out["grid_true_over_best"] = row.get("grid_true_over_best")
    fr = fitness_truth_over_fit(gray, tp, curve) if row["curve_rms_px"] > RMS_OK_PX else None
    out["fitness_truth_over_fit"] = fr
    # One line.
    parts = []
    if m.status != "ok" and row["curve_rms_px"] <= RMS_OK_PX:
        parts.append(f"correct curve (RMS {row['curve_rms_px']:.2f} px) but refused ({m.status})")
    elif m.status != "ok":
        parts.append(f"refused ({m.status})")
    else:
        parts.append("ok but wrong")
    if row["curve_rms_px"] <= RMS_OK_PX:
        pass
    elif follows and follows[0][0] >= 0.5:
        parts.append(
            f"curve follows the {follows[0][1]} over {100 * follows[0][0]:.0f} % of its off-truth part"
        )
    elif out["edge_capture"]:
        parts.append(
            f"curve sits on a step edge over {100 * er_fit['edge_share']:.0f} % of its off-truth "
            f"part (median step {er_fit['step']:.0f} vs ridge {er_fit['ridge']:.0f} gray)"
        )
    elif out["off_near_ends_only"]:
        parts.append("off only within 10 % of the ends (end slip / insulator)")
    elif out["off_part_occluded_share"] > 0.5:
        parts.append(
            f"off where the wire is occluded ({100 * out['off_part_occluded_share']:.0f} %)"
        )
    elif off.mean() < 0.05:
        parts.append(f"small local deviation ({100 * off.mean():.0f} % of the curve > 1 px)")
    else:
        parts.append(
            f"{100 * off.mean():.0f} % of the curve > 1 px off (max {d.max():.0f} px), following no "
            f"clutter wire; {100 * er_fit['edge_share']:.0f} % of that part on a step edge"
        )
    if fr is not None:
        parts.append(
            f"library fitness of the true curve = {fr:.2f} x the fitted one's"
            + (" (the fitness prefers the wrong curve)" if fr < 1 else " (the search missed it)")
        )
    nc = out["nearest_conductor"]
    parts.append(
        f"support {_fmt(row['support_fraction'], '.2f')}, rival {_fmt(row['rival_share'], '.2f')}; "
        f"true wire: ridge {er_true['ridge']:.1f} gray (noise {noise_std:.1f}), width "
        f"{truth['wire_width_px'][0]:.2f}-{truth['wire_width_px'][1]:.2f} px"
        + (f", nearest other conductor: {nc['kind']} at {nc['median_px']:.1f} px" if nc else "")
    )
    out["text"] = "; ".join(parts)
    return out


# ----------------------------------------------------------------------------
# Failure pictures.


def _draw_poly(img, pts, color, thick, scale, off_xy, shift=4):
    """Anti-aliased polyline of image points mapped by (p - off) * scale."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    if len(pts) < 2:
        return
    q = (pts - off_xy) * scale
    # Split at jumps between separate runs.
    jumps = np.where(np.linalg.norm(np.diff(pts, axis=0), axis=1) > MAX_SEG_PX)[0] + 1
    for run in np.split(q, jumps):
        if len(run) >= 2:
            r = np.round(run * (1 << shift)).astype(np.int32)
            cv2.polylines(img, [r], False, color, thick, cv2.LINE_AA, shift=shift)


def _overlay(base_bgr, truth, m, scale, off_xy, thick):
    img = base_bgr.copy()
    for c in truth["clutter_conductors"]:
        _draw_poly(
            img, c["centreline_px"], CLUTTER_BGR.get(c["kind"], (255, 80, 0)), 1, scale, off_xy
        )
    _draw_poly(img, truth["centreline_px"], (0, 200, 0), thick, scale, off_xy)
    if m is not None:
        _draw_poly(img, m.curve_px, (0, 0, 255), thick, scale, off_xy)
    for e in np.asarray(truth["ends_px"], float):
        c = tuple(int(v) for v in np.round((e - off_xy) * scale))
        cv2.circle(img, c, 6, (0, 220, 255), 1, cv2.LINE_AA)
    return cv2.addWeighted(img, 0.75, base_bgr, 0.25, 0)


def failure_picture(path: Path, gray, truth, m, row, paper_row, index, panel_w=PANEL_W_PX):
    """Overview crop around the span + raw/overlaid zoom at the largest deviation."""
    H, W = gray.shape
    tp = np.asarray(truth["centreline_px"], float)
    pts = [tp, np.asarray(truth["ends_px"], float)]
    if m is not None:
        cp = np.asarray(m.curve_px, float)
        pts.append(cp[np.all(np.isfinite(cp), axis=1)])
    allp = np.concatenate(pts)
    x0, y0 = np.floor(allp.min(0)).astype(int)
    x1, y1 = np.ceil(allp.max(0)).astype(int)
    mx = int(0.05 * (x1 - x0) + 30)
    my = int(0.05 * (x1 - x0) + 30)
    x0, x1 = max(0, x0 - mx), min(W, x1 + mx)
    y0, y1 = max(0, y0 - my), min(H, y1 + my)
    crop = gray[y0:y1, x0:x1]
    scale = min(1.0, panel_w / crop.shape[1], 700 / crop.shape[0])
    small = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    base = cv2.cvtColor(np.clip(small, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    over = _overlay(base, truth, m, scale, np.array([x0, y0], float), 1)
    # Zooms (native pixels) at the largest deviation: on the true wire and on
    # the fitted curve there, or one window when both fit in it.
    zooms = []
    if m is not None and row["_d"] is not None:
        cp = np.asarray(m.curve_px, float)
        i = int(np.argmax(row["_d"]))
        _, j = cKDTree(tp).query(cp[i])
        if np.max(np.abs(cp[i] - tp[j])) < 1.2 * ZOOM_HALF_PX:
            centres = [("truth+fit", 0.5 * (cp[i] + tp[j]))]
        else:
            centres = [("at truth", tp[j]), ("at fit", cp[i])]
        for label, c in centres:
            tiles, box = _zoom_tiles(gray, truth, m, c, label)
            zooms.append(tiles)
            a = tuple(int(v) for v in np.round((np.array(box[:2]) - [x0, y0]) * scale))
            b = tuple(int(v) for v in np.round((np.array(box[2:]) - [x0, y0]) * scale))
            cv2.rectangle(over, a, b, (0, 255, 255), 1)
    canvas = _compose(over, zooms)
    e = row["sag_error_pct"]
    pe = paper_row["sag_error_pct"]
    lines = [
        f"#{index} refine: {row['status']}  sag err {_fmt(e, '+.2f')} %  curve RMS "
        f"{row['curve_rms_px']:.2f} px (trim {row['curve_rms_trimmed_px']:.2f})  "
        f"support {_fmt(row['support_fraction'], '.2f')} rival {_fmt(row['rival_share'], '.2f')}",
        f"paper: {paper_row['status']}  sag err {_fmt(pe, '+.2f')} %  RMS "
        f"{paper_row['curve_rms_px']:.2f} px | green truth, red fit, blue neighbour, magenta "
        "neutral, cyan crossing, yellow true ends; right: native zooms, stretched (raw | overlay)",
    ]
    head = np.full((44, canvas.shape[1], 3), 255, np.uint8)
    for k, t in enumerate(lines):
        cv2.putText(
            head, t, (6, 17 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    out = np.vstack([head, canvas])
    ok, buf = cv2.imencode(".png", out, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if len(buf) > PNG_MAX_BYTES and panel_w > 300:
        return failure_picture(path, gray, truth, m, row, paper_row, index, int(panel_w * 0.75))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(buf.tobytes())
    return path


def _zoom_tiles(gray, truth, m, centre, label):
    """Raw and overlaid native-pixel zoom around `centre`, side by side."""
    H, W = gray.shape
    cx, cy = np.round(centre).astype(int)
    zx0, zy0 = int(np.clip(cx - ZOOM_HALF_PX, 0, W - 1)), int(np.clip(cy - ZOOM_HALF_PX, 0, H - 1))
    zx1, zy1 = (
        int(np.clip(cx + ZOOM_HALF_PX, zx0 + 1, W)),
        int(np.clip(cy + ZOOM_HALF_PX, zy0 + 1, H)),
    )
    z = gray[zy0:zy1, zx0:zx1]
    # Stretch the window's 1-99 % range: a faint sub-pixel wire is a few gray levels.
    lo, hi = np.percentile(z, [1, 99])
    z = (z - lo) * (255.0 / max(hi - lo, 1.0))
    z = cv2.resize(z, None, fx=ZOOM_FACTOR, fy=ZOOM_FACTOR, interpolation=cv2.INTER_NEAREST)
    zb = cv2.cvtColor(np.clip(z, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    # Pixel k covers [k - 0.5, k + 0.5]: it starts at column k * factor upscaled.
    zoff = np.array([zx0, zy0], float) - 0.5
    ov = _overlay(zb, truth, m, ZOOM_FACTOR, zoff, 1)
    for t in (zb, ov):
        cv2.rectangle(t, (0, 0), (70, 18), (255, 255, 255), -1)
        cv2.putText(t, label, (3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    gap = np.full((zb.shape[0], 4, 3), 255, np.uint8)
    return np.hstack([zb, gap, ov]), (zx0, zy0, zx1, zy1)


def _compose(over, zooms):
    """Overview on the left, the zooms stacked on the right."""
    if not zooms:
        return over
    wz = max(z.shape[1] for z in zooms)
    zooms = [
        np.hstack([z, np.full((z.shape[0], wz - z.shape[1], 3), 255, np.uint8)]) for z in zooms
    ]
    sep = np.full((4, wz, 3), 255, np.uint8)
    right = np.vstack([zooms[0]] + [x for z in zooms[1:] for x in (sep, z)])
    h = max(over.shape[0], right.shape[0])
    pad = lambda a: np.vstack([a, np.full((h - a.shape[0], a.shape[1], 3), 255, np.uint8)])  # noqa: E731
    return np.hstack([pad(over), np.full((h, 4, 3), 255, np.uint8), pad(right)])


def _fmt(x, f):
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, f)


# ----------------------------------------------------------------------------
# Aggregates.


def is_hit(r: dict) -> bool:
    return r["status"] == "ok" and r["curve_rms_px"] <= RMS_OK_PX


def is_confident_wrong(r: dict) -> bool:
    return r["status"] == "ok" and r["curve_rms_px"] > RMS_OK_PX


def summarise(rows: list[dict], key: str) -> dict:
    """Claim quantities for one method over a list of scene rows."""
    ms = [r[key] for r in rows]
    n = len(ms)
    ok = [m for m in ms if m["status"] == "ok"]
    err_ok = [abs(m["sag_error_pct"]) for m in ok if m["sag_error_pct"] is not None]
    err_all = [abs(m["sag_error_pct"]) for m in ms if m["sag_error_pct"] is not None]
    rms_all = [m["curve_rms_px"] for m in ms if np.isfinite(m["curve_rms_px"])]
    trim_hit = sum(m["status"] == "ok" and m["curve_rms_trimmed_px"] <= RMS_OK_PX for m in ms)
    trim_cw = sum(m["status"] == "ok" and m["curve_rms_trimmed_px"] > RMS_OK_PX for m in ms)
    times = [m["time_s"] for m in ms if m["time_s"] is not None]
    return {
        "n": n,
        "n_ok": len(ok),
        "n_refused": n - len(ok),
        "hits": sum(map(is_hit, ms)),
        "hit_rate": sum(map(is_hit, ms)) / max(n, 1),
        "hit_rate_trimmed": trim_hit / max(n, 1),
        "confident_wrong": sum(map(is_confident_wrong, ms)),
        "confident_wrong_rate": sum(map(is_confident_wrong, ms)) / max(n, 1),
        "confident_wrong_trimmed": trim_cw,
        "curve_within_1px_any_status": sum(x <= RMS_OK_PX for x in rms_all) / max(n, 1),
        "median_abs_sag_error_pct_ok": float(np.median(err_ok)) if err_ok else None,
        "median_abs_sag_error_pct_all_candidates": float(np.median(err_all)) if err_all else None,
        "p90_abs_sag_error_pct_ok": float(np.percentile(err_ok, 90)) if err_ok else None,
        "n_with_candidate": len(err_all),
        "median_curve_rms_px": float(np.median(rms_all)) if rms_all else None,
        "statuses": {
            s: sum(m["status"] == s for m in ms) for s in sorted({m["status"] for m in ms})
        },
        "median_time_s": float(np.median(times)) if times else None,
        "total_time_s": float(np.sum(times)) if times else None,
    }


def span_class(r: dict) -> str:
    s = r["spec"]
    if s["background"] == "lab":
        return "lab (~1 m)"
    S = s["span_m"]
    return "20-60 m" if S < 60 else ("60-100 m" if S < 100 else "100-150 m")


def near_class(r: dict) -> str:
    nc = r["visibility"]["nearest_conductor"]
    if nc is None:
        return "none"
    d = nc["median_px"]
    return "< 6 px" if d < 6 else ("6-20 px" if d < 20 else ">= 20 px")


CATEGORIES = {
    "background": lambda r: r["spec"]["background"],
    "wire width (mid of min..max)": lambda r: (
        "< 1 px" if r["spec"]["wire_width_mid_px"] < 1 else ">= 1 px"
    ),
    "neutral cable": lambda r: "with" if r["spec"]["neutral_cable"] else "without",
    "neighbour phases": lambda r: "with" if r["spec"]["n_neighbour_phases"] > 0 else "without",
    "crossing lines": lambda r: "with" if r["spec"]["n_crossing_lines"] > 0 else "without",
    "occluder": lambda r: "with" if r["spec"]["n_occluders"] > 0 else "without",
    "span class": span_class,
    "true-wire ridge / noise sigma": lambda r: (
        "< 1"
        if r["visibility"]["true_ridge_over_noise"] < 1
        else ("1-2" if r["visibility"]["true_ridge_over_noise"] < 2 else ">= 2")
    ),
    "nearest other conductor (median px)": near_class,
    "sag/span": lambda r: (
        "< 5 %"
        if r["spec"]["sag_ratio"] < 0.05
        else ("5-10 %" if r["spec"]["sag_ratio"] < 0.10 else ">= 10 %")
    ),
}


# ----------------------------------------------------------------------------
# Markdown.


def _pf(ok: bool) -> str:
    return "**PASS**" if ok else "**FAIL**"


def claims_table(
    s_ref: dict, s_pap: dict, n: int, edge_captures: list, visual_edges: list | None = None
) -> tuple[str, dict]:
    """The claims table; `edge_captures` (automatic test) and `visual_edges`
    (visual review, None if this run was not reviewed) = [(scene index, refine status)]."""
    hit_ok = s_ref["hit_rate"] >= HIT_RATE_MIN
    med_ok = s_ref["median_abs_sag_error_pct_ok"]
    med_all = s_ref["median_abs_sag_error_pct_all_candidates"]
    cw_ok = s_ref["confident_wrong_rate"] <= CONFIDENT_WRONG_MAX
    verdict = {
        "claim1_hit_rate": hit_ok,
        "claim2_median_sag_ok": med_ok is not None and med_ok <= SAG_MEDIAN_MAX_PCT,
        "claim2_median_sag_all": med_all is not None and med_all <= SAG_MEDIAN_MAX_PCT,
        "claim3_confident_wrong": cw_ok,
        "claim4_no_edge_capture": not any(
            st == "ok" for _, st in edge_captures + (visual_edges or [])
        ),
        "claim4_strict": not edge_captures and not visual_edges,
    }
    rows = [
        "| # | claim | target | refine (measured) | verdict | paper (comparison) |",
        "|---|---|---|---|---|---|",
        f"| 1 | curve within 1 px RMS, refused = miss | >= {100 * HIT_RATE_MIN:.0f} % of {n} | "
        f"{100 * s_ref['hit_rate']:.1f} % ({s_ref['hits']}/{n}); trimmed ends: "
        f"{100 * s_ref['hit_rate_trimmed']:.1f} % | {_pf(verdict['claim1_hit_rate'])} | "
        f"{100 * s_pap['hit_rate']:.1f} % ({s_pap['hits']}/{n}) |",
        f"| 2a | median abs sag error over ok scenes | <= {SAG_MEDIAN_MAX_PCT} % | "
        f"{_fmt(med_ok, '.3f')} % (n = {s_ref['n_ok']}) | {_pf(verdict['claim2_median_sag_ok'])} | "
        f"{_fmt(s_pap['median_abs_sag_error_pct_ok'], '.3f')} % (n = {s_pap['n_ok']}) |",
        f"| 2b | median abs sag error over all scenes with a candidate sag | <= {SAG_MEDIAN_MAX_PCT} % | "
        f"{_fmt(med_all, '.3f')} % (n = {s_ref['n_with_candidate']}) | "
        f"{_pf(verdict['claim2_median_sag_all'])} | "
        f"{_fmt(s_pap['median_abs_sag_error_pct_all_candidates'], '.3f')} % (n = {s_pap['n_with_candidate']}) |",
        f"| 3 | ok with curve > 1 px RMS off | <= {100 * CONFIDENT_WRONG_MAX:.0f} % | "
        f"{100 * s_ref['confident_wrong_rate']:.1f} % ({s_ref['confident_wrong']}/{n}); trimmed ends: "
        f"{s_ref['confident_wrong_trimmed']}/{n} | {_pf(cw_ok)} | "
        f"{100 * s_pap['confident_wrong_rate']:.1f} % ({s_pap['confident_wrong']}/{n}) |",
        f"| 4a | no reported (ok) result captured by a step edge | 0 scenes | "
        f"{sum(st == 'ok' for _, st in edge_captures)} (automatic test; visual review: "
        f"{'n/a' if visual_edges is None else sum(st == 'ok' for _, st in visual_edges)}) | "
        f"{_pf(verdict['claim4_no_edge_capture'])} | |",
        f"| 4b | strict: no candidate at all (refused ones too) on a step edge or band | 0 scenes | "
        f"automatic test {len(edge_captures)}"
        f"{': ' + ', '.join(f'#{i} ({st})' for i, st in edge_captures) if edge_captures else ''}; "
        "visual review "
        + (
            "n/a"
            if visual_edges is None
            else f"{len(visual_edges)}"
            + (": " + ", ".join(f"#{i} ({st})" for i, st in visual_edges) if visual_edges else "")
        )
        + f" | {_pf(verdict['claim4_strict'])} | |",
    ]
    return "\n".join(rows), verdict


def visual_edge_list(rows: list[dict], library: dict | None) -> list | None:
    """[(index, status)] of failures whose candidate the visual review saw on a
    horizon band or roof edge; None if this run's pictures were not reviewed."""
    if not library or library.get("sagjax_sources_sha256") != REVIEW_LIBRARY:
        return None
    status = {r["index"]: r["refine"]["status"] for r in rows if r.get("failure")}
    return [(i, status[i]) for i in sorted(REVIEW_EDGE_SCENES) if i in status]


def breakdown_table(rows: list[dict]) -> str:
    out = [
        "| category | value | n | refine hit rate | refine refused | refine ok-but-wrong | "
        "refine median abs sag err (ok) | paper hit rate | paper median abs sag err (ok) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for cat, fn in CATEGORIES.items():
        groups: dict[str, list[dict]] = {}
        for r in rows:
            groups.setdefault(fn(r), []).append(r)
        for val in sorted(groups):
            g = groups[val]
            a, b = summarise(g, "refine"), summarise(g, "paper")
            out.append(
                f"| {cat} | {val} | {a['n']} | {100 * a['hit_rate']:.0f} % | {a['n_refused']} | "
                f"{a['confident_wrong']} | {_fmt(a['median_abs_sag_error_pct_ok'], '.3f')} % | "
                f"{100 * b['hit_rate']:.0f} % | {_fmt(b['median_abs_sag_error_pct_ok'], '.3f')} % |"
            )
    return "\n".join(out)


def failure_list(rows: list[dict], seed: int | None, library: dict | None = None) -> str:
    fails = [r for r in rows if r.get("failure")]
    if not fails:
        return "No failures."
    out = [
        "| scene | kind | status | sag err | curve RMS (trim) | support | rival | spec | automatic diagnosis | picture |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in fails:
        a, s = r["refine"], r["spec"]
        spec = (
            f"{s['background']}, span {s['span_m']:.1f} m, sag/span {100 * s['sag_ratio']:.1f} %, "
            f"{s['image_px'][0]}x{s['image_px'][1]}, width {s['wire_width_px'][0]:.2f}-"
            f"{s['wire_width_px'][1]:.2f} px, contrast {s['wire_contrast_gray']:.0f}, "
            f"neigh {s['n_neighbour_phases']}, neutral {int(s['neutral_cable'])}, "
            f"cross {s['n_crossing_lines']}, occl {100 * s['occluded_fraction']:.0f} %"
        )
        pic = f"[png]({FAIL_DIR.name}/{r['index']:03d}.png)" if r.get("picture") else ""
        diag = r["diagnosis"]["text"]
        note = REVIEWED.get((seed, r["index"]))
        if note:
            stale = library and library.get("sagjax_sources_sha256") != REVIEW_LIBRARY
            tag = "Visual review (earlier sources, check the picture)" if stale else "Visual review"
            diag += f" **{tag}:** {note}"
        out.append(
            f"| #{r['index']} | {r['failure']} | {a['status']} | {_fmt(a['sag_error_pct'], '+.2f')} % | "
            f"{a['curve_rms_px']:.2f} ({a['curve_rms_trimmed_px']:.2f}) px | "
            f"{_fmt(a['support_fraction'], '.2f')} | {_fmt(a['rival_share'], '.2f')} | {spec} | {diag} | {pic} |"
        )
    return "\n".join(out)


def mechanisms(rows: list[dict]) -> str:
    """Counts of the failure mechanisms the automatic diagnosis found."""
    fails = [r for r in rows if r.get("failure")]
    if not fails:
        return ""
    lost = [r for r in fails if r["refine"]["curve_rms_px"] <= RMS_OK_PX]
    wrong = [r for r in fails if r["refine"]["curve_rms_px"] > RMS_OK_PX]
    by_status: dict[str, int] = {}
    for r in lost:
        by_status[r["refine"]["status"]] = by_status.get(r["refine"]["status"], 0) + 1

    def follows(r, kind):
        f = r["diagnosis"].get("follows") or []
        return bool(f) and f[0]["kind"] == kind and f[0]["share_of_off_part"] >= 0.5

    g = [r["diagnosis"].get("fitness_truth_over_fit") for r in wrong]
    prefers = sum(x is not None and x < 1 for x in g)
    missed = sum(x is not None and x >= 1 for x in g)
    vis_lo = sum(r["visibility"]["true_ridge_over_noise"] < 1 for r in wrong)
    lines = [
        f"- {len(fails)} failures: {len(lost)} correct curves refused (lost answers; by status "
        f"{by_status}), {len(wrong)} wrong curves "
        f"({sum(r['refine']['status'] == 'ok' for r in wrong)} of them reported ok).",
        f"- Wrong curves: {sum(follows(r, 'neighbour') for r in wrong)} follow a neighbour phase, "
        f"{sum(follows(r, 'neutral') for r in wrong)} the neutral, "
        f"{sum(follows(r, 'crossing') for r in wrong)} a crossing line, "
        f"{sum(bool(r['diagnosis'].get('edge_capture')) for r in wrong)} a step edge (automatic test).",
        f"- Wrong curves, the library's own fitness (ridge map at the station scale, "
        f"`_refine.curve_fitness`): in {prefers} the true centreline scores lower than the fitted "
        f"curve (the fitness itself prefers the wrong curve), in {missed} higher (the grid search "
        "or the refinement never reached the truth).",
        f"- Wrong curves with the true wire's ridge below the noise sigma (ridge/noise < 1): {vis_lo}.",
    ]
    return "\n".join(lines)


def refusal_honesty(rows: list[dict]) -> str:
    """How good the refused curves were: a refusal of a correct curve is a lost answer."""
    ref = [r for r in rows if r["refine"]["status"] != "ok"]
    if not ref:
        return "No refusals."
    good = sum(
        np.isfinite(r["refine"]["curve_rms_px"]) and r["refine"]["curve_rms_px"] <= RMS_OK_PX
        for r in ref
    )
    return (
        f"{len(ref)} refine refusals; in {good} of them the candidate curve was in fact within "
        f"{RMS_OK_PX:g} px RMS of the truth (lost answers), in {len(ref) - good} it was not "
        "(correct refusals)."
    )


def markdown(rows, s_ref, s_pap, verdict_table, args, wall_s, library=None) -> str:
    n = len(rows)
    text = [
        f"Scenes: `synth.broad_set({n}, seed={args.seed}{_size_kw(args)})`, scene i rendered with seed "
        f"{RENDER_SEED_STRIDE} x {args.seed} + i; exact inputs (record as rendered), photo decoded "
        "from the rendered JPEG. refine = `measure(method='refine')` (catenary, uncertainty 'none'); "
        "paper = `measure(method='paper')` (parabola, published grid search). Curve RMS = RMS "
        "point-to-segment distance of the fitted curve to the true centreline over the whole "
        f"curve; 'trimmed' drops {100 * TRIM_FRAC:.0f} % of arc length at each end. Sag error = "
        "candidate sag vs true sag. Wall time of the whole run "
        f"{wall_s / 60:.1f} min (it includes one JIT compilation per new image size)."
        + (f" sagjax sources sha256 {library['sagjax_sources_sha256']}." if library else ""),
        "",
        "## Claims",
        "",
        verdict_table,
        "",
        "Claim 4 is judged from the failures: a failure counts as edge capture when the part of "
        "the fitted curve that is > 1 px off the truth follows no clutter conductor and shows a "
        f"one-sided intensity step across at least {100 * EDGE_SHARE_MIN:.0f} % of that part "
        f"(|I(+3 px) - I(-3 px)| > {EDGE_STEP_RATIO:g}x the ridge contrast and > "
        f"{EDGE_STEP_MIN_GRAY:g} gray). A scene that passes claim 1 was by "
        "definition not captured. 4a counts reported results only; 4b also the candidate curves of "
        "refused scenes (the visual review is of this run's failure pictures, see REVIEWED in the "
        "script).",
        "",
        refusal_honesty(rows),
        "",
        "## Status counts",
        "",
        f"- refine: {s_ref['statuses']}",
        f"- paper: {s_pap['statuses']}",
        "",
        "## Breakdown by category",
        "",
        "hit rate = ok and curve within 1 px RMS (claim 1); ok-but-wrong = claim 3 count.",
        "",
        breakdown_table(rows),
        "",
        "## Accuracy and time",
        "",
        "| method | median curve RMS (all scenes) | p90 abs sag err (ok) | median time per scene | total time |",
        "|---|---|---|---|---|",
    ]
    for name, s in (("refine", s_ref), ("paper", s_pap)):
        text.append(
            f"| {name} | {_fmt(s['median_curve_rms_px'], '.3f')} px | "
            f"{_fmt(s['p90_abs_sag_error_pct_ok'], '.3f')} % | {_fmt(s['median_time_s'], '.2f')} s | "
            f"{_fmt(s['total_time_s'], '.0f')} s |"
        )
    text += [
        "",
        "## Failures (refine)",
        "",
        mechanisms(rows),
        "",
        "A failure is a claim-1 miss (refused, or curve > 1 px RMS off). Pictures: crop around the "
        "span (green truth, red fit; other conductors: blue neighbour phases, magenta neutral, cyan "
        "crossing lines; yellow circles the true ends) and, on the right, contrast-stretched "
        "native-pixel zooms (raw | overlay) on the true wire and on the fitted curve at the "
        "largest deviation.",
        "",
        # Visual notes are keyed by (set seed, scene) of the default sizes.
        failure_list(rows, args.seed if _image_size(args) is None else None, library),
        "",
    ]
    return "\n".join(text)


# ----------------------------------------------------------------------------
# Driver.


def run_scene(i: int, spec, set_seed: int) -> dict:
    scene = synth.render(spec, seed=RENDER_SEED_STRIDE * set_seed + i)
    gray = scene.gray()
    # measure() validates record["image"] as a file name even when image= is given.
    record = dict(scene.record, image=f"broad_{i:03d}.jpg")
    truth = scene.truth
    tp = np.asarray(truth["centreline_px"], float)
    m_ref, r_ref = run_method(record, gray, truth, tp, "refine")
    m_pap, r_pap = run_method(record, gray, truth, tp, "paper")
    row = {"index": i, "render_seed": scene.seed, "spec": spec_summary(spec, truth)}
    row["visibility"] = visibility(truth, gray, spec.noise_std)
    row["refine"], row["paper"] = r_ref, r_pap
    if not is_hit(r_ref):
        row["failure"] = "confident wrong" if is_confident_wrong(r_ref) else "miss (refused)"
        row["diagnosis"] = diagnose(m_ref, r_ref, truth, gray, spec.noise_std, row["visibility"])
        row["picture"] = str(
            failure_picture(FAIL_DIR / f"{i:03d}.png", gray, truth, m_ref, r_ref, r_pap, i)
        )
    for r in (r_ref, r_pap):
        r.pop("_d", None)
    return row


def library_fingerprint() -> dict:
    """Hash of the sagjax sources the run imported (the library changes between runs)."""
    import hashlib

    import sagjax

    h = hashlib.sha256()
    root = Path(sagjax.__file__).resolve().parent
    for f in sorted(root.rglob("*.py")):  # the synth/ subpackage too
        h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes())
    return {"sagjax_sources_sha256": h.hexdigest()[:16], "sagjax_path": str(root)}


def rerun_command(seed: int, image_size: str | None = None) -> str:
    return (
        "python benchmarks/broad_set.py"
        + (f" --seed {seed}" if seed else "")
        + (f" --image-size {image_size}" if image_size else "")
    )


def _image_size(args) -> tuple[int, int] | None:
    """(W, H) from `--image-size WxH`, or None for the set's own phone sizes."""
    text = getattr(args, "image_size", None)
    if not text:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(
            f"--image-size wants WxH in pixels, e.g. 4032x3024; got {text!r}"
        ) from None
    return w, h


def _size_kw(args) -> str:
    size = _image_size(args)
    return f", image_size={size}" if size else ""


def report_only() -> int:
    """Rebuild the markdown from the stored run (e.g. after adding visual notes)."""
    import json

    data = json.loads((RESULTS / f"{NAME}.json").read_text())
    rows = data["scenes"]
    args = argparse.Namespace(**data["args"])
    s_ref, s_pap = data["summary"]["refine"], data["summary"]["paper"]
    edges = [tuple(e) for e in data["edge_captures"]]
    table, verdict = claims_table(
        s_ref, s_pap, len(rows), edges, visual_edge_list(rows, data.get("library"))
    )
    data["verdict"] = verdict
    (RESULTS / f"{NAME}.json").write_text(json.dumps(data, indent=1))
    md = markdown(rows, s_ref, s_pap, table, args, data["wall_time_s"], data.get("library"))
    m = data["machine"]
    head = (
        f"# {NAME}\n\nMeasured {m['date_utc']} on {m['cpu']} ({m['cores']} cores, "
        f"{m['memory_gb']} GB), JAX {m['jax']} ({m['jax_backend']}), OpenCV {m['opencv']}, "
        f"load {m['load_avg_1min']:.2f}.\nRerun: `{rerun_command(data['args'].get('seed', 0), data['args'].get('image_size'))}`\n\n"
    )
    (RESULTS / f"{NAME}.md").write_text(head + md)
    print(f"rewrote {RESULTS / f'{NAME}.md'} from the stored run")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="n = 12, smoke test")
    ap.add_argument(
        "--image-size",
        default=None,
        help="WxH: render every scene at this photo size (e.g. 4032x3024, a 12 MP phone); "
        "everything else as the set draws it. Results go to broad_set[_seedN]_WxH.*",
    )
    ap.add_argument(
        "--only",
        default="",
        help="comma-separated scene indices of the set: rerun just those (prints, writes their "
        "pictures, leaves the result files alone)",
    )
    ap.add_argument(
        "--report-only",
        action="store_true",
        help="rewrite results/broad_set.md from results/broad_set.json (no measuring)",
    )
    ap.add_argument(
        "--dask-workers",
        type=int,
        default=0,
        metavar="N",
        help="run the scenes through the campaign machinery on a local Dask cluster of N "
        "workers (same scenes, same rows; default: in this process)",
    )
    args = ap.parse_args(argv)
    global NAME, FAIL_DIR  # another seed or size gets its own result files and pictures
    size = _image_size(args)
    if args.seed != 0 or size:
        NAME = "broad_set" + (f"_seed{args.seed}" if args.seed else "")
        NAME += f"_{size[0]}x{size[1]}" if size else ""
        FAIL_DIR = RESULTS / f"{NAME}_failures"
    if args.report_only:
        return report_only()
    if args.quick:
        args.n = 12
    if args.only:
        specs = synth.broad_set(args.n, seed=args.seed, image_size=size)
        for i in (int(x) for x in args.only.split(",")):
            row = run_scene(i, specs[i], args.seed)
            print(i, row["refine"]["status"], row["refine"]["curve_rms_px"], row.get("diagnosis"))
        return 0
    FAIL_DIR.mkdir(parents=True, exist_ok=True)
    for old in FAIL_DIR.glob("*.png"):  # pictures of an earlier run would mislead
        old.unlink()
    t0 = time.perf_counter()
    fingerprint = library_fingerprint()
    specs = synth.broad_set(args.n, seed=args.seed, image_size=size)
    rows = []
    # In order, here or on a local Dask cluster (--dask-workers): same rows.
    scenes = map_scenes(
        run_scene, ((i, spec, args.seed) for i, spec in enumerate(specs)), args.dask_workers
    )
    for (i, *_), row, error, seconds in scenes:
        if error is not None:
            raise error  # as the serial loop always did: a crash ends the run
        rows.append(row)
        a, b = row["refine"], row["paper"]
        print(
            f"[#{i} of {args.n}] {row['spec']['background']:5s} span {row['spec']['span_m']:6.1f} m "
            f"refine {a['status']:16s} err {_fmt(a['sag_error_pct'], '+7.3f')} % rms "
            f"{a['curve_rms_px']:7.2f} | paper {b['status']:12s} err {_fmt(b['sag_error_pct'], '+7.3f')} % "
            f"rms {b['curve_rms_px']:7.2f} | {seconds:5.1f} s"
            + (f"  FAIL: {row['diagnosis']['text']}" if row.get("failure") else ""),
            flush=True,
        )
    wall = time.perf_counter() - t0
    s_ref, s_pap = summarise(rows, "refine"), summarise(rows, "paper")
    edge = [
        (r["index"], r["refine"]["status"])
        for r in rows
        if r.get("diagnosis", {}).get("edge_capture")
    ]
    table, verdict = claims_table(
        s_ref, s_pap, len(rows), edge, visual_edge_list(rows, fingerprint)
    )
    md = markdown(rows, s_ref, s_pap, table, args, wall, fingerprint)
    data = {
        "args": {
            "n": args.n,
            "seed": args.seed,
            "quick": args.quick,
            "image_size": args.image_size,
            **({"dask_workers": args.dask_workers} if args.dask_workers else {}),
        },
        "render_seed": f"{RENDER_SEED_STRIDE} * seed + index",
        "library": fingerprint,
        "thresholds": {
            "rms_ok_px": RMS_OK_PX,
            "hit_rate_min": HIT_RATE_MIN,
            "sag_median_max_pct": SAG_MEDIAN_MAX_PCT,
            "confident_wrong_max": CONFIDENT_WRONG_MAX,
            "trim_frac": TRIM_FRAC,
        },
        "verdict": verdict,
        "summary": {"refine": s_ref, "paper": s_pap},
        "edge_captures": edge,
        "wall_time_s": wall,
        "scenes": rows,
    }
    pj, pm = write_results(
        NAME,
        data,
        md,
        rerun=rerun_command(args.seed, args.image_size),
    )
    print(table)
    print(f"wrote {pj} and {pm}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
