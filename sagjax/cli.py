"""Command line: a thin layer over the library (no science here).

Exit codes: 0 every record measured with status "ok"; 1 some record failed
or was refused (its own JSON object says why); 2 wrong command-line usage.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

EPILOG_MEASURE = """examples:
  sagjax measure span12.json
  sagjax measure data/*/record.json --json
  sagjax measure span12.json --method paper --plot span12_fit.png
  sagjax measure span12.json --uncertainty mcmc
  sagjax measure span12.json --report span12.html

records: see README ("The measurement record"). Image and camera paths in a
record are relative to the record's folder.
"""


def cache_dir() -> Path:
    """Where the CLI keeps JAX's persistent compilation cache."""
    env = os.environ.get("SAGJAX_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sagjax" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache (a process-wide JAX setting:
    the CLI calls this; library users opt in by calling it themselves)."""
    import jax

    from . import _aot

    path = Path(path) if path else cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    # Traced-and-lowered computations beside the compiled ones: a fresh
    # process then neither traces nor lowers what an earlier one did.
    _aot.set_folder(path / "exported")
    jax.config.update("jax_compilation_cache_dir", str(path))
    # Every computation, eager ops included: a tiny one compiles in ~10-20 ms,
    # reads back in a few, and a cold measurement has ~20 of them.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def _summary_line(d: dict) -> str:
    name = d.get("record") or "?"
    if d["status"] == "error":
        return f"{name}: ERROR: {d['message']}"
    if d["status"] != "ok":
        return f"{name}: {d['status'].upper()}: {d['message']}"
    s = f"{name}: sag {d['sag_m']:.3f} m"
    if d.get("interval_95_m"):
        lo, hi = d["interval_95_m"]
        s += f", 95 % interval {lo:.3f}-{hi:.3f} m"
    if d.get("sag_std_m") is not None:
        s += f" (std {d['sag_std_m'] * 100:.1f} cm)"
    diag = d.get("diagnostics", {})
    s += f"  [{d['method']}, {d['model']}"
    if "support_fraction" in diag:
        s += f", wire seen along {100 * diag['support_fraction']:.0f} % of the curve"
    if diag.get("span_m"):
        s += f", span {diag['span_m']:.2f} m"
    return s + "]" + _engineering_text(d)


def _force(value_n: float, scale_n: float | None = None, unit: bool = True) -> str:
    """'1.612 kN' at or above 1 kN (of `scale_n`, default the value), else '7.2 N'."""
    big = abs(scale_n if scale_n is not None else value_n) >= 1000
    text = f"{value_n / 1000:.3f}" if big else f"{value_n:.1f}"
    return text + (" kN" if big else " N") if unit else text


def _engineering_text(d: dict) -> str:
    """'; clearance ... ; horizontal tension ...' for the keys a result carries."""
    s = ""
    if d.get("clearance_m") is not None:
        s += f"; clearance {d['clearance_m']:.3f} m"
        if d.get("clearance_interval_95_m"):
            lo, hi = d["clearance_interval_95_m"]
            s += f", 95 % interval {lo:.3f}-{hi:.3f} m"
        s += f", lowest point {d['clearance_at_m']:.2f} m from end 1"
    if d.get("horizontal_tension_n") is not None:
        s += f"; horizontal tension {_force(d['horizontal_tension_n'])}"
        if d.get("horizontal_tension_interval_95_n"):
            lo, hi = d["horizontal_tension_interval_95_n"]
            s += f", 95 % interval {_force(lo, hi, unit=False)}-{_force(hi, hi)}"
        if d.get("model") == "parabola":
            s += " (parabolic approximation)"
    return s


def _plot_path(base: str, record_path: str, n: int) -> Path:
    """FILE.png for one record; FILE-<folder>-<stem>.png for several (records
    are often all called record.json, one per folder)."""
    p = Path(base)
    if n == 1:
        return p
    r = Path(record_path)
    tag = f"{r.parent.name}-{r.stem}" if r.parent.name else r.stem
    return p.with_name(f"{p.stem}-{tag}{p.suffix or '.png'}")


def _output_path(path, option: str, inputs: set[Path]) -> Path:
    """`path` as the file an option writes, refused if it is one of the inputs."""
    from ._measure import MeasureError

    out = Path(path)
    if out.resolve() in inputs:
        raise MeasureError(f"{option} {out} would overwrite an input file; choose another name.")
    return out


def measure_to_dict(
    record,
    label: str,
    *,
    method: str = "refine",
    model: str | None = None,
    uncertainty: str = "linear",
    plot: str | os.PathLike | None = None,
    report: str | os.PathLike | None = None,
    base_dir: str | os.PathLike = ".",
    progress: bool = False,
) -> dict:
    """One record's JSON object, exactly as `sagjax measure --json` prints it
    (the app's `POST /api/measure` answers the same). Never raises for a bad
    record: an unprocessable one gets an `error` object that says why.

    **Arguments:**
    - `record`: a record file's path, or a record dict whose paths are
      relative to `base_dir`.
    - `label`: how the record is named in messages and in `"record"`.
    - `plot`: the overlay PNG to write (plus its `_profile`, `_budget`, ...
      companions), or None; it never overwrites the record or its photo.
    - `report`: the self-contained HTML span report to write, or None.
    """
    from . import _result as R
    from ._imageio import ImageError
    from ._measure import MeasureError, measure
    from ._record import RecordError, load_record, record_from_dict

    rec = m = None
    inputs: set[Path] = set() if isinstance(record, dict) else {Path(record).resolve()}
    try:
        if isinstance(record, dict):
            rec = record_from_dict(record, base_dir=base_dir, source=label)
        else:
            rec = load_record(record)
        m = measure(rec, method=method, model=model, uncertainty=uncertainty, progress=progress)
        d = m.to_dict()
        if rec.image_path is not None:
            inputs.add(rec.image_path.resolve())
        if plot:
            out = _output_path(plot, "--plot", inputs)
            from . import plot as P

            P.overlay(m, rec, out)
            d["plot"] = str(out)
            # Companion figures beside the overlay: fitness profile, and the
            # budget / posterior where uncertainty was computed.
            extra = {"profile": P.fitness_profile}
            if m.budget:
                extra["budget"] = P.budget_bars
            if m.uncertainty and "mcmc" in m.uncertainty:
                extra["posterior"] = P.posterior
                extra["corner"] = P.corner_plot
            for tag, fn in extra.items():
                p = out.with_name(f"{out.stem}_{tag}{out.suffix or '.png'}")
                if p.resolve() not in inputs:
                    fn(m, p)
                    d[f"plot_{tag}"] = str(p)
        if report:
            out = _output_path(report, "--report", inputs)
            from .report import write_span_report

            write_span_report(m, rec, out)
            d["report"] = str(out)
    except (RecordError, ImageError, MeasureError, ValueError, OSError) as e:
        d = _error_dict(R, str(e), method, model, label, rec, m, e)
    except Exception as e:  # one bad record must not end the others
        d = _error_dict(
            R,
            f"internal error ({type(e).__name__}: {e}); this is a bug in sagjax, please "
            "report it with this record",
            method,
            model,
            label,
            rec,
            m,
            e,
        )
    return d


def _cmd_measure(args) -> int:
    if not args.no_cache:
        enable_compilation_cache()
    failed = False
    for path in args.records:
        label = str(Path(path))  # as the record's own messages name it
        # A record with several conductors is measured photo-wise (one decode,
        # one overlay); a single one as the app and the API measure it.
        recs = _try_load_records(path)
        if isinstance(recs, list) and (len(recs) > 1 or recs[0].conductor_name is not None):
            failed |= _measure_photo_path(path, recs, args)
            continue
        if isinstance(recs, Exception):  # unreadable: say why, as for any record
            from . import _result as R

            d = _error_dict(R, str(recs), args.method, args.model, label, None, None, recs)
        else:
            d = measure_to_dict(
                path,
                label,
                method=args.method,
                model=args.model,
                uncertainty=args.uncertainty,
                plot=_plot_path(args.plot, str(path), len(args.records)) if args.plot else None,
                report=_plot_path(args.report, str(path), len(args.records))
                if getattr(args, "report", None)
                else None,
                progress=sys.stderr.isatty() and not args.json,
            )
        failed |= d["status"] != "ok"
        for w in d.get("warnings") or ():
            print(f"{d.get('record') or label}: warning: {w}", file=sys.stderr, flush=True)
        if args.json:
            print(json.dumps(d), flush=True)
        else:
            print(_summary_line(d), flush=True)
    return 1 if failed else 0


def _try_load_records(path):
    """The record file's conductors (a list of `Record`), or the error that
    reading it raised (`measure_to_dict` then reports it)."""
    from ._record import RecordError, load_records

    try:
        return load_records(path)
    except (RecordError, ValueError, OSError) as e:
        return e


def measure_photo_to_dicts(
    record,
    label: str,
    *,
    method: str = "refine",
    model: str | None = None,
    uncertainty: str = "linear",
    plot: str | os.PathLike | None = None,
    base_dir: str | os.PathLike = ".",
    progress: bool = False,
) -> list[dict]:
    """Every conductor of a multi-conductor record: one JSON object per
    conductor, exactly as `sagjax measure --json` prints them (the app's
    `POST /api/measure` answers the same list). One decode of the photo
    (`sagjax.measure_photo`), the same-wire flag, and with `plot` one overlay
    with every curve (`sagjax.plot.overlay_photo`). Never raises: a record or
    photo that cannot be measured gives a list of one `error` object.

    **Arguments:** `record`: a record file's path, a record dict (paths
    relative to `base_dir`) or the list of `Record`s `load_records` gave;
    `label`: how the record is named in messages and in `"record"`; the
    others as `measure_to_dict`.
    """
    from . import _result as R
    from ._imageio import ImageError
    from ._measure import MeasureError
    from ._photo import measure_photo
    from ._record import RecordError, load_records, records_from_dict

    recs = None
    try:
        if isinstance(record, dict):
            recs = records_from_dict(record, base_dir=base_dir, source=label)
        elif isinstance(record, list):
            recs = record
        else:
            recs = load_records(record)
        ms = measure_photo(
            recs, method=method, model=model, uncertainty=uncertainty, progress=progress
        )
        dicts = [m.to_dict() for m in ms]
        if plot:
            # Never over the record file or its photo.
            inputs: set[Path] = set()
            if isinstance(record, list) and recs[0].source is not None:
                inputs.add(Path(recs[0].source).resolve())
            elif not isinstance(record, dict | list):
                inputs.add(Path(record).resolve())
            if recs[0].image_path is not None:
                inputs.add(recs[0].image_path.resolve())
            out = _output_path(plot, "--plot", inputs)
            from . import plot as P

            P.overlay_photo(ms, recs[0], out)
            for d in dicts:
                d["plot"] = str(out)
    except (RecordError, ImageError, MeasureError, ValueError, OSError) as e:
        rec = recs[0] if recs else None
        dicts = [_error_dict(R, str(e), method, model, label, rec, None, e)]
    except Exception as e:  # one bad record must not end the others
        msg = (
            f"internal error ({type(e).__name__}: {e}); this is a bug in sagjax, please "
            "report it with this record"
        )
        rec = recs[0] if recs else None
        dicts = [_error_dict(R, msg, method, model, label, rec, None, e)]
    return dicts


def _measure_photo_path(path: str, recs, args) -> bool:
    """Print every conductor of a multi-conductor record: one line (or JSON
    object) per conductor, one overlay with every curve. Returns True if any
    conductor is not "ok"."""
    label = str(Path(path))
    dicts = measure_photo_to_dicts(
        recs,
        label,
        method=args.method,
        model=args.model,
        uncertainty=args.uncertainty,
        plot=_plot_path(args.plot, str(path), len(args.records)) if args.plot else None,
        progress=sys.stderr.isatty() and not args.json,
    )
    failed = False
    for d in dicts:
        failed |= d["status"] != "ok"
        tag = f"{d.get('record') or label}" + (f" [{d['conductor']}]" if d.get("conductor") else "")
        for w in d.get("warnings") or ():
            print(f"{tag}: warning: {w}", file=sys.stderr, flush=True)
        if args.json:
            print(json.dumps(d), flush=True)
        else:
            line = _summary_line(d)
            if d.get("conductor"):
                line = f"{tag}:{line[len(d.get('record') or label) + 1 :]}"
            print(line, flush=True)
    return failed


def _error_dict(R, message: str, method, model, label: str, rec, m, exc) -> dict:
    """An error result's dict: the warnings found so far kept (the exception's,
    the measurement's, or the record's), the model the user asked for (or the
    method's default), the message without the record's path."""
    warnings = getattr(exc, "warnings", None) or (
        m.warnings if m is not None else rec.warnings if rec is not None else ()
    )
    return R.error_result(
        message,
        method,
        model,
        label,
        warnings=warnings,
        name=rec.name if rec is not None else None,
    ).to_dict()


def _cmd_demo(args) -> int:
    from .samples import demo_record_path

    rec = demo_record_path()
    print(f"demo: measuring the bundled sample {rec}", flush=True)
    ns = argparse.Namespace(
        records=[str(rec)],
        method="refine",
        model=None,
        uncertainty=args.uncertainty,
        json=args.json,
        plot=args.plot,
        no_cache=args.no_cache,
    )
    return _cmd_measure(ns)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sagjax",
        description="Sag of an overhead power-line conductor from one photo and two laser ranges.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  sagjax demo --plot demo.png\n  sagjax measure span12.json --json\n\n"
        "run 'sagjax COMMAND --help' for a command's options and examples",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    m = sub.add_parser(
        "measure",
        help="measure the sag of one or more records",
        epilog=EPILOG_MEASURE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    m.add_argument("records", nargs="+", metavar="RECORD.json")
    m.add_argument(
        "--method",
        choices=("refine", "paper"),
        default="refine",
        help="refine (default): continuous refinement; paper: the published grid search",
    )
    m.add_argument(
        "--model",
        choices=("catenary", "parabola"),
        default=None,
        help="curve model (default: catenary for refine, parabola for paper)",
    )
    m.add_argument(
        "--uncertainty",
        choices=("none", "linear", "mcmc"),
        default="linear",
        help="uncertainty propagation (default: linear; the paper method has none)",
    )
    m.add_argument("--json", action="store_true", help="one JSON object per record, one per line")
    m.add_argument(
        "--plot",
        metavar="FILE.png",
        help="overlay picture (with several records: FILE-<folder>-<stem>.png)",
    )
    m.add_argument(
        "--report",
        metavar="FILE.html",
        help="a self-contained HTML span report: overlay, numbers with intervals, inputs, budget, "
        "status (with several records: FILE-<folder>-<stem>.html)",
    )
    m.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent compilation cache (see README)",
    )
    m.set_defaults(func=_cmd_measure)

    d = sub.add_parser(
        "demo",
        help="measure the bundled sample (the README's first command)",
        epilog="examples:\n  sagjax demo\n  sagjax demo --plot demo.png\n  sagjax demo --json --uncertainty mcmc",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d.add_argument("--json", action="store_true")
    d.add_argument("--plot", metavar="FILE.png", default=None)
    d.add_argument("--uncertainty", choices=("none", "linear", "mcmc"), default="linear")
    d.add_argument("--no-cache", action="store_true")
    d.set_defaults(func=_cmd_demo)

    for mod in ("_cli_synth", "_cli_calibrate", "_cli_campaign", "app._cli"):
        try:
            module = __import__(f"sagjax.{mod}", fromlist=["add_parser"])
        except ImportError:
            continue
        module.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    if args.command == "measure" and args.method == "paper" and args.uncertainty != "none":
        args.uncertainty = "none"  # the paper's method has no uncertainty model
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def run() -> None:
    """The `sagjax` command: `main`, then exit without tearing the interpreter
    down. With the compilation cache in use, a normal exit spends ~0.4 s (a
    tenth of a cold `sagjax measure`) in JAX's atexit hook and module teardown
    freeing the loaded XLA executables, and that teardown has aborted inside
    XLA before (see the app's Ctrl-C handling). Everything the command writes
    is closed by then; the output streams and logging are flushed here.
    In-process callers (tests, the API) use `main`, which returns."""
    rc = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):  # a closed pipe (`sagjax ... | head`): nothing left to say
        rc = rc or 1
    logging.shutdown()
    os._exit(rc)


if __name__ == "__main__":
    run()
