"""How far each hypothesis's ends move when the shape inputs move: is an
along-wire slide evidence about which wire was clicked?

The conductor choice (`sagjax._conductor.choose`) compares wires by the
across-wire part of each end's shift from its click only. The along-wire
part is not free of information: on the clicked wire, with exact inputs,
the ends stay at the clicks, while a neighbour's may have to slide. But the
ranges, the levelling and the camera set the catenary's shape in the image,
and when they are off by their stated sigmas the clicked wire's own ends
slide along it too. This script measures how much, on one record.

It measures the record as given, then once per shape input with that input
moved by its stated sigma (range 1, range 2, roll, pitch), matches each
run's hypotheses to the first run's by sag (nearest within 1 %), and
reports per hypothesis

- d: the four end-shift coordinates (px) with the inputs as given;
- G: their change per sigma of each input (4 x 4, finite differences of the
  whole fit: re-located wire points, polish and all);
- chi2 of the shifts: across the wire only (what `choose` uses), all of
  them counted as click noise (the model taken as exact), and
  d' (s^2 I + G G')^-1 d, the shifts judged against click noise plus what
  the stated shape uncertainties explain.

Run: `python benchmarks/end_slide.py RECORD.json [--write NAME]`
(default: the shared example T3s1v4).
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path

import numpy as np
from _common import write_results

import sagjax
from sagjax._record import DEFAULTS

DEFAULT = (
    Path(__file__).resolve().parents[2] / "shared/examples/independent-scenes/T3s1v4.record.json"
)


def _hyps(rec: dict) -> tuple[list[dict], dict]:
    m = sagjax.measure(rec)
    d = m.diagnostics
    return d.get("hypotheses", []), {"status": m.status, "reason": d.get("choice_reason")}


def _perturbations(rec: dict) -> dict[str, dict]:
    """One record per shape input, that input moved by its stated sigma."""
    r_sig = np.broadcast_to(np.asarray(rec.get("range_sigma_m", DEFAULTS["range_sigma_m"])), 2)
    l_sig = np.broadcast_to(np.asarray(rec.get("level_sigma_deg", DEFAULTS["level_sigma_deg"])), 2)
    out = {}
    for i in range(2):
        r = copy.deepcopy(rec)
        r["ranges_m"] = [
            float(v + (r_sig[i] if j == i else 0.0)) for j, v in enumerate(rec["ranges_m"])
        ]
        out[f"range {i + 1} +{r_sig[i]:g} m"] = r
    for key, sig in (("roll_deg", l_sig[0]), ("pitch_deg", l_sig[1])):
        r = copy.deepcopy(rec)
        r[key] = float(rec.get(key, 0.0)) + float(sig)
        out[f"{key.split('_')[0]} +{sig:g} deg"] = r
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("record", type=Path, nargs="?", default=DEFAULT)
    ap.add_argument("--write", default=None, help="result name under benchmarks/results")
    a = ap.parse_args(argv)
    rec = json.loads(a.record.read_text())
    rec["image"] = str((a.record.parent / rec["image"]).resolve())
    clicks = np.asarray(rec["ends_px"], float).ravel()
    s_click = float(rec.get("click_sigma_px", DEFAULTS["click_sigma_px"]))
    base, verdict = _hyps(rec)
    shifted = {name: _hyps(r)[0] for name, r in _perturbations(rec).items()}
    rows = []
    for h in base:
        d = np.asarray(h["ends_px"], float).ravel() - clicks
        cols = []
        for hyps in shifted.values():
            near = min(hyps, key=lambda g: abs(g["sag_m"] / h["sag_m"] - 1.0), default=None)
            if near is None or abs(near["sag_m"] / h["sag_m"] - 1.0) > 0.01:
                cols.append(np.full(4, np.nan))
                continue
            cols.append(np.asarray(near["ends_px"], float).ravel() - clicks - d)
        G = np.stack(cols, axis=1)  # (4 coordinates, inputs): px per sigma
        C = s_click**2 * np.eye(4) + np.nan_to_num(G) @ np.nan_to_num(G).T
        rows.append(
            {
                "sag_m": h["sag_m"],
                "support": h["support_fraction"],
                "shift_px": d.tolist(),
                "G_px_per_sigma": G.tolist(),
                "inputs": list(shifted),
                "chi2_across": h["click_chi2"],
                "chi2_full": float(d @ d / s_click**2),
                "chi2_shape_aware": float(d @ np.linalg.solve(C, d)),
                "matched_all": bool(np.isfinite(G).all()),
            }
        )
    best = min(rows, key=lambda r: r["chi2_across"]) if rows else None
    lines = [
        f"Record `{a.record.name}`: {verdict['status']} / {verdict['reason']}; "
        f"click sigma {s_click:g} px; inputs moved: {', '.join(shifted)}.",
        "",
        "| sag (m) | support | end shifts (px) | largest end move per input sigma (px) | chi2 across | "
        "chi2 full | chi2 shape-aware | log-odds vs best (across / full / shape-aware) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo = [0.5 * (r[k] - best[k]) for k in ("chi2_across", "chi2_full", "chi2_shape_aware")]
        g = np.nanmax(np.abs(np.asarray(r["G_px_per_sigma"]))) if r["matched_all"] else float("nan")
        lines.append(
            f"| {r['sag_m']:.3f} | {r['support']:.2f} | {np.round(r['shift_px'], 2).tolist()} | "
            f"{g:.2f} | {r['chi2_across']:.2f} | {r['chi2_full']:.2f} | "
            f"{r['chi2_shape_aware']:.2f} | {lo[0]:.2f} / {lo[1]:.2f} / {lo[2]:.2f} |"
        )
    text = "\n".join(lines)
    print(text)
    if a.write:
        write_results(
            a.write,
            {"record": str(a.record), "verdict": verdict, "hypotheses": rows},
            text,
            rerun=f"python benchmarks/end_slide.py {a.record} --write {a.write}",
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
