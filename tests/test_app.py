"""`sagjax app`: the JSON API (paths outside FOLDER, uploads, a missing camera,
a record with a typo, the token) and the page in a real browser (Debian's
chromium driven by Playwright): click the ends, measure, compare with the CLI,
save, reopen; every conductor of one photo (the three-phase scene of
tests/scenes.py); Ctrl-C during the start-up compilation.

One uvicorn server runs in a thread of this process for the whole module, so
JAX compiles the estimator once (for the demo's 1600 x 1200 photo, the size
test_cli.py measures too); a second one serves the three-phase folder
(700 x 525, the size test_engineering.py measures). The browser tests skip when /usr/bin/chromium is
missing, unless SAGJAX_REQUIRE_BROWSER=1 (set by .ci/run), where they fail.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import socket
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest
from support import CHROMIUM, CHROMIUM_ARGS, sync_playwright_or_skip

from sagjax import cli
from sagjax.app import _paths as P
from sagjax.app._cli import is_loopback
from sagjax.samples import demo_record_path

uvicorn = pytest.importorskip("uvicorn")
from sagjax.app import create_app  # noqa: E402

UPLOAD_LIMIT = 1_000_000  # small, so that the size check is cheap to test
# The first measurement of the demo's size compiles (25-55 s on 2 busy cores).
WARM_TIMEOUT_S = 600


# ----------------------------------------------------------------------------- helpers


@contextlib.contextmanager
def serve(app):
    """Run `app` under uvicorn on a free loopback port in a thread; yields its URL."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(16)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.time() + 30
    while not server.started:
        assert thread.is_alive() and time.time() < deadline, "uvicorn did not start"
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(15)
        sock.close()


def request(url: str, data=None, *, method=None, headers=None) -> tuple[int, dict | bytes]:
    """(HTTP status, JSON body or bytes) without raising for 4xx/5xx."""
    if isinstance(data, (dict, list)):
        data = json.dumps(data).encode()
    req = urllib.request.Request(url, data=data, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=WARM_TIMEOUT_S) as r:
            status, body, ctype = r.status, r.read(), r.headers.get("content-type", "")
    except urllib.error.HTTPError as e:
        status, body, ctype = e.code, e.read(), e.headers.get("content-type", "")
    return status, json.loads(body) if "json" in ctype else body


def demo_folder(folder: Path) -> dict:
    """The bundled demo as a crew's folder: photo.jpg, camera.json and
    record.json (camera by file name); returns the record dict."""
    src = demo_record_path()
    rec = json.loads(src.read_text())
    shutil.copy(src.parent / rec["image"], folder / "photo.jpg")
    (folder / "camera.json").write_text(json.dumps(rec.pop("camera")))
    rec.update(image="photo.jpg", camera="camera.json")
    (folder / "record.json").write_text(json.dumps(rec, indent=1))
    return rec


def comparable(d: dict) -> dict:
    """A result without what differs between two runs of one record: where
    the record came from (its label) and the timings."""
    d = json.loads(json.dumps(d))
    for key in ("record", "plot", "plot_profile", "plot_budget"):
        d.pop(key, None)
    d.get("diagnostics", {}).pop("timings_s", None)
    return d


def cli_json(record_path: Path) -> dict:
    """`sagjax measure RECORD --json` in this process (warm, no persistent cache)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        cli.main(["measure", str(record_path), "--json", "--no-cache"])
    return json.loads(out.getvalue().splitlines()[-1])


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def app_folder(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("crew")
    demo_folder(folder)
    (folder / "notes.txt").write_text("not a photo")
    outside = tmp_path_factory.mktemp("outside")
    (outside / "secret.json").write_text(json.dumps({"fx": 1}))
    shutil.copy(folder / "photo.jpg", outside / "other.jpg")
    (folder / "link_out.jpg").symlink_to(outside / "other.jpg")
    (folder / "link_dir").symlink_to(outside, target_is_directory=True)
    return folder


@pytest.fixture(scope="module")
def server(app_folder):
    app = create_app(app_folder, warm_up=True, max_upload_bytes=UPLOAD_LIMIT)
    with serve(app) as url:
        yield url
        # A warm-up thread still inside an XLA compilation when the
        # interpreter exits aborts it ("terminate called ..."), as a run of a
        # few of these tests showed: wait for it before shutting down.
        _wait_warm(url)


def _wait_warm(url: str) -> dict:
    deadline = time.time() + WARM_TIMEOUT_S
    while True:
        status, st = request(f"{url}/api/status")
        assert status == 200
        if st["warm"]:
            return st
        assert time.time() < deadline, st
        time.sleep(0.5)


@pytest.fixture(scope="module")
def warm(server):
    """The server once its start-up compilation is done."""
    return _wait_warm(server)


# ----------------------------------------------------------------------------- paths


def test_inside_refuses_paths_that_leave_the_folder(tmp_path):
    root = tmp_path.resolve()
    (root / "a.jpg").write_bytes(b"x")
    assert P.inside(root, "a.jpg") == root / "a.jpg"
    for bad, why in [
        ("../a.jpg", "'..'"),
        ("sub/../../a.jpg", "'..'"),
        ("/etc/passwd", "absolute"),
        ("C:\\x.jpg", "absolute"),
        ("", "relative"),
        ("missing.jpg", "not found"),
    ]:
        with pytest.raises(P.PathError, match=why):
            P.inside(root, bad)


def test_free_name_never_reuses_a_file(tmp_path):
    (tmp_path / "p.jpg").write_bytes(b"x")
    (tmp_path / "p-2.jpg").write_bytes(b"x")
    assert P.free_name(tmp_path, "p.jpg").name == "p-3.jpg"
    assert P.free_name(tmp_path, "q.jpg").name == "q.jpg"


def test_loopback_hosts():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")


# ----------------------------------------------------------------------------- API


def test_api_lists_the_folder(server):
    status, f = request(f"{server}/api/files")
    assert status == 200
    assert [p["path"] for p in f["photos"]] == ["photo.jpg"]  # the symlinks out are not listed
    assert f["photos"][0]["size"] == [1600, 1200]
    assert [r["path"] for r in f["records"]] == ["record.json"]
    assert f["records"][0]["status"] == "not measured"
    assert f["cameras"] == ["camera.json"]


@pytest.mark.parametrize(
    "path, why",
    [
        ("../outside/other.jpg", "'..'"),
        ("/etc/passwd", "absolute"),
        ("link_out.jpg", "symbolic link"),
        ("link_dir/other.jpg", "symbolic link"),
    ],
)
def test_api_refuses_paths_outside_the_folder(server, path, why):
    q = urllib.parse.quote(path)
    for url in (f"{server}/api/photo?path={q}", f"{server}/api/record?path={q}"):
        status, body = request(url)
        assert status == 403 and why in body["error"], body
    status, body = request(
        f"{server}/api/measure",
        {"image": path, "camera": "camera.json", "ends_px": [[1, 1], [500, 1]], "ranges_m": [9, 9]},
    )
    assert status == 403 and why in body["error"], body


def test_api_refuses_a_camera_outside_the_folder(server, app_folder):
    rec = json.loads((app_folder / "record.json").read_text())
    for camera in ("link_dir/secret.json", "../secret.json"):
        status, body = request(f"{server}/api/measure", dict(rec, camera=camera))
        assert status == 403 and "camera" in body["error"], body


def test_api_save_refuses_to_write_outside_the_folder(server, app_folder):
    rec = json.loads((app_folder / "record.json").read_text())
    for path in ("../evil.record.json", "link_dir/evil.record.json"):
        status, body = request(f"{server}/api/save", {"record": rec, "path": path})
        assert status == 403, body
    assert not (app_folder.parent / "evil.record.json").exists()


def _announce_upload(server: str, name: str, n_bytes: int) -> tuple[int, dict]:
    """PUT headers announcing n_bytes, then read the answer before sending a
    body: the server refuses an oversize upload from its Content-Length
    alone. (Sending the whole body races that early answer: the client then
    sees a broken pipe instead of the 413, as one CI run did.)"""
    import http.client
    from urllib.parse import urlsplit

    u = urlsplit(server)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=WARM_TIMEOUT_S)
    try:
        conn.putrequest("PUT", f"/api/upload?name={name}")
        conn.putheader("Content-Length", str(n_bytes))
        conn.endheaders()
        r = conn.getresponse()
        return r.status, json.loads(r.read())
    finally:
        conn.close()


def test_api_upload_checks_type_and_size(server, app_folder):
    url = f"{server}/api/upload?name="
    status, body = request(url + "notes.jpg", b"this is text, not a photo", method="PUT")
    assert status == 415 and "not a photo" in body["error"], body
    status, body = _announce_upload(server, "big.jpg", UPLOAD_LIMIT + 4)
    assert status == 413 and "limit" in body["error"], body
    status, body = request(url + "broken.jpg", b"\xff\xd8\xff\xe0garbage", method="PUT")
    assert status == 415 and "cannot be read" in body["error"], body
    photo = (app_folder / "photo.jpg").read_bytes()
    status, body = request(url + "..%2Fphoto.jpg", photo, method="PUT")
    assert status == 200 and body["path"] == "photo-2.jpg", body  # never replaces a file
    assert (app_folder / "photo-2.jpg").read_bytes() == photo
    (app_folder / "photo-2.jpg").unlink()
    assert not list(app_folder.glob("big*")) and not list(app_folder.glob("notes.jpg"))


def _stream_upload(url: str, name: str, body: bytes, *, length: int | None) -> tuple[int, dict]:
    """PUT `body` in 16 KiB chunks: chunked transfer encoding (no
    Content-Length) when `length` is None, else under a stated Content-Length."""
    import http.client
    from urllib.parse import urlsplit

    u = urlsplit(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=60)
    chunks = [body[i : i + 16384] for i in range(0, len(body), 16384)]
    try:
        if length is None:
            conn.request("PUT", f"/api/upload?name={name}", body=iter(chunks), encode_chunked=True)
        else:
            conn.request(
                "PUT", f"/api/upload?name={name}", body=body[:length],
                headers={"Content-Length": str(length)},
            )  # fmt: skip
        r = conn.getresponse()
        return r.status, json.loads(r.read())
    finally:
        conn.close()


def test_api_upload_over_the_limit_while_streaming(tmp_path):
    """No Content-Length to refuse up front (chunked transfer encoding): the
    upload is counted as it streams and refused with 413 once past the limit;
    nothing of it is left in FOLDER. (A small limit keeps the whole body in
    the socket buffers, so the early answer cannot race the sending.)"""
    import cv2
    import numpy as np

    limit = 64 * 1024
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (300, 300), dtype=np.uint8)  # noise: a PNG over the limit
    big = cv2.imencode(".png", noise)[1].tobytes()
    small = cv2.imencode(".png", noise[:40, :40])[1].tobytes()
    assert len(big) > limit > len(small)
    with serve(create_app(tmp_path, warm_up=False, max_upload_bytes=limit)) as url:
        status, body = _stream_upload(url, "big.png", big, length=None)
        assert status == 413 and "limit" in body["error"], body
        assert list(tmp_path.iterdir()) == []  # no partial file, no temporary file
        # The same route takes a streamed photo under the limit.
        status, body = _stream_upload(url, "small.png", small, length=None)
        assert status == 200 and body == {"path": "small.png", "bytes": len(small)}, body
        assert (tmp_path / "small.png").read_bytes() == small
        # A Content-Length that understates the body: HTTP ends the body at the
        # stated length, so the app sees only that much (here a truncated PNG,
        # refused as unreadable) and stores nothing.
        status, body = _stream_upload(url, "short.png", big, length=1000)
        assert status == 415, body
        assert sorted(p.name for p in tmp_path.iterdir()) == ["small.png"]


def test_api_measure_answers_what_the_cli_prints(warm, server, app_folder):
    rec = json.loads((app_folder / "record.json").read_text())
    status, d = request(f"{server}/api/measure", rec)
    assert status == 200 and d["status"] == "ok", d
    assert comparable(d) == comparable(cli_json(app_folder / "record.json"))


def test_api_measure_a_missing_camera(warm, server, app_folder):
    rec = json.loads((app_folder / "record.json").read_text())
    status, d = request(f"{server}/api/measure", dict(rec, camera="no_such_camera.json"))
    assert status == 200 and d["status"] == "error", d
    assert "no_such_camera.json" in d["message"]
    status, d = request(f"{server}/api/measure", {k: v for k, v in rec.items() if k != "camera"})
    assert d["status"] == "error" and "camera" in d["message"], d


def test_api_measure_a_record_with_a_typo_warns(warm, server, app_folder):
    rec = json.loads((app_folder / "record.json").read_text())
    rec["click_sigma"] = rec.pop("click_sigma_px")
    status, d = request(f"{server}/api/measure", dict(rec, uncertainty="none"))
    assert status == 200 and d["status"] == "ok", d
    assert any("'click_sigma'" in w and "click_sigma_px" in w for w in d["warnings"]), d


def test_api_bad_requests_get_a_message(server):
    status, body = request(f"{server}/api/measure", b"{not json", method="POST")
    assert status == 400 and "JSON" in body["error"]
    status, body = request(f"{server}/api/measure", {"image": "photo.jpg", "uncertainty": "lots"})
    assert status == 400 and "uncertainty" in body["error"]
    status, body = request(f"{server}/api/crop?path=photo.jpg&x=5000&y=0&w=10&h=10")
    assert status == 400 and "outside" in body["error"]
    status, body = request(f"{server}/api/photo?path=notes.txt")
    assert status == 400 and "notes.txt" in body["error"], body


def test_api_refuses_another_host_name(server):
    # A page of another site reaching this port through its own DNS name.
    status, body = request(f"{server}/api/files", headers={"Host": "evil.example:80"})
    assert status == 403 and "127.0.0.1" in body["error"]


def test_token_is_required_when_set(app_folder):
    with serve(create_app(app_folder, token="s3cret", warm_up=False)) as url:
        assert request(f"{url}/api/files")[0] == 401
        assert request(f"{url}/")[0] == 401
        assert request(f"{url}/api/files?token=wrong")[0] == 401
        assert request(f"{url}/api/files?token=s3cret")[0] == 200
        assert request(f"{url}/api/files", headers={"X-Sagjax-Token": "s3cret"})[0] == 200
        assert request(f"{url}/static/app.js")[0] == 200  # the page's own code


def test_cli_app_help_shows_an_example(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["app", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and "  sagjax app survey/" in out and "--no-browser" in out


def test_cli_app_errors_are_one_line(tmp_path, capsys):
    assert cli.main(["app", str(tmp_path / "nope"), "--no-browser"]) == 1
    assert "does not exist" in capsys.readouterr().err
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    port = busy.getsockname()[1]
    try:
        assert cli.main(["app", str(tmp_path), "--no-browser", "--port", str(port)]) == 1
    finally:
        busy.close()
    err = capsys.readouterr().err
    assert "--port" in err and "Traceback" not in err


# ----------------------------------------------------------------------------- several conductors


@pytest.fixture(scope="module")
def three_folder(tmp_path_factory) -> Path:
    """A crew's folder with the three-phase photo of tests/scenes.py (700 x 525,
    phases A, B, C stacked), its camera file and the multi-conductor record
    three.json (camera 1.5 m above level ground, ACSR Hawk)."""
    import cv2
    import numpy as np
    from scenes import CAMERA_HEIGHT_M, three_phase

    gray, rec, _ = three_phase()
    folder = tmp_path_factory.mktemp("three")
    cv2.imwrite(str(folder / "three_phase.png"), np.clip(gray, 0, 255).astype(np.uint8))
    (folder / "camera.json").write_text(json.dumps(rec["camera"]))
    rec = dict(
        rec,
        camera="camera.json",
        ground={"camera_height_m": CAMERA_HEIGHT_M},
        conductor={"name": "ACSR Hawk"},
    )
    (folder / "three.json").write_text(json.dumps(rec, indent=1))
    return folder


@pytest.fixture(scope="module")
def three_server(three_folder):
    """A second app, on the three-phase folder; it warms up for 700 x 525."""
    app = create_app(three_folder, warm_up=True)
    with serve(app) as url:
        _wait_warm(url)
        yield url


def cli_json_lines(record_path: Path) -> list[dict]:
    """`sagjax measure RECORD --json`: one object per line (per conductor)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        cli.main(["measure", str(record_path), "--json", "--no-cache"])
    return [json.loads(line) for line in out.getvalue().splitlines()]


def test_api_measure_every_conductor_of_a_photo(three_server, three_folder, monkeypatch):
    from sagjax import _measure

    rec = json.loads((three_folder / "three.json").read_text())
    calls = []
    real = _measure.read_gray
    monkeypatch.setattr(_measure, "read_gray", lambda *a, **k: calls.append(a) or real(*a, **k))
    status, ds = request(f"{three_server}/api/measure", rec)
    assert status == 200 and isinstance(ds, list), ds
    assert len(calls) == 1  # one decode of the photo for the three conductors
    assert [d["conductor"] for d in ds] == ["A", "B", "C"]
    assert [d["status"] for d in ds] == ["ok", "ok", "ok"], [d["message"] for d in ds]
    assert all(d["clearance_m"] and d["horizontal_tension_n"] for d in ds)
    cli_ds = cli_json_lines(three_folder / "three.json")
    assert [comparable(d) for d in ds] == [comparable(d) for d in cli_ds]

    # Two conductors claiming one wire: both flagged, as the CLI flags them.
    dup = json.loads(json.dumps(rec))
    dup["conductors"][2] = dict(dup["conductors"][1], name="B again")
    status, ds = request(f"{three_server}/api/measure", dict(dup, uncertainty="none"))
    assert status == 200 and [d["status"] for d in ds] == ["ok", "ambiguous", "ambiguous"], ds
    assert all(d["diagnostics"]["choice_reason"] == "same_wire" for d in ds[1:])
    assert "'B again'" in ds[1]["message"]

    # A "conductors" list of one: still one result per conductor, named.
    one = dict(rec, conductors=rec["conductors"][:1], uncertainty="none")
    status, ds = request(f"{three_server}/api/measure", one)
    assert status == 200 and [(d["conductor"], d["status"]) for d in ds] == [("A", "ok")], ds

    # A bad entry: one error object naming it (the CLI's message), no traceback.
    bad = json.loads(json.dumps(rec))
    bad["conductors"][1]["ranges_m"] = [44.0, 44000.0]
    status, ds = request(f"{three_server}/api/measure", bad)
    assert status == 200 and len(ds) == 1 and ds[0]["status"] == "error", ds
    assert ds[0]["message"].startswith("conductors[2] ('B'): 'ranges_m[2]' = 44000 m"), ds


def test_api_save_and_list_a_multi_conductor_record(three_server, three_folder):
    rec = json.loads((three_folder / "three.json").read_text())
    body = {"record": dict(rec, uncertainty="none"), "path": "api.record.json"}
    status, r = request(f"{three_server}/api/save", body)
    assert status == 200, r
    assert [d["conductor"] for d in r["result"]] == ["A", "B", "C"]
    assert r["plot"] == "api.overlay.png" and (three_folder / "api.overlay.png").is_file()
    saved = json.loads((three_folder / "api.record.json").read_text())
    assert saved["conductors"] == rec["conductors"] and "ends_px" not in saved
    result = json.loads((three_folder / "api.result.json").read_text())
    assert [d["status"] for d in result] == ["ok", "ok", "ok"]
    status, f = request(f"{three_server}/api/files")
    entry = next(e for e in f["records"] if e["path"] == "api.record.json")
    assert entry["status"] == "ok"
    assert [(c["conductor"], c["status"]) for c in entry["conductors"]] == [
        ("A", "ok"), ("B", "ok"), ("C", "ok")
    ]  # fmt: skip
    assert any(e["path"] == "three.json" for e in f["records"])  # listed though it has no ends_px
    for name in ("api.record.json", "api.result.json", "api.overlay.png"):
        (three_folder / name).unlink()


# ----------------------------------------------------------------------------- browser


@pytest.fixture(scope="module")
def browser():
    sync_playwright = sync_playwright_or_skip()
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, warm, server):
    pg = browser.new_page(viewport={"width": 1400, "height": 900})
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(server + "/")
    pg.wait_for_selector("body[data-loaded='1'][data-warm='1']", timeout=60_000)
    yield pg
    pg.close()
    assert not errors, errors


def screenshot(pg, name: str) -> None:
    """Pictures for the README when SAGJAX_APP_SCREENSHOTS names a folder
    (`SAGJAX_APP_SCREENSHOTS=docs python -m pytest tests/test_app.py -k browser`),
    as 256-colour PNGs to keep the repository small."""
    out = os.environ.get("SAGJAX_APP_SCREENSHOTS")
    if out:
        from PIL import Image

        # The insets come from crops fetched after the answer: wait for them.
        if pg.evaluate("window.sagjax.state.result !== null"):
            pg.wait_for_selector("body[data-insets]", timeout=30_000)

        png = Image.open(io.BytesIO(pg.screenshot())).convert("RGB")
        png.quantize(256, method=Image.Quantize.MEDIANCUT).save(Path(out) / name, optimize=True)


def click_photo_point(pg, x: float, y: float) -> None:
    """Click photo pixel (x, y) where the page's own transform puts it on screen."""
    c = pg.evaluate(f"window.sagjax.imageToClient({x}, {y})")
    pg.mouse.click(c["x"], c["y"])


def wait_for_answer(pg) -> None:
    pg.wait_for_function(
        "!document.getElementById('measure').disabled && "
        "document.getElementById('status').textContent !== ''",
        timeout=120_000,
    )


def test_browser_click_measure_save_reopen(page, app_folder):
    pg = page
    rec = json.loads((app_folder / "record.json").read_text())
    pg.click("#photos li[data-path='photo.jpg']")
    pg.wait_for_function("window.sagjax.state.preview !== null")
    for x, y in rec["ends_px"]:
        click_photo_point(pg, x, y)
    ends = pg.evaluate("window.sagjax.state.ends")
    # A click lands within a screen pixel of the asked point: < 1.5 photo px at this zoom.
    scale = float(pg.get_attribute("#view", "data-scale"))
    for got, want in zip(ends, rec["ends_px"], strict=True):
        assert abs(got[0] - want[0]) < 1 / scale and abs(got[1] - want[1]) < 1 / scale
    pg.fill("#r1", str(rec["ranges_m"][0]))
    pg.fill("#r2", str(rec["ranges_m"][1]))
    pg.fill("#pitch", str(rec["pitch_deg"]))
    # Clearance and tension (issue 13): camera height, and a mass in kg/m.
    pg.fill("#camera-height", "1.6")
    pg.fill("#conductor-type", "0.5")
    pg.select_option("#camera", "camera.json")
    pg.click("#measure")
    wait_for_answer(pg)
    assert pg.inner_text("#status") == "ok", pg.inner_text("#error")
    page_json = json.loads(pg.text_content("#result-json"))
    sag_text = pg.inner_text("#sag")
    eng = pg.inner_text("#eng").splitlines()
    assert eng[0].startswith("clearance ") and eng[1].startswith("horizontal tension "), eng
    screenshot(pg, "app-measure.png")

    # Save: the record in the README's format, the result JSON and the overlay.
    pg.click("#save")
    pg.wait_for_function("document.getElementById('saved').textContent.startsWith('saved')")
    saved = app_folder / "photo.record.json"
    for name in ("photo.record.json", "photo.result.json", "photo.overlay.png"):
        assert (app_folder / name).is_file(), name
    file_rec = json.loads(saved.read_text())
    assert file_rec["image"] == "photo.jpg" and file_rec["camera"] == "camera.json"
    assert file_rec["ends_px"] == ends
    assert file_rec["ground"] == {"camera_height_m": 1.6}
    assert file_rec["conductor"] == {"mass_kg_per_m": 0.5}
    assert "uncertainty" not in file_rec and "conductors" not in file_rec

    # The CLI on the saved record answers exactly what the page showed.
    cli_d = cli_json(saved)
    assert comparable(page_json) == comparable(cli_d)
    assert comparable(json.loads((app_folder / "photo.result.json").read_text())) == comparable(
        cli_d
    )
    code_out = io.StringIO()
    with contextlib.redirect_stdout(code_out), contextlib.redirect_stderr(io.StringIO()):
        cli.main(["measure", str(saved), "--no-cache"])
    assert sag_text in code_out.getvalue(), (sag_text, code_out.getvalue())
    assert code_out.getvalue().rstrip().endswith("; " + "; ".join(eng)), (eng, code_out.getvalue())

    # Saving again asks before replacing; "no" leaves the files as they were.
    before = saved.read_text()
    pg.once("dialog", lambda d: d.dismiss())
    pg.click("#save")
    pg.wait_for_function("document.getElementById('error').textContent.includes('exist')")
    assert saved.read_text() == before

    # Reopen: a fresh page, the record from the folder view.
    pg.goto(pg.url)
    pg.wait_for_selector("body[data-loaded='1']")
    item = pg.locator("#records li[data-path='photo.record.json']")
    assert "ok" in item.inner_text()
    item.click()
    pg.wait_for_selector("body[data-record='photo.record.json']")
    assert pg.evaluate("window.sagjax.state.ends") == ends
    assert float(pg.input_value("#r1")) == rec["ranges_m"][0]
    assert float(pg.input_value("#r2")) == rec["ranges_m"][1]
    assert float(pg.input_value("#pitch")) == rec["pitch_deg"]
    assert pg.input_value("#camera") == "camera.json"
    assert float(pg.input_value("#camera-height")) == 1.6
    assert pg.input_value("#conductor-type") == "0.5"
    assert pg.inner_text("#sag") == sag_text  # the saved result, shown again
    assert pg.inner_text("#eng").splitlines() == eng
    screenshot(pg, "app-reopen.png")


def test_browser_shows_a_typo_warning_and_a_refusal(page, app_folder):
    pg = page
    rec = json.loads((app_folder / "record.json").read_text())
    rec["range_sigma"] = rec.pop("range_sigma_m")
    # End 2 clicked well off the attachment, into the sky: the curve cannot follow a wire.
    rec["ends_px"][1] = [rec["ends_px"][1][0] - 40, rec["ends_px"][1][1] - 160]
    (app_folder / "typo.json").write_text(json.dumps(rec))
    pg.evaluate("window.sagjax.openRecord('typo.json')")
    pg.wait_for_selector("body[data-record='typo.json']")
    pg.click("#measure")
    wait_for_answer(pg)
    assert pg.inner_text("#status") != "ok"
    assert "did you mean 'range_sigma_m'" in pg.inner_text("#warnings")
    assert pg.inner_text("#sag") == ""  # a refusal has no number
    assert pg.inner_text("#message")
    screenshot(pg, "app-refusal.png")


def test_browser_shows_bad_input_as_a_message(page):
    pg = page
    pg.click("#photos li[data-path='photo.jpg']")
    pg.wait_for_function("window.sagjax.state.preview !== null")
    pg.click("#measure")
    assert "click both attachment points" in pg.inner_text("#error")
    click_photo_point(pg, 100, 500)
    click_photo_point(pg, 1400, 500)
    pg.fill("#r1", "35170")  # millimetres typed as metres
    pg.fill("#r2", "40")
    pg.select_option("#camera", "camera.json")
    pg.click("#measure")
    wait_for_answer(pg)
    assert pg.inner_text("#status") == "error"
    assert "plausible range" in pg.inner_text("#message")


def test_api_calibrates_a_camera_from_the_folder(tmp_path):
    import cv2
    import numpy as np

    from sagjax._chessboard import random_board_poses, render_chessboard

    camera = {"fx": 560.0, "fy": 560.0, "cx": 321.0, "cy": 239.0, "width": 640, "height": 480,
              "dist": [-0.05, 0.01, 0.0, 0.0, 0.0]}  # fmt: skip
    rng = np.random.default_rng(7)
    names = []
    for i, (rvec, tvec) in enumerate(random_board_poses(8, rng, camera)):
        names.append(f"board{i}.png")
        cv2.imwrite(str(tmp_path / names[-1]), render_chessboard(camera, rvec, tvec, rng=rng))
    (tmp_path / "camera.json").write_text("{}")  # a user's file: must not be replaced
    with serve(create_app(tmp_path, warm_up=False)) as url:
        status, body = request(f"{url}/api/calibrate", {"images": names[:2]})
        assert status == 400 and "at least 3" in body["error"]
        status, body = request(f"{url}/api/calibrate", {"images": ["../x.png", *names]})
        assert status == 403
        status, body = request(
            f"{url}/api/calibrate", {"images": names, "board": "10x7", "square_mm": 21}
        )
        assert status == 200, body
        assert body["camera"] == "camera-2.json" and "fx =" in body["summary"]
        assert (tmp_path / "camera.json").read_text() == "{}"
        cam = json.loads((tmp_path / "camera-2.json").read_text())
        assert abs(cam["fx"] - camera["fx"]) < 0.02 * camera["fx"]
        status, f = request(f"{url}/api/files")
        assert "camera-2.json" in f["cameras"]


def test_browser_zoom_loads_full_resolution_and_a_marker_drags(page):
    pg = page
    pg.click("#photos li[data-path='photo.jpg']")
    pg.wait_for_function("window.sagjax.state.preview !== null")
    click_photo_point(pg, 400.0, 600.0)
    before = pg.evaluate("window.sagjax.state.ends[0]")
    # Wheel-zoom at the marker: the photo point under the cursor stays put.
    # (Wheel events carry whole client pixels: aim at one.)
    c = pg.evaluate("window.sagjax.imageToClient(400.0, 600.0)")
    c = {"x": round(c["x"]), "y": round(c["y"])}
    aim = pg.evaluate(f"window.sagjax.clientToImage({c['x']}, {c['y']})")
    pg.mouse.move(c["x"], c["y"])
    for _ in range(5):
        pg.mouse.wheel(0, -200)  # 1.2 ** 2 per notch
    scale = pg.evaluate("window.sagjax.state.view.s")
    assert scale > 2.0  # past the preview's resolution (1600 px photo shown ~800 px wide)
    under = pg.evaluate(f"window.sagjax.clientToImage({c['x']}, {c['y']})")
    assert under == pytest.approx(aim, abs=1e-6)
    pg.wait_for_function("window.sagjax.state.crop !== null")  # full-resolution pixels
    crop = pg.evaluate("window.sagjax.state.crop")
    assert crop["res"] == pytest.approx(1.0)  # 1:1 photo pixels: the photo is small
    # Drag the marker 3 photo px right: the end follows with sub-pixel precision.
    pg.mouse.move(c["x"], c["y"])
    pg.mouse.down()
    pg.mouse.move(c["x"] + 3 * scale, c["y"], steps=4)
    pg.mouse.up()
    after = pg.evaluate("window.sagjax.state.ends[0]")
    assert abs(before[0] - 400.0) < 1.5 and abs(before[1] - 600.0) < 1.5  # the click, at fit zoom
    assert after[0] == pytest.approx(aim["x"] + 3.0, abs=1 / scale + 1e-6)
    assert after[1] == pytest.approx(aim["y"], abs=1 / scale + 1e-6)
    assert float(pg.input_value("#x1")) == pytest.approx(after[0], abs=0.005)
    assert pg.evaluate("window.sagjax.state.ends[1]") is None  # a drag is not a click


def test_browser_rails_match_the_saved_overlays(page):
    """Zoomed in, the page draws the curve as two rails either side of the
    wire, at the gap and on the sides the saved overlay's insets use
    (`sagjax.plot.inset_rails_px`)."""
    import types

    import numpy as np

    from sagjax import plot

    x = np.linspace(0.0, 400.0, 201)
    curve = np.stack([x, 100.0 + 2e-4 * (x - 200.0) ** 2], axis=1)
    for diag in ({"lsf_std_px": 1.2}, {"lsf_std_px": 0.3}, {}):
        d = {"curve_px": curve.tolist(), "diagnostics": diag}
        gap = pg_gap = page.evaluate("d => window.sagjax.railGapPx(d)", d)
        js = np.asarray(
            page.evaluate("([c, g]) => window.sagjax.rails(c, g)", [d["curve_px"], gap])
        )
        py = plot.inset_rails_px(curve, types.SimpleNamespace(diagnostics=diag))
        assert pg_gap == pytest.approx(max(plot.INSET_RAIL_MIN_PX, 2.5 * diag.get("lsf_std_px", 0)))
        # Same sides, same places, away from the polyline's ends (where the
        # two difference schemes differ by a fraction of a pixel).
        np.testing.assert_allclose(js[:, 5:-5], np.asarray(py)[:, 5:-5], atol=0.01)


# ----------------------------------------------------------------------------- shutdown


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_during_the_warm_up_exits_cleanly(tmp_path, presses):
    """`sagjax app` interrupted (SIGINT, as Ctrl-C sends) while its start-up
    compilation runs: a clean exit, no "Aborted" from a warm-up thread still
    inside XLA when the interpreter exits (SIGABRT, "terminate called ...",
    before the fix). One Ctrl-C waits for the compilation under way and exits
    0; a second one quits at once with 130."""
    import re
    import signal
    import subprocess
    import sys

    import cv2
    import numpy as np

    # Any 640 x 480 photo: the warm-up then compiles on the demo scene resized to it.
    cv2.imwrite(str(tmp_path / "p.png"), np.full((480, 640), 200, np.uint8))
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1")
    # The app must get Ctrl-C as a terminal gives it. A test run started in
    # the background (`pytest &`, nohup) has SIGINT ignored, the child inherits
    # that, Python then installs no KeyboardInterrupt handler, and uvicorn
    # restores "ignored" after the first press: the second did nothing (exit
    # 0, seen in a fresh-clone CI run started with nohup). A handled signal is
    # reset to the default in the child, so handle it here while it starts.
    old_sigint = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sagjax.cli",
                "app",
                str(tmp_path),
                "--no-browser",
                "--port",
                "0",
                "--no-cache",
            ],  # fmt: skip
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
    finally:
        signal.signal(signal.SIGINT, old_sigint)
    err_lines = []
    try:
        line = proc.stdout.readline()
        m = re.search(r"at (http://127\.0\.0\.1:\d+)/", line)
        assert m, line
        deadline = time.time() + 120
        while True:  # until the warm-up thread is compiling
            status, st = request(f"{m.group(1)}/api/status")
            assert status == 200 and not st["warm"], st  # a compile takes far longer than this
            if st["warm_up"]["note"] == "compiling":
                break
            assert time.time() < deadline, st
            time.sleep(0.1)
        # Inside XLA's compilation by now (6 and 15 s aborted the unfixed app;
        # the whole compile takes 25-55 s on 2 busy cores).
        time.sleep(6.0)
        status, st = request(f"{m.group(1)}/api/status")
        assert status == 200 and not st["warm"], st  # else this test tests nothing
        proc.send_signal(signal.SIGINT)
        if presses == 2:
            while "stopping once" not in (err_lines or [""])[-1]:
                err_lines.append(proc.stderr.readline())
                assert err_lines[-1], err_lines  # EOF before the app said it waits
            proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=WARM_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    err = "".join(err_lines) + err
    assert proc.returncode == (0 if presses == 1 else 130), (proc.returncode, err)
    for bad in ("Aborted", "terminate called", "Traceback", "Fatal Python error", "FATAL"):
        assert bad not in err, err


@pytest.fixture
def three_page(browser, three_server):
    pg = browser.new_page(viewport={"width": 1400, "height": 900})
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(three_server + "/")
    pg.wait_for_selector("body[data-loaded='1'][data-warm='1']", timeout=60_000)
    yield pg
    pg.close()
    assert not errors, errors


def test_browser_every_conductor_of_a_photo(three_page, three_folder):
    """Three phases on one photo: add the conductors, name them, click each
    one's ends (remove and drag a marker on the way), enter each one's
    ranges, measure: one result block per conductor, with the CLI's sag,
    clearance and tension on the saved record; reopen restores every click."""
    pg = three_page
    rec = json.loads((three_folder / "three.json").read_text())
    entries = rec["conductors"]
    pg.click("#photos li[data-path='three_phase.png']")
    pg.wait_for_function("window.sagjax.state.preview !== null")
    for k, e in enumerate(entries):
        if k:
            pg.click("#add-conductor")
        pg.fill(f"#conductors .cond[data-index='{k}'] input.name", e["name"])
        for x, y in e["ends_px"]:
            click_photo_point(pg, x, y)
        pg.fill("#r1", str(e["ranges_m"][0]))
        pg.fill("#r2", str(e["ranges_m"][1]))
    scale = float(pg.get_attribute("#view", "data-scale"))
    state = pg.evaluate("window.sagjax.state.conductors")
    assert [c["name"] for c in state] == ["A", "B", "C"]
    for c, e in zip(state, entries, strict=True):
        for got, want in zip(c["ends"], e["ends_px"], strict=True):
            assert abs(got[0] - want[0]) < 1 / scale and abs(got[1] - want[1]) < 1 / scale
        assert [float(r) for r in c["r"]] == e["ranges_m"]

    # Right-click B's end 1: removed (B is selected); a click places it again.
    b1 = state[1]["ends"][0]
    c = pg.evaluate(f"window.sagjax.imageToClient({b1[0]}, {b1[1]})")
    pg.mouse.click(c["x"], c["y"], button="right")
    assert pg.evaluate("window.sagjax.state.active") == 1
    assert pg.evaluate("window.sagjax.state.conductors[1].ends[0]") is None
    pg.click("#measure")
    assert "click both attachment points of B" in pg.inner_text("#error")
    click_photo_point(pg, *entries[1]["ends_px"][0])
    # Drag A's end 2 away by 4 photo px and back: A is selected, B's and C's
    # markers stay where they were.
    a2 = pg.evaluate("window.sagjax.state.conductors[0].ends[1]")
    c = pg.evaluate(f"window.sagjax.imageToClient({a2[0]}, {a2[1]})")
    pg.mouse.move(c["x"], c["y"])
    pg.mouse.down()
    pg.mouse.move(c["x"] + 4 * scale, c["y"], steps=3)
    moved = pg.evaluate("window.sagjax.state.conductors[0].ends[1]")
    assert pg.evaluate("window.sagjax.state.active") == 0
    assert moved[0] == pytest.approx(a2[0] + 4, abs=1 / scale + 1e-6)
    pg.mouse.move(c["x"], c["y"], steps=3)
    pg.mouse.up()
    state = pg.evaluate("window.sagjax.state.conductors")
    assert state[0]["ends"][1] == pytest.approx(a2, abs=1 / scale + 1e-6)
    ends = [c["ends"] for c in state]

    pg.fill("#roll", str(rec["roll_deg"]))
    pg.fill("#pitch", str(rec["pitch_deg"]))
    pg.fill("#camera-height", str(rec["ground"]["camera_height_m"]))
    pg.fill("#conductor-type", rec["conductor"]["name"])
    pg.select_option("#camera", "camera.json")
    pg.click("#measure")
    wait_for_answer(pg)
    assert pg.inner_text("#status") == "3 conductors, 3 ok", pg.inner_text("#error")
    blocks = pg.locator("#conductor-results .cond-result")
    assert blocks.count() == 3
    page_json = json.loads(pg.text_content("#result-json"))
    shown = {}
    for e in entries:
        b = pg.locator(f"#conductor-results .cond-result[data-conductor='{e['name']}']")
        assert b.locator(".status").inner_text() == "ok"
        shown[e["name"]] = (
            float(b.locator(".sag").get_attribute("data-sag-m")),
            b.locator(".sag").inner_text(),
            b.locator(".eng").inner_text().splitlines(),
        )
        assert "clearance" in shown[e["name"]][2][0] and "tension" in shown[e["name"]][2][1]
    pg.locator("#conductor-results").scroll_into_view_if_needed()  # the blocks, for the picture
    screenshot(pg, "app-conductors.png")

    # Save: the README's multi-conductor record, the result list, one overlay.
    pg.click("#save")
    pg.wait_for_function("document.getElementById('saved').textContent.startsWith('saved')")
    saved = three_folder / "three_phase.record.json"
    assert (three_folder / "three_phase.overlay.png").is_file()
    file_rec = json.loads(saved.read_text())
    assert "ends_px" not in file_rec and "ranges_m" not in file_rec
    assert [e["name"] for e in file_rec["conductors"]] == ["A", "B", "C"]
    assert [e["ends_px"] for e in file_rec["conductors"]] == ends
    assert [e["ranges_m"] for e in file_rec["conductors"]] == [e["ranges_m"] for e in entries]
    assert file_rec["ground"] == {"camera_height_m": rec["ground"]["camera_height_m"]}
    assert file_rec["conductor"] == {"name": "ACSR Hawk"}

    # The CLI on the saved record: each sag the page showed, and its lines.
    cli_ds = cli_json_lines(saved)
    assert [d["conductor"] for d in cli_ds] == ["A", "B", "C"]
    assert [comparable(d) for d in page_json] == [comparable(d) for d in cli_ds]
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        cli.main(["measure", str(saved), "--no-cache"])
    lines = out.getvalue().splitlines()
    for d, line in zip(cli_ds, lines, strict=True):
        sag_m, sag_text, eng = shown[d["conductor"]]
        assert sag_m == d["sag_m"]
        assert line.startswith(f"{saved} [{d['conductor']}]: {sag_text}"), (line, sag_text)
        assert line.endswith("; " + "; ".join(eng)), (line, eng)

    # Reopen in a fresh page: the folder view lists each conductor's status,
    # and the record restores every conductor's clicks and inputs.
    pg.goto(pg.url)
    pg.wait_for_selector("body[data-loaded='1']")
    item = pg.locator("#records li[data-path='three_phase.record.json']")
    for name in "ABC":
        assert (
            item.locator(f".badge[data-conductor='{name}']").inner_text().startswith(f"{name} ok ")
        )
    item.click()
    pg.wait_for_selector("body[data-record='three_phase.record.json']")
    state = pg.evaluate("window.sagjax.state.conductors")
    assert [c["name"] for c in state] == ["A", "B", "C"]
    assert [c["ends"] for c in state] == ends
    for k, e in enumerate(entries):
        pg.click(f"#conductors .cond[data-index='{k}'] .swatch")
        assert [float(pg.input_value("#r1")), float(pg.input_value("#r2"))] == e["ranges_m"]
        assert float(pg.input_value("#x1")) == pytest.approx(ends[k][0][0], abs=0.005)
    assert float(pg.input_value("#camera-height")) == rec["ground"]["camera_height_m"]
    assert pg.input_value("#conductor-type") == "ACSR Hawk"
    for name, (_, sag_text, _) in shown.items():
        b = pg.locator(f"#conductor-results .cond-result[data-conductor='{name}']")
        assert b.locator(".sag").inner_text() == sag_text  # the saved results, shown again


def test_browser_keeps_each_conductors_own_fields_and_names_a_bad_entry(three_page, three_folder):
    """A record's per-conductor fields (its own click sigma, a misspelt field)
    survive opening and sending; a conductor without ranges is refused with
    the CLI's message naming that entry, in the page, not as a stack trace."""
    pg = three_page
    rec = json.loads((three_folder / "three.json").read_text())
    rec["conductors"][1]["click_sigma_px"] = 1.5
    rec["conductors"][1]["colour"] = "blue"  # not a field: its warning must show
    (three_folder / "extra.json").write_text(json.dumps(rec))
    pg.evaluate("window.sagjax.openRecord('extra.json')")
    pg.wait_for_selector("body[data-record='extra.json']")
    sent = pg.evaluate("window.sagjax.recordFromPage()")
    assert sent["conductors"] == rec["conductors"]
    assert sent["ground"] == rec["ground"] and sent["conductor"] == rec["conductor"]
    pg.select_option("#uncertainty", "none")
    pg.click("#measure")
    wait_for_answer(pg)
    assert pg.inner_text("#status") == "3 conductors, 3 ok", pg.inner_text("#error")
    warnings = pg.inner_text("#conductor-results .cond-result[data-conductor='B'] ul")
    assert "conductors[2] 'colour': unknown field" in warnings, warnings
    # Conductor C's ranges cleared: an error that names conductors[3] ('C').
    pg.click("#conductors .cond[data-index='2'] .swatch")
    pg.fill("#r1", "")
    pg.fill("#r2", "")
    pg.click("#measure")
    wait_for_answer(pg)
    assert pg.inner_text("#status") == "error", pg.inner_text("#error")
    (block,) = pg.locator("#conductor-results .cond-result").all()
    assert "conductors[3] ('C')" in block.locator(".message").inner_text()
    assert "Traceback" not in block.inner_text()
    (three_folder / "extra.json").unlink()
