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
# # Calibration: chessboard photos to a camera file, and the file in a record
#
# sagjax needs the phone's intrinsics (focal lengths, principal point, lens
# distortion) for the photo size the crew uses. The paper calibrated its phone
# from 31 photos of a 10 x 7-square, 21 mm chessboard. Here the photos are
# synthetic (`sagjax._chessboard`), taken by a "true" camera we know, so we can
# check what the calibration recovers; with a real phone, photograph a printed
# board instead and run `sagjax calibrate photos/*.jpg --out camera.json`.

# %%
import json
import os
import tempfile
from pathlib import Path

import cv2
import matplotlib.pyplot as plt
import numpy as np

import sagjax
import sagjax.plot
from sagjax import synth
from sagjax._chessboard import random_board_poses, render_chessboard
from sagjax.calibrate import calibrate, write_camera_json
from sagjax.cli import enable_compilation_cache

enable_compilation_cache()  # later runs (and the other notebooks) start faster
OUT = Path(os.environ.get("SAGJAX_NOTEBOOK_OUT", Path(tempfile.gettempdir()) / "sagjax-notebooks"))
OUT.mkdir(parents=True, exist_ok=True)
WORK = Path(tempfile.mkdtemp(prefix="sagjax-calib-"))  # photos and files written here
print("photos and camera file in", WORK)


def show(fig, name: str) -> Path:
    """Save `fig` as OUT/name and display it inline in Jupyter."""
    return sagjax.plot.save_and_show(fig, OUT / name)


# %% [markdown]
# ## The photos
#
# A 1600 x 1200 px phone with visible barrel distortion. Sixteen board poses
# tilted up to 40 degrees and spread over the frame; each photo is blurred and
# noised like a phone's.

# %%
TRUE_CAMERA = {
    "fx": 1332.0,
    "fy": 1329.0,
    "cx": 803.2,
    "cy": 596.1,
    "width": 1600,
    "height": 1200,
    "dist": [-0.09, 0.04, 3e-4, -2e-4, 0.0],
}
rng = np.random.default_rng(4)
poses = random_board_poses(16, rng, TRUE_CAMERA)
paths = []
for i, (rvec, tvec) in enumerate(poses):
    img = render_chessboard(TRUE_CAMERA, rvec, tvec, rng=rng)
    path = WORK / f"board_{i:02d}.png"
    cv2.imwrite(str(path), img)
    paths.append(path)

fig, axes = plt.subplots(2, 4, figsize=(10, 3.9))
for ax, p in zip(axes.ravel(), paths, strict=False):
    ax.imshow(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), cmap="gray")
    ax.set_title(p.name, fontsize=7)
    ax.set_axis_off()
fig.tight_layout()
show(fig, "04_boards.png")

# %% [markdown]
# ## Calibrate
#
# `board=(10, 7)` counts squares, as MATLAB does (OpenCV's 9 x 6 inner
# corners). The standard deviations come from OpenCV's Gauss-Newton
# covariance; they assume independent corner errors, so treat them as lower
# bounds.

# %%
result = calibrate(paths, board=(10, 7), square_mm=21.0)
print(f"used {len(result.used)} photos, rejected {len(result.rejected)}")
print(f"rms reprojection error {result.rms_reprojection_px:.3f} px")
print(f"{'':>4s} {'true':>10s} {'calibrated':>11s} {'std':>8s} {'error/std':>9s}")
for k in ("fx", "fy", "cx", "cy"):
    err = result.camera[k] - TRUE_CAMERA[k]
    print(
        f"{k:>4s} {TRUE_CAMERA[k]:10.2f} {result.camera[k]:11.2f} {result.std[k]:8.3f} "
        f"{err / result.std[k]:9.2f}"
    )
for i, k in enumerate(("k1", "k2", "p1", "p2", "k3")):
    print(
        f"{k:>4s} {TRUE_CAMERA['dist'][i]:10.4f} {result.camera['dist'][i]:11.4f} {result.std[k]:8.4f}"
    )

camera_file = write_camera_json(result, WORK / "camera.json")
print(camera_file.read_text()[:400], "...")

# %% [markdown]
# ## Use it in a record
#
# A record may name its camera file (relative to the record's folder) instead
# of repeating the intrinsics. The file's `std` block then enters the
# uncertainty budget as the calibration's contribution.
#
# The span photo below is taken by the *true* camera, lens distortion
# included; the record only knows the calibrated file. The clicks are exact
# here, so that what changes between the two measurements below is the camera
# model alone (notebook 03 shows what click errors do).

# %%
spec = synth.SceneSpec(
    camera=TRUE_CAMERA,
    position_m=(17.5, -36.0, 1.5),
    yaw_deg=90.0,
    pitch_deg=12.0,
    end1_m=(0.0, 0.0, 10.0),
    end2_m=(35.0, 0.0, 11.0),
    sag_m=1.05,
    diameter_m=0.018,
    wire_contrast=70.0,
    n_trees=2,
    n_buildings=1,
    n_neighbour_phases=0,
    n_crossing_lines=0,
)
scene = synth.render(spec, seed=5)
(WORK / "span.jpg").write_bytes(scene.jpeg_bytes)
record = {
    "image": "span.jpg",
    "camera": "camera.json",
    "ends_px": scene.record["ends_px"],
    "ranges_m": scene.record["ranges_m"],
    "click_sigma_px": 2.0,
    "range_sigma_m": 0.05,
    "roll_deg": scene.record["roll_deg"],
    "pitch_deg": scene.record["pitch_deg"],
}
record_path = WORK / "span.json"
record_path.write_text(json.dumps(record, indent=1))

m = sagjax.measure(record_path, uncertainty="linear")
truth = scene.truth["sag_m"]
lo, hi = m.interval_95_m
print(f"status {m.status}: sag {m.sag_m:.4f} m, 95 % [{lo:.4f}, {hi:.4f}] m, true {truth:.4f} m")
cal = [r for r in m.budget if r["input"].startswith("camera")]
for r in cal:
    print(f"  {r['input']:>10s}: contributes {1000 * r['contribution_m']:.2f} mm")
# Checked (the test suite runs this notebook): the self-calibrated camera
# gives an ok answer whose interval covers the truth.
assert m.status == "ok", m.message
assert lo <= truth <= hi

# %% [markdown]
# ## Without the lens model
#
# The same record with the calibrated focal lengths and principal point but
# no distortion terms, as a camera file from a phone's EXIF focal length would
# be: the fit no longer follows the wire near the frame's edges, and the
# error grows (or sagjax refuses the photo).

# %%
no_dist = dict(result.camera, dist=[0.0] * 5)
m0 = sagjax.measure(dict(record, camera=no_dist, image=str(WORK / "span.jpg")))
cand = m0.diagnostics["candidate_sag_m"]
print(
    f"status {m0.status}: best candidate {cand:.4f} m, error {1000 * (cand - truth):+.1f} mm "
    f"(with the lens model: {1000 * (m.diagnostics['candidate_sag_m'] - truth):+.1f} mm)"
)
