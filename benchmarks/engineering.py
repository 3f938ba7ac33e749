"""Accuracy and coverage of the clearance and the horizontal tension on
synthetic spans with honestly perturbed inputs.

Each trial renders one scene of the broad synthetic set (`synth.broad_set`:
spans 20-150 m and lab threads, oblique views, inclined spans, clutter, faint
wires, lens distortion, non-level cameras) at one photo size (one compile),
and writes the record a crew would hand in, every measured input carrying an
error drawn from the uncertainty the record states (the same draws as
`benchmarks/coverage.py`: clicks, ranges, range scale, camera, levelling),
plus the new inputs:

- ground: the camera's height above the level ground (world Z = 0) stated
  with `camera_height_sigma_m` uniform in [0.02, 0.10] m and perturbed by it;
  on every other trial, where the ground right below the lowest conductor
  point is in the photo, that ground point clicked instead (pixel + N(0,
  click sigma), range + N(0, range sigma) x the shared range scale);
- conductor: ACSR Hawk from the built-in table (exact mass: the tension's
  error is then the catenary parameter's).

Truth: the lowest point of the true catenary inside the span above Z = 0
(`scene.truth["lowest_point_height_m"]`) and H = m g c_true. Each scene is
measured twice with `uncertainty="linear"`: with the exact inputs (what the
estimator itself gets right: median and 90th percentile of |relative error|)
and with the perturbed inputs (whether the k = 2 intervals cover the truth,
with the share's Wilson band, and the z-score spread). Only `ok` results
carry numbers; statuses are counted.

    python benchmarks/engineering.py            # 40 scenes, ~10 min on 2 cores
    python benchmarks/engineering.py --quick    # 6 scenes, a smoke run
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402

from sagjax import _engineering as E  # noqa: E402
from sagjax import measure, synth  # noqa: E402
from sagjax.synth.truth import _make_cam  # noqa: E402

IMAGE_SIZE = (1200, 900)  # one photo size for every scene: one compile
CONDUCTOR = "ACSR Hawk"


def _coverage_module():
    """benchmarks/coverage.py by path (its name clashes with the `coverage` package)."""
    path = Path(__file__).resolve().parent / "coverage.py"
    spec = importlib.util.spec_from_file_location("sagjax_bench_coverage", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


COV = _coverage_module()


def ground_point(scene, spec, rng, unc, scale_err: float, exact: bool):
    """A clicked ground point right below the lowest conductor point (exact,
    or clicked and ranged with the stated errors), or None if it is not in the
    photo."""
    cam = _make_cam(spec)
    e = np.asarray(scene.truth["ends_world_m"], float)
    cat = synth.Catenary(tuple(e[0]), tuple(e[1]), float(scene.truth["catenary_c_m"]))
    s_low = float(np.clip(cat.s0_m, 0.0, cat.span_m))
    foot = cat.points_m(np.array([s_low]))[0].copy()
    foot[2] = 0.0
    pc = cam.to_cam(foot[None])
    if pc[0, 2] <= 0.5:
        return None
    px = cam.project_cam(pc)[0]
    margin = 3 * unc["click_sigma_px"]
    if not (
        margin <= px[0] <= cam.width - 1 - margin and margin <= px[1] <= cam.height - 1 - margin
    ):
        return None
    r = float(np.linalg.norm(foot - cam.C))
    if not exact:
        px = px + rng.normal(0.0, unc["click_sigma_px"], 2)
        r = r * scale_err + float(rng.normal(0.0, unc["range_sigma_m"]))
    return {"point_px": px.tolist(), "range_m": r, "range_sigma_m": unc["range_sigma_m"]}


_KEYS = (
    "clearance_m",
    "clearance_std_m",
    "clearance_interval_95_m",
    "horizontal_tension_n",
    "horizontal_tension_std_n",
    "horizontal_tension_interval_95_n",
)


def run_trial(i: int, spec, seed: int) -> list[dict]:
    """Two rows for scene i: the record with exact inputs (accuracy) and with
    inputs perturbed by their stated uncertainties (coverage)."""
    scene = synth.render(spec, seed=i)
    gray = scene.gray()
    rng = np.random.default_rng([seed, i, 13])
    lab = spec.background == "lab"
    has_dist = bool(np.any(np.asarray(spec.camera["dist"]) != 0))
    f_px = 0.5 * (spec.camera["fx"] + spec.camera["fy"])
    unc = COV.draw_uncertainties(rng, lab, has_dist, f_px)
    noisy, err = COV.perturbed_record(scene, unc, rng)
    exact = dict(noisy, **{k: scene.record[k] for k in ("camera", "ends_px", "ranges_m")})
    exact.update(roll_deg=scene.record["roll_deg"], pitch_deg=scene.record["pitch_deg"])
    h_true = float(spec.position_m[2])
    h_sigma = float(rng.uniform(0.02, 0.10))
    mass = E.CONDUCTORS[CONDUCTOR]["mass_kg_per_m"]
    rows = []
    for inputs, rec in (("exact", exact), ("perturbed", noisy)):
        ground = None
        if i % 2 == 1:
            scale = float(1.0 + err["range scale"])
            ground = ground_point(scene, spec, rng, unc, scale, exact=inputs == "exact")
        kind = "point" if ground is not None else "camera_height"
        if ground is None:
            h = h_true if inputs == "exact" else h_true + float(rng.normal(0.0, h_sigma))
            ground = {"camera_height_m": h, "camera_height_sigma_m": h_sigma}
        rec = dict(rec, ground=ground, conductor={"name": CONDUCTOR})
        t0 = time.perf_counter()
        m = measure(rec, image=gray, uncertainty="linear")
        d = m.to_dict()
        rows.append(
            {
                "index": i,
                "inputs": inputs,
                "lab": lab,
                "ground": kind,
                "status": m.status,
                "seconds": time.perf_counter() - t0,
                "span_m": scene.truth["span_m"],
                "sag_ratio": scene.truth["sag_ratio"],
                "true_sag_m": scene.truth["sag_m"],
                "true_clearance_m": scene.truth["lowest_point_height_m"],
                "true_tension_n": mass * E.G_M_PER_S2 * scene.truth["catenary_c_m"],
                "sag_m": m.sag_m,
                "sag_interval_95_m": d["interval_95_m"],
                **{k: d[k] for k in _KEYS},
            }
        )
    return rows


def _stats(rows, value, truth, interval, std) -> dict:
    ok = [r for r in rows if r[value] is not None]
    if not ok:
        return {"n": 0}
    rel = np.array([r[value] / r[truth] - 1 for r in ok])
    hits = [r[interval][0] <= r[truth] <= r[interval][1] for r in ok]
    z = np.array([(r[value] - r[truth]) / r[std] for r in ok])
    k, n = int(sum(hits)), len(hits)
    return {
        "n": n,
        "median_abs_rel_error": float(np.median(np.abs(rel))),
        "p90_abs_rel_error": float(np.quantile(np.abs(rel), 0.9)),
        "mean_rel_error": float(np.mean(rel)),
        "covered": k,
        "coverage": k / n,
        "coverage_band95": list(COV.wilson(k, n)),
        "z_std": float(np.std(z, ddof=1)) if n > 1 else float("nan"),
        "z_robust_std_mad": float(1.4826 * np.median(np.abs(z - np.median(z)))),
    }


def _line(name: str, s: dict) -> str:
    if not s.get("n"):
        return f"| {name} | 0 | | | | | |"
    lo, hi = s["coverage_band95"]
    return (
        f"| {name} | {s['n']} | {100 * s['median_abs_rel_error']:.2f} % | "
        f"{100 * s['p90_abs_rel_error']:.2f} % | {100 * s['mean_rel_error']:+.2f} % | "
        f"{100 * s['coverage']:.1f} % ({s['covered']}/{s['n']}; band {100 * lo:.1f}-{100 * hi:.1f} %) | "
        f"{s['z_std']:.2f} / {s['z_robust_std_mad']:.2f} |"
    )


_QUANTITIES = (
    (
        "Clearance",
        "clearance",
        "clearance_m",
        "true_clearance_m",
        "clearance_interval_95_m",
        "clearance_std_m",
    ),
    (
        "Horizontal tension",
        "horizontal_tension",
        "horizontal_tension_n",
        "true_tension_n",
        "horizontal_tension_interval_95_n",
        "horizontal_tension_std_n",
    ),
    ("Sag (for comparison)", "sag", "sag_m", "true_sag_m", "sag_interval_95_m", "sag_std_m"),
)
_HEAD = [
    "| subset | n | median abs rel error | 90th pct | mean rel error "
    "| 95 % interval covers | z std / robust |",
    "|---|---|---|---|---|---|---|",
]


def summarise(rows: list[dict], meta: dict) -> tuple[dict, str]:
    out = {"meta": meta}
    md = [
        f"{meta['n_scenes']} scenes of `synth.broad_set(seed={meta['seed']})` at "
        f"{IMAGE_SIZE[0]} x {IMAGE_SIZE[1]} px, each measured twice with "
        '`uncertainty="linear"`: with the exact inputs (the estimator\'s accuracy) and with '
        "inputs perturbed by their stated uncertainties (the intervals' coverage); conductor "
        f"{CONDUCTOR}; median measurement {meta['median_seconds']:.1f} s, wall "
        f"{meta['wall_s'] / 60:.1f} min.",
        "",
    ]
    for inputs in ("exact", "perturbed"):
        mode = [r for r in rows if r.get("inputs") == inputs]
        statuses: dict[str, int] = {}
        for r in mode:
            statuses[r["status"]] = statuses.get(r["status"], 0) + 1
        ok = [
            dict(r, sag_std_m=(r["sag_interval_95_m"][1] - r["sag_interval_95_m"][0]) / 4)
            for r in mode
            if r["status"] == "ok"
        ]
        groups = {
            "all ok": ok,
            "field": [r for r in ok if not r["lab"]],
            "lab": [r for r in ok if r["lab"]],
            "ground from camera height": [r for r in ok if r["ground"] == "camera_height"],
            "ground from a clicked point": [r for r in ok if r["ground"] == "point"],
        }
        res = {"statuses": statuses}
        md += [
            f"# Inputs {inputs}",
            "",
            "Statuses: " + ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())),
            "",
        ]
        for title, key, value, truth, interval, std in _QUANTITIES:
            md += [f"## {title}, {inputs} inputs (ok results)", "", *_HEAD]
            res[key] = {}
            for name, sub in groups.items():
                if key == "sag" and name != "all ok":
                    continue
                st = _stats(sub, value, truth, interval, std)
                res[key][name] = st
                md.append(_line(name, st))
            md.append("")
        out[inputs] = res
    return out, "\n".join(md)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=40, help="scenes (default 40)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--quick", action="store_true", help="6 scenes, results named engineering_quick"
    )
    args = ap.parse_args(argv)
    n = 6 if args.quick else args.n
    specs = synth.broad_set(n, seed=args.seed, image_size=IMAGE_SIZE)
    rows = []
    t0 = time.perf_counter()
    for i, spec in enumerate(specs):
        try:
            new = run_trial(i, spec, args.seed)
        except ValueError as e:  # a record the package refuses outright
            new = [
                {"index": i, "inputs": k, "status": "error", "message": str(e)}
                for k in ("exact", "perturbed")
            ]
        rows += new
        for r in new:
            print(
                f"{i:3d} {r['inputs']:>9} {r['status']:>22} "
                + (
                    f"clearance {r['clearance_m']:.3f} (true {r['true_clearance_m']:.3f}) "
                    f"H {r['horizontal_tension_n']:.0f} (true {r['true_tension_n']:.0f})"
                    if r.get("clearance_m") is not None
                    else ""
                ),
                flush=True,
            )
    measured = [r for r in rows if r["status"] != "error"]
    meta = {
        "n_scenes": n,
        "seed": args.seed,
        "image_size_px": list(IMAGE_SIZE),
        "conductor": CONDUCTOR,
        "wall_s": time.perf_counter() - t0,
        "median_seconds": float(np.median([r["seconds"] for r in measured]))
        if measured
        else math.nan,
    }
    data, md = summarise(rows, meta)
    data["trials"] = rows
    name = (
        "engineering_quick"
        if args.quick
        else ("engineering" if args.seed == 0 and n == 40 else f"engineering_seed{args.seed}_n{n}")
    )
    rerun = "python benchmarks/engineering.py" + (
        " --quick"
        if args.quick
        else ("" if name == "engineering" else f" --seed {args.seed} --n {n}")
    )
    pj, pm = write_results(name, data, md, rerun=rerun)
    print(md)
    print(f"wrote {pj} and {pm}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
