"""Regenerate docs/span-report.png: the span report of the bundled demo in headless Chromium.

    python tools/report_screenshot.py            # writes docs/span-report.png
    python tools/report_screenshot.py --html docs/span-report.html   # keep the HTML too

Runs `sagjax measure <demo record> --report` (linear uncertainty), opens the
report in Debian's Chromium (/usr/bin/chromium, `apt-get install -y
chromium`) through Playwright and saves a screenshot of the top of the page
(the status, the numbers and the overlay; the full report continues with the
budget, the diagnostics and the inputs).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The browser and its flags exactly as the browser tests launch them.
sys.path.insert(0, str(ROOT / "tests"))
from support import CHROMIUM, CHROMIUM_ARGS  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "span-report.png")
    ap.add_argument("--html", type=Path, default=None, help="also keep the report here")
    ap.add_argument("--full-page", action="store_true", help="the whole page, not its top")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    from sagjax import cli
    from sagjax.samples import demo_record_path

    with tempfile.TemporaryDirectory() as tmp:
        html = args.html or Path(tmp) / "span.html"
        code = cli.main(["measure", str(demo_record_path()), "--report", str(html)])
        if code != 0:
            print("the demo did not measure ok; no screenshot", file=sys.stderr)
            return 1
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1000, "height": 1350})
            page.goto(html.resolve().as_uri())
            page.screenshot(path=str(args.out), full_page=args.full_page)
            browser.close()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
