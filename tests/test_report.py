"""The span report (`sagjax measure RECORD --report span.html`): content, escaping,
never over an input, and opened in a real headless Chromium.

The browser test skips, saying why, where Chromium or Playwright is missing,
unless SAGJAX_REQUIRE_BROWSER=1 (CI), where a missing browser fails.
The measured report comes from the bundled demo (the image size test_cli
compiles for, so a full run compiles it once).
"""

from __future__ import annotations

import base64
import re
import shutil
from pathlib import Path

import pytest
from support import CHROMIUM, CHROMIUM_ARGS, run_cli, sync_playwright_or_skip

from sagjax import report
from sagjax.samples import demo_record_path


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory) -> tuple[Path, str]:
    """(report path, its summary line) of the bundled demo, linear uncertainty."""
    path = tmp_path_factory.mktemp("report") / "span.html"
    code, out, err = run_cli(
        "measure", str(demo_record_path()), "--report", str(path), "--no-cache"
    )
    assert code == 0, (out, err)
    return path, out


def test_report_holds_the_numbers_inputs_budget_and_overlay(demo_report):
    path, line = demo_report
    text = path.read_text(encoding="utf-8")
    sag, lo, hi = re.search(
        r"sag (\d\.\d{3}) m, 95 % interval (\d\.\d{3})-(\d\.\d{3}) m", line
    ).groups()
    assert f"{sag} m" in text and f"{lo} - {hi} m" in text
    assert 'id="status">ok<' in text
    assert "Uncertainty budget" in text and "wire localisation" in text
    assert "ranges_m" in text and "click_sigma_px" in text
    # Self-contained: the overlay is inline, nothing is fetched.
    (b64,) = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert base64.b64decode(b64)[:8] == b"\x89PNG\r\n\x1a\n"
    assert not re.search(r'(src|href)="(https?:|//|file:)', text)


def test_report_lists_clearance_and_tension_when_present():
    d = {
        "status": "ok",
        "message": "fine <b>& dandy</b>",
        "method": "refine",
        "model": "catenary",
        "sag_m": 1.234,
        "sag_std_m": 0.01,
        "interval_95_m": [1.214, 1.254],
        "clearance_m": 6.5,
        "clearance_std_m": 0.05,
        "clearance_interval_95_m": [6.4, 6.6],
        "horizontal_tension_n": 5210.0,
        "horizontal_tension_interval_95_n": [5100.0, 5320.0],
        "warnings": ["'click_sigma': unknown field, ignored"],
        "diagnostics": {"span_m": 30.0},
    }
    rows = report.output_rows(d)
    assert [r[0] for r in rows] == ["sag", "clearance", "horizontal tension"]
    assert rows[1] == ("clearance", "6.500 m", "6.400 - 6.600 m", "0.050 m")
    assert rows[2] == ("horizontal tension", "5210 N", "5100 - 5320 N", "-")
    text = report.span_report_html([d], [None], {"ranges_m": [40.0, 41.0]}, title="<span>")
    assert "fine &lt;b&gt;&amp; dandy&lt;/b&gt;" in text and "<b>& dandy" not in text
    assert "Span report: &lt;span&gt;" in text
    assert "unknown field" in text
    refused = dict(d, status="ambiguous", sag_m=None, interval_95_m=None)
    refused["diagnostics"] = {"candidate_sag_m": 1.3}
    assert report.output_rows(refused)[0][0] == "candidate sag (refused: not an answer)"


def test_report_never_overwrites_an_input(tmp_path):
    folder = tmp_path / "demo"
    shutil.copytree(demo_record_path().parent, folder)
    photo = folder / "photo.jpg"
    before = photo.read_bytes()
    code, out, _ = run_cli(
        "measure",
        str(folder / "record.json"),
        "--report",
        str(photo),
        "--uncertainty",
        "none",
        "--no-cache",
    )
    assert code == 1 and "would overwrite an input file" in out
    assert photo.read_bytes() == before


def test_report_opens_in_headless_chromium(demo_report, tmp_path):
    sync_playwright = sync_playwright_or_skip()
    path, line = demo_report
    requests = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on("request", lambda r: requests.append(r.url))
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(path.resolve().as_uri())
            assert page.title().startswith("Span report: ")
            assert page.inner_text("#status") == "ok"
            # The embedded overlay decodes to a real picture in the browser.
            w, h = page.evaluate(
                "() => { const i = document.querySelector('img.overlay');"
                " return [i.complete ? i.naturalWidth : 0, i.naturalHeight]; }"
            )
            assert w > 500 and h > 300
            sag = re.search(r"sag (\d\.\d{3}) m", line).group(1)
            assert f"{sag} m" in page.inner_text("body")
            shot = tmp_path / "shot.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        finally:
            browser.close()
    assert not errors
    assert requests == [path.resolve().as_uri()], "the report must load nothing else"


def test_overlay_insets_draw_rails_either_side_of_the_curve():
    """The insets show the wire between two rails, at 2.5 line-spread stds
    (2 px at least), one on each side, not a line drawn over the wire."""
    import types

    import numpy as np

    from sagjax import plot

    x = np.linspace(0.0, 400.0, 401)
    curve = np.stack([x, 100.0 + 2e-4 * (x - 200.0) ** 2], axis=1)

    def gaps_px(rail):
        d = np.linalg.norm(rail[:, None, :] - curve[None, :, :], axis=-1).min(axis=1)
        return d[20:-20]  # away from the polyline's open ends

    wide = plot.inset_rails_px(curve, types.SimpleNamespace(diagnostics={"lsf_std_px": 1.2}))
    assert len(wide) == 2
    for rail in wide:
        np.testing.assert_allclose(gaps_px(rail), 3.0, atol=0.02)
    # One above the curve, one below it (image y grows downward).
    assert np.sign(np.mean(wide[0][:, 1] - curve[:, 1])) != np.sign(
        np.mean(wide[1][:, 1] - curve[:, 1])
    )
    for diag in ({"lsf_std_px": 0.3}, {}):
        for rail in plot.inset_rails_px(curve, types.SimpleNamespace(diagnostics=diag)):
            np.testing.assert_allclose(gaps_px(rail), plot.INSET_RAIL_MIN_PX, atol=0.02)


def test_overlay_title_of_a_refusal_stays_on_the_picture():
    """A refusal's three-line message fits above the photo, none of it cut off."""
    import types

    import matplotlib

    matplotlib.use("Agg")
    import numpy as np

    from sagjax import plot

    x = np.linspace(100.0, 900.0, 81)
    curve = np.stack([x, 200.0 + 3e-4 * (x - 500.0) ** 2], axis=1)
    m = types.SimpleNamespace(
        status="ambiguous",
        message="the fitted curve runs beside a visible wire rather than on it " * 6,
        curve_px=curve,
        ends_px_clicked=curve[[0, -1]],
        ends_px=curve[[0, -1]],
        diagnostics={"lsf_std_px": 1.0},
        engineering=None,
    )
    image = np.full((600, 1000, 3), 180, np.uint8)
    fig = plot.overlay(m, None, image=image)
    fig.canvas.draw()
    title = fig.axes[0].title
    assert title.get_text().count("\n") == 2  # wrapped to three lines
    box = title.get_window_extent(fig.canvas.get_renderer())
    assert box.y1 <= fig.bbox.y1 and box.y0 >= 0
