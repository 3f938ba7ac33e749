"""The paper's geometry (METHOD.md section 4): the 29 rows of Tables 1-3 as
renderable scenes with the paper's phone camera."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .spec import SceneSpec, scale_intrinsics
from .truth import _horizontal_perp, _make_cam

PAPER_CAMERA: dict[str, Any] = {
    "fx": 4470.9,
    "fy": 4474.6,
    "cx": 2843.1,
    "cy": 2213.1,
    "width": 5686,
    "height": 4426,
    "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
}
"""The paper's Samsung A30s calibration (METHOD.md section 2), 25 MP landscape."""


# ============================================================================
# The paper's geometry (METHOD.md section 4).

# (d_right_cm, d_left_cm) -> reported sag (cm), per table/stage.
_T1: dict[int, tuple[float, list[tuple[tuple[float, float], float]]]] = {
    1: (
        11.5,
        [
            ((107.2, 102.4), 11.5028),
            ((93.5, 107.4), 11.6222),
            ((113.3, 81.4), 11.5778),
            ((109.6, 104.9), 11.5925),
            ((95.2, 107.8), 11.4732),
            ((117.3, 83.8), 11.5060),
        ],
    ),
    2: (
        7.5,
        [
            ((123.3, 125.1), 7.3848),
            ((113.3, 154.2), 7.4643),
            ((146.5, 114.2), 7.4505),
            ((127.7, 115.0), 7.5295),
            ((114.0, 152.9), 7.5798),
            ((157.4, 116.0), 7.5479),
        ],
    ),
    3: (
        19.7,
        [
            ((127.0, 118.2), 19.6855),
            ((111.2, 144.0), 19.5958),
            ((146.5, 114.2), 19.5524),
            ((130.0, 114.7), 19.7029),
            ((112.1, 145.0), 19.6424),
            ((160.1, 120.9), 19.6049),
        ],
    ),
}
_T2 = (
    11.5,
    [
        ((110.9, 104.0), 11.4740),
        ((94.5, 103.2), 11.4303),
        ((123.8, 95.4), 11.5957),
        ((113.5, 105.8), 11.5832),
        ((96.7, 107.1), 11.6720),
        ((129.2, 101.5), 11.5368),
    ],
)
_T3 = (
    3.193,
    [
        ((40.2, 31.0), 3.20),
        ((30.6, 35.2), 3.20),
        ((31.5, 33.7), 3.18),
        ((35.7, 37.6), 3.22),
        ((39.7, 35.6), 3.22),
    ],
)

_LAB_TABLE_M = 0.75  # attachment height (table edge)
# Table 2: "one end 20 cm higher over 100 cm". The paper does not say which
# end or how; with the right end raised to 0.95 m a level camera at 0.45 m
# cannot see it (views 4-5: elevation > half the vertical field of view), so
# the left end is tied 0.20 m LOWER (0.55 m, on a post) and the right one stays
# on the 0.75 m table edge: every view then fits with >= 200 px margin.
_LAB_DROP_M = 0.20
_FIELD_ATTACH_M = 9.0
_FIELD_CAMERA_M = 1.5
_FIELD_MARGIN_FRAC = 0.05  # both ends at least 5 % of the width from every border


@dataclass(frozen=True)
class PaperView:
    """One row of the paper's Tables 1-3 as a renderable scene.

    `table` 1 (lab, level), 2 (lab, inclined), 3 (field); `stage` 1-3 (Table 1;
    1 otherwise); `view` 1-6 (lab) or position 1-5 (field); sags and ranges in
    metres; "right" = the end on the right of the image (end 2 of the record).
    """

    table: int
    stage: int
    view: int
    true_sag_m: float
    reported_sag_m: float
    d_right_m: float
    d_left_m: float
    spec: SceneSpec


def _level_camera_from_ranges(left_m, right_m, d_left_m, d_right_m, height_m):
    """Position (3,) and yaw_deg of a level camera at `height_m` whose distances
    to the two ends are exactly d_left, d_right, standing on the side from which
    `left_m` appears left; yaw bisects the two horizontal directions, which for
    a level pinhole puts the ends symmetric about cx."""
    L, R = np.asarray(left_m, float), np.asarray(right_m, float)
    u = np.array([R[0] - L[0], R[1] - L[1], 0.0])
    S = float(np.linalg.norm(u))
    u /= S
    n = _horizontal_perp(u)  # looking along +n, +u is to the right
    rl2 = d_left_m**2 - (L[2] - height_m) ** 2
    rr2 = d_right_m**2 - (R[2] - height_m) ** 2
    along = (rl2 - rr2 + S * S) / (2 * S)
    perp2 = rl2 - along * along
    if rl2 <= 0 or rr2 <= 0 or perp2 <= 0:
        raise ValueError(
            f"No camera at height {height_m} m has distances ({d_left_m}, {d_right_m}) m "
            f"to ends {S:.3f} m apart."
        )
    pos = np.array([L[0], L[1], height_m]) + along * u - math.sqrt(perp2) * n
    dl = (L - pos)[:2] / np.linalg.norm((L - pos)[:2])
    dr = (R - pos)[:2] / np.linalg.norm((R - pos)[:2])
    b = dl + dr
    return tuple(pos.tolist()), math.degrees(math.atan2(b[1], b[0]))


def _ends_margin_px(spec: SceneSpec) -> float:
    """Smallest distance (px) of the two projected ends to the image border."""
    cam = _make_cam(spec)
    px = cam.project(np.array([spec.end1_m, spec.end2_m]))
    return float(
        min(
            px[:, 0].min(),
            (cam.width - 1 - px[:, 0]).min(),
            px[:, 1].min(),
            (cam.height - 1 - px[:, 1]).min(),
        )
    )


def _field_spec(span_m: float, d_right_m: float, d_left_m: float, camera: dict) -> SceneSpec:
    left = (0.0, 0.0, _FIELD_ATTACH_M)
    right = (span_m, 0.0, _FIELD_ATTACH_M)
    pos, yaw = _level_camera_from_ranges(left, right, d_left_m, d_right_m, _FIELD_CAMERA_M)
    return SceneSpec(
        camera=camera,
        position_m=pos,
        yaw_deg=yaw,
        pitch_deg=0.0,
        roll_deg=0.0,
        end1_m=left,
        end2_m=right,
        sag_m=_T3[0],
        diameter_m=0.010,
        polarity="dark",
        wire_contrast=55.0,
        background="field",
        n_trees=3,
        n_buildings=2,
        poles=True,
        n_neighbour_phases=2,
        neutral_cable=False,
        n_crossing_lines=0,
        n_occluders=0,
        psf_sigma_px=1.0,
        noise_std=2.0,
        jpeg_quality=92,
        color=True,
        click_sigma_px=2.0,
        range_sigma_m=0.05,
    )


@functools.lru_cache(maxsize=4)
def paper_field_span_m(margin_frac: float = _FIELD_MARGIN_FRAC) -> float:
    """The largest level span (m, 1 mm steps) for which all five field positions
    of Table 3 show both ends at least `margin_frac` x width inside the paper's
    frame, with the camera level at 1.5 m and the ends at 9 m."""
    margin = margin_frac * PAPER_CAMERA["width"]

    def ok(S: float) -> bool:
        try:
            return all(
                _ends_margin_px(_field_spec(S, dr, dl, PAPER_CAMERA)) >= margin
                for (dr, dl), _ in _T3[1]
            )
        except ValueError:
            return False

    dz = _FIELD_ATTACH_M - _FIELD_CAMERA_M
    # Shortest span the ranges allow (triangle inequality on horizontal ranges).
    s_min = max(abs(math.sqrt(dr**2 - dz**2) - math.sqrt(dl**2 - dz**2)) for (dr, dl), _ in _T3[1])
    lo, hi = s_min + 0.5, 80.0  # ok(lo) holds, ok(hi) does not (checked)
    if not ok(lo) or ok(hi):
        raise RuntimeError("paper_field_span_m: bracket assumptions broken.")
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return math.floor(lo * 1000) / 1000


def paper_table_views(image_scale: float = 1.0) -> list[PaperView]:
    """The 29 rows of the paper's Tables 1-3 as scenes with the paper's phone
    camera (level: roll = pitch = 0), each camera placed so that its distances
    to the two ends equal the reported (d_right, d_left) exactly.

    Lab (Tables 1-2): span 1.00 m, ends on a 0.75 m table edge (Table 2: the
    left end 0.20 m lower, on a post; see `_LAB_DROP_M`), camera 0.60 m high for views 1-3 and 0.45 m for 4-6,
    white 1 mm thread on a darker background. Field (Table 3): ends at 9 m,
    span `paper_field_span_m()`, camera 1.5 m, 10 mm conductor, poles,
    crossarms, two neighbour phases, trees and houses. `image_scale` renders
    the same geometry at another resolution (intrinsics scaled).
    """
    camera = scale_intrinsics(PAPER_CAMERA, image_scale)
    views: list[PaperView] = []

    def lab(table: int, stage: int, true_cm: float, rows, drop_m: float) -> None:
        left = (0.0, 0.0, _LAB_TABLE_M - drop_m)
        right = (1.0, 0.0, _LAB_TABLE_M)
        for i, ((dr, dl), rep) in enumerate(rows):
            h = 0.60 if i < 3 else 0.45
            pos, yaw = _level_camera_from_ranges(left, right, dl / 100, dr / 100, h)
            spec = SceneSpec(
                camera=camera,
                position_m=pos,
                yaw_deg=yaw,
                pitch_deg=0.0,
                roll_deg=0.0,
                end1_m=left,
                end2_m=right,
                sag_m=true_cm / 100,
                diameter_m=0.001,
                polarity="bright",
                wire_contrast=120.0,
                background="lab",
                n_trees=0,
                n_buildings=0,
                poles=False,
                n_neighbour_phases=0,
                neutral_cable=False,
                n_crossing_lines=0,
                n_occluders=0,
                psf_sigma_px=1.0,
                noise_std=2.0,
                jpeg_quality=92,
                color=True,
                click_sigma_px=2.0,
                range_sigma_m=0.005,
            )
            views.append(
                PaperView(table, stage, i + 1, true_cm / 100, rep / 100, dr / 100, dl / 100, spec)
            )

    for stage, (true_cm, rows) in _T1.items():
        lab(1, stage, true_cm, rows, 0.0)
    lab(2, 1, _T2[0], _T2[1], _LAB_DROP_M)
    span = paper_field_span_m()
    for i, ((dr, dl), rep) in enumerate(_T3[1]):
        spec = _field_spec(span, dr, dl, camera)
        views.append(PaperView(3, 1, i + 1, _T3[0], rep, dr, dl, spec))
    return views
