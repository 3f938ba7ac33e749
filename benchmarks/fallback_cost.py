"""What the grid fallback (`_refine._grid_starts`, step 9) costs a refused photo.

The fallback runs only where the passes before it found no curve on a wire
(`no_evidence` "no_wire" or `partial_evidence`), so only such photos pay for
it. This script measures them with the fallback on (the default) and off
(`_refine._grid_starts` replaced by one that offers no start), in one
process, interleaved per scene after a warm-up call of each, so that load and
JIT compilation fall on both alike. Scenes: family 2's set of `--seed`
(default 65, the set the fallback was judged on), the first `--n` scenes
(default 8) whose answer with the fallback off is such a refusal; exact
inputs, photo decoded from the rendered JPEG, `measure(record, image=gray,
uncertainty="none")`. Reported: per scene the two times and statuses (they
differ only where the fallback answered), the median of the per-scene ratios
and the summed times.

Run: `python benchmarks/fallback_cost.py [--seed 65] [--n 8]` (writes
results/fallback_cost.{json,md}).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import write_results  # noqa: E402
from paper_tables import library_line, library_state  # noqa: E402

import sagjax  # noqa: E402
from sagjax import _refine  # noqa: E402
from sagjax.synth import family2  # noqa: E402

RENDER_SEED_STRIDE = 100003  # as benchmarks/families.py
REFUSALS = ("no_wire", "partial")


@contextmanager
def fallback_off():
    """`_refine._grid_starts` offering no start: the fallback never runs."""
    original = _refine._grid_starts
    _refine._grid_starts = lambda p, seed, known: None
    try:
        yield
    finally:
        _refine._grid_starts = original


def timed(record, gray):
    t0 = time.perf_counter()
    m = sagjax.measure(record, image=gray, uncertainty="none")
    return time.perf_counter() - t0, m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=65)
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--max-scan", type=int, default=60, help="scenes looked at for refusals")
    args = ap.parse_args(argv)
    specs = family2.family2_set(args.max_scan, seed=args.seed)
    rows, warm = [], False
    for i, spec in enumerate(specs):
        if len(rows) == args.n:
            break
        scene = family2.render_family2(spec, seed=RENDER_SEED_STRIDE * args.seed + i)
        record, gray = dict(scene.record, image=f"f2_{i:03d}.jpg"), scene.gray()
        with fallback_off():
            t_off, m_off = timed(record, gray)
        if m_off.diagnostics.get("choice_reason") not in REFUSALS:
            continue
        if not warm:  # the first refusal warms both paths' compilations
            timed(record, gray)
            with fallback_off():
                timed(record, gray)
            with fallback_off():
                t_off, m_off = timed(record, gray)
            warm = True
        t_on, m_on = timed(record, gray)
        rows.append(
            {
                "index": i,
                "megapixels": gray.size / 1e6,
                "off_s": t_off,
                "on_s": t_on,
                "ratio": t_on / t_off,
                "status_off": m_off.status,
                "status_on": m_on.status,
                "fallback_answered": m_on.diagnostics.get("grid_fallback") is not None,
            }
        )
        print(rows[-1], flush=True)
    fingerprint = library_state()
    ratios = [r["ratio"] for r in rows]
    q = np.percentile(ratios, [25, 75]) if ratios else [np.nan, np.nan]
    summary = {
        "n": len(rows),
        "median_ratio": statistics.median(ratios) if ratios else None,
        "ratio_quartiles": [float(x) for x in q],
        "sum_off_s": sum(r["off_s"] for r in rows),
        "sum_on_s": sum(r["on_s"] for r in rows),
        "median_off_s": statistics.median(r["off_s"] for r in rows) if rows else None,
        "median_on_s": statistics.median(r["on_s"] for r in rows) if rows else None,
    }
    lines = [
        f"Family 2 seed {args.seed}: the first {len(rows)} scenes refused for want of a wire "
        f"(reason no_wire or partial with the fallback off), each measured with the fallback "
        f"off and on, interleaved, after a warm-up of both; {library_line(fingerprint)}.",
        "",
        "| scene | MP | off s | on s | on / off | status off | status on |",
        "|---|---|---|---|---|---|---|",
        *(
            f"| {r['index']} | {r['megapixels']:.1f} | {r['off_s']:.1f} | {r['on_s']:.1f} | "
            f"{r['ratio']:.1f} | {r['status_off']} | {r['status_on']} |"
            for r in rows
        ),
        "",
        f"Median per-scene ratio on / off: {summary['median_ratio']:.2f} (quartiles "
        f"{q[0]:.2f}-{q[1]:.2f}); medians {summary['median_off_s']:.1f} s off, "
        f"{summary['median_on_s']:.1f} s on; summed {summary['sum_off_s']:.0f} s off, "
        f"{summary['sum_on_s']:.0f} s on. Photos that get an answer, or any other refusal, "
        "never run the fallback and pay nothing.",
    ]
    data = {"args": vars(args), "library": fingerprint, "summary": summary, "rows": rows}
    pj, pm = write_results(
        "fallback_cost",
        data,
        "\n".join(lines),
        rerun=f"python benchmarks/fallback_cost.py --seed {args.seed} --n {args.n}",
    )
    print("\n".join(lines[-1:]))
    print(f"wrote {pj} and {pm}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
