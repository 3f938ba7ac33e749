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
# # Error budget: which input dominates, and where a crew should stand
#
# `uncertainty="linear"` propagates every stated input uncertainty (clicks,
# ranges and the rangefinder's scale, the phone's levelling, the camera
# calibration) and the wire's own localisation noise in the photo through the
# measurement model, GUM-style, with JAX derivatives. Each row of
# `Measurement.budget` is one input: its estimate, its standard uncertainty, the
# sensitivity of the sag to it and its contribution to u(sag); the
# contributions add in quadrature to u(sag).
#
# We take one span (35 m, one end 1 m higher, the photo 1600 x 1200 px), read
# its budget, then move the crew back step by step and watch the budget change.
# One synthetic trial per distance: the trend, not the digits (the benchmarks
# hold the many-trial numbers).

# %%
import math
import os
import tempfile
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
# ## The inputs a crew states
#
# Typical values: clicks good to 2 px, a consumer rangefinder (5 cm, plus a
# 0.1 % scale error shared by both ranges), a phone levelled to 0.2 degrees,
# and a calibration whose standard deviations are of the size OpenCV reports
# for 15-30 chessboard photos (notebook 04 makes one).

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
STATED = {
    "click_sigma_px": 2.0,
    "range_sigma_m": 0.05,
    "range_scale_sigma": 0.001,
    "level_sigma_deg": [0.2, 0.2],
    "camera_std": {"fx": 2.0, "fy": 2.0, "cx": 1.5, "cy": 1.5},
}
END1, END2 = (0.0, 0.0, 10.0), (35.0, 0.0, 11.0)
SAG_M = 1.05


def spec_at(distance_m: float) -> synth.SceneSpec:
    """The span seen square-on from `distance_m` (horizontal, to midspan), the
    phone pitched to centre the wire."""
    mid = 0.5 * (np.array(END1) + np.array(END2))
    elev = math.degrees(math.atan2(mid[2] - SAG_M / 2 - 1.5, distance_m))
    return synth.SceneSpec(
        camera=CAMERA,
        position_m=(float(mid[0]), -distance_m, 1.5),
        yaw_deg=90.0,
        pitch_deg=elev,
        end1_m=END1,
        end2_m=END2,
        sag_m=SAG_M,
        diameter_m=0.018,
        wire_contrast=70.0,
        n_trees=2,
        n_buildings=1,
        n_neighbour_phases=0,
        n_crossing_lines=0,
    )


_measured: dict[tuple[float, int], tuple] = {}


def measure_at(distance_m: float, seed: int):
    """Render, perturb the record by the stated errors, measure with the linear budget.

    Memoised: the linear budget is compiled anew for every new number of wire
    points, so a scene is measured once and reused."""
    if (distance_m, seed) in _measured:
        return _measured[(distance_m, seed)]
    scene = synth.render(spec_at(distance_m), seed=seed)
    rng = np.random.default_rng(seed)
    rec = dict(scene.record, image="photo.jpg", **STATED)
    rec["ends_px"] = (np.asarray(rec["ends_px"]) + rng.normal(0, 2.0, (2, 2))).tolist()
    scale = 1 + rng.normal(0, STATED["range_scale_sigma"])
    rec["ranges_m"] = (np.asarray(rec["ranges_m"]) * scale + rng.normal(0, 0.05, 2)).tolist()
    gray = cv2.imdecode(np.frombuffer(scene.jpeg_bytes, np.uint8), cv2.IMREAD_GRAYSCALE)
    m = sagjax.measure(rec, image=gray.astype(np.float32), uncertainty="linear")
    _measured[(distance_m, seed)] = scene, m
    return scene, m


# %% [markdown]
# ## One budget
#
# From 36 m (as close as this phone gets with the whole span in the frame):

# %%
scene, m = measure_at(36.0, seed=20)
truth = scene.truth["sag_m"]
print(
    f"status {m.status}; sag {m.sag_m:.4f} m (true {truth:.4f}), u(sag) {1000 * m.sag_std_m:.1f} mm"
)
print(f"{'input':>20s} {'estimate':>10s} {'std':>8s} {'sens.':>10s} {'contrib (mm)':>12s}")
for r in m.budget:
    sens = "" if r["sensitivity"] is None else f"{r['sensitivity']:.3g}"
    print(
        f"{r['input']:>20s} {r['estimate']:10.4g} {r['std']:8.3g} {sens:>10s} "
        f"{1000 * r['contribution_m']:12.2f}"
    )
total = math.sqrt(sum(r["contribution_m"] ** 2 for r in m.budget))
print(f"quadrature sum {1000 * total:.2f} mm = u(sag) {1000 * m.sag_std_m:.2f} mm")
# Checked (the test suite runs this notebook): an ok answer whose interval
# covers the truth, and a budget whose rows add up to u(sag) in quadrature
# (the rows are uncorrelated contributions of one linearisation).
assert m.status == "ok", m.message
assert m.interval_95_m[0] <= truth <= m.interval_95_m[1]
assert abs(total / m.sag_std_m - 1) < 1e-6
show(sagjax.plot.budget_bars(m), "03_budget.png")

# %% [markdown]
# Sensitivities are in metres of sag per unit of the input (per pixel, per
# metre of range, per degree). The clicks matter because the curve is pinned
# at the ends; the fit may slide each end along the wire (within 3 click
# sigmas) and the wire points in between then carry the information, which is
# why "wire localisation" appears as an input of its own, twice: its random
# scatter (estimated from the residuals, it averages down over the stations)
# and a smooth systematic bias of the located centreline (`wire_bias_px`, a
# stated Type B input, which does not average down).

# %% [markdown]
# ## Moving back
#
# Inputs are grouped: clicks (four coordinates), ranges (two ranges and the
# scale), levelling (roll, pitch), calibration (fx, fy, cx, cy), wire.

# %%
GROUPS = {
    "clicks": lambda name: name.startswith("end "),
    "ranges": lambda name: name.startswith("range"),
    "levelling": lambda name: name.startswith(("roll", "pitch")),
    "calibration": lambda name: name.startswith("camera"),
    "wire": lambda name: name.startswith("wire localisation"),
}


def grouped(budget) -> dict[str, float]:
    """Contribution of each group (quadrature sum of its rows), metres."""
    out = dict.fromkeys(GROUPS, 0.0)
    for r in budget:
        for g, test in GROUPS.items():
            if test(r["input"]):
                out[g] += r["contribution_m"] ** 2
    return {g: math.sqrt(v) for g, v in out.items()}


DISTANCES_M = (36.0, 55.0, 80.0, 110.0)
rows = []
for i, dist in enumerate(DISTANCES_M):
    scene, mi = measure_at(dist, seed=20 + i)  # the 36 m scene is the one above
    t = scene.truth
    row = {"distance_m": dist, "status": mi.status, "true_sag_m": t["sag_m"]}
    row["wire_px"] = t["wire_width_px"][0]
    row["chord_px"] = float(np.linalg.norm(np.subtract(*t["ends_px"])))
    if mi.budget:
        row["u_mm"] = 1000 * mi.sag_std_m
        row |= {g: 1000 * v for g, v in grouped(mi.budget).items()}
        row["error_mm"] = 1000 * (mi.sag_m - t["sag_m"]) if mi.sag_m is not None else float("nan")
    rows.append(row)
    shown = f"u {row['u_mm']:.1f} mm, error {row['error_mm']:+.1f} mm" if "u_mm" in row else ""
    print(
        f"{dist:5.0f} m: {mi.status:>16s}  chord {row['chord_px']:6.0f} px, wire "
        f"{row['wire_px']:.2f} px wide  {shown}"
    )

# %%
fig, ax = plt.subplots(figsize=(6.5, 3.8))
have = [r for r in rows if "u_mm" in r]
d = [r["distance_m"] for r in have]
for g in GROUPS:
    ax.plot(d, [r[g] for r in have], "o-", lw=1, ms=4, label=g)
ax.plot(d, [r["u_mm"] for r in have], "k-", lw=2, label="u(sag)")
for r in have:
    if r["status"] != "ok":
        ax.annotate(r["status"], (r["distance_m"], r["u_mm"]), fontsize=7, rotation=20)
ax.set_xlabel("camera distance to midspan (m)")
ax.set_ylabel("contribution to u(sag) (mm)")
ax.set_yscale("log")
ax.grid(alpha=0.3)
ax.legend(fontsize=7, ncol=2)
ax.set_title("35 m span, 1600 x 1200 px phone, one trial per distance", fontsize=9)
fig.tight_layout()
show(fig, "03_budget_vs_distance.png")

# %% [markdown]
# ## Where to stand
#
# Read the table and the plot above for this run; the pattern is what to take
# away. Close to the span the chord covers most of the frame, every pixel of
# click error is a small fraction of the span and the wire is wide enough to be
# localised well. Moving back shrinks the span in the image, so the clicks and
# the wire localisation (both in pixels) are worth more metres, and the wire
# becomes thinner and fainter until sagjax refuses the photo. Range errors
# hardly change with distance (a consumer rangefinder's centimetres are small
# against tens of metres). So: stand as close as the phone allows with both
# insulators comfortably inside the frame (a wider lens or a portrait frame for
# a long span), square to the span, and zoom the photo when clicking.
