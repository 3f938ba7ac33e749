"""Two candidate refinements of the systematic wire term, scanned on stored coverage trials.

The library's term is b = hypot(0.05 x lsf std, 1.5 x wire-point scatter)
(`sagjax._record.default_wire_bias_px`). In clean scenes the scatter is
mostly the points' own noise, which the budget's noise row already carries;
two ways to take it out, each re-stated to first order on the trials of one
or more coverage checkpoints (`wire_bias_calibration.restated_std`):

- `kappa`: the scatter replaced by sqrt((1 - kappa) scatter^2 + kappa
  excess^2), with the excess the scatter beyond the points' own noise
  (`wire_excess_scatter_px`); kappa = 0 is the library's term, 1 the excess
  alone.
- `gate` (checkpoints that carry `benchmarks/coverage.py`'s crowding
  features): the factor 1.5 kept where the photo shows another conductor
  close by (the nearest other hypothesis within H line-spread stds, or a
  second line resolved by the two-line fit within S stds in some segment),
  a smaller factor elsewhere.

Each row: the worst distance of a stratum of >= 100 trials from 93-97 %,
the mean interval width, and the coverage of every stratum of >= 60 trials.

Run: `python benchmarks/wire_bias_scan.py CHECKPOINT.jsonl [...] [--write NAME]`
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import wire_bias_calibration as W  # noqa: E402
from _common import write_results  # noqa: E402
from coverage import load_trials  # noqa: E402

FLOOR, FACTOR = 0.05, 1.5  # the library's constants


def _get(r: dict, key: str) -> float:
    v = r.get(key)
    if v is None:
        v = (r.get("diagnostics") or {}).get(key)
    return float("nan") if v is None else float(v)


def _row(label: str, rows, a, factor, d) -> dict:
    b_new = np.hypot(FLOOR * a["lsf"], factor * np.nan_to_num(d))
    b_new = np.where(np.isfinite(a["d"]) & np.isfinite(a["lsf"]), b_new, a["b"])
    u = W.restate(a["u"], a["c"], a["b"], b_new)
    tab = W.table(rows, a, u)
    width = float(100 * np.mean(4 * u / np.array([r["true_sag_m"] for r in rows])))
    return {
        "candidate": label,
        "worst_off_band": W.score(tab),
        "mean_width_pct": width,
        "strata": {f"{t['stratum']}: {t['value']}": [t["coverage"], t["n"]] for t in tab},
    }


def scan(rows: list[dict]) -> list[dict]:
    a = W.trial_arrays(rows, "scatter")
    scatter = a["d"]
    excess = np.array([_get(r, "wire_excess_scatter_px") for r in rows])
    out = [_row("library (kappa 0)", rows, a, FACTOR, scatter)]
    if np.isfinite(excess).all():
        for kappa in (0.25, 0.5, 0.75, 1.0):
            d = np.sqrt((1 - kappa) * scatter**2 + kappa * excess**2)
            out.append(_row(f"kappa {kappa:g}", rows, a, FACTOR, d))
    if all("nearest_hypothesis_widths" in r for r in rows):
        near = np.array(
            [
                np.inf if r["nearest_hypothesis_widths"] is None else r["nearest_hypothesis_widths"]
                for r in rows
            ]
        )
        lsf = np.nan_to_num(a["lsf"], nan=1.0)
        second = [
            np.array([abs(o) for o in (r.get("second_line_offset_px") or []) if o is not None])
            for r in rows
        ]
        for h in (3.0, 5.0):
            for k in (0.5, 1.0):
                f = np.where(near < h, FACTOR, k)
                out.append(
                    _row(f"nearest hypothesis < {h:g} stds, else x{k:g}", rows, a, f, scatter)
                )
        for s in (3.0, 5.0):
            crowded = np.array([bool(np.any(o <= s * w)) for o, w in zip(second, lsf, strict=True)])
            for k in (0.5, 1.0):
                f = np.where(crowded, FACTOR, k)
                out.append(_row(f"second line <= {s:g} stds, else x{k:g}", rows, a, f, scatter))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", type=Path, nargs="+")
    ap.add_argument("--write", default=None, help="result name under benchmarks/results")
    args = ap.parse_args(argv)
    lines, data = [], {}
    for path in args.checkpoints:
        rows = [r for r in load_trials(path) if "linear" in r and r.get("budget")]
        res = scan(rows)
        data[path.name] = res
        lines += [f"## {path.name} ({len(rows)} intervals)", ""]
        lines += ["| candidate | worst stratum off 93-97 % | mean width % | strata (n >= 60) |"]
        lines += ["|---|---|---|---|"]
        for r in res:
            strata = ", ".join(
                f"{k.split(': ')[1]} {100 * c:.1f} ({n})"
                for k, (c, n) in r["strata"].items()
                if n >= 60
            )
            lines.append(
                f"| {r['candidate']} | {100 * r['worst_off_band']:.1f} pt | "
                f"{r['mean_width_pct']:.2f} | {strata} |"
            )
        lines.append("")
    text = "\n".join(lines)
    print(text)
    if args.write:
        rerun = "python benchmarks/wire_bias_scan.py " + " ".join(str(p) for p in args.checkpoints)
        write_results(args.write, {"scans": data}, text, rerun=f"{rerun} --write {args.write}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
