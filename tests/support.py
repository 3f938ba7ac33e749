"""Test helpers shared by several test files: the CLI in-process, and the
headless Chromium the browser tests drive (one place, not copied per file)."""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import jax
import pytest

from sagjax import cli

XLA_COMPILE = "/jax/core/compile/backend_compile_duration"  # every compilation, eager ops too
MLIR_LOWERING = "/jax/core/compile/jaxpr_to_mlir_module_duration"


def jax_events(fn, event: str):
    """(how many times JAX reports `event`, a `jax.monitoring` duration event
    such as XLA_COMPILE, while `fn()` runs; what `fn()` returned)."""
    seen = []

    def on(name, duration, **kw):
        if name == event:
            seen.append(duration)

    jax.monitoring.register_event_duration_secs_listener(on)
    try:
        value = fn()
    finally:
        jax.monitoring.unregister_event_duration_listener(on)
    return len(seen), value


CHROMIUM = Path("/usr/bin/chromium")  # Debian's package; never a downloaded browser
# Flags for a sandbox-less container without network: no GPU, no background
# fetches (component updates, sync, QUIC), no first-run dialogs.
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def run_cli(*argv: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of `sagjax ARGV...`; argparse's SystemExit becomes a code."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(list(argv))
        except SystemExit as e:  # --help and usage errors
            code = e.code if isinstance(e.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def sync_playwright_or_skip():
    """Playwright's `sync_playwright`, once Chromium and Playwright are there;
    otherwise skip, or fail where SAGJAX_REQUIRE_BROWSER=1 (CI: `.ci/run`)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        reason = "playwright is not installed (pip install playwright; it is in the dev extra)"
    else:
        if CHROMIUM.exists():
            return sync_playwright
        reason = f"no Chromium at {CHROMIUM} (Debian: apt-get install -y chromium)"
    if os.environ.get("SAGJAX_REQUIRE_BROWSER") == "1":
        pytest.fail(f"SAGJAX_REQUIRE_BROWSER=1 but {reason}")
    pytest.skip(reason)
