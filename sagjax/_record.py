"""Measurement records: everything a crew collects for one span, validated.

A record is a JSON object (see README) with the photo, the camera, the two
clicked attachment points, the two laser ranges and the stated uncertainties.
`load_record` turns it into a `Record` or raises `RecordError` with a message
that names the field and says what to do.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ._camera import CameraError, camera_std_from_dict, read_camera_dict

__all__ = [
    "Record",
    "RecordError",
    "load_record",
    "record_from_dict",
    "DEFAULTS",
    "default_wire_bias_px",
]


class RecordError(ValueError):
    """A measurement record is missing something or holds a wrong value."""


# Documented defaults for the uncertainties a crew does not state.
DEFAULTS = {
    # A clicked insulator is rarely better than a couple of pixels.
    "click_sigma_px": 2.0,
    # Consumer laser rangefinders: a few cm at tens of metres (the paper's:
    # +-50 cm at 400 m).
    "range_sigma_m": 0.05,
    # Shared relative scale error of the rangefinder (both ranges at once).
    "range_scale_sigma": 0.0,
    # A phone levelled with its accelerometer: a few tenths of a degree.
    "level_sigma_deg": [0.2, 0.2],
    # Systematic wire-localisation error: RMS of a smooth bias of the located
    # wire centreline along the span (blur and JPEG asymmetry, a line or an
    # edge running close beside the wire), a Type B input, as a share of the
    # image's longer side (the blur, the wire's width and its neighbours'
    # distances all grow in pixels with the pixel count): 1.5e-4, i.e. 0.3 px
    # at 2000 px, 0.85 px at 25 MP. Calibrated on synthetic coverage trials
    # at 2000 px (benchmarks/coverage.py, seed 0, sub-pixel wires, clutter,
    # JPEG); checked on fresh seeds at 2000 and 4000 px (results/coverage*.md).
    # A record's `wire_bias_px` overrides it.
    "wire_bias_share_of_image": 1.5e-4,
}


def default_wire_bias_px(width_px: int, height_px: int) -> float:
    """The default systematic wire-localisation error (px) for an image size."""
    return DEFAULTS["wire_bias_share_of_image"] * max(int(width_px), int(height_px))


@dataclass(frozen=True)
class Record:
    """One span's inputs. Pixels follow OpenCV (x = column, y = row)."""

    image_path: Path | None  # None: the caller passes the pixels to measure(image=...)
    camera: dict[str, Any]
    ends_px: np.ndarray  # (2, 2): [[x1, y1], [x2, y2]]
    ranges_m: np.ndarray  # (2,): camera centre to each attachment point
    click_sigma_px: float = DEFAULTS["click_sigma_px"]
    range_sigma_m: np.ndarray = field(default_factory=lambda: np.full(2, DEFAULTS["range_sigma_m"]))
    range_scale_sigma: float = DEFAULTS["range_scale_sigma"]
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    level_sigma_deg: np.ndarray = field(
        default_factory=lambda: np.asarray(DEFAULTS["level_sigma_deg"], float)
    )
    camera_std: np.ndarray | None = None  # (9,) in Camera.params() order, or None
    wire_bias_px: float | None = None  # None: default_wire_bias_px(image size)
    pixel_grid: str = "displayed"
    name: str = ""
    source: Path | None = None
    truth: dict[str, Any] | None = None

    def with_(self, **kw) -> Record:
        return replace(self, **kw)


def _need(d: dict, key: str, src: str):
    if key not in d:
        raise RecordError(f"{src}: missing field '{key}'. See the README for the record format.")
    return d[key]


def _num(v, name: str, src: str, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise RecordError(f"{src}: '{name}' must be a finite number, got {v!r}.")
    if positive and v <= 0:
        raise RecordError(f"{src}: '{name}' must be positive, got {v!r}.")
    if nonneg and v < 0:
        raise RecordError(f"{src}: '{name}' must not be negative, got {v!r}.")
    return float(v)


def _vec(v, n: int, name: str, src: str, example: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise RecordError(f"{src}: '{name}' must be numbers like {example}, got {v!r}.") from None
    if a.shape != (n,) and not (a.ndim == 0 and n == 2):
        raise RecordError(f"{src}: '{name}' must hold {n} numbers like {example}, got {v!r}.")
    if a.ndim == 0:
        a = np.full(2, float(a))
    if not np.all(np.isfinite(a)):
        raise RecordError(f"{src}: '{name}' must be finite numbers, got {v!r}.")
    return a


def record_from_dict(d: dict[str, Any], base_dir: str | os.PathLike = ".", source=None) -> Record:
    """Validate a record dict; relative paths are resolved against `base_dir`."""
    src = str(source) if source else "record"
    if not isinstance(d, dict):
        raise RecordError(f"{src}: a record must be a JSON object, got {type(d).__name__}.")
    base = Path(base_dir)

    image = _need(d, "image", src)
    if image is None:
        # Allowed for in-memory use: measure(record, image=array).
        image_path = None
    elif not isinstance(image, str) or not image:
        raise RecordError(f"{src}: 'image' must be a file name (relative to the record's folder).")
    else:
        image_path = Path(image) if os.path.isabs(image) else base / image

    cam = _need(d, "camera", src)
    try:
        if isinstance(cam, str):
            cam_path = Path(cam) if os.path.isabs(cam) else base / cam
            cam = read_camera_dict(cam_path)
        elif not isinstance(cam, dict):
            raise RecordError(f"{src}: 'camera' must be an object or a camera file path.")
        camera_std = camera_std_from_dict(cam)
        if "camera_std" in d:
            camera_std = camera_std_from_dict({"std": d["camera_std"]})
        from ._camera import camera_from_dict

        camera_from_dict(cam, where=f"{src}: camera")  # validate now, clear message
    except CameraError as e:
        raise RecordError(str(e)) from None

    ends = _need(d, "ends_px", src)
    try:
        ends_px = np.asarray(ends, dtype=np.float64)
    except (TypeError, ValueError):
        ends_px = None
    if ends_px is None or ends_px.shape != (2, 2) or not np.all(np.isfinite(ends_px)):
        raise RecordError(
            f"{src}: 'ends_px' must be two [x, y] pixel pairs like [[412.0, 1630.5], "
            f"[5301.2, 1588.0]], got {ends!r}."
        )
    if np.linalg.norm(ends_px[1] - ends_px[0]) < 2.0:
        raise RecordError(
            f"{src}: the two ends_px coincide ({ends_px.tolist()}); click the two different "
            "attachment points."
        )
    W, H = int(cam["width"]), int(cam["height"])
    for i, (x, y) in enumerate(ends_px):
        if not (-0.5 <= x <= W - 0.5 and -0.5 <= y <= H - 0.5):
            raise RecordError(
                f"{src}: end {i + 1} at ({x:g}, {y:g}) px lies outside the {W} x {H} image; "
                "pixels are (x = column, y = row) from the top-left pixel's centre."
            )

    ranges = _need(d, "ranges_m", src)
    ranges_m = _vec(ranges, 2, "ranges_m", src, "[31.0, 40.2]")
    if np.any(ranges_m <= 0):
        raise RecordError(
            f"{src}: 'ranges_m' must be positive distances in metres, got {ranges!r}."
        )

    kw: dict[str, Any] = {}
    if "click_sigma_px" in d:
        kw["click_sigma_px"] = _num(d["click_sigma_px"], "click_sigma_px", src, positive=True)
    if "range_sigma_m" in d:
        rs = _vec(d["range_sigma_m"], 2, "range_sigma_m", src, "0.05 or [0.05, 0.05]")
        if np.any(rs < 0):
            raise RecordError(f"{src}: 'range_sigma_m' must not be negative.")
        kw["range_sigma_m"] = rs
    if "range_scale_sigma" in d:
        kw["range_scale_sigma"] = _num(
            d["range_scale_sigma"], "range_scale_sigma", src, nonneg=True
        )
    if "wire_bias_px" in d:
        kw["wire_bias_px"] = _num(d["wire_bias_px"], "wire_bias_px", src, nonneg=True)
    for key in ("roll_deg", "pitch_deg"):
        if key in d:
            kw[key] = _num(d[key], key, src)
    if "level_sigma_deg" in d:
        ls = _vec(
            d["level_sigma_deg"], 2, "level_sigma_deg", src, "0.2 or [0.2, 0.2] (roll, pitch)"
        )
        if np.any(ls < 0):
            raise RecordError(f"{src}: 'level_sigma_deg' must not be negative.")
        kw["level_sigma_deg"] = ls
    grid = d.get("pixel_grid", cam.get("pixel_grid", "displayed"))
    if grid not in ("displayed", "stored"):
        raise RecordError(f"{src}: 'pixel_grid' must be 'displayed' or 'stored', got {grid!r}.")
    truth = d.get("truth")
    if truth is not None and not isinstance(truth, dict):
        raise RecordError(f"{src}: 'truth' must be an object like {{\"sag_m\": 3.193}}.")
    name = d.get("name") or (
        Path(source).stem if source else (image_path.stem if image_path else "record")
    )
    return Record(
        image_path=image_path,
        camera={k: v for k, v in cam.items()},
        ends_px=ends_px,
        ranges_m=ranges_m,
        camera_std=camera_std,
        pixel_grid=grid,
        name=str(name),
        source=Path(source) if source else None,
        truth=truth,
        **kw,
    )


def load_record(path: str | os.PathLike) -> Record:
    """Read and validate a record JSON file."""
    path = Path(path)
    if not path.is_file():
        raise RecordError(f"record file not found: {path}")
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except json.JSONDecodeError as e:
        raise RecordError(f"{path}: not valid JSON ({e}).") from None
    except UnicodeDecodeError:
        raise RecordError(f"{path}: not a text (JSON) file.") from None
    return record_from_dict(d, base_dir=path.parent, source=path)
