"""The sample shipped inside the package, for `sagjax demo` and first tries.

`demo/` holds one synthetic measurement (regenerate with
`python tools/make_samples.py --only demo`): `photo.jpg` (1600 x 1200 px),
`record.json` (camera, clicked ends, ranges and their uncertainties; its image
path is relative to the record) and `truth.json` (the exact answer: true sag
1.05 m over a 35 m span, and the errors added to the clicks and ranges).
"""

from __future__ import annotations

import shutil
import tempfile
from importlib import resources
from pathlib import Path

__all__ = ["demo_record_path", "demo_truth_path"]

_DEMO_FILES = ("photo.jpg", "record.json", "truth.json")


def _demo_folder() -> Path:
    """A real folder holding the demo files.

    An ordinary install (wheel, editable or source tree) keeps package data as
    files, and `importlib.resources` hands back their folder. A zipped install
    does not: then the three files are copied once to a temporary folder, so
    the record's relative image path still resolves (copied every call, so a
    stale copy from another version is never used).
    """
    folder = resources.files(__name__) / "demo"
    if isinstance(folder, Path) and (folder / "record.json").is_file():
        return folder
    out = Path(tempfile.gettempdir()) / "sagjax-demo-sample"
    out.mkdir(parents=True, exist_ok=True)
    for name in _DEMO_FILES:
        with (folder / name).open("rb") as src, open(out / name, "wb") as dst:
            shutil.copyfileobj(src, dst)
    return out


def demo_record_path() -> Path:
    """Path of the bundled demo record (`record.json`), usable with `sagjax.measure`."""
    return _demo_folder() / "record.json"


def demo_truth_path() -> Path:
    """Path of the demo's exact truth (`truth.json`: sag_m, span_m, ...)."""
    return _demo_folder() / "truth.json"
