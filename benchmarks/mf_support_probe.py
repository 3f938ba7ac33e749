"""Probe (issue 10, item 2): would a gray-image matched filter along each
hypothesis find the faint wire where the station map does not?

The largest loss among the scenes the stated criterion calls supportable is
`partial_evidence` on the right curve (40 of 106 on families seeds 53-59):
the wire is faint in some segments, and the station map's per-segment test
(segment means of the 1.2 px ridge map, stations 8 px apart) does not see
it there. This probe asks what a more sensitive per-segment detector would
change, without touching the estimator:

- For every hypothesis of `sagjax.measure` (main, defaults), stations 1 px
  of arc apart along its curve; at each, the gray profile across the curve
  correlated with a zero-mean, unit-norm Gaussian template of the
  hypothesis's measured line-spread std w (+-3 w); summed per 1/16 of the
  span at 17 offsets -2w..2w and on 80 parallel curves 4w + 4 px and more
  away (the segment's own null, texture included). z = (sum at the curve -
  median of the null) / robust std of the null.
- Polarity: the sign of the summed z over the segments the station map
  sees (none seen: the hypothesis is left as it is).
- A segment the station map does not see (state 0; a `beside` segment stays
  beside) counts as seen when z >= Z_MIN in the wire's polarity and the
  largest z over -2w..2w lies within +-1 w of the curve (ON_TOL_WIDTHS).
  Its support becomes max(old support, seen share of the 16 segments).
- `_conductor.choose` is rerun on the hypotheses so changed. The step after
  the choice (`_conductor.surroundings`: merged or close neighbours, clutter)
  is not rerun: it only refuses more, so a new ok answer here is an upper
  bound on the new ok answers the change would give. Caveat, found after
  the runs: "changed" compares the rerun choice with main's *final* choice,
  which is after that step; a scene main refused there (merged or close
  neighbour, clutter) shows as "ambiguous -> ok" although nothing about it
  changed. Those rows are not gains; the implementation's own runs of
  `families.py` are the measurement
  (results/experiments/matched_filter_session26.md).

The filter was then built into the estimator (variant MF, commits 62ae25c ..
8bfede5) and passed its families rule on fresh seed 61, but on 400 noisy
trials it made 4 of its 14 new ok answers on a wrong curve, and it was
reverted (the write-up has the numbers). The filter's arithmetic lives here
again, as it did when these rows were made.

Z_MIN = 4.0 was fixed before any run of this script (a per-segment
one-sided Gaussian tail of 3e-5; the station map's test uses 3.5 on a
coarser statistic).

Run: `python benchmarks/mf_support_probe.py --family F --seed S [--n 120]
[--only I,I] [--summary]`; rows to
results/experiments/mf_support_probe_f{F}_seed{S}.jsonl, one per
scene, appended (a rerun skips scenes already there), and a summary table
printed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import broad_set as bs  # noqa: E402
import families as F  # noqa: E402
from _common import RESULTS  # noqa: E402

import sagjax  # noqa: E402
from sagjax import _conductor as C  # noqa: E402
from sagjax import _refine as RF  # noqa: E402
from sagjax.synth.support import _sample, supportability  # noqa: E402  (bilinear samples)

Z_MIN = 4.0
NEAR_STEPS = 8  # offsets -2w..2w in steps of w / 4
NULL_CURVES = 40  # per side


def segment_z(gray: np.ndarray, curve_px: np.ndarray, w_px: float) -> np.ndarray:
    """(16, 2 NEAR_STEPS + 1) matched-filter z per segment at offsets -2w..2w.

    The stations span the whole arc, not `_refine.stations_along`'s 3-97 %:
    the stored rows were made so, and the reverted estimator version (which
    used `stations_along`) differed from this only there."""
    c = np.asarray(curve_px, float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    ss = np.arange(0.0, s[-1], 1.0)
    pts = np.stack([np.interp(ss, s, c[:, k]) for k in (0, 1)], 1)
    tan = np.gradient(pts, axis=0)
    tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
    nrm = np.stack([-tan[:, 1], tan[:, 0]], 1)
    seg = RF.segment_of(ss / max(s[-1], 1e-9))
    u = np.arange(-np.ceil(3 * w_px), np.ceil(3 * w_px) + 1)
    tmpl = np.exp(-0.5 * (u / w_px) ** 2)
    tmpl -= tmpl.mean()
    tmpl /= np.linalg.norm(tmpl)
    near = np.arange(-NEAR_STEPS, NEAR_STEPS + 1) * (2.0 * w_px / NEAR_STEPS)
    far = int(4 * w_px) + 4 + np.arange(NULL_CURVES, dtype=float)
    offs = np.concatenate([near, far, -far])
    z = np.full((RF.N_SEGMENTS, len(near)), np.nan)
    for i in range(RF.N_SEGMENTS):
        m = seg == i
        if m.sum() < 5:
            continue
        p = (
            pts[m][None, :, None, :]
            + (offs[:, None, None, None] + u[None, None, :, None]) * nrm[m][None, :, None, :]
        )
        tot = (_sample(gray, p) @ tmpl).sum(axis=1)
        null = tot[len(near) :]
        med = np.median(null)
        sd = 1.4826 * np.median(np.abs(null - med))
        z[i] = (tot[: len(near)] - med) / max(sd, 1e-9)
    return z


def mf_hypothesis(h, z: np.ndarray):
    """h with segments seen by the matched filter added (module docstring)."""
    st = h.stations
    seg = np.asarray(st.segments)
    on = seg == RF.SEG_ON
    if not on.any() or not np.isfinite(z[on, NEAR_STEPS]).any():
        return h, 0
    pol = 1.0 if np.nansum(z[on, NEAR_STEPS]) >= 0 else -1.0
    zz = np.where(np.isfinite(z), pol * z, -np.inf)
    peak = np.argmax(zz, axis=1)
    tol = int(round(RF.ON_TOL_WIDTHS * NEAR_STEPS / 2.0))
    mf = (zz[:, NEAR_STEPS] >= Z_MIN) & (np.abs(peak - NEAR_STEPS) <= tol) & (seg == RF.SEG_NONE)
    if not mf.any():
        return h, 0
    new_seg = np.where(mf, RF.SEG_ON, seg)
    support = max(float(st.support_fraction), float(np.mean(new_seg == RF.SEG_ON)))
    st2 = dataclasses.replace(st, segments=new_seg, support_fraction=support)
    return dataclasses.replace(h, stations=st2), int(mf.sum())


def run(fam: int, seed: int, i: int, spec) -> dict:
    scene = F.render_of(fam, spec, F.RENDER_SEED_STRIDE * seed + i)
    gray = np.ascontiguousarray(scene.gray(), np.float32)
    truth = np.asarray(scene.truth["centreline_px"], float)
    sup = supportability(scene, gray)
    m = sagjax.measure(dict(scene.record, image=f"f{fam}_{i:03d}.jpg"), image=gray)
    fit = getattr(m, "fit", None)
    row = {
        "family": fam,
        "seed": seed,
        "index": i,
        "supportable": sup["supportable"],
        "status": m.status,
    }
    if fit is None or not getattr(fit, "hypotheses", None):
        return row | {"new_status": m.status, "changed": False}
    hyps = list(fit.hypotheses)
    rms = [bs.curve_rms(h.curve_px, truth)["rms_px"] for h in hyps]
    new, added = [], []
    for h in hyps:
        h2, k = mf_hypothesis(h, segment_z(gray, h.curve_px, float(h.stations.lsf_std_px)))
        new.append(h2)
        added.append(k)
    old_i = fit.choice.index
    ch = C.choose(new)
    same = ch.index == old_i and ch.status == fit.choice.status and ch.reason == fit.choice.reason
    # Unchanged choice: main's final status (its surroundings step included).
    new_status = m.status if same else ch.status
    return row | {
        "rms": rms[old_i],
        "new_status": new_status,
        "new_reason": ch.reason,
        "new_rms": rms[ch.index],
        "changed": not same,
        "surroundings_not_rerun": bool(not same and ch.status == "ok"),
        "mf_segments_added": added,
        "supports": [float(h.stations.support_fraction) for h in hyps],
        "new_supports": [float(h.stations.support_fraction) for h in new],
    }


def summary(rows: list[dict]) -> str:
    def counts(key_status, key_rms):
        ok = [r for r in rows if r[key_status] == "ok"]
        wrong = sum(r.get(key_rms, 0) > 1.0 for r in ok)
        right = len(ok) - wrong
        sup_right = sum(r.get(key_rms, 9) <= 1.0 for r in ok if r["supportable"])
        return len(ok), wrong, right, sup_right

    n_sup = sum(r["supportable"] for r in rows)
    a = counts("status", "rms")
    b = counts("new_status", "new_rms")
    lines = [
        f"{len(rows)} scenes, {n_sup} supportable",
        "| | ok | ok on a wrong curve | right and ok | supportable right and ok |",
        "|---|---|---|---|---|",
        f"| main | {a[0]} | {a[1]} | {a[2]} | {a[3]}/{n_sup} |",
        f"| matched-filter support (upper bound) | {b[0]} | {b[1]} | {b[2]} | {b[3]}/{n_sup} |",
        "",
        "Changed scenes:",
    ]
    for r in rows:
        if r.get("changed"):
            lines.append(
                f"- f{r['family']} #{r['index']}: {r['status']} (rms {r['rms']:.2f}) -> "
                f"{r['new_status']}/{r['new_reason']} (rms {r['new_rms']:.2f})"
                f"{' supportable' if r['supportable'] else ''}"
            )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", type=int, required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--only", default="")
    ap.add_argument("--summary", action="store_true", help="print the stored rows' summary only")
    a = ap.parse_args()
    out = RESULTS / "experiments" / f"mf_support_probe_f{a.family}_seed{a.seed}.jsonl"
    done = {json.loads(x)["index"] for x in out.read_text().splitlines()} if out.exists() else set()
    if not a.summary:
        specs = F.specs_of(a.family, a.n, a.seed)
        idx = [int(x) for x in a.only.split(",")] if a.only else range(a.n)
        for i in idx:
            if i in done:
                continue
            row = run(a.family, a.seed, i, specs[i])
            with out.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(
                json.dumps(
                    {k: row.get(k) for k in ("index", "status", "new_status", "rms", "new_rms")}
                ),
                flush=True,
            )
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    print(summary(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
