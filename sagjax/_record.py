"""Measurement records: everything a crew collects for one span, validated.

A record is a JSON object (see README) with the photo, the camera, the two
clicked attachment points, the two laser ranges and the stated uncertainties.
`load_record` turns it into a `Record` or raises `RecordError` with a message
that names the field and says what to do.

Three kinds of check, in this order:

- **types**: a missing required field, a string where a number belongs, NaN
  or infinity: refused, naming the field and the expected type;
- **plausibility** (`LIMITS`, the one table of physical limits): a value
  outside `Limit.hard` cannot be physical (millimetres typed as metres, a
  sigma of 1e9) and is refused naming the field, the value, the plausible
  range and what to do; a value outside `Limit.usual` is measured, with a
  warning;
- **unknown fields**: ignored, with a warning naming the field and the known
  field it probably meant.

Warnings are data, never dropped: `Record.warnings`, then
`Measurement.warnings` (and "warnings" in its JSON), and one stderr line each
from the command line. A `RecordError` carries the warnings found before it
in `.warnings`.

The implied span (clicks and ranges through the camera) needs the camera in
the photo's pixel grid, which is known only once the photo's EXIF orientation
is read: `check_geometry` runs then, from `measure`.
"""

from __future__ import annotations

import difflib
import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ._camera import PARAM_NAMES, CameraError, camera_std_from_dict, read_camera_dict

__all__ = [
    "Record",
    "RecordError",
    "Limit",
    "LIMITS",
    "KNOWN_FIELDS",
    "load_record",
    "record_from_dict",
    "check_geometry",
    "DEFAULTS",
    "default_wire_bias_px",
    "load_records",
    "records_from_dict",
    "CONDUCTOR_ENTRY_FIELDS",
]


class RecordError(ValueError):
    """A measurement record is missing something or holds a wrong value.

    `warnings`: what validation had found (unknown fields, unusual values)
    before it met the error, so that a refused record still reports them.
    """

    def __init__(self, message: str, warnings: tuple[str, ...] = ()):
        super().__init__(message)
        self.warnings = tuple(warnings)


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
    # wire centreline along the span (a line or an edge running close beside
    # the wire, an asymmetric profile, blur and JPEG), a Type B input, read
    # from the photo's own evidence: b = hypot(c_blur x lsf std, c_scatter x
    # RMS of the wire points about the fitted curve). The scatter is what a
    # neighbour merging with the wire, background edges and a profile the
    # ridge filter mislocates leave behind; the part of the same disturbance
    # shaped like the curve's own low-order modes is absorbed by the fit and
    # invisible in the residuals, and is taken to be of the same order. The
    # floor in blur units is the localisation error of a clean, high-SNR
    # wire. Chosen on the coverage trials of family 1 seed 6 (400 intervals;
    # seed 5 checked), reported on fresh seeds and on family 2
    # (benchmarks/results/coverage*.md); it replaced a fixed share of the
    # image's longer side (1.5e-4), which padded clean scenes and starved
    # crowded ones. A record's `wire_bias_px` overrides it.
    "wire_bias_blur_share": 0.05,
    "wire_bias_per_scatter": 1.5,
    # A tripod's height measured with a tape, on ground that is level with the
    # camera's foot only to a few centimetres.
    "camera_height_sigma_m": 0.05,
}


def default_wire_bias_px(scatter_px: float, lsf_std_px: float) -> float:
    """The default systematic wire-localisation error (px) of a fitted wire
    whose points scatter `scatter_px` (RMS) about the curve and whose
    line-spread std is `lsf_std_px` (see DEFAULTS)."""
    scatter = float(scatter_px) if np.isfinite(scatter_px) else 0.0
    lsf = float(lsf_std_px) if np.isfinite(lsf_std_px) else 0.0
    return float(
        np.hypot(
            DEFAULTS["wire_bias_blur_share"] * lsf, DEFAULTS["wire_bias_per_scatter"] * scatter
        )
    )


# ----------------------------------------------------------------------------
# Physical plausibility: the one table of limits.


@dataclass(frozen=True)
class Limit:
    """Plausible values of one input quantity.

    Outside `hard` (closed interval; `hard_low_open`: the lower end itself is
    refused too) the record is refused with a `RecordError`; inside `hard` but
    outside `usual` it is measured with a warning. `None` means no such band.
    `why` is the physics behind the numbers, `fix` what a user should do.
    """

    unit: str
    hard: tuple[float, float] | None
    usual: tuple[float, float] | None
    why: str
    fix: str
    hard_low_open: bool = False


_INF = math.inf
_DIST_FIX = (
    "check the coefficients (OpenCV's order k1, k2, p1, p2, k3) and that they are this camera's"
)

LIMITS: dict[str, Limit] = {
    "ranges_m": Limit(
        "m",
        (0.3, 2000.0),
        (0.5, 300.0),
        "laser ranges from the camera to an attachment point: handheld rangefinders read from "
        "about 0.3 m to 2 km, and a conductor photographed from beyond 300 m is a hair in the frame",
        "give both ranges in metres",
    ),
    "range_sigma_m": Limit(
        "m",
        (0.0, 10.0),
        (0.0, 1.0),
        "a rangefinder's standard uncertainty: a few mm (survey) to a few cm (consumer)",
        "give the rangefinder's standard uncertainty in metres",
    ),
    "range_sigma_share": Limit(
        "of the range",
        (0.0, 0.25),
        (0.0, 0.05),
        "a range known to worse than a quarter of itself does not locate the attachment point",
        "check range_sigma_m against ranges_m (both in metres)",
    ),
    "range_scale_sigma": Limit(
        "",
        (0.0, 0.1),
        (0.0, 0.01),
        "a rangefinder's relative scale error is 1e-4 to 1e-3 (a fraction, not per cent)",
        "give it as a fraction (0.001 for 0.1 %)",
    ),
    "click_sigma_px": Limit(
        "px",
        (0.0, _INF),
        (0.1, 10.0),
        "a clicked attachment point is good to a few pixels, rarely better than a few tenths",
        "give the clicks' standard uncertainty in pixels (default 2)",
        hard_low_open=True,
    ),
    "click_sigma_share": Limit(
        "of the image's longer side",
        (0.0, 0.05),
        None,
        "the refinement lets an end move by 3 click sigmas: beyond 5 % of the frame the clicks "
        "would not say where the wire ends",
        "give the clicks' standard uncertainty in pixels of this photo",
    ),
    "roll_deg": Limit(
        "deg",
        (-45.0, 45.0),
        (-10.0, 10.0),
        "the phone's roll about its optical axis: a span photo is held level within a few "
        "degrees, and beyond 45 deg the photo is in the other orientation (EXIF)",
        "give the accelerometer's roll in degrees (0 for a levelled tripod)",
    ),
    "pitch_deg": Limit(
        "deg",
        (-80.0, 80.0),
        (-60.0, 60.0),
        "the phone's pitch (> 0 looks up): beyond 80 deg the camera looks straight up or down "
        "and no span has both ends in view",
        "give the accelerometer's pitch in degrees (0 for a levelled tripod)",
    ),
    "level_sigma_deg": Limit(
        "deg",
        (0.0, 10.0),
        (0.0, 2.0),
        "a phone accelerometer levels to a few tenths of a degree; beyond 10 deg the vertical "
        "is not known at all",
        "give the levelling uncertainty in degrees (default 0.2)",
    ),
    "wire_bias_px": Limit(
        "px",
        (0.0, 10.0),
        (0.0, 3.0),
        "a systematic offset of the located wire centreline: the default is read from the "
        "photo (1.5 x the wire points' scatter about the curve, at least 0.05 blur std)",
        "leave it out to use the default",
    ),
    "camera_size_px": Limit(
        "px",
        (32.0, 40000.0),
        None,
        "the calibrated image size: phone photos are 1000-16000 px a side",
        "give the width and height of the photo in pixels",
    ),
    "field_of_view_deg": Limit(
        "deg",
        (5.0, 150.0),
        (8.0, 125.0),
        "the field of view across the image implied by fx / fy and the width / height: phone "
        "cameras span about 8 deg (periscope telephoto) to 120 deg (ultra-wide); a focal length "
        "in mm, or one for another image size, falls outside",
        "give fx and fy in pixels of this image size (OpenCV's camera matrix)",
    ),
    "focal_aspect": Limit(
        "",
        (0.5, 2.0),
        (0.98, 1.02),
        "fx / fy: phone pixels are square, so calibrations give fx and fy within a few parts "
        "per thousand",
        "check fx and fy",
    ),
    "principal_point_offset": Limit(
        "of the image side",
        (-0.5, 0.5),
        (-0.1, 0.1),
        "(cx - image centre) / width and the same for cy: the principal point lies within a "
        "few per cent of the image centre, and always inside the image",
        "give cx, cy in pixels of this image (OpenCV's camera matrix)",
    ),
    "dist_k1": Limit(
        "", (-5.0, 5.0), (-1.0, 1.0), "OpenCV's k1 is below 0.5 in size for phone lenses", _DIST_FIX
    ),
    "dist_k2": Limit(
        "", (-50.0, 50.0), (-2.0, 2.0), "OpenCV's k2 is below 1 in size for phone lenses", _DIST_FIX
    ),
    "dist_k3": Limit(
        "",
        (-500.0, 500.0),
        (-10.0, 10.0),
        "OpenCV's k3 is below a few in size for phone lenses",
        _DIST_FIX,
    ),
    "dist_p": Limit(
        "",
        (-0.2, 0.2),
        (-0.02, 0.02),
        "OpenCV's tangential p1, p2 are below 0.01 for phone lenses",
        _DIST_FIX,
    ),
    "camera_std_focal_share": Limit(
        "of the focal length",
        (0.0, 0.5),
        (0.0, 0.05),
        "the calibration's standard deviation of fx and fy: a fraction of a per cent of them",
        "give camera_std in pixels",
    ),
    "camera_std_centre_share": Limit(
        "of the image side",
        (0.0, 0.5),
        (0.0, 0.05),
        "the calibration's standard deviation of cx and cy: a few pixels",
        "give camera_std in pixels",
    ),
    "camera_std_k": Limit(
        "",
        (0.0, 10.0),
        (0.0, 1.0),
        "the calibration's standard deviation of k1, k2, k3",
        "check camera_std",
    ),
    "camera_std_p": Limit(
        "",
        (0.0, 1.0),
        (0.0, 0.05),
        "the calibration's standard deviation of p1, p2",
        "check camera_std",
    ),
    "end_border_click_sigmas": Limit(
        "click sigmas",
        None,
        (3.0, _INF),
        "distance of a clicked end from the image border: the refinement may move an end by 3 "
        "click sigmas, and an insulator at the edge of the frame is often cut off",
        "frame the span with both insulators well inside the photo",
    ),
    "span_m": Limit(
        "m",
        (0.2, 2000.0),
        (0.5, 1000.0),
        "the horizontal span implied by the clicks, the ranges and the camera: lab threads ~1 m, "
        "distribution spans 30-100 m, transmission spans 200-500 m, river crossings up to ~2 km",
        "check ranges_m (metres, same order as ends_px), ends_px and the camera",
    ),
    "chord_slope_deg": Limit(
        "deg",
        (0.0, 80.0),
        (0.0, 40.0),
        "the chord's slope between the attachment points implied by the clicks, ranges and "
        "levelling: spans rarely climb more than 30-40 deg; near 90 one end is above the other",
        "check roll_deg / pitch_deg and ranges_m",
    ),
    "camera_height_m": Limit(
        "m",
        (0.0, 200.0),
        (0.2, 5.0),
        "the camera's optical centre above level ground: a hand or a tripod holds it 1-2 m up; "
        "a roof or a bucket truck a few metres more",
        "give the height of the camera above the ground in metres",
    ),
    "camera_height_sigma_m": Limit(
        "m",
        (0.0, 10.0),
        (0.0, 0.5),
        "the standard uncertainty of the camera's height and of the ground's levelness",
        "give it in metres (default 0.05)",
    ),
    "mass_kg_per_m": Limit(
        "kg/m",
        (0.0, 100.0),
        (0.05, 5.0),
        "a bare overhead conductor weighs 0.05 kg/m (small copper) to about 4 kg/m (large "
        "transmission ACSR)",
        "give the conductor's mass per metre in kg/m from its data sheet",
        hard_low_open=True,
    ),
    "mass_sigma_share": Limit(
        "of the mass",
        (0.0, 0.5),
        (0.0, 0.05),
        "a data sheet's mass per metre is good to about 1-2 %",
        "give mass_sigma_kg_per_m in kg/m",
    ),
    "view_angle_deg": Limit(
        "deg",
        None,
        (15.0, 90.0),
        "the angle between the chord and the line of sight: below 15 deg the span runs almost "
        "along the line of sight, so the range difference makes most of the span and a small "
        "range error moves the sag a lot",
        "check the ranges' values and that they are in the order of ends_px; a more frontal "
        "photo measures better",
    ),
}
"""Physical plausibility limits of the record's inputs (see `Limit`)."""


KNOWN_FIELDS: tuple[str, ...] = (
    "image",
    "camera",
    "ends_px",
    "ranges_m",
    "click_sigma_px",
    "range_sigma_m",
    "range_scale_sigma",
    "roll_deg",
    "pitch_deg",
    "level_sigma_deg",
    "wire_bias_px",
    "camera_std",
    "pixel_grid",
    "name",
    "truth",
    "ground",
    "conductor",
    "conductors",
)
"""The record's fields (README, "The measurement record"); others are ignored with a warning."""

# Fields of a camera object or file (README; `sagjax calibrate` writes the last ones).
_CAMERA_FIELDS = (
    "fx",
    "fy",
    "cx",
    "cy",
    "width",
    "height",
    "dist",
    "std",
    "pixel_grid",
    "rms_reprojection_px",
    "calibration",
)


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
    wire_bias_px: float | None = None  # None: default_wire_bias_px(the fitted wire's scatter, blur)
    pixel_grid: str = "displayed"
    name: str = ""
    source: Path | None = None
    truth: dict[str, Any] | None = None
    # Unknown fields and unusual values, one human-readable line each.
    warnings: tuple[str, ...] = ()
    # Clearance and tension inputs (`sagjax._engineering`), None when not given.
    ground: Any = None  # _engineering.Ground
    conductor_type: Any = None  # _engineering.ConductorType
    # The conductor's "name" in a multi-conductor record's "conductors" list.
    conductor_name: str | None = None

    def with_(self, **kw) -> Record:
        return replace(self, **kw)


# ----------------------------------------------------------------------------
# Small checkers. `src` names the record in messages; `warns` collects warnings.


def _describe(v) -> str:
    """A value as a user would recognise it in their JSON."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f"the text {v!r}"
    if isinstance(v, float) and math.isnan(v):
        return "NaN"
    if isinstance(v, float) and math.isinf(v):
        return "Infinity" if v > 0 else "-Infinity"
    if isinstance(v, dict):
        return "an object"
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


def _kind(v) -> str:
    """The JSON kind of a value, for "expected an object, got ..." messages."""
    if v is None or isinstance(v, bool):
        return _describe(v)
    if isinstance(v, int | float):
        return f"the number {_describe(v)}"
    names = {str: "a text", list: "a list", dict: "an object"}
    return names.get(type(v), type(v).__name__)


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def _close(key: str, known) -> str | None:
    """The known name `key` is probably a misspelling of, if one is close."""
    lower = {k.lower(): k for k in known}
    hit = difflib.get_close_matches(str(key).lower(), list(lower), n=1, cutoff=0.6)
    return lower[hit[0]] if hit else None


def _need(d: dict, key: str, src: str):
    if key not in d:
        unknown = [k for k in d if k not in KNOWN_FIELDS]
        typo = next((k for k in unknown if _close(k, [key])), None)
        hint = f" The record has '{typo}': a misspelling of '{key}'?" if typo else ""
        raise RecordError(
            f"{src}: missing field '{key}'.{hint} See the README for the record format."
        )
    return d[key]


def _num(v, name: str, src: str, unit: str = "") -> float:
    """A finite number (int or float, not bool), else a RecordError naming the field."""
    ok = not isinstance(v, bool) and isinstance(v, (int, float))
    if ok:
        try:
            x = float(v)
        except OverflowError:  # a JSON integer too large for a float
            ok = False
        else:
            ok = math.isfinite(x)
    if not ok:
        what = f" ({unit})" if unit else ""
        raise RecordError(f"{src}: '{name}' must be a finite number{what}, got {_describe(v)}.")
    return x


def _vec(v, n: int, name: str, src: str, example: str, scalar_ok: bool = True) -> np.ndarray:
    """`n` finite numbers (with `scalar_ok`, a single number stands for both when n == 2)."""
    if (
        isinstance(v, bool)
        or isinstance(v, str | dict)
        or v is None
        or (not scalar_ok and not isinstance(v, list | tuple))
    ):
        raise RecordError(f"{src}: '{name}' must be numbers like {example}, got {_describe(v)}.")
    items = v if isinstance(v, list | tuple) else [v]
    if any(isinstance(x, bool | str | dict | list | tuple) or x is None for x in items):
        raise RecordError(f"{src}: '{name}' must be numbers like {example}, got {_describe(v)}.")
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise RecordError(
            f"{src}: '{name}' must be numbers like {example}, got {_describe(v)}."
        ) from None
    if a.shape != (n,) and not (a.ndim == 0 and n == 2):
        raise RecordError(
            f"{src}: '{name}' must hold {n} numbers like {example}, got {_describe(v)}."
        )
    if a.ndim == 0:
        a = np.full(2, float(a))
    if not np.all(np.isfinite(a)):
        raise RecordError(f"{src}: '{name}' must be finite numbers, got {_describe(v)}.")
    return a


def _unit_slip(value: float, key: str) -> str:
    """A hint when a metres value is off by a unit factor (mm or km typed as m)."""
    lo, hi = LIMITS[key].hard
    if value > hi and lo <= value / 1000 <= hi:
        return f" Millimetres typed as metres? {_fmt(value)} mm is {_fmt(value / 1000)} m."
    if 0 < value < lo and lo <= value * 1000 <= hi:
        return f" Kilometres typed as metres? {_fmt(value)} km is {_fmt(value * 1000)} m."
    return ""


def _limit(
    value: float,
    key: str,
    src: str,
    warns: list[str],
    *,
    name: str | None = None,
    shown: str | None = None,
    hint: str = "",
) -> None:
    """Refuse `value` outside LIMITS[key].hard, warn outside .usual.

    `name` is the field as the user wrote it (default `key`); `shown` the
    value as text, for quantities derived from several fields.
    """
    lim = LIMITS[key]
    name = name or key
    unit = f" {lim.unit}" if lim.unit else ""
    text = shown or f"{_fmt(value)}{unit}"
    if lim.hard is not None:
        lo, hi = lim.hard
        low_bad = value <= lo if lim.hard_low_open else value < lo
        if low_bad or value > hi:
            span = f"> {_fmt(lo)}" if hi == _INF else f"{_fmt(lo)} to {_fmt(hi)}"
            if lim.hard_low_open and hi != _INF:
                span = f"above {_fmt(lo)} up to {_fmt(hi)}"
            fix = f" {lim.fix[:1].upper()}{lim.fix[1:]}." if lim.fix else ""
            raise RecordError(
                f"{src}: '{name}' = {text} is outside the plausible range ({span}{unit}): "
                f"{lim.why}.{hint}{fix}"
            )
    if lim.usual is not None:
        lo, hi = lim.usual
        if not lo <= value <= hi:
            span = f"at least {_fmt(lo)}" if hi == _INF else f"{_fmt(lo)} to {_fmt(hi)}"
            warns.append(
                f"'{name}' = {text} is unusual (usually {span}{unit}: {lim.why}); "
                f"measured as given, check it.{hint}"
            )


# ----------------------------------------------------------------------------
# The record.


def _check_camera(cam: dict, src: str, warns: list[str]) -> None:
    """Plausibility of a camera dict that `camera_from_dict` has accepted."""
    for key in cam:
        if key not in _CAMERA_FIELDS:
            close = _close(key, _CAMERA_FIELDS)
            hint = (
                f"; did you mean '{close}'?" if close else f" (known: {', '.join(_CAMERA_FIELDS)})."
            )
            warns.append(f"camera '{key}': unknown field, ignored{hint}")
    W, H = float(cam["width"]), float(cam["height"])
    for axis, size in (("width", W), ("height", H)):
        _limit(size, "camera_size_px", src, warns, name=f"camera {axis}")
    fx, fy, cx, cy = (float(cam[k]) for k in ("fx", "fy", "cx", "cy"))
    for f, size, axis in ((fx, W, "fx"), (fy, H, "fy")):
        fov = math.degrees(2 * math.atan(size / 2 / f))
        across = "width" if axis == "fx" else "height"
        _limit(
            fov,
            "field_of_view_deg",
            src,
            warns,
            name=f"camera {axis}",
            shown=f"{_fmt(f)} px (a field of view of {fov:.3g} deg across the {across} of {size:g} px)",
        )
    _limit(fx / fy, "focal_aspect", src, warns, name="camera fx / fy")
    for c, size, axis in ((cx, W, "cx"), (cy, H, "cy")):
        off = (c - (size - 1) / 2) / size
        _limit(
            off,
            "principal_point_offset",
            src,
            warns,
            name=f"camera {axis}",
            shown=f"{_fmt(c)} px ({100 * off:+.3g} % of the {size:g} px side from the centre)",
        )
    raw = cam.get("dist", [0.0] * 5)
    if any(isinstance(x, bool) or not isinstance(x, int | float) for x in raw):
        # camera_from_dict takes anything float() takes ("0.1", true): not in a record.
        raise RecordError(f"{src}: camera 'dist' entries must be numbers, got {_describe(raw)}.")
    dist = [float(x) for x in raw] + [0.0]
    k1, k2, p1, p2, k3 = dist[:5]
    for key, v, name in (
        ("dist_k1", k1, "camera dist k1"),
        ("dist_k2", k2, "camera dist k2"),
        ("dist_p", p1, "camera dist p1"),
        ("dist_p", p2, "camera dist p2"),
        ("dist_k3", k3, "camera dist k3"),
    ):
        _limit(v, key, src, warns, name=name)
    # The radial model r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6) must be invertible
    # out to the image corners: where it folds back, two directions land on one
    # pixel and undistortion has no answer (coefficients for another model, or
    # fitted beyond the calibration images).
    corners = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5], [W - 0.5, H - 0.5]])
    rd_max = float(np.max(np.hypot((corners[:, 0] - cx) / fx, (corners[:, 1] - cy) / fy)))
    r = np.linspace(0.0, 4.0 * rd_max, 4001)
    r2 = r * r
    rd = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
    slope = 1 + r2 * (3 * k1 + r2 * (5 * k2 + r2 * 7 * k3))
    fold = np.flatnonzero(slope <= 0)
    reach = float(rd[fold[0]]) if fold.size else float(rd[-1])
    if reach < rd_max:
        raise RecordError(
            f"{src}: camera 'dist' = {_describe(cam.get('dist'))} folds back inside the image: "
            f"the lens model turns round at {100 * reach / rd_max:.0f} % of the way to the image "
            "corners, so pixels there have no unique direction. Check the coefficients "
            "(OpenCV's order k1, k2, p1, p2, k3) and that they are for this camera."
        )


def _check_camera_std(std: np.ndarray, cam: dict, src: str, warns: list[str]) -> None:
    f = {"fx": float(cam["fx"]), "fy": float(cam["fy"])}
    side = {"cx": float(cam["width"]), "cy": float(cam["height"])}
    for name, v in zip(PARAM_NAMES, std, strict=True):
        label = f"camera_std {name}"
        if name in f:
            _limit(
                v / f[name],
                "camera_std_focal_share",
                src,
                warns,
                name=label,
                shown=f"{_fmt(v)} px ({100 * v / f[name]:.3g} % of {name})",
            )
        elif name in side:
            _limit(
                v / side[name],
                "camera_std_centre_share",
                src,
                warns,
                name=label,
                shown=f"{_fmt(v)} px ({100 * v / side[name]:.3g} % of the image side)",
            )
        else:
            _limit(
                v,
                "camera_std_p" if name.startswith("p") else "camera_std_k",
                src,
                warns,
                name=label,
            )


def _read_camera(cam_path: Path, src: str) -> dict:
    try:
        cam = read_camera_dict(cam_path)
    except CameraError:
        raise
    except UnicodeDecodeError:
        raise RecordError(f"{src}: camera file {cam_path} is not a text (JSON) file.") from None
    except (
        Exception
    ) as e:  # OpenCV's FileStorage raises cv2.error / SystemError on damaged YAML/XML
        why = (
            "OpenCV could not parse it"
            if cam_path.suffix.lower() in (".yml", ".yaml", ".xml")
            else f"{type(e).__name__}: {e}"
        )
        raise RecordError(
            f"{src}: cannot read the camera file {cam_path} ({why}). It must be the JSON that "
            "`sagjax calibrate` writes, or OpenCV FileStorage YAML/XML with camera_matrix, "
            "distortion_coefficients, image_width and image_height."
        ) from None
    if not isinstance(cam, dict):
        raise RecordError(
            f"{src}: camera file {cam_path} must hold an object with fx, fy, cx, cy, width, "
            f"height, got {_kind(cam)}."
        )
    return cam


def _ends_inside(ends_px: np.ndarray, W: int, H: int) -> np.ndarray:
    x, y = ends_px[:, 0], ends_px[:, 1]
    return (x >= -0.5) & (x <= W - 0.5) & (y >= -0.5) & (y <= H - 0.5)


def _outside_message(src: str, i: int, xy, W: int, H: int) -> str:
    return (
        f"{src}: end {i + 1} at ({xy[0]:g}, {xy[1]:g}) px lies outside the {W} x {H} image; "
        "pixels are (x = column, y = row) from the top-left pixel's centre."
    )


def record_from_dict(d: dict[str, Any], base_dir: str | os.PathLike = ".", source=None) -> Record:
    """Validate a record dict; relative paths are resolved against `base_dir`.

    **Raises:** `RecordError` naming the field, for a missing field, a wrong
    type, or a value outside `LIMITS` (hard); its `.warnings` holds the
    warnings found so far. Unknown fields and unusual values end up in
    `Record.warnings`.
    """
    src = str(source) if source else "record"
    if not isinstance(d, dict):
        raise RecordError(
            f"{src}: a record must be a JSON object {{...}} (see the README), got {_kind(d)}."
        )
    warns: list[str] = []
    try:
        rec = _parse(d, Path(base_dir), src, source, warns)
    except RecordError as e:
        if not e.warnings and warns:
            e.warnings = tuple(warns)
        raise
    return rec.with_(warnings=tuple(warns))


def _sub_fields(obj: dict, known: tuple[str, ...], where: str, warns: list[str]) -> None:
    for key in obj:
        if key not in known:
            close = _close(key, known)
            hint = f"; did you mean '{close}'?" if close else f" (known: {', '.join(known)})."
            warns.append(f"{where} '{key}': unknown field, ignored{hint}")


_GROUND_FIELDS = (
    "camera_height_m",
    "camera_height_sigma_m",
    "point_px",
    "range_m",
    "range_sigma_m",
)


def _ground(g, src: str, warns: list[str], W: int, H: int, ranges_m, kw):
    """The record's "ground": level ground `camera_height_m` below the camera,
    or a clicked ground point `point_px` with its laser range `range_m`."""
    from ._engineering import Ground

    example = '{"camera_height_m": 1.5} or {"point_px": [960, 1400], "range_m": 21.3}'
    if not isinstance(g, dict):
        raise RecordError(f"{src}: 'ground' must be an object like {example}, got {_kind(g)}.")
    _sub_fields(g, _GROUND_FIELDS, "ground", warns)
    has_h, has_p = "camera_height_m" in g, "point_px" in g or "range_m" in g
    if has_h == has_p:
        raise RecordError(
            f"{src}: 'ground' needs either 'camera_height_m' (level ground under the camera) or "
            f"'point_px' with 'range_m' (a clicked ground point), not {'both' if has_h else 'neither'}"
            f"; e.g. {example}."
        )
    if has_h:
        h = _num(g["camera_height_m"], "ground camera_height_m", src, "m")
        _limit(h, "camera_height_m", src, warns, name="ground camera_height_m")
        s = DEFAULTS["camera_height_sigma_m"]
        if "camera_height_sigma_m" in g:
            s = _num(g["camera_height_sigma_m"], "ground camera_height_sigma_m", src, "m")
            _limit(s, "camera_height_sigma_m", src, warns, name="ground camera_height_sigma_m")
        return Ground("camera_height", camera_height_m=h, camera_height_sigma_m=s)
    if "point_px" not in g or "range_m" not in g:
        raise RecordError(
            f"{src}: a ground point needs both 'point_px' [x, y] and its laser range 'range_m'."
        )
    p = _vec(g["point_px"], 2, "ground point_px", src, "[960.0, 1400.5]", scalar_ok=False)
    if not np.all(_ends_inside(p[None], W, H) | _ends_inside(p[None], H, W)):
        raise RecordError(
            f"{src}: 'ground point_px' ({p[0]:g}, {p[1]:g}) px lies outside the {W} x {H} image."
        )
    r = _num(g["range_m"], "ground range_m", src, "m")
    _limit(r, "ranges_m", src, warns, name="ground range_m", hint=_unit_slip(r, "ranges_m"))
    rs = float(np.mean(kw.get("range_sigma_m", [DEFAULTS["range_sigma_m"]])))
    if "range_sigma_m" in g:
        rs = _num(g["range_sigma_m"], "ground range_sigma_m", src, "m")
        _limit(rs, "range_sigma_m", src, warns, name="ground range_sigma_m")
    return Ground("point", point_px=(float(p[0]), float(p[1])), range_m=r, range_sigma_m=rs)


_CONDUCTOR_FIELDS = ("name", "mass_kg_per_m", "mass_sigma_kg_per_m")


def _conductor_type(c, src: str, warns: list[str]):
    """The record's "conductor": {"mass_kg_per_m": m} or {"name": "ACSR Drake"}."""
    from ._engineering import CONDUCTORS, ConductorType, conductor_by_name

    names = ", ".join(CONDUCTORS)
    if not isinstance(c, dict):
        raise RecordError(
            f"{src}: 'conductor' must be an object like {{\"mass_kg_per_m\": 1.628}} or "
            f'{{"name": "ACSR Drake"}}, got {_kind(c)}.'
        )
    _sub_fields(c, _CONDUCTOR_FIELDS, "conductor", warns)
    name = None
    if "mass_kg_per_m" in c:
        m = _num(c["mass_kg_per_m"], "conductor mass_kg_per_m", src, "kg/m")
        _limit(m, "mass_kg_per_m", src, warns, name="conductor mass_kg_per_m")
        if "name" in c:
            name = str(c["name"])
    elif "name" in c:
        hit = conductor_by_name(c["name"])
        if hit is None:
            raise RecordError(
                f"{src}: conductor {c['name']!r} is not in the built-in table ({names}); give "
                "its 'mass_kg_per_m' from the data sheet instead."
            )
        name, m = hit
    else:
        raise RecordError(
            f"{src}: 'conductor' needs 'mass_kg_per_m' (kg/m) or a 'name' from the built-in "
            f"table ({names})."
        )
    s = 0.0
    if "mass_sigma_kg_per_m" in c:
        s = _num(c["mass_sigma_kg_per_m"], "conductor mass_sigma_kg_per_m", src, "kg/m")
        if s < 0:
            raise RecordError(f"{src}: 'conductor mass_sigma_kg_per_m' must not be negative.")
        _limit(
            s / m,
            "mass_sigma_share",
            src,
            warns,
            name="conductor mass_sigma_kg_per_m",
            shown=f"{_fmt(s)} kg/m ({100 * s / m:.3g} % of {_fmt(m)} kg/m)",
        )
    return ConductorType(mass_kg_per_m=m, mass_sigma_kg_per_m=s, name=name)


def _parse(d: dict, base: Path, src: str, source, warns: list[str]) -> Record:
    if "conductors" in d:
        raise RecordError(
            f"{src}: this record lists several conductors ('conductors'); read it with "
            "sagjax.load_records and measure it with sagjax.measure_photo (the command line "
            "does both)."
        )
    for key in d:
        if key not in KNOWN_FIELDS:
            close = _close(key, KNOWN_FIELDS)
            hint = f"; did you mean '{close}'?" if close else " (see the README for the fields)."
            warns.append(f"'{key}': unknown field, ignored{hint}")

    image = _need(d, "image", src)
    if image is None:
        # Allowed for in-memory use: measure(record, image=array).
        image_path = None
    elif not isinstance(image, str) or not image:
        raise RecordError(
            f"{src}: 'image' must be a file name (relative to the record's folder), "
            f"got {_describe(image)}."
        )
    else:
        image_path = Path(image) if os.path.isabs(image) else base / image

    cam = _need(d, "camera", src)
    try:
        if isinstance(cam, str):
            if not cam:
                raise RecordError(f"{src}: 'camera' is empty; give a camera object or file path.")
            cam_path = Path(cam) if os.path.isabs(cam) else base / cam
            cam = _read_camera(cam_path, src)
        elif not isinstance(cam, dict):
            raise RecordError(
                f"{src}: 'camera' must be an object or a camera file path, got {_describe(cam)}."
            )
        camera_std = camera_std_from_dict(cam)
        if "camera_std" in d:
            if not isinstance(d["camera_std"], dict):
                raise RecordError(
                    f'{src}: \'camera_std\' must be an object like {{"fx": 3.1, "cx": 1.2}}, '
                    f"got {_describe(d['camera_std'])}."
                )
            camera_std = camera_std_from_dict({"std": d["camera_std"]})
        from ._camera import camera_from_dict

        camera_from_dict(cam, where=f"{src}: camera")  # validate now, clear message
    except CameraError as e:
        msg = str(e)
        raise RecordError(msg if msg.startswith(src) else f"{src}: {msg}") from None
    _check_camera(cam, src, warns)
    if camera_std is not None:
        _check_camera_std(camera_std, cam, src, warns)

    ends = _need(d, "ends_px", src)
    ends_px = None
    if isinstance(ends, list) and all(
        isinstance(p, list)
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p)
        for p in ends
    ):
        try:
            ends_px = np.asarray(ends, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            ends_px = None
    if ends_px is None or ends_px.shape != (2, 2) or not np.all(np.isfinite(ends_px)):
        raise RecordError(
            f"{src}: 'ends_px' must be two [x, y] pixel pairs like [[412.0, 1630.5], "
            f"[5301.2, 1588.0]], got {_describe(ends)}."
        )
    if np.linalg.norm(ends_px[1] - ends_px[0]) < 2.0:
        raise RecordError(
            f"{src}: the two ends_px coincide ({ends_px.tolist()}); click the two different "
            "attachment points."
        )
    grid = d.get("pixel_grid", cam.get("pixel_grid", "displayed"))
    if not isinstance(grid, str) or grid not in ("displayed", "stored"):
        raise RecordError(
            f"{src}: 'pixel_grid' must be 'displayed' or 'stored', got {_describe(grid)}."
        )
    W, H = int(cam["width"]), int(cam["height"])
    inside = _ends_inside(ends_px, W, H)
    # A camera calibrated on the stored grid of a turned photo is converted to
    # the displayed grid once the photo's EXIF orientation is read (measure),
    # so clicks on the displayed photo may fit the transposed size; the final
    # check against the converted camera is check_geometry's.
    if grid == "displayed":
        inside |= _ends_inside(ends_px, H, W)
    if not np.all(inside):
        i = int(np.flatnonzero(~inside)[0])
        raise RecordError(_outside_message(src, i, ends_px[i], W, H))

    ranges = _need(d, "ranges_m", src)
    ranges_m = _vec(ranges, 2, "ranges_m", src, "[31.0, 40.2]", scalar_ok=False)
    for i, r in enumerate(ranges_m):
        if r <= 0:
            raise RecordError(
                f"{src}: 'ranges_m' must be positive distances in metres, got {_describe(ranges)}."
            )
        _limit(r, "ranges_m", src, warns, name=f"ranges_m[{i + 1}]", hint=_unit_slip(r, "ranges_m"))

    kw: dict[str, Any] = {}
    if "click_sigma_px" in d:
        s = _num(d["click_sigma_px"], "click_sigma_px", src, "px")
        _limit(s, "click_sigma_px", src, warns)
        side = max(W, H)
        _limit(
            s / side,
            "click_sigma_share",
            src,
            warns,
            name="click_sigma_px",
            shown=f"{_fmt(s)} px ({100 * s / side:.3g} % of the image's longer side, {side} px)",
        )
        kw["click_sigma_px"] = s
    if "range_sigma_m" in d:
        rs = _vec(d["range_sigma_m"], 2, "range_sigma_m", src, "0.05 or [0.05, 0.05]")
        for i, (s, r) in enumerate(zip(rs, ranges_m, strict=True)):
            name = f"range_sigma_m[{i + 1}]"
            if s < 0:
                raise RecordError(f"{src}: 'range_sigma_m' must not be negative, got {_fmt(s)}.")
            _limit(s, "range_sigma_m", src, warns, name=name)
            _limit(
                s / r,
                "range_sigma_share",
                src,
                warns,
                name=name,
                shown=f"{_fmt(s)} m ({100 * s / r:.3g} % of the {_fmt(r)} m range)",
            )
        kw["range_sigma_m"] = rs
    if "range_scale_sigma" in d:
        s = _num(d["range_scale_sigma"], "range_scale_sigma", src)
        if s < 0:
            raise RecordError(f"{src}: 'range_scale_sigma' must not be negative, got {_fmt(s)}.")
        _limit(s, "range_scale_sigma", src, warns)
        kw["range_scale_sigma"] = s
    if "wire_bias_px" in d:
        s = _num(d["wire_bias_px"], "wire_bias_px", src, "px")
        if s < 0:
            raise RecordError(f"{src}: 'wire_bias_px' must not be negative, got {_fmt(s)}.")
        _limit(s, "wire_bias_px", src, warns)
        kw["wire_bias_px"] = s
    for key in ("roll_deg", "pitch_deg"):
        if key in d:
            kw[key] = _num(d[key], key, src, "degrees")
            _limit(kw[key], key, src, warns)
    if "level_sigma_deg" in d:
        ls = _vec(
            d["level_sigma_deg"], 2, "level_sigma_deg", src, "0.2 or [0.2, 0.2] (roll, pitch)"
        )
        if np.any(ls < 0):
            raise RecordError(f"{src}: 'level_sigma_deg' must not be negative.")
        for i, s in enumerate(ls):
            _limit(
                s, "level_sigma_deg", src, warns, name=f"level_sigma_deg[{('roll', 'pitch')[i]}]"
            )
        kw["level_sigma_deg"] = ls
    if "ground" in d:
        kw["ground"] = _ground(d["ground"], src, warns, W, H, ranges_m, kw)
    if "conductor" in d:
        kw["conductor_type"] = _conductor_type(d["conductor"], src, warns)
    truth = d.get("truth")
    if truth is not None and not isinstance(truth, dict):
        raise RecordError(f"{src}: 'truth' must be an object like {{\"sag_m\": 3.193}}.")
    name = d.get("name")
    if name is not None and (isinstance(name, bool) or not isinstance(name, str | int | float)):
        raise RecordError(f"{src}: 'name' must be a text label, got {_describe(name)}.")
    name = (
        name
        if name not in (None, "")
        else (Path(source).stem if source else (image_path.stem if image_path else "record"))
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


def check_geometry(rec: Record, camera: dict[str, Any]) -> Record:
    """The checks that need the camera in the photo's pixel grid (`measure`
    calls this once the photo is read): both ends inside the image, away from
    its border, and the span that the clicks and ranges imply through the
    camera (`sagjax._geometry.span_summary`) within `LIMITS`.

    **Returns:** `rec` with any new warnings appended to `rec.warnings`.

    **Raises:** `RecordError` (carrying the record's warnings) outside the hard limits.
    """
    import jax

    from ._camera import camera_from_dict
    from ._geometry import span_summary

    src = str(rec.source) if rec.source else rec.name
    warns = list(rec.warnings)
    try:
        W, H = int(camera["width"]), int(camera["height"])
        inside = _ends_inside(rec.ends_px, W, H)
        if not np.all(inside):
            i = int(np.flatnonzero(~inside)[0])
            raise RecordError(_outside_message(src, i, rec.ends_px[i], W, H))
        for i, (x, y) in enumerate(rec.ends_px):
            gap = min(x + 0.5, W - 0.5 - x, y + 0.5, H - 0.5 - y)
            _limit(
                gap / rec.click_sigma_px,
                "end_border_click_sigmas",
                src,
                warns,
                name=f"ends_px[{i + 1}]",
                shown=(
                    f"({x:g}, {y:g}) px, {gap:.3g} px ({gap / rec.click_sigma_px:.2g} click "
                    "sigmas) from the image border"
                ),
            )
        with jax.enable_x64(True):
            s = span_summary(
                "parabola",
                camera_from_dict(camera),
                np.asarray(rec.ends_px, np.float64),
                np.asarray(rec.ranges_m, np.float64),
                0.0,
                float(rec.roll_deg),
                float(rec.pitch_deg),
            )
            span, dh, chord = (float(s[k]) for k in ("span_m", "height_difference_m", "chord_m"))
        r1, r2 = (float(r) for r in rec.ranges_m)
        implied = (
            f"(from ranges {_fmt(r1)} m and {_fmt(r2)} m and ends "
            f"{np.round(rec.ends_px, 1).tolist()} px through the camera)"
        )
        if not (math.isfinite(span) and math.isfinite(chord)):
            raise RecordError(
                f"{src}: the clicks and ranges give no finite span through this camera "
                f"{implied}; check the camera's distortion coefficients."
            )
        _limit(span, "span_m", src, warns, name="span", shown=f"{_fmt(span)} m {implied}")
        slope = math.degrees(math.atan2(abs(dh), span))
        _limit(
            slope,
            "chord_slope_deg",
            src,
            warns,
            name="chord slope",
            shown=f"{slope:.3g} deg (height difference {_fmt(dh)} m over a span of {_fmt(span)} m)",
        )
        # The chord's component along the line of sight to its midpoint is
        # (r2^2 - r1^2) / (2 |midpoint|) (the median formula); a range
        # difference close to the chord leaves the span nearly along the view.
        mid = 0.5 * math.sqrt(max(2 * r1 * r1 + 2 * r2 * r2 - chord * chord, 1e-300))
        along = abs(r2 * r2 - r1 * r1) / (2 * mid * chord)
        view = math.degrees(math.acos(min(along, 1.0)))
        _limit(
            view,
            "view_angle_deg",
            src,
            warns,
            name="view angle",
            shown=(
                f"{view:.3g} deg (the ranges differ by {_fmt(abs(r2 - r1))} m, "
                f"{100 * abs(r2 - r1) / chord:.3g} % of the {_fmt(chord)} m chord)"
            ),
        )
    except RecordError as e:
        raise RecordError(str(e), tuple(warns)) from None
    return rec.with_(warnings=tuple(warns))


def load_record(path: str | os.PathLike) -> Record:
    """Read and validate a record JSON file (see `record_from_dict`)."""
    path = Path(path)
    if not path.is_file():
        raise RecordError(
            f"{path}: record file not found" + ("" if not path.exists() else " (not a file)") + "."
        )
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except json.JSONDecodeError as e:
        raise RecordError(f"{path}: not valid JSON ({e}).") from None
    except UnicodeDecodeError:
        raise RecordError(f"{path}: not a text (JSON) file.") from None
    except (ValueError, RecursionError) as e:  # e.g. an integer with thousands of digits
        raise RecordError(f"{path}: cannot read this JSON ({e}).") from None
    except OSError as e:
        raise RecordError(f"{path}: cannot read the record ({e.strerror or e}).") from None
    return record_from_dict(d, base_dir=path.parent, source=path)


# ----------------------------------------------------------------------------
# Several conductors on one photo.

CONDUCTOR_ENTRY_FIELDS: tuple[str, ...] = (
    "name",
    "ends_px",
    "ranges_m",
    "click_sigma_px",
    "range_sigma_m",
    "wire_bias_px",
    "conductor",
    "truth",
)
"""Fields of one entry of a record's "conductors" list; the others (image,
camera, levelling, ground, ...) belong to the photo and are shared."""


def records_from_dict(
    d: dict[str, Any], base_dir: str | os.PathLike = ".", source=None
) -> list[Record]:
    """One `Record` per conductor of a record dict.

    A record without "conductors" gives a list of one. With
    `"conductors": [{"name": ..., "ends_px": ..., "ranges_m": ...}, ...]`
    every entry shares the photo's fields (image, camera, levelling, ground,
    uncertainties) and may set its own `CONDUCTOR_ENTRY_FIELDS`; each is
    validated as a record of its own, named in messages as `conductors[i]`.

    **Raises:** `RecordError` for a malformed list, duplicate names, a
    top-level `ends_px`/`ranges_m` beside the list, or any entry's error.
    """
    src = str(source) if source else "record"
    if not isinstance(d, dict) or "conductors" not in d:
        return [record_from_dict(d, base_dir, source)]
    entries = d["conductors"]
    example = '[{"name": "A", "ends_px": [[x1, y1], [x2, y2]], "ranges_m": [r1, r2]}, ...]'
    if not isinstance(entries, list) or not entries:
        raise RecordError(
            f"{src}: 'conductors' must be a non-empty list like {example}, got {_describe(entries)}."
        )
    both = [k for k in ("ends_px", "ranges_m") if k in d]
    if both:
        raise RecordError(
            f"{src}: the record has both 'conductors' and a top-level {' and '.join(repr(k) for k in both)}; "
            "give each conductor's ends and ranges inside its 'conductors' entry."
        )
    shared = {k: v for k, v in d.items() if k != "conductors"}
    out: list[Record] = []
    names: list[str] = []
    for i, e in enumerate(entries):
        where = f"conductors[{i + 1}]"
        if not isinstance(e, dict):
            raise RecordError(
                f"{src}: {where} must be an object like {example[1:-6]}, got {_kind(e)}."
            )
        name = e.get("name", f"conductor {i + 1}")
        if isinstance(name, bool) or not isinstance(name, str | int | float) or name == "":
            raise RecordError(f"{src}: {where} 'name' must be a text label, got {_describe(name)}.")
        name = str(name)
        if name in names:
            raise RecordError(
                f"{src}: {where} repeats the conductor name {name!r}; give each conductor its own name."
            )
        names.append(name)
        extra = []
        for key in e:
            if key not in CONDUCTOR_ENTRY_FIELDS:
                why = "belongs to the whole photo" if key in KNOWN_FIELDS else "unknown field"
                extra.append(f"{where} '{key}': {why}, ignored here")
        merged = shared | {k: v for k, v in e.items() if k in CONDUCTOR_ENTRY_FIELDS}
        merged["name"] = shared.get("name") or (Path(source).stem if source else "record")
        try:
            rec = record_from_dict(merged, base_dir, source)
        except RecordError as err:
            msg = str(err)
            msg = f"{src}: {where} ({name!r}): {msg[len(src) + 2 :] if msg.startswith(src + ': ') else msg}"
            raise RecordError(msg, tuple(err.warnings) + tuple(extra)) from None
        out.append(rec.with_(conductor_name=name, warnings=rec.warnings + tuple(extra)))
    return out


def load_records(path: str | os.PathLike) -> list[Record]:
    """Read a record file: one `Record` per conductor (see `records_from_dict`)."""
    path = Path(path)
    if not path.is_file():
        return [load_record(path)]  # raises the "not found" message
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except (ValueError, RecursionError, UnicodeDecodeError, OSError):
        return [load_record(path)]  # raises the reading error's message
    return records_from_dict(d, base_dir=path.parent, source=path)
