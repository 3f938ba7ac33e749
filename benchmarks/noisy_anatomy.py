"""Where the ok answers of the noisy trials go wrong: pooled `coverage.py` checkpoints.

Reads stored noisy-trial checkpoints (`results/coverage_trials_*.jsonl`, one
JSON row per trial, written by `benchmarks/coverage.py`) and pools their ok
answers. A trial is "on a wrong curve" when its fitted curve lies more than
1 px RMS from the true wire (as in `families.py`) and "outside" when the true
sag lies outside its own linear 95 % interval. It tabulates both by

- the winner's support share (`diagnostics["support_fraction"]`: the share
  of the curve on a ridge; ok needs `_conductor.MIN_SUPPORT` = 0.6);
- the nearest other conductor of the truth, in blur FWHM (the stated
  supportability criterion of `synth.supportability` calls a neighbour within
  1.5 FWHM unresolvable);
- the nearest other conductor in stated click sigmas (can the clicks tell
  the two apart at all?);
- the mechanism, where the checkpoint stores the hypotheses the choice saw
  (session 25 on): no hypothesis within 1 px of the truth and a neighbour
  within 1.5 FWHM (merged at the blur scale), no such hypothesis though the
  truth is resolvable, or one there that lost (passing its own checks, or
  failing them).

Each checkpoint was measured with the code of its session (its `.md` says
which), so the pool mixes code versions where they differ; the statuses of
the trials read here are what that code returned. Nothing is re-measured.

Run: `python benchmarks/noisy_anatomy.py [CHECKPOINT ...] [--name NAME]`
(default: the family-2 `--no-mcmc` checkpoints of seeds 22-25 and 27-31).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from _common import RESULTS, write_results

from sagjax import _conductor as C

DEFAULT_SEEDS = (22, 23, 24, 25, 27, 28, 29, 30, 31)
WRONG_RMS_PX = 1.0  # as benchmarks/families.py

SUPPORT_BINS = (0.6, 0.7, 0.8, 0.9, 1.01)
FWHM_BINS = (0.0, 1.0, 1.5, 3.0, 10.0, np.inf)
CLICK_BINS = (0.0, 1.0, 2.0, 4.0, np.inf)


def default_checkpoints() -> list[Path]:
    return [RESULTS / f"coverage_trials_f2_nomcmc_seed{s}.jsonl" for s in DEFAULT_SEEDS]


def ok_rows(paths: list[Path]) -> list[dict]:
    """The ok trials with a curve and a linear interval, each reduced to the
    fields the tables read."""
    out = []
    for path in paths:
        for line in path.read_text().splitlines():
            r = json.loads(line)
            if r["status"] != "ok" or r.get("curve_rms_px") is None or "linear" not in r:
                continue
            lin = r["linear"]
            near_px = r["scene"]["nearest_conductor_px"]
            fwhm = r.get("lsf_fwhm_px") or np.nan
            near_fwhm = near_px / fwhm if np.isfinite(fwhm) else np.inf
            out.append(
                {
                    "checkpoint": path.name,
                    "index": r["index"],
                    "wrong": r["curve_rms_px"] > WRONG_RMS_PX,
                    "outside": abs(lin["sag_m"] - r["true_sag_m"]) > 2.0 * lin["std_m"],
                    "sag_error_pct": 100.0 * (lin["sag_m"] / r["true_sag_m"] - 1.0),
                    "support": r["diagnostics"].get("support_fraction") or 0.0,
                    "near_fwhm": near_fwhm,
                    "near_click_sigmas": near_px / r["stated"]["click_sigma_px"],
                    "mechanism": mechanism(r, near_fwhm),
                }
            )
    return out


# Mechanisms of an answer on a wrong curve, from the hypotheses the choice
# saw (stored since session 25) and the truth.
MECHANISMS = (
    "merged: neighbour < 1.5 FWHM, no hypothesis on the truth",
    "no hypothesis on the truth, neighbour >= 1.5 FWHM",
    "a hypothesis on the truth passed its checks and lost",
    "a hypothesis on the truth failed its checks",
    "no hypothesis rows",
)
MERGED_FWHM = 1.5  # the supportability criterion's unresolvable neighbour (`synth.support`)


def mechanism(r: dict, near_fwhm: float) -> str:
    """Which of MECHANISMS put an ok answer on a wrong curve ("" for a right
    one): was any hypothesis within WRONG_RMS_PX of the truth, and if none,
    was the truth's nearest other conductor (median distance) within
    MERGED_FWHM blur FWHM."""
    if r["curve_rms_px"] <= WRONG_RMS_PX:
        return ""
    hyps = [h for h in r.get("hypotheses") or [] if "rms_to_truth_px" in h]
    if not hyps:
        return MECHANISMS[4]
    best = min(hyps, key=lambda h: h["rms_to_truth_px"])
    if best["rms_to_truth_px"] <= WRONG_RMS_PX:
        return MECHANISMS[2] if best["own_reason"] in C.WIRE_LIKE else MECHANISMS[3]
    return MECHANISMS[0] if near_fwhm < MERGED_FWHM else MECHANISMS[1]


def table(rows: list[dict], key: str, edges) -> list[dict]:
    """Counts per bin [edges[i], edges[i+1]) of rows[key]."""
    out = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = [r for r in rows if lo <= r[key] < hi]
        n = len(sel)
        wrong = sum(r["wrong"] for r in sel)
        out.append(
            {
                "from": lo,
                "to": hi,
                "ok": n,
                "wrong": wrong,
                "wrong_share": wrong / n if n else None,
                "wrong_outside": sum(r["wrong"] and r["outside"] for r in sel),
                "right_outside": sum((not r["wrong"]) and r["outside"] for r in sel),
            }
        )
    return out


def _md_table(title: str, unit: str, rows: list[dict]) -> str:
    lines = [
        f"**{title}**\n",
        f"| {unit} | ok | on a wrong curve | of those outside their interval "
        "| right curve, outside its interval |",
        "|---|---|---|---|---|",
    ]
    for b in rows:
        share = "-" if b["wrong_share"] is None else f"{100 * b['wrong_share']:.1f} %"
        hi = "inf" if not np.isfinite(b["to"]) else f"{b['to']:g}"
        lines.append(
            f"| {b['from']:g}-{hi} | {b['ok']} | {b['wrong']} ({share}) | {b['wrong_outside']} "
            f"| {b['right_outside']} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", nargs="*", type=Path)
    ap.add_argument("--name", default="noisy_anatomy", help="result name under benchmarks/results")
    a = ap.parse_args(argv)
    paths = a.checkpoints or default_checkpoints()
    missing = [str(p) for p in paths if not p.exists()]
    paths = [p for p in paths if p.exists()]
    if not paths:
        raise SystemExit(f"no checkpoint found (looked for {missing}); run benchmarks/coverage.py")
    rows = ok_rows(paths)
    by = {
        "support": table(rows, "support", SUPPORT_BINS),
        "near_fwhm": table(rows, "near_fwhm", FWHM_BINS),
        "near_click_sigmas": table(rows, "near_click_sigmas", CLICK_BINS),
    }
    mech = {m: [r for r in rows if r["mechanism"] == m] for m in MECHANISMS}
    by["mechanism"] = [
        {
            "mechanism": m,
            "wrong": len(v),
            "outside": sum(r["outside"] for r in v),
            "trials": [f"{r['checkpoint']}:{r['index']}" for r in v],
        }
        for m, v in mech.items()
    ]
    worst = sorted((r for r in rows if r["wrong"]), key=lambda r: -abs(r["sag_error_pct"]))[:10]
    n_wrong = sum(r["wrong"] for r in rows)
    md = (
        f"Pooled ok answers of {len(paths)} noisy-trial checkpoints "
        f"({', '.join(p.name for p in paths)}"
        + (f"; missing: {', '.join(missing)}" if missing else "")
        + f"): {len(rows)} ok, {n_wrong} on a wrong curve "
        f"({100 * n_wrong / max(len(rows), 1):.1f} %), "
        f"{sum(r['wrong'] and r['outside'] for r in rows)} of them outside their own 95 % "
        "interval.\n\n"
        + _md_table("By the winner's support share", "support", by["support"])
        + "\n"
        + _md_table("By the truth's nearest other conductor, in blur FWHM", "FWHM", by["near_fwhm"])
        + "\n"
        + _md_table(
            "By the nearest other conductor, in stated click sigmas",
            "click sigmas",
            by["near_click_sigmas"],
        )
        + "\n**Why the curve is wrong** (checkpoints with hypothesis rows: any "
        f"hypothesis within {WRONG_RMS_PX:g} px RMS of the truth?)\n\n"
        "| mechanism | on a wrong curve | outside their interval |\n|---|---|---|\n"
        + "".join(
            f"| {b['mechanism']} | {b['wrong']} | {b['outside']} |\n"
            for b in by["mechanism"]
            if b["wrong"]
        )
        + "\n**Largest sag errors on a wrong curve**\n\n| checkpoint | trial | sag error | support "
        "| neighbour (FWHM) | outside |\n|---|---|---|---|---|---|\n"
        + "".join(
            f"| {r['checkpoint']} | {r['index']} | {r['sag_error_pct']:+.2f} % "
            f"| {r['support']:.2f} | {r['near_fwhm']:.2f} | {r['outside']} |\n"
            for r in worst
        )
    )
    rerun = (
        "python benchmarks/noisy_anatomy.py"
        + "".join(f" {p}" for p in a.checkpoints)
        + (f" --name {a.name}" if a.name != "noisy_anatomy" else "")
    )
    write_results(
        a.name, {"checkpoints": [str(p) for p in paths], "tables": by, "worst": worst}, md, rerun
    )
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
