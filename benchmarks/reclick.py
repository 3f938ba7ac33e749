"""Re-click stability: the same photo clicked again gives the same status.

For each scene of a synthetic set, the crew's clicks are moved by 1 px in a
random direction (each end independently), `--reclicks` times (20), and the
photo is measured again (refine, default options). A scene is *stable* when
at least 95 % of its re-clicks give the status of the majority; the claim
(issue "The right conductor", item 5) is that at least 95 % of scenes are
stable. The continuous confidence (`diagnostics["confidence"]`) is reported
beside it: its spread over the re-clicks says how close a scene is to a
status boundary. So are the share of re-clicks that keep the answer-or-refusal
decision (ok or not), and the range of the winner's support fraction, the
statistic behind `no_evidence` and `partial_evidence`.

Run: `python benchmarks/reclick.py [--family 1|2] [--n 40] [--seed 7] [--quick]`
(the default seed is not the one the thresholds were chosen on).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np
from _common import write_results

import sagjax
from sagjax import synth

STABLE_SHARE = 0.95  # of a scene's re-clicks with the majority status
CLAIM_SCENES = 0.95  # of scenes stable


def scenes(family: int, n: int, seed: int):
    """(record, gray) of n scenes of one family; the render seed depends on (seed, i)."""
    if family == 1:
        specs = synth.broad_set(n, seed=seed)
        render = synth.render
    else:
        from sagjax.synth import family2

        specs = family2.family2_set(n, seed=seed)
        render = family2.render_family2
    for i, spec in enumerate(specs):
        sc = render(spec, seed=1_000_003 * seed + i)
        yield i, dict(sc.record, image=f"scene_{i:03d}.jpg"), sc.gray()


def reclick(record: dict, rng: np.random.Generator) -> dict:
    ends = np.asarray(record["ends_px"], float)
    ang = rng.uniform(0.0, 2 * np.pi, 2)
    moved = ends + np.stack([np.cos(ang), np.sin(ang)], axis=1)  # 1 px each
    return dict(record, ends_px=moved.tolist())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", type=int, choices=(1, 2), default=1)
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--reclicks", type=int, default=20)
    ap.add_argument("--quick", action="store_true", help="4 scenes x 5 re-clicks, smoke test")
    a = ap.parse_args()
    n, k = (4, 5) if a.quick else (a.n, a.reclicks)
    rng = np.random.default_rng(12345 + a.seed)
    rows = []
    t_start = time.time()
    for i, rec, gray in scenes(a.family, n, a.seed):
        base = sagjax.measure(rec, image=gray)
        runs = [sagjax.measure(reclick(rec, rng), image=gray) for _ in range(k)]
        st = Counter(m.status for m in runs)
        # the check behind each status, so that a flip says which boundary it crosses
        why = Counter(f"{m.status}/{m.diagnostics.get('choice_reason', '-')}" for m in runs)
        major, count = st.most_common(1)[0]
        # The crew's question beside the claim's: does a re-click turn an
        # answer into a refusal or back? (A flip between two refusals, e.g.
        # no_evidence and partial_evidence, changes the advice, not the answer.)
        answered = Counter(m.status == "ok" for m in runs)
        answer_share = answered.most_common(1)[0][1] / k
        support = [float(m.diagnostics.get("support_fraction", np.nan)) for m in runs]
        conf = [float(m.diagnostics.get("confidence", np.nan)) for m in runs]
        rows.append(
            {
                "index": i,
                "status_as_clicked": base.status,
                "statuses": dict(st),
                "reasons": dict(why),
                "reason_as_clicked": base.diagnostics.get("choice_reason"),
                "majority": major,
                "majority_share": count / k,
                "stable": count / k >= STABLE_SHARE,
                "answer_share": answer_share,
                "answer_stable": answer_share >= STABLE_SHARE,
                # the winner's share of segments on a ridge per re-click, the
                # statistic behind no_evidence (< 0.2) and partial_evidence (< 0.6)
                "support_fractions": support,
                "confidence_min": float(np.nanmin(conf)),
                "confidence_max": float(np.nanmax(conf)),
            }
        )
        print(
            f"{i:3d} {base.status:18s} {dict(st)} share {count / k:.2f} "
            f"conf {np.nanmin(conf):.2f}-{np.nanmax(conf):.2f}",
            flush=True,
        )
    stable = sum(r["stable"] for r in rows)
    share = stable / len(rows)
    verdict = "PASS" if share >= CLAIM_SCENES else "FAIL"
    answer_stable = sum(r["answer_stable"] for r in rows)
    name = f"reclick_family{a.family}" + ("_quick" if a.quick else "")
    rerun = f"python benchmarks/reclick.py --family {a.family} --n {a.n} --seed {a.seed}" + (
        " --quick" if a.quick else ""
    )
    lines = [
        f"Scenes: family {a.family}, {len(rows)} scenes (seed {a.seed}), each re-clicked {k} "
        "times with both ends moved 1 px in random directions; refine, default options. "
        f"Wall time {(time.time() - t_start) / 60:.1f} min.",
        "",
        "| claim | target | measured | verdict |",
        "|---|---|---|---|",
        f"| scenes whose re-clicks give the majority status >= {100 * STABLE_SHARE:.0f} % of "
        f"the time | >= {100 * CLAIM_SCENES:.0f} % | {100 * share:.1f} % ({stable}/{len(rows)}) "
        f"| **{verdict}** |",
        "",
        f"Beside the claim (a diagnostic, not a target): {answer_stable}/{len(rows)} scenes keep "
        f"the answer-or-refusal decision (ok or not ok) on >= {100 * STABLE_SHARE:.0f} % of "
        "their re-clicks; the others flip between a number and a refusal.",
        "",
        "| scene | as clicked | re-click statuses | status/check | majority share "
        "| ok-or-not share | support fraction range | confidence range |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['index']} | {r['status_as_clicked']} | {r['statuses']} | {r['reasons']} | "
            f"{r['majority_share']:.2f} | {r['answer_share']:.2f} | "
            f"{np.nanmin(r['support_fractions']):.2f}-{np.nanmax(r['support_fractions']):.2f} | "
            f"{r['confidence_min']:.2f}-{r['confidence_max']:.2f} |"
        )
    write_results(
        name,
        {
            "rows": rows,
            "stable_share": share,
            "verdict": verdict,
            "answer_stable_share": answer_stable / len(rows),
            "reclicks": k,
        },
        "\n".join(lines) + "\n",
        rerun=rerun,
    )
    print(f"stable {stable}/{len(rows)} = {100 * share:.1f} %: {verdict}")


if __name__ == "__main__":
    main()
