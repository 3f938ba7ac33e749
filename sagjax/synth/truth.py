"""Exact truth shared by every scene family: the catenary through two points,
the camera pose and projection (OpenCV's `cv2.projectPoints`, full 5-term
distortion), frustum clipping and the dense projected centreline.

Frames: see the `sagjax.synth` package docstring.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from .spec import SceneSpec, _normalise_intrinsics

_SPACING_PX = 0.4  # centreline sample spacing; the brief asks for <= ~0.5 px
_Z_NEAR_M = 0.05  # near clipping plane of the renderer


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


@dataclass(frozen=True)
class EndZoneWire:
    """A conductor that follows `cat` except near its supports, where it runs
    above it by rise_m x sin(pi s / length) over `zone_m` = (length from end
    a, length from end b) (horizontal metres; 0: none): what a stiff wire over
    a pin insulator, a clamp or a jumper does. Quacks like a Catenary for
    projection (`span_m`, `points_m`); its sag is `cat`'s."""

    cat: Catenary
    zone_m: tuple[float, float]
    rise_m: float

    @property
    def span_m(self) -> float:
        return self.cat.span_m

    def lift_m(self, s_m: np.ndarray) -> np.ndarray:
        """Height above the catenary at horizontal positions `s_m`, metres."""
        s = np.asarray(s_m, dtype=np.float64)
        lift = np.zeros_like(s)
        for d, length in ((s, self.zone_m[0]), (self.span_m - s, self.zone_m[1])):
            if length > 0:
                inside = (d >= 0) & (d <= length)
                lift += np.where(inside, self.rise_m * np.sin(np.pi * np.clip(d / length, 0, 1)), 0)
        return lift

    def points_m(self, s_m: np.ndarray) -> np.ndarray:
        p = self.cat.points_m(s_m)
        p[:, 2] += self.lift_m(s_m)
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


def _horizontal_perp(u: np.ndarray) -> np.ndarray:
    return np.array([-u[1], u[0], 0.0])


def _chord_px(cam: _Cam, cat: Catenary) -> float:
    px = cam.project(np.array([cat.end_a_m, cat.end_b_m]))
    return float(np.linalg.norm(px[1] - px[0]))


def _inside(px: np.ndarray, W: int, H: int) -> np.ndarray:
    """Mask (n,) of pixel positions (n, 2) inside a W x H image."""
    return (px[:, 0] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] >= 0) & (px[:, 1] <= H - 1)


def _wire_px_width(cam: _Cam, cat: Catenary, s: np.ndarray, diameter_m: float) -> np.ndarray:
    # Projected width = diameter * focal / depth (the optical-axis depth; the
    # obliquity and local distortion scale are second-order here).
    z = cam.to_cam(cat.points_m(s))[:, 2]
    return diameter_m * cam.f_px / z
