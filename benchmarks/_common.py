"""Shared helpers for the benchmarks: machine description and result files.

Every benchmark writes `results/<name>.json` (numbers + machine) and
`results/<name>.md` (the table a reader looks at). Run any benchmark with
`python benchmarks/<name>.py`; none is part of the test gate.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    """What the numbers were measured on."""
    import cv2
    import jax

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        mem_gb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        mem_gb = float("nan")
    return {
        "date_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gb": round(mem_gb, 1),
        "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "jax_backend": jax.default_backend(),
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
    }


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def write_results(
    name: str, data: dict, markdown: str, rerun: str | None = None
) -> tuple[Path, Path]:
    """Write results/<name>.json and results/<name>.md; returns both paths.
    `rerun` is the command that reproduces them (default: the script named `name`)."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    data = {"benchmark": name, "machine": machine(), **data}
    pj, pm = RESULTS / f"{name}.json", RESULTS / f"{name}.md"
    pj.write_text(json.dumps(data, indent=1, default=_default))
    m = data["machine"]
    head = (
        f"# {name}\n\nMeasured {m['date_utc']} on {m['cpu']} ({m['cores']} cores, "
        f"{m['memory_gb']} GB), JAX {m['jax']} ({m['jax_backend']}), OpenCV {m['opencv']}, "
        f"load {m['load_avg_1min']:.2f}.\nRerun: `{rerun or f'python benchmarks/{name}.py'}`\n\n"
    )
    pm.write_text(head + markdown)
    return pj, pm


SCALAR_LIST_MAX = 64  # flat lists up to this long are kept (per-segment states, end zones)


def _scalar(v):
    """v as a JSON scalar, or None where it is not one (the second value: whether it was)."""
    if isinstance(v, (bool, int, float, str)) or v is None:
        return v, True
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item(), True
    return None, False


def scalars(d: dict) -> dict:
    """The scalar entries of a diagnostics dict, and its short flat lists of
    scalars (the per-segment states, the end zones: a rule on segment
    patterns can then be replayed from the stored run). The estimator's keys
    change; keep them all for offline analysis."""
    out = {}
    for k, v in d.items():
        value, ok = _scalar(v)
        if ok:
            out[k] = value
        elif isinstance(v, (list, tuple, np.ndarray)) and 0 < len(v) <= SCALAR_LIST_MAX:
            items = (
                [_scalar(x) for x in np.asarray(v).tolist()]
                if isinstance(v, np.ndarray)
                else [_scalar(x) for x in v]
            )
            if all(ok for _, ok in items):
                out[k] = [x for x, _ in items]
    return out


def _timed(fn, *args):
    """(fn(*args), seconds): the task a cluster worker runs for `map_scenes`."""
    import time

    t0 = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - t0


def map_scenes(fn, items, dask_workers: int = 0):
    """Yield (item, value, error, seconds) for `fn(*item)` over `items`, in order.

    `dask_workers` 0: in this process, one after the other (the benchmarks'
    own loop). N > 0: through the campaign machinery
    (`sagjax.campaign.cluster_map` on a LocalCluster of N single-threaded
    workers with JAX on the CPU and the compilation cache), still yielded in
    the items' order, so a benchmark that stops after enough results stops
    at the same item, and its rows are the ones the serial loop makes (each
    item is seeded by itself, not by the order it runs in). `fn` raising
    gives its exception as `error` either way. Close the generator (use
    `contextlib.closing`) to shut the cluster down when stopping early.
    """
    import time

    if not dask_workers:
        for item in items:
            t0 = time.perf_counter()
            try:
                value, error = fn(*item), None
            except Exception as e:  # the caller decides: a crash row, or re-raise
                value, error = None, e
            yield item, value, error, time.perf_counter() - t0
        return
    from functools import partial

    from sagjax.campaign import cluster_client, cluster_map
    from sagjax.cli import cache_dir

    here = str(Path(__file__).resolve().parent)  # for `_common` on the workers
    with cluster_client(dask_workers, cache_dir=cache_dir(), sys_path=[here]) as client:
        for o in cluster_map(partial(_timed, fn), items, client, ordered=True):
            if o.error is not None:
                yield o.item, None, o.error, float("nan")
            else:
                value, seconds = o.value
                yield o.item, value, None, seconds


def hypothesis_rows(m, truth_centreline_px) -> list[dict]:
    """Every conductor hypothesis the final choice saw, each as its scalars
    (`Hypothesis.as_dict`) plus what a rule on them may read offline: its own
    checks' verdict (`_conductor.own_checks`), its per-segment states, how far
    it lies from the winner (RMS and max px), whether it shows a wire of its
    own beside the winner (`_conductor.shows_own_wire`), and its RMS to the
    true centreline (for judging, never for choosing). A rule that only turns
    an ok answer into a refusal can then be re-judged exactly from the stored
    run: the choice is a function of these hypotheses."""
    import broad_set as bs

    from sagjax import _conductor as C

    fit = getattr(m, "fit", None) if m is not None else None
    if fit is None or not getattr(fit, "hypotheses", None):
        return []  # no conductor choice made (no measurement, or the paper's method)
    win_i = fit.choice.index
    win = fit.hypotheses[win_i]
    truth = np.asarray(truth_centreline_px, float)
    rows = []
    for j, h in enumerate(fit.hypotheses):
        status, reason, _ = C.own_checks(h)
        row = scalars(h.as_dict())
        row |= {
            "winner": j == win_i,
            "own_status": status,
            "own_reason": reason,
            "segments": np.asarray(h.stations.segments).astype(int).tolist(),
            "apart_px": 0.0 if j == win_i else C.curves_apart_px(h.curve_px, win.curve_px),
            "apart_max_px": 0.0 if j == win_i else C.curves_max_apart_px(h.curve_px, win.curve_px),
            "shows_own_wire": False if j == win_i else bool(C.shows_own_wire(h, win)),
            "rms_to_truth_px": bs.curve_rms(h.curve_px, truth)["rms_px"],
        }
        rows.append(row)
    return rows
