"""Re-judge a stored run under a rule that only refuses more, without measuring again.

A rule that turns some ok answers into refusals, and touches nothing else,
changes a stored run exactly as rerunning it would: the refused answers
drop out of "ok", and every other answer, ok or refused, stays what the
estimator returned. (A refusal's own reason and any second pass are not
re-judged, and the targets do not read them.) The rules here read what a run
stores per answer: the winner's diagnostics, and since session 25 every
hypothesis the final choice saw (`_common.hypothesis_rows`). None of them
reads the truth.

Inputs: `families.py` result files (`results/families_f*_seed*.json`,
exact inputs) and `coverage.py` checkpoints
(`results/coverage_trials_*.jsonl`, noisy inputs). Per file and rule it
reports what the targets of issue 10 read: ok answers, ok on a wrong curve
(> 1 px RMS to the true centreline; of all scenes for a families run, as
issue 10's target, of the ok answers for noisy trials), right and ok (of all answers, and of
the supportable scenes for a families run), and for a coverage checkpoint
the share of ok answers whose linear 95 % interval holds the true sag.

Rules (each stated with where its threshold was chosen):

- `main`: the stored answers, unchanged.
- `scatter_w`: refuse an ok answer whose wire points scatter about the
  curve beyond their own noise by more than `SCATTER_W` line-spread stds
  (`wire_excess_scatter_px / lsf_std_px`). A blend of two wires has points
  on both; a real wire's scatter is its points' noise. `SCATTER_W` = 0.263:
  the 95th percentile of that ratio over the right ok answers of the pooled
  family-2 noisy checkpoints of seeds 22-25 and 27-31 (5 % of right answers
  given up), where it refused 28 of the 98 ok answers on a wrong curve.
- `fainter_any`: refuse an ok answer when another hypothesis, seen along
  at least `NO_EVIDENCE_SUPPORT` of its curve but short of `MIN_SUPPORT`
  ("partial"), runs on a ridge wherever seen (beside one in at most
  `MAX_BESIDE_SEGMENTS`), lies at least `FAINT_FAR_WIDTHS` line-spread stds
  from the winner (RMS), and is not excluded by the clicks (log-odds below
  `CLICK_MARGIN`): the rule's `doubts_winner` widened to every such curve,
  whatever its support. No new threshold. Needs the session-25 hypothesis
  rows.
- `noise_scatter` (variant NX): a competitor's looser wire points exclude
  it (`_conductor.scatter_log_odds`) only where they are also looser in
  units of their own noise: the misfit ratio T / (T - E^2) of the mean
  square T and the excess E (`_refine.excess_scatter`), compared as
  (N_SEGMENTS / 2) ln(q_j / q_winner). The trigger was noisy f2 seed 33
  #67: a faint true wire lost to a clean neighbour on its noisier points.
  No new threshold. Needs the session-25 hypothesis rows.

- `click_margin_3` (variant CM): the clicks' margin `CLICK_MARGIN` raised
  from 2 to 3 in the choice between hypotheses and in rule 4's unresolved
  neighbours. Not fitted (`CLICK_MARGIN_CM`): a margin m lets honest click
  noise exclude the true wire with probability up to exp(-m). The trigger
  was session 27's anatomy of the noisy wrong answers of seeds 32-34: in 3 of
  28 (s32 #204, s33 #4, s34 #188) a hypothesis on the true wire passed its
  own checks and the noisy clicks excluded it by 2.05-2.4. Needs the
  session-25 hypothesis rows.

Run: `python benchmarks/rejudge.py FILE [FILE ...] [--rules main,scatter_w,fainter_any]`.
Prints Markdown; writes nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from sagjax import _conductor as C

WRONG_RMS_PX = 1.0  # as families.py
SCATTER_W = 0.263  # chosen on noisy family 2, seeds 22-25 and 27-31 (docstring)


def load(path: Path) -> tuple[str, list[dict]]:
    """("families" or "coverage", rows) of a stored run."""
    if path.suffix == ".jsonl":
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        return "coverage", rows
    return "families", json.loads(path.read_text())["scenes"]


def _diag(row: dict, key: str) -> float:
    v = (row.get("diagnostics") or {}).get(key)
    return float("nan") if v is None else float(v)


def refuse_scatter_w(row: dict) -> bool:
    ratio = _diag(row, "wire_excess_scatter_px") / _diag(row, "lsf_std_px")
    return bool(np.isfinite(ratio) and ratio > SCATTER_W)


def _stored_hypotheses(row: dict) -> tuple[dict, list[dict]] | None:
    """(the winner, the other hypotheses) of a stored answer; None where the
    run did not store the session-25 hypothesis rows the rules read."""
    hyps = row.get("hypotheses") or []
    if not hyps or "own_reason" not in hyps[0]:
        return None
    return next(h for h in hyps if h["winner"]), [h for h in hyps if not h["winner"]]


def _click_log_odds(h: dict, win: dict) -> float:
    """How much better the clicks fit the winner than h (`_conductor.choose`)."""
    return 0.5 * (h["click_chi2"] - win["click_chi2"])


def _as_hypothesis(h: dict) -> SimpleNamespace:
    """A stored row with what `_conductor.scatter_log_odds` reads of a
    `Hypothesis`, so that the estimator's own function judges it."""
    stations = SimpleNamespace(
        residual_rms_px=float(h["wire_residual_rms_px"]), segments=np.asarray(h["segments"])
    )
    return SimpleNamespace(stations=stations)


def _scatter_lo(h: dict, win: dict) -> float:
    return C.scatter_log_odds(_as_hypothesis(h), _as_hypothesis(win))


def refuse_fainter_any(row: dict) -> bool | None:
    """None where the run did not store the hypothesis rows this reads."""
    stored = _stored_hypotheses(row)
    if stored is None:
        return None
    win, others = stored
    w = float(win["lsf_std_px"])
    return any(
        h["own_reason"] == "partial"
        and h["beside_segments"] <= C.MAX_BESIDE_SEGMENTS
        and h["apart_px"] >= C.FAINT_FAR_WIDTHS * w
        and _click_log_odds(h, win) < C.CLICK_MARGIN
        for h in others
    )


def _misfit_ratio(h: dict) -> float:
    """T / (T - E^2): a hypothesis's wire-point scatter about its curve over
    their own noise (T the mean square, E the excess, `_refine.excess_scatter`);
    1 where no excess was measured."""
    t = float(h["wire_residual_rms_px"]) ** 2
    e = h.get("wire_excess_scatter_px")
    e2 = 0.0 if e is None or not np.isfinite(e) else float(e) ** 2
    return t / (t - e2) if t > e2 > 0.0 else 1.0


def refuse_noise_scatter(row: dict) -> bool | None:
    """Variant NX: a competitor's looser wire points exclude it only where
    they are also looser in units of their own noise (see the docstring)."""
    stored = _stored_hypotheses(row)
    if stored is None:
        return None
    win, others = stored
    if win["own_reason"] not in C.WIRE_LIKE:
        return False
    n_seg = len(win["segments"])
    for h in others:
        if h["own_reason"] not in C.COMPETING:
            continue
        s_new = 0.5 * n_seg * np.log(_misfit_ratio(h) / _misfit_ratio(win))
        if max(_click_log_odds(h, win), min(_scatter_lo(h, win), s_new)) < C.CLICK_MARGIN:
            return True
    return False


# Variant CM: the log-odds the clicks must reach to exclude a wire-like
# competitor. Not fitted: with one across-wire component per end, the true
# wire's click chi-square is chi2(2) under honest click noise, so a margin m
# lets the clicks exclude the true wire with probability up to exp(-m) when
# a competitor lies where the noisy clicks point: 13.5 % at main's 2.0, 5 %
# at 3.0.
CLICK_MARGIN_CM = 3.0


def refuse_click_margin(row: dict, margin: float = CLICK_MARGIN_CM) -> bool | None:
    """Variant CM: `_conductor.choose` and rule 4's unresolved neighbours with
    the clicks' margin raised to `margin`, applied to an ok answer: a
    wire-like competitor that the clicks do not exclude by `margin`, nor its
    looser wire points by CLICK_MARGIN where the winner passes its checks
    ("rival"), a partly seen curve with a wire of its
    own within `margin` ("fainter_rival", `doubts_winner`), or a close
    neighbour of rule 4 within it (noisy checkpoints store their log-odds;
    families runs do not, so there this part is not judged) refuses it.
    Exact for these three; not judged: where a larger margin
    would let a passing curve lead over a failing one that fits the clicks
    better (rule 2), which only touches answers main refused."""
    stored = _stored_hypotheses(row)
    if stored is None:
        return None
    win, others = stored
    wire_like = win["own_reason"] in C.WIRE_LIKE
    for h in others:
        lo = _click_log_odds(h, win)
        if h["own_reason"] in C.COMPETING:
            # Only the clicks' margin is raised: the looser wire points'
            # exclusion (`scatter_log_odds`) keeps CLICK_MARGIN.
            scatter_excludes = wire_like and _scatter_lo(h, win) >= C.CLICK_MARGIN
            if lo < margin and not scatter_excludes:
                return True
        elif (
            C.FAINTER_SUPPORT <= h["support_fraction"] < C.MIN_SUPPORT
            and lo < margin
            and h.get("shows_own_wire")
        ):
            return True
    return any(lo < margin for lo in row.get("close_rival_log_odds") or [])


RULES = {
    "main": lambda row: False,
    "scatter_w": refuse_scatter_w,
    "fainter_any": refuse_fainter_any,
    "noise_scatter": refuse_noise_scatter,
    "click_margin_3": refuse_click_margin,
}


def is_ok(row: dict) -> bool:
    return row["status"] == "ok" and row.get("curve_rms_px") is not None


def wrong(row: dict) -> bool:
    return float(row["curve_rms_px"]) > WRONG_RMS_PX


def covered(row: dict) -> bool | None:
    lin = row.get("linear")
    if not lin:
        return None
    return abs(lin["sag_m"] - row["true_sag_m"]) <= 2.0 * lin["std_m"]


def judge(kind: str, rows: list[dict], rule) -> dict | None:
    """The targets' counts with `rule` applied to the ok answers (None:
    the rule cannot read this run)."""
    ok = []
    for r in rows:
        if not is_ok(r):
            continue
        refuse = rule(r)
        if refuse is None:
            return None
        if not refuse:
            ok.append(r)
    n = len(rows)
    right_ok = [r for r in ok if not wrong(r)]
    out = {
        "n": n,
        "ok": len(ok),
        "ok_wrong": sum(wrong(r) for r in ok),
        "right_ok": len(right_ok),
    }
    if kind == "families":
        sup = {id(r) for r in rows if r["support"].get("supportable")}
        out["supportable"] = len(sup)
        out["right_ok_supportable"] = sum(id(r) in sup for r in right_ok)
    else:
        cov = [c for c in (covered(r) for r in ok) if c is not None]
        out["covered"] = sum(cov)
        out["with_interval"] = len(cov)
    return out


def _pct(a: int, b: int) -> str:
    return f"{100 * a / b:.1f} %" if b else "-"


def markdown(results: list[tuple[str, str, str, dict | None]]) -> str:
    lines = [
        "| run | rule | ok | ok on a wrong curve (families: of all; noisy trials: of ok) "
        "| right and ok (of all) "
        "| right and ok, supportable | coverage of ok |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, kind, rule, c in results:
        if c is None:
            lines.append(f"| {name} | {rule} | (no hypothesis rows) | | | | |")
            continue
        sup = (
            f"{c['right_ok_supportable']}/{c['supportable']} "
            f"({_pct(c['right_ok_supportable'], c['supportable'])})"
            if kind == "families"
            else "-"
        )
        cov = (
            f"{c['covered']}/{c['with_interval']} ({_pct(c['covered'], c['with_interval'])})"
            if kind == "coverage"
            else "-"
        )
        lines.append(
            f"| {name} | {rule} | {c['ok']} "
            f"| {c['ok_wrong']} ({_pct(c['ok_wrong'], c['n'] if kind == 'families' else c['ok'])}) "
            f"| {c['right_ok']} ({_pct(c['right_ok'], c['n'])}) | {sup} | {cov} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument(
        "--rules", default=",".join(RULES), help="comma-separated, of " + ", ".join(RULES)
    )
    args = ap.parse_args(argv)
    names = args.rules.split(",")
    unknown = [n for n in names if n not in RULES]
    if unknown:
        ap.error(f"unknown rule(s) {unknown}; choose from {sorted(RULES)}")
    results = []
    totals: dict[tuple[str, str], dict] = {}
    for path in args.files:
        kind, rows = load(path)
        for name in names:
            c = judge(kind, rows, RULES[name])
            results.append((path.stem, kind, name, c))
            if c is not None:
                t = totals.setdefault((kind, name), {})
                for k, v in c.items():
                    t[k] = t.get(k, 0) + v
    if len(args.files) > 1:
        for (kind, name), c in totals.items():
            results.append((f"all {kind} runs", kind, name, c))
    print(markdown(results))


if __name__ == "__main__":
    main()
