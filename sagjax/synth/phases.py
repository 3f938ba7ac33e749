"""Every conductor of a rendered scene as the entries of one multi-conductor
record (`"conductors": [...]`, see `sagjax.load_records`), each with exact
clicks, ranges and truth: the measured wire first, then the scene's other
phases and neutral. Used to test and benchmark `sagjax.measure_photo`.
"""

from __future__ import annotations

import numpy as np

from .spec import Scene
from .truth import Catenary, _inside, _make_cam


def _lowest_height_m(cat: Catenary) -> float:
    """World height (ground Z = 0) of the cable's lowest point inside the span."""
    s_low = float(np.clip(cat.s0_m, 0.0, cat.span_m))
    return float(cat.points_m(np.array([s_low]))[0, 2])


def conductor_entries(
    scene: Scene, kinds: tuple[str, ...] = ("neighbour", "neutral")
) -> list[dict]:
    """`"conductors"` entries for the scene's main wire ("main") and each of its
    clutter conductors of `kinds` whose ends are inside the image ("neighbour
    1", ...). Each entry: name, ends_px (image-left end first), ranges_m
    (camera centre to each end), and truth {sag_m, catenary_c_m,
    lowest_point_height_m}."""
    cam = _make_cam(scene.spec)
    t = scene.truth
    entries = [
        {
            "name": "main",
            "ends_px": [list(map(float, p)) for p in t["ends_px"]],
            "ranges_m": [float(r) for r in t["ranges_m"]],
            "truth": {
                "sag_m": t["sag_m"],
                "catenary_c_m": t["catenary_c_m"],
                "lowest_point_height_m": t["lowest_point_height_m"],
            },
        }
    ]
    count: dict[str, int] = {}
    for c in t["clutter_conductors"]:
        if c["kind"] not in kinds:
            continue
        count[c["kind"]] = count.get(c["kind"], 0) + 1
        ends = np.asarray(c["ends_world_m"], float)
        px = cam.project(ends)
        if not np.all(_inside(px, cam.width, cam.height)):
            continue
        if px[0, 0] > px[1, 0]:
            ends, px = ends[::-1], px[::-1]
        cat = Catenary(tuple(ends[0]), tuple(ends[1]), float(c["catenary_c_m"]))
        entries.append(
            {
                "name": f"{c['kind']} {count[c['kind']]}",
                "ends_px": px.tolist(),
                "ranges_m": np.linalg.norm(ends - cam.C, axis=1).tolist(),
                "truth": {
                    "sag_m": cat.sag_m,
                    "catenary_c_m": cat.c_m,
                    "lowest_point_height_m": _lowest_height_m(cat),
                },
            }
        )
    return entries
