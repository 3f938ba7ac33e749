"""`measure`: record -> photo -> estimator -> checks -> (uncertainty) -> result.

float64: every computation runs inside `jax.enable_x64(True)`, a context
manager, so the caller's global JAX settings are left exactly as they were.
(A 40 m range with sub-millimetre geometry and a BFGS on sub-pixel curve
positions lose digits in float32.)
"""

from __future__ import annotations

import os
import time
from typing import Any

import jax
import numpy as np

from . import _conductor as C
from . import _result as R
from ._camera import camera_from_dict
from ._imageio import ImageError, orient_camera, read_gray
from ._paper import fit_paper
from ._record import Record, RecordError, check_geometry, load_record, record_from_dict
from ._refine import ON_TOL_WIDTHS, fit_refine

METHODS = ("refine", "paper")
UNCERTAINTY = ("none", "linear", "mcmc")
MIN_CHORD_PX = 100.0
# Rival curves never farther apart than this (line-spread stds) can both lie
# on one ridge, each within the on-ridge tolerance of its centre: the message
# then does not claim two conductors (one wire may fit two ways).
SAME_RIDGE_WIDTHS = 2.0 * ON_TOL_WIDTHS
# The refine method's status thresholds live with the conductor choice
# (`sagjax._conductor`: MIN_SUPPORT, CLICK_MARGIN, MAX_SCATTER_WIDTHS, ...).


class MeasureError(ValueError):
    """The inputs cannot be measured (bad record, image, camera or option)."""


def _as_record(record) -> Record:
    if isinstance(record, Record):
        return record
    if isinstance(record, dict):
        return record_from_dict(record)
    if isinstance(record, (str, os.PathLike)):
        return load_record(record)
    raise MeasureError(f"record must be a Record, a dict or a path, got {type(record).__name__}")


def prepare(record, image: np.ndarray | None = None):
    """Validated (record, gray image (H, W) on a 0..255 scale, uint8 or float32,
    camera dict in its grid)."""
    rec = _as_record(record)
    cam = dict(rec.camera)
    if image is None and rec.image_path is None:
        raise MeasureError(
            f"{rec.name}: the record has no 'image'; name the photo file in the record "
            "or pass the pixels with measure(record, image=array)."
        )
    if image is None:
        gray, info = read_gray(rec.image_path, pixel_grid=rec.pixel_grid, keep_uint8=True)
        orientation, stored = info.exif_orientation, (info.stored_width, info.stored_height)
    else:
        gray = np.asarray(image)
        if gray.dtype != np.uint8:
            gray = np.ascontiguousarray(gray, np.float32)
        if gray.ndim != 2:
            raise MeasureError("image must be a 2-D grayscale array (H, W).")
        orientation, stored = 1, (gray.shape[1], gray.shape[0])
    H, W = gray.shape
    size = (int(cam["width"]), int(cam["height"]))
    cam_grid = cam.get("pixel_grid")
    if (
        rec.pixel_grid == "displayed"
        and orientation != 1
        and (cam_grid == "stored" or (size == stored and size != (W, H)))
    ):
        # Camera calibrated on the stored sensor grid, clicks on the displayed photo.
        cam = orient_camera(cam, orientation)
        size = (int(cam["width"]), int(cam["height"]))
    if size != (W, H):
        raise MeasureError(
            f"{rec.name}: the camera is for {size[0]} x {size[1]} px but the image is {W} x {H} px. "
            "Use the camera calibrated for this photo size (a resized photo needs scaled intrinsics)."
        )
    return rec, gray, cam


def measure(
    record,
    *,
    method: str = "refine",
    model: str | None = None,
    uncertainty: str = "none",
    image: np.ndarray | None = None,
    grid_ratio: np.ndarray | None = None,
    paper_grid_a_per_m: np.ndarray | None = None,
    mcmc_options: dict[str, Any] | None = None,
    progress: bool = False,
) -> R.Measurement:
    """Measure the sag of one span.

    **Arguments:**
    - `record`: a `Record`, a record dict, or the path of a record JSON file.
    - `method`: "refine" (default; continuous, differentiable) or "paper" (the
      published grid search, parabola only).
    - `model`: "catenary" (default for refine) or "parabola".
    - `uncertainty`: "none", "linear" (GUM budget from JAX derivatives) or
      "mcmc" (emcee posterior); refine only.
    - `image`: optional grayscale array to use instead of reading the record's file.
    - `grid_ratio`: sag/span ratios to search (both methods);
      `paper_grid_a_per_m`: the paper's literal a grid (see `paper_a_grid`).

    **Returns:** a `Measurement`; `sag_m` is None unless `status == "ok"`.
    With method "refine", `sag_m` and `status` do not depend on
    `uncertainty` (the mode adds an interval, never a different number); the
    one exception is "uncertainty_unreliable", which only a mode that
    computes an interval can return.

    **Raises:** `RecordError`, `ImageError`, `CameraError` or `MeasureError`
    for inputs that cannot be measured at all.
    """
    if method not in METHODS:
        raise MeasureError(f"method must be one of {METHODS}, got {method!r}")
    if model is None:
        model = "parabola" if method == "paper" else "catenary"
    if model not in ("catenary", "parabola"):
        raise MeasureError(f"model must be 'catenary' or 'parabola', got {model!r}")
    if method == "paper" and model != "parabola":
        raise MeasureError(
            "the paper's method fits a parabola only; use method='refine' for a catenary"
        )
    if uncertainty not in UNCERTAINTY:
        raise MeasureError(f"uncertainty must be one of {UNCERTAINTY}, got {uncertainty!r}")
    if method == "paper" and uncertainty != "none":
        raise MeasureError("the paper's method has no uncertainty model; use method='refine'")

    t0 = time.perf_counter()
    rec, gray, cam_dict = prepare(record, image)
    t_read = time.perf_counter() - t0
    rec = check_geometry(rec, cam_dict)  # implied span etc.: needs the camera in the photo's grid
    with jax.enable_x64(True):
        camera = camera_from_dict(cam_dict)
        if method == "paper":
            res = _measure_paper(rec, gray, camera, grid_ratio, paper_grid_a_per_m)
        else:
            res = _measure_refine(rec, gray, camera, model, grid_ratio)
            if res.status == R.OK:
                # Every mode reports the same estimate, the joint refit of
                # the one residual model (see `add_uncertainty`); the mode
                # only adds an interval.
                from ._uncertainty import add_uncertainty

                res = add_uncertainty(
                    res,
                    rec,
                    gray,
                    camera,
                    kind=uncertainty,
                    options=mcmc_options,
                    progress=progress,
                )
            # Clearance and tension: more functions of the same fitted parameters.
            from ._engineering import engineering, linearity_warnings

            eng = engineering(res, rec, camera)
            res = _replace(res, engineering=eng)
            rec = rec.with_(warnings=rec.warnings + linearity_warnings(eng, uncertainty))
    diag = dict(res.diagnostics)
    diag.setdefault("timings_s", {})["read"] = t_read
    diag["timings_s"]["total"] = time.perf_counter() - t0
    diag["image_size_px"] = [int(gray.shape[1]), int(gray.shape[0])]
    return _replace(
        res,
        diagnostics=diag,
        record=str(rec.source) if rec.source else rec.name,
        warnings=rec.warnings,
        conductor=rec.conductor_name,
    )


def _replace(m: R.Measurement, **kw) -> R.Measurement:
    from dataclasses import replace

    return replace(m, **kw)


def _chord_check(rec: Record) -> str | None:
    chord = float(np.linalg.norm(rec.ends_px[1] - rec.ends_px[0]))
    if chord < MIN_CHORD_PX:
        return (
            f"the ends are only {chord:.0f} px apart (< {MIN_CHORD_PX:.0f} px): too little of the "
            "wire to measure. Take the photo closer or zoom so the span fills the frame."
        )
    return None


def _measure_paper(rec, gray, camera, grid_ratio, grid_a) -> R.Measurement:
    short = _chord_check(rec)
    fit = fit_paper(
        gray, camera, rec.ends_px, rec.ranges_m, grid_ratio=grid_ratio, grid_a_per_m=grid_a
    )
    J = fit.grid_fitness
    med = float(np.median(J))
    mad = float(np.median(np.abs(J - med))) * 1.4826 + 1e-9
    prominence = (fit.fitness - med) / mad
    status, msg = R.OK, f"sag {fit.sag_m:.4g} m (paper's grid search, parabola)"
    if short:
        status, msg = R.TOO_SHORT, short
    elif fit.fitness <= 0 or prominence < 6.0:
        status, msg = (
            R.NO_EVIDENCE,
            (
                "no wire evidence between the ends: the best candidate does not stand out from the "
                f"others (prominence {prominence:.1f} robust sigmas). Check the clicks and the photo."
            ),
        )
    elif fit.best_index in (0, len(J) - 1):
        status, msg = (
            R.AT_GRID_EDGE,
            (
                f"the best candidate lies on the edge of the searched grid (sag/span "
                f"{fit.grid_ratio[fit.best_index]:.4f}); widen the grid."
            ),
        )
    return R.Measurement(
        status=status,
        message=msg,
        method="paper",
        model="parabola",
        sag_m=fit.sag_m if status == R.OK else None,
        ends_px=fit.ends_px,
        ends_px_clicked=np.asarray(rec.ends_px),
        curve_px=fit.curve_px,
        fitness=fit.fitness,
        diagnostics={
            "candidate_sag_m": fit.sag_m,
            "sag_ratio": fit.sag_ratio,
            "a_per_m": fit.a_per_m,
            "prominence_sigmas": prominence,
            "grid_size": len(J),
            "grid_best_index": fit.best_index,
            "n_columns": fit.n_columns,
            "evidence_px": fit.evidence_px,
            "timings_s": dict(fit.timings_s),
            "profile": {"sag_ratio": fit.grid_ratio, "fitness": fit.grid_fitness},
        },
        fit=fit,
    )


def _measure_refine(rec, gray, camera, model, grid_ratio) -> R.Measurement:
    short = _chord_check(rec)
    fit = fit_refine(
        gray,
        camera,
        rec.ends_px,
        rec.ranges_m,
        model=model,
        click_sigma_px=rec.click_sigma_px,
        roll_deg=rec.roll_deg,
        pitch_deg=rec.pitch_deg,
        grid_ratio=grid_ratio,
    )
    st = fit.stations
    sag = fit.summary["sag_m"]
    choice = fit.choice
    moved = np.linalg.norm(fit.ends_px - rec.ends_px, axis=1)
    if short:
        status, msg = R.TOO_SHORT, short
    else:
        status, msg = choice.status, _choice_message(fit, rec, model)
        if status == R.OK and fit.at_grid_edge:
            status, msg = (
                R.AT_GRID_EDGE,
                "the best candidate is on the edge of the searched sag/span range; "
                "pass a wider grid_ratio",
            )
    return R.Measurement(
        status=status,
        message=msg,
        method="refine",
        model=model,
        sag_m=sag if status == R.OK else None,
        ends_px=fit.ends_px,
        ends_px_clicked=np.asarray(rec.ends_px),
        curve_px=fit.curve_px,
        fitness=fit.fitness,
        diagnostics={
            "candidate_sag_m": sag,
            "sag_ratio": sag / fit.summary["span_m"],
            "k": fit.k,
            "span_m": fit.summary["span_m"],
            "height_difference_m": fit.summary["height_difference_m"],
            "fitness_seed": fit.fitness_seed,
            "polish": fit.polish,
            "iterations": fit.iterations,
            "solver_results": fit.solver_results,
            "end_shift_px": moved,
            "support_fraction": st.support_fraction,
            "wire_residual_rms_px": st.residual_rms_px,
            "wire_detected_rms_px": st.detected_rms_px,
            "wire_excess_scatter_px": st.excess_scatter_px,
            "peak_snr_median": st.peak_snr_median,
            "rival_share": fit.rival_share,
            "confidence": choice.confidence,
            "choice_reason": choice.reason,
            "hypotheses": [h.as_dict() for h in fit.hypotheses],
            "chosen_hypothesis": choice.index,
            "merged_segments": choice.detail.get("merged_segments"),
            # Ends whose segment runs beside a ridge (an end zone: the wire
            # over its insulator; not counted as beside, `_conductor`).
            "end_zones": choice.detail.get("end_zones"),
            # Segments beside a ridge that is a neighbour merged with the
            # wire there (the two-line fit puts a line on the curve; rule 3).
            "paired_segments": choice.detail.get("paired_segments"),
            # Segments beside a ridge where the gray profile's line is not
            # significantly off the curve (its own location noise; rule 3).
            "beside_within_noise": choice.detail.get("beside_within_noise"),
            # Neighbours the station map does not resolve, fitted on the
            # two-line centres and judged by the clicks (rule 4).
            "close_rivals": choice.detail.get("close_rivals"),
            # Where the first pass found no wire and a second one started
            # from the oriented grid's best: that pass's status and reason.
            "first_pass": choice.detail.get("first_pass"),
            # Where the passes before still found no wire and the fallback
            # (the grids' further maxima as starts) answered on a new curve:
            # the earlier passes' final status and reason.
            "grid_fallback": choice.detail.get("grid_fallback"),
            "clutter_rate": choice.detail.get("clutter_rate"),
            "line_width_m": choice.detail.get("line_width_m"),
            "own_segment_snr": choice.detail.get("own_segment_snr"),
            "clutter_segment_snr": choice.detail.get("clutter_segment_snr"),
            "segments": st.segments.tolist(),
            "lsf_std_px": st.lsf_std_px,
            # The line model's wire centre vs the curve, beyond noise (px):
            # the evidence behind the systematic wire term of the budget.
            "wire_centre_offset_px": fit.surroundings.get("systematic_offset_px"),
            "evidence_px": fit.evidence_px,
            "reduction": fit.summary["reduction"],
            "timings_s": dict(fit.timings_s),
            "profile": {"sag_ratio": fit.grid_ratio, "fitness": fit.grid_fitness},
        },
        fit=fit,
    )


def _where(fit, runs) -> str:
    """'x 224-450 px (0-19 % of the span from end 1)' for segment runs."""
    curve = np.asarray(fit.curve_px)
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)]) / max(seg.sum(), 1e-9)  # arc fraction
    parts = []
    for a, b in runs:
        # Stations cover 3-97 % of the curve's arc length; segments split that.
        fa, fb = 0.03 + 0.94 * a, 0.03 + 0.94 * b
        xa, xb = np.interp([fa, fb], s, curve[:, 0])
        parts.append(
            f"x {min(xa, xb):.0f}-{max(xa, xb):.0f} px ({100 * fa:.0f}-{100 * fb:.0f} % "
            "of the curve from end 1)"
        )
    return "; ".join(parts)


def _what_to_check(runs) -> str:
    near1 = any(a < 0.25 for a, _ in runs)
    near2 = any(b > 0.75 for _, b in runs)
    middle = any(a >= 0.25 and b <= 0.75 for a, b in runs) or not runs
    checks = []
    if near1:
        checks.append("the click at end 1")
    if near2:
        checks.append("the click at end 2")
    if middle or (near1 and near2):
        checks.append("the ranges and the levelling (roll, pitch), which set the curve's shape")
    return ", ".join(checks)


def _choice_message(fit, rec, model) -> str:
    """What the conductor choice found, in words a crew can act on."""
    ch = fit.choice
    st = fit.stations
    d = ch.detail
    win = fit.hypotheses[ch.index]
    if ch.status == R.OK:  # the number itself comes from the refit (`add_uncertainty`)
        return (
            f"conductor found ({model}, refined; confidence {ch.confidence:.2f}); sag from the "
            f"refit{R.end_zone_note(d)}"
        )
    if ch.reason == "no_wire":
        return (
            f"no wire found along the fitted curve (clear ridge at {100 * st.support_fraction:.0f} % "
            "of it). Check that the clicks are on the wire's attachment points and that the wire "
            "is visible in the photo."
        )
    if ch.reason == "partial":
        runs = d.get("unsupported_runs", [])
        return (
            f"the wire is visible along only {100 * st.support_fraction:.0f} % of the fitted curve "
            f"(need {100 * C.MIN_SUPPORT:.0f} %); not seen at {_where(fit, runs)}: occlusion, low "
            f"contrast or a wrong curve. Check {_what_to_check(runs)}, or retake with the wire "
            "against the sky."
        )
    if ch.reason in ("rival", "fainter_rival"):
        others = [fit.hypotheses[j] for j in ch.competitors]
        sags = ", ".join(f"{h.sag_m:.3f} m" for h in [win, *others])
        if ch.reason == "rival":
            apart_px = max(
                (C.curves_max_apart_px(h.curve_px, win.curve_px) for h in others), default=np.inf
            )
            if apart_px <= SAME_RIDGE_WIDTHS * st.lsf_std_px:
                return (
                    f"{1 + len(others)} curves never more than {apart_px:.1f} px apart, within "
                    f"one ridge of the photo, fit the clicked ends about equally well (candidate "
                    f"sags {sags}; confidence {ch.confidence:.2f}): one wire fitted two ways, or "
                    "two wires merged in the photo. Zoom in and click the attachment points "
                    "exactly, or retake closer, sharper, or from where no other wire runs "
                    "alongside."
                )
            return (
                f"{1 + len(others)} conductors fit the clicked ends about equally well (candidate "
                f"sags {sags}; confidence {ch.confidence:.2f}): the clicks cannot tell which wire "
                "is meant. Zoom in and click the attachment points exactly, or photograph from "
                "where the wires separate more."
            )
        return (
            f"a fainter curve fits the clicked ends better than the visible wire "
            f"(candidate sags {sags}): the clear wire may be a neighbouring conductor. Check the overlay; "
            "click the attachment points exactly, or retake with the wire against the sky."
        )
    if ch.reason == "beside":
        runs = d.get("beside_runs", [])
        offs = d.get("beside_offsets_px", [])
        off = f" by up to {max(abs(o) for o in offs):.1f} px" if offs else ""
        return (
            f"the fitted curve runs beside a visible wire rather than on it{off} at "
            f"{_where(fit, runs)}: the curve model, the clicks and the wire disagree there. "
            f"Check {_what_to_check(runs)}."
        )
    if ch.reason == "scatter":
        excess = d.get("excess_scatter_px", float("nan"))
        beyond = f", {excess:.2f} px beyond their own noise" if np.isfinite(excess) else ""
        return (
            f"the wire points scatter by {d.get('scatter_px', float('nan')):.2f} px about the fitted curve"
            f"{beyond} (> {d.get('scatter_limit_px', float('nan')):.2f} px, {C.MAX_SCATTER_WIDTHS} of the "
            f"wire's line-spread std {st.lsf_std_px:.2f} px): a conductor running close beside this one, "
            "or a curve that does not follow the wire. Check the overlay picture; a closer or more "
            "frontal photo helps."
        )
    if ch.reason == "end_slid":
        ends = d.get("slid_ends", [])
        moved = np.linalg.norm(fit.ends_px - rec.ends_px, axis=1)
        what = ", ".join(
            f"end {e} moved {moved[e - 1]:.1f} px ({win.end_shift_sigmas[e - 1]:.1f} click sigmas)"
            for e in ends
        )
        return (
            f"to follow the wire, {what} from the click: the curve may have slid onto another "
            f"conductor, or the click is off the attachment point. Check the click at "
            f"{' and '.join(f'end {e}' for e in ends)}."
        )
    if ch.reason == "merged_neighbour":
        runs = d.get("merged_runs", [])
        seps = d.get("merged_separations_px", [])
        apart = f" {min(seps):.1f}-{max(seps):.1f} px apart" if seps else ""
        return (
            f"two conductors{apart} merge with the fitted curve at the blur scale at "
            f"{_where(fit, runs)}, and the curve runs between them, on neither (candidate sag "
            f"{win.sag_m:.3f} m): it may blend two wires. Photograph from where the wires "
            "separate more, or closer; check the overlay."
        )
    if ch.reason == "close_neighbour":
        rivals = [r for r in d.get("close_rivals", []) if r["log_odds"] < C.CLICK_MARGIN]
        sags = ", ".join(f"{r['sag_m']:.3f} m" for r in rivals)
        runs = [
            (min(r["segments"]) / len(st.segments), (max(r["segments"]) + 1) / len(st.segments))
            for r in rivals
        ]
        seps = [abs(o) for r in rivals for o in r["offsets_px"]]
        return (
            f"a second conductor runs {min(seps):.1f}-{max(seps):.1f} px beside the fitted curve "
            f"at {_where(fit, runs)}, too close for the wire points to separate, and it fits the "
            f"clicked ends about as well (candidate sags {win.sag_m:.3f} m here, {sags} there; "
            f"confidence {ch.confidence:.2f}): the clicks cannot tell which wire is meant. "
            "Zoom in and click the attachment points exactly, or photograph from where the wires "
            "separate more, or closer."
        )
    if ch.reason == "too_wide":
        return (
            f"the line under the fitted curve is {d.get('line_width_m', float('nan')):.2f} m wide at "
            f"the measured ranges (median over the segments; a conductor is a few cm across, a "
            f"bundle at most ~{C.MAX_LINE_WIDTH_M:g} m): the curve follows a band, an edge or a "
            "structure (a tree line, a roof, the horizon), not the wire, which may be too faint "
            "to see here. Check the clicks and the ranges; a closer photo against the sky helps."
        )
    if ch.reason == "clutter":
        return (
            f"the fitted curve does not stand out from the background: parallel curves away from "
            f"it find ridges of their own along {100 * d.get('clutter_rate', 0.0):.0f} % of their "
            f"length (median segment SNR {d.get('clutter_segment_snr', 0.0):.1f} there, "
            f"{d.get('own_segment_snr', 0.0):.1f} on the curve; need {C.CLUTTER_STANDOUT:g}x): it "
            "may follow sky or ground texture, not the wire. Check that the wire is visible "
            "between the clicks, or retake with it against a plain sky."
        )
    return f"refused ({ch.reason})"


def measure_many(paths, **kw):
    """Measure several records; a failing record yields an error result, not an
    exception. A record with several `conductors` gives one result per
    conductor (`sagjax.measure_photo`), so the list may be longer than `paths`."""
    from ._photo import _as_records, measure_photo

    out = []
    for p in paths:
        rec = None
        try:
            recs = _as_records(p)  # first, so that a later failure still reports its warnings
            rec = recs[0]
            if len(recs) > 1:
                out.extend(measure_photo(recs, **kw))
                continue
            out.append(measure(rec, **kw))
        except (RecordError, ImageError, MeasureError, ValueError) as e:
            warnings = getattr(e, "warnings", None) or (rec.warnings if rec else ())
            out.append(
                R.error_result(
                    str(e),
                    kw.get("method", "refine"),
                    kw.get("model"),
                    str(p),
                    warnings=warnings,
                    name=rec.name if rec else None,
                )
            )
    return out


__all__ = ["measure", "measure_many", "prepare", "MeasureError"]
