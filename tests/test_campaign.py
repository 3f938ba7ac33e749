"""`sagjax campaign`: Dask rows equal the serial CLI's, resume after an interrupt, bad --out.

One set of 41 small records (40 synthetic scenes of one size, 640 x 480, so
each process compiles the estimator once, plus one record with ranges typed
in millimetres, an `error` row). The serial reference is `sagjax measure
--json` in a subprocess that fills a throwaway persistent compilation cache;
the campaign's workers then load the compiled estimator from it instead of
compiling it again (that is what the cache is for on a real cluster too).
"""

from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from distributed import LocalCluster  # noqa: E402
from support import run_cli

from sagjax import campaign, synth  # noqa: E402

N_SCENES = 40
IMAGE_SIZE = (640, 480)
STOP_AFTER = 8  # records stored before the simulated interrupt




@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    """(record paths, compilation cache folder, the serial CLI's rows by record)."""
    root = tmp_path_factory.mktemp("survey")
    specs = synth.broad_set(N_SCENES, seed=5, image_size=IMAGE_SIZE)
    paths = []
    for i, spec in enumerate(specs):
        folder = root / f"span{i:02d}"
        paths.append(str(synth.write_scene(synth.render(spec, seed=i), folder, "record")))
    bad = json.loads(Path(paths[0]).read_text())
    bad["ranges_m"] = [40044.0, 40271.0]  # millimetres typed as metres: refused
    bad["image"] = "../span00/record.jpg"
    (root / "bad").mkdir()
    (root / "bad" / "record.json").write_text(json.dumps(bad))
    paths.append(str(root / "bad" / "record.json"))
    cache = tmp_path_factory.mktemp("jaxcache")
    env = dict(os.environ, SAGJAX_CACHE_DIR=str(cache), JAX_PLATFORMS="cpu")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "sagjax.cli", "measure", "--json", *paths],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert proc.returncode in (0, 1), proc.stderr[-2000:]
    print(f"phase serial CLI: {time.perf_counter() - t0:.1f} s")
    dicts = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert len(dicts) == len(paths), proc.stderr[-2000:]
    serial = {
        os.path.abspath(p): campaign.record_rows(p, [d]) for p, d in zip(paths, dicts, strict=True)
    }
    return paths, cache, serial


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float | int):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(b, float) and isinstance(a, int):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _differences(serial_rows: list[dict], table_rows: list[dict]) -> list[str]:
    """What differs between two lists of rows, timings aside (wall clock)."""
    out = []
    if len(serial_rows) != len(table_rows):
        return [f"{len(serial_rows)} rows vs {len(table_rows)}"]
    for s, t in zip(serial_rows, table_rows, strict=True):
        for k in sorted(set(s) | set(t)):
            if k.startswith(campaign.TIMING_COLUMNS_PREFIX):
                continue
            if not _same(s.get(k), t.get(k)):
                out.append(f"{s['record']} {k}: serial {s.get(k)!r}, campaign {t.get(k)!r}")
    return out


def _rows_by_record(out: Path) -> dict[str, list[dict]]:
    df = campaign.read_table(out)
    rows: dict[str, list[dict]] = {}
    for r in df.to_dict("records"):
        r = {k: campaign._clean(v) for k, v in r.items()}
        rows.setdefault(r["record_abspath"], []).append(r)
    return rows


@pytest.fixture(scope="module")
def interrupted_then_resumed(survey, tmp_path_factory):
    """A campaign on 2 local workers (--workers 2) interrupted after
    STOP_AFTER stored records (a KeyboardInterrupt, as Ctrl-C), then run
    again on all records on the 2 workers of an existing scheduler."""
    paths, cache, _ = survey
    out = tmp_path_factory.mktemp("campaign") / "survey.parquet"
    mp = pytest.MonkeyPatch()
    mp.setenv("SAGJAX_CACHE_DIR", str(cache))
    add = campaign._Table.add
    stored = []

    def add_then_interrupt(self, abspath, rows):
        add(self, abspath, rows)
        stored.append(abspath)
        if len(stored) == STOP_AFTER:
            raise KeyboardInterrupt

    mp.setattr(campaign._Table, "add", add_then_interrupt)
    t0 = time.perf_counter()
    try:
        code1, out1, err1 = run_cli(
            "campaign", *paths, "--out", str(out), "--workers", "2", "--no-progress"
        )
        mp.setattr(campaign._Table, "add", add)
        first = _rows_by_record(out)
        print(f"phase interrupted campaign: {time.perf_counter() - t0:.1f} s")
        t0 = time.perf_counter()
        # The resumed run goes to an existing scheduler (--scheduler), as on a
        # real cluster: a LocalCluster started here, its workers set up by
        # sagjax's worker plugin alone.
        with LocalCluster(
            n_workers=2, threads_per_worker=1, dashboard_address=None, silence_logs=logging.ERROR
        ) as cluster:
            code2, out2, err2 = run_cli(
                "campaign",
                *paths,
                "--out",
                str(out),
                "--scheduler",
                cluster.scheduler_address,
                "--no-progress",
            )
        print(f"phase resumed campaign: {time.perf_counter() - t0:.1f} s")
    finally:
        mp.undo()
    return {
        "out": out,
        "stored": list(stored),
        "first": (code1, out1, err1, first),
        "second": (code2, out2, err2, _rows_by_record(out)),
    }


def test_campaign_on_two_workers_gives_the_serial_rows(survey, interrupted_then_resumed):
    paths, _, serial = survey
    code, out, err, rows = interrupted_then_resumed["second"]
    assert code == 1, err  # some records are refused and one is an error
    assert sorted(rows) == sorted(serial), "the table must hold every record once"
    diffs = [d for a in serial for d in _differences(serial[a], rows[a])]
    assert not diffs, "\n".join(diffs[:20])
    statuses = {r["status"] for rs in rows.values() for r in rs}
    assert "ok" in statuses and "error" in statuses, statuses
    (bad,) = rows[os.path.abspath(paths[-1])]
    assert bad["status"] == "error" and "ranges_m" in bad["message"], bad["message"]
    ok = [r for rs in rows.values() for r in rs if r["status"] == "ok"]
    assert all(r["interval_95_lo_m"] < r["sag_m"] < r["interval_95_hi_m"] for r in ok)
    assert all(r["conductor"] == "" for rs in rows.values() for r in rs)
    assert all(r["input_ranges_1_m"] > 0 for rs in rows.values() for r in rs)
    assert all(r["timing_total_s"] > 0 for r in ok)


def test_interrupt_keeps_finished_records_and_resume_skips_them(survey, interrupted_then_resumed):
    paths, _, _ = survey
    res = interrupted_then_resumed
    code1, out1, err1, first = res["first"]
    assert code1 == 130, (out1, err1)  # the CLI's code for an interrupt
    assert sorted(first) == sorted(res["stored"]), "an interrupt must keep every stored record"
    assert not (res["out"].parent / "survey.parquet.journal.jsonl").exists()
    code2, out2, err2, rows = res["second"]
    assert (
        f"{len(paths)} records ({STOP_AFTER} already in the table, "
        f"{len(paths) - STOP_AFTER} measured, 0 failed)" in out2
    ), out2
    # Not measured again: the stored rows, timings included, are unchanged.
    for a, before in first.items():
        assert [r["timing_total_s"] for r in rows[a]] == [r["timing_total_s"] for r in before]
    fig = res["out"].with_suffix(".png")
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_journal_left_by_a_crash_is_folded_into_the_table(tmp_path):
    """Rows journalled but not yet in the table (a killed process) survive."""
    out = tmp_path / "t.parquet"
    table = campaign._Table(out)
    table.add("/x/a.json", [{"record": "a.json", "record_abspath": "/x/a.json", "status": "ok"}])
    table.flush()
    table._last_write = float("inf")  # the next add stays in the journal only
    table.add("/x/b.json", [{"record": "b.json", "record_abspath": "/x/b.json", "status": "ok"}])
    table._f.close()  # the process dies here: no flush, no close
    assert (tmp_path / "t.parquet.journal.jsonl").exists()
    again = campaign._Table(out)
    assert again.done() == {"/x/a.json", "/x/b.json"}
    again.close()
    assert sorted(campaign.read_table(out)["record"]) == ["a.json", "b.json"]
    assert not (tmp_path / "t.parquet.journal.jsonl").exists()


def test_bad_out_is_refused_and_left_alone(tmp_path):
    rec = tmp_path / "r.json"
    rec.write_text("{}")
    code, out, err = run_cli("campaign", str(rec), "--out", str(tmp_path / "t.csv"))
    assert code == 1 and "must name a .parquet file" in err and "Traceback" not in err
    other = tmp_path / "mine.parquet"
    other.write_bytes(b"not a table of ours")
    code, out, err = run_cli("campaign", str(rec), "--out", str(other))
    assert code == 1 and "is not a Parquet table" in err, err
    assert other.read_bytes() == b"not a table of ours"
    import pandas as pd

    pd.DataFrame({"x": [1, 2]}).to_parquet(other)
    before = other.read_bytes()
    code, out, err = run_cli("campaign", str(rec), "--out", str(other))
    assert code == 1 and "not a sagjax campaign table" in err, err
    assert other.read_bytes() == before
    code, out, err = run_cli("campaign", str(rec), "--out", str(tmp_path / "no" / "t.parquet"))
    assert code == 1 and "does not exist" in err
    code, _, err = run_cli(
        "campaign", str(rec), "--out", "x.parquet", "--workers", "2", "--scheduler", "tcp://h:1"
    )
    assert code == 2 and "not allowed with" in err


def test_rows_take_whatever_the_result_carries():
    """New outputs (clearance, tension) become columns with their intervals;
    a multi-conductor result gives one row per conductor, named."""
    d = {
        "status": "ok",
        "message": "m",
        "sag_m": 1.0,
        "interval_95_m": [0.9, 1.1],
        "clearance_m": 6.5,
        "clearance_interval_95_m": [6.4, 6.6],
        "horizontal_tension_n": 5000.0,
        "tension_at_supports_n": [5100.0, 5200.0],
        "ends_px": [[1, 2], [3, 4]],
        "curve_px": [[0, 0]] * 300,
        "warnings": ["w1", "w2"],
        "diagnostics": {"span_m": 30.0, "timings_s": {"fine (thread)": 0.5}, "profile": {}},
        "budget": [
            {"input": "a", "contribution_m": 0.01},
            {"input": "b", "contribution_m": 0.02},
        ],
    }
    row = campaign.result_row(d)
    assert row["clearance_m"] == 6.5
    assert (row["clearance_interval_95_lo_m"], row["clearance_interval_95_hi_m"]) == (6.4, 6.6)
    assert (row["interval_95_lo_m"], row["interval_95_hi_m"]) == (0.9, 1.1)
    assert row["horizontal_tension_n"] == 5000.0
    assert (row["tension_at_supports_1_n"], row["tension_at_supports_2_n"]) == (5100.0, 5200.0)
    assert (row["end2_x_px"], row["end2_y_px"]) == (3, 4)
    assert row["warnings"] == "w1\nw2" and row["n_warnings"] == 2
    assert row["budget_top_input"] == "b" and row["span_m"] == 30.0
    assert row["timing_fine_thread_s"] == 0.5
    assert not any(k.startswith("curve") for k in row)
    refused = campaign.result_row({"status": "ambiguous", "sag_m": None, "interval_95_m": None})
    assert refused["interval_95_lo_m"] is None and "interval_95_m" not in refused
    multi = {
        "status": "ok",
        "record": "r.json",
        "conductors": [dict(d, name="A"), dict(d, name="B", status="ambiguous", sag_m=None)],
    }
    rows = campaign.record_rows("r.json", [multi])
    assert [(r["conductor"], r["conductor_index"], r["status"]) for r in rows] == [
        ("A", 0, "ok"),
        ("B", 1, "ambiguous"),
    ]
    rows = campaign.record_rows("r.json", [dict(d, conductor="top"), dict(d, conductor="mid")])
    assert [r["conductor"] for r in rows] == ["top", "mid"]


def test_summary_figure_draws_every_status(tmp_path):
    rows = [
        {
            "status": "ok",
            "sag_m": 1.0,
            "span_m": 30.0,
            "interval_95_lo_m": 0.9,
            "interval_95_hi_m": 1.1,
        },
        {"status": "ambiguous", "sag_m": None, "candidate_sag_m": 2.0, "span_m": 40.0},
        {"status": "error", "sag_m": None},
    ]
    p = campaign.summary_figure(rows, tmp_path / "s.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5_000


def _square_unless_three(x: int) -> int:
    if x == 3:
        raise ValueError("three")
    return x * x


def test_cluster_map_keeps_order_and_returns_errors():
    """The benchmarks' path: results in the items' order whatever finishes
    first, a task's exception handed back (not raised), early stop cancels."""
    from distributed import Client

    with (
        LocalCluster(
            n_workers=1,
            threads_per_worker=2,
            processes=False,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        outs = list(campaign.cluster_map(_square_unless_three, [(i,) for i in range(7)], client))
        assert [o.item for o in outs] == [(i,) for i in range(7)]
        assert [o.value for o in outs] == [0, 1, 4, None, 16, 25, 36]
        assert isinstance(outs[3].error, ValueError) and str(outs[3].error) == "three"
        unordered = campaign.cluster_map(
            _square_unless_three, [(i,) for i in range(5)], client, ordered=False
        )
        assert sorted(o.item for o in unordered) == [(i,) for i in range(5)]
        gen = campaign.cluster_map(_square_unless_three, [(i,) for i in range(100)], client)
        assert next(gen).value == 0
        gen.close()  # a consumer with enough results: the rest is cancelled, not run
