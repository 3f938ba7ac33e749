"""Survey campaigns: many records measured on a Dask cluster, one table row per conductor.

`run_campaign(records, out="survey.parquet")` measures every record on
`dask.distributed` (a `LocalCluster` of N single-threaded worker processes by
default, or the workers of an existing scheduler) and keeps one row per
conductor in a Parquet table, plus a summary figure beside it
(`survey.png`: sag/span against span, coloured by status).

- **Rows.** A row is the record's inputs and the measurement's JSON dict
  (`Measurement.to_dict()`, exactly what `sagjax measure --json` prints)
  flattened by `result_row`: every top-level number or string becomes a
  column, intervals become `<name>_lo_<unit>` / `<name>_hi_<unit>`, the
  diagnostics' numbers and timings their own columns. So outputs the
  measurement gains later (clearance, tension) appear as columns without a
  change here. A record that yields several conductors (a list of results,
  or a `"conductors"` list in the dict) gives one row each, named in
  `conductor` ("" for a single-conductor record).
- **Resume.** Records already in the table (matched by their absolute path)
  are skipped. Each finished record is appended at once to a journal beside
  the table (`survey.parquet.journal.jsonl`, flushed and fsync'ed), and the
  table is rewritten atomically (a temporary file, then `os.replace`) every
  few seconds and at the end; an interrupt loses at most the records in
  flight, and the next run folds the journal into the table first.
- **Workers.** Each worker keeps JAX on the CPU and uses the persistent
  compilation cache (`sagjax.cli.enable_compilation_cache`), so a worker
  compiles the estimator once per image-size bucket (and a second worker on the
  same machine loads what the first compiled). Records are submitted grouped
  by image size for the same reason.
- **The cluster does not change the science**: a worker runs the same
  `measure` the command line runs (`measure_record_dicts`); with an
  existing scheduler, the workers must see the records at the same paths
  (a shared file system) and have sagjax installed.

`cluster_map` is the generic part (a function over items on a cluster,
results in order), which the coverage and broad-set benchmarks use too.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "CampaignError",
    "CampaignSummary",
    "TIMING_COLUMNS_PREFIX",
    "cluster_client",
    "cluster_map",
    "measure_record_dicts",
    "read_table",
    "record_rows",
    "result_row",
    "run_campaign",
    "summary_figure",
]

# Columns that differ from run to run by nature (wall-clock timings).
TIMING_COLUMNS_PREFIX = "timing_"
# Rewrite the table at most this often (s); the journal holds rows in between.
TABLE_FLUSH_S = 5.0
# Top-level result fields that are not table columns: long arrays (the curve,
# the budget's rows, the uncertainty's samples) or handled on their own.
_NOT_COLUMNS = {"curve_px", "budget", "uncertainty", "diagnostics", "warnings", "conductors"}
# Lists longer than this (in a result's top level or its diagnostics) are
# arrays, not a handful of numbers, and stay out of the table.
_MAX_LIST_COLUMNS = 4


class CampaignError(ValueError):
    """The campaign cannot run as asked (bad --out, a missing dependency, no cluster)."""


# ----------------------------------------------------------------------------
# One record -> its JSON dicts -> its rows (pure, and the same on every worker).


def measure_record_dicts(
    path: str, *, method: str = "refine", model: str | None = None, uncertainty: str = "linear"
) -> list[dict]:
    """What `sagjax measure PATH --json` prints for one record, as dicts (one
    per conductor): a record that cannot be processed gives one `error` dict
    with the message, like the command line."""
    from . import _result as R
    from ._imageio import ImageError
    from ._measure import MeasureError, measure
    from ._photo import measure_photo
    from ._record import RecordError, load_records

    label = str(Path(path))
    rec = None
    try:
        recs = load_records(path)  # one Record per conductor
        rec = recs[0]
        kw = dict(method=method, model=model, uncertainty=uncertainty)
        results = measure_photo(recs, **kw) if len(recs) > 1 else [measure(rec, **kw)]
        return [m.to_dict() for m in results]
    except (RecordError, ImageError, MeasureError, ValueError, OSError) as e:
        message, found = str(e), getattr(e, "warnings", None)
    except Exception as e:  # one bad record must not end the campaign
        message = (
            f"internal error ({type(e).__name__}: {e}); this is a bug in sagjax, please "
            "report it with this record"
        )
        found = getattr(e, "warnings", None)
    err = R.error_result(
        message,
        method,
        model,
        label,
        warnings=found or (rec.warnings if rec is not None else ()),
        name=rec.name if rec is not None else None,
    )
    return [err.to_dict()]


def _split_conductors(d: dict) -> list[tuple[str, dict]]:
    """(conductor name, one conductor's dict) pairs: a dict with a
    "conductors" list gives one per entry (its own fields over the shared
    ones); any other dict is one conductor named ""."""
    subs = d.get("conductors")
    if not isinstance(subs, list) or not subs or not all(isinstance(s, dict) for s in subs):
        return [(str(d.get("conductor") or ""), d)]
    shared = {k: v for k, v in d.items() if k != "conductors"}
    out = []
    for i, s in enumerate(subs):
        name = s.get("conductor") or s.get("name") or f"conductor {i + 1}"
        out.append((str(name), {**shared, **s}))
    return out


def _number_or_text(v) -> bool:
    return v is None or isinstance(v, bool | int | float | str)


def _unit_split(key: str) -> tuple[str, str]:
    """("clearance_interval_95", "_m") for "clearance_interval_95_m"."""
    base, _, unit = key.rpartition("_")
    if base and unit in {"m", "n", "px", "deg", "s", "pct"}:
        return base, f"_{unit}"
    return key, ""


def _put_value(row: dict, key: str, v) -> None:
    """One field as column(s): a scalar as itself, an interval [lo, hi] as
    <name>_lo_<unit> / <name>_hi_<unit>, a short list of numbers as
    <name>_<i>_<unit> (1-based), a flat dict as <name>.<key>; longer
    arrays are left out (they are in the JSON, not a table's business)."""
    if v is None and "interval" in key:  # no interval (a refusal): both ends empty
        base, unit = _unit_split(key)
        row[f"{base}_lo{unit}"] = row[f"{base}_hi{unit}"] = None
        return
    if _number_or_text(v):
        row[key] = v
        return
    if isinstance(v, dict):
        for k, x in v.items():
            if _number_or_text(x):
                row[f"{key}.{k}"] = x
        return
    if isinstance(v, list | tuple) and 0 < len(v) <= _MAX_LIST_COLUMNS:
        if not all(_number_or_text(x) and not isinstance(x, str) for x in v):
            return
        base, unit = _unit_split(key)
        if "interval" in key and len(v) == 2:
            row[f"{base}_lo{unit}"], row[f"{base}_hi{unit}"] = v
        else:
            for i, x in enumerate(v):
                row[f"{base}_{i + 1}{unit}"] = x


def _ends_columns(row: dict, prefix: str, ends) -> None:
    """end1_x_px ... end2_y_px from [[x1, y1], [x2, y2]]."""
    try:
        (x1, y1), (x2, y2) = ends
    except (TypeError, ValueError):
        return
    for j, (x, y) in enumerate(((x1, y1), (x2, y2)), start=1):
        row[f"{prefix}end{j}_x_px"], row[f"{prefix}end{j}_y_px"] = x, y


def _column_name(text: str) -> str:
    """A stage name as a column name: "fine 1.2px (waited)" -> "fine_1.2px_waited"."""
    return re.sub(r"[^0-9A-Za-z.]+", "_", text).strip("_")


def result_row(d: dict) -> dict:
    """One conductor's result dict (`Measurement.to_dict()`) as one flat row.

    Every top-level number or string is a column under its own name
    (`sag_m`, `status`, `message`, `clearance_m`, ...), intervals and short
    lists are split (see `_put_value`), the ends are `end1_x_px` ... (used)
    and `clicked_end1_x_px` ... (as clicked), the warnings one text column
    (newline-separated) with their count, the largest budget row
    `budget_top_input` / `budget_top_contribution_m`, each diagnostic number
    a column (`span_m`, `support_fraction`, `confidence`, ...; a top-level
    field of the same name wins), each timing `timing_<stage>_s`.
    """
    row: dict[str, Any] = {}
    for k, v in d.items():
        if k in _NOT_COLUMNS or k in ("ends_px", "ends_px_clicked"):
            continue
        if k == "conductor":
            v = v or ""  # a single-conductor record's results carry None
        _put_value(row, k, v)
    _ends_columns(row, "", d.get("ends_px"))
    _ends_columns(row, "clicked_", d.get("ends_px_clicked"))
    warnings = list(d.get("warnings") or ())
    row["warnings"] = "\n".join(map(str, warnings))
    row["n_warnings"] = len(warnings)
    budget = d.get("budget") or []
    if budget:
        top = max(budget, key=lambda b: abs(b.get("contribution_m") or 0.0))
        row["budget_top_input"] = top.get("input")
        row["budget_top_contribution_m"] = top.get("contribution_m")
    diag = d.get("diagnostics") or {}
    for k, v in diag.items():
        if k == "timings_s" and isinstance(v, dict):
            for stage, t in v.items():
                if isinstance(t, int | float):
                    row[f"{TIMING_COLUMNS_PREFIX}{_column_name(stage)}_s"] = t
        elif k not in row and not isinstance(v, dict):
            _put_value(row, k, v)
    return row


def record_inputs(path: str) -> dict:
    """The inputs a crew typed into the record, as columns `input_<field>`
    (read from the JSON as written: an unreadable record gives none)."""
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(raw, dict):
        return {}
    row: dict[str, Any] = {}
    for k, v in raw.items():
        if k in ("camera", "truth", "conductors", "ends_px"):
            continue
        if k == "camera_std" and isinstance(v, dict):
            _put_value(row, "input_camera_std", v)
        else:
            _put_value(row, f"input_{k}", v)
    if isinstance(raw.get("camera"), str):
        row["input_camera"] = raw["camera"]
    truth = raw.get("truth")
    if isinstance(truth, dict):
        _put_value(row, "truth", truth)
    return row


def _conductor_inputs(path: str, conductor: str) -> dict:
    """A multi-conductor record's own inputs for one conductor (its ranges;
    the ends are in the result), matched by name."""
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    subs = raw.get("conductors") if isinstance(raw, dict) else None
    if not conductor or not isinstance(subs, list):
        return {}
    for s in subs:
        if isinstance(s, dict) and str(s.get("name")) == conductor:
            row: dict[str, Any] = {}
            for k, v in s.items():
                if k not in ("name", "ends_px"):
                    _put_value(row, f"input_{k}", v)
            return row
    return {}


def record_rows(path: str, dicts: Sequence[dict]) -> list[dict]:
    """The table rows of one record: its path (`record` as given,
    `record_abspath` for resuming), conductor, inputs and result."""
    rows = []
    common = record_inputs(path)
    index = 0
    for d in dicts:
        for conductor, one in _split_conductors(d):
            row = {
                "record": str(Path(path)),
                "record_abspath": os.path.abspath(path),
                "conductor": conductor,
                "conductor_index": index,
                **common,
                **_conductor_inputs(path, conductor),
                **result_row(one),
            }
            row["record"] = str(Path(path))  # the measurement's own label may differ
            rows.append(row)
            index += 1
    return rows


def _measure_rows(path: str, options: dict) -> dict:
    """The worker's task: one record's rows and the seconds it took there."""
    t0 = time.perf_counter()
    rows = record_rows(path, measure_record_dicts(path, **options))
    return {"record": path, "rows": rows, "worker_s": time.perf_counter() - t0}


# ----------------------------------------------------------------------------
# The cluster: JAX on the CPU and the compilation cache on every worker.


def _import_distributed():
    try:
        import distributed
    except ImportError as e:
        raise CampaignError(
            "sagjax campaign needs dask.distributed, pandas and pyarrow: "
            'pip install "sagjax[campaign]"'
        ) from e
    return distributed


def _worker_setup_plugin(cache_dir: str | None, sys_path: Sequence[str]):
    distributed = _import_distributed()

    class SagjaxWorkerSetup(distributed.WorkerPlugin):
        """Run once in each worker process before its first task."""

        name = "sagjax-worker-setup"

        def __init__(self, cache_dir, sys_path):
            self.cache_dir = cache_dir
            self.sys_path = list(sys_path)

        def setup(self, worker):
            # The worker process is ours: keep JAX on the CPU (a GPU would be
            # shared by every worker of the machine) and share the persistent
            # compilation cache, so each worker compiles once per image size.
            os.environ["JAX_PLATFORMS"] = "cpu"
            import jax

            jax.config.update("jax_platforms", "cpu")
            if self.cache_dir:
                from .cli import enable_compilation_cache

                enable_compilation_cache(self.cache_dir)
            for p in self.sys_path:  # e.g. the benchmarks' folder, for their helpers
                if p not in sys.path:
                    sys.path.insert(0, p)

    return SagjaxWorkerSetup(cache_dir, sys_path)


@contextmanager
def cluster_client(
    workers: int = 2,
    scheduler: str | None = None,
    *,
    cache_dir: str | os.PathLike | None = None,
    sys_path: Sequence[str] = (),
):
    """A `distributed.Client` with sagjax's worker setup registered.

    `scheduler`: the address of an existing scheduler (its workers are used
    as they are; nothing is started); otherwise a `LocalCluster` of
    `workers` processes with one thread each (JAX parallelises inside a
    measurement; two tasks in one process would only contend), closed on
    exit. `cache_dir`: the compilation cache the workers use (None: none).
    """
    distributed = _import_distributed()
    import logging

    cluster = None
    try:
        if scheduler:
            try:
                client = distributed.Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as e:
                raise CampaignError(
                    f"cannot reach the Dask scheduler at {scheduler!r} ({e}); start one with "
                    "'dask scheduler' and workers with 'dask worker ADDRESS', or leave out "
                    "--scheduler to use a local cluster."
                ) from e
        else:
            if workers < 1:
                raise CampaignError(f"--workers must be >= 1, got {workers}")
            cluster = distributed.LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,  # no web server (and no port clash) by default
                silence_logs=logging.ERROR,
                env={"JAX_PLATFORMS": "cpu"},
            )
            client = distributed.Client(cluster)
        try:
            client.register_plugin(
                _worker_setup_plugin(str(cache_dir) if cache_dir else None, sys_path)
            )
            yield client
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


@dataclass(frozen=True)
class Outcome:
    """One item's result from `cluster_map`: `value`, or the `error` it raised."""

    item: Any
    value: Any = None
    error: BaseException | None = None


def cluster_map(
    fn: Callable,
    items: Iterable,
    client,
    *,
    ordered: bool = True,
    in_flight: int | None = None,
) -> Iterator[Outcome]:
    """`fn(*item)` for each item (a tuple of arguments) on the cluster.

    Submits lazily, keeping at most `in_flight` tasks queued (default: twice
    the workers), so a consumer that stops early (a benchmark that has
    enough trials) leaves little unfinished work. `ordered`: yield in the
    items' order (what a serial loop would produce), else as they finish.
    An exception in `fn` is yielded as the item's `error`, not raised.
    """
    distributed = _import_distributed()
    if in_flight is None:
        in_flight = max(2, 2 * len(client.scheduler_info().get("workers", {})))
    it = iter(items)
    pending: list[tuple[Any, Any]] = []  # (item, future) in submission order
    waiting = distributed.as_completed()

    def submit_one() -> bool:
        try:
            item = next(it)
        except StopIteration:
            return False
        fut = client.submit(fn, *item, pure=False)
        pending.append((item, fut))
        waiting.add(fut)
        return True

    def outcome(item, fut) -> Outcome:
        try:
            return Outcome(item, value=fut.result())
        except Exception as e:  # the task's own exception, or a lost worker
            return Outcome(item, error=e)

    try:
        while len(pending) < in_flight and submit_one():
            pass
        while pending:
            if ordered:
                item, fut = pending.pop(0)
                out = outcome(item, fut)
            else:
                fut = next(waiting)
                k = next(i for i, (_, f) in enumerate(pending) if f is fut)
                item, _ = pending.pop(k)
                out = outcome(item, fut)
            submit_one()
            yield out
    finally:
        for _, fut in pending:  # the consumer stopped early, or an interrupt
            fut.cancel()


# ----------------------------------------------------------------------------
# The table: journal + atomic Parquet rewrite.


def _journal_path(out: Path) -> Path:
    return out.with_name(out.name + ".journal.jsonl")


def figure_path(out: str | os.PathLike) -> Path:
    """The summary figure beside the table: survey.parquet -> survey.png."""
    return Path(out).with_suffix(".png")


def read_table(out: str | os.PathLike):
    """The campaign table as a `pandas.DataFrame` (with any rows still only
    in the journal of an interrupted run)."""
    import pandas as pd

    out = Path(out)
    rows = _load_rows(out)
    return pd.DataFrame(rows)


def _load_rows(out: Path) -> list[dict]:
    """Rows of the table plus the journal (journal wins for a record in both)."""
    rows: dict[str, list[dict]] = {}
    if out.exists():
        import pandas as pd

        try:
            df = pd.read_parquet(out)
        except Exception as e:  # pyarrow raises its own types for a non-Parquet file
            raise CampaignError(
                f"{out} exists and is not a Parquet table ({type(e).__name__}); choose another "
                "--out (sagjax never overwrites a file it did not write)."
            ) from e
        if "record_abspath" not in df.columns:
            raise CampaignError(
                f"{out} exists and is not a sagjax campaign table (no 'record_abspath' column); "
                "choose another --out (sagjax never overwrites a file it did not write)."
            )
        for r in df.to_dict("records"):
            r = {k: _clean(v) for k, v in r.items()}
            rows.setdefault(r["record_abspath"], []).append(r)
    journal = _journal_path(out)
    if journal.exists():
        with open(journal) as f:
            for line in f:
                try:
                    entry = json.loads(line)
                except ValueError:
                    continue  # a line cut short by the interrupt
                rows[entry["record_abspath"]] = entry["rows"]
    return [r for rs in rows.values() for r in rs]


def _clean(v):
    """A value read back from Parquet as plain Python (NaN -> None)."""
    if hasattr(v, "item") and getattr(v, "shape", None) == ():
        v = v.item()
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


def _write_table(out: Path, rows: list[dict]) -> None:
    """Write all rows to `out` atomically: a reader (or an interrupt) sees the
    old table or the new one, never half of one."""
    import pandas as pd

    df = pd.DataFrame(rows)
    order = [c for c in ("record_abspath", "conductor_index") if c in df.columns]
    if len(df) and order:
        df = df.sort_values(order, kind="stable")
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        df.to_parquet(tmp, index=False)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()


class _Table:
    """The campaign's rows: journal append per record, periodic atomic rewrite."""

    def __init__(self, out: Path):
        self.out = out
        self.journal = _journal_path(out)
        self.rows_by_record: dict[str, list[dict]] = {}
        for r in _load_rows(out):
            self.rows_by_record.setdefault(r["record_abspath"], []).append(r)
        self._f = None
        self._dirty = self.journal.exists()  # fold an interrupted run's journal in
        self._last_write = 0.0

    def done(self) -> set[str]:
        return set(self.rows_by_record)

    def add(self, abspath: str, rows: list[dict]) -> None:
        if self._f is None:
            self._f = open(self.journal, "a")
        self._f.write(json.dumps({"record_abspath": abspath, "rows": rows}) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows_by_record[abspath] = rows
        self._dirty = True
        if time.monotonic() - self._last_write > TABLE_FLUSH_S:
            self.flush()

    def all_rows(self) -> list[dict]:
        return [r for rs in self.rows_by_record.values() for r in rs]

    def flush(self) -> None:
        if not self._dirty:
            return
        _write_table(self.out, self.all_rows())
        # Only once the table holds every journalled row may the journal go.
        if self._f is not None:
            self._f.close()
            self._f = None
        if self.journal.exists():
            self.journal.unlink()
        self._dirty = False
        self._last_write = time.monotonic()

    def close(self) -> None:
        self.flush()
        if self._f is not None:
            self._f.close()
            self._f = None


# ----------------------------------------------------------------------------
# The campaign.


@dataclass
class CampaignSummary:
    """What one `run_campaign` call did."""

    out: Path
    figure: Path | None
    n_records: int  # distinct records asked for
    n_skipped: int  # already in the table
    n_measured: int  # measured by this call
    failures: list[tuple[str, str]] = field(default_factory=list)  # (record, why): not stored
    statuses: dict[str, int] = field(default_factory=dict)  # rows of the asked records
    n_rows: int = 0
    wall_s: float = 0.0

    @property
    def all_ok(self) -> bool:
        return not self.failures and set(self.statuses) <= {"ok"}


def _image_size_key(path: str) -> tuple:
    """Sort key grouping records by their camera's image size (one compile
    per size and worker); unreadable records last."""
    try:
        cam = json.loads(Path(path).read_text()).get("camera")
        if isinstance(cam, dict):
            return (0, int(cam.get("width", 0)), int(cam.get("height", 0)))
        if isinstance(cam, str):
            return (1, cam)
    except (OSError, ValueError, TypeError, AttributeError):
        pass
    return (2,)


def _check_out(out: Path, records: Sequence[str]) -> None:
    if out.suffix != ".parquet":
        raise CampaignError(f"--out must name a .parquet file, got {str(out)!r}")
    if not out.parent.exists():
        raise CampaignError(
            f"--out {out}: the folder {out.parent} does not exist; create it first."
        )
    inputs = {Path(r).resolve() for r in records}
    for p in (out, figure_path(out), _journal_path(out)):
        if p.resolve() in inputs:
            raise CampaignError(f"--out {out} would overwrite the input {p}; choose another name.")


def run_campaign(
    records: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    method: str = "refine",
    model: str | None = None,
    uncertainty: str = "linear",
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
    redo_errors: bool = False,
    figure: bool = True,
) -> CampaignSummary:
    """Measure `records` on a Dask cluster into the Parquet table `out`.

    **Arguments:** `workers` (a LocalCluster of that many processes) or
    `scheduler` (an existing scheduler's address); `method`, `model`,
    `uncertainty` as for `sagjax.measure`; `cache_dir`: the workers'
    compilation cache (None: none; the CLI passes its own cache folder);
    `progress`: a tqdm bar on stderr; `redo_errors`: measure again records
    whose row says `error` (e.g. after fixing them); `figure`: write the
    summary figure beside the table.

    **Returns:** a `CampaignSummary`. Records already in the table are not
    measured again. A task that fails outside the measurement (a lost
    worker) is reported in `failures` and not stored, so the next run tries
    it again.

    **Raises:** `CampaignError` for a bad `out` (not .parquet, an existing
    file that is not a campaign table, an input's path) or no cluster.
    """
    t0 = time.perf_counter()
    out = Path(out)
    paths = list(dict.fromkeys(str(Path(r)) for r in records))  # each record once
    _check_out(out, paths)
    table = _Table(out)
    done = table.done()
    if redo_errors:
        done -= {
            a
            for a, rs in table.rows_by_record.items()
            if any(r.get("status") == "error" for r in rs)
        }
    todo = sorted((p for p in paths if os.path.abspath(p) not in done), key=_image_size_key)
    summary = CampaignSummary(
        out=out, figure=None, n_records=len(paths), n_skipped=len(paths) - len(todo), n_measured=0
    )
    if method == "paper":
        uncertainty = "none"  # the paper's method has none (as `sagjax measure` does)
    options = {"method": method, "model": model, "uncertainty": uncertainty}
    try:
        if todo:
            summary.n_measured, summary.failures = _run_on_cluster(
                todo, options, table, workers, scheduler, cache_dir, progress
            )
    finally:
        table.close()  # an interrupt keeps every finished record
    asked = {os.path.abspath(p) for p in paths}
    rows = [r for a, rs in table.rows_by_record.items() if a in asked for r in rs]
    for r in rows:
        summary.statuses[r.get("status")] = summary.statuses.get(r.get("status"), 0) + 1
    summary.n_rows = len(rows)
    if figure:
        summary.figure = summary_figure(table.all_rows(), figure_path(out))
    summary.wall_s = time.perf_counter() - t0
    return summary


def _run_on_cluster(todo, options, table, workers, scheduler, cache_dir, progress):
    from functools import partial

    from tqdm.auto import tqdm

    failures = []
    n = 0
    with cluster_client(workers, scheduler, cache_dir=cache_dir) as client:
        task = partial(_measure_rows, options=options)
        bar = tqdm(total=len(todo), desc="campaign", unit="record", disable=not progress)
        try:
            for o in cluster_map(task, ((p,) for p in todo), client, ordered=False):
                (path,) = o.item
                if o.error is not None:
                    failures.append((path, f"{type(o.error).__name__}: {o.error}"))
                else:
                    table.add(os.path.abspath(path), o.value["rows"])
                    n += 1
                bar.update(1)
        finally:
            bar.close()
    return n, failures


# ----------------------------------------------------------------------------
# The summary figure.

STATUS_COLOURS = {
    "ok": "#2ca02c",
    "partial_evidence": "#ff7f0e",
    "no_evidence": "#7f7f7f",
    "ambiguous": "#d62728",
    "at_grid_edge": "#9467bd",
    "span_too_short": "#8c564b",
    "uncertainty_unreliable": "#e377c2",
}


def summary_figure(rows: list[dict], path: str | os.PathLike) -> Path:
    """Sag/span against span, one point per conductor, coloured by status.

    `ok` rows use `sag_m` (with the 95 % interval as an error bar where
    there is one); refused rows their candidate sag (`candidate_sag_m`),
    drawn hollow: not an answer, shown to see where refusals fall. Rows
    without a span (errors) are counted in the title.
    """
    # No matplotlib.use(): the caller's backend is theirs (a headless process
    # falls back to Agg by itself), as in sagjax.plot.
    import matplotlib.pyplot as plt

    by_status: dict[str, list[tuple[float, float, float | None, float | None]]] = {}
    unplotted = 0
    for r in rows:
        span, status = r.get("span_m"), r.get("status") or "?"
        sag = r.get("sag_m") if status == "ok" else r.get("candidate_sag_m")
        if not span or sag is None or not math.isfinite(span) or not math.isfinite(sag):
            unplotted += 1
            continue
        lo, hi = r.get("interval_95_lo_m"), r.get("interval_95_hi_m")
        by_status.setdefault(status, []).append((span, sag / span, lo, hi))
    fig, ax = plt.subplots(figsize=(8, 5))
    for status in sorted(by_status, key=lambda s: (s != "ok", s)):
        pts = by_status[status]
        x = [p[0] for p in pts]
        y = [p[1] for p in pts]
        colour = STATUS_COLOURS.get(status, "#17becf")
        label = f"{status} ({len(pts)})"
        if status == "ok":
            err = [
                [p[1] - p[2] / p[0] if p[2] is not None else 0.0 for p in pts],
                [p[3] / p[0] - p[1] if p[3] is not None else 0.0 for p in pts],
            ]
            ax.errorbar(x, y, yerr=err, fmt="o", color=colour, ms=5, lw=0.8, label=label)
        else:
            ax.scatter(
                x, y, facecolors="none", edgecolors=colour, s=30, label=label + ", candidate"
            )
    ax.set_xscale("log")
    ax.set_xlabel("span (m)")
    ax.set_ylabel("sag / span")
    title = f"{sum(len(v) for v in by_status.values())} conductors"
    if unplotted:
        title += f" ({unplotted} without a span: errors, not drawn)"
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    if by_status:
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)
    return path
