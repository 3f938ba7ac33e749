"""`sagjax app`: serve the crew's app on FOLDER with uvicorn and open the browser.

A thin layer: argument checks, the token for a non-loopback host, the port,
then `sagjax.app._server.create_app` under uvicorn.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import secrets
import socket
import sys
import threading
import webbrowser
from pathlib import Path

__all__ = ["add_parser", "run", "is_loopback"]

DEFAULT_PORT = 8765

_EPILOG = """\
examples:
  sagjax app                      # the current folder, http://127.0.0.1:8765/
  sagjax app survey/ --port 9000
  sagjax app survey/ --host 0.0.0.0 --no-browser   # reachable from the LAN: prints a token

The page lists FOLDER's photos, records and camera files. Save writes, next to
the photo, NAME.record.json (the README's record format), NAME.result.json (what
`sagjax measure --json` prints) and NAME.overlay.png (with _profile/_budget
companions); it asks before replacing a file and never touches the photo or the
camera file. Nothing outside FOLDER is read or written.
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `app` sub-command; its handler is stored as `func` (= `run`)."""
    p = subparsers.add_parser(
        "app",
        help="the crew's app in the browser: click the ends, measure, review, save",
        description="Serve a local web app on FOLDER (photos, records, camera files) and open "
        "it in the browser.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("folder", nargs="?", default=".", metavar="FOLDER", help="default: .")
    p.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"default {DEFAULT_PORT}; 0 = any free"
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1, this computer only); any other "
        "address requires the token printed at start",
    )
    p.add_argument("--no-browser", action="store_true", help="do not open the browser")
    p.add_argument(
        "--no-cache", action="store_true", help="do not use the persistent compilation cache"
    )
    p.set_defaults(func=run)
    return p


def is_loopback(host: str) -> bool:
    """True for addresses only this computer can reach (127.x, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _bind(host: str, port: int) -> socket.socket:
    """A listening socket, so that a busy port is a clear error before start-up."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host.strip("[]"), port))
        sock.listen(64)
    except OSError:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock


def run(args: argparse.Namespace) -> int:
    """Serve until Ctrl-C. Returns 0, or 1 with one line on stderr (no traceback)."""
    folder = Path(args.folder)
    if not folder.is_dir():
        print(
            f"sagjax app: error: folder '{folder}' does not exist; give the folder that holds "
            "the photos (default: the current folder)",
            file=sys.stderr,
        )
        return 1
    if not 0 <= args.port <= 65535:
        print(f"sagjax app: error: --port {args.port} is not a port (0-65535)", file=sys.stderr)
        return 1
    try:
        import uvicorn

        from ._server import create_app, finish_warm_up
    except ImportError as e:
        print(
            f"sagjax app: error: the app needs FastAPI and uvicorn ({e}); install them with "
            "`pip install fastapi uvicorn` (sagjax's own install pulls them in)",
            file=sys.stderr,
        )
        return 1
    try:
        sock = _bind(args.host, args.port)
    except OSError as e:
        print(
            f"sagjax app: error: cannot listen on {args.host}:{args.port} ({e.strerror or e}); "
            "another program may use the port: pass --port N (or --port 0 for any free one)",
            file=sys.stderr,
        )
        return 1
    if not args.no_cache:
        from ..cli import enable_compilation_cache

        enable_compilation_cache()
    token = None if is_loopback(args.host) else secrets.token_urlsafe(18)
    app = create_app(folder, token=token)
    port = sock.getsockname()[1]
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    shown = f"[{shown}]" if ":" in shown and not shown.startswith("[") else shown
    url = f"http://{shown}:{port}/" + (f"?token={token}" if token else "")
    print(f"sagjax app: serving {folder.resolve()} at {url}", flush=True)
    if token:
        print(
            f"sagjax app: listening on {args.host}, beyond this computer: from another device "
            "use this computer's address with the same port and ?token=...; share the token "
            "only with the crew",
            flush=True,
        )
    print(
        "sagjax app: compiling the estimator for the folder's photo sizes (Ctrl-C stops)",
        flush=True,
    )
    if not args.no_browser:
        threading.Timer(1.0, webbrowser.open, args=(url,)).start()
    config = uvicorn.Config(app, log_level="warning", lifespan="on")
    server = uvicorn.Server(config)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    _finish_warm_up(app.state.sagjax, finish_warm_up)
    return 0


def _finish_warm_up(state, finish) -> None:
    """Wait for a start-up compilation still under way: the interpreter must
    not exit while XLA compiles in the warm-up thread (it aborts: "terminate
    called ..."). A second Ctrl-C quits at once, without Python's teardown:
    wherever it lands in here, the message included (a Ctrl-C between the
    message and the wait escaped to the CLI's handler, whose normal exit then
    aborted in XLA: seen once in CI)."""
    try:
        if finish(state, timeout=0.5):
            return
        print(
            "sagjax app: stopping once the compilation under way finishes (Ctrl-C again quits at once)",
            file=sys.stderr,
            flush=True,
        )
        finish(state)
    except KeyboardInterrupt:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)  # skips the interpreter teardown that XLA's thread would abort
