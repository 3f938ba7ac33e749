"""The span report: one self-contained HTML file for the engineer's file.

`write_span_report(measurement, record, "span.html")` (what `sagjax measure
RECORD --report span.html` calls) writes a single HTML file with no external
resource: the overlay picture embedded as a base64 PNG, the status and its
message, every output with its 95 % interval (the sag, and clearance,
tension or any other `<name>_m` / `<name>_n` output the measurement carries
with its `<name>_interval_95_<unit>`), the inputs, the uncertainty budget,
the diagnostics and the warnings. A record with several conductors gets
one section per conductor.

`span_report_html` is the pure part (result dicts and PNG bytes in, HTML
text out); nothing here computes anything about the span.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["span_report_html", "write_span_report"]

# Top-level outputs that are not quantities of the span (or are shown elsewhere).
_NOT_OUTPUTS = {"sag_std_m", "fitness"}
_UNIT_NAMES = {"m": "m", "n": "N"}

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 1100px; color: #1d1d1f; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.15em; border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 1.6em; }
.meta { color: #555; font-size: 0.9em; }
.status { display: inline-block; padding: 0.15em 0.6em; border-radius: 0.4em; font-weight: 600;
          color: white; }
.status.ok { background: #2ca02c; } .status.refused { background: #d62728; }
.message { margin: 0.6em 0; padding: 0.6em 0.8em; background: #f5f5f7; border-left: 4px solid #888; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ddd; padding: 0.25em 0.6em; text-align: left; }
th { background: #f0f0f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
img.overlay { width: 100%; height: auto; border: 1px solid #ccc; }
ul.warnings li { color: #8a5a00; }
"""


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool) or not isinstance(x, int | float):
        return _esc(x)
    return f"{x:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], numeric: Sequence[bool]) -> str:
    """An HTML table; cells are escaped here (pass plain values)."""
    head = "".join(f"<th>{_esc(h)}</th>" for h in header)
    body = []
    for r in rows:
        cells = "".join(
            f'<td class="num">{_esc(c)}</td>' if isnum else f"<td>{_esc(c)}</td>"
            for c, isnum in zip(r, numeric, strict=True)
        )
        body.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def output_rows(d: dict) -> list[tuple[str, str, str, str]]:
    """(quantity, value, 95 % interval, std) for each output of one result.

    The sag first (`sag_m`, `interval_95_m`, `sag_std_m`), then every other
    top-level number `<name>_m` or `<name>_n` (clearance, tension, ...) with
    its `<name>_interval_95_<unit>` and `<name>_std_<unit>` where present.
    A refusal shows the candidate's sag, marked as not an answer.
    """
    rows = []
    iv = d.get("interval_95_m")
    if d.get("sag_m") is not None:
        rows.append(
            (
                "sag",
                f"{d['sag_m']:.3f} m",
                f"{iv[0]:.3f} - {iv[1]:.3f} m" if iv else "-",
                f"{100 * d['sag_std_m']:.1f} cm" if d.get("sag_std_m") is not None else "-",
            )
        )
    else:
        cand = (d.get("diagnostics") or {}).get("candidate_sag_m")
        if cand is not None:
            rows.append(("candidate sag (refused: not an answer)", f"{cand:.3f} m", "-", "-"))
    for key, v in d.items():
        if key in _NOT_OUTPUTS or key == "sag_m" or "interval" in key or "_std_" in key:
            continue
        base, _, unit = key.rpartition("_")
        if unit not in _UNIT_NAMES or not isinstance(v, int | float) or isinstance(v, bool):
            continue
        u = _UNIT_NAMES[unit]
        ivk = d.get(f"{base}_interval_95_{unit}")
        std = d.get(f"{base}_std_{unit}")
        digits = 3 if unit == "m" else 0
        rows.append(
            (
                base.replace("_", " "),
                f"{v:.{digits}f} {u}",
                f"{ivk[0]:.{digits}f} - {ivk[1]:.{digits}f} {u}" if ivk else "-",
                f"{std:.{digits}f} {u}" if isinstance(std, int | float) else "-",
            )
        )
    return rows


def _input_rows(inputs: dict) -> list[tuple[str, str]]:
    rows = []
    for k, v in inputs.items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        elif isinstance(v, list | tuple):
            v = ", ".join(f"{x:.6g}" if isinstance(x, float) else str(x) for x in v)
        rows.append((k, str(v)))
    return rows


def record_inputs(record) -> dict:
    """The inputs of a `sagjax.Record` as report rows (field -> value)."""
    import numpy as np

    cam = record.camera
    out: dict[str, Any] = {
        "image": str(record.image_path) if record.image_path else "(pixels passed in)",
        "camera (fx, fy, cx, cy px)": [cam.get(k) for k in ("fx", "fy", "cx", "cy")],
        "camera size (px)": f"{cam.get('width')} x {cam.get('height')}",
        "camera dist (k1 k2 p1 p2 k3)": list(cam.get("dist") or []) or "none",
        "ends_px (clicked)": [float(x) for x in np.asarray(record.ends_px).ravel()],
        "ranges_m": [float(x) for x in np.asarray(record.ranges_m)],
        "click_sigma_px": float(record.click_sigma_px),
        "range_sigma_m": [float(x) for x in np.atleast_1d(record.range_sigma_m)],
        "range_scale_sigma": float(record.range_scale_sigma),
        "roll_deg, pitch_deg": [float(record.roll_deg), float(record.pitch_deg)],
        "level_sigma_deg": [float(x) for x in np.atleast_1d(record.level_sigma_deg)],
        "wire_bias_px": "default" if record.wire_bias_px is None else float(record.wire_bias_px),
        "pixel_grid": record.pixel_grid,
    }
    if record.camera_std is not None:
        out["camera_std"] = [float(x) for x in np.asarray(record.camera_std)]
    return out


_DIAGNOSTICS = (
    ("span_m", "span (m)", 2),
    ("height_difference_m", "height difference of the ends (m)", 2),
    ("support_fraction", "share of the curve with the wire seen", 2),
    ("confidence", "confidence (share of the click likelihood)", 2),
    ("choice_reason", "conductor choice reason", None),
    ("lsf_std_px", "wire line-spread std (px)", 2),
    ("wire_residual_rms_px", "wire residual RMS (px)", 2),
)


def _section(d: dict, overlay_png: bytes | None, heading: str | None) -> str:
    status = d.get("status", "?")
    parts = []
    if heading:
        parts.append(f"<h2>{_esc(heading)}</h2>")
    klass = "ok" if status == "ok" else "refused"
    parts.append(
        f'<p>Status: <span class="status {klass}" id="status">{_esc(status)}</span> '
        f"&nbsp; method {_esc(d.get('method'))}, model {_esc(d.get('model'))}</p>"
    )
    parts.append(f'<div class="message" id="message">{_esc(d.get("message", ""))}</div>')
    outs = output_rows(d)
    parts.append("<h3>Results</h3>")
    if outs:
        parts.append(
            _table(("quantity", "value", "95 % interval", "std"), outs, (False, True, True, True))
        )
    else:
        parts.append("<p>No number: the record could not be measured.</p>")
    if overlay_png:
        b64 = base64.b64encode(overlay_png).decode("ascii")
        parts.append(
            "<h3>Overlay</h3><p>The fitted curve on the photo; insets at both ends and at the "
            "largest sag.</p>"
            f'<img class="overlay" alt="overlay of the fitted curve" '
            f'src="data:image/png;base64,{b64}">'
        )
    budget = d.get("budget") or []
    if budget:
        rows = [
            (
                b.get("input"),
                _num(b.get("estimate"), 4),
                _num(b.get("std"), 4),
                _num(b.get("sensitivity"), 5),
                _num(1000 * b["contribution_m"], 2) if b.get("contribution_m") is not None else "-",
            )
            for b in budget
        ]
        parts.append(
            "<h3>Uncertainty budget</h3><p>Contribution = |sensitivity| x std, the standard "
            "uncertainty of the sag each input brings (largest first).</p>"
        )
        parts.append(
            _table(
                ("input", "estimate", "std", "sensitivity (m per unit)", "contribution (mm)"),
                rows,
                (False, True, True, True, True),
            )
        )
    diag = d.get("diagnostics") or {}
    drows = [
        (label, _num(diag[k], digits) if digits is not None else (diag[k] or "-"))
        for k, label, digits in _DIAGNOSTICS
        if k in diag
    ]
    t = (diag.get("timings_s") or {}).get("total")
    if t is not None:
        drows.append(("measurement time (s)", _num(t, 1)))
    if drows:
        parts.append("<h3>Diagnostics</h3>")
        parts.append(_table(("diagnostic", "value"), drows, (False, True)))
    warnings = d.get("warnings") or []
    parts.append("<h3>Warnings</h3>")
    if warnings:
        items = "".join(f"<li>{_esc(w)}</li>" for w in warnings)
        parts.append(f'<ul class="warnings">{items}</ul>')
    else:
        parts.append("<p>None.</p>")
    return "\n".join(parts)


def span_report_html(
    results: Sequence[dict],
    overlays_png: Sequence[bytes | None],
    inputs: dict,
    *,
    title: str,
    generated_utc: str | None = None,
) -> str:
    """The report's HTML text.

    **Arguments:** `results`: one `Measurement.to_dict()` per conductor;
    `overlays_png`: the overlay PNG bytes for each (None: none); `inputs`:
    field -> value rows (see `record_inputs`); `title`: the record's name.
    """
    from . import __version__

    when = generated_utc or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    sections = []
    for i, (d, png) in enumerate(zip(results, overlays_png, strict=True)):
        heading = None
        if len(results) > 1:
            heading = f"Conductor {d.get('conductor') or d.get('name') or i + 1}"
        sections.append(_section(d, png, heading))
    body = "\n".join(sections)
    inputs_html = _table(("input", "value"), _input_rows(inputs), (False, False))
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>Span report: {_esc(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<h1>Span report: {_esc(title)}</h1>
<p class="meta">sagjax {_esc(__version__)}, generated {_esc(when)} UTC.
A sag is given only for status <b>ok</b>; any other status is a refusal with its reason.</p>
{body}
<h2>Inputs</h2>
{inputs_html}
</body>
</html>
"""


def _overlay_png(m, record) -> bytes | None:
    """The overlay picture as PNG bytes (None when the photo is not a file)."""
    if record.image_path is None:
        return None
    import matplotlib.pyplot as plt

    from . import plot

    fig = plot.overlay(m, record)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()


def write_span_report(measurement, record, path: str | os.PathLike) -> Path:
    """Write the span report of `measurement` (a `Measurement`, or a list of
    them, one per conductor) for `record` (a `sagjax.Record`) to `path`.

    The file is written whole to a temporary name first and then moved into
    place, so an interrupted run leaves no half report."""
    ms = list(measurement) if isinstance(measurement, list | tuple) else [measurement]
    text = span_report_html(
        [m.to_dict() for m in ms],
        [_overlay_png(m, record) for m in ms],
        record_inputs(record),
        title=record.name,
    )
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path
