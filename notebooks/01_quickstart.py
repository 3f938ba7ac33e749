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
# # Quickstart: one photo and two ranges to a sag with its 95 % interval
#
# A crew photographs a span with a levelled phone, ranges the two insulators
# with a laser rangefinder and clicks the two attachment points. That is a
# *measurement record* (a small JSON file next to the photo). This notebook
# measures the record bundled with the package, prints the result, and draws
# the two pictures that tell whether to trust it: the fitted curve on the
# photo, and the fitness profile over the searched sag/span ratios.
#
# Figures are written to a folder (printed below) and shown inline when run
# in Jupyter.

# %%
import json
import os
import tempfile
from pathlib import Path

import sagjax
import sagjax.plot
from sagjax.cli import enable_compilation_cache
from sagjax.samples import demo_record_path, demo_truth_path

# JAX compiles the estimator on first use (tens of seconds on a laptop);
# the persistent cache makes later runs start faster. It is a process-wide
# JAX setting, which is why the library leaves it to the caller.
enable_compilation_cache()

OUT = Path(os.environ.get("SAGJAX_NOTEBOOK_OUT", Path(tempfile.gettempdir()) / "sagjax-notebooks"))
OUT.mkdir(parents=True, exist_ok=True)
print("figures go to", OUT)


def show(fig, name: str) -> Path:
    """Save `fig` as OUT/name and display it inline in Jupyter."""
    return sagjax.plot.save_and_show(fig, OUT / name)


# %% [markdown]
# ## The record
#
# Pixels follow OpenCV (x = column, y = row, origin at the centre of the
# top-left pixel); distances are metres. `click_sigma_px` and
# `range_sigma_m` say how good the clicks and the rangefinder are; the
# levelling angles come from the phone's accelerometer.

# %%
record_path = demo_record_path()
record = json.loads(record_path.read_text())
print(json.dumps({k: v for k, v in record.items() if k != "camera"}, indent=1))

# %% [markdown]
# ## Measure
#
# `method="refine"` (the default) fits a catenary continuously;
# `uncertainty="linear"` adds a GUM-style budget computed from JAX
# derivatives. `sag_m` is `None` unless `status == "ok"`.

# %%
m = sagjax.measure(record_path, uncertainty="linear")
print("status  :", m.status, "-", m.message)
print("sag     :", f"{m.sag_m:.4f} m")
print("95 %    :", f"{m.interval_95_m[0]:.4f} - {m.interval_95_m[1]:.4f} m")
print("std     :", f"{100 * m.sag_std_m:.2f} cm")
d = m.diagnostics
print("span    :", f"{d['span_m']:.2f} m, height difference {d['height_difference_m']:.2f} m")
print("support :", f"wire seen along {100 * d['support_fraction']:.0f} % of the curve")
print("rival   :", f"best other curve fits {100 * d['rival_share']:.0f} % as well")
print("ends moved by", [f"{v:.2f} px" for v in d["end_shift_px"]], "from the clicks")

# %% [markdown]
# The demo is synthetic, so its truth is known (the record's clicks and
# ranges carry errors of the stated size; `truth.json` lists them).

# %%
truth = json.loads(demo_truth_path().read_text())
err = m.sag_m - truth["sag_m"]
print(
    f"true sag {truth['sag_m']:.4f} m, error {1000 * err:+.1f} mm ({100 * err / truth['sag_m']:+.2f} %)"
)
print("interval covers the truth:", m.interval_95_m[0] <= truth["sag_m"] <= m.interval_95_m[1])
# What this notebook shows, checked (the test suite runs it): an ok answer
# within 1 % whose interval covers the truth.
assert m.status == "ok", m.message
assert abs(err) / truth["sag_m"] < 0.01
assert m.interval_95_m[0] <= truth["sag_m"] <= m.interval_95_m[1]

# %% [markdown]
# The largest entries of the uncertainty budget (contribution of each input
# to the standard uncertainty of the sag):

# %%
for row in m.budget[:5]:
    print(f"{row['input']:>20s}: {1000 * row['contribution_m']:6.2f} mm")

# %% [markdown]
# ## Pictures
#
# The overlay shows the fitted curve (red) on the photo, with zoomed insets at
# both ends and at the point of largest sag: the curve must lie on the wire.

# %%
rec = sagjax.load_record(record_path)
show(sagjax.plot.overlay(m, rec), "01_overlay.png")

# %% [markdown]
# The fitness profile: the mean ridge response along each candidate curve
# through the clicked ends, against its sag/span ratio. One clear peak is what
# a trustworthy photo looks like; a second peak of similar height (another
# conductor) makes sagjax answer `ambiguous` instead of a number.

# %%
show(sagjax.plot.fitness_profile(m), "01_fitness_profile.png")

# %% [markdown]
# ## As data
#
# `to_dict()` gives the JSON the command line prints with `--json`
# (`sagjax measure RECORD.json --json`).

# %%
out = m.to_dict(curve_points=5)
print(json.dumps({k: out[k] for k in ("status", "sag_m", "interval_95_m", "method", "model")}))
print("timings (s):", {k: round(v, 2) for k, v in m.diagnostics["timings_s"].items()})
