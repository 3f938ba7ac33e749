"""Synthetic photos of a hanging conductor with exact truth.

Used by tests, benchmarks and bundled samples to check accuracy claims. The
physics is written here independently of the package's own curve model (no
import of `sagjax._geometry`): the conductor is a true catenary in the vertical
plane through its two attachment points, projected with OpenCV's
`cv2.projectPoints` (full 5-term distortion), rendered as a partial-coverage
profile of its physical width, then blurred (PSF), noised and JPEG-compressed.

Frames and conventions:
- world frame: X east, Y north, Z up, metres; the ground is Z = 0.
- camera pose: `position_m`; `yaw_deg` = azimuth of the optical axis measured
  counter-clockwise from world +X (yaw 90 looks north); `pitch_deg` > 0 looks
  up; `roll_deg` turns the camera about its optical axis. The levelling the
  phone's accelerometer reports follows from gravity in the OpenCV camera frame,
  g_cam = (sin r cos p, cos r cos p, -sin p): pitch = asin(-g_cam[2]),
  roll = atan2(g_cam[0], g_cam[1]); with this module's pose convention those are
  exactly `pitch_deg` and `roll_deg`.
- pixels: OpenCV (x = column, y = row, origin at the centre of the top-left
  pixel).

Public API: `SceneSpec`, `Scene`, `render`, `write_scene`, `Catenary`,
`catenary_from_sag`, `PaperView`, `paper_table_views`, `paper_field_span_m`,
`random_scene_spec`, `broad_set`, `scale_intrinsics`, `with_image_scale`,
`PAPER_CAMERA`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

__all__ = [
    "PAPER_CAMERA",
    "Catenary",
    "PaperView",
    "Scene",
    "SceneSpec",
    "broad_set",
    "catenary_from_sag",
    "paper_field_span_m",
    "paper_table_views",
    "random_scene_spec",
    "render",
    "scale_intrinsics",
    "with_image_scale",
    "write_scene",
]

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

_DEFAULT_CAMERA: dict[str, Any] = {
    "fx": 1650.0,
    "fy": 1650.0,
    "cx": 999.5,
    "cy": 749.5,
    "width": 2000,
    "height": 1500,
    "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
}

_SPACING_PX = 0.4  # centreline sample spacing; the brief asks for <= ~0.5 px
_Z_NEAR_M = 0.05  # near clipping plane of the renderer


# ============================================================================
# Scene description.


@dataclass(frozen=True)
class SceneSpec:
    """Everything that defines a synthetic photo except the random seed.

    **Camera:** `camera` = intrinsics dict {fx, fy, cx, cy, width, height,
    dist = [k1, k2, p1, p2, k3]} (pixels); pose `position_m` (world, metres),
    `yaw_deg`, `pitch_deg`, `roll_deg` (see the module docstring).

    **Conductor:** attachment points `end1_m`, `end2_m` (world, metres; any
    order, the record lists the image-left one first), and its shape: `sag_m`
    (largest vertical distance between conductor and chord) or, when given,
    `catenary_c_m` = H/w (takes precedence over `sag_m`). `diameter_m`: lab
    thread ~0.001, distribution conductor 0.008-0.020.

    **Appearance:** `polarity` "dark" (wire darker than the sky) or "bright"
    (white thread on a dark lab background); `wire_contrast` in gray levels
    between the wire's own radiance and the median background along it;
    `background` "sky" (gradient + clouds, no ground), "field" (sky, textured
    ground, distant hills: the horizon) or "lab" (wall, floor, table).

    **Clutter:** `n_trees`, `n_buildings` (behind the span, placed so that
    their outlines cross the wire's path), `poles` (pole, crossarm and
    insulators at each end; field/sky only), `n_neighbour_phases` (parallel
    catenaries offset 0.5-1.5 m, similar sag), `neutral_cable` (1-2 m lower,
    slightly different sag), `n_crossing_lines` (other spans further away),
    `n_occluders` (tree crowns in front of parts of the wire, never its ends).

    **Sensor:** `psf_sigma_px` (Gaussian PSF), `noise_std` (gray levels),
    `jpeg_quality`, `color` (BGR output, else gray).

    **Record:** `click_sigma_px`, `range_sigma_m` (copied to the record).
    """

    camera: dict[str, Any] = field(default_factory=lambda: dict(_DEFAULT_CAMERA))
    position_m: tuple[float, float, float] = (20.0, -40.0, 1.5)
    yaw_deg: float = 90.0
    pitch_deg: float = 8.0
    roll_deg: float = 0.0
    end1_m: tuple[float, float, float] = (0.0, 0.0, 9.0)
    end2_m: tuple[float, float, float] = (40.0, 0.0, 9.0)
    sag_m: float | None = 1.2
    catenary_c_m: float | None = None
    diameter_m: float = 0.012
    polarity: Literal["dark", "bright"] = "dark"
    wire_contrast: float = 60.0
    background: Literal["sky", "field", "lab"] = "field"
    n_trees: int = 3
    n_buildings: int = 2
    poles: bool = True
    n_neighbour_phases: int = 2
    neutral_cable: bool = False
    n_crossing_lines: int = 1
    n_occluders: int = 0
    psf_sigma_px: float = 1.0
    noise_std: float = 2.0
    jpeg_quality: int = 90
    color: bool = True
    click_sigma_px: float = 2.0
    range_sigma_m: float = 0.05

    def __post_init__(self) -> None:
        cam = _normalise_intrinsics(self.camera)
        object.__setattr__(self, "camera", cam)
        for name in ("position_m", "end1_m", "end2_m"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"SceneSpec.{name} must be 3 finite numbers (metres), got {v}.")
            object.__setattr__(self, name, v)
        if self.catenary_c_m is None and (self.sag_m is None or not self.sag_m > 0):
            raise ValueError("SceneSpec needs sag_m > 0 or catenary_c_m > 0.")
        if self.catenary_c_m is not None and not self.catenary_c_m > 0:
            raise ValueError(f"SceneSpec.catenary_c_m must be > 0, got {self.catenary_c_m}.")
        if not self.diameter_m > 0:
            raise ValueError(f"SceneSpec.diameter_m must be > 0, got {self.diameter_m}.")
        if self.polarity not in ("dark", "bright"):
            raise ValueError(
                f"SceneSpec.polarity must be 'dark' or 'bright', got {self.polarity!r}."
            )
        if self.background not in ("sky", "field", "lab"):
            raise ValueError(
                f"SceneSpec.background must be 'sky', 'field' or 'lab', got {self.background!r}."
            )
        if not 1 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"SceneSpec.jpeg_quality must be 1..100, got {self.jpeg_quality}.")
        e1, e2 = np.array(self.end1_m), np.array(self.end2_m)
        if np.hypot(*(e2 - e1)[:2]) < 1e-6:
            raise ValueError(
                "SceneSpec ends must be horizontally apart (a vertical span has no sag)."
            )


@dataclass(frozen=True, eq=False)
class Scene:
    """A rendered photo: `image` (uint8, (H, W, 3) BGR or (H, W) gray, already
    JPEG-degraded), `jpeg_bytes` (the encoded file, written verbatim by
    `write_scene`), `record` (the crew's measurement record, JSON-ready, exact
    values), `truth` (JSON-ready), the `spec` and the `seed`."""

    image: np.ndarray
    jpeg_bytes: bytes
    record: dict[str, Any]
    truth: dict[str, Any]
    spec: SceneSpec
    seed: int


def _normalise_intrinsics(camera: dict[str, Any]) -> dict[str, Any]:
    """Intrinsics dict with float fx, fy, cx, cy, int width/height, 5-term dist."""
    try:
        out = {k: float(camera[k]) for k in ("fx", "fy", "cx", "cy")}
        out["width"], out["height"] = int(camera["width"]), int(camera["height"])
    except KeyError as e:
        raise ValueError(
            f"camera intrinsics need fx, fy, cx, cy, width, height; missing {e}."
        ) from None
    dist = [float(x) for x in camera.get("dist", [0.0] * 5)]
    if len(dist) not in (4, 5):
        raise ValueError(f"camera 'dist' must have 5 (or 4) entries, got {dist}.")
    out["dist"] = dist + [0.0] * (5 - len(dist))
    if out["fx"] <= 0 or out["fy"] <= 0 or out["width"] < 2 or out["height"] < 2:
        raise ValueError(f"camera intrinsics are not physical: {out}.")
    return out


def scale_intrinsics(camera: dict[str, Any], image_scale: float) -> dict[str, Any]:
    """Intrinsics of the same camera with the image resampled by `image_scale`.

    Focal lengths scale by s; a pixel-centre coordinate maps as
    x' = (x + 0.5) * s - 0.5 (OpenCV's pixel-centre origin); the size is
    rounded to the nearest integer (halves up). Distortion is unchanged (it
    acts on normalised coordinates).
    """
    s = float(image_scale)
    if not s > 0:
        raise ValueError(f"image_scale must be > 0, got {image_scale}.")
    c = _normalise_intrinsics(camera)
    return {
        "fx": c["fx"] * s,
        "fy": c["fy"] * s,
        "cx": (c["cx"] + 0.5) * s - 0.5,
        "cy": (c["cy"] + 0.5) * s - 0.5,
        "width": int(math.floor(c["width"] * s + 0.5)),
        "height": int(math.floor(c["height"] * s + 0.5)),
        "dist": list(c["dist"]),
    }


def with_image_scale(spec: SceneSpec, image_scale: float) -> SceneSpec:
    """The same scene seen by the same camera at a different resolution."""
    if image_scale == 1.0:
        return spec
    return dataclasses.replace(spec, camera=scale_intrinsics(spec.camera, image_scale))


# ============================================================================
# Catenary through two points (METHOD.md section 6).


@dataclass(frozen=True)
class Catenary:
    """A cable hanging in the vertical plane through `end_a_m` and `end_b_m`.

    With s the horizontal distance from end a (0..span_m) and c = H/w,
    height(s) - z_a = c (cosh((s - s0)/c) - cosh(s0/c)); s0 (the vertex, which
    may lie outside the span) is fixed by passing through end b.
    """

    end_a_m: tuple[float, float, float]
    end_b_m: tuple[float, float, float]
    c_m: float

    @property
    def span_m(self) -> float:
        """Horizontal distance between the ends, metres."""
        return float(np.hypot(self.end_b_m[0] - self.end_a_m[0], self.end_b_m[1] - self.end_a_m[1]))

    @property
    def dh_m(self) -> float:
        """Height of end b above end a, metres."""
        return float(self.end_b_m[2] - self.end_a_m[2])

    @property
    def direction(self) -> np.ndarray:
        """Horizontal unit vector (3,) from end a towards end b."""
        d = np.array([self.end_b_m[0] - self.end_a_m[0], self.end_b_m[1] - self.end_a_m[1], 0.0])
        return d / np.linalg.norm(d)

    @property
    def s0_m(self) -> float:
        """Horizontal position of the vertex (lowest point of the full curve)."""
        S, c = self.span_m, self.c_m
        return S / 2 - c * math.asinh(self.dh_m / (2 * c * math.sinh(S / (2 * c))))

    def rise_m(self, s_m: np.ndarray) -> np.ndarray:
        """Height above end a at horizontal positions `s_m` (n,), metres."""
        s = np.asarray(s_m, dtype=np.float64)
        c = self.c_m
        # cosh(a) - cosh(b) = 2 sinh((a+b)/2) sinh((a-b)/2): no cancellation
        # when c is large (a nearly straight cable).
        return 2 * c * np.sinh((s - 2 * self.s0_m) / (2 * c)) * np.sinh(s / (2 * c))

    def chord_gap_m(self, s_m: np.ndarray) -> np.ndarray:
        """Vertical distance chord minus cable at `s_m` (>= 0 inside the span)."""
        s = np.asarray(s_m, dtype=np.float64)
        return self.dh_m * s / self.span_m - self.rise_m(s)

    @property
    def s_sag_m(self) -> float:
        """Where the vertical gap to the chord is largest: slope = chord slope."""
        return self.s0_m + self.c_m * math.asinh(self.dh_m / self.span_m)

    @property
    def sag_m(self) -> float:
        """Largest vertical distance between cable and chord, metres."""
        return float(self.chord_gap_m(np.array([self.s_sag_m]))[0])

    def points_m(self, s_m: np.ndarray) -> np.ndarray:
        """World points (n, 3) of the cable at horizontal positions `s_m`."""
        s = np.asarray(s_m, dtype=np.float64)
        p = np.asarray(self.end_a_m) + s[:, None] * self.direction[None, :]
        p[:, 2] += self.rise_m(s)
        return p


def catenary_from_sag(end_a_m: Sequence[float], end_b_m: Sequence[float], sag_m: float) -> Catenary:
    """The catenary through both ends whose largest vertical distance to the
    chord is `sag_m` (level or inclined span). Raises ValueError if sag <= 0."""
    a = tuple(float(x) for x in end_a_m)
    b = tuple(float(x) for x in end_b_m)
    if not sag_m > 0:
        raise ValueError(f"sag_m must be > 0, got {sag_m}.")
    S = float(np.hypot(b[0] - a[0], b[1] - a[1]))

    def sag_of(log_c: float) -> float:
        return Catenary(a, b, math.exp(log_c)).sag_m

    # The sag falls monotonically with c; bracket around the parabola's
    # c = S^2 / (8 D) and bisect in log c (robust, and exact to ~1e-15).
    c0 = S * S / (8 * sag_m)
    lo, hi = math.log(c0) - 3.0, math.log(c0) + 3.0
    lo = max(lo, math.log(S / 60.0))  # keeps sinh(S / 2c) finite
    while sag_of(lo) < sag_m:
        lo -= 1.0
    while sag_of(hi) > sag_m:
        hi += 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if sag_of(mid) > sag_m:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-15:
            break
    return Catenary(a, b, math.exp(0.5 * (lo + hi)))


def _spec_catenary(spec: SceneSpec, end_a, end_b) -> Catenary:
    if spec.catenary_c_m is not None:
        return Catenary(tuple(end_a), tuple(end_b), float(spec.catenary_c_m))
    return catenary_from_sag(end_a, end_b, float(spec.sag_m))


# ============================================================================
# Camera: pose, projection, frustum.


def _rotation_world_to_cam(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """R (3, 3) with P_cam = R @ (P_world - C); rows are the camera axes."""
    y, p, r = np.deg2rad([yaw_deg, pitch_deg, roll_deg])
    fwd = np.array([np.cos(y), np.sin(y), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    right0 = np.array([np.sin(y), -np.cos(y), 0.0])  # = down x forward
    z1 = np.cos(p) * fwd + np.sin(p) * up  # pitch up about the camera X axis
    y1 = -np.cos(p) * up + np.sin(p) * fwd
    x2 = np.cos(r) * right0 + np.sin(r) * y1  # roll about the optical axis
    y2 = -np.sin(r) * right0 + np.cos(r) * y1
    return np.stack([x2, y2, z1])


def _levelling_deg(R: np.ndarray) -> tuple[float, float]:
    """(roll_deg, pitch_deg) an accelerometer reports for rotation R."""
    g = R @ np.array([0.0, 0.0, -1.0])
    return math.degrees(math.atan2(g[0], g[1])), math.degrees(math.asin(-g[2]))


@dataclass(frozen=True)
class _Cam:
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    C: np.ndarray
    width: int
    height: int
    bounds: tuple[float, float, float, float]  # normalised x/z, y/z covering the image

    @property
    def f_px(self) -> float:
        return float(math.sqrt(self.K[0, 0] * self.K[1, 1]))

    @property
    def distorted(self) -> bool:
        return bool(np.any(self.dist != 0))

    def to_cam(self, pw: np.ndarray) -> np.ndarray:
        return (np.asarray(pw, dtype=np.float64) - self.C) @ self.R.T

    def project_cam(self, pc: np.ndarray) -> np.ndarray:
        pc = np.ascontiguousarray(pc, dtype=np.float64).reshape(-1, 1, 3)
        if len(pc) == 0:
            return np.zeros((0, 2))
        px, _ = cv2.projectPoints(pc, np.zeros(3), np.zeros(3), self.K, self.dist)
        return px.reshape(-1, 2)

    def project(self, pw: np.ndarray) -> np.ndarray:
        return self.project_cam(self.to_cam(pw))

    def in_frustum(self, pc: np.ndarray) -> np.ndarray:
        x0, x1, y0, y1 = self.bounds
        z = pc[:, 2]
        return (
            (z > _Z_NEAR_M)
            & (pc[:, 0] >= x0 * z)
            & (pc[:, 0] <= x1 * z)
            & (pc[:, 1] >= y0 * z)
            & (pc[:, 1] <= y1 * z)
        )

    def rays_world(self, px: np.ndarray) -> np.ndarray:
        """Unit world directions (n, 3) through distorted pixels `px` (n, 2)."""
        xn = _normalised(px, self.K, self.dist)
        d = np.concatenate([xn, np.ones((len(xn), 1))], axis=1) @ self.R
        return d / np.linalg.norm(d, axis=1, keepdims=True)


def _normalised(px: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Undistorted normalised coordinates (n, 2) of distorted pixels (n, 2),
    iterated to convergence (OpenCV's default stops after 5 iterations)."""
    pts = np.ascontiguousarray(px, dtype=np.float64).reshape(-1, 2)
    if not np.any(dist != 0):
        return (pts - K[:2, 2]) / np.diag(K)[:2]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)
    return cv2.undistortPoints(pts.reshape(-1, 1, 2), K, dist, None, None, None, crit).reshape(
        -1, 2
    )


def _intrinsics(camera: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, int, int]:
    """K (3, 3), dist (5,), width, height of a normalised intrinsics dict."""
    c = camera
    K = np.array([[c["fx"], 0.0, c["cx"]], [0.0, c["fy"], c["cy"]], [0.0, 0.0, 1.0]])
    return K, np.array(c["dist"], dtype=np.float64), int(c["width"]), int(c["height"])


def _frustum_bounds(K, dist, W: int, H: int) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) normalised bounds: the bounding box of the undistorted
    image border, widened by 3 % so that clipped geometry never shows a cut
    edge inside the picture."""
    t = np.linspace(0.0, 1.0, 65)
    border = np.concatenate(
        [
            np.stack([t * (W - 1), np.zeros_like(t)], 1),
            np.stack([t * (W - 1), np.full_like(t, H - 1)], 1),
            np.stack([np.zeros_like(t), t * (H - 1)], 1),
            np.stack([np.full_like(t, W - 1), t * (H - 1)], 1),
        ]
    )
    xn = _normalised(border, K, dist)
    x0, y0 = xn.min(0)
    x1, y1 = xn.max(0)
    mx, my = 0.03 * (x1 - x0), 0.03 * (y1 - y0)
    return (float(x0 - mx), float(x1 + mx), float(y0 - my), float(y1 + my))


def _make_cam(spec: SceneSpec) -> _Cam:
    K, dist, W, H = _intrinsics(spec.camera)
    R = _rotation_world_to_cam(spec.yaw_deg, spec.pitch_deg, spec.roll_deg)
    C = np.array(spec.position_m, dtype=np.float64)
    return _Cam(K, dist, R, C, W, H, _frustum_bounds(K, dist, W, H))


def _distortion_is_monotonic(camera: dict[str, Any], margin: float = 0.2) -> bool:
    """True if the radial distortion r_d(r) keeps rising out to the corners of
    the (widened) frustum: beyond that, projections fold back and lie."""
    K, dist, W, H = _intrinsics(_normalise_intrinsics(camera))
    k1, k2, _, _, k3 = dist
    x0, x1, y0, y1 = _frustum_bounds(K, dist, W, H)
    r_max = max(math.hypot(x, y) for x in (x0, x1) for y in (y0, y1)) * 1.05
    r = np.linspace(0.0, r_max, 200)
    deriv = 1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6
    return bool(np.all(deriv > margin))


def _clip_polygon(pc: np.ndarray, bounds) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon (m, 3) to the frustum."""
    x0, x1, y0, y1 = bounds
    planes = [
        (np.array([0.0, 0.0, 1.0]), -_Z_NEAR_M),
        (np.array([1.0, 0.0, -x0]), 0.0),
        (np.array([-1.0, 0.0, x1]), 0.0),
        (np.array([0.0, 1.0, -y0]), 0.0),
        (np.array([0.0, -1.0, y1]), 0.0),
    ]
    poly = pc
    for n, d in planes:
        if len(poly) == 0:
            break
        s = poly @ n + d
        nxt = np.roll(poly, -1, axis=0)
        s_n = np.roll(s, -1)
        out = []
        for i in range(len(poly)):
            if s[i] >= 0:
                out.append(poly[i])
            if (s[i] >= 0) != (s_n[i] >= 0):
                t = s[i] / (s[i] - s_n[i])
                out.append(poly[i] + t * (nxt[i] - poly[i]))
        poly = np.array(out) if out else np.zeros((0, 3))
    return poly


def _project_polygon(cam: _Cam, pw: np.ndarray) -> np.ndarray | None:
    """Pixel polygon (k, 2) of a planar world polygon (m, 3), clipped; None if unseen."""
    pc = _clip_polygon(cam.to_cam(pw), cam.bounds)
    if len(pc) < 3:
        return None
    if cam.distorted:
        # Straight 3D edges are curves under distortion: subdivide before
        # projecting (about one vertex per 16 px of edge).
        nxt = np.roll(pc, -1, axis=0)
        xy, xy_n = pc[:, :2] / pc[:, 2:], nxt[:, :2] / nxt[:, 2:]
        n_sub = np.clip(np.ceil(np.linalg.norm(xy_n - xy, axis=1) * cam.f_px / 16), 1, 256)
        pieces = []
        for i in range(len(pc)):
            t = np.arange(int(n_sub[i]))[:, None] / n_sub[i]
            pieces.append(pc[i] + t * (nxt[i] - pc[i]))
        pc = np.concatenate(pieces)
    return cam.project_cam(pc)


# ============================================================================
# Projected centrelines.


def _centreline(cam: _Cam, cat: Catenary, clip: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    """Dense projected samples of a catenary: a list of runs (s_m (n,), px (n, 2))
    at ~`_SPACING_PX` spacing. With `clip`, parts outside the frustum are
    dropped (a run per visible piece); without, the whole span is one run."""
    n_fine = 4097
    s_fine = np.linspace(0.0, cat.span_m, n_fine)
    pc = cam.to_cam(cat.points_m(s_fine))
    keep = cam.in_frustum(pc) if clip else np.ones(n_fine, bool)
    runs = []
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return runs
    cuts = np.flatnonzero(np.diff(idx) > 1) + 1
    for run in np.split(idx, cuts):
        if len(run) < 2:
            continue
        px = cam.project_cam(pc[run])
        seg = np.linalg.norm(np.diff(px, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        n = max(int(math.ceil(arc[-1] / _SPACING_PX)) + 1, 2)
        # Uniform image arc length: interpolate s, then evaluate the exact
        # curve there (the samples lie on the true projection).
        s = np.interp(np.linspace(0.0, arc[-1], n), arc, s_fine[run])
        runs.append((s, cam.project(cat.points_m(s))))
    return runs


# ============================================================================
# Procedural textures.


class _Noise:
    """2D value noise on a random lattice (smoothstep interpolation)."""

    def __init__(self, rng: np.random.Generator, size: int = 256):
        self.table = rng.random((size, size)).astype(np.float32)
        self.offsets = rng.random((8, 2)) * size

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        n = self.table.shape[0]
        xi, yi = np.floor(x), np.floor(y)
        fx, fy = (x - xi).astype(np.float32), (y - yi).astype(np.float32)
        fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
        xi, yi = xi.astype(np.int64) % n, yi.astype(np.int64) % n
        x1, y1 = (xi + 1) % n, (yi + 1) % n
        t = self.table
        a, b, c, d = t[yi, xi], t[yi, x1], t[y1, xi], t[y1, x1]
        return a + (b - a) * fx + (c - a) * fy + (a - b - c + d) * fx * fy

    def fbm(self, x: np.ndarray, y: np.ndarray, octaves: int, weights=None) -> np.ndarray:
        """Sum of octaves (each twice the frequency, half the amplitude),
        normalised to about [0, 1]; `weights` (octaves, ...) can fade octaves."""
        out = np.zeros(np.shape(x), np.float32)
        norm = np.zeros(np.shape(x), np.float32)
        for k in range(octaves):
            ox, oy = self.offsets[k % 8]
            amp = 0.5**k * (1.0 if weights is None else weights[k])
            out += amp * self(x * 2**k + ox, y * 2**k + oy)
            norm += amp
        return out / np.maximum(norm, 1e-6)


def _illumination(rng: np.random.Generator, H: int, W: int, cells: int = 6) -> np.ndarray:
    """Smooth gain (H, W) float32 around 1: uneven lighting and vignetting.

    Built on a coarse grid and upsampled bilinearly (smooth at that scale),
    which keeps a 25 MP frame cheap.
    """
    g = rng.random((cells, max(2, round(cells * W / H)))).astype(np.float32)
    h_l, w_l = max(2, H // 16), max(2, W // 16)
    low = cv2.resize(g, (w_l, h_l), interpolation=cv2.INTER_CUBIC)
    yy, xx = np.mgrid[0:h_l, 0:w_l].astype(np.float32)
    r2 = ((xx - w_l / 2) / (w_l / 2)) ** 2 + ((yy - h_l / 2) / (h_l / 2)) ** 2
    low = (0.92 + 0.16 * low) * (1.0 - rng.uniform(0.025, 0.1) * r2)
    return cv2.resize(low, (W, H), interpolation=cv2.INTER_LINEAR)


def _lowres_grid(cam: _Cam, target_px: int = 80_000) -> tuple[np.ndarray, int, int]:
    """Pixel coordinates (h*w, 2) of a coarse grid covering the image, and (h, w)."""
    q = max(1.0, math.sqrt(cam.width * cam.height / target_px))
    w, h = max(2, int(round(cam.width / q))), max(2, int(round(cam.height / q)))
    xs = (np.arange(w) + 0.5) * cam.width / w - 0.5  # cv2.resize's centre alignment
    ys = (np.arange(h) + 0.5) * cam.height / h - 0.5
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], 1), h, w


def _upsample_u8(img: np.ndarray, W: int, H: int) -> np.ndarray:
    return cv2.resize(np.clip(img, 0, 255).astype(np.uint8), (W, H), interpolation=cv2.INTER_LINEAR)


# ============================================================================
# Drawing primitives (uint8 BGR canvas, anti-aliased, 1/16 px precision).

_SHIFT = 4


def _fix(px: np.ndarray) -> np.ndarray:
    # Keep coordinates inside int32 after the shift even for wild projections.
    return np.round(np.clip(px, -1e6, 1e6) * (1 << _SHIFT)).astype(np.int32)


def _fill(layers: list[np.ndarray], masks: list[np.ndarray], poly_px, color) -> None:
    if poly_px is None or len(poly_px) < 3:
        return
    pts = [_fix(poly_px).reshape(-1, 1, 2)]
    for img in layers:
        cv2.fillPoly(img, pts, tuple(float(c) for c in color), cv2.LINE_AA, _SHIFT)
    for m in masks:
        cv2.fillPoly(m, pts, 255, cv2.LINE_AA, _SHIFT)


def _disc(layers, masks, centre_px, radius_px, color) -> None:
    c = tuple(int(v) for v in _fix(np.asarray(centre_px)))
    r = int(round(max(radius_px, 0.3) * (1 << _SHIFT)))
    for img in layers:
        cv2.circle(img, c, r, tuple(float(v) for v in color), -1, cv2.LINE_AA, _SHIFT)
    for m in masks:
        cv2.circle(m, c, r, 255, -1, cv2.LINE_AA, _SHIFT)


@dataclass(frozen=True)
class _Convex:
    """A convex polyhedron: faces (list of (m, 3) world polygons, outward order
    irrelevant) with outward normals, a base colour (BGR) and a layer tag."""

    faces: tuple[np.ndarray, ...]
    normals: tuple[np.ndarray, ...]
    color: tuple[float, float, float]
    layer: str  # "back" (behind all wires), "mid" (hides crossing lines), "front" (hides all)
    depth_m: float


def _box(origin, ax, ay, az, color, layer, cam_C) -> _Convex:
    """Box spanned by edge vectors ax, ay, az (world, metres) from `origin`."""
    o, ax, ay, az = (np.asarray(v, dtype=np.float64) for v in (origin, ax, ay, az))
    corners = {
        (i, j, k): o + i * ax + j * ay + k * az for i in (0, 1) for j in (0, 1) for k in (0, 1)
    }
    centre = o + 0.5 * (ax + ay + az)
    faces, normals = [], []
    for axis in range(3):
        for side in (0, 1):
            quad = []
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)):
                key = [0, 0, 0]
                key[axis] = side
                key[(axis + 1) % 3], key[(axis + 2) % 3] = a, b
                quad.append(corners[tuple(key)])
            quad = np.array(quad)
            n = quad.mean(0) - centre
            faces.append(quad)
            normals.append(n / np.linalg.norm(n))
    return _Convex(
        tuple(faces), tuple(normals), color, layer, float(np.linalg.norm(centre - cam_C))
    )


def _prism(
    base_centre, radius_bottom, radius_top, height, color, layer, cam_C, sides=10
) -> _Convex:
    """Vertical (possibly tapered) regular prism: poles, trunks, insulators."""
    b = np.asarray(base_centre, dtype=np.float64)
    ang = np.arange(sides) * 2 * np.pi / sides
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(sides)], 1)
    bottom = b + radius_bottom * ring
    top = b + radius_top * ring + np.array([0, 0, height])
    faces, normals = [], []
    for i in range(sides):
        j = (i + 1) % sides
        faces.append(np.array([bottom[i], bottom[j], top[j], top[i]]))
        n = 0.5 * (ring[i] + ring[j])
        normals.append(n / np.linalg.norm(n))
    faces.append(top[::-1])
    normals.append(np.array([0.0, 0.0, 1.0]))
    faces.append(bottom)
    normals.append(np.array([0.0, 0.0, -1.0]))
    depth = float(np.linalg.norm(b + np.array([0, 0, height / 2]) - cam_C))
    return _Convex(tuple(faces), tuple(normals), color, layer, depth)


def _draw_convex(img, masks, cam: _Cam, obj: _Convex, sun: np.ndarray) -> None:
    # Visible faces of a convex body never overlap: back-face cull and draw.
    for face, n in zip(obj.faces, obj.normals, strict=True):
        if np.dot(n, cam.C - face.mean(0)) <= 0:
            continue
        shade = 0.55 + 0.45 * max(0.0, float(np.dot(n, sun)))
        _fill([img], masks, _project_polygon(cam, face), np.asarray(obj.color) * shade)


# ============================================================================
# Scene layout: clutter geometry in world coordinates (geometry RNG only, so
# the same spec and seed give the same 3D scene at every image scale).


@dataclass(frozen=True)
class _Wire:
    kind: str  # "main", "neighbour", "neutral", "crossing"
    cat: Catenary
    diameter_m: float
    occluded_by: tuple[str, ...]  # mask layers in front of it
    haze: float = 0.0  # 0 = full contrast, 1 = invisible (aerial perspective)


@dataclass(frozen=True)
class _Tree:
    trunk: _Convex
    crown_centre_m: np.ndarray
    crown_radius_m: float
    layer: str
    depth_m: float


@dataclass
class _Layout:
    wires: list[_Wire] = field(default_factory=list)
    bodies: list[_Convex] = field(default_factory=list)
    trees: list[_Tree] = field(default_factory=list)
    sun: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))


def _horizontal_perp(u: np.ndarray) -> np.ndarray:
    return np.array([-u[1], u[0], 0.0])


def _layout(spec: SceneSpec, cam: _Cam, main: Catenary, rng: np.random.Generator) -> _Layout:
    lay = _Layout()
    C = cam.C
    u = main.direction
    n = _horizontal_perp(u)
    mid = 0.5 * (np.asarray(main.end_a_m) + np.asarray(main.end_b_m))
    if np.dot(mid - C, n) < 0:
        n = -n  # n points away from the camera
    lay.wires.append(_Wire("main", main, spec.diameter_m, ("front",)))
    ends = [np.asarray(main.end_a_m), np.asarray(main.end_b_m)]
    field_like = spec.background != "lab"
    sag = main.sag_m

    # --- phases on a crossarm / pole top, neutral below -------------------
    # a = position along n relative to the main attachment, b = height offset.
    sign = rng.choice([-1.0, 1.0])
    a_pole = sign * rng.uniform(0.6, 1.0)  # pole axis relative to main attachment
    phases: list[tuple[float, float]] = []
    for k in range(spec.n_neighbour_phases):
        if k == 0:
            phases.append((sign * rng.uniform(0.5, 1.5), 0.0))  # same crossarm
        elif k == 1:
            phases.append((a_pole, rng.uniform(0.5, 1.2)))  # on the pole top
        else:  # a lower crossarm
            phases.append((rng.uniform(-1.5, 1.5), -rng.uniform(0.8, 1.2)))
    for a, b in phases:
        off = a * n + np.array([0.0, 0.0, b])
        cat = catenary_from_sag(ends[0] + off, ends[1] + off, sag * (1 + rng.normal(0, 0.03)))
        lay.wires.append(_Wire("neighbour", cat, spec.diameter_m, ("front",)))
    if spec.neutral_cable:
        b = -rng.uniform(1.0, 2.0)
        off = (a_pole - sign * 0.15) * n + np.array([0.0, 0.0, b])
        cat = catenary_from_sag(ends[0] + off, ends[1] + off, sag * (1 + rng.uniform(-0.15, 0.15)))
        lay.wires.append(_Wire("neutral", cat, 0.7 * spec.diameter_m, ("front",)))

    sun_az = rng.uniform(0, 2 * np.pi)
    if spec.poles and field_like:
        pole_col = (150.0, 152.0, 155.0) if rng.random() < 0.6 else (60.0, 85.0, 110.0)
        ins_col = (70.0, 95.0, 140.0) if rng.random() < 0.5 else (200.0, 205.0, 200.0)
        neutral = next((w.cat for w in lay.wires if w.kind == "neutral"), None)
        for k, e in enumerate(ends):
            tie = None if neutral is None else (neutral.end_a_m, neutral.end_b_m)[k]
            lay.bodies += _pole_bodies(e, u, n, a_pole, phases, tie, pole_col, ins_col, C)

    # --- crossing lines: other spans further away --------------------------
    d_main = float(np.linalg.norm((mid - C)[:2]))
    cross_depths = []
    for _ in range(spec.n_crossing_lines if field_like else 0):
        t = rng.uniform(0.1, 0.9)
        target = ends[0] + t * (ends[1] - ends[0])
        dirn = (target - C)[:2]
        dirn /= np.linalg.norm(dirn)
        dist = d_main * rng.uniform(1.6, 4.0)
        centre = C[:2] + dist * dirn
        view_perp = np.array([-dirn[1], dirn[0]])
        ang = np.deg2rad(rng.uniform(10, 45)) * rng.choice([-1, 1])
        line_dir = np.cos(ang) * view_perp + np.sin(ang) * dirn
        # Keep the whole line well behind the main span (1.3x its distance).
        span = min(rng.uniform(60, 200), 2 * (dist - 1.3 * d_main) / abs(math.sin(ang)))
        h0 = rng.uniform(8, 30)
        heights = (h0, h0 + rng.uniform(-2, 2))
        ends_xy = (centre - span / 2 * line_dir, centre + span / 2 * line_dir)
        for xy, h in zip(ends_xy, heights, strict=True):
            grey = (120.0, 125.0, 130.0)
            lay.bodies.append(_prism([xy[0], xy[1], 0.0], 0.2, 0.12, h + 0.8, grey, "back", C))
        ncond = int(rng.integers(1, 4))
        spacing = rng.uniform(1.0, 2.0)
        lperp = np.array([-line_dir[1], line_dir[0]])
        ratio = rng.uniform(0.015, 0.05)
        haze = 1 - math.exp(-dist / 2500.0)
        diameter = spec.diameter_m * rng.uniform(0.8, 2.0)
        for k in range(ncond):
            shift = (k - (ncond - 1) / 2) * spacing * lperp
            a3 = np.array([*(ends_xy[0] + shift), heights[0]])
            b3 = np.array([*(ends_xy[1] + shift), heights[1]])
            cat = catenary_from_sag(a3, b3, ratio * span)
            lay.wires.append(_Wire("crossing", cat, diameter, ("front", "mid"), haze))
        cross_depths.append(dist)
    d_cross = min(cross_depths) if cross_depths else np.inf

    def wire_target(t: float) -> tuple[np.ndarray, float, float]:
        """Horizontal direction from the camera to the main wire at fraction t,
        its horizontal distance and elevation angle."""
        p = main.points_m(np.array([t * main.span_m]))[0]
        v = p - C
        dh = float(np.linalg.norm(v[:2]))
        return v[:2] / dh, dh, math.atan2(v[2], dh)

    # --- background trees and buildings, outlines crossing the wire --------
    if field_like:
        for _ in range(spec.n_trees):
            dirn, dh, elev = wire_target(rng.uniform(-0.1, 1.1))
            dist = dh * rng.uniform(1.3, 3.5)
            pos = C[:2] + dist * dirn
            top = float(np.clip(C[2] + dist * math.tan(elev) * rng.uniform(0.75, 1.25), 4.0, 30.0))
            rad = top * rng.uniform(0.2, 0.35)
            trunk_h = max(top - 1.6 * rad, 1.0)
            layer = "mid" if dist < d_cross else "back"
            trunk = _prism(
                [pos[0], pos[1], 0.0],
                0.05 * rad + 0.1,
                0.03 * rad + 0.06,
                trunk_h + 0.5 * rad,
                (40.0, 55.0, 70.0),
                layer,
                C,
                6,
            )
            lay.trees.append(_Tree(trunk, np.array([pos[0], pos[1], top - rad]), rad, layer, dist))
        for _ in range(spec.n_buildings):
            dirn, dh, elev = wire_target(rng.uniform(0.0, 1.0))
            dist = dh * rng.uniform(1.3, 3.0)
            pos = C[:2] + dist * dirn
            top = float(np.clip(C[2] + dist * math.tan(elev) * rng.uniform(0.8, 1.2), 3.5, 14.0))
            ridge = rng.uniform(1.0, 3.5) if rng.random() < 0.7 else 0.0
            wall_h = max(top - ridge, 2.5)
            wdt, dep = rng.uniform(8, 25), rng.uniform(6, 12)
            ang = math.atan2(dirn[1], dirn[0]) + np.deg2rad(rng.uniform(-35, 35))
            ex = np.array([-math.sin(ang), math.cos(ang), 0.0]) * wdt
            ey = np.array([math.cos(ang), math.sin(ang), 0.0]) * dep
            o = np.array([pos[0], pos[1], 0.0]) - 0.5 * ex
            layer = "mid" if dist < d_cross else "back"
            wall = tuple(
                rng.choice(
                    [[200, 215, 225], [120, 140, 170], [170, 175, 180], [90, 110, 150]]
                ).astype(float)
            )
            lay.bodies.append(_box(o, ex, ey, [0, 0, wall_h], wall, layer, C))
            if ridge > 0.3:
                roof = tuple(rng.choice([[60, 60, 120], [70, 70, 75], [50, 80, 110]]).astype(float))
                lay.bodies.append(_gable(o + [0, 0, wall_h], ex, ey, ridge, roof, layer, C))

    # --- occluders: tree crowns between camera and wire ---------------------
    for _ in range(spec.n_occluders):
        t = rng.uniform(0.25, 0.75)
        p = main.points_m(np.array([t * main.span_m]))[0]
        f = rng.uniform(0.45, 0.8)
        centre = C + f * (p - C) + np.array([0, 0, rng.uniform(-0.5, 0.5)])
        length_px = _chord_px(cam, main)
        z = cam.to_cam(centre[None])[0, 2]
        rad = rng.uniform(0.025, 0.06) * length_px * z / cam.f_px
        trunk_h = max(centre[2] - 0.6 * rad, 0.5)
        trunk = _prism(
            [centre[0], centre[1], 0.0], 0.15, 0.1, trunk_h, (40.0, 55.0, 70.0), "front", C, 6
        )
        lay.trees.append(_Tree(trunk, centre, rad, "front", float(np.linalg.norm(centre - C))))

    lay.sun = np.array([math.cos(sun_az), math.sin(sun_az), 1.0]) / math.sqrt(2.0)
    return lay


_INSULATOR_M = 0.22  # pin insulator height: crossarm top to conductor


def _pole_bodies(end, u, n, a_pole, phases, neutral_tie, pole_col, ins_col, cam_C) -> list[_Convex]:
    """Pole, crossarms and pin insulators at one end of the span.

    `end` is the main conductor's attachment (on top of its insulator); the
    pole axis stands at `a_pole` along n; `phases` are the neighbours' (a, b)
    offsets (along n, up). Phases within 0.3 m of the main height share its
    crossarm, higher ones sit on the pole top, lower ones get their own arm.
    """
    e = np.asarray(end, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0])
    levels: dict[float, list[float]] = {0.0: [0.0]}
    top = []
    for a, b in phases:
        if b >= 0.3:
            top.append((a, b))
        else:
            levels.setdefault(0.0 if abs(b) < 0.3 else round(b, 3), []).append(a)
    z_top = e[2] + (max(b for _, b in top) - _INSULATOR_M if top else 0.35 - _INSULATOR_M)
    axis = e + a_pole * n
    bodies = [_prism([axis[0], axis[1], 0.0], 0.16, 0.10, z_top, pole_col, "back", cam_C)]
    for b, arm in levels.items():
        lo, hi = min(arm + [a_pole]) - 0.2, max(arm + [a_pole]) + 0.2
        z_arm = e[2] + b - _INSULATOR_M
        o = e + lo * n - 0.05 * u + (z_arm - 0.1 - e[2]) * up
        bodies.append(
            _box(o, (hi - lo) * n, 0.1 * u, 0.1 * up, (110.0, 112.0, 115.0), "back", cam_C)
        )
        for a in arm:
            p = e + a * n + (z_arm - e[2]) * up
            bodies.append(_prism(p, 0.05, 0.04, _INSULATOR_M, ins_col, "back", cam_C, 8))
            bodies.append(_prism(p + 0.1 * up, 0.09, 0.09, 0.025, ins_col, "back", cam_C, 8))
    for a, b in top:
        p = e + a * n + (b - _INSULATOR_M) * up
        bodies.append(_prism(p, 0.05, 0.04, _INSULATOR_M, ins_col, "back", cam_C, 8))
    if neutral_tie is not None:  # a bracket on the pole
        p = np.asarray(neutral_tie) - np.array([0.04, 0.04, 0.06])
        bodies.append(
            _box(p, [0.08, 0, 0], [0, 0.08, 0], 0.1 * up, (60.0, 60.0, 60.0), "back", cam_C)
        )
    return bodies


def _gable(o, ex, ey, ridge, color, layer, cam_C) -> _Convex:
    """Gable roof (triangular prism) on the rectangle o, o+ex, o+ex+ey, o+ey."""
    o, ex, ey = (np.asarray(v, dtype=np.float64) for v in (o, ex, ey))
    up = np.array([0.0, 0.0, ridge])
    r0, r1 = o + 0.5 * ey + up, o + ex + 0.5 * ey + up
    a0, a1, b0, b1 = o, o + ex, o + ey, o + ex + ey
    centre = (a0 + a1 + b0 + b1) / 4 + up / 3
    faces = [
        np.array([a0, a1, r1, r0]),
        np.array([b0, r0, r1, b1]),
        np.array([a0, r0, b0]),
        np.array([a1, b1, r1]),
        np.array([a0, b0, b1, a1]),
    ]
    normals = []
    for f in faces:
        nrm = np.cross(f[1] - f[0], f[2] - f[0])
        nrm /= np.linalg.norm(nrm)
        if np.dot(nrm, f.mean(0) - centre) < 0:
            nrm = -nrm
        normals.append(nrm)
    return _Convex(
        tuple(faces), tuple(normals), color, layer, float(np.linalg.norm(centre - cam_C))
    )


def _chord_px(cam: _Cam, cat: Catenary) -> float:
    px = cam.project(np.array([cat.end_a_m, cat.end_b_m]))
    return float(np.linalg.norm(px[1] - px[0]))


# ============================================================================
# Backgrounds (uint8 BGR, full resolution).


def _sky_and_ground(cam: _Cam, rng: np.random.Generator, with_ground: bool) -> np.ndarray:
    """Sky gradient with perspective clouds; textured ground and distant hills
    below a sharp, anti-aliased horizon when `with_ground`."""
    W, H = cam.width, cam.height
    grid, h, w = _lowres_grid(cam)
    d = cam.rays_world(grid)
    noise = _Noise(rng)
    elev = np.arcsin(np.clip(d[:, 2], -1, 1))
    t = (np.clip(elev, 0, np.pi / 2) / (np.pi / 2)) ** 0.6
    overcast = rng.random() < 0.3
    if overcast:
        horizon_col = np.array([205.0, 205.0, 200.0]) * rng.uniform(0.85, 1.1)
        zenith_col = np.array([175.0, 172.0, 168.0]) * rng.uniform(0.85, 1.1)
    else:
        horizon_col = np.array([235.0, 220.0, 205.0]) * rng.uniform(0.9, 1.05)
        zenith_col = np.array([200.0, 150.0, 105.0]) * rng.uniform(0.85, 1.1)
    sky = horizon_col * (1 - t[:, None]) + zenith_col * t[:, None]
    dz = np.maximum(d[:, 2], 0.02)
    cx, cy = d[:, 0] / dz * 1000.0 / 900.0, d[:, 1] / dz * 1000.0 / 900.0
    dens = noise.fbm(cx, cy, 5)
    cover = rng.uniform(0.45, 0.7)
    dens = np.clip((dens - cover) / 0.2, 0, 1) * np.clip(d[:, 2] / 0.05, 0, 1)
    cloud_col = np.array([245.0, 245.0, 245.0]) * rng.uniform(0.85, 1.0)
    sky = sky * (1 - 0.8 * dens[:, None]) + cloud_col * 0.8 * dens[:, None]
    out = _upsample_u8(sky.reshape(h, w, 3), W, H)
    if not with_ground or cam.C[2] <= 0:
        return out

    # Ground: texture in ground coordinates (finer towards the camera), hazier
    # with distance. Rays above the horizon continue the texture smoothly so
    # the upsampled field has no seam; the sharp horizon is drawn separately.
    dzg = np.minimum(d[:, 2], -2e-4)
    dist = cam.C[2] / -dzg
    gx, gy = cam.C[0] + dist * d[:, 0], cam.C[1] + dist * d[:, 1]
    foot = dist / cam.f_px * math.sqrt(cam.width * cam.height / (h * w)) / np.maximum(-dzg, 0.02)
    scales = (60.0, 30.0, 15.0, 7.5, 3.7)
    weights = [np.clip(s / (3 * foot) - 1, 0, 1) for s in scales]
    tex = noise.fbm(gx / scales[0], gy / scales[0], len(scales), np.stack(weights))
    base = np.array(
        rng.choice([[80, 120, 140], [60, 100, 90], [100, 140, 165], [70, 110, 120]]), float
    )
    ground = base * (0.35 + 1.3 * tex[:, None])
    haze = (1 - np.exp(-dist / 3000.0))[:, None]
    ground = ground * (1 - haze) + horizon_col * 0.92 * haze
    ground_u8 = _upsample_u8(ground.reshape(h, w, 3), W, H)
    mask = np.zeros((H, W), np.uint8)
    C = cam.C
    sq = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float) * 8000.0
    sq[:, :2] += C[:2]
    _fill([], [mask], _project_polygon(cam, sq), 255)
    full = mask == 255
    out[full] = ground_u8[full]
    part = np.nonzero((mask > 0) & ~full)
    a = (mask[part] / 255.0)[:, None]
    out[part] = np.clip(out[part] * (1 - a) + ground_u8[part] * a + 0.5, 0, 255).astype(np.uint8)
    del ground_u8, mask, full

    # Distant hills: a hazy silhouette a little above the horizon.
    yaw = math.atan2(cam.R[2, 1], cam.R[2, 0])
    az = yaw + np.linspace(-1.9, 1.9, 400)
    dh = rng.uniform(3000, 6000)
    prof = noise.fbm(az * 3.0, np.full_like(az, 7.5), 4)
    hgt = rng.uniform(20, 250) * np.clip(prof - 0.3, 0, None) / 0.7
    top = np.stack([C[0] + dh * np.cos(az), C[1] + dh * np.sin(az), hgt], 1)
    bottom = top[::-1].copy()
    bottom[:, 2] = 0.0
    hill_col = base * 0.6 * 0.4 + horizon_col * 0.85 * 0.6
    _fill([out], [], _project_polygon(cam, np.concatenate([top, bottom])), hill_col)
    return out


def _lab_background(
    cam: _Cam, main: Catenary, rng: np.random.Generator, sun: np.ndarray
) -> np.ndarray:
    """Darker lab: wall with posters, tiled floor, a table whose top front
    edge carries the higher thread end (both, for a level span) and a post
    under the lower end of an inclined span."""
    W, H = cam.width, cam.height
    C = cam.C
    a, b = np.asarray(main.end_a_m), np.asarray(main.end_b_m)
    u = main.direction
    n = _horizontal_perp(u)
    if np.dot(0.5 * (a + b) - C, n) < 0:
        n = -n
    up = np.array([0.0, 0.0, 1.0])
    z_t = max(a[2], b[2])
    S = main.span_m
    edge0 = np.array([a[0], a[1], z_t]) + 0.004 * n  # table face just behind the thread
    wall_col = np.array([95.0, 100.0, 108.0]) * rng.uniform(0.75, 1.15)
    img = np.empty((H, W, 3), np.uint8)
    img[:] = np.clip(wall_col, 0, 255).astype(np.uint8)
    wall_d = rng.uniform(1.2, 2.2)
    wall_o = edge0 + wall_d * n - 6 * u
    wall_o[2] = 0.0
    floor_col = np.array([70.0, 78.0, 85.0]) * rng.uniform(0.7, 1.2)
    floor = np.array([wall_o, wall_o + 12 * u, wall_o + 12 * u - 8 * n, wall_o - 8 * n])
    _fill([img], [], _project_polygon(cam, floor), floor_col)
    # Floor tile joints and the skirting board: long straight edges.
    tile = rng.uniform(0.3, 0.6)
    for k in range(1, int(8 / tile)):
        p0 = wall_o - k * tile * n
        seg = np.array([p0, p0 + 12 * u, p0 + 12 * u + 0.006 * n, p0 + 0.006 * n])
        _fill([img], [], _project_polygon(cam, seg), floor_col * 0.75)
    for k in range(1, int(12 / tile)):
        p0 = wall_o + k * tile * u
        seg = np.array([p0, p0 + 0.006 * u, p0 + 0.006 * u - 8 * n, p0 - 8 * n])
        _fill([img], [], _project_polygon(cam, seg), floor_col * 0.75)
    skirt = (
        np.array([wall_o, wall_o + 12 * u, wall_o + 12 * u + 0.1 * up, wall_o + 0.1 * up])
        - 0.01 * n
    )
    _fill([img], [], _project_polygon(cam, skirt), wall_col * 0.6)
    for _ in range(int(rng.integers(1, 4))):  # posters, a door frame
        s0 = rng.uniform(-1.5, S + 1.5)
        wdt, hgt, z0 = rng.uniform(0.3, 1.0), rng.uniform(0.4, 1.2), rng.uniform(0.6, 1.6)
        p0 = wall_o + (s0 + 6) * u + z0 * up - 0.005 * n
        rect = np.array([p0, p0 + wdt * u, p0 + wdt * u + hgt * up, p0 + hgt * up])
        _fill([img], [], _project_polygon(cam, rect), wall_col * rng.uniform(0.4, 1.6))
    table_col = tuple(np.array([70.0, 110.0, 150.0]) * rng.uniform(0.8, 1.2))
    leg_col = (45.0, 45.0, 50.0)
    thick, depth = 0.03, 0.8
    top_o = edge0 - 0.35 * u - thick * up
    bodies = [_box(top_o, (S + 0.7) * u, depth * n, thick * up, table_col, "back", C)]
    for su in (-0.3, S + 0.25):
        for sn in (0.05, depth - 0.1):
            o = edge0 + su * u + sn * n
            o[2] = 0.0
            bodies.append(_box(o, 0.05 * u, 0.05 * n, (z_t - thick) * up, leg_col, "back", C))
    lo_end = a if a[2] < b[2] else b
    if abs(b[2] - a[2]) > 0.005:
        o = np.array([lo_end[0], lo_end[1], 0.0]) - 0.02 * u + 0.004 * n
        bodies.append(_box(o, 0.04 * u, 0.04 * n, lo_end[2] * up, (60.0, 75.0, 95.0), "back", C))
    for body in sorted(bodies, key=lambda o: -o.depth_m):
        _draw_convex(img, [], cam, body, sun)
    return img


def _draw_tree(img, masks, cam: _Cam, tree: _Tree, rng: np.random.Generator, sun) -> None:
    _draw_convex(img, masks, cam, tree.trunk, sun)
    pc = cam.to_cam(tree.crown_centre_m[None])[0]
    if pc[2] <= _Z_NEAR_M:
        return
    centre = cam.project_cam(pc[None])[0]
    r_px = tree.crown_radius_m * cam.f_px / pc[2]
    if r_px < 0.5:
        return
    base = np.array([45.0, 80.0, 60.0]) * rng.uniform(0.6, 1.2)
    # Irregular silhouette: overlapping lobes; texture: leaf clusters.
    for _ in range(int(rng.integers(10, 22))):
        off = rng.normal(0, 0.38, 2) * r_px
        _disc(
            [img], masks, centre + off, r_px * rng.uniform(0.35, 0.6), base * rng.uniform(0.8, 1.1)
        )
    n_leaf = int(np.clip(r_px * 1.5, 20, 400))
    offs = rng.normal(0, 0.4, (n_leaf, 2)) * r_px
    rads = r_px * rng.uniform(0.04, 0.12, n_leaf)
    shades = rng.uniform(0.55, 1.45, n_leaf)
    for o, r, s in zip(offs, rads, shades, strict=True):
        _disc([img], masks, centre + o, r, base * s)


def _background(spec: SceneSpec, cam: _Cam, lay: _Layout, rng: np.random.Generator):
    """Full-resolution uint8 background and the occlusion masks {layer: (H, W) uint8}."""
    sun = lay.sun
    if spec.background == "lab":
        return _lab_background(cam, lay.wires[0].cat, rng, sun), {}
    img = _sky_and_ground(cam, rng, spec.background == "field")
    layers = {o.layer for o in lay.bodies} | {t.layer for t in lay.trees}
    masks = {
        k: np.zeros((cam.height, cam.width), np.uint8) for k in ("mid", "front") if k in layers
    }
    items: list[tuple[float, Callable[[], None]]] = []
    for body in lay.bodies:
        m = [masks[body.layer]] if body.layer in masks else []
        items.append((body.depth_m, functools.partial(_draw_convex, img, m, cam, body, sun)))
    for tree in lay.trees:
        m = [masks[tree.layer]] if tree.layer in masks else []
        tr = np.random.default_rng(rng.integers(2**63))
        items.append((tree.depth_m, functools.partial(_draw_tree, img, m, cam, tree, tr, sun)))
    for _, draw in sorted(items, key=lambda it: -it[0]):  # painter's: far first
        draw()
    return img, masks


# ============================================================================
# The wire: partial-coverage profile in a band around the projection.


def _wire_coverage(px: np.ndarray, width_px: np.ndarray, H: int, W: int):
    """Flat pixel indices (k,) and coverage fractions (k,) of a polyline wire.

    Each pixel's coverage is the overlap of the wire's cross-section (a box of
    width w centred on the polyline) with the pixel's unit footprint along the
    local normal, at the pixel's exact distance to the polyline (max over
    segments, so joints are not counted twice). Total ink = w per unit length.
    """
    p0, p1 = px[:-1], px[1:]
    w = 0.5 * (width_px[:-1] + width_px[1:])
    mid = 0.5 * (p0 + p1)
    inside = (mid[:, 0] > -8) & (mid[:, 0] < W + 7) & (mid[:, 1] > -8) & (mid[:, 1] < H + 7)
    p0, p1, w, mid = p0[inside], p1[inside], w[inside], mid[inside]
    if len(p0) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    seg = p1 - p0
    L2 = np.maximum(np.sum(seg**2, 1), 1e-12)
    R = int(math.ceil(0.5 * math.sqrt(L2.max()) + 0.5 * w.max() + 1.0))
    oy, ox = np.mgrid[-R : R + 1, -R : R + 1]
    ox, oy = ox.ravel(), oy.ravel()
    base = np.rint(mid).astype(np.int64)
    chunk = max(1, 2_000_000 // len(ox))
    flats, covs = [], []
    for i in range(0, len(p0), chunk):
        sl = slice(i, i + chunk)
        gx = base[sl, 0:1] + ox[None]
        gy = base[sl, 1:2] + oy[None]
        vx, vy = gx - p0[sl, 0:1], gy - p0[sl, 1:2]
        t = np.clip((vx * seg[sl, 0:1] + vy * seg[sl, 1:2]) / L2[sl, None], 0.0, 1.0)
        d = np.hypot(vx - t * seg[sl, 0:1], vy - t * seg[sl, 1:2])
        hw = 0.5 * w[sl, None]
        cov = np.minimum(d + hw, 0.5) - np.maximum(d - hw, -0.5)
        keep = (cov > 0) & (gx >= 0) & (gx < W) & (gy >= 0) & (gy < H)
        flats.append((gy * W + gx)[keep])
        covs.append(cov[keep])
    flat = np.concatenate(flats)
    cov = np.concatenate(covs)
    uniq, inv = np.unique(flat, return_inverse=True)
    out = np.zeros(len(uniq))
    np.maximum.at(out, inv, cov)
    return uniq, np.minimum(out, 1.0)


def _inside(px: np.ndarray, W: int, H: int) -> np.ndarray:
    """Mask (n,) of pixel positions (n, 2) inside a W x H image."""
    return (px[:, 0] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] >= 0) & (px[:, 1] <= H - 1)


def _wire_px_width(cam: _Cam, cat: Catenary, s: np.ndarray, diameter_m: float) -> np.ndarray:
    # Projected width = diameter * focal / depth (the optical-axis depth; the
    # obliquity and local distortion scale are second-order here).
    z = cam.to_cam(cat.points_m(s))[:, 2]
    return diameter_m * cam.f_px / z


def _composite_wire(canvas, flat, cov, level, occ_masks) -> None:
    """canvas[pixel] <- B + a (level - B), a = coverage x (1 - occluder alpha)."""
    H, W = canvas.shape[:2]
    ys, xs = np.divmod(flat, W)
    a = cov.astype(np.float32)
    for m in occ_masks:
        a *= 1.0 - m[ys, xs].astype(np.float32) / 255.0
    B = canvas[ys, xs]
    canvas[ys, xs] = B + a[:, None] * (np.asarray(level, np.float32)[None, :] - B)


# ============================================================================
# render


def render(spec: SceneSpec, seed: int = 0) -> Scene:
    """Render `spec` to a JPEG-degraded photo with its record and exact truth.

    Pipeline: background (sky/ground/hills or lab, clutter drawn far to near,
    anti-aliased) -> smooth illumination -> every conductor as a partial-
    coverage profile of width diameter x focal / depth in a band around its
    dense projection (occluders in front cut it) -> PSF blur -> luminance
    noise -> 8-bit -> JPEG encode/decode.

    `record` (JSON-ready, exact, no noise): image (None until `write_scene`),
    camera, ends_px (end 1 = image-left), ranges_m (camera centre to the
    attachment points), click_sigma_px, range_sigma_m, roll_deg, pitch_deg.

    `truth` (JSON-ready): sag_m, span_m (horizontal), height_difference_m
    (end 2 minus end 1), catenary_c_m, sag_ratio, ends_world_m, ends_px,
    ranges_m, sag_point_world_m/_px, lowest_point_height_m, centreline_px
    (n, 2; the exact projection at <= 0.5 px spacing, in-image points only),
    centreline_s_m (horizontal distance from end 1 of each point),
    wire_fully_in_frame, centreline_occluded (n,), occluded_fraction,
    wire_width_px [min, max], wire_gray and background_gray_median (luma),
    roll_deg, pitch_deg, camera_pose {position_m, yaw_deg, pitch_deg,
    roll_deg, R_world_to_cam}, image_shape, clutter_conductors (list of
    {kind: neighbour|neutral|crossing, sag_m, catenary_c_m, ends_world_m,
    centreline_px}), seed.

    Deterministic for a given (spec, seed): clutter geometry, textures and
    sensor noise come from three independent streams of `seed` (the measured
    conductor does not depend on the seed at all). Raises ValueError if an
    attachment point is behind the camera or outside the image.
    """
    seed = int(seed)
    ss = np.random.SeedSequence([seed, 0x5A6])
    rng_geo, rng_tex, rng_noise = (np.random.default_rng(s) for s in ss.spawn(3))
    cam = _make_cam(spec)
    W, H = cam.width, cam.height

    # Ends in image order: end 1 = smaller x.
    e = np.array([spec.end1_m, spec.end2_m])
    ec = cam.to_cam(e)
    if np.any(ec[:, 2] <= _Z_NEAR_M):
        raise ValueError("An attachment point is behind the camera: check yaw_deg/position_m.")
    epx = cam.project_cam(ec)
    if epx[0, 0] > epx[1, 0]:
        e, epx = e[::-1].copy(), epx[::-1].copy()
    for k in range(2):
        x, y = epx[k]
        if not (0 <= x <= W - 1 and 0 <= y <= H - 1):
            raise ValueError(
                f"End {k + 1} projects outside the image at ({x:.1f}, {y:.1f}) px "
                f"(image {W} x {H}); turn the camera (yaw/pitch) or step back."
            )
    main = _spec_catenary(spec, e[0], e[1])
    runs = _centreline(cam, main, clip=True)
    s_main = np.concatenate([s for s, _ in runs])
    px_main = np.concatenate([px for _, px in runs])
    in_img = _inside(px_main, W, H)
    fully_in_frame = len(runs) == 1 and bool(in_img.all())
    s_main, px_main = s_main[in_img], px_main[in_img]
    widths = _wire_px_width(cam, main, s_main, spec.diameter_m)

    lay = _layout(spec, cam, main, rng_geo)
    img_u8, masks = _background(spec, cam, lay, rng_tex)

    # Float canvas with smooth illumination (vignetting, lighting falloff).
    canvas = np.multiply(img_u8, _illumination(rng_tex, H, W)[..., None], dtype=np.float32)
    del img_u8

    # Wire radiance: fixed, set against the median background along the main
    # wire (so it genuinely loses contrast where it crosses darker clutter).
    ci = np.clip(np.rint(px_main).astype(np.int64), [0, 0], [W - 1, H - 1])
    bg_along = canvas[ci[:, 1], ci[:, 0]]
    ref = np.median(bg_along, axis=0)
    gray_ref = float(ref @ np.array([0.114, 0.587, 0.299]))  # luma, as cv2's BGR2GRAY
    sgn = -1.0 if spec.polarity == "dark" else 1.0
    wire_gray = float(np.clip(gray_ref + sgn * spec.wire_contrast, 2.0, 253.0))
    level = np.full(3, wire_gray, np.float32)

    clutter_truth = []
    # Far wires first so nearer ones are painted over them.
    order = sorted(
        lay.wires,
        key=lambda wr: -float(np.linalg.norm(np.mean([wr.cat.end_a_m, wr.cat.end_b_m], 0) - cam.C)),
    )
    for wire in order:
        wruns = runs if wire.kind == "main" else _centreline(cam, wire.cat, clip=True)
        lvl = level + wire.haze * (ref.astype(np.float32) - level)
        occ = [masks[k] for k in wire.occluded_by if k in masks]
        for s, px in wruns:
            wpx = _wire_px_width(cam, wire.cat, s, wire.diameter_m)
            flat, cov = _wire_coverage(px, wpx, H, W)
            _composite_wire(canvas, flat, cov, lvl, occ)
        if wire.kind != "main":
            vis = [px[_inside(px, W, H)] for _, px in wruns]
            vis = [v for v in vis if len(v)]
            clutter_truth.append(
                {
                    "kind": wire.kind,
                    "sag_m": wire.cat.sag_m,
                    "catenary_c_m": wire.cat.c_m,
                    "ends_world_m": [list(wire.cat.end_a_m), list(wire.cat.end_b_m)],
                    "centreline_px": (np.concatenate(vis) if vis else np.zeros((0, 2))).tolist(),
                }
            )

    occluded = np.zeros(len(px_main), bool)
    if "front" in masks:
        occluded = masks["front"][ci[:, 1], ci[:, 0]] > 127
    del masks

    image, jpeg = _sensor(canvas, spec, rng_noise)
    del canvas

    # Truth and record.
    ranges = np.linalg.norm(e - cam.C, axis=1)
    roll, pitch = _levelling_deg(cam.R)
    s_sag = main.s_sag_m
    p_sag = main.points_m(np.array([s_sag]))[0]
    s_low = float(np.clip(main.s0_m, 0.0, main.span_m))
    camera = dict(spec.camera)
    record = {
        "image": None,
        "camera": camera,
        "ends_px": epx.tolist(),
        "ranges_m": ranges.tolist(),
        "click_sigma_px": float(spec.click_sigma_px),
        "range_sigma_m": float(spec.range_sigma_m),
        "roll_deg": roll,
        "pitch_deg": pitch,
    }
    truth = {
        "seed": seed,
        "sag_m": main.sag_m,
        "span_m": main.span_m,
        "height_difference_m": main.dh_m,
        "catenary_c_m": main.c_m,
        "sag_ratio": main.sag_m / main.span_m,
        "ends_world_m": e.tolist(),
        "ends_px": epx.tolist(),
        "ranges_m": ranges.tolist(),
        "sag_point_world_m": p_sag.tolist(),
        "sag_point_px": cam.project(p_sag[None])[0].tolist(),
        "lowest_point_height_m": float(main.points_m(np.array([s_low]))[0, 2]),
        "centreline_px": px_main.tolist(),
        "wire_fully_in_frame": fully_in_frame,
        "centreline_s_m": s_main.tolist(),
        "centreline_occluded": occluded.tolist(),
        "occluded_fraction": float(occluded.mean()),
        "wire_width_px": [float(widths.min()), float(widths.max())],
        "wire_gray": wire_gray,
        "background_gray_median": gray_ref,
        "roll_deg": roll,
        "pitch_deg": pitch,
        "camera_pose": {
            "position_m": list(spec.position_m),
            "yaw_deg": float(spec.yaw_deg),
            "pitch_deg": float(spec.pitch_deg),
            "roll_deg": float(spec.roll_deg),
            "R_world_to_cam": cam.R.tolist(),
        },
        "image_shape": list(image.shape),
        "clutter_conductors": clutter_truth,
    }
    return Scene(image=image, jpeg_bytes=jpeg, record=record, truth=truth, spec=spec, seed=seed)


def _sensor(
    canvas: np.ndarray, spec: SceneSpec, rng: np.random.Generator
) -> tuple[np.ndarray, bytes]:
    """PSF blur, sensor noise, 8-bit quantisation, JPEG round trip."""
    if not spec.color:
        canvas = cv2.cvtColor(canvas, cv2.COLOR_BGR2GRAY)
    if spec.psf_sigma_px > 0:
        canvas = cv2.GaussianBlur(canvas, (0, 0), float(spec.psf_sigma_px), dst=canvas)
    H, W = canvas.shape[:2]
    if spec.noise_std > 0:
        # Luminance noise, shared by the channels (what a phone's pipeline
        # leaves after chroma denoising); one draw per pixel keeps 25 MP fast.
        noise = rng.standard_normal((H, W), dtype=np.float32)
        noise *= np.float32(spec.noise_std)
        canvas += noise[..., None] if canvas.ndim == 3 else noise
        del noise
    np.clip(canvas, 0, 255, out=canvas)
    np.rint(canvas, out=canvas)
    img8 = canvas.astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img8, [cv2.IMWRITE_JPEG_QUALITY, int(spec.jpeg_quality)])
    if not ok:
        raise RuntimeError("OpenCV failed to encode the JPEG.")
    del img8
    jpeg = buf.tobytes()
    image = cv2.imdecode(buf, cv2.IMREAD_COLOR if spec.color else cv2.IMREAD_GRAYSCALE)
    return image, jpeg


# ============================================================================
# Files.


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def write_scene(scene: Scene, folder: str | Path, name: str, *, overwrite: bool = False) -> Path:
    """Write `<name>.jpg` (the encoded bytes, verbatim: no second compression),
    `<name>.json` (the record; its "image" is the file name, relative to the
    record's folder) and `<name>.truth.json`. Returns the record's path.

    Raises FileExistsError, naming the files, if any exists and not `overwrite`.
    """
    folder = Path(folder)
    if not name or "/" in name or "\\" in name:
        raise ValueError(f"name must be a plain file stem, got {name!r}.")
    paths = [folder / f"{name}.jpg", folder / f"{name}.json", folder / f"{name}.truth.json"]
    existing = [str(p) for p in paths if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(
            f"{', '.join(existing)} already exist(s); pass overwrite=True to replace."
        )
    folder.mkdir(parents=True, exist_ok=True)
    record = dict(scene.record, image=paths[0].name)
    paths[0].write_bytes(scene.jpeg_bytes)
    paths[1].write_text(
        json.dumps(record, indent=1, default=_json_default) + "\n", encoding="utf-8"
    )
    truth = dict(scene.truth, record=paths[1].name)
    paths[2].write_text(json.dumps(truth, default=_json_default) + "\n", encoding="utf-8")
    return paths[1]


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


# ============================================================================
# The broad synthetic set.

_PHONE_SIZES = (
    (1600, 1200),
    (2000, 1500),
    (2304, 1728),
    (2560, 1920),
    (3000, 2250),
    (3264, 2448),
    (4000, 3000),
)

_DIFFICULTY: dict[str, dict[str, Any]] = {
    # counts are inclusive ranges; probabilities in [0, 1]
    "easy": dict(
        p_lab=0.1,
        p_dist=0.0,
        oblique_deg=20,
        level=True,
        contrast=(40, 90),
        ink=8.0,
        trees=(0, 1),
        buildings=(0, 0),
        p_poles=0.5,
        neighbours=(0, 0),
        p_neutral=0.0,
        crossing=(0, 0),
        p_occluder=0.0,
        noise=(1, 2),
        psf=(0.6, 1.0),
        jpeg=(90, 95),
        p_field=0.3,
    ),
    "broad": dict(
        p_lab=0.15,
        p_dist=0.4,
        oblique_deg=55,
        level=False,
        contrast=(10, 90),
        ink=3.0,
        trees=(0, 4),
        buildings=(0, 3),
        p_poles=0.8,
        neighbours=(0, 3),
        p_neutral=0.4,
        crossing=(0, 2),
        p_occluder=0.25,
        noise=(1, 4),
        psf=(0.6, 1.5),
        jpeg=(82, 95),
        p_field=0.6,
    ),
    "hard": dict(
        p_lab=0.1,
        p_dist=0.6,
        oblique_deg=60,
        level=False,
        contrast=(6, 25),
        ink=1.5,
        trees=(2, 6),
        buildings=(1, 4),
        p_poles=0.9,
        neighbours=(2, 4),
        p_neutral=0.7,
        crossing=(1, 3),
        p_occluder=0.5,
        noise=(2, 5),
        psf=(1.0, 1.8),
        jpeg=(75, 88),
        p_field=0.8,
    ),
}


def _random_intrinsics(
    rng: np.random.Generator, p_dist: float, image_size: tuple[int, int] | None = None
) -> dict[str, Any]:
    W, H = _PHONE_SIZES[int(rng.integers(len(_PHONE_SIZES)))]
    if image_size is not None:
        # The draw above still happens, so every other property of the scene
        # is the one the default set has.
        W, H = (int(v) for v in image_size)
    hfov = math.radians(rng.uniform(55.0, 75.0))
    fx = (W / 2) / math.tan(hfov / 2)
    cam = {
        "fx": fx,
        "fy": fx * (1 + rng.normal(0, 0.002)),
        "cx": (W - 1) / 2 + rng.normal(0, 0.008 * W),
        "cy": (H - 1) / 2 + rng.normal(0, 0.008 * H),
        "width": W,
        "height": H,
        "dist": [0.0] * 5,
    }
    if rng.random() < p_dist:
        dist = [
            rng.uniform(-0.12, 0.08),
            rng.uniform(-0.05, 0.05),
            rng.normal(0, 3e-4),
            rng.normal(0, 3e-4),
            0.0,
        ]
        cand = dict(cam, dist=dist)
        if _distortion_is_monotonic(cand):
            cam = cand
    return cam


def _subtended_deg(cam_xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    va, vb = a[:2] - cam_xy, b[:2] - cam_xy
    c = np.dot(va, vb) / (np.linalg.norm(va) * np.linalg.norm(vb))
    return math.degrees(math.acos(np.clip(c, -1, 1)))


def _scene_ok(spec: SceneSpec, margin_frac: float) -> bool:
    """Both ends and the whole wire inside the frame with a margin."""
    cam = _make_cam(spec)
    e = np.array([spec.end1_m, spec.end2_m])
    if np.any(cam.to_cam(e)[:, 2] <= 1.0 * _Z_NEAR_M):
        return False
    px_e = cam.project(e)
    a, b = e if px_e[0, 0] <= px_e[1, 0] else e[::-1]
    cat = _spec_catenary(spec, a, b)
    s = np.linspace(0.0, cat.span_m, 512)
    pc = cam.to_cam(cat.points_m(s))
    if not np.all(cam.in_frustum(pc)):
        return False
    px = cam.project_cam(pc)
    m = margin_frac * cam.width
    return bool(
        np.all(
            (px[:, 0] >= m)
            & (px[:, 0] <= cam.width - 1 - m)
            & (px[:, 1] >= m)
            & (px[:, 1] <= cam.height - 1 - m)
        )
    )


def _horizon_in_view(spec: SceneSpec) -> bool:
    """True if some image border pixel looks at or below the horizon."""
    cam = _make_cam(spec)
    W, H = cam.width, cam.height
    t = np.linspace(0.0, 1.0, 33)
    border = np.concatenate(
        [
            np.stack([t * (W - 1), np.full_like(t, H - 1)], 1),
            np.stack([np.zeros_like(t), t * (H - 1)], 1),
            np.stack([np.full_like(t, W - 1), t * (H - 1)], 1),
        ]
    )
    return bool(np.min(cam.rays_world(border)[:, 2]) < math.sin(math.radians(0.5)))


def _count(rng: np.random.Generator, lo_hi: tuple[int, int]) -> int:
    return int(rng.integers(lo_hi[0], lo_hi[1] + 1))


def random_scene_spec(
    rng: np.random.Generator,
    *,
    difficulty: str = "broad",
    image_size: tuple[int, int] | None = None,
) -> SceneSpec:
    """A random, solvable scene: both ends inside the frame with margin, the
    whole wire in view (perhaps partly occluded), and enough "ink"
    (contrast x projected width) to be findable in principle.

    Spans 20-150 m (or lab scale ~1 m), sag/span 1-20 %, inclined spans,
    oblique views, cameras slightly pitched up and rolled (the record states
    it), phone sizes 1600x1200-4000x3000, some with lens distortion, faint
    sub-pixel wires and clutter. `difficulty`: "easy", "broad" or "hard".
    `image_size` (W, H) fixes the photo size (field of view and everything
    else as drawn), e.g. (4032, 3024) for a 12 MP phone.
    """
    if difficulty not in _DIFFICULTY:
        raise ValueError(f"difficulty must be one of {sorted(_DIFFICULTY)}, got {difficulty!r}.")
    p = _DIFFICULTY[difficulty]
    for _ in range(200):
        camera = _random_intrinsics(rng, p["p_dist"], image_size)
        lab = rng.random() < p["p_lab"]
        hfov = 2 * math.degrees(math.atan(camera["width"] / 2 / camera["fx"]))
        vfov = 2 * math.degrees(math.atan(camera["height"] / 2 / camera["fy"]))
        ratio = rng.uniform(0.01, 0.20)
        if lab:
            S = rng.uniform(0.8, 1.5)
            z1 = rng.uniform(0.7, 1.0)
            dz = 0.0 if rng.random() < 0.5 else S * rng.uniform(-0.2, 0.2)
            diameter = rng.uniform(0.0005, 0.002)
            cam_h = rng.uniform(0.3, 1.2)
        else:
            S = rng.uniform(20.0, 150.0)
            z1 = rng.uniform(7.0, 25.0)
            dz = 0.0 if rng.random() < 0.3 else S * rng.uniform(-0.15, 0.15)
            diameter = rng.uniform(0.006, 0.03)
            cam_h = rng.uniform(1.2, 1.8)
        theta = rng.uniform(0, 2 * np.pi)
        u = np.array([math.cos(theta), math.sin(theta), 0.0])
        a = np.array([0.0, 0.0, z1])
        b = a + S * u + np.array([0.0, 0.0, dz])
        cat = catenary_from_sag(a, b, ratio * S)
        low = float(cat.points_m(np.array([np.clip(cat.s0_m, 0, S)]))[0, 2])
        clearance = 0.2 if lab else 3.0
        if low < clearance:  # lift the span so that it clears the ground
            a[2] += clearance - low
            b[2] += clearance - low
        # Camera: at an oblique bearing from the midspan, at the distance that
        # makes the span fill a chosen fraction of the horizontal field of view.
        n = _horizontal_perp(u)
        beta = math.radians(rng.uniform(-p["oblique_deg"], p["oblique_deg"]))
        away = -(math.cos(beta) * n + math.sin(beta) * u)
        mid = 0.5 * (a + b)
        target = rng.uniform(0.35, 0.85) * hfov
        lo, hi = 0.02 * S, 50.0 * S
        for _ in range(60):
            D = math.sqrt(lo * hi)
            if _subtended_deg(mid[:2] + D * away[:2], a, b) > target:
                lo = D
            else:
                hi = D
        pos = np.array([*(mid[:2] + D * away[:2]), cam_h])
        dl, dr = (a - pos)[:2], (b - pos)[:2]
        bis = dl / np.linalg.norm(dl) + dr / np.linalg.norm(dr)
        yaw = math.degrees(math.atan2(bis[1], bis[0]))
        s = np.linspace(0, S, 64)
        pts = cat.points_m(s) + (a - np.asarray(cat.end_a_m))
        elev = np.degrees(
            np.arctan2(pts[:, 2] - cam_h, np.linalg.norm(pts[:, :2] - pos[:2], axis=1))
        )
        centre = 0.5 * (elev.max() + elev.min())
        if p["level"]:
            pitch = roll = 0.0
        else:
            pitch = 0.0 if rng.random() < 0.3 else centre + rng.normal(0, 0.12 * vfov)
            pitch = float(np.clip(pitch, 0.0, 30.0) if not lab else np.clip(pitch, -15.0, 15.0))
            roll = 0.0 if rng.random() < 0.3 else float(np.clip(rng.normal(0, 1.5), -4, 4))
        r_far = float(np.max(np.linalg.norm(pts - pos, axis=1)))
        w_min = diameter * camera["fx"] / r_far
        contrast = math.exp(rng.uniform(*np.log(p["contrast"])))
        if lab:
            polarity, background, contrast = "bright", "lab", contrast + 60.0
        else:
            polarity = "bright" if rng.random() < 0.15 else "dark"
            background = "field"
        if contrast * min(w_min, 1.0) < p["ink"]:
            continue
        spec = SceneSpec(
            camera=camera,
            position_m=tuple(pos),
            yaw_deg=yaw,
            pitch_deg=pitch,
            roll_deg=roll,
            end1_m=tuple(a),
            end2_m=tuple(b),
            sag_m=ratio * S,
            diameter_m=diameter,
            polarity=polarity,
            wire_contrast=contrast,
            background=background,
            n_trees=0 if lab else _count(rng, p["trees"]),
            n_buildings=0 if lab else _count(rng, p["buildings"]),
            poles=(not lab) and rng.random() < p["p_poles"],
            n_neighbour_phases=0 if lab else _count(rng, p["neighbours"]),
            neutral_cable=(not lab) and rng.random() < p["p_neutral"],
            n_crossing_lines=0 if lab else _count(rng, p["crossing"]),
            n_occluders=int((not lab) and rng.random() < p["p_occluder"]),
            psf_sigma_px=rng.uniform(*p["psf"]),
            noise_std=rng.uniform(*p["noise"]),
            jpeg_quality=_count(rng, p["jpeg"]),
            color=bool(rng.random() < 0.8),
            click_sigma_px=2.0,
            range_sigma_m=0.005 if lab else 0.05,
        )
        if not _scene_ok(spec, 0.03):
            continue
        if not lab and rng.random() > p["p_field"]:
            # Looking up at the line: tilt until the horizon leaves the frame
            # (if the wire still fits), leaving nothing but sky behind it.
            for extra in np.arange(0.0, 30.0, 1.0):
                up = dataclasses.replace(spec, pitch_deg=spec.pitch_deg + extra, background="sky")
                if not _horizon_in_view(up):
                    if _scene_ok(up, 0.03):
                        spec = up
                    break
        return spec
    raise RuntimeError("random_scene_spec: no solvable scene in 200 draws (this is a bug).")


def broad_set(
    n: int,
    seed: int = 0,
    *,
    difficulty: str = "broad",
    image_size: tuple[int, int] | None = None,
) -> list[SceneSpec]:
    """`n` random specs; spec i depends only on (seed, i), so a prefix of a
    longer set is the shorter set. `image_size`: see `random_scene_spec`."""
    children = np.random.SeedSequence(int(seed)).spawn(int(n))
    return [
        random_scene_spec(np.random.default_rng(c), difficulty=difficulty, image_size=image_size)
        for c in children
    ]
