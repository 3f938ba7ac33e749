"""Per-scene probe of the wire evidence along the TRUE centreline of a scene
family scene: what the segment statistic and the wire points see, next to
what the truth allows.

For each scene (family, seed, index as in `families.py`) it prints

- the truth's matched-filter SNR per segment (`synth.support`) and the
  segment statistic (`_refine.segment_snr`) of the true curve on the
  edge-penalised ridge map at each of `--sigmas` (px): is a faint wire lost
  to the statistic or to the photo?
- the estimator's status and reason, and its wire points' scatter about the
  fitted curve and about the true centreline (plain and robust RMS: median
  squared offset / 0.455), with the curve's own RMS to the truth: is a
  `scatter` refusal the curve's fault or the points' noise?

This is the probe behind `results/experiments/segment_scales.md`.

Run: `python benchmarks/segment_probe.py 2:13:32 2:13:119 [--sigmas 1.2 2.0]`
(FAMILY:SEED:INDEX ...; prints only, writes nothing).
"""

from __future__ import annotations

import argparse
from functools import partial

import broad_set as bs
import families as F
import numpy as np

import sagjax
import sagjax._evidence as ev
import sagjax._refine as RF
from sagjax.synth.support import supportability


def robust_rms(x: np.ndarray) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.median(x**2) / 0.4549)) if len(x) >= 4 else float("nan")


def ridge_maps(gray: np.ndarray, curve_px: np.ndarray, sigmas_px) -> dict[float, RF.Maps]:
    """Station-style ridge maps (edge-penalised) on the tiles along a curve."""
    H, W = gray.shape
    keys = ev.tiles_near_points(curve_px, RF.PROFILE_HALF_PX + 4.0, (H, W))
    slots = 4 * (-(-H // ev.TILE_PX) + -(-W // ev.TILE_PX))
    return {
        s: RF.tiled_maps(
            ev.build_tiled_map(
                gray,
                keys,
                partial(ev.ridge_response, sigma_px=s),
                ev.ridge_margin_px(s),
                min_slots=slots,
            )
        )
        for s in sigmas_px
    }


def probe(family: int, seed: int, i: int, sigmas_px) -> str:
    spec = F.specs_of(family, i + 1, seed)[i]
    scene = F.render_of(family, spec, F.RENDER_SEED_STRIDE * seed + i)
    gray = scene.gray()
    sup = supportability(scene, gray)
    truth = np.asarray(scene.truth["centreline_px"], float)
    m = sagjax.measure(dict(scene.record, image=f"f{family}_{i:03d}.jpg"), image=gray)
    st = m.fit.stations
    lsf = st.lsf_std_px if np.isfinite(st.lsf_std_px) else sup["blur_fwhm_px"] / 2.355
    lines = [
        f"f{family} seed {seed} #{i}: {gray.shape[1]}x{gray.shape[0]}, blur FWHM "
        f"{sup['blur_fwhm_px']:.2f} px, supportable {sup['supportable']}; "
        f"{m.status}/{m.diagnostics.get('choice_reason') or '-'}, measured LSF std {lsf:.2f} px",
        "  matched-filter SNR per segment: " + " ".join(f"{v:5.1f}" for v in sup["segment_snr"]),
    ]
    for s, maps in ridge_maps(gray, truth, sigmas_px).items():
        v = RF.segment_snr(maps, truth, RF.ON_TOL_WIDTHS * lsf, gray.shape)
        share = np.mean(v >= RF.SEGMENT_SNR_MIN)
        lines.append(
            f"  segment statistic, true curve, {s:g} px map:  "
            + " ".join(f"{x:5.1f}" for x in v)
            + f"   (>= {RF.SEGMENT_SNR_MIN:g} in {share:.2f})"
        )
    ok = np.isfinite(st.offsets_px)
    pts = st.points_px[ok] + st.offsets_px[ok, None] * st.normals[ok]
    to_truth = bs.polyline_distance_px(pts, truth)
    curve_rms = bs.curve_rms(m.fit.curve_px, truth)["rms_px"]  # families.py's "right" measure
    lines.append(
        f"  wire points: {ok.sum()} of {len(ok)}; about the curve RMS {st.residual_rms_px:.2f} / "
        f"robust {robust_rms(st.offsets_px):.2f} px; about the truth robust "
        f"{robust_rms(to_truth):.2f} px; curve to truth RMS {curve_rms:.2f} px; "
        f"scatter limit {0.5 * lsf:.2f} px"
    )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+", help="FAMILY:SEED:INDEX")
    ap.add_argument("--sigmas", type=float, nargs="+", default=[RF.STATION_SIGMA_PX, 2.0])
    args = ap.parse_args(argv)
    for s in args.scenes:
        family, seed, i = (int(x) for x in s.split(":"))
        print(probe(family, seed, i, args.sigmas), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
