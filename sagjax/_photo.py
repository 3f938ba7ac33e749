"""Every conductor of one photo: one decode, one `Measurement` per conductor,
and a check that no two conductors were fitted to the same wire.

A record may list several conductors seen in one photo by one camera
(`"conductors": [...]`, `sagjax._record.records_from_dict`). `measure_photo`
reads the photo once and measures each conductor as its own span (its own
status, intervals and budget). Two conductors whose fitted curves lie on one
wire (closer than `SAME_WIRE_WIDTHS` line-spread stds RMS, the measured
blur) cannot both be right: each that was `ok` becomes `ambiguous` with
`diagnostics["choice_reason"] == "same_wire"` and a message naming the
other; one already refused for its own reason gets that text as a warning.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import numpy as np

from . import _result as R
from ._conductor import curves_apart_px
from ._record import Record, load_records, records_from_dict

# Two fitted curves closer than this many line-spread stds (RMS over the
# middle 90 % of the shorter claim) run along one wire: the photo cannot hold
# two conductors there (two wires merged at the blur scale read as one).
SAME_WIRE_WIDTHS = 1.0


def _as_records(record) -> list[Record]:
    if isinstance(record, Record):
        return [record]
    if isinstance(record, list | tuple) and record and all(isinstance(r, Record) for r in record):
        return list(record)
    if isinstance(record, dict):
        return records_from_dict(record)
    if isinstance(record, str | os.PathLike):
        return load_records(record)
    from ._measure import MeasureError

    raise MeasureError(
        f"record must be a Record, a list of Records, a dict or a path, got {type(record).__name__}"
    )


def measure_photo(record, *, image: np.ndarray | None = None, **kw) -> list[R.Measurement]:
    """Measure every conductor of one photo.

    **Arguments:** `record`: a record path or dict (with or without
    "conductors"), a `Record`, or the list `sagjax.load_records` returns;
    `image`: optional grayscale array instead of reading the photo; the other
    keywords as `sagjax.measure` (method, model, uncertainty, ...).

    **Returns:** a list with one `Measurement` per conductor, in the record's
    order, each carrying its `conductor` name (None for a one-conductor
    record) and its own status; conductors fitted to the same wire are
    flagged (module docstring).

    **Raises:** as `sagjax.measure` for a record or photo that cannot be
    measured at all (bad record, unreadable photo, camera mismatch).
    """
    from ._measure import measure, prepare

    recs = _as_records(record)
    t0 = time.perf_counter()
    # One decode (and one EXIF / camera-grid conversion) for all conductors:
    # each is then measured on the same pixels with the camera in their grid.
    _, gray, cam = prepare(recs[0], image)
    t_read = time.perf_counter() - t0
    out = []
    for rec in recs:
        m = measure(rec.with_(camera=cam), image=gray, **kw)
        diag = dict(m.diagnostics)
        diag["timings_s"] = dict(diag.get("timings_s", {}), read=t_read)
        diag["photo_conductors"] = len(recs)
        out.append(replace(m, diagnostics=diag))
    return flag_same_wire(out) if len(out) > 1 else out


def same_wire_pairs(ms: list[R.Measurement]) -> list[tuple[int, int, float, float]]:
    """(i, j, RMS distance px, limit px) for each pair of fitted curves on one wire."""
    pairs = []
    for i in range(len(ms)):
        for j in range(i + 1, len(ms)):
            a, b = np.asarray(ms[i].curve_px), np.asarray(ms[j].curve_px)
            if len(a) < 2 or len(b) < 2:
                continue
            lsf = max(
                float(ms[i].diagnostics.get("lsf_std_px") or 0.5),
                float(ms[j].diagnostics.get("lsf_std_px") or 0.5),
                0.5,
            )
            # The shorter claim inside the longer one counts: min of both ways.
            d = min(curves_apart_px(a, b), curves_apart_px(b, a))
            if d < SAME_WIRE_WIDTHS * lsf:
                pairs.append((i, j, d, SAME_WIRE_WIDTHS * lsf))
    return pairs


def flag_same_wire(ms: list[R.Measurement]) -> list[R.Measurement]:
    """`ms` with every conductor of a same-wire pair flagged (module docstring)."""
    ms = list(ms)
    for i, j, d, limit in same_wire_pairs(ms):
        for a, b in ((i, j), (j, i)):
            other = ms[b].conductor or f"conductor {b + 1}"
            text = (
                f"conductors {ms[a].conductor or a + 1!r} and {other!r} were fitted to the same "
                f"wire (curves {d:.2f} px apart RMS, under {limit:.2f} px = {SAME_WIRE_WIDTHS:g} "
                "line-spread std): at most one of them is that wire. Check both conductors' "
                "clicked ends and ranges."
            )
            m = ms[a]
            if m.status == R.OK:
                diag = dict(m.diagnostics, choice_reason="same_wire", same_wire_as=other)
                m = replace(
                    m,
                    status=R.AMBIGUOUS,
                    message=text,
                    sag_m=None,
                    diagnostics=diag,
                    engineering=_withheld(m.engineering),
                )
            else:  # already refused for its own reason: say it here too
                m = replace(m, warnings=tuple(m.warnings) + (text,))
            ms[a] = m
    return ms


def _withheld(eng: dict) -> dict:
    """Engineering keys with the numbers withdrawn (a refused result carries
    none), the inputs' descriptions kept."""
    keep = ("clearance_ground", "conductor_type", "conductor_mass_kg_per_m", "tension_model")
    return R.empty_engineering() | {k: eng.get(k) for k in keep}


__all__ = ["measure_photo", "flag_same_wire", "same_wire_pairs", "SAME_WIRE_WIDTHS"]
