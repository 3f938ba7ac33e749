"""The outputs the README quotes are what the code prints now.

Each quoted block is taken from README.md itself (not copied here), the
command or code it quotes is run, and the printed lines must match exactly
(paths shortened to "..." where the README does). A change that moves a
quoted number fails here until the README is updated with it.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
from pathlib import Path

import pytest

from sagjax import cli

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks() -> list[str]:
    return re.findall(r"```(?:\w+)?\n(.*?)```", README, flags=re.S)


def _block_after(marker: str) -> list[str]:
    """Lines of the first fenced block that starts with `marker`."""
    for b in _blocks():
        if b.startswith(marker):
            return b.rstrip("\n").split("\n")
    raise AssertionError(f"README has no block starting with {marker!r}")


def _run_cli(argv: list[str]) -> list[str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        cli.main(argv)
    return out.getvalue().rstrip("\n").split("\n")


@pytest.fixture
def in_repo(monkeypatch):
    monkeypatch.chdir(ROOT)


def test_measure_lines_of_the_bundled_samples(in_repo):
    quoted = _block_after("$ sagjax measure data/*/record.json")
    records = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "data").glob("*/record.json"))
    assert _run_cli(["measure", *records, "--no-cache"]) == quoted[1:]


def test_demo_line(in_repo):
    quoted = _block_after("demo: measuring the bundled sample")
    got = _run_cli(["demo", "--no-cache"])
    short = [re.sub(r"\S*(/sagjax/samples/demo/record\.json)", r"...\1", line) for line in got]
    assert short == quoted


def test_python_example_output(in_repo):
    code = next(b for b in _blocks() if b.startswith("import sagjax\n\nm = sagjax.measure("))
    i = README.index(code)
    # The block after the code's closing fence is its quoted output.
    quoted = README[i + len(code) :].split("```", 3)[2].strip("\n").split("\n")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, "README.md", "exec"), {"__name__": "readme_example"})
    assert buf.getvalue().rstrip("\n").split("\n") == quoted
    assert os.getcwd() == str(ROOT)
