"""Does the linear uncertainty budget behave as the physics says?

One field span (the paper's Table 3 span: 31.6 m level span, ends at 9 m,
true sag 3.193 m, 10 mm conductor, poles, two neighbour phases, trees and
houses), rendered by `sagjax.synth` and measured with
`measure(..., uncertainty="linear")`:

1. Rangefinder quality, paper field view 1 (d = 40.2 / 31.0 m): with a
   50 cm range sigma (the paper's rangefinder) the two range rows must
   dominate; with 1 cm ranges the clicks, the calibration or the wire must.
2. Distance: the camera frontal at 15, 25, 35, 60 and 100 m from midspan
   (an ultra-wide 100 deg lens so that the span fits at 15 m, and the paper's
   65 deg lens from 35 m on; the sweep scenes leave out the neighbour phases
   and use a 20 mm conductor, so that the wire stays visible at 100 m).
   A range error of sigma moves the sag by about sag x sigma / (2 d) per end
   (the geometry is homogeneous of degree 1 in the ranges), so the range
   rows fall as 1/d while a pixel error's metric size grows as d.
3. Viewpoint: frontal vs 45 degrees oblique at 35 m.

Every scene is rendered with the true camera and the record carries the
TRUE inputs (no perturbation: the budget is about how much each input's
stated uncertainty moves the sag, which does not depend on the draw) with
stated uncertainties click 2 px, camera fx, fy 0.2 % of f and cx, cy 2 px,
levelling 0.2 deg, range as listed. Images ~2000 px wide.

Also checked: Euler's relation for a function homogeneous of degree 1 in the
ranges, range_1 x d sag/d range_1 + range_2 x d sag/d range_2 = sag, from the
budget's own sensitivities (an independent check of their size; the sign
convention is whatever the library reports).

    python benchmarks/budget_physics.py            # full table
    python benchmarks/budget_physics.py --quick    # 3 scenes
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_results  # noqa: E402

from sagjax import measure, synth  # noqa: E402

SCALE = 0.35  # paper camera 5686 px -> 1990 px wide
WIDE_HFOV_DEG = 100.0  # an ultra-wide phone lens, for the short distances
DISTANCES_M = (15.0, 25.0, 35.0, 60.0, 100.0)


def _field_views():
    return [v for v in synth.paper_table_views(image_scale=SCALE) if v.table == 3]


def wide_camera(like: dict) -> dict:
    """Same sensor size as `like`, horizontal field of view WIDE_HFOV_DEG."""
    W, H = like["width"], like["height"]
    f = (W / 2) / math.tan(math.radians(WIDE_HFOV_DEG / 2))
    return {
        "fx": f,
        "fy": f,
        "cx": (W - 1) / 2,
        "cy": (H - 1) / 2,
        "width": W,
        "height": H,
        "dist": [0.0] * 5,
    }


def placed(
    base: synth.SceneSpec, distance_m: float, oblique_deg: float, camera: dict
) -> synth.SceneSpec:
    """`base`'s span seen from `distance_m` (horizontal, to midspan) at
    `oblique_deg` from the span's normal, camera 1.5 m high, yawed to the
    bisector of the two ends and pitched to centre the wire vertically."""
    a, b = np.asarray(base.end1_m, float), np.asarray(base.end2_m, float)
    u = (b - a) / np.linalg.norm(b - a)
    n = np.array([-u[1], u[0], 0.0])  # the paper views stand on the -n side
    beta = math.radians(oblique_deg)
    mid = 0.5 * (a + b)
    pos = mid - distance_m * (math.cos(beta) * n + math.sin(beta) * u)
    pos[2] = 1.5
    dl, dr = (a - pos)[:2], (b - pos)[:2]
    bis = dl / np.linalg.norm(dl) + dr / np.linalg.norm(dr)
    yaw = math.degrees(math.atan2(bis[1], bis[0]))
    low = mid - np.array([0.0, 0.0, base.sag_m])
    elev = [
        math.degrees(math.atan2(p[2] - pos[2], np.linalg.norm((p - pos)[:2]))) for p in (a, b, low)
    ]
    pitch = 0.5 * (max(elev) + min(elev))
    # No neighbour phases in the sweep: they are clutter, not geometry, and in
    # a first run they made two of the ten sweep views "ambiguous". A 20 mm
    # conductor: with 10 mm the wire is 0.08-0.15 px wide at 60-100 m in these
    # ~2000 px images and the fit (rightly) reports partial evidence.
    return dataclasses.replace(
        base,
        camera=camera,
        position_m=tuple(pos),
        yaw_deg=yaw,
        pitch_deg=pitch,
        roll_deg=0.0,
        n_neighbour_phases=0,
        diameter_m=0.020,
    )


WIRE_BIAS_PX = None  # None: the library's default (read from the photo); --wire-bias-px


def record_for(scene, range_sigma_m: float) -> dict:
    cam = scene.record["camera"]
    f = 0.5 * (cam["fx"] + cam["fy"])
    rec = dict(
        scene.record,
        image="scene.jpg",
        click_sigma_px=2.0,
        range_sigma_m=range_sigma_m,
        camera_std={"fx": 0.002 * f, "fy": 0.002 * f, "cx": 2.0, "cy": 2.0},
        level_sigma_deg=[0.2, 0.2],
    )
    if WIRE_BIAS_PX is not None:
        rec["wire_bias_px"] = WIRE_BIAS_PX
    return rec


GROUPS = (
    ("ranges", lambda n: n.startswith("range")),
    ("clicks", lambda n: n.startswith("end ")),
    ("camera", lambda n: n.startswith("camera")),
    ("levelling", lambda n: n in ("roll (deg)", "pitch (deg)")),
    ("wire", lambda n: n.startswith("wire localisation")),
)


def run_case(label: str, spec: synth.SceneSpec, range_sigma_m: float, seed: int = 1) -> dict:
    scene = synth.render(spec, seed=seed)
    gray = scene.gray()
    rec = record_for(scene, range_sigma_m)
    t0 = time.perf_counter()
    m = measure(rec, image=gray, uncertainty="linear")
    out = {
        "case": label,
        "range_sigma_m": range_sigma_m,
        "ranges_m": scene.truth["ranges_m"],
        "distance_to_midspan_m": float(
            np.linalg.norm(
                (
                    np.asarray(spec.position_m)
                    - 0.5 * (np.asarray(spec.end1_m) + np.asarray(spec.end2_m))
                )[:2]
            )
        ),
        "camera_fx_px": spec.camera["fx"],
        "image_px": [spec.camera["width"], spec.camera["height"]],
        "true_sag_m": scene.truth["sag_m"],
        "wire_width_px": scene.truth["wire_width_px"],
        "status": m.status,
        "message": m.message,
        "seconds": time.perf_counter() - t0,
    }
    if m.budget is None:
        return out
    lin = m.uncertainty["linear"]
    u = lin["std_m"]
    shares = {
        g: sum(r["contribution_m"] ** 2 for r in m.budget if f(r["input"])) / u**2
        for g, f in GROUPS
    }
    sens = {r["input"]: r["sensitivity"] for r in m.budget}
    r1, r2 = rec["ranges_m"]
    euler = (r1 * sens.get("range 1 (m)", 0.0) + r2 * sens.get("range 2 (m)", 0.0)) / lin["sag_m"]
    contrib = {r["input"]: r["contribution_m"] for r in m.budget}
    ranges_mm = 1000 * math.hypot(contrib.get("range 1 (m)", 0.0), contrib.get("range 2 (m)", 0.0))
    # Expectations from the physics: for a symmetric view Euler's relation
    # splits into dS/dr_i = S / (2 r_i) each; a focal length scales every
    # vertical angle, so S is ~proportional to 1/fy.
    exp_ranges_mm = 1000 * lin["sag_m"] * range_sigma_m * math.hypot(0.5 / r1, 0.5 / r2)
    fy_mm = 1000 * contrib.get("camera fy", 0.0)
    # An end clicked sigma px off along a level wire cuts (or adds) r sigma / f
    # metres of the curve; the sag of a parabola's sub-arc of span S - delta is
    # D (S - delta)^2 / S^2, so dD/d delta = 2 D / S (frontal views only:
    # obliquity foreshortens the along-wire pixel).
    span = scene.truth["span_m"]
    exp_click_mm = 1000 * 2 * lin["sag_m"] / span * r1 * 2.0 / rec["camera"]["fx"]
    click_mm = 1000 * contrib.get("end 1 x (px)", 0.0)
    exp_fy_mm = 1000 * lin["sag_m"] * rec["camera_std"]["fy"] / rec["camera"]["fy"]
    out.update(
        sag_m=lin["sag_m"],
        u_m=u,
        linear_valid=lin["valid"],
        wire_sigma_px=lin["wire_sigma_px"],
        n_wire_points=lin["n_wire_points"],
        variance_shares=shares,
        top=[(r["input"], r["contribution_m"]) for r in m.budget[:4]],
        budget=m.budget,
        euler_ranges_over_sag=euler,
        range_rows_mm=ranges_mm,
        range_rows_expected_symmetric_mm=exp_ranges_mm,
        fy_row_mm=fy_mm,
        fy_row_expected_mm=exp_fy_mm,
        end1x_row_mm=click_mm,
        end1x_row_expected_frontal_mm=exp_click_mm,
    )
    return out


def cases(quick: bool):
    views = _field_views()
    base = views[0].spec
    paper_cam = base.camera
    wide = wide_camera(paper_cam)
    out = [
        ("(a) view 1, range sigma 0.50 m", base, 0.50),
        ("(b) view 1, range sigma 0.01 m", base, 0.01),
    ]
    if quick:
        return out + [("frontal 35 m, paper camera", placed(base, 35.0, 0.0, paper_cam), 0.05)]
    for d in DISTANCES_M:
        out.append((f"frontal {d:.0f} m, wide camera", placed(base, d, 0.0, wide), 0.05))
    for d in (35.0, 60.0, 100.0):  # the span does not fit the paper lens nearer
        out.append((f"frontal {d:.0f} m, paper camera", placed(base, d, 0.0, paper_cam), 0.05))
    out.append(("oblique 45 deg 35 m, paper camera", placed(base, 35.0, 45.0, paper_cam), 0.05))
    out.append(
        (
            "oblique 45 deg 35 m, paper camera, range 0.50 m",
            placed(base, 35.0, 45.0, paper_cam),
            0.50,
        )
    )
    return out


def markdown(rows: list[dict]) -> str:
    L = [
        "Command: `python benchmarks/budget_physics.py"
        + (" --quick" if len(rows) <= 3 else "")
        + (f" --wire-bias-px {WIRE_BIAS_PX:g}" if WIRE_BIAS_PX is not None else "")
        + "`\n",
        "Paper field span (31.6 m, sag 3.193 m) rendered by `sagjax.synth`; record = true inputs, "
        "stated u: click 2 px, fx/fy 0.2 % of f, cx/cy 2 px, levelling 0.2 deg, range as listed, "
        + (
            f"systematic wire localisation {WIRE_BIAS_PX:g} px. "
            if WIRE_BIAS_PX is not None
            else "systematic wire localisation: the library default (read from the photo: hypot(0.05 lsf std, 1.5 x the wire points' scatter)). "
        )
        + '`measure(..., uncertainty="linear")`. Shares are of u^2(sag).\n',
        "| case | d (m, to midspan) | range u (m) | status | u(sag) (mm) | u/sag | ranges | clicks | camera | levelling | wire | top rows (contribution, mm) | (r1 s1 + r2 s2)/sag | range rows mm (symmetric-view expectation) | fy row mm (S u(fy)/fy) | end 1 x row mm (2 S/span r1 u/f) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "u_m" not in r:
            L.append(
                f"| {r['case']} | {r['distance_to_midspan_m']:.0f} | {r['range_sigma_m']:.2f} | {r['status']} | | | | | | | | {r['message'][:80]} | | | | |"
            )
            continue
        s = r["variance_shares"]
        top = "; ".join(f"{n} {1000 * c:.1f}" for n, c in r["top"][:3])
        L.append(
            f"| {r['case']} | {r['distance_to_midspan_m']:.0f} | {r['range_sigma_m']:.2f} | {r['status']} | "
            f"{1000 * r['u_m']:.1f} | {100 * r['u_m'] / r['sag_m']:.2f} % | "
            + " | ".join(f"{100 * s[g]:.0f} %" for g, _ in GROUPS)
            + f" | {top} | {r['euler_ranges_over_sag']:+.3f} | {r['range_rows_mm']:.1f} ({r['range_rows_expected_symmetric_mm']:.1f}) "
            f"| {r['fy_row_mm']:.1f} ({r['fy_row_expected_mm']:.1f}) "
            f"| {r['end1x_row_mm']:.1f} ({r['end1x_row_expected_frontal_mm']:.1f}) |"
        )
    L.append(
        "\nChecks against the physics (expectations in brackets): (r1 s1 + r2 s2)/sag must be +1 "
        "(sag is homogeneous of degree 1 in the two ranges for a fixed image; -1 would mean the "
        "budget's `sensitivity` has the wrong sign); the range rows follow S u(r) / (2 r) per end "
        "for a symmetric view (oblique views split Euler's sum unevenly); the fy row is S u(fy)/fy "
        "(every vertical angle scales with 1/fy) at every distance; the end-1 x row is the "
        "along-wire click: 2 S/span x (r1 u_click / fx) for a frontal view, which grows with "
        "distance and dominates beyond ~25 m.\n"
    )
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--wire-bias-px",
        type=float,
        default=None,
        help="state this systematic wire-localisation error instead of the library default",
    )
    args = ap.parse_args(argv)
    global WIRE_BIAS_PX
    WIRE_BIAS_PX = args.wire_bias_px
    rows = []
    for label, spec, rs in cases(args.quick):
        try:
            r = run_case(label, spec, rs)
        except ValueError as e:  # the span does not fit this view
            r = {
                "case": label,
                "range_sigma_m": rs,
                "status": "not rendered",
                "message": str(e),
                "distance_to_midspan_m": float("nan"),
            }
        rows.append(r)
        print(label, r["status"], r.get("u_m"), r.get("variance_shares"), flush=True)
    name = "budget_physics_quick" if args.quick else "budget_physics"
    if WIRE_BIAS_PX is not None:
        name += f"_wire_bias_{WIRE_BIAS_PX:g}px"
    rerun = "python benchmarks/budget_physics.py" + (" --quick" if args.quick else "")
    if WIRE_BIAS_PX is not None:
        rerun += f" --wire-bias-px {WIRE_BIAS_PX:g}"
    write_results(name, {"quick": args.quick, "cases": rows}, markdown(rows), rerun=rerun)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
