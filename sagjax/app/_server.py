"""The app's ASGI server (FastAPI): the page, and the JSON API it uses.

A thin layer over the library, like the command line: `POST /api/measure`
answers with `sagjax.cli.measure_to_dict`, the very function behind
`sagjax measure --json` (a record with several "conductors": with
`sagjax.cli.measure_photo_to_dicts`, a list with one object per conductor);
Save writes through the same functions (record, result JSON, overlay PNG);
calibration is `sagjax.calibrate`.

Safety (see README, "The app"): every path from the page is relative to
FOLDER and checked by `sagjax.app._paths.inside` (no absolute paths, no
`..`, no symlink leaving FOLDER); uploads are checked for size and type and
never replace a file; a token guards every request when the server listens
beyond the loopback interface; errors are one JSON message, never a
traceback.
"""

from __future__ import annotations

import collections
import io
import json
import logging
import os
import secrets
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from . import _paths as P

__all__ = ["create_app", "finish_warm_up", "AppState", "MAX_UPLOAD_BYTES", "PREVIEW_MAX_PX"]

log = logging.getLogger("sagjax.app")

STATIC = Path(__file__).parent / "static"
# A 100 MP JPEG is ~40 MB; anything bigger is not a phone photo.
MAX_UPLOAD_BYTES = 100 * 1024 * 1024
# The page draws this preview and fetches full-resolution crops when zoomed in.
PREVIEW_MAX_PX = 2048
MAX_CROP_OUT_PX = 2048
# At most this many distinct photo sizes are compiled at start-up.
WARM_SIZES = 2
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")
UNCERTAINTY = ("none", "linear", "mcmc")
RECORD_FIELDS_WITH_PATHS = ("image", "camera")

# File magic numbers of the photo types the app accepts as uploads.
_MAGIC = {
    b"\xff\xd8\xff": ".jpg",
    b"\x89PNG\r\n\x1a\n": ".png",
    b"II*\x00": ".tif",
    b"MM\x00*": ".tif",
    b"BM": ".bmp",
}


class ApiError(Exception):
    """A request the app refuses: HTTP `status` and a message for the page."""

    def __init__(self, message: str, status: int = 400, **extra):
        super().__init__(message)
        self.status = status
        self.extra = extra


class AppState:
    """What the running app holds: its folder, the warm-up state, a lock that
    runs one measurement at a time (the estimator already uses every core),
    and a small cache of decoded photos (a 25 MP decode takes ~1 s)."""

    def __init__(self, folder: Path, token: str | None):
        self.root = Path(folder).resolve()
        self.token = token
        self.measure_lock = threading.Lock()
        self.warm = threading.Event()
        # Set at shutdown: the warm-up compiles no further photo size. The
        # compilation under way cannot be interrupted, and the process must
        # not exit while it runs (XLA aborts the interpreter: "terminate
        # called ..."), so whoever ends the process joins `warm_thread`
        # first (`finish_warm_up`).
        self.stopping = threading.Event()
        self.warm_thread: threading.Thread | None = None
        self.warm_info: dict[str, Any] = {"sizes": [], "seconds": None, "note": "starting"}
        self._photos: collections.OrderedDict[tuple, np.ndarray] = collections.OrderedDict()
        self._photos_lock = threading.Lock()
        self._decode_lock = threading.Lock()
        self.started = time.time()

    # -- photos ---------------------------------------------------------
    def photo_bgr(self, path: Path) -> np.ndarray:
        """The photo in the displayed pixel grid (EXIF orientation applied, as
        the records' clicks are), BGR uint8; the last 2 are kept."""
        st = path.stat()
        key = (str(path), st.st_mtime_ns, st.st_size)
        with self._photos_lock:
            if key in self._photos:
                self._photos.move_to_end(key)
                return self._photos[key]
        with self._decode_lock:  # the preview and the first crops ask at once: decode once
            with self._photos_lock:
                if key in self._photos:
                    return self._photos[key]
            return self._decode(path, key)

    def _decode(self, path: Path, key: tuple) -> np.ndarray:
        from .._imageio import read_color

        img = read_color(path, pixel_grid="displayed")
        if img.dtype != np.uint8:  # 16-bit PNG/TIFF: shown scaled to 8 bits
            img = (img.astype(np.float64) * (255.0 / max(float(img.max()), 1.0))).astype(np.uint8)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        with self._photos_lock:
            self._photos[key] = img
            while len(self._photos) > 2:
                self._photos.popitem(last=False)
        return img


# ----------------------------------------------------------------------------- helpers


def _jpeg(img_bgr: np.ndarray, quality: int = 90) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", img_bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ApiError("could not encode the picture", 500)
    return buf.tobytes()


def _resize_to(img: np.ndarray, max_px: int) -> np.ndarray:
    import cv2

    h, w = img.shape[:2]
    f = min(1.0, max_px / max(h, w))
    if f >= 1.0:
        return img
    size = (max(1, round(w * f)), max(1, round(h * f)))
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def _read_json(path: Path) -> Any:
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def _displayed_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of a photo as a viewer shows it, from its header only."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            w, h = im.size
            orientation = im.getexif().get(0x0112, 1)
    except Exception:  # not an image Pillow reads: listed without a size
        return None
    return (h, w) if orientation in (5, 6, 7, 8) else (w, h)


def _is_record(d: Any) -> bool:
    return isinstance(d, dict) and "image" in d and ("ends_px" in d or "conductors" in d)


def _is_multi(rec: dict) -> bool:
    """A record listing several conductors of its photo ("conductors"): measured
    photo-wise, answered with one result per conductor."""
    return "conductors" in rec


def _is_camera(d: Any) -> bool:
    return isinstance(d, dict) and (
        {"fx", "fy", "width", "height"} <= d.keys() or "camera_matrix" in d
    )


def record_base(record_path: Path) -> Path:
    """`sub/photo.record.json` -> `sub/photo`: the stem its result and overlay share."""
    name = record_path.name
    for suffix in (".record.json", ".json"):
        if name.endswith(suffix):
            return record_path.with_name(name[: -len(suffix)])
    return record_path.with_name(record_path.stem)


def outputs_for(record_path: Path) -> dict[str, Path]:
    """The files Save writes for a record: itself, its result JSON, its
    overlay PNG and the overlay's companions (as `sagjax measure --plot`)."""
    base = record_base(record_path)
    overlay = base.with_name(base.name + ".overlay.png")
    return {
        "record": record_path,
        "result": base.with_name(base.name + ".result.json"),
        "plot": overlay,
        "plot_profile": overlay.with_name(overlay.stem + "_profile.png"),
        "plot_budget": overlay.with_name(overlay.stem + "_budget.png"),
        "plot_posterior": overlay.with_name(overlay.stem + "_posterior.png"),
        "plot_corner": overlay.with_name(overlay.stem + "_corner.png"),
    }


# ----------------------------------------------------------------------------- the app


def create_app(
    folder: str | os.PathLike,
    *,
    token: str | None = None,
    warm_up: bool = True,
    max_upload_bytes: int = MAX_UPLOAD_BYTES,
):
    """The FastAPI application serving FOLDER.

    **Arguments:**
    - `folder`: the photos, records and camera files; nothing outside it is
      read or written.
    - `token`: when given, every request must carry it (`?token=` or the
      `X-Sagjax-Token` header); the CLI sets one when listening beyond the
      loopback interface.
    - `warm_up`: compile the estimator at start-up (in a background thread)
      for the photo sizes in FOLDER, so that the first Measure is fast. Its
      compilation cannot be interrupted: before the process exits, call
      `finish_warm_up(app.state.sagjax)` (the CLI does), or XLA aborts it.
    """
    from .._engineering import CONDUCTORS

    root = Path(folder).resolve()
    if not root.is_dir():
        raise FileNotFoundError(f"folder '{folder}' does not exist or is not a folder")
    state = AppState(root, token)

    def _lifespan_factory():
        import contextlib

        @contextlib.asynccontextmanager
        async def lifespan(app):
            if warm_up:
                state.warm_thread = threading.Thread(
                    target=_warm_up, args=(state,), name="sagjax-warm-up", daemon=True
                )
                state.warm_thread.start()
            else:
                state.warm_info["note"] = "warm-up off"
                state.warm.set()
            yield
            state.stopping.set()

        return lifespan

    app = FastAPI(title="sagjax", docs_url=None, redoc_url=None, lifespan=_lifespan_factory())
    app.state.sagjax = state

    # -- errors: one JSON message, never a traceback -----------------------
    @app.exception_handler(ApiError)
    async def _api_error(request, exc: ApiError):
        return JSONResponse({"error": str(exc), **exc.extra}, status_code=exc.status)

    @app.exception_handler(P.PathError)
    async def _path_error(request, exc: P.PathError):
        return JSONResponse({"error": str(exc)}, status_code=403)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request, exc: RequestValidationError):
        what = "; ".join(
            f"{'.'.join(str(x) for x in e.get('loc', ()))}: {e.get('msg')}" for e in exc.errors()
        )
        return JSONResponse({"error": f"bad request ({what})"}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request, exc: StarletteHTTPException):
        return JSONResponse({"error": str(exc.detail)}, status_code=exc.status_code)

    @app.exception_handler(Exception)
    async def _internal(request, exc: Exception):
        log.exception("internal error")
        return JSONResponse(
            {
                "error": f"internal error ({type(exc).__name__}: {exc}); this is a bug in "
                "sagjax, please report it"
            },
            status_code=500,
        )

    # -- token and host checks ---------------------------------------------
    @app.middleware("http")
    async def _guard(request: Request, call_next):
        if request.url.path.startswith("/static/"):
            return await call_next(request)
        if state.token is not None:
            given = request.headers.get("x-sagjax-token") or request.query_params.get("token")
            if not given or not secrets.compare_digest(given, state.token):
                return JSONResponse(
                    {
                        "error": "this app needs its token: open the address that "
                        "`sagjax app` printed at start (it ends in ?token=...)"
                    },
                    status_code=401,
                )
        else:
            # Loopback only: refuse pages of other sites that reach this port
            # through a DNS name of theirs (DNS rebinding).
            host = (request.headers.get("host") or "").rsplit(":", 1)[0]
            if host and host not in LOOPBACK_HOSTS:
                return JSONResponse(
                    {"error": f"host '{host}' refused: this app answers on 127.0.0.1 only"},
                    status_code=403,
                )
        return await call_next(request)

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    # -- the page ------------------------------------------------------------
    @app.get("/")
    def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/status")
    def status():
        return {
            "folder": str(root),
            "warm": state.warm.is_set(),
            "warm_up": state.warm_info,
            "uptime_s": time.time() - state.started,
            "conductor_types": list(CONDUCTORS),  # the built-in table, for the page's choice
        }

    @app.get("/api/files")
    def files():
        return _list_folder(root)

    @app.get("/api/photo")
    def photo(path: str, max_px: int = PREVIEW_MAX_PX):
        real = P.inside(root, path, what="photo")
        img = _photo(state, real)
        h, w = img.shape[:2]
        body = _jpeg(_resize_to(img, max(64, min(max_px, PREVIEW_MAX_PX))))
        return Response(
            body,
            media_type="image/jpeg",
            headers={"X-Image-Width": str(w), "X-Image-Height": str(h)},
        )

    @app.get("/api/crop")
    def crop(path: str, x: int, y: int, w: int, h: int, max_px: int = MAX_CROP_OUT_PX):
        """Full-resolution pixels [x, x+w) x [y, y+h) (clipped to the photo),
        scaled down to at most `max_px` on the longer side."""
        real = P.inside(root, path, what="photo")
        img = _photo(state, real)
        H, W = img.shape[:2]
        x0, y0 = max(0, x), max(0, y)
        x1, y1 = min(W, x + max(1, w)), min(H, y + max(1, h))
        if x1 <= x0 or y1 <= y0:
            raise ApiError(f"crop {x},{y} {w}x{h} lies outside the {W} x {H} photo")
        part = _resize_to(img[y0:y1, x0:x1], max(16, min(max_px, MAX_CROP_OUT_PX)))
        return Response(
            _jpeg(part, 92),
            media_type="image/jpeg",
            headers={
                "X-Crop": f"{x0},{y0},{x1 - x0},{y1 - y0}",
                "Cache-Control": "no-store",
            },
        )

    @app.get("/api/record")
    def open_record(path: str):
        real = P.inside(root, path, what="record")
        try:
            raw = _read_json(real)
        except (ValueError, UnicodeDecodeError) as e:
            raise ApiError(f"record '{path}' is not valid JSON ({e})") from None
        if not isinstance(raw, dict):
            raise ApiError(f"record '{path}' must hold a JSON object, as the README describes")
        rec = _record_to_folder_paths(root, real.parent, raw)
        result = None
        result_path = outputs_for(real)["result"]
        if result_path.is_file():
            try:
                result = _read_json(result_path)
            except (ValueError, UnicodeDecodeError):
                result = None
        return {"path": P.relative(root, real), "record": rec, "result": result}

    @app.post("/api/measure")
    async def api_measure(request: Request):
        body = await _json_body(request)
        return await _in_thread(_measure, state, body, None)

    @app.post("/api/save")
    async def api_save(request: Request):
        body = await _json_body(request)
        if not isinstance(body, dict) or not isinstance(body.get("record"), dict):
            raise ApiError('save needs {"record": {...}, "path": "name.record.json"}')
        return await _in_thread(_save, state, body)

    @app.put("/api/upload")
    async def api_upload(request: Request, name: str):
        fname = P.safe_file_name(name, what="upload name")
        size = request.headers.get("content-length")
        if size is not None and size.isdigit() and int(size) > max_upload_bytes:
            raise ApiError(_too_big(int(size), max_upload_bytes), 413)
        chunks, total = [], 0
        async for chunk in request.stream():
            total += len(chunk)
            if total > max_upload_bytes:
                raise ApiError(_too_big(total, max_upload_bytes), 413)
            chunks.append(chunk)
        data = b"".join(chunks)
        return _store_upload(root, fname, data)

    @app.post("/api/calibrate")
    async def api_calibrate(request: Request):
        body = await _json_body(request)
        return await _in_thread(_calibrate, root, body)

    return app


async def _json_body(request) -> Any:
    try:
        return json.loads(await request.body())
    except (ValueError, UnicodeDecodeError) as e:
        raise ApiError(f"the request body must be JSON ({e})") from None


async def _in_thread(fn, *args):
    from starlette.concurrency import run_in_threadpool

    return await run_in_threadpool(fn, *args)


def _too_big(n: int, limit: int) -> str:
    return (
        f"upload of {n / 2**20:.1f} MiB refused: the limit is {limit / 2**20:.0f} MiB; "
        "a phone photo is a few MiB (send the original JPEG, not a raw or a video)"
    )


def _photo(state: AppState, real: Path) -> np.ndarray:
    from .._imageio import ImageError

    try:
        return state.photo_bgr(real)
    except ImageError as e:
        raise ApiError(str(e)) from None


# ----------------------------------------------------------------------------- folder view


def _list_folder(root: Path, max_files: int = 2000) -> dict[str, Any]:
    """Photos, records (with their saved status) and camera files in FOLDER
    and its sub-folders (symlinks leaving FOLDER are skipped)."""
    photos, records, cameras = [], [], []
    n = 0
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for fn in sorted(filenames):
            n += 1
            if n > max_files or fn.startswith("."):
                continue
            p = Path(dirpath) / fn
            try:
                real = P.inside(root, P.relative(root, p))
            except P.PathError:
                continue
            rel = P.relative(root, p)
            low = fn.lower()
            if low.endswith(P.IMAGE_SUFFIXES) and ".overlay" not in low:
                size = _displayed_size(real)
                photos.append({"path": rel, "size": list(size) if size else None})
            elif low.endswith((".yml", ".yaml", ".xml")):
                cameras.append(rel)
            elif low.endswith(".json") and not low.endswith((".result.json", ".truth.json")):
                try:
                    d = _read_json(real) if real.stat().st_size < 2_000_000 else None
                except (OSError, ValueError, UnicodeDecodeError):
                    continue
                if _is_camera(d):
                    cameras.append(rel)
                elif _is_record(d):
                    records.append(_record_entry(root, real, d))
    return {"folder": str(root), "photos": photos, "records": records, "cameras": cameras}


def _record_entry(root: Path, real: Path, d: dict) -> dict[str, Any]:
    entry: dict[str, Any] = {"path": P.relative(root, real), "status": "not measured"}
    image = d.get("image")
    if isinstance(image, str):
        entry["image"] = P.relative(root, (real.parent / image).resolve())
    res = outputs_for(real)["result"]
    if res.is_file():
        try:
            r = _read_json(res)
            if isinstance(r, list):  # one result per conductor
                entry["conductors"] = [
                    {k: c.get(k) for k in ("conductor", "status", "sag_m", "message")} for c in r
                ]
                bad = [c["status"] for c in entry["conductors"] if c["status"] != "ok"]
                entry["status"] = bad[0] if bad else "ok"
                return entry
            entry.update(
                status=r.get("status"),
                sag_m=r.get("sag_m"),
                interval_95_m=r.get("interval_95_m"),
                message=r.get("message"),
            )
        except (OSError, ValueError, UnicodeDecodeError, AttributeError):
            entry["status"] = "result unreadable"
    return entry


def _record_to_folder_paths(root: Path, record_dir: Path, raw: dict) -> dict:
    """A record file's paths (relative to its own folder) as FOLDER-relative
    paths for the page; a path leaving FOLDER is kept as written (the page
    shows the refusal when it is measured)."""
    rec = dict(raw)
    for key in RECORD_FIELDS_WITH_PATHS:
        v = rec.get(key)
        if isinstance(v, str) and v and not os.path.isabs(v):
            real = (record_dir / v).resolve()
            if real == root or root in real.parents:
                rec[key] = P.relative(root, real)
    return rec


def _record_to_file_paths(root: Path, record_dir: Path, rec: dict) -> dict:
    """The page's FOLDER-relative paths as paths relative to the record's own
    folder (the README's record format)."""
    out = dict(rec)
    for key in RECORD_FIELDS_WITH_PATHS:
        v = out.get(key)
        if isinstance(v, str):
            out[key] = Path(os.path.relpath(P.inside(root, v, what=key), record_dir)).as_posix()
    return out


# ----------------------------------------------------------------------------- measure / save


def _split_options(body: Any) -> tuple[dict, str]:
    """The record object and its optional "uncertainty" (not a record field)."""
    if not isinstance(body, dict):
        raise ApiError("POST /api/measure takes a record object {...} (see the README)")
    rec = dict(body)
    uncertainty = rec.pop("uncertainty", "linear")
    if uncertainty not in UNCERTAINTY:
        raise ApiError(
            f"'uncertainty' must be one of {', '.join(UNCERTAINTY)}, got {uncertainty!r}"
        )
    return rec, uncertainty


def _check_record_paths(root: Path, rec: dict) -> None:
    """Refuse image/camera paths that leave FOLDER; a missing file is left to
    the record loader, so that its message is the CLI's."""
    for key in RECORD_FIELDS_WITH_PATHS:
        v = rec.get(key)
        if isinstance(v, str):
            P.inside(root, v, what=key, must_exist=False)


def _measure(state: AppState, body: Any, plot: Path | None, label: str | None = None) -> dict:
    from ..cli import measure_to_dict

    rec, uncertainty = _split_options(body)
    _check_record_paths(state.root, rec)
    label = label or (rec["image"] if isinstance(rec.get("image"), str) else "record")
    with state.measure_lock:
        if _is_multi(rec):
            from ..cli import measure_photo_to_dicts

            return measure_photo_to_dicts(
                rec, label, uncertainty=uncertainty, plot=plot, base_dir=state.root
            )
        return measure_to_dict(rec, label, uncertainty=uncertainty, plot=plot, base_dir=state.root)


def _save(state: AppState, body: dict) -> dict:
    """Write the record (README format, paths relative to its own folder), then
    measure it with the overlay, and write the result JSON beside it.

    Nothing the user has is replaced without `"overwrite": true` (the page
    asks first), and the record's own inputs (photo, camera) never are.
    """
    root = state.root
    rec_in, uncertainty = _split_options(body["record"])
    _check_record_paths(root, rec_in)
    image = rec_in.get("image")
    if not isinstance(image, str):
        raise ApiError("choose a photo before saving: the record has no 'image'")
    path = body.get("path") or str(Path(image).with_suffix("")) + ".record.json"
    if not path.endswith(".json"):
        raise ApiError(f"a record is saved as a .json file, got '{path}'")
    rec_path = P.inside(root, path, what="record", must_exist=False)
    if not rec_path.parent.is_dir():
        raise ApiError(f"folder of '{path}' does not exist in the app's folder")
    outs = outputs_for(rec_path)
    inputs = {
        P.inside(root, v, what=k, must_exist=False)
        for k in RECORD_FIELDS_WITH_PATHS
        if isinstance(v := rec_in.get(k), str)
    }
    clash = [p for p in outs.values() if p.resolve() in inputs]
    if clash:
        raise ApiError(
            f"saving as '{path}' would overwrite the record's own input "
            f"{P.relative(root, clash[0])}; choose another record name"
        )
    existing = [P.relative(root, p) for p in outs.values() if p.exists()]
    if existing and not body.get("overwrite"):
        raise ApiError(
            "these files exist already: " + ", ".join(existing) + ". Overwrite them?",
            409,
            existing=existing,
        )
    file_rec = _record_to_file_paths(root, rec_path.parent, rec_in)
    _write_text(rec_path, json.dumps(file_rec, indent=1) + "\n")
    for key, p in outs.items():
        if key.startswith("plot"):
            p.unlink(missing_ok=True)  # stale companions of an earlier save (asked above)
    # Measured from the file just written, exactly as `sagjax measure --json
    # --plot` would measure it.
    from ..cli import measure_photo_to_dicts, measure_to_dict

    with state.measure_lock:
        if _is_multi(rec_in):  # a list: one object per conductor, one overlay
            result = measure_photo_to_dicts(
                rec_path, str(rec_path), uncertainty=uncertainty, plot=outs["plot"]
            )
        else:
            result = measure_to_dict(
                rec_path, str(rec_path), uncertainty=uncertainty, plot=outs["plot"]
            )
    for d in result if isinstance(result, list) else [result]:
        d["record"] = P.relative(root, rec_path)
        for key in ("plot", "plot_profile", "plot_budget", "plot_posterior", "plot_corner"):
            if key in d:  # the page names files FOLDER-relative
                d[key] = P.relative(root, Path(d[key]).resolve())
    _write_text(outs["result"], json.dumps(result, indent=1) + "\n")
    first = result[0] if isinstance(result, list) else result
    return {
        "path": P.relative(root, rec_path),
        "result_path": P.relative(root, outs["result"]),
        "plot": first.get("plot"),
        "result": result,
    }


def _write_text(path: Path, text: str) -> None:
    """Write via a temporary file and rename, so a crash never leaves half a file."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


# ----------------------------------------------------------------------------- upload


def _store_upload(root: Path, fname: str, data: bytes) -> dict:
    from PIL import Image

    if not data:
        raise ApiError("the upload is empty; choose a photo file")
    suffix = next((s for magic, s in _MAGIC.items() if data.startswith(magic)), None)
    if suffix is None:
        raise ApiError(f"'{fname}' is not a photo: the app takes JPEG, PNG, TIFF or BMP files", 415)
    try:
        with Image.open(io.BytesIO(data)) as im:
            im.verify()
    except Exception as e:  # Pillow raises many kinds on a damaged file
        raise ApiError(f"'{fname}' looks like a photo but cannot be read ({e})", 415) from None
    stem = Path(fname).stem or "upload"
    low = Path(fname).suffix.lower()
    ext = low if low in P.IMAGE_SUFFIXES and _suffix_matches(low, suffix) else suffix
    target = P.free_name(root, stem + ext)
    with open(target, "xb") as f:  # "x": never replaces a file, even in a race
        f.write(data)
    return {"path": P.relative(root, target), "bytes": len(data)}


def _suffix_matches(name_suffix: str, magic_suffix: str) -> bool:
    same = {".jpg": (".jpg", ".jpeg"), ".tif": (".tif", ".tiff")}
    return name_suffix in same.get(magic_suffix, (magic_suffix,))


# ----------------------------------------------------------------------------- calibrate


def _calibrate(root: Path, body: Any) -> dict:
    from .._cli_calibrate import _summary, parse_board
    from .._imageio import ImageError
    from ..calibrate import CalibrationError, calibrate, write_camera_json

    if not isinstance(body, dict) or not isinstance(body.get("images"), list):
        raise ApiError('calibrate needs {"images": [...], "board": "10x7", "square_mm": 21}')
    images = [P.inside(root, p, what="chessboard photo") for p in body["images"]]
    if len(images) < 3:
        raise ApiError("choose at least 3 chessboard photos (10-30 at varied tilts is best)")
    out_name = P.safe_file_name(str(body.get("out") or "camera.json"), what="camera file")
    if not out_name.endswith(".json"):
        out_name += ".json"
    try:
        board = parse_board(str(body.get("board", "10x7")))
        square_mm = float(body.get("square_mm", 21.0))
        if not square_mm > 0:
            raise ValueError(f"the square size must be a positive length in mm, got {square_mm}")
        result = calibrate(
            images,
            board=board,
            square_mm=square_mm,
            board_counts="inner_corners" if body.get("inner_corners") else "squares",
        )
        out = write_camera_json(result, P.free_name(root, out_name))
    except (CalibrationError, ImageError, ValueError, OSError) as e:
        raise ApiError(str(e)) from None
    return {"camera": P.relative(root, Path(out).resolve()), "summary": _summary(result)}


# ----------------------------------------------------------------------------- warm-up


def finish_warm_up(state: AppState, timeout: float | None = None) -> bool:
    """Stop the warm-up after the compilation under way and wait for it (at
    most `timeout` s). True when no warm-up thread runs any more: the process
    may then exit without XLA aborting it."""
    state.stopping.set()
    t = state.warm_thread
    if t is not None:
        t.join(timeout)
    return t is None or not t.is_alive()


def _warm_up(state: AppState) -> None:
    """Compile the estimator (refine, linear uncertainty) for the most common
    photo sizes in FOLDER, so that the first Measure answers warm: on a
    record of that size found in FOLDER, else on the bundled demo resized."""
    t0 = time.perf_counter()
    try:
        listing = _list_folder(state.root)
        sizes = collections.Counter(
            tuple(p["size"]) for p in listing["photos"] if p.get("size")
        ).most_common(WARM_SIZES)
        state.warm_info["sizes"] = [list(s) for s, _ in sizes]
        state.warm_info["note"] = "compiling"
        by_size = _records_by_size(state.root, listing)
        for size, _ in sizes:
            if state.stopping.is_set():  # shutting down: compile no more sizes
                state.warm_info["note"] = "stopped"
                return
            rec, image = by_size.get(size) or _demo_at(size)
            with state.measure_lock:
                from .. import measure

                try:
                    measure(rec, uncertainty="linear", image=image)
                except ValueError:  # a bad record in the folder: the demo instead
                    rec, image = _demo_at(size)
                    measure(rec, uncertainty="linear", image=image)
        import matplotlib.pyplot  # noqa: F401  (Save draws the overlay)

        state.warm_info["note"] = "warm"
    except Exception as e:  # warm-up is an optimisation: the app works without it
        log.warning("warm-up failed: %s", e)
        state.warm_info["note"] = (
            f"warm-up failed ({type(e).__name__}: {e}); first Measure compiles"
        )
    finally:
        state.warm_info["seconds"] = time.perf_counter() - t0
        state.warm.set()


def _records_by_size(root: Path, listing: dict) -> dict[tuple, tuple]:
    from .._record import RecordError, load_records

    sizes = {p["path"]: tuple(p["size"]) for p in listing["photos"] if p.get("size")}
    out: dict[tuple, tuple] = {}
    for r in listing["records"]:
        size = sizes.get(r.get("image"))
        if size and size not in out:
            try:
                out[size] = (load_records(root / r["path"])[0], None)
            except (RecordError, ValueError, OSError):
                continue
    return out


def _demo_at(size: tuple[int, int]) -> tuple[dict, np.ndarray]:
    """The bundled demo scene resized to `size` (W, H), its record scaled with it."""
    import cv2

    from ..samples import demo_record_path

    path = demo_record_path()
    rec = _read_json(path)
    gray = cv2.imread(str(path.parent / rec["image"]), cv2.IMREAD_GRAYSCALE)
    W, H = size
    sx, sy = W / gray.shape[1], H / gray.shape[0]
    cam = dict(rec["camera"])
    cam.update(
        fx=cam["fx"] * sx,
        fy=cam["fy"] * sy,
        cx=(cam["cx"] + 0.5) * sx - 0.5,
        cy=(cam["cy"] + 0.5) * sy - 0.5,
        width=W,
        height=H,
    )
    ends = [[(x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5] for x, y in rec["ends_px"]]
    rec = dict(rec, image=None, camera=cam, ends_px=ends)
    return rec, cv2.resize(gray, (W, H), interpolation=cv2.INTER_LINEAR)
