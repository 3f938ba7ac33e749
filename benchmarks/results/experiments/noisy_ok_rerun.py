"""Rerun main's ok trials of a noisy coverage checkpoint with the code on
PYTHONPATH (variant M can only turn an ok answer into a refusal)."""

import json
import sys

root, ckpt, seed, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
sys.path.insert(0, root + "/benchmarks")
import coverage as cov  # noqa: E402

rows = [json.loads(line) for line in open(ckpt)]
ok = [r["index"] for r in rows if r["status"] == "ok"]
specs = cov.specs_of(2, max(r["index"] for r in rows) + 1, seed)
with open(out, "a") as f:
    for i in ok:
        r = cov.run_trial(i, specs[i], seed, False, None, family=2)
        lo, hi = (r.get("linear") or {}).get("interval_95_m") or (None, None)
        f.write(
            json.dumps(
                {
                    "index": i,
                    "status": r["status"],
                    "reason": r["diagnostics"].get("choice_reason")
                    if isinstance(r.get("diagnostics"), dict)
                    else None,
                    "rms": r["curve_rms_px"],
                    "sag_m": (r.get("linear") or {}).get("sag_m"),
                    "covered": None if lo is None else bool(lo <= r["true_sag_m"] <= hi),
                }
            )
            + "\n"
        )
        f.flush()
