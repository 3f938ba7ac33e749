"""Time per photo on image sizes the process has not measured before.

Every new photo size used to make `sagjax.measure` trace and compile again
(60-310 s per new size in the family-2 benchmark). This renders one synthetic
field span (`sagjax.synth`, the default SceneSpec) at a list of image scales,
each a new size, and measures them in that order in one process: the first
one compiles; the later ones show what a new size still costs. For each it
records the wall time, the number of XLA compilations (eager ops included)
and the names of the jitted functions that compiled (`jax_log_compiles`).

Run: `python benchmarks/new_sizes.py [--scales 1.2,1.25,...] [--name NAME]`.
Results: results/<NAME>.json and .md (default NAME: new_sizes). Another tree's
sagjax for a before/after: `PYTHONPATH=/path/to/main python
benchmarks/new_sizes.py --name new_sizes_main` (the files name the sagjax and
commit measured).
"""

from __future__ import annotations

import argparse
import logging
import re
import subprocess
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402

import sagjax  # noqa: E402
from sagjax import synth  # noqa: E402

# 2400 x 1800, then new sizes of the same few megapixels (and one 12 MP).
DEFAULT_SCALES = (1.2, 1.25, 1.28, 1.15, 1.31, 2.0)


class _CompileLog(logging.Handler):
    """Names of the functions JAX compiles (its 'Compiling <name> ...' lines)."""

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.names: list[str] = []

    def emit(self, record):
        m = re.match(r"Compiling (\S+)", record.getMessage())
        if m:
            self.names.append(m.group(1))


def _scene(scale: float, seed: int):
    spec = synth.with_image_scale(synth.SceneSpec(), scale)
    scene = synth.render(spec, seed=seed)
    return scene, scene.gray()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scales", default=",".join(map(str, DEFAULT_SCALES)))
    ap.add_argument("--name", default="new_sizes")
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args(argv)
    scales = [float(s) for s in args.scales.split(",")]

    n_compiles = [0]

    def on_event(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            n_compiles[0] += 1

    jax.monitoring.register_event_duration_secs_listener(on_event)
    log = _CompileLog()
    for name in ("jax", "jax._src"):
        logging.getLogger(name).addHandler(log)
    jax.config.update("jax_log_compiles", True)

    rows = []
    for scale in scales:
        scene, gray = _scene(scale, args.seed)
        rec = dict(scene.record, image="scene.jpg")
        n_compiles[0], log.names = 0, []
        t0 = time.perf_counter()
        m = sagjax.measure(rec, image=gray)
        dt = time.perf_counter() - t0
        names = sorted(set(log.names))
        row = {
            "scale": scale,
            "image_px": [int(gray.shape[1]), int(gray.shape[0])],
            "time_s": round(dt, 2),
            "xla_compilations": n_compiles[0],
            "compiled": names,
            "status": m.status,
            "sag_m": m.sag_m,
        }
        rows.append(row)
        print(
            f"{row['image_px'][0]:5d} x {row['image_px'][1]:<5d} {dt:7.1f} s  "
            f"{n_compiles[0]:3d} compilations  {m.status:8s} sag {m.sag_m}  {' '.join(names)}",
            flush=True,
        )
    # The sagjax measured: PYTHONPATH may pick another tree than this script's.
    src = Path(sagjax.__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "-C", str(src), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
    except OSError:
        rev = "?"
    md = "| image px | time s | XLA compilations | status | sag m | functions compiled |\n"
    md += "|---|---|---|---|---|---|\n"
    for r in rows:
        md += (
            f"| {r['image_px'][0]} x {r['image_px'][1]} | {r['time_s']} | {r['xla_compilations']} "
            f"| {r['status']} | {r['sag_m']} | {', '.join(r['compiled'])} |\n"
        )
    write_results(
        args.name,
        {
            "git_rev": rev,
            "sagjax_path": str(src),
            "scales": scales,
            "seed": args.seed,
            "rows": rows,
        },
        f"sagjax from {src} at commit {rev}. Sizes measured in this order, one process: the first compiles.\n\n"
        + md,
        rerun=f"python benchmarks/new_sizes.py --scales {args.scales} --name {args.name}",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
