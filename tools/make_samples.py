"""Regenerate the bundled samples: data/<name>/ and the demo in sagjax/samples/.

Every sample is a synthetic photo from `sagjax.synth` with a fixed spec and
fixed seeds, written as

    photo.jpg     the rendered JPEG, verbatim (no second compression)
    record.json   what a crew would collect: camera, clicked ends, ranges, sigmas;
                  "image" is relative to the record's folder
    truth.json    the exact answer (sag, span, exact ends and ranges, the
                  thinned true centreline) and how the record was perturbed

The record is NOT the exact truth: the clicks and the ranges get Gaussian
errors of the sizes the record states (`click_sigma_px`, `range_sigma_m`),
drawn from their own seeded generator, because a real crew's inputs are never
exact and a sample with perfect inputs would flatter the method.

Usage (from the repository root, in the project's venv):

    python tools/make_samples.py            # write all samples (overwrites)
    python tools/make_samples.py --check    # also measure each one and compare with truth
    python tools/make_samples.py --only demo --check

Rendering is deterministic for a given OpenCV/NumPy build; a different build
may change JPEG bytes slightly, never the geometry.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sagjax import synth

ROOT = Path(__file__).resolve().parents[1]
CENTRELINE_POINTS = 400  # truth.json keeps this many centreline points (exact, thinned)


@dataclass(frozen=True)
class Sample:
    """One bundled sample: where it goes, how it is made, what it shows."""

    name: str
    folder: Path
    description: str
    spec: Callable[[], synth.SceneSpec]
    render_seed: int
    noise_seed: int
    max_jpeg_mb: float


# ----------------------------------------------------------------------------
# Specs.


def field_span_spec() -> synth.SceneSpec:
    """The paper's field test (Table 3, position 2: ranges 30.6 m / 35.2 m,
    true sag 3.193 m) at half the paper phone's resolution (2843 x 2213 px)."""
    views = [v for v in synth.paper_table_views(0.5) if v.table == 3]
    return views[1].spec


def lab_thread_spec() -> synth.SceneSpec:
    """The paper's lab test (Table 1, stage 1, view 1: 1 m span, 11.5 cm sag,
    white thread) at 0.3 of the paper phone's resolution (1706 x 1328 px)."""
    views = [v for v in synth.paper_table_views(0.3) if v.table == 1 and v.stage == 1]
    return views[0].spec


def oblique_clutter_spec() -> synth.SceneSpec:
    """A scene from the broad random set, seen obliquely, with neighbour phases
    and background clutter, resampled to 1600 x 1200 px (every phone size in
    the set is 4:3)."""
    spec = synth.broad_set(40, seed=7)[OBLIQUE_CLUTTER_INDEX]
    return synth.with_image_scale(spec, 1600 / spec.camera["width"])


# Picked once by `--pick-clutter` (the first of broad_set(40, seed=7) that is
# oblique, cluttered and measurable at 1600 x 1200); kept fixed here so the
# sample never changes silently.
OBLIQUE_CLUTTER_INDEX = 19


def demo_spec() -> synth.SceneSpec:
    """A 35 m distribution span (one end 1 m higher) between two poles, trees
    and a house behind, photographed by a 1600 x 1200 px phone from about 35 m."""
    camera = {
        "fx": 1330.0,
        "fy": 1330.0,
        "cx": 799.5,
        "cy": 599.5,
        "width": 1600,
        "height": 1200,
        "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
    }
    return synth.SceneSpec(
        camera=camera,
        position_m=(17.5, -35.0, 1.5),
        yaw_deg=90.0,
        pitch_deg=12.0,
        roll_deg=0.0,
        end1_m=(0.0, 0.0, 10.0),
        end2_m=(35.0, 0.0, 11.0),
        sag_m=1.05,
        diameter_m=0.018,
        polarity="dark",
        wire_contrast=70.0,
        background="field",
        n_trees=2,
        n_buildings=1,
        poles=True,
        n_neighbour_phases=0,
        neutral_cable=False,
        n_crossing_lines=0,
        n_occluders=0,
        psf_sigma_px=1.0,
        noise_std=2.0,
        jpeg_quality=90,
        color=True,
        click_sigma_px=2.0,
        range_sigma_m=0.05,
    )


SAMPLES = (
    Sample(
        "field_span",
        ROOT / "data" / "field_span",
        "The paper's field geometry (Table 3, position 2) at half resolution.",
        field_span_spec,
        render_seed=2,
        noise_seed=102,
        max_jpeg_mb=1.5,
    ),
    Sample(
        "lab_thread",
        ROOT / "data" / "lab_thread",
        "The paper's lab geometry (Table 1, stage 1, view 1): a bright thread, 1 m span.",
        lab_thread_spec,
        render_seed=1,
        noise_seed=101,
        max_jpeg_mb=1.5,
    ),
    Sample(
        "oblique_clutter",
        ROOT / "data" / "oblique_clutter",
        "A random broad-set scene: oblique view, other conductors, trees and buildings.",
        oblique_clutter_spec,
        render_seed=3,
        noise_seed=103,
        max_jpeg_mb=1.5,
    ),
    Sample(
        "demo",
        ROOT / "sagjax" / "samples" / "demo",
        "The demo sample (`sagjax demo`): a 35 m span, 1600 x 1200 px.",
        demo_spec,
        render_seed=4,
        noise_seed=104,
        max_jpeg_mb=1.0,
    ),
)


# ----------------------------------------------------------------------------
# Writing.


def perturbed_record(scene: synth.Scene, noise_seed: int) -> tuple[dict, dict]:
    """The crew's record: exact clicks and ranges plus errors of the stated size.

    Clicks are rounded to 0.1 px and ranges to 1 mm, as a viewer and a
    rangefinder display them. Returns (record, what was added)."""
    rng = np.random.default_rng(noise_seed)
    rec = dict(scene.record)
    ends = np.asarray(rec["ends_px"], float)
    ranges = np.asarray(rec["ranges_m"], float)
    d_ends = rng.normal(0.0, rec["click_sigma_px"], ends.shape)
    d_ranges = rng.normal(0.0, rec["range_sigma_m"], ranges.shape)
    W, H = rec["camera"]["width"], rec["camera"]["height"]
    new_ends = np.clip(np.round(ends + d_ends, 1), [0, 0], [W - 1, H - 1])
    rec["ends_px"] = new_ends.tolist()
    rec["ranges_m"] = np.round(ranges + d_ranges, 3).tolist()
    rec["image"] = "photo.jpg"
    added = {
        "noise_seed": noise_seed,
        "click_error_px": (new_ends - ends).tolist(),
        "range_error_m": (np.asarray(rec["ranges_m"]) - ranges).tolist(),
    }
    return rec, added


def _thin(points: list, n: int) -> list:
    if len(points) <= n:
        return points
    idx = np.unique(np.linspace(0, len(points) - 1, n).round().astype(int))
    return [points[i] for i in idx]


def slim_truth(truth: dict) -> dict:
    """truth.json without the dense per-point arrays (thinned to a few hundred points)."""
    t = dict(truth)
    n = len(t.get("centreline_px", []))
    idx = None
    if n > CENTRELINE_POINTS:
        idx = np.unique(np.linspace(0, n - 1, CENTRELINE_POINTS).round().astype(int))
    for key in ("centreline_px", "centreline_s_m", "centreline_occluded"):
        if key in t and idx is not None:
            t[key] = [t[key][i] for i in idx]
    t["clutter_conductors"] = [
        dict(c, centreline_px=_thin(c["centreline_px"], 100))
        for c in t.get("clutter_conductors", [])
    ]
    t["centreline_thinned_from"] = n
    return t


def _spec_json(spec: synth.SceneSpec) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(spec), default=float))


def write_sample(sample: Sample) -> synth.Scene:
    """Render `sample` and write photo.jpg, record.json, truth.json into its folder."""
    spec = sample.spec()
    scene = synth.render(spec, seed=sample.render_seed)
    mb = len(scene.jpeg_bytes) / 1e6
    if mb > sample.max_jpeg_mb:
        raise SystemExit(f"{sample.name}: JPEG is {mb:.2f} MB > {sample.max_jpeg_mb} MB")
    record, added = perturbed_record(scene, sample.noise_seed)
    record["name"] = sample.name
    truth = slim_truth(scene.truth)
    truth.update(
        description=sample.description,
        record_errors=added,
        spec=_spec_json(spec),
        generator="python tools/make_samples.py",
    )
    folder = sample.folder
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "photo.jpg").write_bytes(scene.jpeg_bytes)
    (folder / "record.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    (folder / "truth.json").write_text(json.dumps(truth) + "\n", encoding="utf-8")
    print(f"{sample.name}: {folder / 'record.json'}  {mb:.2f} MB  true sag {truth['sag_m']:.4f} m")
    return scene


def check_sample(sample: Sample) -> bool:
    """Measure the written sample (as a user would) and compare with its truth."""
    import sagjax

    truth = json.loads((sample.folder / "truth.json").read_text())
    t0 = time.perf_counter()
    m = sagjax.measure(sample.folder / "record.json", uncertainty="linear")
    dt = time.perf_counter() - t0
    d = m.diagnostics
    line = (
        f"  check {sample.name}: status {m.status}, candidate sag "
        f"{d.get('candidate_sag_m', float('nan')):.4f} m vs true {truth['sag_m']:.4f} m"
    )
    if m.ok:
        lo, hi = m.interval_95_m
        line += (
            f", 95 % [{lo:.4f}, {hi:.4f}] {'covers' if lo <= truth['sag_m'] <= hi else 'MISSES'}"
        )
    line += f", support {d.get('support_fraction', float('nan')):.2f}, {dt:.1f} s"
    print(line, flush=True)
    return m.ok


def pick_clutter(n: int = 40, seed: int = 7) -> None:
    """Print the indices of broad-set scenes that are oblique and cluttered, and their status."""
    import cv2

    import sagjax

    for i, spec in enumerate(synth.broad_set(n, seed=seed)):
        if spec.background == "lab" or spec.n_neighbour_phases < 1 or spec.n_trees < 1:
            continue
        s = synth.with_image_scale(spec, 1600 / spec.camera["width"])
        scene = synth.render(s, seed=3)
        gray = cv2.imdecode(np.frombuffer(scene.jpeg_bytes, np.uint8), cv2.IMREAD_GRAYSCALE)
        rec, _ = perturbed_record(scene, 103)
        m = sagjax.measure(rec | {"image": "x.jpg"}, image=gray.astype(np.float32))
        print(
            f"{i}: {m.status} cand {m.diagnostics.get('candidate_sag_m', 0):.3f} true "
            f"{scene.truth['sag_m']:.3f} neighbours {spec.n_neighbour_phases} trees "
            f"{spec.n_trees} buildings {spec.n_buildings} dist {spec.camera['dist'][0]:.3f} "
            f"jpeg {len(scene.jpeg_bytes) / 1e6:.2f} MB",
            flush=True,
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", choices=[s.name for s in SAMPLES], action="append")
    p.add_argument("--check", action="store_true", help="measure each sample after writing it")
    p.add_argument("--pick-clutter", action="store_true", help="list candidate clutter scenes")
    args = p.parse_args(argv)
    if args.pick_clutter:
        pick_clutter()
        return 0
    ok = True
    for sample in SAMPLES:
        if args.only and sample.name not in args.only:
            continue
        write_sample(sample)
        if args.check:
            ok &= check_sample(sample)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
