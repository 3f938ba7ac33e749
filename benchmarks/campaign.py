"""Wall time of `sagjax campaign` (Dask, N local workers) against the serial CLI, same records.

Renders `--n` synthetic records (`synth.broad_set`, one image size, 640 x 480
by default, so every process compiles the estimator once), then, paired in
one run on the same machine:

1. warm-up: `sagjax measure` on one record fills a fresh persistent
   compilation cache (both arms then start from the same warm cache, as a
   crew's laptop or a cluster does after its first survey);
2. serial: `sagjax measure --json RECORDS...` in one process;
3. campaign: `sagjax campaign RECORDS... --out T.parquet --workers N` for
   each N of `--workers` (a fresh table each time: nothing skipped).

Each arm is a fresh subprocess timed from start to exit (process start,
imports, cluster start-up and loading the compiled estimator included). The
campaign's rows are compared with the serial CLI's (every column but the
timings), so the speed-up is for the same answers.

    python benchmarks/campaign.py            # 48 records, 2 workers
    python benchmarks/campaign.py --quick    # 12 records (results/campaign_quick.*)

Results: results/campaign.json and .md, with the machine (its cores and load:
on a shared machine other people's jobs take cores too, which the load
average at the start and the end shows).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402

from sagjax import campaign, synth  # noqa: E402

SET_SEED = 11


def write_records(folder: Path, n: int, size: tuple[int, int]) -> list[str]:
    specs = synth.broad_set(n, seed=SET_SEED, image_size=size)
    return [
        str(synth.write_scene(synth.render(s, seed=i), folder / f"span{i:03d}", "record"))
        for i, s in enumerate(specs)
    ]


def timed(cmd: list[str], env: dict) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    return time.perf_counter() - t0, proc


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        if a is None or b is None:
            return a is b
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def row_differences(serial: dict[str, list[dict]], table_path: Path) -> int:
    """How many (record, column) cells differ between the table and the
    serial CLI's rows, timings aside."""
    got = table_rows(table_path)
    n = abs(len(got) - len(serial))
    for a, rows in serial.items():
        for s, t in zip(rows, got.get(a, []), strict=False):
            for k in set(s) | set(t):
                if not k.startswith(campaign.TIMING_COLUMNS_PREFIX) and not _same(
                    s.get(k), t.get(k)
                ):
                    n += 1
    return n


def measure_seconds(rows_by_record: dict[str, list[dict]]) -> float:
    """Sum of the records' own measurement times (`timing_total_s`, one per
    record): the work, without process start-up, tracing waits or the cluster."""
    return float(sum((rows[0].get("timing_total_s") or 0.0) for rows in rows_by_record.values()))


def table_rows(path: Path) -> dict[str, list[dict]]:
    got: dict[str, list[dict]] = {}
    for r in campaign.read_table(path).to_dict("records"):
        r = {k: campaign._clean(v) for k, v in r.items()}
        got.setdefault(r["record_abspath"], []).append(r)
    return got


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=48, help="records (default 48)")
    ap.add_argument("--workers", default="2", help="comma-separated worker counts (default 2)")
    ap.add_argument("--image-size", default="640x480", help="WxH of every record's photo")
    ap.add_argument("--uncertainty", default="linear", choices=("none", "linear"))
    ap.add_argument("--quick", action="store_true", help="12 records")
    args = ap.parse_args(argv)
    n = 12 if args.quick else args.n
    size = tuple(int(v) for v in args.image_size.lower().split("x"))
    workers = [int(w) for w in args.workers.split(",")]
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="sagjax-campaign-bench-") as tmp:
        tmp = Path(tmp)
        records = write_records(tmp / "records", n, size)
        env = dict(os.environ, SAGJAX_CACHE_DIR=str(tmp / "jaxcache"), JAX_PLATFORMS="cpu")
        cli = [sys.executable, "-m", "sagjax.cli"]
        unc = ["--uncertainty", args.uncertainty]
        t_warm, proc = timed([*cli, "measure", records[0], *unc], env)
        print(f"warm-up (fills the compilation cache): {t_warm:.1f} s", flush=True)
        t_serial, proc = timed([*cli, "measure", "--json", *records, *unc], env)
        assert proc.returncode in (0, 1), proc.stderr[-3000:]
        dicts = [json.loads(x) for x in proc.stdout.splitlines() if x.startswith("{")]
        assert len(dicts) == len(records), proc.stderr[-3000:]
        serial = {
            os.path.abspath(p): campaign.record_rows(p, [d])
            for p, d in zip(records, dicts, strict=True)
        }
        statuses: dict[str, int] = {}
        for d in dicts:
            statuses[d["status"]] = statuses.get(d["status"], 0) + 1
        print(f"serial: {t_serial:.1f} s for {n} records", flush=True)
        runs = []
        for w in workers:
            out = tmp / f"w{w}.parquet"
            t, proc = timed(
                [*cli, "campaign", *records, "--out", str(out), "--workers", str(w), *unc]
                + ["--no-progress"],
                env,
            )
            assert proc.returncode in (0, 1), proc.stderr[-3000:]
            diffs = row_differences(serial, out)
            runs.append(
                {
                    "workers": w,
                    "wall_s": t,
                    "sum_of_record_measure_s": measure_seconds(table_rows(out)),
                    "speedup_vs_serial": t_serial / t,
                    "cells_differing_from_serial": diffs,
                    "summary_line": proc.stdout.strip().splitlines()[-1],
                }
            )
            print(f"campaign, {w} workers: {t:.1f} s ({t_serial / t:.2f}x), {diffs} cells differ")
    load_end = os.getloadavg()[0]
    data = {
        "records": n,
        "image_size_px": list(size),
        "uncertainty": args.uncertainty,
        "statuses": statuses,
        "warm_up_s": t_warm,
        "serial_wall_s": t_serial,
        "serial_sum_of_record_measure_s": measure_seconds(serial),
        "campaign": runs,
        "load_avg_1min_start_end": [load_start, load_end],
    }
    cores = os.cpu_count()
    lines = [
        f"{n} synthetic records ({size[0]} x {size[1]} px, `broad_set` seed {SET_SEED}; "
        f"statuses {statuses}), uncertainty {args.uncertainty}. Each arm is one fresh "
        "process from start to exit, all starting from the same warm compilation cache "
        f"(the warm-up run that filled it took {t_warm:.1f} s).",
        "",
        f"**Machine: {cores} cores, shared with other engineers' jobs** (1-min load "
        f"average {load_start:.1f} at the start, {load_end:.1f} at the end): the workers "
        "compete with them for the cores, so these ratios say little about N free cores.",
        "",
        "| run | wall time (s) | vs serial | sum of the records' own measure times (s) "
        "| cells differing from the serial rows |",
        "|---|---|---|---|---|",
        f"| serial `sagjax measure --json` | {t_serial:.1f} | 1.00x | "
        f"{data['serial_sum_of_record_measure_s']:.1f} | - |",
    ]
    for r in runs:
        lines.append(
            f"| `sagjax campaign --workers {r['workers']}` | {r['wall_s']:.1f} | "
            f"{r['speedup_vs_serial']:.2f}x | {r['sum_of_record_measure_s']:.1f} | "
            f"{r['cells_differing_from_serial']} |"
        )
    lines += [
        "",
        "The campaign's wall time includes starting the local cluster (scheduler, worker "
        "processes) and each worker loading the compiled estimator from the cache once (the "
        "first record a process measures includes tracing the estimator: its time is in the "
        "sum). The serial process already spreads each measurement over the cores (XLA's "
        "threads), so on 2 shared cores N workers mostly trade that for process-level "
        "parallelism; the sum of the records' own times shows how much slower each record "
        "gets when the workers and the other users share the cores. The design is the one a "
        "many-core machine or a cluster (`--scheduler`) uses.",
    ]
    name = "campaign_quick" if args.quick else "campaign"
    rerun = "python benchmarks/campaign.py" + (" --quick" if args.quick else "")
    pj, pm = write_results(name, data, "\n".join(lines) + "\n", rerun=rerun)
    print(f"wrote {pj} and {pm}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
