"""A faint wire seen by a matched filter where the ridge map does not see it.

The station map decides per segment whether a curve lies on a ridge from the
segment's mean ridge-map profile, stations 8 px apart (`_refine._segments`).
A wire that is faint in part of the span (a bright cloud behind it, low
contrast against foliage) is then "not seen" there although the photo
holds it: family 1 and 2 scenes whose true wire has an integrated SNR of 5-10
per segment were refused as `partial_evidence` on the right curve (40 of the
106 losses among the scenes that `synth.support` calls supportable, families
seeds 53-59).

The matched filter here is the classic detector for a line of known profile
in white noise: at stations 1 px of arc apart, the gray profile across the
curve is correlated with the wire's line-spread function (a Gaussian of the
hypothesis's measured std w, made zero-mean and unit-norm over +-3 w), and
the correlations are summed over each segment. The sum's null distribution is
the same sum on curves parallel to the curve, 4 w + 4 px and farther away on
both sides, in the same photo: texture and JPEG are in it, as they are under
the wire. The statistic is a z-score in those units (no pixels, no gray
levels). A segment counts as seen by it when

- z >= MATCHED_Z_MIN in the wire's polarity (the sign the segments the
  station map does see give it), and
- the largest z over offsets -2w..2w lies within ON_TOL (1 w) of the curve:
  the curve is on the line, not on its flank.

Only segments the station map calls empty are added: a ridge beside the
curve stays beside, and a hypothesis the map sees nowhere keeps its refusal
(a polarity from noise alone would let the filter confirm noise).

Chosen and checked in `benchmarks/mf_support_probe.py` (its docstring has
the rule and the threshold's reasoning) before it entered the estimator.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["MATCHED_Z_MIN", "matched_segments", "segment_z"]

MATCHED_Z_MIN = 4.0  # one-sided Gaussian tail 3e-5 per segment
NEAR_STEPS = 8  # offsets -2w..2w in steps of w / 4 (index NEAR_STEPS = the curve)
NULL_CURVES = 40  # parallel curves per side for the null
TEMPLATE_HALF_WIDTHS = 3.0
NULL_GAP_WIDTHS = 4.0  # the null curves start this many w (+ 4 px) from the curve


def _sample(gray: np.ndarray, pts_px: np.ndarray) -> np.ndarray:
    """Bilinear samples of `gray` at points (..., 2) (x, y); replicated borders."""
    shape = pts_px.shape[:-1]
    flat = pts_px.reshape(-1, 2).astype(np.float32)
    n = len(flat)
    cols = 4096
    rows = max(-(-n // cols), 1)
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n], my[:n] = flat[:, 0], flat[:, 1]
    out = cv2.remap(
        np.ascontiguousarray(gray, np.float32),
        mx.reshape(rows, cols),
        my.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return out.ravel()[:n].reshape(shape)


def line_template(width_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(offsets px, weights): the wire's line-spread function, zero-mean and
    unit-norm, so a flat or linear background answers ~0 and the noise of
    the response is the pixel noise."""
    half = np.ceil(TEMPLATE_HALF_WIDTHS * width_px)
    u = np.arange(-half, half + 1.0)
    t = np.exp(-0.5 * (u / width_px) ** 2)
    t -= t.mean()
    return u, t / np.linalg.norm(t)


def segment_z(
    gray: np.ndarray,
    pts_px: np.ndarray,
    normals: np.ndarray,
    segment: np.ndarray,
    n_segments: int,
    width_px: float,
) -> np.ndarray:
    """(n_segments, 2 NEAR_STEPS + 1) matched-filter z of each segment at
    offsets -2w..2w across the curve (column NEAR_STEPS: on the curve); NaN
    rows for segments with fewer than 5 stations. `pts_px`, `normals`: the
    stations (1 px apart); `segment`: each station's segment index."""
    u, tmpl = line_template(width_px)
    near = np.arange(-NEAR_STEPS, NEAR_STEPS + 1) * (2.0 * width_px / NEAR_STEPS)
    gap = int(NULL_GAP_WIDTHS * width_px) + 4
    # Per station, the template's response at the near offsets (sampled
    # there) and on the null curves, whose offsets and taps are whole pixels:
    # one profile 1 px apart across the band serves all of them.
    q = (
        pts_px[:, None, None, :]
        + (near[:, None] + u[None, :])[None, :, :, None] * normals[:, None, None, :]
    )
    near_resp = _sample(gray, q) @ tmpl  # (stations, near)
    reach = gap + NULL_CURVES - 1 + int(u[-1])
    v = np.arange(-reach, reach + 1, dtype=float)
    band = _sample(gray, pts_px[:, None, :] + v[None, :, None] * normals[:, None, :])
    resp = (
        np.lib.stride_tricks.sliding_window_view(band, len(u), axis=1) @ tmpl
    )  # offset v[j] - u[0]
    centre = reach + int(u[0])  # index in resp of offset 0
    far_idx = centre + gap + np.arange(NULL_CURVES)
    far_resp = np.concatenate([resp[:, far_idx], resp[:, 2 * centre - far_idx]], axis=1)
    z = np.full((n_segments, len(near)), np.nan)
    for i in range(n_segments):
        m = segment == i
        if m.sum() < 5:
            continue
        null = far_resp[m].sum(axis=0)
        med = float(np.median(null))
        sd = 1.4826 * float(np.median(np.abs(null - med)))
        z[i] = (near_resp[m].sum(axis=0) - med) / max(sd, 1e-9)
    return z


def matched_segments(
    z: np.ndarray, seen: np.ndarray, empty: np.ndarray, on_tol_widths: float
) -> np.ndarray:
    """Bool per segment: seen by the matched filter (module docstring) among
    the `empty` ones, the polarity taken from the `seen` ones (all False
    when none is seen). `z` from `segment_z`; `on_tol_widths`: how far (in
    w) from the curve the filter's peak may lie."""
    seen = np.asarray(seen, bool)
    if not seen.any() or not np.isfinite(z[seen, NEAR_STEPS]).any():
        return np.zeros(len(z), bool)
    polarity = 1.0 if np.nansum(z[seen, NEAR_STEPS]) >= 0 else -1.0
    zz = np.where(np.isfinite(z), polarity * z, -np.inf)
    peak = np.argmax(zz, axis=1)
    tol = int(round(on_tol_widths * NEAR_STEPS / 2.0))
    return (
        (zz[:, NEAR_STEPS] >= MATCHED_Z_MIN)
        & (np.abs(peak - NEAR_STEPS) <= tol)
        & np.asarray(empty, bool)
    )
