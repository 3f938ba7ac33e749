"""Pool the stored `families.py` runs of the fresh seeds: ok answers on a wrong curve.

For each family, over the stored `results/families_f{F}_seed{S}.json` of the
fresh seeds (20, 21, 30 and 34 up to `--last`), counts the scenes, the ok
answers on a wrong curve (> 1 px RMS, the `ok_wrong` field), how many of them
the stated criterion (`synth.supportability`) calls unsupportable and how many
for a neighbour within 1.5 blur FWHM, how many sag errors lie within +-1 %,
and the extremes. These are the README's "Limitations" numbers. Each stored
run was measured with the code of its session (see its `.md`), so the pool
mixes code versions; it writes nothing.

Run: `python benchmarks/pool_families.py [--last 56]`
"""

from __future__ import annotations

import argparse
import json

from _common import RESULTS


def pool(family: int, seeds: list[int]) -> dict:
    n = wrong = unsupportable = near = within_1pct = 0
    errors, missing = [], []
    for s in seeds:
        path = RESULTS / f"families_f{family}_seed{s}.json"
        if not path.exists():
            missing.append(s)
            continue
        for sc in json.loads(path.read_text())["scenes"]:
            n += 1
            if not sc["ok_wrong"]:
                continue
            wrong += 1
            sup = sc["support"]
            if not sup["supportable"]:
                unsupportable += 1
                near += any("1.5 FWHM" in r for r in sup["reasons"])
            errors.append(sc["sag_error_pct"])
            within_1pct += abs(sc["sag_error_pct"]) <= 1.0
    return dict(
        family=family,
        scenes=n,
        ok_wrong=wrong,
        unsupportable=unsupportable,
        neighbour_within_1p5_fwhm=near,
        within_1pct=within_1pct,
        min_err_pct=min(errors, default=float("nan")),
        max_err_pct=max(errors, default=float("nan")),
        missing_seeds=missing,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--last", type=int, default=56, help="last fresh seed")
    a = ap.parse_args()
    seeds = [20, 21, 30, *range(34, a.last + 1)]
    print(f"fresh seeds {seeds}")
    print(
        "| family | scenes | ok on a wrong curve | unsupportable | neighbour < 1.5 FWHM | within +-1 % | min / max err % | missing seeds |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for f in (1, 2):
        r = pool(f, seeds)
        rate = 100 * r["ok_wrong"] / max(r["scenes"], 1)
        print(
            f"| {f} | {r['scenes']} | {r['ok_wrong']} ({rate:.1f} %) | {r['unsupportable']} | "
            f"{r['neighbour_within_1p5_fwhm']} | {r['within_1pct']} | "
            f"{r['min_err_pct']:.1f} / {r['max_err_pct']:.1f} | {r['missing_seeds'] or '-'} |"
        )


if __name__ == "__main__":
    main()
