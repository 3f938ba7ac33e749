"""Per-trial probe of the conductor hypotheses of a noisy coverage trial,
next to the truth.

For each trial (family, seed, index as in `coverage.py`: the same scene and
the same perturbed clicks, ranges and camera) it prints the status and, per
hypothesis, its sag, its RMS distance to the true centreline (the measure
behind "ok on a wrong curve"), support, beside segments, its own check,
click chi-square and log-odds against the winner, and the RMS scatter of its
wire points (all of them, and those above the background's own peaks, which
the scatter check reads). Then, along the winner's 16 segments, the signed
offset (px) of the true wire and of every other conductor that comes within
15 px of it: is a wrong answer a blend, a neighbour, or a wire the photo
cannot resolve?

This is the probe behind the noisy-trial account in
`results/experiments/station_null.md`.

Run: `python benchmarks/hypothesis_probe.py 2:24:74 2:24:294`
(FAMILY:SEED:INDEX ...; prints only, writes nothing).
"""

from __future__ import annotations

import argparse

import broad_set as bs
import coverage as cov
import numpy as np

from sagjax import measure
from sagjax._conductor import own_checks

N_SEGMENTS = 16
NEAR_PX = 15.0  # other conductors printed when they come this close to the winner


def offsets_along(curve_px: np.ndarray, other_px: np.ndarray, n: int = N_SEGMENTS) -> np.ndarray:
    """Signed offset (px, along the curve's normal) of the polyline `other_px`
    at the centres of n equal parts of `curve_px`; NaN where it does not pass
    within 30 px across (3 px along)."""
    c = np.asarray(curve_px, float)
    o = np.asarray(other_px, float)
    out = np.full(n, np.nan)
    for k, i in enumerate(np.linspace(0, len(c) - 1, 2 * n + 1)[1::2].astype(int)):
        t = c[min(i + 1, len(c) - 1)] - c[max(i - 1, 0)]
        t /= np.linalg.norm(t)
        d = o - c[i]
        along, across = d @ t, d @ np.array([-t[1], t[0]])
        near = np.abs(along) < 3.0
        if near.any() and np.min(np.abs(across[near])) < 30.0:
            out[k] = across[near][np.argmin(np.abs(across[near]))]
    return out


def probe(family: int, seed: int, i: int) -> str:
    _, scene, _, unc, rec, _ = cov.trial_inputs(
        family, cov.specs_of(family, i + 1, seed)[i], seed, i
    )
    gray = scene.gray()
    m = measure(rec, image=gray, uncertainty="none")
    truth = np.asarray(scene.truth["centreline_px"], float)
    fit = m.fit
    lines = [
        f"f{family} seed {seed} #{i}: {m.status}/{m.diagnostics.get('choice_reason') or '-'}, "
        f"true sag {scene.truth['sag_m']:.3f} m, click sigma {unc['click_sigma_px']:.2f} px, "
        f"LSF std {fit.stations.lsf_std_px:.2f} px (scatter limit {0.5 * fit.stations.lsf_std_px:.2f})"
    ]
    log_odds = fit.choice.detail.get("log_odds", [np.nan] * len(fit.hypotheses))
    for j, h in enumerate(fit.hypotheses):
        _, reason, _ = own_checks(h)
        st = h.stations
        lines.append(
            f"  h{j}{'*' if j == fit.choice.index else ' '} {h.source:6s} sag {h.sag_m:7.3f} m  "
            f"to truth {bs.curve_rms(h.curve_px, truth)['rms_px']:6.2f} px  support {st.support_fraction:.2f}  "
            f"beside {int(np.sum(st.segments == -1)):2d}  check {reason or 'ok':9s}  "
            f"click chi2 {h.click_chi2:5.2f}  log-odds {log_odds[j]:5.2f}  "
            f"scatter {st.residual_rms_px:.2f} / detected {st.detected_rms_px:.2f} px"
        )
    fmt = " ".join
    lines.append(
        "  truth from winner (px):  " + fmt(f"{v:5.1f}" for v in offsets_along(fit.curve_px, truth))
    )
    for k, c in enumerate(scene.truth["clutter_conductors"]):
        o = offsets_along(fit.curve_px, c["centreline_px"])
        if np.isfinite(o).any() and np.nanmin(np.abs(o)) < NEAR_PX:
            lines.append(f"  {c['kind']} {k} from winner (px): " + fmt(f"{v:5.1f}" for v in o))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trials", nargs="+", help="FAMILY:SEED:INDEX, e.g. 2:24:74")
    args = ap.parse_args(argv)
    for t in args.trials:
        family, seed, i = (int(x) for x in t.split(":"))
        print(probe(family, seed, i), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
