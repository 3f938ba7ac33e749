"""The command line: demo, synth -> measure, the summary line, --plot, --help, exit codes.

Everything runs in-process through `sagjax.cli.main`, so JAX compiles the
estimator once for the whole module (a subprocess per test would compile it
again each time). `--no-cache` keeps the persistent compilation cache (a
process-wide JAX setting) out of the test session.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
from support import run_cli

from sagjax.samples import demo_record_path

STATUSES = {
    "ok",
    "no_evidence",
    "partial_evidence",
    "ambiguous",
    "at_grid_edge",
    "span_too_short",
    "uncertainty_unreliable",
}




@pytest.fixture(scope="module")
def demo_json() -> tuple[int, str]:
    """`sagjax demo --json` (the default uncertainty, linear), run once for the module."""
    code, out, _ = run_cli("demo", "--json", "--no-cache")
    return code, out


def _json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def test_demo_sample_is_packaged():
    rec = demo_record_path()
    assert rec.is_file() and rec.name == "record.json"
    data = json.loads(rec.read_text())
    photo = rec.parent / data["image"]
    assert photo.is_file() and photo.stat().st_size < 1_000_000
    assert (rec.parent / "truth.json").is_file()


def test_demo_json_exits_0_with_status_ok(demo_json):
    code, out = demo_json
    assert code == 0, out
    (d,) = _json_lines(out)
    assert d["status"] == "ok", d["message"]
    assert d["sag_m"] > 0
    lo, hi = d["interval_95_m"]
    assert lo < d["sag_m"] < hi
    assert d["method"] == "refine" and d["model"] == "catenary"
    assert d["budget"] and d["uncertainty"]["kind"] == "linear"
    truth = json.loads((demo_record_path().parent / "truth.json").read_text())
    assert lo - 0.05 < truth["sag_m"] < hi + 0.05  # sane, not a coverage test


def test_summary_line_format(demo_json):
    code, out, _ = run_cli("demo", "--no-cache")
    assert code == 0, out
    lines = out.strip().splitlines()
    assert lines[0].startswith("demo: measuring the bundled sample ")
    pattern = (
        r"^(?P<rec>.+record\.json): sag (?P<sag>\d+\.\d{3}) m, "
        r"95 % interval \d+\.\d{3}-\d+\.\d{3} m \(std \d+\.\d cm\)  "
        r"\[refine, catenary, wire seen along \d+ % of the curve, span \d+\.\d{2} m\]$"
    )
    m = re.match(pattern, lines[-1])
    assert m, lines[-1]
    (d,) = _json_lines(demo_json[1])
    assert m["sag"] == f"{d['sag_m']:.3f}"


def test_plot_writes_a_png(tmp_path, demo_json):
    out_png = tmp_path / "demo.png"
    code, out, _ = run_cli("demo", "--plot", str(out_png), "--uncertainty", "none", "--no-cache")
    assert code == 0, out
    data = out_png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_synth_field_writes_a_measurable_record(tmp_path):
    code, out, err = run_cli(
        "synth", str(tmp_path), "--kind", "field", "--scale", "0.25", "--seed", "1"
    )
    assert code == 0, err
    records = [p for p in tmp_path.glob("*.json") if not p.name.endswith(".truth.json")]
    assert len(records) == 1, sorted(p.name for p in tmp_path.iterdir())
    rec = records[0]
    assert "true sag" in out and str(rec) in out
    truth = json.loads(rec.with_name(rec.stem + ".truth.json").read_text())
    # The paper's grid search is quick to compile; any status but "error"
    # means the record and its photo were read and measured.
    code, out, _ = run_cli("measure", str(rec), "--method", "paper", "--json", "--no-cache")
    (d,) = _json_lines(out)
    assert d["status"] in STATUSES, d["message"]
    assert code == (0 if d["status"] == "ok" else 1)
    # Measured +0.15 % (whatever the status at this quarter scale): the record,
    # its camera and its photo agree with the truth to the method's precision.
    assert d["diagnostics"]["candidate_sag_m"] == pytest.approx(truth["sag_m"], rel=0.01)


def test_synth_refuses_to_overwrite(tmp_path):
    args = ("synth", str(tmp_path), "--kind", "lab", "--scale", "0.1", "--name", "x")
    assert run_cli(*args)[0] == 0
    code, _, err = run_cli(*args)
    assert code == 1 and "already exist" in err


@pytest.mark.parametrize("command", ["measure", "demo", "synth", "calibrate"])
def test_help_shows_an_example(command):
    code, out, _ = run_cli(command, "--help")
    assert code == 0
    assert re.search(r"^examples?:", out, re.MULTILINE), out
    assert re.search(rf"^\s+sagjax {command}\b", out, re.MULTILINE), out


def test_top_level_help_lists_commands():
    code, out, _ = run_cli("--help")
    assert code == 0
    for command in ("measure", "demo", "synth", "calibrate"):
        assert command in out


def test_exit_code_2_for_usage_errors():
    assert run_cli()[0] == 2  # no command
    assert run_cli("measure")[0] == 2  # no record
    assert run_cli("measure", "x.json", "--method", "magic")[0] == 2


def test_exit_code_1_for_an_unreadable_record(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    code, out, _ = run_cli("measure", str(bad), str(tmp_path / "missing.json"), "--no-cache")
    assert code == 1
    lines = out.strip().splitlines()
    assert len(lines) == 2 and all(": ERROR: " in line for line in lines), out
    code, out, _ = run_cli("measure", str(bad), "--json", "--no-cache")
    (d,) = _json_lines(out)
    assert code == 1 and d["status"] == "error" and "not valid JSON" in d["message"]


def test_plot_never_overwrites_an_input(tmp_path):
    # A copy of the demo, so that a regression cannot damage the packaged photo.
    for f in demo_record_path().parent.iterdir():
        if f.is_file():
            shutil.copy(f, tmp_path / f.name)
    rec = tmp_path / "record.json"
    photo = tmp_path / json.loads(rec.read_text())["image"]
    before = photo.read_bytes()
    code, out, _ = run_cli(
        "measure", str(rec), "--plot", str(photo), "--uncertainty", "none", "--no-cache"
    )
    assert code == 1 and "overwrite" in out
    assert photo.read_bytes() == before


def test_demo_record_path_is_inside_the_package():
    import sagjax

    assert Path(sagjax.__file__).parent in demo_record_path().parents
