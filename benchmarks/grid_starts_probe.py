"""Probe (issue 10, item 1): where does the true wire rank among the coarse
grids' maxima when the estimator loses it?

A refusal `no_evidence`/`partial_evidence` with the candidate hundreds of
pixels from the wire means that no hypothesis started near it. The starts
come from the coarse grids over the sag ratio through the clicked ends: the
isotropic grid's best and its single rival (`_refine._rival_peak`), and in a
second pass the oriented grid's best (`_refine._oriented_start`). For each
scene or trial named, this computes both grids exactly as the estimator does
(same reduced photo, maps, samples and clicks) and prints every local
maximum down to HYP_MIN_SHARE of its grid's best, highest first, with its
share and the RMS distance (px, full resolution) of its grid curve to the
true wire; `*` marks the maxima within `--near` px.

Session 28 (results/experiments/grid_starts_session28.md): on family 2
seed 62, #19's wire is the isotropic grid's 3rd maximum (0.987 of the best,
a deep curve through sky texture), #84's the oriented grid's 3rd (0.993);
the rival slot went to a shoulder of the best's own peak. Of 28 noisy
trials of seed 34 refused with the candidate > 20 px off, 4 have the wire
first in a grid (a start already, refused all the same: faint), 5 among
the 2nd-6th maxima of one grid, and 19 lower or nowhere (`--near` 3 px).
Variant GM (a second pass from each grid's next two distinct maxima, branch
`variant-gm`) measured those scenes right but changed no answer on fresh
families seed 64, and was not adopted.

Run (prints only):
  python benchmarks/grid_starts_probe.py families F SEED INDEX [INDEX ...]
  python benchmarks/grid_starts_probe.py noisy SEED INDEX [INDEX ...]
(noisy: a trial of `coverage.py`, family 2, rebuilt from its own random stream).
"""

from __future__ import annotations

import argparse

import broad_set as bs
import coverage as cov
import families as fams
import jax
import numpy as np

import sagjax._refine as RF
from sagjax._camera import camera_from_dict
from sagjax._measure import prepare


def inputs(kind: str, family: int, seed: int, i: int):
    """(record, gray, true centreline) of a families scene or a noisy trial."""
    if kind == "families":
        spec = fams.specs_of(family, i + 1, seed)[i]
        scene = fams.render_of(family, spec, fams.RENDER_SEED_STRIDE * seed + i)
        rec = scene.record
    else:
        spec = cov.specs_of(2, i + 1, seed)[i]
        _, scene, _, _, rec, _ = cov.trial_inputs(2, spec, seed, i)
    return rec, scene.gray(), np.asarray(scene.truth["centreline_px"], float)


def grids(rec: dict, gray: np.ndarray):
    """(ratios, isotropic J, oriented J, curve of ratio index j, the rival
    separation in ratio), from the estimator's own coarse stage."""
    rec, g, cam = prepare(dict(rec, image="probe.jpg"), image=gray)
    p = RF._problem(
        g,
        camera_from_dict(cam),
        rec.ends_px,
        rec.ranges_m,
        "catenary",
        rec.click_sigma_px,
        rec.roll_deg,
        rec.pitch_deg,
    )
    seed = RF._coarse_seed(p, None)
    c = RF._coarse_evidence(p)
    J_or = RF._oriented_grid(p, c, seed.grid_k)
    clicked = np.asarray(p.span.ends_px)
    return (
        seed.grid_ratio,
        seed.grid_fitness,
        J_or,
        (lambda j: p.curve(seed.grid_k[j], clicked)),
        RF._rival_sep_ratio(p, c.f),
    )


def maxima(ratios, J, min_sep) -> list[int]:
    """The best, then `_refine._grid_peaks` down to HYP_MIN_SHARE."""
    best = int(np.argmax(J))
    peaks = RF._grid_peaks(ratios, J, best, min_sep)
    peaks = peaks[J[peaks] >= RF.HYP_MIN_SHARE * max(J[best], 1e-12)]
    return [best, *map(int, peaks)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("kind", choices=["families", "noisy"])
    ap.add_argument(
        "args", type=int, nargs="+", help="families: F SEED INDEX...; noisy: SEED INDEX..."
    )
    ap.add_argument("--near", type=float, default=3.0, help="px RMS: a maximum on the wire")
    ap.add_argument("--show", type=int, default=10, help="maxima printed per grid")
    a = ap.parse_args()
    family, rest = (a.args[0], a.args[1:]) if a.kind == "families" else (2, a.args)
    seed, indices = rest[0], rest[1:]
    for i in indices:
        rec, gray, truth = inputs(a.kind, family, seed, i)
        with jax.enable_x64(True):
            ratios, J, J_or, curve_of, min_sep = grids(rec, gray)
            print(f"{a.kind} f{family} s{seed} #{i} ({gray.shape[1]} x {gray.shape[0]} px)")
            for name, G in (("isotropic", J), ("oriented", J_or)):
                peaks = maxima(ratios, G, min_sep)
                d = [bs.curve_rms(curve_of(j), truth)["rms_px"] for j in peaks]
                on = [r for r, x in enumerate(d) if x <= a.near]
                cells = [
                    f"{ratios[j]:.3f}:{G[j] / G[peaks[0]]:.3f}:{x:.0f}{'*' if x <= a.near else ''}"
                    for j, x in zip(peaks[: a.show], d, strict=False)
                ]
                rank = on[0] + 1 if on else None
                print(f"  {name:9s} {len(peaks):3d} maxima; wire's rank {rank}: " + " ".join(cells))


if __name__ == "__main__":
    main()
