"""Coverage of the 95 % sag intervals on synthetic spans with honestly perturbed inputs.

Each trial renders one random scene (`synth.broad_set`: spans 20-150 m and lab
threads, oblique views, inclined spans, clutter, faint wires, lens distortion,
non-level cameras) with the TRUE camera, then writes the record a real crew
would hand in: every input the crew measures carries an error drawn from the
uncertainty the record states, drawn per trial:

- ranges: true + N(0, range_sigma_m), range_sigma_m log-uniform in
  [0.02, 0.5] m (lab threads at ~1 m: [0.001, 0.02] m, a tape or a laser
  distance meter), times one shared scale factor N(1, range_scale_sigma),
  range_scale_sigma uniform in [0, 0.2 %];
- clicks: true ends + N(0, click_sigma_px), click_sigma_px uniform in [1, 4];
- camera: each intrinsic + N(0, camera_std) (fx, fy: 0.1-0.3 % of f; cx, cy:
  1-3 px; k1: 0.005 where the lens has distortion); the record carries the
  perturbed "calibrated" camera plus camera_std;
- levelling: true roll/pitch + N(0, level_sigma_deg), each in [0.05, 0.3] deg.

Then one `measure(..., uncertainty="mcmc")` call (default sampler settings)
gives both the MCMC interval and the linear budget of the same fit
(`uncertainty["linear"]`, computed by the same code path `uncertainty="linear"`
runs; with `--no-mcmc` the script calls `uncertainty="linear"` instead). Truth
is `scene.truth["sag_m"]`; nothing is tuned to it.

Because the script knows every input's actual error, it also splits each
trial's sag error into the part the budget's sensitivities predict from the
input errors (sum of sensitivity x error) and the rest (wire localisation,
model and image effects), which tells which part of the uncertainty model is
mis-stated when coverage is off.

`--family 2` draws the scenes from the second generator instead
(`synth.family2.family2_set`, at their own sizes, 2-25 MP) with the same
perturbation of the inputs. Each trial also records how far the fitted curve
is from the true wire (`curve_rms_px`): an ok answer more than 1 px RMS off
is reported as an ok answer on a wrong curve.

Trials are appended to a JSONL checkpoint as they finish; rerunning resumes.
Run it in the background:

    nohup python benchmarks/coverage.py --n 400 > /tmp/coverage.log 2>&1 &
    python benchmarks/coverage.py --report   # summarise what has finished

`--n` counts trials that produced an interval; refused scenes are counted
and reported separately (the scene draw goes on until `--n` is reached or
`--max-scenes` have been tried).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import broad_set as bs  # noqa: E402
from _common import RESULTS, hypothesis_rows, map_scenes, scalars, write_results  # noqa: E402

from sagjax import measure, synth  # noqa: E402
from sagjax._conductor import curves_apart_px, two_lines_resolved  # noqa: E402
from sagjax._uncertainty import WIRE_BIAS_ROW  # noqa: E402
from sagjax.synth import family2 as f2  # noqa: E402

TARGET_PX = 2000  # longer image side: moderate, and one image size (one compile)
QUICK_MCMC = {"n_steps": 400, "burn": 100}
CAM_KEYS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


# ----------------------------------------------------------------------------
# Stated uncertainties and the crew's record.


def draw_uncertainties(rng: np.random.Generator, lab: bool, has_dist: bool, f_px: float) -> dict:
    """The uncertainties this trial's record states (drawn, then honoured)."""
    if lab:
        range_sigma = math.exp(rng.uniform(math.log(0.001), math.log(0.02)))
    else:
        range_sigma = math.exp(rng.uniform(math.log(0.02), math.log(0.5)))
    cam_std = {
        "fx": rng.uniform(0.001, 0.003) * f_px,
        "fy": rng.uniform(0.001, 0.003) * f_px,
        "cx": rng.uniform(1.0, 3.0),
        "cy": rng.uniform(1.0, 3.0),
    }
    if has_dist:
        cam_std["k1"] = 0.005
    return {
        "range_sigma_m": range_sigma,
        "range_scale_sigma": rng.uniform(0.0, 0.002),
        "click_sigma_px": rng.uniform(1.0, 4.0),
        "camera_std": cam_std,
        "level_sigma_deg": [rng.uniform(0.05, 0.3), rng.uniform(0.05, 0.3)],
    }


def perturbed_record(scene, unc: dict, rng: np.random.Generator) -> tuple[dict, dict]:
    """The crew's record (inputs = truth + errors drawn from the stated
    uncertainties) and the errors themselves (record minus truth)."""
    true = scene.record
    cam_true = dict(true["camera"])
    cam = dict(cam_true)
    dist = list(cam_true["dist"])
    cam_err = {}
    for k, s in unc["camera_std"].items():
        e = float(rng.normal(0.0, s))
        cam_err[k] = e
        if k in ("fx", "fy", "cx", "cy"):
            cam[k] = cam_true[k] + e
        else:
            dist[CAM_KEYS.index(k) - 4] += e
    cam["dist"] = dist
    ends_true = np.asarray(scene.truth["ends_px"], float)
    ends = ends_true + rng.normal(0.0, unc["click_sigma_px"], (2, 2))
    r_true = np.asarray(scene.truth["ranges_m"], float)
    scale = 1.0 + rng.normal(0.0, unc["range_scale_sigma"])
    noise = rng.normal(0.0, unc["range_sigma_m"], 2)
    ranges = r_true * scale + noise
    ranges = np.maximum(ranges, 0.05)  # a rangefinder never reads negative
    level = np.asarray(unc["level_sigma_deg"])
    roll = true["roll_deg"] + rng.normal(0.0, level[0])
    pitch = true["pitch_deg"] + rng.normal(0.0, level[1])
    rec = {
        "image": "trial.jpg",
        "camera": cam,
        "camera_std": unc["camera_std"],
        "ends_px": ends.tolist(),
        "ranges_m": ranges.tolist(),
        "click_sigma_px": unc["click_sigma_px"],
        "range_sigma_m": unc["range_sigma_m"],
        "range_scale_sigma": unc["range_scale_sigma"],
        "roll_deg": float(roll),
        "pitch_deg": float(pitch),
        "level_sigma_deg": list(map(float, level)),
    }
    # Errors keyed like the budget's input names (record value minus truth).
    err = {
        "end 1 x (px)": ends[0, 0] - ends_true[0, 0],
        "end 1 y (px)": ends[0, 1] - ends_true[0, 1],
        "end 2 x (px)": ends[1, 0] - ends_true[1, 0],
        "end 2 y (px)": ends[1, 1] - ends_true[1, 1],
        # The model's ranges are theta_r * theta_scale, and d sag/d scale =
        # sum r_i d sag/d r_i, so the scale error and the independent range
        # errors can be attributed to their own rows (their sum is the same).
        "range 1 (m)": noise[0],
        "range 2 (m)": noise[1],
        "range scale": scale - 1.0,
        "roll (deg)": roll - true["roll_deg"],
        "pitch (deg)": pitch - true["pitch_deg"],
        **{f"camera {k}": v for k, v in cam_err.items()},
    }
    return rec, {k: float(v) for k, v in err.items()}


# ----------------------------------------------------------------------------
# One trial.


def nearest_conductor_px(truth: dict) -> float:
    """Median distance (px) from the measured wire's centreline to the nearest
    other conductor in the image (inf if none): below ~3 px their ridges blend."""
    from scipy.spatial import cKDTree

    main = np.asarray(truth["centreline_px"], float)[::4]
    best = float("inf")
    for c in truth["clutter_conductors"]:
        pts = np.asarray(c["centreline_px"], float)
        if len(pts) == 0 or len(main) == 0:
            continue
        d, _ = cKDTree(pts).query(main)
        best = min(best, float(np.median(d)))
    return best


def specs_of(family: int, n: int, seed: int) -> list:
    """Scene specs of a trial set: family 1 (`synth.broad_set`) or family 2
    (`synth.family2.family2_set`, another renderer; spec i depends only on
    (seed, i) in both)."""
    return synth.broad_set(n, seed=seed) if family == 1 else f2.family2_set(n, seed=seed)


def render_trial(family: int, spec, i: int):
    """Family 1 rescaled to TARGET_PX on the longer side (one image size);
    family 2 at its own size (2-25 MP, part of what it tests)."""
    if family == 1:
        spec = synth.with_image_scale(
            spec, TARGET_PX / max(spec.camera["width"], spec.camera["height"])
        )
        return spec, synth.render(spec, seed=i)
    return spec, f2.render_family2(spec, seed=i)


def scene_summary(spec, scene) -> dict:
    """Geometry and appearance numbers used to split the results."""
    tr = scene.truth
    e = np.asarray(tr["ends_world_m"])
    pos = np.asarray(spec.position_m)
    u = (e[1] - e[0])[:2]
    u /= np.linalg.norm(u)
    v = (0.5 * (e[0] + e[1]) - pos)[:2]
    v /= np.linalg.norm(v)
    oblique = math.degrees(math.asin(min(1.0, abs(float(np.dot(u, v))))))  # 0 = frontal
    lab = getattr(spec, "background", None) == "lab" or getattr(spec, "kind", "") == "lab"
    return {
        "lab": lab,
        "background": getattr(spec, "background", None) or ("lab" if lab else spec.sky),
        "span_m": tr["span_m"],
        "sag_ratio": tr["sag_ratio"],
        "height_difference_m": tr["height_difference_m"],
        "distance_m": float(np.mean(tr["ranges_m"])),
        "oblique_deg": oblique,
        "true_roll_deg": tr["roll_deg"],
        "true_pitch_deg": tr["pitch_deg"],
        "has_distortion": bool(np.any(np.asarray(spec.camera["dist"]) != 0)),
        "wire_width_px": tr["wire_width_px"],
        "wire_contrast": spec.wire_contrast,
        "occluded_fraction": tr["occluded_fraction"],
        "n_clutter_conductors": len(tr["clutter_conductors"]),
        "nearest_conductor_px": nearest_conductor_px(tr),
        "image_size_px": [spec.camera["width"], spec.camera["height"]],
    }


def crowding(m) -> dict:
    """What the photo shows of other conductors near the fitted curve, per
    trial, for choosing a scene-adaptive systematic term offline (issue 11):
    the nearest other hypothesis (RMS px apart, and in line-spread stds),
    the per-segment offset of a second line the two-line fit resolves
    (`_conductor.two_lines_resolved`; None elsewhere), and
    the unresolved neighbours of rule 4 (`close_rivals`)."""
    fit = m.fit
    if fit is None or not getattr(fit, "hypotheses", None):
        return {}
    win = fit.hypotheses[fit.choice.index]
    w = max(float(win.stations.lsf_std_px), 1e-6)
    apart = [
        curves_apart_px(win.curve_px, h.curve_px)
        for j, h in enumerate(fit.hypotheses)
        if j != fit.choice.index
    ]
    second = []
    for t in (fit.surroundings or {}).get("merge_tests", []):
        if not two_lines_resolved(t):
            second.append(None)
            continue
        c = np.asarray(t.two.centres_px, float)
        second.append(float(c[np.argmax(np.abs(c))]))
    rivals = m.diagnostics.get("close_rivals") or []
    return {
        "nearest_hypothesis_px": min(apart) if apart else None,
        "nearest_hypothesis_widths": min(apart) / w if apart else None,
        "second_line_offset_px": second,
        "close_rival_log_odds": [r["log_odds"] for r in rivals],
        "close_rival_min_offset_px": min(
            (abs(o) for r in rivals for o in r["offsets_px"]), default=None
        ),
    }


def trial_inputs(family: int, spec, seed: int, i: int):
    """Trial i's scene and what the crew hands in: (spec as rendered, scene,
    its summary, the stated uncertainties, the perturbed record, the inputs'
    actual errors), from the trial's own random stream (the probes rebuild a
    trial with it)."""
    spec, scene = render_trial(family, spec, i)
    rng = np.random.default_rng([seed, i, 7])
    info = scene_summary(spec, scene)
    f_px = 0.5 * (spec.camera["fx"] + spec.camera["fy"])
    unc = draw_uncertainties(rng, info["lab"], info["has_distortion"], f_px)
    rec, err = perturbed_record(scene, unc, rng)
    return spec, scene, info, unc, rec, err


def run_trial(
    i: int, spec, seed: int, use_mcmc: bool, mcmc_options: dict | None, family: int = 1
) -> dict:
    spec, scene, info, unc, rec, err = trial_inputs(family, spec, seed, i)
    gray = scene.gray()
    truth_px = np.asarray(scene.truth["centreline_px"], float)
    t0 = time.perf_counter()
    m = measure(
        rec,
        image=gray,
        uncertainty="mcmc" if use_mcmc else "linear",
        mcmc_options=mcmc_options,
    )
    out = {
        "index": i,
        "seed": seed,
        "family": family,
        "true_sag_m": scene.truth["sag_m"],
        "scene": info,
        "stated": unc,
        "input_errors": err,
        "status": m.status,
        "message": m.message,
        "seconds": time.perf_counter() - t0,
        "candidate_sag_m": m.diagnostics.get("candidate_sag_m"),
        "support_fraction": m.diagnostics.get("support_fraction"),
        "wire_residual_rms_px": m.diagnostics.get("wire_residual_rms_px"),
        "end_shift_px": m.diagnostics.get("end_shift_px"),
        "lsf_std_px": m.diagnostics.get("lsf_std_px"),
        "wire_centre_offset_px": m.diagnostics.get("wire_centre_offset_px"),
        "centre_offsets_px": (m.fit.surroundings or {}).get("centre_offsets_px") if m.fit else None,
        "centre_std_px": (m.fit.surroundings or {}).get("centre_std_px") if m.fit else None,
        "merge_delta_chi2": [
            None if t is None else t.delta_chi2
            for t in (m.fit.surroundings or {}).get("merge_tests", [])
        ]
        if m.fit is not None and hasattr(m.fit, "surroundings")
        else None,
        "diagnostics": scalars(m.diagnostics),
        **crowding(m),
        # Every hypothesis the choice saw (benchmarks/_common.hypothesis_rows):
        # a rule that only refuses more can be re-judged from the checkpoint.
        "hypotheses": hypothesis_rows(m, truth_px),
        # How far the fitted curve is from the true wire (ok on a wrong curve:
        # > 1 px RMS, as in benchmarks/families.py), and the scene's blur.
        "curve_rms_px": bs.curve_rms(m.curve_px, truth_px)["rms_px"]
        if m.curve_px is not None
        else None,
        "lsf_fwhm_px": scene.truth.get("lsf_fwhm_px"),
    }
    if m.uncertainty is None:
        return out
    u = m.uncertainty
    out["linear"] = u["linear"]
    out["budget"] = m.budget
    if "mcmc" in u:
        out["mcmc"] = {k: v for k, v in u["mcmc"].items()}
        out["linear_vs_mcmc"] = u["linear_vs_mcmc"]
    return out


# ----------------------------------------------------------------------------
# Checkpoint and summary.


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o))


def load_trials(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a half-written last line after a kill
                pass
    return rows


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score 95 % band of a binomial share."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (c - h, c + h)


def _cov(rows, key_interval) -> dict:
    ivs = [key_interval(r) for r in rows]
    hits = [lo <= r["true_sag_m"] <= hi for r, (lo, hi) in zip(rows, ivs, strict=True)]
    k, n = int(sum(hits)), len(hits)
    lo, hi = wilson(k, n)
    # Mean full width of the 95 % interval over the true sag: what a stratum's
    # coverage costs (an interval can cover by being wide).
    width = [(b - a) / r["true_sag_m"] for r, (a, b) in zip(rows, ivs, strict=True)]
    return {
        "n": n,
        "covered": k,
        "share": k / n if n else float("nan"),
        "band95": [lo, hi],
        "mean_width_over_sag": float(np.mean(width)) if n else float("nan"),
    }


def _fmt_cov(c: dict) -> str:
    if not c["n"]:
        return "n = 0"
    return f"{100 * c['share']:.1f} % ({c['covered']}/{c['n']}; band {100 * c['band95'][0]:.1f}-{100 * c['band95'][1]:.1f} %)"


def _lin_iv(r):
    return r["linear"]["interval_95_m"]


IMAGE_SHARE = 1.5e-4  # the systematic wire term's fixed share of the image before 588573b


def restated_std(u, contribution, b, b_new):
    """A linear std with its systematic wire row re-stated for another b: the
    row is sensitivity x b, so u_new^2 = u^2 - c^2 + (c b_new / b)^2 (first
    order: the refit's small shift with b is ignored). Arrays or floats."""
    rest = np.maximum(np.square(u) - np.square(contribution), 0.0)
    return np.sqrt(rest + np.square(np.asarray(contribution) / np.maximum(b, 1e-12) * b_new))


def _image_share_iv(r):
    """The linear interval with the systematic wire row at IMAGE_SHARE of the
    longer image side instead of the library's (the other rows and the
    estimate stay)."""
    row = next((x for x in r["budget"] if x["input"] == WIRE_BIAS_ROW), None)
    if row is None or not row["std"]:
        return r["linear"]["interval_95_m"]
    b_old = IMAGE_SHARE * max(r["scene"]["image_size_px"])
    u_old = float(restated_std(r["linear"]["std_m"], row["contribution_m"], row["std"], b_old))
    k = r["linear"].get("coverage_factor", 2.0)
    return [r["linear"]["sag_m"] - k * u_old, r["linear"]["sag_m"] + k * u_old]


def _mc_iv(r):
    return r["mcmc"]["interval_95_m"]


def _z(rows, est, std) -> np.ndarray:
    return np.array([(est(r) - r["true_sag_m"]) / std(r) for r in rows])


def _zstats(z: np.ndarray) -> dict:
    if len(z) == 0:
        return {"n": 0}
    q = np.quantile(z, [0.025, 0.16, 0.5, 0.84, 0.975])
    mad = 1.4826 * np.median(np.abs(z - np.median(z)))
    return {
        "n": int(len(z)),
        "mean": float(np.mean(z)),
        "std": float(np.std(z, ddof=1)) if len(z) > 1 else float("nan"),
        "robust_std_mad": float(mad),
        "share_abs_gt_2": float(np.mean(np.abs(z) > 2)),
        "share_abs_gt_3": float(np.mean(np.abs(z) > 3)),
        "quantiles_2.5_16_50_84_97.5": q.tolist(),
    }


def _predicted_input_error(r, sign: float = 1.0) -> tuple[float, float]:
    """(sum of sensitivity x actual input error, linear std of the inputs alone).

    `sign` = -1 reads the budget's sensitivities with the opposite sign (see
    `_sensitivity_sign`)."""
    s, var = 0.0, 0.0
    for row in r["budget"]:
        if row["sensitivity"] is None:
            continue
        s += sign * row["sensitivity"] * r["input_errors"].get(row["input"], 0.0)
        var += row["contribution_m"] ** 2
    return s, math.sqrt(var)


def _sensitivity_sign(rows) -> tuple[float, float]:
    """Least-squares slope of the actual sag error on the error the budget's
    sensitivities predict from the known input errors: ~+1 if the library's
    `sensitivity` is d sag / d input, ~-1 if its sign is flipped."""
    pred = np.array([_predicted_input_error(r)[0] for r in rows])
    err = np.array([r["linear"]["sag_m"] - r["true_sag_m"] for r in rows])
    u = np.array([r["linear"]["std_m"] for r in rows])
    p, e = pred / u, err / u
    slope = float(np.dot(p, e) / max(np.dot(p, p), 1e-300))
    return (1.0 if slope >= 0 else -1.0), slope


def _wire_std(r) -> float:
    """Combined budget std of the image rows: the random wire localisation
    and (sagjax >= the wire-bias change) its smooth systematic part."""
    return math.sqrt(
        sum(
            b["contribution_m"] ** 2
            for b in r["budget"]
            if b["input"].startswith("wire localisation")
        )
    )


MAX_WIRE_SCATTER_PX = 0.5  # sagjax._measure's refusal threshold since e30ef51


def _scatter_ok(r) -> bool:
    s = r.get("wire_residual_rms_px")
    return s is None or not math.isfinite(s) or s <= MAX_WIRE_SCATTER_PX


def _range_class(r) -> str:
    s = r["stated"]["range_sigma_m"]
    if r["scene"]["lab"]:
        return "lab (1-20 mm)"
    return "0.02-0.05 m" if s < 0.05 else ("0.05-0.15 m" if s < 0.15 else "0.15-0.5 m")


def _distance_class(r) -> str:
    d = r["scene"]["distance_m"]
    return (
        "< 5 m (lab)"
        if d < 5
        else ("5-60 m" if d < 60 else ("60-150 m" if d < 150 else ">= 150 m"))
    )


def summarise(rows: list[dict], meta: dict) -> tuple[dict, str]:
    with_iv = [r for r in rows if "linear" in r]
    mc = [r for r in with_iv if "mcmc" in r]
    lin_valid = [r for r in with_iv if r["linear"]["valid"]]
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    ok_rms = [r.get("curve_rms_px") for r in rows if r["status"] == "ok" and "curve_rms_px" in r]
    # The crew's risk: an ok answer on a wrong curve whose own 95 % interval
    # misses the true sag (a wrong curve inside its interval is a wrong wire
    # but not a wrong number).
    wrong_iv = _cov(
        [r for r in with_iv if r["status"] == "ok" and (r.get("curve_rms_px") or 0.0) > 1.0],
        _lin_iv,
    )
    cov = {
        "mcmc": _cov(mc, _mc_iv),
        "linear_valid": _cov(lin_valid, _lin_iv),
        "linear_all": _cov(with_iv, _lin_iv),
        "linear_on_mcmc_trials": _cov(mc, _lin_iv),
        "mcmc_chain_valid": _cov([r for r in mc if r["mcmc"]["valid"]], _mc_iv),
        # sagjax >= e30ef51 refuses fits whose wire points scatter > 0.5 px; this
        # emulates that rule on trials run before it (same number, same test).
        "linear_scatter_le_0.5px": _cov([r for r in with_iv if _scatter_ok(r)], _lin_iv),
        "mcmc_scatter_le_0.5px": _cov([r for r in mc if _scatter_ok(r)], _mc_iv),
    }
    width = {
        "linear_mean_rel": float(
            np.mean([np.diff(_lin_iv(r))[0] / r["true_sag_m"] for r in with_iv])
        )
        if with_iv
        else None,
        "mcmc_mean_rel": float(np.mean([np.diff(_mc_iv(r))[0] / r["true_sag_m"] for r in mc]))
        if mc
        else None,
        "linear_median_rel": float(
            np.median([np.diff(_lin_iv(r))[0] / r["true_sag_m"] for r in with_iv])
        )
        if with_iv
        else None,
    }
    z_lin = _z(with_iv, lambda r: r["linear"]["sag_m"], lambda r: r["linear"]["std_m"])
    z_mc = _z(mc, lambda r: r["mcmc"]["sag_median_m"], lambda r: r["mcmc"]["sag_std_m"])
    kept = [r for r in with_iv if _scatter_ok(r)]
    z_lin_kept = _z(kept, lambda r: r["linear"]["sag_m"], lambda r: r["linear"]["std_m"])
    # Error split: what the input errors explain vs the rest (image side).
    sign, slope = _sensitivity_sign(with_iv) if with_iv else (1.0, float("nan"))
    pred_u = np.array([_predicted_input_error(r, sign) for r in with_iv]).reshape(-1, 2)
    pred, u_in = pred_u[:, 0], pred_u[:, 1]
    u_wire = np.array([_wire_std(r) for r in with_iv])
    err = np.array([r["linear"]["sag_m"] - r["true_sag_m"] for r in with_iv])
    rest = err - pred
    z_image = rest / np.maximum(u_wire, 1e-300)
    near = np.array([_near_class(r) for r in with_iv], dtype=object)
    split = {
        "sensitivity_sign_used": sign,
        "slope_error_on_library_prediction": slope,
        "z_inputs_part (pred / u_inputs)": _zstats(pred / np.maximum(u_in, 1e-300)),
        "z_image_part (rest / u_wire)": _zstats(z_image),
        "z_total_linear": _zstats(z_lin),
        "z_image_part, another conductor < 3 px": _zstats(
            z_image[[c.startswith("another") for c in near]]
        ),
        "z_image_part, nearest other conductor >= 3 px": _zstats(
            z_image[[c.startswith("nearest") for c in near]]
        ),
        "median_share_of_variance_from_wire": float(
            np.median(u_wire**2 / np.maximum(u_wire**2 + u_in**2, 1e-300))
        )
        if len(u_wire)
        else None,
    }
    # Per-input check: error x sensitivity / contribution should be ~N(0, 1).
    per_input = {}
    for r in with_iv:
        for row in r["budget"]:
            if row["sensitivity"] is None or row["contribution_m"] <= 0:
                continue
            e = r["input_errors"].get(row["input"])
            if e is None:
                continue
            per_input.setdefault(row["input"], []).append(e / row["std"])
    per_input_z = {k: _zstats(np.array(v)) for k, v in per_input.items()}
    # Each input's share of the actual error (sensitivity x error, over u):
    # its spread should match contribution / u on average.
    per_input_part: dict[str, dict] = {}
    for name in per_input:
        part = [
            sign * row["sensitivity"] * r["input_errors"][row["input"]] / r["linear"]["std_m"]
            for r in with_iv
            for row in r["budget"]
            if row["input"] == name and row["sensitivity"] is not None
        ]
        stated = [
            row["contribution_m"] / r["linear"]["std_m"]
            for r in with_iv
            for row in r["budget"]
            if row["input"] == name
        ]
        per_input_part[name] = {
            "rms_actual_over_u": float(np.sqrt(np.mean(np.square(part)))),
            "rms_stated_over_u": float(np.sqrt(np.mean(np.square(stated)))),
            "mean_actual_over_u": float(np.mean(part)),
        }

    def by(key_fn, pool, iv):
        groups: dict[str, list] = {}
        for r in pool:
            groups.setdefault(key_fn(r), []).append(r)
        return {k: _cov(v, iv) for k, v in sorted(groups.items())}

    top = lambda r: r["budget"][0]["input"]  # noqa: E731
    lab_field = lambda r: "lab" if r["scene"]["lab"] else "field"  # noqa: E731
    clutter = lambda r: (  # noqa: E731
        "clutter conductors" if r["scene"]["n_clutter_conductors"] else "no clutter conductor"
    )
    splits = {
        "by_top_input_linear": by(top, with_iv, _lin_iv),
        "by_top_input_mcmc": by(top, mc, _mc_iv),
        "by_range_sigma_linear": by(_range_class, with_iv, _lin_iv),
        "by_range_sigma_mcmc": by(_range_class, mc, _mc_iv),
        "by_distance_linear": by(_distance_class, with_iv, _lin_iv),
        "by_lab_field_linear": by(lab_field, with_iv, _lin_iv),
        "by_clutter_linear": by(clutter, with_iv, _lin_iv),
        "by_distortion_linear": by(
            lambda r: "distorted lens" if r["scene"]["has_distortion"] else "no distortion",
            with_iv,
            _lin_iv,
        ),
        "by_wire_scatter_linear": by(
            lambda r: "scatter <= 0.5 px" if _scatter_ok(r) else "scatter > 0.5 px",
            with_iv,
            _lin_iv,
        ),
        "by_nearest_conductor_linear": by(_near_class, with_iv, _lin_iv),
        "by_nearest_conductor_mcmc": by(_near_class, mc, _mc_iv),
        "by_sag_ratio_linear": by(
            lambda r: "sag/span < 5 %" if r["scene"]["sag_ratio"] < 0.05 else "sag/span >= 5 %",
            with_iv,
            _lin_iv,
        ),
        "by_linear_valid_flag": by(
            lambda r: "valid" if r["linear"]["valid"] else "flagged invalid", with_iv, _lin_iv
        ),
    }
    # The same strata with the systematic wire row replayed at the fixed
    # image-size share the library used before 588573b (1.5e-4 of the longer
    # side): same fit, same sensitivities, only that row rescaled. What the
    # scene-read term changed, on the same trials.
    for name, fn in (
        ("lab_field", lab_field),
        ("clutter", clutter),
        ("distance", _distance_class),
        ("nearest_conductor", _near_class),
    ):
        splits[f"by_{name}_linear_image_share_replayed"] = by(fn, with_iv, _image_share_iv)
    lvm = [r["linear_vs_mcmc"] for r in mc]
    lvm_sum = {}
    if lvm:
        u = np.array([r["linear"]["std_m"] for r in mc])
        dl = np.array([x["delta_low_m"] for x in lvm]) / u
        dh = np.array([x["delta_high_m"] for x in lvm]) / u
        ratio = np.array([r["mcmc"]["sag_std_m"] / r["linear"]["std_m"] for r in mc])
        lvm_sum = {
            "n": len(lvm),
            "share_linear_adequate": float(np.mean([x["linear_adequate"] for x in lvm])),
            "delta_low_over_u_median": float(np.median(dl)),
            "delta_high_over_u_median": float(np.median(dh)),
            "delta_over_u_p90": float(np.quantile(np.maximum(dl, dh), 0.9)),
            "mcmc_std_over_linear_std_median": float(np.median(ratio)),
            "mcmc_std_over_linear_std_p05_p95": np.quantile(ratio, [0.05, 0.95]).tolist(),
            "acceptance_median": float(
                np.median([r["mcmc"]["diagnostics"]["acceptance_fraction"] for r in mc])
            ),
            "chain_over_tau_median": float(
                np.median([r["mcmc"]["diagnostics"]["chain_over_tau"] for r in mc])
            ),
            "share_chain_valid": float(np.mean([r["mcmc"]["valid"] for r in mc])),
        }
    top_counts: dict[str, int] = {}
    for r in with_iv:
        top_counts[top(r)] = top_counts.get(top(r), 0) + 1
    data = {
        "meta": meta,
        "n_scenes": len(rows),
        "ok_curve_rms_px": ok_rms,
        "ok_wrong_curve_with_interval": wrong_iv["n"],
        "ok_wrong_curve_truth_outside_interval": wrong_iv["n"] - wrong_iv["covered"],
        "n_with_interval": len(with_iv),
        "n_mcmc": len(mc),
        "statuses": statuses,
        "share_linear_flagged_invalid": float(np.mean([not r["linear"]["valid"] for r in with_iv]))
        if with_iv
        else None,
        "coverage": cov,
        "interval_width": width,
        "z_linear": _zstats(z_lin),
        "z_mcmc": _zstats(z_mc),
        "z_linear_scatter_le_0.5px": _zstats(z_lin_kept),
        "error_split": split,
        "per_input_error_over_stated_std": per_input_z,
        "per_input_part_over_u": per_input_part,
        "libraries": sorted({json.dumps(r.get("library")) for r in rows}),
        "splits": splits,
        "top_input_counts": top_counts,
        "linear_vs_mcmc": lvm_sum,
        "seconds_per_trial_median": float(np.median([r["seconds"] for r in rows]))
        if rows
        else None,
    }
    return data, _markdown(data)


def _markdown(d: dict) -> str:
    c = d["coverage"]
    L = [f"Command: `{d['meta']['command']}` (the header's rerun line names the result file).\n"]
    L.append(
        (
            f"Synthetic trials (`synth.broad_set`, seed {d['meta']['seed']}, longer side {TARGET_PX} px): "
            if d["meta"].get("family", 1) == 1
            else f"Synthetic trials (family 2, `synth.family2.family2_set`, seed {d['meta']['seed']}, "
            "at their own sizes, 2-25 MP): "
        )
        + f"{d['n_scenes']} scenes drawn, {d['n_with_interval']} gave an interval, "
        f"{d['n_mcmc']} of those with MCMC ({d['meta']['mcmc_settings']}). Inputs perturbed by their "
        "stated uncertainties (see the script's docstring); truth = rendered catenary's sag.\n"
    )
    L.append("## Coverage of the 95 % interval (target 93-97 %)\n")
    L.append("| interval | coverage (Wilson 95 % band) |\n|---|---|")
    L.append(f'| MCMC (`uncertainty="mcmc"`) | {_fmt_cov(c["mcmc"])} |')
    L.append(f"| MCMC, chain passed its own checks | {_fmt_cov(c['mcmc_chain_valid'])} |")
    L.append(f"| linear, not flagged invalid | {_fmt_cov(c['linear_valid'])} |")
    L.append(f"| linear, all | {_fmt_cov(c['linear_all'])} |")
    L.append(f"| linear, on the MCMC trials | {_fmt_cov(c['linear_on_mcmc_trials'])} |")
    L.append(
        f"| linear, wire scatter <= 0.5 px (the refusal rule of sagjax >= e30ef51, applied after the fact) | {_fmt_cov(c['linear_scatter_le_0.5px'])} |"
    )
    L.append(f"| MCMC, wire scatter <= 0.5 px | {_fmt_cov(c['mcmc_scatter_le_0.5px'])} |")
    w = d["interval_width"]
    L.append(
        f"\nMean 95 % interval width / true sag: linear {_pct(w['linear_mean_rel'])} "
        f"(median {_pct(w['linear_median_rel'])}), MCMC {_pct(w['mcmc_mean_rel'])}.\n"
    )
    L.append("## Refusals and flags\n")
    L.append("| status | scenes |\n|---|---|")
    for k, v in sorted(d["statuses"].items(), key=lambda kv: -kv[1]):
        L.append(f"| {k} | {v} ({100 * v / d['n_scenes']:.0f} %) |")
    oks = [r for r in d.get("ok_curve_rms_px", []) if r is not None]
    if oks:
        wrong = sum(x > 1.0 for x in oks)
        L.append(
            f"\nok on a wrong curve (fitted curve > 1 px RMS from the true wire): {wrong} of {len(oks)} "
            f"ok answers ({100 * wrong / len(oks):.1f} %; target at most 2 %)."
        )
    if d.get("ok_wrong_curve_with_interval"):
        L.append(
            f"Of the {d['ok_wrong_curve_with_interval']} of them with a linear interval, "
            f"{d['ok_wrong_curve_truth_outside_interval']} miss the true sag with it (a wrong "
            "number; the others are a wrong wire whose sag the interval still holds)."
        )
    L.append(
        f"\nLinear interval flagged invalid by its own linearity check: {_pct(d['share_linear_flagged_invalid'])} of the trials with an interval.\n"
    )
    L.append("## z = (estimate - truth) / std (should be ~N(0, 1))\n")
    L.append(
        "| | n | mean | std | robust std (MAD) | share abs(z) > 2 | share abs(z) > 3 |\n|---|---|---|---|---|---|---|"
    )
    for name, z in (
        ("linear", d["z_linear"]),
        ("MCMC", d["z_mcmc"]),
        ("linear, scatter <= 0.5 px", d["z_linear_scatter_le_0.5px"]),
    ):
        if z["n"]:
            L.append(
                f"| {name} | {z['n']} | {z['mean']:.2f} | {z['std']:.2f} | {z['robust_std_mad']:.2f} | "
                f"{100 * z['share_abs_gt_2']:.1f} % | {100 * z['share_abs_gt_3']:.1f} % |"
            )
    L.append("\n## Where the error comes from (linear budget)\n")
    L.append(
        "The input part = sum over budget rows of sensitivity x the input's actual error (known "
        "here); divided by the inputs' combined budget std it should be ~N(0, 1). The image part = "
        "the rest of the error; divided by the budget's wire-localisation row it should be ~N(0, 1) "
        "too (it also holds model error and linearisation error).\n"
    )
    sp = d["error_split"]
    L.append(
        f"Slope of the actual error on the error predicted with the library's `sensitivity` values: "
        f"{sp['slope_error_on_library_prediction']:+.2f} (should be +1; "
        + (
            "used as reported)."
            if sp["sensitivity_sign_used"] > 0
            else "NEGATIVE: the library's sensitivity sign is flipped, the split below uses -sensitivity)."
        )
        + "\n"
    )
    L.append("| part | n | mean | std | robust std | share abs > 2 |\n|---|---|---|---|---|---|")
    for name, z in d["error_split"].items():
        if isinstance(z, dict) and z.get("n"):
            L.append(
                f"| {name} | {z['n']} | {z['mean']:.2f} | {z['std']:.2f} | {z['robust_std_mad']:.2f} | "
                f"{100 * z['share_abs_gt_2']:.1f} % |"
            )
    L.append(
        "\nPer input: RMS over trials of (sensitivity x actual error) / u vs RMS of the budget's contribution / u (the two should agree), and the mean (should be ~0).\n"
    )
    L.append("| input | RMS actual / u | RMS stated / u | mean actual / u |\n|---|---|---|---|")
    for k, v in sorted(
        d["per_input_part_over_u"].items(), key=lambda kv: -kv[1]["rms_stated_over_u"]
    ):
        L.append(
            f"| {k} | {v['rms_actual_over_u']:.3f} | {v['rms_stated_over_u']:.3f} | {v['mean_actual_over_u']:+.3f} |"
        )
    L.append(
        f"\nMedian share of u^2(sag) from wire localisation: {_pct(d['error_split']['median_share_of_variance_from_wire'])}.\n"
    )
    L.append("## Coverage by split\n")
    for name, groups in d["splits"].items():
        if not groups:
            continue
        L.append(
            f"**{name.replace('_', ' ')}**\n\n| group | coverage | mean 95 % width / true sag |\n|---|---|---|"
        )
        for g, cv in groups.items():
            w = cv.get("mean_width_over_sag", float("nan"))
            L.append(f"| {g} | {_fmt_cov(cv)} | {100 * w:.2f} % |")
        L.append("")
    lv = d["linear_vs_mcmc"]
    if lv:
        L.append("## Linear vs MCMC interval end-points (GUM S1 section 8, tolerance 0.1 u)\n")
        L.append(
            f"- linear adequate: {_pct(lv['share_linear_adequate'])} of {lv['n']} trials\n"
            f"- |end-point difference| / u: median low {lv['delta_low_over_u_median']:.3f}, high "
            f"{lv['delta_high_over_u_median']:.3f}, 90th percentile of the worse end {lv['delta_over_u_p90']:.3f}\n"
            f"- MCMC std / linear std: median {lv['mcmc_std_over_linear_std_median']:.3f} "
            f"(5-95 %: {lv['mcmc_std_over_linear_std_p05_p95'][0]:.3f}-{lv['mcmc_std_over_linear_std_p05_p95'][1]:.3f})\n"
            f"- acceptance median {lv['acceptance_median']:.2f}, chain / tau median {lv['chain_over_tau_median']:.0f}, "
            f"chains passing their checks {_pct(lv['share_chain_valid'])}\n"
        )
    L.append(
        f"Median wall time per scene: {d['seconds_per_trial_median']:.1f} s (measure call only).\n"
    )
    return "\n".join(L)


def _pct(x) -> str:
    return (
        "n/a"
        if x is None or (isinstance(x, float) and not math.isfinite(x))
        else f"{100 * x:.1f} %"
    )


# ----------------------------------------------------------------------------


def library_fingerprint() -> dict:
    """Which sagjax the trials ran: git HEAD plus a hash of the package sources
    (the library may be edited while a long run goes on)."""
    import hashlib
    import subprocess

    import sagjax

    pkg = Path(sagjax.__file__).resolve().parent  # the copy actually imported
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(pkg.rglob("*.py")):  # the synth/ subpackage too
        h.update(str(p.relative_to(pkg)).encode() + b"\0" + p.read_bytes())
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        head = ""
    return {"git_head": head, "sagjax_sources_sha256": h.hexdigest()[:16], "sagjax_path": str(pkg)}


def main(argv=None) -> int:
    global TARGET_PX  # one image size per run; read by run_trial and the report
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--n", type=int, default=None, help="trials with an interval to collect (400; --quick: 20)"
    )
    ap.add_argument("--max-scenes", type=int, default=None, help="stop after this many scenes")
    ap.add_argument(
        "--max-new",
        type=int,
        default=None,
        help="exit after this many new intervals (bounds the JIT cache's memory: resume in a loop)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--family",
        type=int,
        choices=(1, 2),
        default=1,
        help="scene family: 1 = synth.broad_set at --image-px, 2 = synth.family2 at its own sizes",
    )
    ap.add_argument("--quick", action="store_true", help="n=20, short chains")
    ap.add_argument("--no-mcmc", action="store_true", help="linear budget only")
    ap.add_argument("--report", action="store_true", help="only summarise the checkpoint")
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--name", default=None, help="result file name (default: coverage)")
    ap.add_argument(
        "--image-px",
        type=int,
        default=TARGET_PX,
        help=f"longer image side the scenes are rendered at (default {TARGET_PX})",
    )
    ap.add_argument(
        "--dask-workers",
        type=int,
        default=0,
        metavar="N",
        help="run the trials through the campaign machinery on a local Dask cluster of N "
        "workers (same trials, same results; default: in this process)",
    )
    args = ap.parse_args(argv)
    TARGET_PX = args.image_px
    n = args.n or (20 if args.quick else 400)
    mcmc_options = dict(QUICK_MCMC) if args.quick else None
    use_mcmc = not args.no_mcmc
    tag = (
        ("quick_" if args.quick else "")
        + ("f2_" if args.family == 2 else "")
        + ("nomcmc_" if args.no_mcmc else "")
        + (f"{TARGET_PX}px_" if TARGET_PX != 2000 else "")
        + f"seed{args.seed}"
    )
    ckpt = args.checkpoint or RESULTS / f"coverage_trials_{tag}.jsonl"
    max_scenes = args.max_scenes or 8 * n
    meta = {
        "seed": args.seed,
        "family": args.family,
        "target_trials": n,
        "image_longer_side_px": TARGET_PX,
        "mcmc": use_mcmc,
        "mcmc_settings": "quick: " + json.dumps(QUICK_MCMC) if args.quick else "library defaults",
        "checkpoint": str(ckpt),
        # The command that produces (or resumes) this checkpoint.
        "command": "python benchmarks/coverage.py"
        + (" --quick" if args.quick else f" --n {n}")
        + (f" --seed {args.seed}" if args.seed else "")
        + (f" --max-scenes {args.max_scenes}" if args.max_scenes else "")
        + (" --family 2" if args.family == 2 else "")
        + (f" --image-px {TARGET_PX}" if TARGET_PX != 2000 else "")
        + (" --no-mcmc" if args.no_mcmc else "")
        # Without it a rerun resumes the default checkpoint of these settings.
        + (f" --checkpoint {args.checkpoint}" if args.checkpoint else ""),
    }
    rows = load_trials(ckpt)
    if args.report:
        _backfill_nearest(rows, args.seed, args.family)
    lib = library_fingerprint()
    meta["library_at_start"] = lib
    if not args.report:
        ckpt.parent.mkdir(parents=True, exist_ok=True)
        done = {r["index"] for r in rows}
        specs = specs_of(args.family, max_scenes, args.seed)
        n_new = 0

        def enough() -> bool:
            return sum("linear" in r for r in rows) >= n or (
                args.max_new is not None and n_new >= args.max_new
            )

        def todo():
            for i, spec in enumerate(specs):
                if enough():  # checked before each trial starts, as the loop always did
                    return
                if i not in done:
                    yield i, spec, args.seed, use_mcmc, mcmc_options, args.family

        # In order, here or on a local Dask cluster (--dask-workers): the same
        # trials either way, and the loop stops at the same one (a cluster has
        # started a few more by then; they are dropped, not written).
        trials = map_scenes(run_trial, todo(), args.dask_workers)
        with open(ckpt, "a") as f, contextlib.closing(trials):
            for (i, *_), r, error, _seconds in trials:
                if enough():
                    break
                if error is None:
                    r["library"] = lib
                else:  # a crash is a finding, not a reason to stop
                    r = {
                        "index": i,
                        "seed": args.seed,
                        "status": "crash",
                        "message": repr(error),
                        "seconds": 0.0,
                        "true_sag_m": None,
                    }
                rows.append(r)
                f.write(json.dumps(r, default=_json_default) + "\n")
                f.flush()
                n_iv = sum("linear" in x for x in rows)
                n_new += "linear" in r
                print(
                    f"[{time.strftime('%H:%M:%S')}] scene {i}: {r['status']} "
                    f"({r['seconds']:.1f} s) -> {n_iv}/{n} intervals",
                    flush=True,
                )
                if n_iv and n_iv % 10 == 0 and "linear" in r:
                    _write(rows, meta, tag, args.name)
    _write(rows, meta, tag, args.name)
    return 0


def _backfill_nearest(rows: list[dict], seed: int, family: int = 1) -> None:
    """Add scene["nearest_conductor_px"] to trials recorded before it existed
    (re-renders those scenes: deterministic in (spec, index); no measuring)."""
    todo = [r for r in rows if "scene" in r and "nearest_conductor_px" not in r["scene"]]
    if not todo:
        return
    specs = specs_of(family, max(r["index"] for r in todo) + 1, seed)
    for r in todo:
        _, scene = render_trial(family, specs[r["index"]], r["index"])
        r["scene"]["nearest_conductor_px"] = nearest_conductor_px(scene.truth)


def _near_class(r) -> str:
    d = r["scene"].get("nearest_conductor_px")
    if d is None:
        return "unknown (run --report to fill in)"
    return "another conductor < 3 px away" if d < 3 else "nearest other conductor >= 3 px"


def _write(rows, meta, tag, name=None):
    data, md = summarise([r for r in rows if r["status"] != "crash"], meta)
    data["crashes"] = [r for r in rows if r["status"] == "crash"]
    default = "coverage" if tag == "seed0" else f"coverage_{tag}"
    name = name or default
    rerun = meta["command"] + (f" --name {name}" if name != default else "")
    write_results(name, data, md, rerun=rerun)


if __name__ == "__main__":
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    raise SystemExit(main())
