"""The app's speed, as a crew meets it: start-up, then Measure on a 6 MP and a 25 MP photo.

The photos are the paper's field scene (`synth.paper_table_views()` row 24,
seed 24) at image scale 0.5 (2843 x 2213 px, 6.3 MP) and 1.0 (5686 x 4426 px,
25.2 MP), written with their records to a temporary folder. `sagjax app
FOLDER --no-browser` runs as a child process, as a user starts it, and is
driven over HTTP exactly as the page drives it:

1. Start-up, twice: with an empty compilation cache (a first run on a
   machine), then again with the cache it filled (every later run). Times
   from the process start to (a) the page answering `GET /` and (b)
   `/api/status` reporting the warm-up compilation done.
2. The viewer (after the second start-up): `GET /api/photo` (the page's
   2048 px preview; the first call decodes the photo, later ones reuse it)
   and `GET /api/crop` of a 1400 x 900 full-resolution window (what the
   page fetches once zoomed past the preview), median of 5.
3. Then `POST /api/measure` with each record (the
   page's default, uncertainty linear; and uncertainty none), the first call
   and then the median of 5, timed at the client (the whole answer: JSON
   in, measurement, JSON out). Target: <= 1.5 s on 6 MP.

Before timing the 1-minute load average is recorded; this machine is
shared with other engineers' jobs, so the numbers carry their load.

Run: `python benchmarks/app_speed.py`; `--quick` (image scales 0.15 and
0.3, 3 repetitions) writes `app_speed_quick.*`.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402

ROW = 24  # the paper's field scene, as in speed.py


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get(url: str, timeout: float = 5.0):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.status, r.read()


def post_json(url: str, obj) -> tuple[float, dict]:
    body = json.dumps(obj).encode()
    req = urllib.request.Request(url, data=body, headers={"Content-Type": "application/json"})
    t0 = time.perf_counter()
    with urllib.request.urlopen(req, timeout=600) as r:
        d = json.loads(r.read())
    return time.perf_counter() - t0, d


def write_photos(folder: Path, scales: list[float]) -> list[dict]:
    from sagjax import synth

    out = []
    for scale in scales:
        view = synth.paper_table_views(image_scale=scale)[ROW]
        scene = synth.render(view.spec, seed=ROW)
        path = synth.write_scene(scene, folder, f"field_x{scale:g}")
        rec = json.loads(path.read_text())
        w, h = rec["camera"]["width"], rec["camera"]["height"]
        out.append(
            {
                "scale": scale,
                "record_path": path.name,
                "record": rec,
                "size_px": [w, h],
                "megapixels": w * h / 1e6,
                "true_sag_m": scene.truth["sag_m"],
            }
        )
    return out


def start_app(folder: Path, cache: Path) -> tuple[subprocess.Popen, str, dict]:
    """Start `sagjax app` and time it to serving the page and to warm."""
    port = free_port()
    env = dict(os.environ, SAGJAX_CACHE_DIR=str(cache))
    cmd = [sys.executable, "-m", "sagjax.cli", "app", str(folder), "--no-browser"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [*cmd, "--port", str(port)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    url = f"http://127.0.0.1:{port}"
    t_page = t_warm = None
    while t_warm is None:
        if proc.poll() is not None:
            raise RuntimeError(f"sagjax app exited: {proc.stderr.read().decode()}")
        try:
            if t_page is None:
                get(url + "/")
                t_page = time.perf_counter() - t0
            st = json.loads(get(url + "/api/status")[1])
            if st["warm"]:
                t_warm = time.perf_counter() - t0
                info = st["warm_up"]
        except OSError:
            pass
        time.sleep(0.05)
    return proc, url, {"page_s": t_page, "warm_s": t_warm, "warm_up": info}


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()


def time_measure(url: str, photo: dict, uncertainty: str, reps: int) -> dict:
    rec = dict(photo["record"], uncertainty=uncertainty)
    first, d = post_json(url + "/api/measure", rec)
    times = [post_json(url + "/api/measure", rec)[0] for _ in range(reps)]
    return {
        "uncertainty": uncertainty,
        "first_s": first,
        "median_s": statistics.median(times),
        "times_s": times,
        "status": d["status"],
        "sag_m": d.get("sag_m"),
        "server_total_s": d.get("diagnostics", {}).get("timings_s", {}).get("total"),
    }


def time_viewer(url: str, photo: dict, reps: int) -> dict:
    from urllib.parse import quote

    q = quote(photo["record"]["image"])
    w, h = photo["size_px"]

    def timed(path: str) -> float:
        t0 = time.perf_counter()
        get(url + path, timeout=120)
        return time.perf_counter() - t0

    first = timed(f"/api/photo?path={q}")
    again = [timed(f"/api/photo?path={q}") for _ in range(reps)]
    x0, y0 = max(0, w // 2 - 700), max(0, h // 2 - 450)
    crop = [timed(f"/api/crop?path={q}&x={x0}&y={y0}&w=1400&h=900") for _ in range(reps)]
    return {
        "size_px": photo["size_px"],
        "megapixels": photo["megapixels"],
        "preview_first_s": first,
        "preview_median_s": statistics.median(again),
        "crop_1400x900_median_s": statistics.median(crop),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small photos, 3 repetitions")
    args = ap.parse_args()
    scales, reps = ([0.15, 0.3], 3) if args.quick else ([0.5, 1.0], 5)
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="sagjax-app-speed-") as tmp:
        tmp = Path(tmp)
        folder, cache = tmp / "photos", tmp / "jax-cache"
        folder.mkdir()
        print("rendering the photos ...", flush=True)  # (25 MP: a minute or more)
        photos = write_photos(folder, scales)
        startups = {}
        for label in ("empty cache", "filled cache"):
            proc, url, st = start_app(folder, cache)
            startups[label] = st
            print(f"start-up, {label}: page {st['page_s']:.1f} s, warm {st['warm_s']:.1f} s")
            if label == "empty cache":
                stop(proc)
        try:
            viewer = [time_viewer(url, photo, reps) for photo in photos]
            for v in viewer:
                print(
                    f"viewer {v['megapixels']:.1f} MP: preview first {v['preview_first_s']:.2f} s, "
                    f"again {v['preview_median_s']:.2f} s, crop {v['crop_1400x900_median_s']:.3f} s"
                )
            rows = []
            for photo in photos:
                for unc in ("linear", "none"):
                    r = time_measure(url, photo, unc, reps)
                    r.update(size_px=photo["size_px"], megapixels=photo["megapixels"])
                    rows.append(r)
                    print(
                        f"{photo['megapixels']:.1f} MP, {unc}: first {r['first_s']:.2f} s, "
                        f"median {r['median_s']:.2f} s, {r['status']}"
                    )
        finally:
            stop(proc)
    load_end = os.getloadavg()[0]
    for p in photos:
        p.pop("record")
    name = "app_speed_quick" if args.quick else "app_speed"
    data = {
        "photos": photos,
        "startup": startups,
        "viewer": viewer,
        "measure": rows,
        "repetitions": reps,
        "load_avg_1min": {"start": load_start, "end": load_end},
        "target_warm_6mp_s": 1.5,
    }
    md = [
        "The app (`sagjax app FOLDER --no-browser`, a child process) driven over HTTP as the "
        "page drives it. Photos: the paper's field scene (paper_table_views row 24, seed 24) "
        "at image scales " + ", ".join(f"{s:g}" for s in scales) + ".",
        "",
        f"This 2-core machine is shared with other engineers' jobs: load (1-min) "
        f"{load_start:.2f} at start, {load_end:.2f} at the end.",
        "",
        "## Start-up (process start to ...)",
        "",
        "| compilation cache | page served s | warm (compiled) s | sizes compiled |",
        "|---|---|---|---|",
    ]
    for label, st in startups.items():
        sizes = ", ".join(f"{w}x{h}" for w, h in st["warm_up"]["sizes"])
        md.append(f"| {label} | {st['page_s']:.1f} | {st['warm_s']:.1f} | {sizes} |")
    md += [
        "",
        f"## Viewer (GET at the client, median of {reps}; the first preview decodes the photo)",
        "",
        "| photo | preview, first s | preview, again s | 1400x900 full-resolution crop s |",
        "|---|---|---|---|",
    ]
    for v in viewer:
        w, h = v["size_px"]
        md.append(
            f"| {w}x{h} ({v['megapixels']:.1f} MP) | {v['preview_first_s']:.2f} | "
            f"{v['preview_median_s']:.2f} | {v['crop_1400x900_median_s']:.3f} |"
        )
    md += [
        "",
        f"## Measure, warm (POST /api/measure at the client; median of {reps} after a first call)",
        "",
        "| photo | uncertainty | first s | median s | server total s (first call) | status | sag m |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        w, h = r["size_px"]
        sag = f"{r['sag_m']:.4f}" if r["sag_m"] is not None else "-"
        md.append(
            f"| {w}x{h} ({r['megapixels']:.1f} MP) | {r['uncertainty']} | {r['first_s']:.2f} | "
            f"{r['median_s']:.2f} | {r['server_total_s']:.2f} | {r['status']} | {sag} |"
        )
    six = [r for r in rows if r["uncertainty"] == "linear"][0]
    verdict = (
        "(--quick: smaller photos, no verdict)"
        if args.quick
        else ("met" if six["median_s"] <= 1.5 else "NOT met")
    )
    md += [
        "",
        f"Target: a warm answer within 1.5 s on 6 MP; measured (linear, the page's default) "
        f"{six['median_s']:.2f} s median on {six['megapixels']:.1f} MP: {verdict}.",
    ]
    rerun = "python benchmarks/app_speed.py" + (" --quick" if args.quick else "")
    pj, pm = write_results(name, data, "\n".join(md) + "\n", rerun=rerun)
    print(f"wrote {pj} and {pm}")


if __name__ == "__main__":
    main()
