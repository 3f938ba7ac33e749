"""Probe (issue 10, items 1-2): does the station map's scale hide a wire
that runs 1.5-3 blur FWHM from a neighbour?

The hypothesis sweep (`_refine._sweep_seeds`) looks for every ridge parallel
to the seed on the station map, whose Gaussian scale is a fixed
`STATION_SIGMA_PX` = 1.2 px. A sub-pixel wire of line-spread std w then
reads as a ridge of std sqrt(1.2^2 + w^2): two wires closer than about twice
that merge into one ridge, so for sharp wires (w ~ 0.5 px) the map cannot
separate conductors ~2.5 px apart that the photo itself resolves.

For one noisy trial of `coverage.py` (family 2, rebuilt from its own random
stream with `coverage.trial_inputs`) this runs `sagjax.measure` (defaults)
with the sweep instrumented: at every call it also sweeps the same curves on
a sharper map (`--sigma`, default 0.6 px) and prints, for the sweep maxima
of both maps, the RMS distance (px) of each maximum's curve to the true
wire and to every other conductor of the scene. With `--use-sharp` the
sharp maxima are added to the hypothesis starts (then refined and judged as
usual) and the hypotheses are printed with their distances; `--exact` also
measures with the exact clicks.

Session 27 (results/experiments/wrong_anatomy_session27.md): on f2 seed 34
#159 the sharp sweep has a maximum 0.6 px from the truth that the 1.2 px
sweep lacks, but refining it on the 1.2 px map pulls it 2.4 px away, and
main is ok on the neighbour even with the exact clicks. On 12 other noisy
wrong answers of seeds 32-34 the sharp sweep has a maximum within 1 px of
the truth that the 1.2 px sweep lacks in 2 (s33 #191, s34 #336); in 4 more
the 1.2 px sweep has one itself (s32 #133, #195, s33 #157, s34 #343, 0.7-1.0
px), and the refinement on the 1.2 px map carries it onto the neighbour or
the blend. The scale limits the refinement, not only the sweep.

Run: `python benchmarks/sharp_sweep_probe.py SEED INDEX [--sigma 0.6]
[--use-sharp] [--exact]` (prints only).
"""

from __future__ import annotations

import argparse

import broad_set as bs
import coverage as cov
import numpy as np

import sagjax
import sagjax._refine as RF


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("seed", type=int)
    ap.add_argument("index", type=int)
    ap.add_argument("--sigma", type=float, default=0.6, help="sharp map's scale (px)")
    ap.add_argument("--use-sharp", action="store_true", help="add the sharp maxima as starts")
    ap.add_argument("--exact", action="store_true", help="also measure with the exact clicks")
    a = ap.parse_args()
    spec = cov.specs_of(2, a.index + 1, a.seed)[a.index]
    _, scene, _, _, rec, _ = cov.trial_inputs(2, spec, a.seed, a.index)
    gray = scene.gray()
    truth = np.asarray(scene.truth["centreline_px"], float)
    others = [
        np.asarray(c["centreline_px"], float)
        for c in scene.truth["clutter_conductors"]
        if len(c["centreline_px"])
    ]

    def apart(curve) -> str:
        """RMS px to the truth, then to each other conductor."""
        d = [bs.curve_rms(curve, c)["rms_px"] for c in (truth, *others)]
        return " ".join(f"{x:.1f}" for x in d)

    plain = RF._sweep_seeds

    def instrumented(p, fine, k0, ends, reach):
        ks = plain(p, fine, k0, ends, reach)
        tm, _ = RF._fine_maps(p, [p.curve(k0, ends)], reach)(a.sigma)
        sharp = plain(p, RF.tiled_maps(tm), k0, ends, reach)
        print(f"  sweep {RF.STATION_SIGMA_PX:g} px:", [apart(p.curve(k, ends)) for k in ks])
        print(f"  sweep {a.sigma:g} px:", [apart(p.curve(k, ends)) for k in sharp])
        return ks + sharp if a.use_sharp else ks

    print("distances: px RMS to [truth, other conductors ...]")
    RF._sweep_seeds = instrumented
    try:
        m = sagjax.measure(rec, image=gray)
    finally:
        RF._sweep_seeds = plain
    print(m.status, m.diagnostics.get("choice_reason"), "winner:", apart(m.curve_px))
    for j, h in enumerate(m.fit.hypotheses):
        print(
            f"  {j} {h.source:8s} support {h.support:.2f} click chi2 {h.click_chi2:.2f} "
            f"{apart(h.curve_px)} {h.stations.segments.tolist()}"
        )
    if a.exact:
        exact = dict(rec, ends_px=[truth[0].tolist(), truth[-1].tolist()])
        m = sagjax.measure(exact, image=gray)
        print("exact clicks:", m.status, m.diagnostics.get("choice_reason"), apart(m.curve_px))


if __name__ == "__main__":
    main()
