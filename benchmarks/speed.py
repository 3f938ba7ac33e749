"""Speed and memory of one 25-megapixel measurement, as a user runs it.

The photo is the paper's field scene (`synth.paper_table_views()` row 24,
5686 x 4426 px, seed 24) written to a temporary folder with `write_scene` and
measured from its record FILE. Measured, in this order (one process, warm
JIT unless stated):

1. OpenCV decode of the JPEG to grayscale (`cv2.imread(path,
   cv2.IMREAD_GRAYSCALE)`), median of 5: the yardstick.
2. `sagjax.measure(record_path)` (refine, catenary, uncertainty none) after
   two warm-up calls, median of 5, with the split of `diagnostics["timings_s"]`
   and the ratio to the decode (issue target <= 2x).
   The target's ratio is taken from pairs: 15 rounds of (decode, measure),
   median of the per-pair ratios with its quartiles (`time_paired`).
3. The same for `method="paper"`, with its `timings_s` split (evidence,
   search). As a cross-check (and as the split, should the diagnostics carry
   none) the evidence part is also timed by wrapping
   `sagjax._evidence.build_tiled_map`, the one call that filters the band.
4. Recompilation: a second record of the same image size with another span in
   the image (row 26, another camera position) measured after the first;
   compilations are counted with `jax.monitoring` (backend compile events) and
   named from `jax_log_compiles` messages. Target: 0 for refine.
5. `uncertainty="linear"` and `uncertainty="mcmc"` (default settings) after a
   warm-up call (issue target for mcmc: <= 10 s on this 2-core machine).
6. Peak RSS (`ru_maxrss`) of fresh child processes that measure the record
   (refine, paper; issue target < 1 GB), beside one that only imports and
   decodes, for scale.
7. Cold-start CLI, `sagjax measure RECORD --json --uncertainty none` in a fresh
   process: (i) `--no-cache`, (ii) an empty `SAGJAX_CACHE_DIR` (fills it),
   (iii) the same, now filled, cache.

`--cold-cli` runs only the issue's cold-start check and writes
`speed_cold_cli.*`: N (`--reps`, default 7) interleaved pairs of fresh
processes, `python -c "import jax, cv2, numpy"` (the floor) and `sagjax
measure data/lab_thread/record.json` (default options) on a filled cache
folder, medians and the per-pair ratio (target <= 2.5x); before them one run
on the empty folder and one instrumented run with the time breakdown.

Before timing, the 1-minute load average is checked; above 1.5 the script
waits (up to 4 minutes) for it to drop and reports what it was.

Run: `python benchmarks/speed.py`; `--quick` is a smoke test (image_scale 0.35,
one repetition, a short MCMC chain) written to `speed_quick.*`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402
from paper_tables import library_line, library_state  # noqa: E402

import sagjax  # noqa: E402
import sagjax._evidence as _ev  # noqa: E402
from sagjax import synth  # noqa: E402

ROW_MAIN, ROW_SECOND = 24, 26
LOAD_MAX = 1.5
LOAD_WAIT_S = 240.0
DECODE_TARGET_X = 2.0
MCMC_TARGET_S = 10.0
RSS_TARGET_MB = 1024.0


# ----------------------------------------------------------------------------
# Set-up.


def write_records(folder: Path, scale: float) -> tuple[Path, Path, dict]:
    """Render rows ROW_MAIN and ROW_SECOND and write them as a user's files."""
    views = synth.paper_table_views(image_scale=scale)
    paths, truth = [], {}
    for row in (ROW_MAIN, ROW_SECOND):
        scene = synth.render(views[row].spec, seed=row)
        paths.append(synth.write_scene(scene, folder, f"row{row}"))
        truth[row] = {
            "sag_m": float(scene.truth["sag_m"]),
            "ends_px": np.asarray(scene.record["ends_px"]).tolist(),
            "image_size_px": [int(scene.image.shape[1]), int(scene.image.shape[0])],
            "jpeg_bytes": len(scene.jpeg_bytes),
        }
    return paths[0], paths[1], truth


def load_state(max_wait_s: float = LOAD_WAIT_S) -> dict:
    """Wait (bounded) for the 1-minute load to drop below LOAD_MAX; say what it was."""
    t0 = time.monotonic()
    first = os.getloadavg()[0]
    load = first
    while load > LOAD_MAX and time.monotonic() - t0 < max_wait_s:
        time.sleep(15)
        load = os.getloadavg()[0]
    return {
        "load_1min_at_start": first,
        "load_1min_when_timing": load,
        "waited_s": time.monotonic() - t0,
        "quiet": load <= LOAD_MAX,
    }


def med(xs):
    return float(statistics.median(xs))


# ----------------------------------------------------------------------------
# In-process timings.


def time_decode(path: Path, n: int) -> dict:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        ts.append(time.perf_counter() - t0)
    return {"median_s": med(ts), "all_s": ts, "shape": list(img.shape)}


class EvidenceTimer:
    """Wraps `_evidence.build_tiled_map` to time the paper method's filtering.

    `_paper` looks the function up on the module at each call (`ev.build_tiled_map`),
    so replacing the module attribute is enough; it is restored on exit."""

    def __init__(self):
        self.spent_s = 0.0
        self._orig = _ev.build_tiled_map

    def __enter__(self):
        orig = self._orig

        def timed(*a, **kw):
            t0 = time.perf_counter()
            try:
                return orig(*a, **kw)
            finally:
                self.spent_s += time.perf_counter() - t0

        _ev.build_tiled_map = timed
        return self

    def __exit__(self, *exc):
        _ev.build_tiled_map = self._orig

    def take(self) -> float:
        s, self.spent_s = self.spent_s, 0.0
        return s


def time_measure(path: Path, n: int, warmup: int, **kw) -> dict:
    """Median wall time of `sagjax.measure(path, **kw)` and of its timing split."""
    for _ in range(warmup):
        sagjax.measure(path, **kw)
    totals, splits, evidence = [], [], []
    paper = kw.get("method") == "paper"
    with EvidenceTimer() as et:
        for _ in range(n):
            et.take()
            t0 = time.perf_counter()
            m = sagjax.measure(path, **kw)
            totals.append(time.perf_counter() - t0)
            splits.append(dict(m.diagnostics.get("timings_s", {})))
            evidence.append(et.take())
    keys = list(splits[0])
    split = {k: med([s.get(k, float("nan")) for s in splits]) for k in keys}
    if paper:
        # Cross-check of the library's own split (and the split itself where
        # the diagnostics carry none).
        split["evidence (wrapped build_tiled_map)"] = med(evidence)
        if "search" not in split:
            split["search + rest (total - read - evidence)"] = med(
                [s["total"] - s["read"] - e for s, e in zip(splits, evidence, strict=True)]
            )
    out = {
        "median_s": med(totals),
        "all_s": totals,
        "split_median_s": split,
        "status": m.status,
        "sag_m": m.sag_m,
        "candidate_sag_m": m.diagnostics.get("candidate_sag_m"),
        "sag_std_m": m.sag_std_m,
    }
    if m.uncertainty and "mcmc" in m.uncertainty:
        d = m.uncertainty["mcmc"]["diagnostics"]
        out["mcmc"] = {k: d[k] for k in ("n_walkers", "n_steps", "burn_in", "acceptance_fraction",
                                         "autocorr_time_max", "chain_over_tau")}  # fmt: skip
    return out


def time_paired(path: Path, n: int, warmup: int) -> dict:
    """The issue's ratio, measured in pairs: each of `n` rounds decodes the JPEG
    and then measures the record (refine, uncertainty none), so both halves of
    a pair see the same machine state. On a shared VM the decode alone moves by
    10-20 % between runs; the median of the per-pair ratios is steadier than a
    ratio of two medians taken minutes apart."""
    jpg = path.with_suffix(".jpg")
    for _ in range(warmup):
        sagjax.measure(path, method="refine", uncertainty="none")
    dec, tot = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE)
        dec.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        sagjax.measure(path, method="refine", uncertainty="none")
        tot.append(time.perf_counter() - t0)
    ratios = sorted(t / d for t, d in zip(tot, dec, strict=True))
    q = lambda p: float(np.quantile(ratios, p))  # noqa: E731
    return {
        "n": n,
        "decode_median_s": med(dec),
        "refine_median_s": med(tot),
        "ratio_median": med(ratios),
        "ratio_p25": q(0.25),
        "ratio_p75": q(0.75),
        "ratios": ratios,
    }


class CompileCounter:
    """Counts XLA backend compilations (jax.monitoring) and names them (log_compiles)."""

    def __init__(self):
        self.active = False
        self.n = 0
        self.names: list[str] = []
        jax.monitoring.register_event_duration_secs_listener(self._on_event)
        self._handler = logging.Handler()
        self._handler.emit = self._on_log

    def _on_event(self, event, duration, **kw):
        if self.active and event == "/jax/core/compile/backend_compile_duration":
            self.n += 1

    def _on_log(self, record):
        msg = record.getMessage()
        if self.active and msg.startswith("Finished XLA compilation of"):
            self.names.append(msg.split(" of ", 1)[1].split(" in ")[0])

    @contextlib.contextmanager
    def counting(self):
        self.n, self.names = 0, []
        log = logging.getLogger("jax")
        log.addHandler(self._handler)
        jax.config.update("jax_log_compiles", True)
        self.active = True
        try:
            yield self
        finally:
            self.active = False
            jax.config.update("jax_log_compiles", False)
            log.removeHandler(self._handler)


def recompiles(counter: CompileCounter, first: Path, second: Path, method: str) -> dict:
    """Compilations in a call on `second` after `first` was measured (warm)."""
    sagjax.measure(first, method=method, uncertainty="none")
    with counter.counting():
        t0 = time.perf_counter()
        m = sagjax.measure(second, method=method, uncertainty="none")
        wall = time.perf_counter() - t0
    n, names = counter.n, list(counter.names)
    with counter.counting():
        t0 = time.perf_counter()
        sagjax.measure(second, method=method, uncertainty="none")
        wall_again = time.perf_counter() - t0
    return {
        "compilations_second_record": n,
        "compiled": sorted(set(names)),
        "compiled_same_record_again": sorted(set(counter.names)),
        "wall_s": wall,
        "compilations_same_record_again": counter.n,
        "wall_again_s": wall_again,
        "status": m.status,
        "ends_px_first": sagjax.load_record(first).ends_px.tolist(),
        "ends_px_second": sagjax.load_record(second).ends_px.tolist(),
    }


# ----------------------------------------------------------------------------
# Fresh processes.

_RSS_CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
mode, path = sys.argv[1], sys.argv[2]
import sagjax
if mode == "decode":
    rec = sagjax.load_record(path)
    sagjax.read_gray(rec.image_path)
    status = "decoded"
else:
    status = sagjax.measure(path, method=mode, uncertainty="none").status
hwm_kb = None
with open("/proc/self/status") as f:
    for line in f:
        if line.startswith("VmHWM:"):
            hwm_kb = int(line.split()[1])
print(json.dumps({"maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                  "vmhwm_kb": hwm_kb, "status": status, "wall_s": time.perf_counter() - t0}))
"""


def peak_rss(path: Path, mode: str) -> dict:
    """Peak RSS of a fresh interpreter that measures (or only reads) the record.

    Linux keeps a process's ru_maxrss across exec, and a child forked from
    this (large) benchmark process starts with a copy of its memory map, so
    a child exec'd directly would report this process's peak. The child is
    therefore started by a small shell that forks it (the `; exit` stops the
    shell from exec'ing in place); VmHWM from /proc is reported beside it as a
    cross-check (it belongs to the child's own memory map)."""
    cmd = [
        "/bin/sh",
        "-c",
        '"$@"; exit $?',
        "sh",
        sys.executable,
        "-c",
        _RSS_CHILD,
        mode,
        str(path),
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if p.returncode != 0:
        return {"error": p.stderr[-2000:], "returncode": p.returncode}
    d = json.loads(p.stdout.strip().splitlines()[-1])
    d["maxrss_mb"] = d["maxrss_kb"] / 1024.0  # Linux reports kilobytes
    d["vmhwm_mb"] = d["vmhwm_kb"] / 1024.0 if d["vmhwm_kb"] else None
    return d


def sagjax_cli() -> list[str]:
    exe = Path(sys.executable).parent / "sagjax"
    if exe.exists():
        return [str(exe)]
    found = shutil.which("sagjax")
    return [found] if found else [sys.executable, "-m", "sagjax.cli"]


def cli_run(path: Path, *, no_cache: bool, cache_dir: Path | None) -> dict:
    cmd = [*sagjax_cli(), "measure", str(path), "--json", "--uncertainty", "none"]
    if no_cache:
        cmd.append("--no-cache")
    env = dict(os.environ)
    env.pop("SAGJAX_CACHE_DIR", None)
    if cache_dir is not None:
        env["SAGJAX_CACHE_DIR"] = str(cache_dir)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - t0
    out = {"cmd": " ".join(cmd), "wall_s": wall, "returncode": p.returncode}
    try:
        d = json.loads(p.stdout.strip().splitlines()[-1])
        out |= {"status": d["status"], "sag_m": d["sag_m"]}
    except (ValueError, IndexError, KeyError):
        out["stderr"] = p.stderr[-2000:]
    if cache_dir is not None:
        files = [f for f in cache_dir.rglob("*") if f.is_file()]
        out["cache_files"] = len(files)
        out["cache_mb"] = sum(f.stat().st_size for f in files) / 2**20
    return out


def cold_cli(path: Path, tmp: Path) -> dict:
    cache = tmp / "jax_cache"
    return {
        "no_cache": cli_run(path, no_cache=True, cache_dir=None),
        "empty_cache": cli_run(path, no_cache=False, cache_dir=cache),
        "filled_cache": cli_run(path, no_cache=False, cache_dir=cache),
    }


# ----------------------------------------------------------------------------
# Cold CLI against the import floor (`--cold-cli`): fresh processes, paired.

FLOOR_CMD = [sys.executable, "-c", "import jax, cv2, numpy"]
COLD_RECORD = Path(__file__).resolve().parents[1] / "data" / "lab_thread" / "record.json"
COLD_TARGET_X = 2.5

# One more cold run, instrumented: where the time of a filled-cache run goes
# (import; JAX's tracing, lowering and XLA compilation or cache retrieval from
# jax.monitoring; the rest of the measurement; interpreter exit is the wall
# time the parent sees minus the child's own clock).
_BREAKDOWN_CHILD = r"""
import json, os, sys, time
t0 = time.perf_counter()
import jax
spent = {}
def on(event, seconds, **kw):
    spent[event] = spent.get(event, 0.0) + seconds
jax.monitoring.register_event_duration_secs_listener(on)
from sagjax import cli
t1 = time.perf_counter()
try:  # sagjax's own cache reads, timed by wrapping them (absent in older checkouts)
    from sagjax import _aot
    timed = {"_read": "exported_read", "_read_executable": "executable_read",
             "_custom_calls_ready": "lapack_setup"}
    for fn, label in list(timed.items()):
        if not hasattr(_aot, fn):
            continue
        def wrap(f, label=label):
            def w(*a, **k):
                s = time.perf_counter()
                try:
                    return f(*a, **k)
                finally:
                    spent[label] = spent.get(label, 0.0) + time.perf_counter() - s
                    spent[label + "_n"] = spent.get(label + "_n", 0) + 1
            return w
        setattr(_aot, fn, wrap(getattr(_aot, fn)))
except ImportError:
    pass
import contextlib, io
with contextlib.redirect_stdout(io.StringIO()):
    rc = cli.main(["measure", sys.argv[1]])
t2 = time.perf_counter()
ev = lambda k: spent.get("/jax/" + k, 0.0)
print(json.dumps({"rc": rc, "import_s": t1 - t0, "measure_s": t2 - t1,
    "trace_s": ev("core/compile/jaxpr_trace_duration"),
    "lower_s": ev("core/compile/jaxpr_to_mlir_module_duration"),
    "xla_compile_or_cache_s": ev("core/compile/backend_compile_duration"),
    "cache_retrieval_s": ev("compilation_cache/cache_retrieval_time_sec"),
    **{k: v for k, v in spent.items() if not k.startswith("/")},
    "child_s": time.perf_counter() - t0}), flush=True)
if hasattr(cli, "run"):  # exit as the `sagjax` command does (no interpreter teardown)
    os._exit(0)
"""


def _fresh(cmd: list[str], env: dict) -> dict:
    """Wall time of one fresh process (and its exit code). It runs in the
    cache's parent folder: `python -m` puts the working folder first on
    sys.path, which would shadow a `--pythonpath` checkout with this one."""
    t0 = time.perf_counter()
    cwd = Path(env["SAGJAX_CACHE_DIR"]).parent
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, cwd=cwd)
    out = {"wall_s": time.perf_counter() - t0, "returncode": p.returncode}
    if p.returncode not in (0, 1):  # 1 is a refused record, still an answer
        out["stderr"] = p.stderr[-2000:]
    return out


def _cli_env(cache: Path, pythonpath: str | None) -> dict:
    env = dict(os.environ, SAGJAX_CACHE_DIR=str(cache), JAX_PLATFORMS="cpu")
    if pythonpath:  # another checkout's sagjax (a before/after comparison)
        env["PYTHONPATH"] = pythonpath
    return env


def cold_cli_paired(record: Path, reps: int, tmp: Path, pythonpath: str | None) -> dict:
    """N interleaved pairs of (import floor, cold `sagjax measure RECORD`) on a
    filled cache, each in a fresh process; the order inside a pair alternates
    so that a drift in load favours neither. Before them: one run on an empty
    cache folder (it fills it) and one instrumented run (the breakdown)."""
    cache = tmp / "cold_cache"
    env = _cli_env(cache, pythonpath)
    cli = [*sagjax_cli(), "measure", str(record)]
    if pythonpath:
        cli = [sys.executable, "-m", "sagjax.cli", "measure", str(record)]
    res: dict = {"record": str(record), "reps": reps, "cli_cmd": " ".join(cli),
                 "floor_cmd": " ".join(FLOOR_CMD[:2]) + ' "' + FLOOR_CMD[2] + '"',
                 "pythonpath": pythonpath, "load_1min_start": os.getloadavg()[0]}  # fmt: skip
    res["empty_cache"] = _fresh(cli, env)
    files = [f for f in cache.rglob("*") if f.is_file()]
    res["empty_cache"] |= {
        "cache_files": len(files),
        "cache_mb": sum(f.stat().st_size for f in files) / 2**20,
        "exported_files": sum(1 for f in files if f.suffix == ".jaxexport"),
        "executable_files": sum(1 for f in files if f.suffix == ".jaxexe"),
    }
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-c", _BREAKDOWN_CHILD, str(record)],
        capture_output=True, text=True, env=env, check=False, cwd=tmp,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    try:
        bd = json.loads(p.stdout.strip().splitlines()[-1])
        bd |= {"wall_s": wall, "start_and_exit_s": wall - bd["child_s"]}
    except (ValueError, IndexError):
        bd = {"error": p.stderr[-2000:]}
    res["breakdown_filled"] = bd
    pairs = []
    for i in range(reps):
        order = ("floor", "cli") if i % 2 == 0 else ("cli", "floor")
        row = {"load_1min": os.getloadavg()[0]}
        for what in order:
            row[what] = _fresh(FLOOR_CMD if what == "floor" else cli, env)
        pairs.append(row)
        print(f"  pair {i + 1}/{reps}: floor {row['floor']['wall_s']:.2f} s, cli "
              f"{row['cli']['wall_s']:.2f} s, load {row['load_1min']:.2f}", flush=True)  # fmt: skip
    res["pairs"] = pairs
    fl = [r["floor"]["wall_s"] for r in pairs]
    cl = [r["cli"]["wall_s"] for r in pairs]
    ratios = [c / f for c, f in zip(cl, fl, strict=True)]
    q = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3
    res |= {
        "floor_median_s": med(fl),
        "cli_median_s": med(cl),
        "ratio_of_medians": med(cl) / med(fl),
        "pair_ratio_median": med(ratios),
        "pair_ratio_p25": q[0],
        "pair_ratio_p75": q[2],
        "cli_returncodes": sorted({r["cli"]["returncode"] for r in pairs}),
        "load_1min_end": os.getloadavg()[0],
        "load_1min_median": med([r["load_1min"] for r in pairs]),
    }
    res["pass"] = res["pair_ratio_median"] <= COLD_TARGET_X
    return res


def cold_markdown(res: dict) -> str:
    e, bd = res["empty_cache"], res["breakdown_filled"]
    L = [
        f"Record `{Path(res['record']).relative_to(COLD_RECORD.parents[2])}` with default options "
        f"(`{' '.join(res['cli_cmd'].split()[-2:])}`, uncertainty linear); every run a fresh "
        "process with `SAGJAX_CACHE_DIR` set to one throwaway folder"
        + (f"; sagjax from `PYTHONPATH={res['pythonpath']}`" if res["pythonpath"] else "")
        + f". Load (1-min) {res['load_1min_start']:.2f} at start, median "
        f"{res['load_1min_median']:.2f} over the pairs, {res['load_1min_end']:.2f} at the end.\n",
        f"## Cold CLI against the import floor (paired, {res['reps']} rounds)\n",
        "| what | median s |",
        "|---|---|",
        f"| `{res['floor_cmd']}` (floor) | {res['floor_median_s']:.2f} |",
        f"| `sagjax measure RECORD`, cache filled | {res['cli_median_s']:.2f} |",
        f"\nPer-pair ratio cli / floor: median **{res['pair_ratio_median']:.2f} x** (quartiles "
        f"{res['pair_ratio_p25']:.2f}-{res['pair_ratio_p75']:.2f}); ratio of the medians "
        f"{res['ratio_of_medians']:.2f} x. Target <= {COLD_TARGET_X} x: "
        f"**{'PASS' if res['pass'] else 'FAIL'}**. Exit codes {res['cli_returncodes']}.\n",
        "| round | load | floor s | cli s | ratio |",
        "|---|---|---|---|---|",
    ]
    for i, r in enumerate(res["pairs"]):
        f, c = r["floor"]["wall_s"], r["cli"]["wall_s"]
        L.append(f"| {i + 1} | {r['load_1min']:.2f} | {f:.2f} | {c:.2f} | {c / f:.2f} |")
    L.append(
        f"\nEmpty cache folder (first run, fills it): {e['wall_s']:.2f} s, exit {e['returncode']}, "
        f"{e['cache_files']} files ({e['exported_files']} exported computations, "
        f"{e.get('executable_files', 0)} compiled executables), "
        f"{e['cache_mb']:.1f} MB.\n"
    )
    L.append("## Where a filled-cache run goes (one instrumented run)\n")
    if "error" in bd:
        L.append(f"error: {bd['error'][-500:]}")
    else:
        reads = [k for k in ("exported_read", "executable_read") if k in bd]
        rest = bd["measure_s"] - bd["trace_s"] - bd["lower_s"] - bd["xla_compile_or_cache_s"]
        rest -= sum(bd[k] for k in reads)
        what = {
            "exported_read": "reading the exported computations (`jax.export.deserialize`)",
            "executable_read": "reading the compiled executables (XLA deserialization; of "
            f"which filling jaxlib's LAPACK table, importing scipy.linalg, "
            f"{bd.get('lapack_setup', 0.0):.2f} s)",
        }
        L += [
            "| part | s |",
            "|---|---|",
            f"| interpreter start + exit | {bd['start_and_exit_s']:.2f} |",
            f"| `import sagjax.cli` (jax, equinox, cv2, ...) | {bd['import_s']:.2f} |",
            *(f"| {what[k]}, {bd[k + '_n']} calls | {bd[k]:.2f} |" for k in reads),
            f"| JAX tracing | {bd['trace_s']:.2f} |",
            f"| lowering to MLIR | {bd['lower_s']:.2f} |",
            f"| XLA compilation or persistent-cache load (of which retrieval "
            f"{bd['cache_retrieval_s']:.2f}) | {bd['xla_compile_or_cache_s']:.2f} |",
            f"| the rest of the measurement (image, filters, solvers running, Python) | {rest:.2f} |",
            f"| wall | {bd['wall_s']:.2f} |",
        ]
    return "\n".join(L) + "\n"


# ----------------------------------------------------------------------------
# Report.


def _f(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def markdown(res: dict) -> str:
    L = []
    if res["quick"]:
        L.append(
            f"**Quick smoke run** (image_scale {res['image_scale']}, 1 repetition): not 25 MP.\n"
        )
    W, H = res["image_size_px"]
    ld, lib = res["load"], res["library"]
    L.append(library_line(lib) + ".\n")
    L.append(
        f"Photo: the paper's field scene (paper_table_views row {ROW_MAIN}, seed {ROW_MAIN}), "
        f"{W} x {H} px ({W * H / 1e6:.1f} MP), JPEG {res['jpeg_bytes'] / 2**20:.1f} MiB, measured "
        f"from its record file. Load (1-min) {ld['load_1min_at_start']:.2f} at start, "
        f"{ld['load_1min_when_timing']:.2f} when timing began (waited {ld['waited_s']:.0f} s"
        f"{'' if ld['quiet'] else '; the machine never got quiet, numbers may be inflated'}); "
        f"{ld['load_1min_at_end']:.2f} at the end.\n"
    )
    dec = res["decode"]["median_s"]
    L.append("## End to end (warm JIT, medians)\n")
    L.append("| what | median s | x decode | status | sag m |")
    L.append("|---|---|---|---|---|")
    L.append(f"| cv2.imread grayscale (decode) | {dec:.3f} | 1.00 | | |")
    for key, label in (
        ("refine", "measure refine, uncertainty none"),
        ("paper", "measure paper"),
        ("linear", "measure refine, uncertainty linear"),
        ("mcmc", f"measure refine, uncertainty mcmc ({res['mcmc_options'] or 'defaults'})"),
    ):
        r = res[key]
        L.append(
            f"| {label} | {r['median_s']:.3f} | {r['median_s'] / dec:.2f} | {r['status']} | "
            f"{_f(r['sag_m'], '.4f')} |"
        )
    pr = res["paired"]
    L.append(
        f"\nPaired (the target's measurement): {pr['n']} rounds of decode then refine, "
        f"median per-pair ratio **{pr['ratio_median']:.2f} x** (quartiles "
        f"{pr['ratio_p25']:.2f}-{pr['ratio_p75']:.2f}); medians in those rounds: decode "
        f"{pr['decode_median_s']:.3f} s, refine {pr['refine_median_s']:.3f} s."
    )
    L.append("\n## Time split (medians, s)\n")
    for key in ("refine", "paper"):
        sp = res[key]["split_median_s"]
        L.append(f"**{key}**: " + ", ".join(f"{k} {v:.3f}" for k, v in sp.items()) + "\n")
    if "mcmc" in res["mcmc"]:
        d = res["mcmc"]["mcmc"]
        L.append(
            f"MCMC settings: {d['n_walkers']} walkers x {d['n_steps']} steps (+{d['burn_in']} burn), "
            f"acceptance {d['acceptance_fraction']:.2f}, chain/tau {d['chain_over_tau']:.0f}.\n"
        )
    L.append("## Recompilation on a second record (same size, other span)\n")
    L.append("| method | compilations, 2nd record | compiled | same record again | wall s |")
    L.append("|---|---|---|---|---|")
    for key in ("refine", "paper"):
        r = res["recompile"][key]
        L.append(
            f"| {key} | {r['compilations_second_record']} | {', '.join(r['compiled']) or '-'} | "
            f"{r['compilations_same_record_again']} | {r['wall_s']:.2f} |"
        )
    L.append("\n## Peak memory of a fresh process (ru_maxrss)\n")
    L.append("| child | ru_maxrss MB | VmHWM MB | wall s | status |")
    L.append("|---|---|---|---|---|")
    for key, r in res["rss"].items():
        if "error" in r:
            L.append(f"| {key} | error | | | rc {r['returncode']} |")
        else:
            L.append(
                f"| {key} | {r['maxrss_mb']:.0f} | {_f(r['vmhwm_mb'], '.0f')} | {r['wall_s']:.1f} | "
                f"{r['status']} |"
            )
    L.append(
        "\nThe child is forked by a small shell, not by this benchmark process: Linux carries "
        "ru_maxrss across exec, so a child forked from a large parent would report the parent's "
        "peak (see `peak_rss`)."
    )
    L.append("\n## Cold-start CLI (fresh process, `--json --uncertainty none`)\n")
    L.append("| cache | wall s | rc | status | cache files / MB after |")
    L.append("|---|---|---|---|---|")
    for key, label in (
        ("no_cache", "--no-cache"),
        ("empty_cache", "empty SAGJAX_CACHE_DIR (fills it)"),
        ("filled_cache", "same, now filled"),
    ):
        r = res["cli"][key]
        cache = f"{r['cache_files']} / {r['cache_mb']:.1f}" if "cache_files" in r else "-"
        L.append(
            f"| {label} | {r['wall_s']:.2f} | {r['returncode']} | {r.get('status', 'error')} | "
            f"{cache} |"
        )
    L.append("\n## Targets\n")
    for t in res["targets"]:
        L.append(f"- **{'PASS' if t['pass'] else 'FAIL'}** {t['target']}: {t['value']}")
    return "\n".join(L) + "\n"


def targets(res: dict) -> list[dict]:
    rss = [r.get("maxrss_mb") for k, r in res["rss"].items() if k != "import + read only"]
    x = res["paired"]["ratio_median"]
    return [
        {"target": "refine end to end <= 2 x decode (paired median)",
         "value": f"{x:.2f} x (quartiles {res['paired']['ratio_p25']:.2f}-{res['paired']['ratio_p75']:.2f})",
         "pass": x <= DECODE_TARGET_X},
        {"target": "mcmc (defaults) <= 10 s", "value": f"{res['mcmc']['median_s']:.2f} s",
         "pass": res["mcmc"]["median_s"] <= MCMC_TARGET_S},
        {"target": "peak RSS < 1 GB (refine, paper)",
         "value": ", ".join("error" if v is None else f"{v:.0f} MB" for v in rss),
         "pass": all(v is not None and v < RSS_TARGET_MB for v in rss)},
        {"target": "no recompilation on a second record of the same size (refine)",
         "value": str(res["recompile"]["refine"]["compilations_second_record"]),
         "pass": res["recompile"]["refine"]["compilations_second_record"] == 0},
    ]  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="image_scale 0.35, 1 repetition")
    ap.add_argument(
        "--cold-cli",
        action="store_true",
        help="only: cold `sagjax measure` of the lab sample against the import floor, paired "
        "(writes speed_cold_cli.*)",
    )
    ap.add_argument("--reps", type=int, default=7, help="--cold-cli pairs (default 7)")
    ap.add_argument("--record", type=Path, default=COLD_RECORD, help="--cold-cli record")
    ap.add_argument(
        "--pythonpath",
        default=None,
        help="--cold-cli: run another checkout's sagjax (before/after)",
    )
    args = ap.parse_args(argv)
    if args.cold_cli:
        with tempfile.TemporaryDirectory(prefix="sagjax_cold_") as tmp_s:
            res = cold_cli_paired(args.record.resolve(), args.reps, Path(tmp_s), args.pythonpath)
        md = cold_markdown(res)
        print("\n" + md)
        name = "speed_cold_cli" + ("_pythonpath" if args.pythonpath else "")
        rerun = "python benchmarks/speed.py --cold-cli" + (
            f" --pythonpath {args.pythonpath}" if args.pythonpath else ""
        )
        pj, pm = write_results(name, res, md, rerun=rerun)
        print(f"wrote {pj} and {pm}")
        return 0
    scale = 0.35 if args.quick else 1.0
    n, warm = (1, 1) if args.quick else (5, 2)
    mcmc_opts = {"n_steps": 300, "burn": 100} if args.quick else None
    counter = CompileCounter()
    res: dict = {"quick": args.quick, "image_scale": scale, "library": library_state()}
    res["mcmc_options"] = mcmc_opts
    with tempfile.TemporaryDirectory(prefix="sagjax_speed_") as tmp_s:
        tmp = Path(tmp_s)
        rec, rec2, truth = write_records(tmp, scale)
        res |= {"truth": truth, "image_size_px": truth[ROW_MAIN]["image_size_px"]}
        res["jpeg_bytes"] = truth[ROW_MAIN]["jpeg_bytes"]
        res["load"] = load_state(0 if args.quick else LOAD_WAIT_S)
        steps = [
            ("decode", lambda: time_decode(Path(rec).with_suffix(".jpg"), 5)),
            ("refine", lambda: time_measure(rec, n, warm, method="refine", uncertainty="none")),
            ("paired", lambda: time_paired(rec, 3 if args.quick else 15, warm)),
            ("paper", lambda: time_measure(rec, n, warm, method="paper", uncertainty="none")),
            ("recompile", lambda: {m: recompiles(counter, rec, rec2, m) for m in ("refine", "paper")}),
            ("linear", lambda: time_measure(rec, max(1, n - 2), 1, uncertainty="linear")),
            ("mcmc", lambda: time_measure(rec, 1 if args.quick else 3, 1, uncertainty="mcmc",
                                          mcmc_options=mcmc_opts)),
            ("rss", lambda: {
                "import + read only": peak_rss(rec, "decode"),
                "measure refine": peak_rss(rec, "refine"),
                "measure paper": peak_rss(rec, "paper"),
            }),
            ("cli", lambda: cold_cli(rec, tmp)),
        ]  # fmt: skip
        for name, fn in steps:
            t0 = time.perf_counter()
            res[name] = fn()
            print(f"{name}: done in {time.perf_counter() - t0:.1f} s", flush=True)
        res["load"]["load_1min_at_end"] = os.getloadavg()[0]
    res["targets"] = targets(res)
    md = markdown(res)
    print("\n" + md)
    pj, pm = write_results("speed_quick" if args.quick else "speed", res, md)
    print(f"wrote {pj} and {pm}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
