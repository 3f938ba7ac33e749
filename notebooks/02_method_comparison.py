# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The paper's grid search, the continuous refinement and the Bayesian posterior
#
# Three ways to get a sag from the same photo and record:
#
# - `method="paper"`: the published estimator (integer columns, rounded rows,
#   a hard maximum over a filter bank, a grid over the curvature, the clicks
#   taken as exact; parabola only);
# - `method="refine"` (default): a smoothed, differentiable fitness refined
#   continuously over the curve and both ends, with a catenary;
# - `uncertainty="mcmc"`: the refined fit plus an emcee posterior over every
#   input (clicks, ranges, levelling, curve), i.e. a Bayesian interval.
#
# We vary one thing at a time around a base scene (a 35 m span seen from about
# 35 m by a 1600 x 1200 px phone) and plot the error of each method against
# click noise, range noise, sag/span ratio, viewpoint and clutter.
#
# **This is a quick look, not the evidence.** One synthetic trial per point
# keeps the notebook to about a minute; the benchmarks (`benchmarks/`, results
# in `benchmarks/results/*.md`) run the same comparisons at full size with
# many trials, and those are the numbers to quote.

# %%
import math
import os
import tempfile
import time
from pathlib import Path

import cv2
import matplotlib.pyplot as plt
import numpy as np

import sagjax
import sagjax.plot
from sagjax import synth
from sagjax.cli import enable_compilation_cache

enable_compilation_cache()  # later runs (and the other notebooks) start faster
OUT = Path(os.environ.get("SAGJAX_NOTEBOOK_OUT", Path(tempfile.gettempdir()) / "sagjax-notebooks"))
OUT.mkdir(parents=True, exist_ok=True)


def show(fig, name: str) -> Path:
    """Save `fig` as OUT/name and display it inline in Jupyter."""
    return sagjax.plot.save_and_show(fig, OUT / name)


# %% [markdown]
# ## Scenes
#
# `field_spec` builds the base scene and its variants: the sag/span ratio,
# the viewing angle (0 = square to the span) and a clutter level (0: a bare
# span against the sky; 1: poles, trees and a house behind; 2: also two more
# phases, a neutral below and a crossing line further away).

# %%
CAMERA = {
    "fx": 1330.0,
    "fy": 1330.0,
    "cx": 799.5,
    "cy": 599.5,
    "width": 1600,
    "height": 1200,
    "dist": [0.0] * 5,
}
END1, END2 = (0.0, 0.0, 10.0), (35.0, 0.0, 11.0)
DISTANCE_M = 35.0


def field_spec(sag_ratio=0.03, oblique_deg=0.0, clutter=1) -> synth.SceneSpec:
    """The base scene with one thing changed (see above)."""
    mid = 0.5 * (np.array(END1) + np.array(END2))
    b = math.radians(oblique_deg)
    pos = mid[:2] + DISTANCE_M * np.array([math.sin(b), -math.cos(b)])
    look = mid[:2] - pos
    clutter_kw = [
        dict(background="sky", poles=False, n_trees=0, n_buildings=0),
        dict(background="field", poles=True, n_trees=2, n_buildings=1),
        dict(
            background="field",
            poles=True,
            n_trees=3,
            n_buildings=2,
            n_neighbour_phases=2,
            neutral_cable=True,
            n_crossing_lines=1,
        ),
    ][clutter]
    base = dict(n_neighbour_phases=0, neutral_cable=False, n_crossing_lines=0)
    return synth.SceneSpec(
        camera=CAMERA,
        position_m=(float(pos[0]), float(pos[1]), 1.5),
        yaw_deg=math.degrees(math.atan2(look[1], look[0])),
        pitch_deg=12.0,
        end1_m=END1,
        end2_m=END2,
        sag_m=sag_ratio * 35.0,
        diameter_m=0.018,
        wire_contrast=70.0,
        **(base | clutter_kw),
    )


def gray_of(scene) -> np.ndarray:
    """The photo decoded exactly as a user's JPEG file would be."""
    buf = np.frombuffer(scene.jpeg_bytes, np.uint8)
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE).astype(np.float32)


def noisy_record(scene, rng, click_sigma_px=2.0, range_sigma_m=0.05) -> dict:
    """The exact record with click and range errors of the stated size."""
    rec = dict(scene.record, image="photo.jpg")
    ends = np.asarray(rec["ends_px"]) + rng.normal(0, click_sigma_px, (2, 2))
    rec["ends_px"] = ends.tolist()
    rec["ranges_m"] = (np.asarray(rec["ranges_m"]) + rng.normal(0, range_sigma_m, 2)).tolist()
    rec["click_sigma_px"], rec["range_sigma_m"] = click_sigma_px, range_sigma_m
    return rec


# %% [markdown]
# ## One sweep per input
#
# Each case is (sweep, value, scene arguments, click sigma, range sigma). The
# base case (sag/span 3 %, square view, clutter 1, 2 px clicks, 5 cm ranges)
# is shared by all sweeps.

# %%
SCENE_DEFAULTS = dict(sag_ratio=0.03, oblique_deg=0.0, clutter=1)
BASE = dict(scene={}, click=2.0, rng=0.05)
SWEEPS = {
    "click sigma (px)": [(v, dict(BASE, click=v)) for v in (0.5, 2.0, 5.0)],
    "range sigma (m)": [(v, dict(BASE, rng=v)) for v in (0.01, 0.05, 0.3)],
    "sag / span": [(v, dict(BASE, scene=dict(sag_ratio=v))) for v in (0.01, 0.03, 0.1, 0.2)],
    "view angle (deg)": [(v, dict(BASE, scene=dict(oblique_deg=v))) for v in (0.0, 25.0, 45.0)],
    "clutter level": [(v, dict(BASE, scene=dict(clutter=v))) for v in (0, 1, 2)],
}

scenes: dict[tuple, synth.Scene] = {}
results: dict[tuple, dict] = {}
rng = np.random.default_rng(2024)


def run_case(case: dict) -> dict:
    """Measure one case with both methods (memoised: the base case recurs)."""
    scene_kw = SCENE_DEFAULTS | case["scene"]
    skey = tuple(sorted(scene_kw.items()))
    key = (skey, case["click"], case["rng"])
    if key in results:
        return results[key]
    if skey not in scenes:
        scenes[skey] = synth.render(field_spec(**scene_kw), seed=7)
    scene = scenes[skey]
    rec = noisy_record(scene, rng, case["click"], case["rng"])
    gray = gray_of(scene)
    truth = scene.truth["sag_m"]
    row = {"true_sag_m": truth}
    for method in ("paper", "refine"):
        m = sagjax.measure(rec, image=gray, method=method)
        # the answer where there is one, else the best candidate (hollow markers)
        est = m.sag_m if m.status == "ok" else m.diagnostics["candidate_sag_m"]
        row[method] = {"status": m.status, "error_pct": 100 * (est - truth) / truth}
    results[key] = row
    return row


for sweep, cases in SWEEPS.items():
    for value, case in cases:
        row = run_case(case)
        print(
            f"{sweep:>17s} = {value:<5g} paper {row['paper']['error_pct']:+7.2f} % "
            f"({row['paper']['status']}), refine {row['refine']['error_pct']:+7.2f} % "
            f"({row['refine']['status']})"
        )

# What the sweeps show, checked (the test suite runs this notebook): where
# both methods answer, the refined estimate's median error is below the
# paper method's, and no refined answer is off by more than 2 %.
both = [
    r
    for cases in SWEEPS.values()
    for _, c in cases
    if (r := run_case(c))["paper"]["status"] == "ok" and r["refine"]["status"] == "ok"
]
med_paper = np.median([abs(r["paper"]["error_pct"]) for r in both])
med_refine = np.median([abs(r["refine"]["error_pct"]) for r in both])
print(f"{len(both)} cases answered by both: median |error| paper {med_paper:.3f} %, refine {med_refine:.3f} %")
assert len(both) >= 5 and med_refine < med_paper
assert all(abs(r["refine"]["error_pct"]) < 2.0 for r in both)

# %% [markdown]
# Filled markers: the method returned a sag (`status == "ok"`). Hollow
# markers: it refused (the error plotted is that of its best candidate,
# `diagnostics["candidate_sag_m"]`, which a crew would never see). The paper's
# method has no notion of a wrong curve, so it almost never refuses.

# %%
fig, axes = plt.subplots(1, len(SWEEPS), figsize=(3.2 * len(SWEEPS), 3.2))
for ax, (sweep, cases) in zip(axes, SWEEPS.items(), strict=True):
    xs = [v for v, _ in cases]
    rows = [run_case(c) for _, c in cases]  # memoised: no new measurements
    for method, colour in (("paper", "C1"), ("refine", "C0")):
        errs = np.abs([r[method]["error_pct"] for r in rows])
        oks = [r[method]["status"] == "ok" for r in rows]
        ax.plot(xs, errs, "-", color=colour, lw=1, label=method)
        for x, e, ok in zip(xs, errs, oks, strict=True):
            ax.plot(x, e, "o", color=colour, mfc=colour if ok else "none", ms=6)
    ax.set_xlabel(sweep)
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
axes[0].set_ylabel("|sag error| (%)")
axes[0].legend(fontsize=8)
fig.suptitle("one trial per point (see the benchmarks for many)", fontsize=10)
fig.tight_layout()
show(fig, "02_error_sweeps.png")

# %% [markdown]
# ## The Bayesian interval on one scene
#
# The linear budget linearises the measurement model at the optimum; the MCMC
# samples it. Where the two 95 % intervals agree (GUM Supplement 1's check,
# `uncertainty["linear_vs_mcmc"]`), the cheap linear one is adequate. The
# sampler runs 32 walkers x 1000 steps, extended until the Monte Carlo
# standard error of both interval ends is at most 0.02 u (`target_se_u`), so
# that its noise cannot decide the 0.1 u tolerance of that check (a chain
# shorter than 50 autocorrelation times would be reported as
# `uncertainty_unreliable`). Both modes report the same sag: the refit's.

# %%
base_scene = scenes[tuple(sorted(SCENE_DEFAULTS.items()))]
rec = noisy_record(base_scene, np.random.default_rng(5))
gray = gray_of(base_scene)
t0 = time.perf_counter()
lin = sagjax.measure(rec, image=gray, uncertainty="linear")
t1 = time.perf_counter()
mc = sagjax.measure(
    rec, image=gray, uncertainty="mcmc", mcmc_options=dict(seed=1, target_se_u=0.02)
)
t2 = time.perf_counter()
truth = base_scene.truth["sag_m"]
print(f"true sag {truth:.4f} m")
for label, m, dt in (("linear", lin, t1 - t0), ("mcmc", mc, t2 - t1)):
    lo, hi = m.interval_95_m
    print(
        f"{label:>6s}: status {m.status}, 95 % [{lo:.4f}, {hi:.4f}] m, "
        f"std {100 * m.sag_std_m:.2f} cm ({dt:.1f} s)"
    )
diag = mc.uncertainty["mcmc"]["diagnostics"]
print(
    f"chain: {diag['n_steps']} steps = {diag['chain_over_tau']:.0f} autocorrelation times, "
    f"acceptance {diag['acceptance_fraction']:.2f}, {diag['effective_samples']:.0f} effective samples"
)
cmp_ = mc.uncertainty["linear_vs_mcmc"]
print(
    f"interval end-points differ by {1000 * cmp_['delta_low_m']:.2f} / "
    f"{1000 * cmp_['delta_high_m']:.2f} mm (tolerance {1000 * cmp_['tolerance_m']:.2f} mm): "
    f"linear adequate = {cmp_['linear_adequate']} (MC error of the ends "
    f"{cmp_['mc_se_max_u']:.3f} u: conclusive = {cmp_['conclusive']})"
)
assert lin.status == mc.status == "ok" and lin.sag_m == mc.sag_m
assert cmp_["conclusive"] and cmp_["linear_adequate"]
assert lin.interval_95_m[0] <= truth <= lin.interval_95_m[1]
show(sagjax.plot.posterior(mc), "02_posterior.png")

# %% [markdown]
# The joint posterior of the sag and the four inputs that move it most (by
# their budget contributions): tilted ellipses show which input errors trade
# off against each other, and a curved or lopsided cloud would be where the
# linear budget stops being good enough.

# %%
print("main parameters:", ", ".join(sagjax.plot.main_parameters(mc)))
show(sagjax.plot.corner_plot(mc), "02_corner.png")
