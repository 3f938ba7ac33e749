"""`sagjax campaign`: many records on a Dask cluster into one Parquet table.

A thin layer over `sagjax.campaign`; no science here.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run"]

EPILOG = """examples:
  sagjax campaign survey/*/record.json --out survey.parquet
  sagjax campaign survey/*/record.json --out survey.parquet --workers 8
  sagjax campaign survey/*/record.json --out survey.parquet --scheduler tcp://10.0.0.5:8786

One row per conductor (the record's path as `record`, its inputs, sag_m, the
95 % interval, status, message, timings and whatever else the measurement
reports), and SURVEY.png beside the table: sag/span against span, coloured by
status. Run it again (with more records, or after an interrupt): records
already in the table are skipped. Read it with pandas.read_parquet.

Exit codes: 0 every row of the given records is ok; 1 some record was refused,
failed, or could not be run; 2 wrong command-line usage.
"""


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `campaign` sub-command; its handler is stored as `func` (= `run`)."""
    p = subparsers.add_parser(
        "campaign",
        help="measure many records on a Dask cluster into a Parquet table (resumable)",
        description=(
            "Measure every record on dask.distributed (a local cluster by default, or an "
            "existing scheduler's workers) and keep one row per conductor in a Parquet table."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("records", nargs="+", metavar="RECORD.json")
    p.add_argument(
        "--out", required=True, metavar="FILE.parquet", help="the table (created or resumed)"
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,  # None, not 2: argparse lets an explicit default slip past the exclusion
        metavar="N",
        help="worker processes of the local cluster, one thread each (default: 2)",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (its workers must see the records at the same paths)",
    )
    p.add_argument("--method", choices=("refine", "paper"), default="refine")
    p.add_argument("--model", choices=("catenary", "parabola"), default=None)
    p.add_argument(
        "--uncertainty",
        choices=("none", "linear", "mcmc"),
        default="linear",
        help="as for 'sagjax measure' (default: linear; the paper method has none)",
    )
    p.add_argument(
        "--redo-errors", action="store_true", help="measure again records whose row says error"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="workers do not use the persistent compilation cache (see README)",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the campaign; print one summary line. Returns the exit code."""
    from . import campaign
    from .cli import cache_dir

    uncertainty = "none" if args.method == "paper" else args.uncertainty
    try:
        s = campaign.run_campaign(
            args.records,
            args.out,
            workers=2 if args.workers is None else args.workers,
            scheduler=args.scheduler,
            method=args.method,
            model=args.model,
            uncertainty=uncertainty,
            cache_dir=None if args.no_cache else cache_dir(),
            progress=not args.no_progress,
            redo_errors=args.redo_errors,
        )
    except campaign.CampaignError as e:
        print(f"sagjax campaign: error: {e}", file=sys.stderr)
        return 1
    for record, why in s.failures:
        print(
            f"{record}: FAILED on the cluster (not stored; rerun to retry): {why}", file=sys.stderr
        )
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(s.statuses.items(), key=lambda kv: -kv[1]))
    print(
        f"campaign: {s.n_records} records ({s.n_skipped} already in the table, "
        f"{s.n_measured} measured, {len(s.failures)} failed) -> {s.n_rows} rows"
        + (f": {statuses}" if statuses else "")
        + f"; table {s.out}"
        + (f", figure {s.figure}" if s.figure else "")
        + f" ({s.wall_s:.1f} s)",
        flush=True,
    )
    return 0 if s.all_ok else 1
