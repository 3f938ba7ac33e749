"""Shared helpers for the benchmarks: machine description and result files.

Every benchmark writes `results/<name>.json` (numbers + machine) and
`results/<name>.md` (the table a reader looks at). Run any benchmark with
`python benchmarks/<name>.py`; none is part of the test gate.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    """What the numbers were measured on."""
    import cv2
    import jax

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        mem_gb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        mem_gb = float("nan")
    return {
        "date_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gb": round(mem_gb, 1),
        "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "jax_backend": jax.default_backend(),
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
    }


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def write_results(
    name: str, data: dict, markdown: str, rerun: str | None = None
) -> tuple[Path, Path]:
    """Write results/<name>.json and results/<name>.md; returns both paths.
    `rerun` is the command that reproduces them (default: the script named `name`)."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    data = {"benchmark": name, "machine": machine(), **data}
    pj, pm = RESULTS / f"{name}.json", RESULTS / f"{name}.md"
    pj.write_text(json.dumps(data, indent=1, default=_default))
    m = data["machine"]
    head = (
        f"# {name}\n\nMeasured {m['date_utc']} on {m['cpu']} ({m['cores']} cores, "
        f"{m['memory_gb']} GB), JAX {m['jax']} ({m['jax_backend']}), OpenCV {m['opencv']}, "
        f"load {m['load_avg_1min']:.2f}.\nRerun: `{rerun or f'python benchmarks/{name}.py'}`\n\n"
    )
    pm.write_text(head + markdown)
    return pj, pm
