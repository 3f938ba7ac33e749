"""Whether a synthetic photo can support a sag answer at all, from the truth.

A benchmark that counts refusals needs to know which refusals were right. This
module answers that from the scene's truth and its rendered pixels alone,
never from the estimator, by a rule fixed here before any estimator result
was looked at (see `supportability`).

It works for both scene families: it reads `truth["others_centreline_px"]`
where present (family 2) and the `clutter_conductors` centrelines otherwise
(family 1), and rebuilds the target's cross profile from the scene's optics
(family 1: the Gaussian PSF; family 2: its Cauchy or disc-Gaussian PSF).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from .family2 import N_SEGMENTS, Family2Spec
from .family2_optics import _ProfileTable

__all__ = ["RULE", "supportability"]

# The rule, fixed before looking at any estimator result on either family.
MIN_MEDIAN_SEGMENT_SNR = 5.0
MIN_NEIGHBOUR_FWHM = 1.5
MIN_CLEAR_SHARE = 0.9
MAX_OCCLUDED = 0.3
MIDDLE = (0.1, 0.9)  # the middle 80 % of the span (horizontal distance from end 1)

RULE = (
    "supportable = (median over the 16 segments of the matched-filter SNR of the true wire "
    f">= {MIN_MEDIAN_SEGMENT_SNR:g}) and (the nearest other conductor is at least "
    f"{MIN_NEIGHBOUR_FWHM:g} blur FWHM from the true centreline along at least "
    f"{100 * MIN_CLEAR_SHARE:.0f} % of the middle 80 % of the span) and (occluded share of the "
    f"true centreline <= {100 * MAX_OCCLUDED:.0f} %); blur FWHM = FWHM of the target's rendered "
    "cross profile (line-spread function x wire width x pixel aperture) at its median width"
)


def _profile_table(scene) -> _ProfileTable:
    spec = scene.spec
    if isinstance(spec, Family2Spec):
        return _ProfileTable.of(spec)
    return _ProfileTable.gaussian(float(spec.psf_sigma_px))


def _others(truth: dict) -> list[np.ndarray]:
    if "others_centreline_px" in truth:
        polys = truth["others_centreline_px"]
    else:
        polys = [c["centreline_px"] for c in truth.get("clutter_conductors", [])]
    out = [np.asarray(p, np.float64).reshape(-1, 2) for p in polys]
    return [p for p in out if len(p) >= 2]


def _sample(gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples at points (..., 2) (x, y), replicated borders."""
    shape = pts.shape[:-1]
    flat = pts.reshape(-1, 2).astype(np.float32)
    n = len(flat)
    cols = min(max(n, 1), 16384)
    rows = -(-n // cols)
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n], my[:n] = flat[:, 0], flat[:, 1]
    out = cv2.remap(
        gray,
        mx.reshape(rows, cols),
        my.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return out.ravel()[:n].reshape(shape)


def supportability(scene, gray: np.ndarray | None = None) -> dict[str, Any]:
    """How well the photo supports finding the target wire, from the truth.

    **Arguments:** `scene`, a `Scene` of either family (`render` or
    `render_family2`); optionally `gray`, its JPEG decoded to a float32 gray
    image (decoded here if not given).

    **Returns** a JSON-ready dict:

    - (a) visibility: `segment_snr` (16 values) and `median_segment_snr`.
      For each 1/16 of the span (by horizontal distance from end 1) the
      integrated matched-filter SNR of the true wire: stations every ~1 px of
      arc along the true centreline, at each a template across the wire (the
      target's rendered cross profile from the truth's optics and width, made
      zero-mean and unit-norm over +-2 profile FWHM, samples 1 px apart);
      signal = sum over the segment's unoccluded stations of the segment's
      true contrast (`segment_contrast_gray`) x template . profile; noise =
      the robust std (1.4826 MAD) of the same summed template response on
      80 curves parallel to the true centreline, 1 px apart, beyond the wire's
      own profile on both sides, in the rendered (JPEG-decoded) photo: the
      local noise, sensor and texture together (stations where another
      conductor is within the template's reach of such a curve are left out
      and the sum rescaled; a curve needs half its stations). It is floored at 0.67 x the
      render's stated gray noise x sqrt(stations) (bilinear sampling of white
      noise keeps >= 4/9 of its variance), so a JPEG-flattened sky cannot
      give an infinite SNR.
    - (b) neighbours: `nearest_other_px_min`, `nearest_other_px_median` and
      the same in units of the blur FWHM (`nearest_other_fwhm_min`,
      `..._median`) over the middle 80 % of the span, `nearest_other_px_p10`
      and `..._fwhm_p10` (its 10th percentile: the distance it keeps along
      90 % of the middle span), and `clear_share`, the
      share of those stations whose nearest other conductor is at least
      1.5 blur FWHM away (1.0 when there is no other conductor);
      `blur_fwhm_px` = FWHM of the target's rendered cross profile at its
      median width; `lsf_fwhm_px` of the optics alone.
    - (c) `occluded_fraction` of the true centreline.
    - `supportable` (bool) by the rule in `RULE`, stated before any estimator
      result was looked at: median segment SNR >= 5, clear share >= 90 %,
      occluded <= 30 %; and `reasons`, the failed conditions.
    """
    from scipy.spatial import cKDTree  # a dependency of jax; imported only here

    truth = scene.truth
    if gray is None:
        gray = scene.gray()
    gray = np.ascontiguousarray(gray, np.float32)
    table = _profile_table(scene)
    tp = np.asarray(truth["centreline_px"], np.float64).reshape(-1, 2)
    s_m = np.asarray(truth["centreline_s_m"], np.float64)
    occ = np.asarray(truth.get("centreline_occluded", np.zeros(len(tp), bool)), bool)
    span = float(truth["span_m"])
    w_lo, w_hi = truth["wire_width_px"]
    w_med = 0.5 * (w_lo + w_hi)
    fwhm = table.fwhm_with_width(w_med)
    out: dict[str, Any] = {
        "blur_fwhm_px": fwhm,
        "lsf_fwhm_px": table.lsf_fwhm_px,
        "wire_width_px": float(w_med),
    }

    # Stations every ~1 px of arc, with unit normals.
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(tp, axis=0), axis=1))])
    if len(tp) < 3 or arc[-1] < 4:
        out.update(supportable=False, reasons=["no visible centreline"])
        return out
    k = np.unique(np.searchsorted(arc, np.arange(0.0, arc[-1], 1.0)).clip(0, len(tp) - 1))
    p, s, o_st = tp[k], s_m[k], occ[k]
    tang = np.gradient(tp, axis=0)[k]
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-12)
    nrm = np.stack([-tang[:, 1], tang[:, 0]], 1)

    # (a) matched-filter SNR per segment.
    half = max(2, int(math.ceil(2.0 * fwhm)))
    dj = np.arange(-half, half + 1, dtype=np.float64)
    prof = table.alpha(np.abs(dj), np.full_like(dj, w_med))
    tmpl = prof - prof.mean()
    tmpl /= max(np.linalg.norm(tmpl), 1e-12)
    gain = float(tmpl @ prof)  # response to a unit-contrast wire per station
    reach = half + int(math.ceil(1.5 * fwhm)) + 1  # template + the wire's own profile
    offs = np.concatenate([-np.arange(reach, reach + 40), np.arange(reach, reach + 40)])
    rel = np.concatenate([[0.0], offs]).astype(np.float64)
    # samples (stations, offsets, template)
    pos = (
        p[:, None, None, :]
        + (rel[None, :, None, None] + dj[None, None, :, None]) * nrm[:, None, None, :]
    )
    resp = np.tensordot(_sample(gray, pos), tmpl, axes=([2], [0]))[:, 1:]  # (stations, offsets)
    del pos
    # Side responses where another conductor is within the template's reach
    # measure that conductor, not the noise (criterion (b) judges it): drop them.
    others = _others(truth)
    side_ok = np.ones(resp.shape, bool)
    if others:
        q = (p[:, None, :] + offs[None, :, None] * nrm[:, None, :]).reshape(-1, 2)
        # every other conductor's samples, thinned to ~1.2 px (the reach is several px)
        pts = np.concatenate([poly[::3] for poly in others] + [poly[-1:] for poly in others])
        d, _ = cKDTree(pts).query(q, distance_upper_bound=reach + 1.0)
        side_ok = (d >= reach).reshape(resp.shape)
    seg = np.minimum((s / span * N_SEGMENTS).astype(int), N_SEGMENTS - 1)
    contrast = np.asarray(truth.get("segment_contrast_gray", [0.0] * N_SEGMENTS), np.float64)
    sigma = float(truth.get("noise_std_gray", 0.0))
    snr = []
    for j in range(N_SEGMENTS):
        sel = seg == j
        n = int(sel.sum())
        if n == 0:
            snr.append(0.0)
            continue
        signal = contrast[j] * gain * float(np.sum(~o_st[sel]))
        ok = side_ok[sel]
        n_ok = ok.sum(axis=0)
        use = n_ok >= 0.5 * n  # parallel curves clear of other conductors
        noise = 0.67 * sigma * math.sqrt(n)
        if use.sum() >= 8:
            # each curve's summed response, scaled to n stations (independent stations)
            side = np.where(ok[:, use], resp[sel][:, use], 0.0).sum(axis=0) * np.sqrt(n / n_ok[use])
            mad = 1.4826 * float(np.median(np.abs(side - np.median(side))))
            noise = max(noise, mad)
        snr.append(signal / max(noise, 1e-6))
    out["segment_snr"] = snr
    out["median_segment_snr"] = float(np.median(snr))

    # (b) nearest other conductor over the middle of the span.
    mid = (s >= MIDDLE[0] * span) & (s <= MIDDLE[1] * span)
    if others and mid.any():
        pm = p[mid]
        d = np.full(len(pm), np.inf)
        for poly in others:
            d = np.minimum(d, cKDTree(poly).query(pm)[0])
        out["nearest_other_px_min"] = float(d.min())
        out["nearest_other_px_median"] = float(np.median(d))
        out["nearest_other_fwhm_min"] = float(d.min() / fwhm)
        out["nearest_other_fwhm_median"] = float(np.median(d) / fwhm)
        # the distance the nearest other conductor keeps along 90 % of the middle span
        out["nearest_other_px_p10"] = float(np.percentile(d, 10))
        out["nearest_other_fwhm_p10"] = float(np.percentile(d, 10) / fwhm)
        out["clear_share"] = float(np.mean(d >= MIN_NEIGHBOUR_FWHM * fwhm))
    else:
        out.update(
            nearest_other_px_min=math.inf,
            nearest_other_px_median=math.inf,
            nearest_other_fwhm_min=math.inf,
            nearest_other_fwhm_median=math.inf,
            nearest_other_px_p10=math.inf,
            nearest_other_fwhm_p10=math.inf,
            clear_share=1.0,
        )

    # (c) occlusion.
    out["occluded_fraction"] = float(truth.get("occluded_fraction", float(occ.mean())))

    reasons = []
    if not out["median_segment_snr"] >= MIN_MEDIAN_SEGMENT_SNR:
        reasons.append(
            f"median segment SNR {out['median_segment_snr']:.1f} < {MIN_MEDIAN_SEGMENT_SNR:g}"
        )
    if not out["clear_share"] >= MIN_CLEAR_SHARE:
        reasons.append(
            f"another conductor within {MIN_NEIGHBOUR_FWHM:g} FWHM along "
            f"{100 * (1 - out['clear_share']):.0f} % of the middle span"
        )
    if not out["occluded_fraction"] <= MAX_OCCLUDED:
        reasons.append(f"{100 * out['occluded_fraction']:.0f} % occluded")
    out["supportable"] = not reasons
    out["reasons"] = reasons
    return out
