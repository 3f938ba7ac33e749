"""The scenes in ../shared/examples: what the default estimator does on them.

Four scenes from an independent generator (held back by the project's owner;
these four are for looking at, not for tuning) and one real photo without
ground truth. For each: status, reason, sag error and curve RMS against the
true centreline (independent scenes), the candidates the conductor choice
weighed, and an overlay picture in results/shared_examples/.

Run: `python benchmarks/shared_examples.py [--examples PATH]`
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from _common import RESULTS, write_results

import sagjax
import sagjax.plot
from sagjax._conductor import curves_apart_px
from sagjax._record import load_record

DEFAULT = Path(__file__).resolve().parents[2] / "shared" / "examples"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", type=Path, default=DEFAULT)
    a = ap.parse_args()
    pics = RESULTS / "shared_examples"
    pics.mkdir(parents=True, exist_ok=True)
    cases = sorted((a.examples / "independent-scenes").glob("*.record.json"))
    cases.append(a.examples / "real-photo" / "record.json")
    rows, lines = [], []
    lines += [
        "| case | status | reason | sag (ok: reported; else candidate) | true sag | error | curve RMS to truth | "
        "confidence | candidates (sag, end chi2, support) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for path in cases:
        name = (
            path.name.replace(".record.json", "")
            if path.parent.name != "real-photo"
            else "real-photo"
        )
        truth_path = path.with_name(path.name.replace(".record.json", ".truth.json"))
        truth = (
            json.loads(truth_path.read_text())
            if truth_path.exists() and truth_path != path
            else None
        )
        m = sagjax.measure(path)
        d = m.diagnostics
        cand = d["candidate_sag_m"]
        reported = cand if m.sag_m is None else m.sag_m  # what an ok answer says
        err = rms = None
        if truth:
            err = 100 * (reported / truth["sag_m"] - 1)
            rms = curves_apart_px(np.asarray(truth["centerline_px"]), m.curve_px)
        sagjax.plot.overlay(m, load_record(path), pics / f"{name}.png")
        hyp = "; ".join(
            f"{h['sag_m']:.3f} m, {h['end_chi2']:.1f}, {h['support_fraction']:.2f}"
            for h in d.get("hypotheses", [])
        )
        rows.append(
            {
                "case": name,
                "status": m.status,
                "reason": d.get("choice_reason"),
                "message": m.message,
                "candidate_sag_m": cand,
                "sag_m": m.sag_m,
                "true_sag_m": truth["sag_m"] if truth else None,
                "sag_error_pct": err,
                "curve_rms_px": rms,
                "confidence": d.get("confidence"),
                "lsf_std_px": d.get("lsf_std_px"),
                "segments": d.get("segments"),
                "hypotheses": d.get("hypotheses"),
            }
        )

        def f(v, s):
            return "-" if v is None else format(v, s)

        lines.append(
            f"| {name} | {m.status} | {d.get('choice_reason') or '-'} | {reported:.3f} m | "
            f"{f(truth and truth['sag_m'], '.3f')} | {f(err, '+.2f')} % | {f(rms, '.2f')} px | "
            f"{d.get('confidence', float('nan')):.2f} | {hyp} |"
        )
        print(lines[-1], flush=True)
    lines += ["", "Messages:", ""]
    lines += [f"- **{r['case']}** ({r['status']}): {r['message']}" for r in rows]
    lines += ["", "Overlays: `benchmarks/results/shared_examples/<case>.png`."]
    write_results("shared_examples", {"rows": rows}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
