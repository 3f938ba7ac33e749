"""Choose the constants of the scene-adaptive systematic wire term from coverage trials.

The budget's systematic wire-localisation term is a smooth bias of the wire
points along the span with RMS b (px). It used to be a fixed share of the
image size, which pads clean scenes and is short where another conductor
runs close. This script chooses the constants of a candidate from the
photo's evidence,

    b = sqrt((C_FLOOR * lsf)^2 + (C_EVIDENCE * d)^2)

with lsf the wire's line-spread std measured in the photo and d the RMS,
beyond noise, of the disagreement between the two estimators of the wire's
centre the code has per segment (the ridge the curve sits on, and the
gray-level line model that fits a merged neighbour explicitly:
`diagnostics["wire_centre_offset_px"]`).

This script reads a coverage checkpoint made with the OLD fixed term
(`benchmarks/coverage.py --no-mcmc --checkpoint ...`; each trial carries the
budget's systematic row, its contribution c and std b_old, and the two
features), re-states each interval for candidate constants to first order,

    u_new^2 = u_old^2 - c^2 + (c / b_old * b_new)^2,

and reports the coverage of +-2 u_new per stratum for a grid of constants.
The constants are chosen on one seed here and then checked, with the real
code, on fresh seeds by `benchmarks/coverage.py` (the first-order re-statement
ignores the small shift of the refit with b). Result: chosen (0.1, 0.5) on
seed 1, the candidate failed on seed 5 (field 89.7 % vs 92.6 % for the
image-size default; `results/coverage_seed5_evidence_term.md`) and is not
the library's default.

`--feature scatter` uses d = the RMS scatter of the wire points about the
fitted curve (`wire_residual_rms_px`) instead: the library's default since
588573b is b = hypot(0.05 lsf, 1.5 x scatter), chosen on seed 6
(`results/wire_bias_calibration_scatter_seed6.md`; a checkpoint made with
either term works, since each trial carries its own b) and reported on fresh
seed 9 and family 2 seed 22 (`results/coverage_seed9.md`,
`coverage_f2_seed22.md`).

    python benchmarks/wire_bias_calibration.py CHECKPOINT.jsonl [--feature offset|scatter] [--write NAME]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402
from coverage import (  # noqa: E402
    _distance_class,
    _near_class,
    load_trials,
    wilson,
)
from coverage import restated_std as restate

from sagjax._uncertainty import WIRE_BIAS_ROW as SYSTEMATIC_ROW  # noqa: E402

FLOORS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
EVIDENCE = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0)


def strata(r) -> dict[str, str]:
    s = r["scene"]
    return {
        "all": "all",
        "lab / field": "lab" if s["lab"] else "field",
        "clutter": "clutter conductors" if s["n_clutter_conductors"] else "no clutter conductor",
        "nearest conductor": _near_class(r),
        "distance": _distance_class(r),
    }


FEATURES = {"offset": "wire_centre_offset_px", "scatter": "wire_residual_rms_px"}


def trial_arrays(rows: list[dict], feature: str = "offset") -> dict[str, np.ndarray]:
    """Per trial: error, old std, systematic row (contribution, std), features
    (d: the evidence named by `feature`, a key of FEATURES)."""
    out = {k: [] for k in ("err", "u", "c", "b", "lsf", "d")}
    for r in rows:
        row = next(b for b in r["budget"] if b["input"] == SYSTEMATIC_ROW)
        out["err"].append(r["linear"]["sag_m"] - r["true_sag_m"])
        out["u"].append(r["linear"]["std_m"])
        out["c"].append(row["contribution_m"])
        out["b"].append(row["std"])
        out["lsf"].append(r.get("lsf_std_px") or float("nan"))
        d = r.get(FEATURES[feature])
        out["d"].append(float("nan") if d is None else d)
    return {k: np.asarray(v, float) for k, v in out.items()}


def restated_std(a: dict[str, np.ndarray], floor: float, evidence: float) -> np.ndarray:
    """u with the systematic term b = sqrt((floor lsf)^2 + (evidence d)^2);
    a trial without the evidence keeps its old term."""
    b_new = np.hypot(floor * a["lsf"], evidence * np.nan_to_num(a["d"], nan=0.0))
    b_new = np.where(np.isfinite(a["d"]) & np.isfinite(a["lsf"]), b_new, a["b"])
    return restate(a["u"], a["c"], a["b"], b_new)


def table(rows, a, u) -> list[dict]:
    inside = np.abs(a["err"]) <= 2.0 * u
    rel_width = 4.0 * u / np.array([r["true_sag_m"] for r in rows])
    out = []
    groups: dict[tuple[str, str], list[int]] = {}
    for i, r in enumerate(rows):
        for key, val in strata(r).items():
            groups.setdefault((key, val), []).append(i)
    for (key, val), idx in sorted(groups.items()):
        idx = np.asarray(idx)
        k, n = int(inside[idx].sum()), len(idx)
        lo, hi = wilson(k, n)
        out.append(
            {
                "stratum": key,
                "value": val,
                "n": n,
                "coverage": k / n,
                "band": [lo, hi],
                "mean_width_pct": float(100 * np.mean(rel_width[idx])),
            }
        )
    return out


def score(tab: list[dict], min_n: int = 100) -> float:
    """Worst distance of a stratum's coverage (n >= min_n) from the 93-97 % band."""
    worst = 0.0
    for t in tab:
        if t["n"] >= min_n:
            c = t["coverage"]
            worst = max(worst, 0.93 - c, c - 0.97, 0.0)
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--write", default=None, help="result name under benchmarks/results")
    ap.add_argument(
        "--feature",
        choices=sorted(FEATURES),
        default="offset",
        help="the evidence d: line-model offset (session 6) or the wire points' scatter",
    )
    args = ap.parse_args(argv)
    rows = [r for r in load_trials(args.checkpoint) if "linear" in r and r.get("budget")]
    a = trial_arrays(rows, args.feature)
    print(f"{len(rows)} trials with an interval; evidence missing in {int(np.isnan(a['d']).sum())}")
    grid = []
    for f in FLOORS:
        for e in EVIDENCE:
            tab = table(rows, a, restated_std(a, f, e))
            all_row = next(t for t in tab if t["stratum"] == "all")
            grid.append(
                {
                    "floor": f,
                    "evidence": e,
                    "worst_off_band": score(tab),
                    "coverage_all": all_row["coverage"],
                    "mean_width_pct": all_row["mean_width_pct"],
                    "table": tab,
                }
            )
    grid.sort(key=lambda g: (round(g["worst_off_band"], 3), g["mean_width_pct"]))
    lines = [f"Evidence d = `{FEATURES[args.feature]}`.", ""]
    lines.append(
        "| floor x lsf | evidence x d | worst stratum off 93-97 % | coverage all | mean width % |"
    )
    lines.append("|---|---|---|---|---|")
    for g in grid[:15]:
        lines.append(
            f"| {g['floor']:g} | {g['evidence']:g} | {100 * g['worst_off_band']:.1f} pt | "
            f"{100 * g['coverage_all']:.1f} % | {g['mean_width_pct']:.2f} |"
        )
    best = grid[0]
    lines += ["", f"Best: floor {best['floor']:g}, evidence {best['evidence']:g}", ""]
    lines.append("| stratum | value | n | coverage | Wilson band | mean width % of sag |")
    lines.append("|---|---|---|---|---|---|")
    for t in best["table"]:
        lines.append(
            f"| {t['stratum']} | {t['value']} | {t['n']} | {100 * t['coverage']:.1f} % | "
            f"{100 * t['band'][0]:.1f}-{100 * t['band'][1]:.1f} % | {t['mean_width_pct']:.2f} |"
        )
    old = table(rows, a, a["u"])
    lines += ["", "The term the checkpoint was made with (as measured):", ""]
    for t in old:
        lines.append(
            f"- {t['stratum']} / {t['value']}: n {t['n']}, {100 * t['coverage']:.1f} %, width {t['mean_width_pct']:.2f} %"
        )
    text = "\n".join(lines)
    print(text)
    if args.write:
        write_results(
            args.write,
            {"checkpoint": str(args.checkpoint), "grid": grid, "old": old},
            f"Calibration of the systematic wire term from `{args.checkpoint}`.\n\n" + text + "\n",
            rerun=f"python benchmarks/wire_bias_calibration.py {args.checkpoint} --feature {args.feature} --write {args.write}",
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
