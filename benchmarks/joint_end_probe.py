"""Would a shape-aware end test tell the wires apart? Each hypothesis's ends
judged with every stated input free.

The conductor choice (`sagjax._conductor.choose`) compares hypotheses by the
across-wire part of their ends' shift from the clicks (`click_chi2`): an
along-wire slide is left free because the ranges, the levelling and the
camera set the catenary's shape, and when they are off the clicked wire's
own ends slide along it. `end_slide.py` measured, by finite differences of
the whole fit on one record, how much of a slide the stated sigmas explain.
This probe asks the same of every hypothesis of a scene in one step: it
solves the measurement model of `sagjax._uncertainty` (`joint_optimum`: the
hypothesis's wire points, every stated input free within its prior) and
reports the prior chi-square at that optimum, of the ends alone and of all
inputs (the wire-bias terms included): how far the inputs must stretch for
that wire to be the clicked one. Beside it, the choice's own click
chi-square and the full end chi-square (along-wire slide counted as click
noise, the model taken as exact).

Scenes: `F:SEED:INDEX` as in `families.py` (exact inputs), or
`n:SEED:INDEX` for a family-2 noisy trial of `coverage.py` (inputs perturbed
by their stated uncertainties). Prints only; the session-24 write-up
(`results/experiments/joint_end_test_session24.md`) quotes its output.

Run: `python benchmarks/joint_end_probe.py 1:55:96 n:31:153`
"""

from __future__ import annotations

import argparse
import types

import broad_set as bs
import coverage as C
import families as F
import numpy as np

import sagjax
import sagjax._measure as M
import sagjax._refine as RF
import sagjax._uncertainty as U


def input_chi2(h, rec, camera, model: str) -> tuple[float, float]:
    """(ends, all inputs) prior chi-square at the joint optimum for h's wire
    points; NaN where h has fewer than 10 wire points."""
    fit = types.SimpleNamespace(k=h.k, stations=h.stations, ends_px=h.ends_px, model=model)
    problem, theta, _, _ = U.joint_optimum(fit, rec, camera)
    if np.sum(np.asarray(problem.weights) > 0) < 10:
        return float("nan"), float("nan")
    pr = np.asarray(U.prior_residuals(problem, theta))
    return float(np.sum(pr[U._ENDS] ** 2)), float(np.sum(pr**2))


def scene_of(tag: str):
    """(record, gray, true centreline px, label) of one scene tag."""
    kind, seed, i = tag.split(":")
    seed, i = int(seed), int(i)
    if kind == "n":
        _, scene, _, _, rec, _ = C.trial_inputs(2, C.specs_of(2, i + 1, seed)[i], seed, i)
        label = f"noisy f2 seed {seed} #{i}"
    else:
        family = int(kind)
        spec = F.specs_of(family, i + 1, seed)[i]
        scene = F.render_of(family, spec, F.RENDER_SEED_STRIDE * seed + i)
        rec = dict(scene.record, image=f"f{family}_{i:03d}.jpg")
        label = f"f{family} seed {seed} #{i}"
    truth = np.asarray(scene.truth["centreline_px"], float)
    return rec, scene.gray(), truth, f"{label}: true sag {scene.truth['sag_m']:.3f} m"


def probe(tag: str) -> None:
    rec, gray, truth, label = scene_of(tag)
    print(label)
    seen = {}
    original_refine, original_choose = M._measure_refine, RF.choose

    def keeping_refine(r, g, camera, model, grid_ratio):
        seen.update(rec=r, camera=camera, model=model)  # the parsed record the fit sees
        return original_refine(r, g, camera, model, grid_ratio)

    def reporting_choose(hyps):
        ch = original_choose(hyps)
        for j, h in enumerate(hyps):
            rms = bs.curve_rms(h.curve_px, truth)["rms_px"]  # families.py's "right" measure
            mark = "*" if j == ch.index else ("r" if j in ch.competitors else " ")
            ends, every = input_chi2(h, seen["rec"], seen["camera"], seen["model"])
            print(
                f"  h{j}{mark} sag {h.sag_m:7.3f} m, {rms:6.2f} px off, support {h.support:.2f}; "
                f"click chi2 {h.click_chi2:5.2f}, full end chi2 {h.end_chi2:5.2f}; "
                f"joint: ends {ends:5.2f}, all inputs {every:5.2f}"
            )
        print(f"  choice: {ch.status}/{ch.reason or '-'} (h{ch.index})")
        return ch

    M._measure_refine, RF.choose = keeping_refine, reporting_choose
    try:
        m = sagjax.measure(rec, image=gray)
    finally:
        M._measure_refine, RF.choose = original_refine, original_choose
    rms = bs.curve_rms(m.fit.curve_px, truth)["rms_px"]
    print(f"  final: {m.status}/{m.diagnostics.get('choice_reason') or '-'}, {rms:.2f} px off")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+", help="F:SEED:INDEX or n:SEED:INDEX")
    for tag in ap.parse_args(argv).scenes:
        probe(tag)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
