"""Both scene families: right conductor or honest refusal (issue 10).

For every scene of `synth.broad_set(n, seed)` (family 1, the project's own
generator) and/or `synth.family2.family2_set(n, seed)` (family 2, rendered on
purpose unlike family 1: other line-spread function, photographic textures,
crossarm/vertical/delta layouts, crossing lines, 2-25 MP), the photo is
decoded from the rendered JPEG exactly like a user's file and measured with
`sagjax.measure(record, image=gray)` at its defaults (refine, catenary,
uncertainty "none"). Scene i of set `seed` renders with seed
100003 x seed + i (family 1 is then exactly `benchmarks/broad_set.py`'s scene).

Each scene also gets `synth.support.supportability(scene)`: a rule stated in
advance and computed from the truth and the render alone (matched-filter SNR
of the true wire per 1/16 of the span, nearest other conductor in blur FWHM,
occlusion), which says whether the photo can support an answer at all.

Reported, per family and together:
- status counts;
- ok on a wrong curve: status ok and curve RMS to the true centreline > 1 px
  (and, second threshold, > 0.5 blur FWHM of the scene);
- right and ok (ok and RMS <= 1 px) as a share of all scenes and of the
  supportable ones; median |sag error| over ok scenes;
- refused but right (a refused candidate within 1 px RMS: a lost answer);
- the same by stratum: visibility (median segment SNR), nearest other
  conductor (FWHM it keeps along 90 % of the middle span), span, distance,
  photo size (MP), family, supportable or not.
Every ok-on-a-wrong-curve scene is printed with its index and a one-line
automatic diagnosis (`broad_set.diagnose`) and gets a picture (truth vs fit,
overview and native zoom) in results/<name>.failures/<family>_<index>.png.
Per-scene rows stay in the JSON (`scenes`) for other strata.

Run: `python benchmarks/families.py [--family 1|2|both] [--n 120] [--seed S]
[--quick] [--noisy] [--only F:I,F:I]`. `--quick` = 12 scenes per family, results
named `families..._quick.*` (not committed). `--noisy` perturbs clicks and
ranges by the record's stated sigmas (seeded per scene) and keeps the stated
sigmas. `--only 2:5,1:48` reruns single scenes, prints them and writes their
pictures (the result files are left alone); with `--only-json FILE` it also
writes their rows to FILE (a variant's rows for the scenes it can change).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
import traceback
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import broad_set as bs  # noqa: E402  (shared geometry, diagnosis and picture helpers)
from _common import RESULTS, _default, hypothesis_rows, scalars, write_results  # noqa: E402
from paper_tables import library_line, library_state  # noqa: E402

import sagjax  # noqa: E402
from sagjax import synth  # noqa: E402
from sagjax.synth import family2 as f2  # noqa: E402
from sagjax.synth.support import RULE, supportability  # noqa: E402

RENDER_SEED_STRIDE = bs.RENDER_SEED_STRIDE
RMS_OK_PX = 1.0
HALF_FWHM = 0.5  # second threshold: curve RMS in units of the scene's blur FWHM
NOISE_SALT = 0x401  # the noisy inputs' random stream: (seed, family, index, salt)
TARGETS = {  # issue 10, "What it must show"
    "ok_wrong_max": 0.01,
    "right_ok_all_min": 0.80,
    "right_ok_supportable_min": 0.95,
    "median_abs_sag_err_pct_max": 0.15,
}


# ----------------------------------------------------------------------------
# One scene.


def specs_of(family: int, n: int, seed: int) -> list:
    if family == 1:
        return synth.broad_set(n, seed=seed)
    return f2.family2_set(n, seed=seed)


def render_of(family: int, spec, seed: int):
    return synth.render(spec, seed=seed) if family == 1 else f2.render_family2(spec, seed=seed)


def noisy_record(record: dict, rng: np.random.Generator) -> tuple[dict, dict]:
    """Clicks and ranges perturbed by the record's stated sigmas (clicks kept in
    the image, ranges positive); returns (record, what was added)."""
    rec = dict(record)
    ends = np.asarray(rec["ends_px"], float)
    ranges = np.asarray(rec["ranges_m"], float)
    d_e = rng.normal(0.0, float(rec.get("click_sigma_px", 2.0)), ends.shape)
    d_r = rng.normal(0.0, 1.0, ranges.shape) * np.asarray(rec.get("range_sigma_m", 0.05), float)
    W, H = rec["camera"]["width"], rec["camera"]["height"]
    new_e = np.clip(ends + d_e, [0, 0], [W - 1, H - 1])
    new_r = np.maximum(ranges + d_r, 0.05 * ranges)
    rec["ends_px"], rec["ranges_m"] = new_e.tolist(), new_r.tolist()
    return rec, {
        "click_error_px": (new_e - ends).tolist(),
        "range_error_m": (new_r - ranges).tolist(),
    }


def scene_summary(family: int, spec, truth: dict) -> dict:
    """What kind of scene this is (both families; the strata read these)."""
    cam = spec.camera
    lab = (getattr(spec, "background", None) == "lab") or getattr(spec, "kind", "") == "lab"
    out = {
        "family": family,
        "kind": "lab" if lab else "field",
        "span_m": truth["span_m"],
        "sag_m": truth["sag_m"],
        "sag_ratio": truth["sag_ratio"],
        "mean_range_m": float(np.mean(truth["ranges_m"])),
        "image_px": [cam["width"], cam["height"]],
        "megapixels": cam["width"] * cam["height"] / 1e6,
        "distortion": bool(any(abs(x) > 0 for x in cam["dist"])),
        "wire_width_px": truth["wire_width_px"],
        "wire_contrast_gray": abs(truth["background_gray_median"] - truth["wire_gray"]),
        "occluded_fraction": truth["occluded_fraction"],
        "n_other_conductors": len(truth["clutter_conductors"]),
        "other_kinds": sorted({c["kind"] for c in truth["clutter_conductors"]}),
        "lsf_fwhm_px": truth.get("lsf_fwhm_px"),
        "noise_std_gray": truth.get("noise_std_gray"),
        "jpeg_quality": int(spec.jpeg_quality),
        "color": bool(spec.color),
        "click_sigma_px": float(spec.click_sigma_px),
        "range_sigma_m": float(spec.range_sigma_m),
    }
    if family == 1:
        out.update(
            background=spec.background,
            configuration=f"{spec.n_neighbour_phases} neighbours",
            psf="gaussian",
        )
    else:
        out.update(
            background=spec.sky if spec.kind == "field" else "lab",
            configuration=spec.configuration,
            psf=spec.lsf,
            sharpen_amount=spec.sharpen_amount,
            chromatic_px=spec.chromatic_px,
        )
    return out


def run_scene(family: int, i: int, spec, set_seed: int, noisy: bool, fail_dir: Path | None):
    t0 = time.perf_counter()
    scene = render_of(family, spec, RENDER_SEED_STRIDE * set_seed + i)
    t_render = time.perf_counter() - t0
    gray = scene.gray()
    t0 = time.perf_counter()
    sup = supportability(scene, gray)
    t_support = time.perf_counter() - t0
    truth = scene.truth
    # measure() validates record["image"] as a file name even when image= is given.
    record = dict(scene.record, image=f"f{family}_{i:03d}.jpg")
    perturbation = None
    if noisy:
        rng = np.random.default_rng([set_seed, family, i, NOISE_SALT])
        record, perturbation = noisy_record(record, rng)
    tp = np.asarray(truth["centreline_px"], float)
    t0 = time.perf_counter()
    m, row = bs.run_method(record, gray, truth, tp, "refine")
    t_measure = time.perf_counter() - t0
    fwhm = sup.get("blur_fwhm_px", math.nan)
    rms = row["curve_rms_px"]
    ok = row["status"] == "ok"
    out = {
        "family": family,
        "index": i,
        "render_seed": scene.seed,
        "spec": scene_summary(family, spec, truth),
        "support": sup,
        "status": row["status"],
        "message": row["message"],
        "sag_m": row["sag_m"],
        "true_sag_m": truth["sag_m"],
        "candidate_sag_m": row["candidate_sag_m"],
        "sag_error_pct": row["sag_error_pct"],
        "candidate_error_pct": row["candidate_error_pct"],
        "curve_rms_px": rms,
        "curve_rms_trimmed_px": row["curve_rms_trimmed_px"],
        "curve_max_px": row["curve_max_px"],
        "curve_rms_fwhm": rms / fwhm if np.isfinite(rms) and fwhm > 0 else math.inf,
        "right": bool(rms <= RMS_OK_PX),
        "right_half_fwhm": bool(rms <= HALF_FWHM * fwhm),
        "ok_wrong": bool(ok and rms > RMS_OK_PX),
        "ok_wrong_half_fwhm": bool(ok and rms > HALF_FWHM * fwhm),
        "lost": bool(not ok and rms <= RMS_OK_PX),
        "diagnostics": scalars(m.diagnostics) if m is not None else {},
        # Every conductor hypothesis the choice saw (sag, click and end
        # chi-square, support, checks' inputs): a rule on them can be
        # re-judged from the stored run, without measuring again.
        "hypotheses": hypothesis_rows(m, tp),
        "perturbation": perturbation,
        "time_s": {"render": t_render, "support": t_support, "measure": t_measure},
    }
    if out["ok_wrong"] or out["ok_wrong_half_fwhm"]:
        vis = bs.visibility(truth, gray, float(truth.get("noise_std_gray", 2.0)))
        diag = bs.diagnose(m, row, truth, gray, float(truth.get("noise_std_gray", 2.0)), vis)
        out["diagnosis"] = diag["text"]
        if fail_dir is not None:
            out["picture"] = str(
                failure_picture(fail_dir / f"f{family}_{i:03d}.png", gray, truth, m, row, out)
            )
    return out


# ----------------------------------------------------------------------------
# Pictures (the layout of broad_set's failure pictures, without its paper column).


def failure_picture(path: Path, gray, truth, m, row, out, panel_w: int = bs.PANEL_W_PX) -> Path:
    H, W = gray.shape
    tp = np.asarray(truth["centreline_px"], float)
    pts = [tp, np.asarray(truth["ends_px"], float)]
    cp = None
    if m is not None:
        cp = np.asarray(m.curve_px, float)
        cp = cp[np.all(np.isfinite(cp), axis=1)]
        pts.append(cp)
    allp = np.concatenate(pts)
    x0, y0 = np.floor(allp.min(0)).astype(int)
    x1, y1 = np.ceil(allp.max(0)).astype(int)
    mx = int(0.05 * (x1 - x0) + 30)
    x0, x1, y0, y1 = max(0, x0 - mx), min(W, x1 + mx), max(0, y0 - mx), min(H, y1 + mx)
    crop = gray[y0:y1, x0:x1]
    scale = min(1.0, panel_w / crop.shape[1], 700 / crop.shape[0])
    small = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    base = cv2.cvtColor(np.clip(small, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    over = bs._overlay(base, truth, m, scale, np.array([x0, y0], float), 1)
    zooms = []
    if cp is not None and row["_d"] is not None and len(cp):
        d = np.asarray(row["_d"])
        i = int(np.argmax(d))
        j = int(np.argmin(np.linalg.norm(tp - cp[i], axis=1)))
        if np.max(np.abs(cp[i] - tp[j])) < 1.2 * bs.ZOOM_HALF_PX:
            centres = [("truth+fit", 0.5 * (cp[i] + tp[j]))]
        else:
            centres = [("at truth", tp[j]), ("at fit", cp[i])]
        for label, c in centres:
            tiles, box = bs._zoom_tiles(gray, truth, m, c, label)
            zooms.append(tiles)
            a = tuple(int(v) for v in np.round((np.array(box[:2]) - [x0, y0]) * scale))
            b = tuple(int(v) for v in np.round((np.array(box[2:]) - [x0, y0]) * scale))
            cv2.rectangle(over, a, b, (0, 255, 255), 1)
    canvas = bs._compose(over, zooms)
    sup = out["support"]
    lines = [
        f"family {out['family']} #{out['index']}: {out['status']}  sag err "
        f"{bs._fmt(out['sag_error_pct'], '+.2f')} %  curve RMS {out['curve_rms_px']:.2f} px "
        f"({out['curve_rms_fwhm']:.2f} FWHM)  supportable {sup.get('supportable')} (SNR "
        f"{sup.get('median_segment_snr', math.nan):.1f}, clear {sup.get('clear_share', math.nan):.2f})",
        "green truth, red fit, blue neighbour, magenta neutral, cyan crossing, yellow true ends; "
        "right: native zooms, stretched (raw | overlay)",
    ]
    head = np.full((44, canvas.shape[1], 3), 255, np.uint8)
    for k, t in enumerate(lines):
        cv2.putText(
            head, t, (6, 17 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    ok, buf = cv2.imencode(".png", np.vstack([head, canvas]), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if len(buf) > bs.PNG_MAX_BYTES and panel_w > 300:
        return failure_picture(path, gray, truth, m, row, out, int(panel_w * 0.75))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(buf.tobytes())
    return path


# ----------------------------------------------------------------------------
# Aggregates and strata.


def summarise(rows: list[dict]) -> dict:
    n = len(rows)
    ok = [r for r in rows if r["status"] == "ok"]
    sup = [r for r in rows if r["support"].get("supportable")]
    err_ok = [abs(r["sag_error_pct"]) for r in ok if r["sag_error_pct"] is not None]
    right_ok = [r for r in ok if r["right"]]
    times = [r["time_s"]["measure"] for r in rows]
    return {
        "n": n,
        "statuses": {
            s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})
        },
        "n_ok": len(ok),
        "ok_wrong": sum(r["ok_wrong"] for r in rows),
        "ok_wrong_rate": sum(r["ok_wrong"] for r in rows) / max(n, 1),
        "ok_wrong_half_fwhm": sum(r["ok_wrong_half_fwhm"] for r in rows),
        "right_ok": len(right_ok),
        "right_ok_rate": len(right_ok) / max(n, 1),
        "n_supportable": len(sup),
        "right_ok_supportable": sum(r["status"] == "ok" and r["right"] for r in sup),
        "right_ok_supportable_rate": (
            sum(r["status"] == "ok" and r["right"] for r in sup) / len(sup) if sup else None
        ),
        "refused": n - len(ok),
        "lost": sum(r["lost"] for r in rows),
        "refused_unsupportable": sum(
            r["status"] != "ok" and not r["support"].get("supportable") for r in rows
        ),
        "median_abs_sag_error_pct_ok": float(np.median(err_ok)) if err_ok else None,
        "p90_abs_sag_error_pct_ok": float(np.percentile(err_ok, 90)) if err_ok else None,
        "median_measure_s": float(np.median(times)) if times else None,
        "median_render_s": float(np.median([r["time_s"]["render"] for r in rows]))
        if rows
        else None,
    }


def _bin(x, edges, labels):
    """The label of x among `edges` (len(labels) = len(edges) + 1); the last
    label also takes a missing or infinite x."""
    if x is None or not np.isfinite(x):
        return labels[-1]
    for e, lab in zip(edges, labels, strict=False):
        if x < e:
            return lab
    return labels[len(edges)]


SNR_BINS = ([5, 10, 30], ["< 5", "5-10", "10-30", ">= 30"])
NEAR_BINS = ([1.5, 3, 6], ["< 1.5", "1.5-3", "3-6", ">= 6"])
SPAN_BINS = ([60, 100], ["20-60 m", "60-100 m", "100-150 m"])
RANGE_BINS = ([5, 40, 80, 150], ["< 5 m (lab)", "5-40 m", "40-80 m", "80-150 m", ">= 150 m"])
MP_BINS = ([2, 5, 12], ["< 2 MP", "2-5 MP", "5-12 MP", "12-25 MP"])


def _near(r):
    x = r["support"].get("nearest_other_fwhm_p10", math.inf)
    return "none" if not np.isfinite(x) else _bin(x, *NEAR_BINS)


# name: (value of a scene row, the values in the order they are listed)
STRATA = {
    "family": (lambda r: f"family {r['family']}", ["family 1", "family 2"]),
    "supportable (rule)": (
        lambda r: "yes" if r["support"].get("supportable") else "no",
        ["yes", "no"],
    ),
    "visibility: median segment SNR": (
        lambda r: _bin(r["support"].get("median_segment_snr"), *SNR_BINS),
        SNR_BINS[1],
    ),
    "nearest other conductor kept along 90 % of the middle span (FWHM)": (
        _near,
        NEAR_BINS[1] + ["none"],
    ),
    "span": (
        lambda r: (
            "lab (~1 m)" if r["spec"]["kind"] == "lab" else _bin(r["spec"]["span_m"], *SPAN_BINS)
        ),
        ["lab (~1 m)"] + SPAN_BINS[1],
    ),
    "distance (mean range)": (
        lambda r: _bin(r["spec"]["mean_range_m"], *RANGE_BINS),
        RANGE_BINS[1],
    ),
    "photo size": (lambda r: _bin(r["spec"]["megapixels"], *MP_BINS), MP_BINS[1]),
    "layout": (lambda r: r["spec"]["configuration"], None),
}


def _pct(x) -> str:
    return "n/a" if x is None else f"{x:.3f} %"


def strata_table(rows: list[dict]) -> str:
    out = [
        "| stratum | value | n | supportable | right and ok | ok on a wrong curve (> 1 px) | "
        "(> 0.5 FWHM) | refused | refused but right | right and ok / supportable | "
        "median abs sag err (ok) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, (fn, order) in STRATA.items():
        groups: dict[str, list[dict]] = {}
        for r in rows:
            groups.setdefault(fn(r), []).append(r)
        listed = [v for v in (order or []) if v in groups] + sorted(set(groups) - set(order or []))
        for val in listed:
            s = summarise(groups[val])
            rs = s["right_ok_supportable_rate"]
            out.append(
                f"| {name} | {val} | {s['n']} | {s['n_supportable']} | {100 * s['right_ok_rate']:.0f} % | "
                f"{s['ok_wrong']} | {s['ok_wrong_half_fwhm']} | {s['refused']} | {s['lost']} | "
                f"{'n/a' if rs is None else f'{100 * rs:.0f} %'} | "
                f"{_pct(s['median_abs_sag_error_pct_ok'])} |"
            )
    return "\n".join(out)


def targets_table(summaries: dict[str, dict]) -> str:
    out = [
        "| set | n | statuses | ok on a wrong curve > 1 px (target <= 1 %) | > 0.5 FWHM | "
        "right and ok, all (>= 80 %) | right and ok, supportable (>= 95 %) | "
        "median abs sag err, ok (<= 0.15 %) | refused but right |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summaries.items():
        rs = s["right_ok_supportable_rate"]
        out.append(
            f"| {name} | {s['n']} | {s['statuses']} | {s['ok_wrong']} ({100 * s['ok_wrong_rate']:.1f} %) | "
            f"{s['ok_wrong_half_fwhm']} | {100 * s['right_ok_rate']:.1f} % ({s['right_ok']}) | "
            f"{'n/a' if rs is None else f'{100 * rs:.1f} %'} ({s['right_ok_supportable']}/{s['n_supportable']}) | "
            f"{_pct(s['median_abs_sag_error_pct_ok'])} | {s['lost']} |"
        )
    return "\n".join(out)


def wrong_list(rows: list[dict], fail_dir: Path) -> str:
    bad = [r for r in rows if r["ok_wrong"] or r["ok_wrong_half_fwhm"]]
    if not bad:
        return "No ok answers on a wrong curve."
    out = [
        "| family | scene | curve RMS | sag err | supportable | diagnosis | picture |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in bad:
        pic = f"[png]({fail_dir.name}/{Path(r['picture']).name})" if r.get("picture") else ""
        out.append(
            f"| {r['family']} | #{r['index']} | {r['curve_rms_px']:.2f} px ({r['curve_rms_fwhm']:.2f} FWHM) | "
            f"{bs._fmt(r['sag_error_pct'], '+.2f')} % | {r['support'].get('supportable')} | "
            f"{r.get('diagnosis', '')} | {pic} |"
        )
    return "\n".join(out)


# ----------------------------------------------------------------------------
# Driver.


def sources_hash() -> dict:
    """Hash of every sagjax source file the run imported (subpackages too)."""
    root = Path(sagjax.__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes())
    return {"sagjax_sources_sha256": h.hexdigest()[:16], "sagjax_path": str(root)}


def result_name(args) -> str:
    name = "families" + ("" if args.family == "both" else f"_f{args.family}")
    name += f"_seed{args.seed}" if args.seed else ""
    name += f"_n{args.n}" if (args.n != 120 and not args.quick) else ""
    name += "_noisy" if args.noisy else ""
    return name + ("_quick" if args.quick else "")


def rerun_command(args) -> str:
    return (
        "python benchmarks/families.py"
        + (f" --family {args.family}" if args.family != "both" else "")
        + (" --quick" if args.quick else (f" --n {args.n}" if args.n != 120 else ""))
        + (f" --seed {args.seed}" if args.seed else "")
        + (" --noisy" if args.noisy else "")
    )


def _line(r: dict) -> str:
    s = r["support"]
    return (
        f"[f{r['family']} #{r['index']}] {r['spec']['megapixels']:5.1f} MP {r['spec']['kind']:5s} "
        f"{r['spec']['configuration']:12s} span {r['spec']['span_m']:6.1f} m  {r['status']:16s} err "
        f"{bs._fmt(r['sag_error_pct'], '+7.3f')} % rms {r['curve_rms_px']:7.2f} px "
        f"({r['curve_rms_fwhm']:5.2f} FWHM)  sup {'Y' if s.get('supportable') else 'n'} "
        f"(SNR {s.get('median_segment_snr', math.nan):6.1f}, clear {s.get('clear_share', math.nan):.2f})  "
        f"render {r['time_s']['render']:4.1f} s measure {r['time_s']['measure']:5.1f} s"
        + (f"  WRONG: {r['diagnosis']}" if r.get("diagnosis") else "")
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", choices=["1", "2", "both"], default="both")
    ap.add_argument("--n", type=int, default=120, help="scenes per family")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="n = 12 per family, results *_quick.*")
    ap.add_argument(
        "--noisy", action="store_true", help="perturb clicks and ranges by their stated sigmas"
    )
    ap.add_argument(
        "--only", default="", help="F:I,F:I (family:index): rerun those scenes and print them"
    )
    ap.add_argument(
        "--only-json",
        type=Path,
        default=None,
        help="with --only: also write those scenes' rows (as in the full run's JSON) to this file, "
        "to substitute for a full run's rows where a variant changes only them",
    )
    args = ap.parse_args(argv)
    if args.quick:
        args.n = 12
    families = [1, 2] if args.family == "both" else [int(args.family)]
    name = result_name(args)
    fail_dir = RESULTS / f"{name}.failures"
    if args.only:  # single scenes: print them, write their pictures, leave the result files
        rows = []
        fingerprint = sources_hash() | library_state()
        for item in args.only.split(","):
            fam, i = (int(x) for x in item.split(":"))
            spec = specs_of(fam, i + 1, args.seed)[i]
            rows.append(run_scene(fam, i, spec, args.seed, args.noisy, fail_dir))
            print(_line(rows[-1]), flush=True)
        if args.only_json is not None:
            data = {"args": vars(args) | {"only_json": str(args.only_json)}, "library": fingerprint}
            args.only_json.write_text(
                json.dumps(data | {"scenes": rows}, indent=1, default=_default)
            )
            print(f"wrote {args.only_json}")
        return 0
    fail_dir.mkdir(parents=True, exist_ok=True)
    for old in fail_dir.glob("*.png"):  # pictures of an earlier run would mislead
        old.unlink()
    # Which code the numbers belong to, taken when the run starts: a run from
    # a worktree with uncommitted changes says so (session 13 stored such
    # runs as the landed code's).
    fingerprint = sources_hash() | library_state()
    t_all = time.perf_counter()
    rows = []
    for fam in families:
        for i, spec in enumerate(specs_of(fam, args.n, args.seed)):
            try:
                row = run_scene(fam, i, spec, args.seed, args.noisy, fail_dir)
            except Exception:  # a generator or support failure is this script's bug: say so, go on
                traceback.print_exc()
                print(
                    f"[f{fam} #{i}] SKIPPED: the scene could not be rendered or judged", flush=True
                )
                continue
            rows.append(row)
            print(_line(row), flush=True)
    wall = time.perf_counter() - t_all
    summaries = {f"family {f}": summarise([r for r in rows if r["family"] == f]) for f in families}
    if len(families) > 1:
        summaries["both"] = summarise(rows)
    md = "\n".join(
        [
            "Scenes: "
            + ", ".join(
                {
                    1: f"family 1 = `synth.broad_set({args.n}, seed={args.seed})`",
                    2: f"family 2 = `synth.family2_set({args.n}, seed={args.seed})`",
                }[f]
                for f in families
            )
            + f"; scene i rendered with seed {RENDER_SEED_STRIDE} x {args.seed} + i; "
            + (
                "noisy inputs (clicks and ranges perturbed by the record's stated sigmas)"
                if args.noisy
                else "exact inputs"
            )
            + "; photo decoded from the rendered JPEG; `measure(record, image=gray)` at its defaults "
            f"(refine, catenary, uncertainty none). Wall time {wall / 60:.1f} min. sagjax sources sha256 "
            f"{fingerprint['sagjax_sources_sha256']} (every .py under sagjax/), {library_line(fingerprint)}.",
            "",
            "Sag error: of the sag an ok answer reports (`Measurement.sag_m`, after the joint refit), "
            "of the candidate's for a refused one (the image fit's alone: `candidate_error_pct`). ",
            f"Right = curve RMS to the true centreline <= {RMS_OK_PX:g} px; ok on a wrong curve = status ok "
            f"and RMS > {RMS_OK_PX:g} px (second column: > {HALF_FWHM:g} blur FWHM of the scene); refused but "
            "right = not ok, candidate curve within 1 px RMS (a lost answer).",
            "",
            f"Supportability, stated before any estimator result was seen (`synth.support`): {RULE}.",
            "",
            "## Against the targets of issue 10",
            "",
            targets_table(summaries),
            "",
            "## By stratum",
            "",
            strata_table(rows),
            "",
            "## Ok on a wrong curve",
            "",
            wrong_list(rows, fail_dir),
            "",
            "## Time per scene (median)",
            "",
            "| set | render | measure |",
            "|---|---|---|",
        ]
        + [
            f"| {k} | {bs._fmt(s['median_render_s'], '.1f')} s | {bs._fmt(s['median_measure_s'], '.1f')} s |"
            for k, s in summaries.items()
        ]
    )
    data = {
        "args": {
            "family": args.family,
            "n": args.n,
            "seed": args.seed,
            "quick": args.quick,
            "noisy": args.noisy,
        },
        "render_seed": f"{RENDER_SEED_STRIDE} * seed + index",
        "library": fingerprint,
        "rule": RULE,
        "thresholds": {"rms_ok_px": RMS_OK_PX, "half_fwhm": HALF_FWHM, **TARGETS},
        "summary": summaries,
        "wall_time_s": wall,
        "scenes": rows,
    }
    pj, pm = write_results(name, data, md, rerun=rerun_command(args))
    print(targets_table(summaries))
    print(f"wrote {pj} and {pm}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
