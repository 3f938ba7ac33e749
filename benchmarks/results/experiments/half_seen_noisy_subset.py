"""Variant P on the noisy trials it can change: family 2 seed 25 (coverage.py's
scenes and perturbed inputs), the 18 trials whose stored result
(`results/coverage_trials_f2_nomcmc_seed25.jsonl`, main 31b4366) is `partial`
at support >= 0.5, the only ones `half_seen` can turn.
Run: PYTHONPATH=<checkout> python half_seen_noisy_subset.py <checkout> > out.jsonl
"""

import json
import sys

sys.path.insert(0, sys.argv[1] + "/benchmarks")
import coverage as cov  # noqa: E402

idx = [8, 55, 104, 106, 114, 124, 142, 163, 190, 197, 205, 227, 230, 238, 308, 351, 367, 393]
specs = cov.specs_of(2, 400, 25)
for i in idx:
    r = cov.run_trial(i, specs[i], 25, False, None, family=2)
    lo, hi = (r.get("linear") or {}).get("interval_95_m") or (None, None)
    cover = None if lo is None else bool(lo <= r["true_sag_m"] <= hi)
    print(
        json.dumps(
            {
                "index": i,
                "status": r["status"],
                "reason": r["diagnostics"].get("choice_reason")
                if isinstance(r.get("diagnostics"), dict)
                else None,
                "support": r["support_fraction"],
                "rms": r["curve_rms_px"],
                "covered": cover,
            }
        ),
        flush=True,
    )
