"""Two runs of `benchmarks/families.py` side by side, scene by scene.

A change to the estimator is judged by what it does to the same scenes: the
totals that issue 10's targets and the adoption rules read (ok on a wrong
curve, right and ok, right and ok among the supportable scenes) for each
pair of result files, summed over all pairs, and every scene whose status,
check or curve changed (curve RMS to the truth moved by more than
`--rms-change` px).

Run: `python benchmarks/compare_families.py BEFORE.json AFTER.json
[BEFORE2.json AFTER2.json ...]`, e.g. main's and a variant's runs of the same
family and seed. Prints Markdown; writes nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from families import summarise


def scenes(path: Path) -> dict[tuple[int, int], dict]:
    """Per-scene rows of a families result file, keyed by (family, index)."""
    rows = json.loads(Path(path).read_text())["scenes"]
    return {(r["family"], r["index"]): r for r in rows}


# Column name -> key of `families.summarise`, the one definition of the counts
# the targets read (the same function writes each run's own summary).
COUNTS = {
    "scenes": "n",
    "ok": "n_ok",
    "ok_wrong": "ok_wrong",
    "right_ok": "right_ok",
    "right_ok_supportable": "right_ok_supportable",
    "supportable": "n_supportable",
}


def totals(rows: dict) -> dict[str, int]:
    """The counts the targets read, per `COUNTS` column."""
    summary = summarise(list(rows.values()))
    return {col: summary[key] for col, key in COUNTS.items()}


def _state(r: dict) -> str:
    reason = r["diagnostics"].get("choice_reason") or ""
    return r["status"] + (f"/{reason}" if reason else "")


def _verdict(r: dict) -> str:
    if r["ok_wrong"]:
        return "WRONG"
    return "curve right" if r["right"] else "curve off"


def changes(before: dict, after: dict, rms_change_px: float, label: str) -> list[str]:
    """Markdown rows for the scenes present in both runs whose status, check
    or curve (RMS to the truth) changed; `label` names the run pair."""
    out = []
    for key in sorted(before.keys() & after.keys()):
        a, b = before[key], after[key]
        moved = abs(a["curve_rms_px"] - b["curve_rms_px"]) > rms_change_px
        if _state(a) == _state(b) and not moved:
            continue
        sup = "yes" if a["support"]["supportable"] else "no"
        out.append(
            f"| {label} | f{key[0]} #{key[1]} | {sup} | {_state(a)} ({_verdict(a)}, {a['curve_rms_px']:.2f} px) "
            f"| {_state(b)} ({_verdict(b)}, {b['curve_rms_px']:.2f} px, "
            f"{b['sag_error_pct']:+.2f} %) |"
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=Path, help="BEFORE AFTER [BEFORE AFTER ...]")
    ap.add_argument("--rms-change", type=float, default=0.3, help="px (default 0.3)")
    a = ap.parse_args(argv)
    if len(a.files) % 2:
        ap.error("give the result files in pairs: BEFORE AFTER [BEFORE AFTER ...]")
    keys = tuple(COUNTS)
    print("| before | after | " + " | ".join(keys) + " |")
    print("|---|---|" + "---|" * len(keys))
    sums = {k: [0, 0] for k in keys}
    rows = []
    for b_path, a_path in zip(a.files[::2], a.files[1::2], strict=True):
        before, after = scenes(b_path), scenes(a_path)
        tb, ta = totals(before), totals(after)
        for k in keys:
            sums[k][0] += tb[k]
            sums[k][1] += ta[k]
        cells = " | ".join(f"{tb[k]} -> {ta[k]}" for k in keys)
        print(f"| {b_path.name} | {a_path.name} | {cells} |")
        rows += changes(before, after, a.rms_change, b_path.stem)
    print("| all | all | " + " | ".join(f"{v[0]} -> {v[1]}" for v in sums.values()) + " |")
    print()
    print(f"{len(rows)} scenes changed status, check or curve (> {a.rms_change} px):")
    print()
    print("| before run | scene | supportable | before | after |")
    print("|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
