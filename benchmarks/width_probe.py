"""Does a blend of two wires show as a wider line? Per segment, the winner's
single-line width.

For each scene (FAMILY:SEED:INDEX as in `families.py`, exact inputs) it
measures the scene at the defaults and fits, to each segment's mean gray
profile across the winning curve (`_refine.segment_gray_profiles`), one
Gaussian line of free centre and free std plus a straight background, by
least squares on a grid (centre within 2 line-spread stds of the curve, std
0.4-4 times the thresholds' unit `lsf_std_px`, 70 steps). It prints per
segment the std over the unit (`^`: at the grid's top; `*`: a segment not
on a ridge) and the lower end of its Delta chi-square = 1 interval.

Two wires closer than the blur merge into one wider line: equal lines d
apart read as a std of sqrt(sigma^2 + d^2 / 4), 1.55 sigma at d = 1 FWHM.
The probe asks whether that widening tells the blends that read ok on a
wrong curve from right answers beside a neighbour. Session 25's answer
(`results/experiments/joint_end_test_session24.md`, section 5): it does not;
crossings, clutter and occlusion edges widen right answers' segments as
much.

Run: `python benchmarks/width_probe.py 2:54:68 1:54:13` (prints only).
"""

from __future__ import annotations

import argparse

import broad_set as bs
import families as F
import numpy as np

import sagjax
import sagjax._refine as RF

STD_FACTORS = np.geomspace(0.4, 4.0, 70)
CENTRE_STEP_PX = 0.05


def fit_width(u: np.ndarray, y: np.ndarray, noise: float, unit_px: float):
    """(best std, lower end of its 1-sigma interval, at the grid's top), in units of unit_px."""
    centres = np.arange(-2.0 * unit_px, 2.0 * unit_px + 1e-9, CENTRE_STEP_PX)
    chi2 = np.full(len(STD_FACTORS), np.inf)
    base = np.stack([np.ones_like(u), u], axis=1)
    for k, s in enumerate(unit_px * STD_FACTORS):
        for c in centres:
            a = np.column_stack([base, np.exp(-0.5 * ((u - c) / s) ** 2)])
            coef, *_ = np.linalg.lstsq(a, y, rcond=None)
            chi2[k] = min(chi2[k], float(np.sum((a @ coef - y) ** 2)) / noise**2)
    k = int(np.argmin(chi2))
    inside = STD_FACTORS[chi2 - chi2[k] <= 1.0]
    return STD_FACTORS[k], inside.min(), k == len(STD_FACTORS) - 1


def probe(family: int, seed: int, i: int) -> None:
    spec = F.specs_of(family, i + 1, seed)[i]
    scene = F.render_of(family, spec, F.RENDER_SEED_STRIDE * seed + i)
    gray = scene.gray()
    m = sagjax.measure(dict(scene.record, image=f"f{family}_{i:03d}.jpg"), image=gray)
    if m.fit is None:
        print(f"f{family} s{seed} #{i}: {m.status} (no fit)")
        return
    st = m.fit.hypotheses[m.fit.choice.index].stations
    u, prof, noise = RF.segment_gray_profiles(gray, st)
    fits = [
        fit_width(u, prof[s], noise[s], st.lsf_std_px)
        if np.all(np.isfinite(prof[s])) and np.isfinite(noise[s])
        else None
        for s in range(RF.N_SEGMENTS)
    ]
    truth = np.asarray(scene.truth["centreline_px"], float)
    rms = bs.curve_rms(m.curve_px, truth)["rms_px"] if m.curve_px is not None else np.nan
    best = " ".join(
        "  -  "
        if f is None
        else f"{f[0]:.2f}{'^' if f[2] else ''}{'*' if st.segments[j] != RF.SEG_ON else ''}"
        for j, f in enumerate(fits)
    )
    low = " ".join("  -  " if f is None else f"{f[1]:.2f}" for f in fits)
    print(
        f"f{family} s{seed} #{i} {m.status} rms {rms:.2f} px unit {st.lsf_std_px:.2f} px\n"
        f"  std/unit {best}\n  lower    {low}",
        flush=True,
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenes", nargs="+", help="FAMILY:SEED:INDEX")
    for s in ap.parse_args(argv).scenes:
        f, seed, i = map(int, s.split(":"))
        probe(f, seed, i)


if __name__ == "__main__":
    main()
