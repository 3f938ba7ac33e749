"""Per-scene probe of the conductor choice: every hypothesis against the truth.

For each scene (family, seed, index as in `families.py`) it prints

- the other conductors' distance to the true centreline, in 16 parts of the
  span (is a neighbour close, converging, crossing?);
- every refined hypothesis as `_conductor.choose` saw it: sag, RMS distance
  to the true centreline, click chi-square (across-wire) and the full end
  chi-square (along-wire slide included), support share, the per-segment
  states (1 on a ridge, -1 beside one, 0 none) and, for each segment that
  reads beside, the states of its two halves judged alone (32 parts, same
  test): a ridge beside over part of a segment (a texture blob, a converging
  wire) shows as one half on, one beside;
- the choice (status/reason, which hypothesis won) and the final status.

This is the probe behind `results/experiments/beside_halves_session23.md`.

Run: `python benchmarks/choice_probe.py 2:54:56 2:56:8` (FAMILY:SEED:INDEX ...;
prints only, writes nothing).
"""

from __future__ import annotations

import argparse

import broad_set as bs
import families as F
import numpy as np

import sagjax
import sagjax._refine as RF


def half_states(st: RF.StationReport, curve_px: np.ndarray, gray: np.ndarray) -> np.ndarray:
    """(N_SEGMENTS, 2) states of each segment's halves on the station map of
    the measurement (edge-penalised ridge at STATION_SIGMA_PX)."""
    from segment_probe import ridge_maps

    maps = ridge_maps(gray, curve_px, [RF.STATION_SIGMA_PX])[RF.STATION_SIGMA_PX]
    pts, nrm, tf = RF.segment_stations(curve_px)
    offs, prof = RF.profiles_at(maps, pts, nrm, RF.N_PROFILE_OFFSETS)
    seg = RF.segment_of(tf)
    second = tf * RF.N_SEGMENTS - seg >= 0.5
    out = []
    for half in (False, True):
        # Each half's stations stand for their whole segment, so that
        # `_segments` judges the halves against the halves' own null.
        sel = second == half
        state, _ = RF._segments(
            offs, prof[sel], (seg[sel] + 0.5) / RF.N_SEGMENTS, RF.SEGMENT_SNR_MIN, st.lsf_std_px
        )
        out.append(state)
    return np.stack(out, axis=1)


def probe(family: int, seed: int, i: int) -> None:
    spec = F.specs_of(family, i + 1, seed)[i]
    scene = F.render_of(family, spec, F.RENDER_SEED_STRIDE * seed + i)
    gray = scene.gray()
    truth = np.asarray(scene.truth["centreline_px"], float)
    print(f"f{family} seed {seed} #{i}: true sag {scene.truth['sag_m']:.3f} m")
    for c in scene.truth["clutter_conductors"]:
        cp = np.asarray(c["centreline_px"], float).reshape(-1, 2)
        d = bs.polyline_distance_px(truth, cp)
        parts = " ".join(f"{np.median(x):.1f}" for x in np.array_split(d, RF.N_SEGMENTS))
        print(f"  {c['kind']:>9} px from the wire: {parts}")
    original = RF.choose

    def reporting_choose(hyps):
        ch = original(hyps)
        for j, h in enumerate(hyps):
            st = h.stations
            rms = bs.curve_rms(h.curve_px, truth)["rms_px"]  # families.py's "right" measure
            mark = "*" if j == ch.index else ("r" if j in ch.competitors else " ")
            beside = np.flatnonzero(st.segments == RF.SEG_BESIDE)
            # The halves need the curve's own ridge map: only where a segment reads beside.
            halves = (
                half_states(st, np.asarray(h.curve_px, float), gray)[beside].tolist()
                if len(beside)
                else []
            )
            print(
                f"  h{j}{mark} sag {h.sag_m:.3f} m, {rms:5.2f} px off, click chi2 {h.click_chi2:5.2f}, "
                f"end chi2 {h.end_chi2:5.2f}, support {h.support:.2f}, {h.source}\n"
                f"      segments {st.segments.tolist()}; beside {beside.tolist()} halves {halves}"
            )
        print(
            f"  choice: {ch.status}/{ch.reason or '-'} (h{ch.index}), confidence {ch.confidence:.2f}"
        )
        return ch

    RF.choose = reporting_choose
    try:
        m = sagjax.measure(dict(scene.record, image=f"f{family}_{i:03d}.jpg"), image=gray)
    finally:
        RF.choose = original
    rms = bs.curve_rms(m.fit.curve_px, truth)["rms_px"]
    print(
        f"  final: {m.status}/{m.diagnostics.get('choice_reason') or '-'}, {rms:.2f} px off: {m.message[:160]}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+", help="FAMILY:SEED:INDEX")
    args = ap.parse_args(argv)
    for s in args.scenes:
        probe(*(int(x) for x in s.split(":")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
