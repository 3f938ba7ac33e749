"""The paper's Tables 1-3, re-run on synthetic photos with exact truth.

For every row of `synth.paper_table_views()` (29 rows: Table 1 stages 1-3,
Table 2, Table 3; the paper's 25 MP phone camera) the scene is rendered with
seed = row index, its JPEG bytes decoded to grayscale exactly as a user's file
would be, and measured four times:

- exact inputs (the record's true ends_px and ranges_m): `method="paper"` and
  `method="refine"` (catenary), `uncertainty="none"`;
- clicked ends perturbed by N(0, 3 px) per coordinate (rng
  `np.random.default_rng(1000 + row)`), the SAME perturbed record for both
  methods. The perturbed record states `click_sigma_px = 3` (the noise it was
  given), as an honest operator's record would.

The table sets our numbers beside the paper's reported sag of the same row,
and the claims of the issue are checked (as a report, not an assert):

- exact inputs: paper method mean |error| < 1 %, refine mean |error| <= 0.05 %;
- perturbed: refine median |error| <= 0.3 %, refine mean <= half of paper's.

A refused row (status not "ok") makes the claim of its method FAIL and is
listed; its candidate sag is still shown in brackets for research use.

Run: `python benchmarks/paper_tables.py` (full, a few minutes) or
`python benchmarks/paper_tables.py --quick` (every 4th row at image_scale 0.35,
a smoke test whose numbers are not the paper's resolution).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402

import sagjax  # noqa: E402
from sagjax import synth  # noqa: E402

CLICK_NOISE_PX = 3.0
PERTURB_SEED0 = 1000
METHODS = ("paper", "refine")
# The issue's thresholds (percent of the true sag).
EXACT_PAPER_MEAN_MAX = 1.0
EXACT_REFINE_MEAN_MAX = 0.05
PERTURBED_REFINE_MEDIAN_MAX = 0.3
PERTURBED_RATIO_MAX = 0.5


def library_state() -> dict:
    """Which sagjax the numbers belong to: git HEAD and uncommitted library files."""
    import subprocess

    root = Path(__file__).resolve().parents[1]

    def git(*a):
        p = subprocess.run(["git", *a], cwd=root, capture_output=True, text=True, check=False)
        return p.stdout.strip()

    dirty = git("status", "--porcelain", "--", "sagjax").splitlines()
    return {"git_head": git("rev-parse", "--short", "HEAD"), "sagjax_uncommitted": dirty}


def library_line(lib: dict) -> str:
    files = [x.split()[-1] for x in lib["sagjax_uncommitted"]]
    extra = f" with uncommitted changes in {', '.join(files)}" if files else ""
    return f"sagjax at git {lib['git_head']}{extra}"


def perturbed_record(record: dict, row: int) -> dict:
    """The record with both ends moved by N(0, CLICK_NOISE_PX) per coordinate."""
    rng = np.random.default_rng(PERTURB_SEED0 + row)
    ends = np.asarray(record["ends_px"], np.float64)
    noisy = ends + rng.normal(0.0, CLICK_NOISE_PX, ends.shape)
    return dict(record, ends_px=noisy.tolist(), click_sigma_px=CLICK_NOISE_PX)


def err_pct(sag_m: float | None, true_m: float) -> float | None:
    return None if sag_m is None else 100.0 * (sag_m / true_m - 1.0)


def run_one(record: dict, gray: np.ndarray, method: str, true_m: float) -> dict:
    """One measure call and what the report needs from it."""
    t0 = time.perf_counter()
    m = sagjax.measure(record, method=method, uncertainty="none", image=gray)
    wall = time.perf_counter() - t0
    d = m.diagnostics
    cand = d.get("candidate_sag_m")
    out = {
        "status": m.status,
        "message": m.message,
        "sag_m": m.sag_m,
        "error_pct": err_pct(m.sag_m, true_m),
        "candidate_sag_m": cand,
        "candidate_error_pct": err_pct(cand, true_m),
        "fitness": m.fitness,
        "time_s": wall,
    }
    if method == "refine":
        out |= {
            "support_fraction": d["support_fraction"],
            "wire_residual_rms_px": d["wire_residual_rms_px"],
            "rival_share": d["rival_share"],
            "iterations": list(d["iterations"]),
            "solver_results": list(d["solver_results"]),
            "fitness_seed": d["fitness_seed"],
            "end_shift_px": np.asarray(d["end_shift_px"]).tolist(),
            "polish": d.get("polish"),
        }
    else:
        out["prominence_sigmas"] = d.get("prominence_sigmas")
    return out


def measure_rows(views, indices) -> list[dict]:
    rows = []
    for i in indices:
        v = views[i]
        t0 = time.perf_counter()
        scene = synth.render(v.spec, seed=i)
        t_render = time.perf_counter() - t0
        gray = scene.gray()
        true_m = float(scene.truth["sag_m"])
        # Placeholder file name: the image is passed as an array.
        rec = dict(scene.record, image=f"row{i}.jpg")
        noisy = perturbed_record(rec, i)
        row = {
            "row": i,
            "table": v.table,
            "stage": v.stage,
            "view": v.view,
            "true_sag_m": true_m,
            "table_true_sag_m": v.true_sag_m,
            "reported_sag_m": v.reported_sag_m,
            "reported_error_pct": err_pct(v.reported_sag_m, v.true_sag_m),
            "d_right_m": v.d_right_m,
            "d_left_m": v.d_left_m,
            "image_size_px": [int(gray.shape[1]), int(gray.shape[0])],
            "render_s": t_render,
            "perturbed_ends_px": noisy["ends_px"],
            "exact": {m: run_one(rec, gray, m, true_m) for m in METHODS},
            "perturbed": {m: run_one(noisy, gray, m, true_m) for m in METHODS},
        }
        rows.append(row)
        ex, pe = row["exact"], row["perturbed"]
        print(
            f"row {i:2d} T{v.table} s{v.stage} v{v.view}: paper {fmt(ex['paper'])} "
            f"refine {fmt(ex['refine'])} | perturbed paper {fmt(pe['paper'])} "
            f"refine {fmt(pe['refine'])}  ({ex['refine']['time_s']:.1f} s refine)",
            flush=True,
        )
    return rows


def fmt(r: dict, digits: int = 3) -> str:
    """Error in percent; a refused row shows its status and [candidate error]."""
    if r["status"] == "ok":
        return f"{r['error_pct']:+.{digits}f}"
    c = r["candidate_error_pct"]
    return f"{r['status']} [{c:+.{digits}f}]" if c is not None else r["status"]


def group_name(r: dict) -> str:
    return {1: f"T1 level, stage {r['stage']}", 2: "T2 inclined", 3: "T3 field"}[r["table"]]


def stats(values: list[float | None]) -> dict:
    """mean / median of |error| over the ok rows, and how many were refused."""
    ok = np.abs([v for v in values if v is not None])
    return {
        "n": len(values),
        "n_refused": int(sum(v is None for v in values)),
        "mean_abs_pct": float(ok.mean()) if len(ok) else None,
        "median_abs_pct": float(np.median(ok)) if len(ok) else None,
    }


def summarise(rows: list[dict]) -> dict:
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(group_name(r), []).append(r)
    groups["overall"] = rows
    out = {}
    for name, rs in groups.items():
        s = {"reported": stats([r["reported_error_pct"] for r in rs])}
        for kind in ("exact", "perturbed"):
            for m in METHODS:
                s[f"{kind}_{m}"] = stats([r[kind][m]["error_pct"] for r in rs])
        p, q = s["perturbed_paper"]["mean_abs_pct"], s["perturbed_refine"]["mean_abs_pct"]
        s["perturbed_ratio_refine_over_paper"] = q / p if p and q is not None else None
        out[name] = s
    return out


def refused(rows: list[dict]) -> list[dict]:
    return [
        {
            "row": r["row"],
            "where": f"T{r['table']} s{r['stage']} v{r['view']}",
            "inputs": kind,
            "method": m,
            "status": r[kind][m]["status"],
            "message": r[kind][m]["message"],
        }
        for r in rows
        for kind in ("exact", "perturbed")
        for m in METHODS
        if r[kind][m]["status"] != "ok"
    ]


def claims(overall: dict) -> list[dict]:
    """The issue's four claims; a refused row fails the claim of its method."""

    def claim(text, value, limit, refused_n, cmp="<"):
        ok = value is not None and refused_n == 0
        ok = ok and (value < limit if cmp == "<" else value <= limit)
        return {
            "claim": text,
            "value": value,
            "limit": limit,
            "refused_rows": refused_n,
            "pass": bool(ok),
        }

    ep, er = overall["exact_paper"], overall["exact_refine"]
    pp, pr = overall["perturbed_paper"], overall["perturbed_refine"]
    return [
        claim("exact inputs: paper method mean |error| < 1 %", ep["mean_abs_pct"],
              EXACT_PAPER_MEAN_MAX, ep["n_refused"]),
        claim("exact inputs: refine mean |error| <= 0.05 %", er["mean_abs_pct"],
              EXACT_REFINE_MEAN_MAX, er["n_refused"], "<="),
        claim("perturbed clicks: refine median |error| <= 0.3 %", pr["median_abs_pct"],
              PERTURBED_REFINE_MEDIAN_MAX, pr["n_refused"], "<="),
        claim("perturbed clicks: refine mean |error| <= 0.5 x paper mean",
              overall["perturbed_ratio_refine_over_paper"], PERTURBED_RATIO_MAX,
              pr["n_refused"] + pp["n_refused"], "<="),
    ]  # fmt: skip


def _n(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def markdown(rows, summary, claim_list, refusals, quick: bool, scale: float) -> str:
    L = []
    if quick:
        L.append(
            f"**Quick smoke run** (every 4th row, image_scale {scale}): not the paper's "
            "resolution, not the benchmark's numbers.\n"
        )
    L.append(
        f"Synthetic photos of the paper's {len(rows)} table rows (seed = row), decoded from "
        f"their JPEG bytes to grayscale. Errors in % of the true sag; a refused row shows "
        f"its status and [the candidate's error]. Perturbed = both clicked ends moved by "
        f"N(0, {CLICK_NOISE_PX:g} px) per coordinate (rng 1000 + row), same record for both "
        f"methods, record click_sigma_px = {CLICK_NOISE_PX:g}.\n"
    )
    L.append("## Per row\n")
    L.append(
        "| row | table/stage/view | true sag (m) | paper reported (m) | err % | our paper (m) | "
        "err % | our refine (m) | err % | status | perturbed: paper err % | refine err % |"
    )
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ex, pe = r["exact"], r["perturbed"]
        status = (
            "ok"
            if all(ex[m]["status"] == "ok" for m in METHODS)
            else "/".join(ex[m]["status"] for m in METHODS)
        )
        L.append(
            f"| {r['row']} | T{r['table']}/s{r['stage']}/v{r['view']} | {r['true_sag_m']:.4f} | "
            f"{r['reported_sag_m']:.5f} | {r['reported_error_pct']:+.3f} | "
            f"{_n(ex['paper']['candidate_sag_m'], '.5f')} | {fmt(ex['paper'])} | "
            f"{_n(ex['refine']['candidate_sag_m'], '.5f')} | {fmt(ex['refine'])} | {status} | "
            f"{fmt(pe['paper'])} | {fmt(pe['refine'])} |"
        )
    L.append("\n## Mean |error| per stage (%)\n")
    L.append(
        "| group | n | paper reported | our paper (exact) | our refine (exact) | "
        "perturbed paper mean / median | perturbed refine mean / median | refine/paper (means) |"
    )
    L.append("|---|---|---|---|---|---|---|---|")
    for name, s in summary.items():

        def mm(st):
            txt = f"{_n(st['mean_abs_pct'])} / {_n(st['median_abs_pct'])}"
            return txt + (f" ({st['n_refused']} refused)" if st["n_refused"] else "")

        def m1(st):
            txt = _n(st["mean_abs_pct"])
            return txt + (f" ({st['n_refused']} refused)" if st["n_refused"] else "")

        L.append(
            f"| {name} | {s['reported']['n']} | {m1(s['reported'])} | {m1(s['exact_paper'])} | "
            f"{m1(s['exact_refine'])} | {mm(s['perturbed_paper'])} | {mm(s['perturbed_refine'])} | "
            f"{_n(s['perturbed_ratio_refine_over_paper'], '.2f')} |"
        )
    L.append("\n## Claims\n")
    for c in claim_list:
        extra = f", {c['refused_rows']} refused row(s)" if c["refused_rows"] else ""
        L.append(
            f"- **{'PASS' if c['pass'] else 'FAIL'}** {c['claim']}: {_n(c['value'], '.4f')} "
            f"(limit {c['limit']}{extra})"
        )
    L.append("\n## Refused rows\n")
    if not refusals:
        L.append("None.")
    for f in refusals:
        L.append(
            f"- row {f['row']} ({f['where']}), {f['inputs']} inputs, {f['method']}: "
            f"{f['status']}: {f['message']}"
        )
    L.append("\n## Accepted (status ok) results with |error| > 1 %\n")
    bad = [
        f"- row {r['row']} (T{r['table']} s{r['stage']} v{r['view']}), {kind} inputs, {m}: "
        f"{r[kind][m]['error_pct']:+.3f} %"
        for r in rows
        for kind in ("exact", "perturbed")
        for m in METHODS
        if r[kind][m]["status"] == "ok" and abs(r[kind][m]["error_pct"]) > 1.0
    ]
    L.extend(bad or ["None."])
    L.append("\n## Refine diagnostics and call times\n")
    L.append(
        "| row | inputs | support | wire rms px | rival share | iterations | fitness seed -> "
        "final | refine s | paper s |"
    )
    L.append("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        for kind in ("exact", "perturbed"):
            q = r[kind]["refine"]
            L.append(
                f"| {r['row']} | {kind} | {q['support_fraction']:.3f} | "
                f"{q['wire_residual_rms_px']:.3f} | {q['rival_share']:.3f} | "
                f"{','.join(map(str, q['iterations']))} | {q['fitness_seed']:.4g} -> "
                f"{q['fitness']:.4g} | {q['time_s']:.2f} | {r[kind]['paper']['time_s']:.2f} |"
            )
    L.append("\nCall times include JIT compilation on the first row of each method and image size.")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="every 4th row at image_scale 0.35")
    args = ap.parse_args(argv)
    scale = 0.35 if args.quick else 1.0
    views = synth.paper_table_views(image_scale=scale)
    indices = range(0, len(views), 4) if args.quick else range(len(views))
    lib = library_state()
    t0 = time.perf_counter()
    rows = measure_rows(views, indices)
    summary = summarise(rows)
    claim_list = claims(summary["overall"])
    refusals = refused(rows)
    md = markdown(rows, summary, claim_list, refusals, args.quick, scale)
    md = f"{library_line(lib)}; run took {time.perf_counter() - t0:.0f} s.\n\n{md}"
    print("\n" + md)
    name = "paper_tables_quick" if args.quick else "paper_tables"
    data = {
        "quick": args.quick,
        "library": lib,
        "image_scale": scale,
        "n_views": len(views),
        "click_noise_px": CLICK_NOISE_PX,
        "wall_s": time.perf_counter() - t0,
        "claims": claim_list,
        "refused": refusals,
        "summary": summary,
        "rows": rows,
    }
    pj, pm = write_results(name, data, md)
    print(f"wrote {pj} and {pm}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
