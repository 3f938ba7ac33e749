"""Span geometry: 3D ends, the vertical wire plane, the curve models, the sag,
and the image of a candidate curve (paper's closed form and general projection).

Frames:
- camera frame (`_cam`): OpenCV, X right, Y down, Z forward, metres.
- level frame (`_lev`): the camera frame rotated so that gravity is exactly +Y.
  For a perfectly levelled tripod (roll = pitch = 0) it equals the camera frame.
- span coordinates: t in [0, 1] runs along the horizontal chord from end 1 to
  end 2; heights are measured up (-Y_lev) from end 1.

Curve parameter: `k = S / c` (dimensionless), S the horizontal span and c the
catenary parameter H/w. Both models use the same k, so grid, refinement and
projection share one code path; sag/S = k/8 for the parabola and
(1/k)(cosh(k/2) - 1) for the level catenary. The user-facing grid is in
sag/span ratio, converted to k by `k_from_sag_ratio`.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _aot
from ._camera import Camera, backproject_cam, project_cam

Model = Literal["parabola", "catenary"]
MODELS: tuple[str, ...] = ("catenary", "parabola")

_K_MIN = 1e-8  # below this a curve is a straight chord to float64 precision


# ----------------------------------------------------------------------------
# Levelling: camera frame -> gravity-aligned level frame.


def level_rotation(roll_deg: Float[Array, ""], pitch_deg: Float[Array, ""]) -> Float[Array, "3 3"]:
    """Rotation R with P_lev = R @ P_cam.

    `roll_deg` turns about the optical axis (positive: gravity appears rotated
    from the image's down axis towards +x); `pitch_deg` turns about the camera X
    axis (positive: camera looks up). Both are 0 for a levelled tripod, which
    is what the paper assumes; the uncertainty budget treats them as inputs.
    """
    r = jnp.deg2rad(roll_deg)
    p = jnp.deg2rad(pitch_deg)
    cr, sr, cp, sp = jnp.cos(r), jnp.sin(r), jnp.cos(p), jnp.sin(p)
    one, zero = jnp.ones_like(r), jnp.zeros_like(r)
    Rz = jnp.array([[cr, -sr, zero], [sr, cr, zero], [zero, zero, one]])
    Rx = jnp.array([[one, zero, zero], [zero, cp, -sp], [zero, sp, cp]])
    return Rx @ Rz


# ----------------------------------------------------------------------------
# Curve models in span coordinates. z(t) = (height(t) - height(0)) / S, with
# q = dh / S the chord slope. Both pass through (0, 0) and (1, q).


def _safe_k(k):
    return jnp.maximum(k, _K_MIN)


def height_ratio(model: Model, t: Float[Array, n], q, k) -> Float[Array, n]:
    """Height above end 1 in units of the horizontal span S, at fractions t."""
    if model == "parabola":
        # z = q t - (k/2) t (1 - t): sag below the chord k/8 at mid-span (eq. 10-13).
        return q * t - 0.5 * k * t * (1.0 - t)
    if model == "catenary":
        # z(t) = (1/k)[cosh(k(t - t0)) - cosh(k t0)], with the vertex t0 fixed by
        # z(1) = q. Written as a product of sinh terms so it stays exact as
        # k -> 0 (no cosh - cosh cancellation): z = (2/k) sinh(k(t-1)/2 + beta) sinh(k t/2).
        ks = _safe_k(k)
        beta = jnp.arcsinh(q * ks / (2.0 * jnp.sinh(0.5 * ks)))
        z = (2.0 / ks) * jnp.sinh(0.5 * ks * (t - 1.0) + beta) * jnp.sinh(0.5 * ks * t)
        return jnp.where(k > 0, z, q * t)  # k <= 0: the straight chord
    raise ValueError(f"unknown model {model!r}; choose one of {MODELS}")


def sag_ratio(model: Model, q, k):
    """Sag / S: the largest vertical distance between curve and chord (METHOD.md s.1)."""
    if model == "parabola":
        return k / 8.0  # eq. 12-13: a (y2 - y1)^2 / 4 with a = k / (2 S)
    if model == "catenary":
        ks = _safe_k(k)
        beta = jnp.arcsinh(q * ks / (2.0 * jnp.sinh(0.5 * ks)))
        # The largest drop is where the slope equals the chord's: sinh(k(t - t0)) = q.
        t_star = 0.5 + (jnp.arcsinh(q) - beta) / ks
        return jnp.where(k > 0, q * t_star - height_ratio("catenary", t_star, q, k), 0.0)
    raise ValueError(f"unknown model {model!r}; choose one of {MODELS}")


@jax.jit
def _catenary_ratio_and_slope(k, q):
    return jax.vmap(jax.value_and_grad(lambda kk: sag_ratio("catenary", q, kk)))(k)


@_aot.jit
def _catenary_k_newton(ratio, q):
    """Newton on sag_ratio(k) = ratio from k = 8 ratio (the parabola's), all
    ratios at once, until every step is < 1e-13 (at most 30 steps): one XLA
    call instead of a host round trip per step."""

    def step_of(k):
        val, der = _catenary_ratio_and_slope(k, q)
        return (val - ratio) / jnp.maximum(der, 1e-12)

    def body(state):
        i, k, _ = state
        step = step_of(k)
        return i + 1, jnp.maximum(k - step, 0.0), jnp.max(jnp.abs(step))

    def cond(state):
        i, _, last = state
        return (i < 30) & (last >= 1e-13)

    _, k, _ = jax.lax.while_loop(cond, body, (0, 8.0 * ratio, jnp.asarray(jnp.inf, ratio.dtype)))
    return k


def k_from_sag_ratio(model: Model, ratio: np.ndarray, q: float) -> np.ndarray:
    """Invert `sag_ratio` for a grid of ratios (monotonic, Newton)."""
    ratio = np.asarray(ratio, dtype=np.float64)
    if model == "parabola":
        return 8.0 * ratio
    return np.asarray(_catenary_k_newton(_aot.to_device(ratio), q), np.float64)


# ----------------------------------------------------------------------------
# 3D span from the clicks and the ranges.


def ends_cam(camera: Camera, ends_px: Float[Array, "2 2"], ranges_m: Float[Array, 2]):
    """The two attachment points in the camera frame (eq. 2-6)."""
    return backproject_cam(camera, ends_px, ranges_m)


def span_frame(P_lev: Float[Array, "2 3"]):
    """Horizontal chord vector, span S (m), height difference dh (m, end 2 above end 1)."""
    d = P_lev[1] - P_lev[0]
    d_h = d.at[1].set(0.0)
    S = jnp.linalg.norm(d_h)
    dh = -d[1]
    return d_h, S, dh


def curve_points_lev(
    model: Model, P_lev: Float[Array, "2 3"], k, t: Float[Array, n]
) -> Float[Array, "n 3"]:
    """Points of the curve (level frame, metres) at span fractions t."""
    d_h, S, dh = span_frame(P_lev)
    z = height_ratio(model, t, dh / S, k)
    up = jnp.array([0.0, -1.0, 0.0])
    return P_lev[0] + t[:, None] * d_h + (S * z)[:, None] * up


def sag_m(model: Model, P_lev: Float[Array, "2 3"], k):
    """Sag in metres of the curve with parameter k between the 3D ends."""
    _, S, dh = span_frame(P_lev)
    return S * sag_ratio(model, dh / S, k)


def image_curve_px(
    model: Model,
    camera: Camera,
    ends_px: Float[Array, "2 2"],
    ranges_m: Float[Array, 2],
    k,
    t: Float[Array, n],
    roll_deg=0.0,
    pitch_deg=0.0,
) -> Float[Array, "n 2"]:
    """General projection: sample the 3D curve at t and project through the full
    camera model (distortion included). Valid for any view, steep or not."""
    R = level_rotation(jnp.asarray(roll_deg), jnp.asarray(pitch_deg))
    P_lev = ends_cam(camera, ends_px, ranges_m) @ R.T
    pts_cam = curve_points_lev(model, P_lev, k, t) @ R
    return project_cam(camera, pts_cam)


@_aot.jit(static_argnames=("model",))
def span_summary(
    model: Model,
    camera: Camera,
    ends_px,
    ranges_m,
    k,
    roll_deg=0.0,
    pitch_deg=0.0,
) -> dict[str, Float[Array, ""]]:
    """Sag and span quantities (metres) of one candidate, in the level frame."""
    R = level_rotation(jnp.asarray(roll_deg), jnp.asarray(pitch_deg))
    P_lev = ends_cam(camera, ends_px, ranges_m) @ R.T
    _, S, dh = span_frame(P_lev)
    return {
        "sag_m": S * sag_ratio(model, dh / S, k),
        "span_m": S,
        "height_difference_m": dh,
        "chord_m": jnp.linalg.norm(P_lev[1] - P_lev[0]),
    }


# ----------------------------------------------------------------------------
# The paper's closed-form image curve (METHOD.md step 4, eq. 14-15 corrected).


def paper_plane_and_chord(camera: Camera, ends_px, ranges_m):
    """Paper-frame quantities of the ends (x up, y left, z forward; eq. 8-9).

    Returns (x, y, z) of both ends and the plane z = m y + z0.
    """
    P = ends_cam(camera, ends_px, ranges_m)
    x, y, z = -P[:, 1], -P[:, 0], P[:, 2]
    m = (z[1] - z[0]) / (y[1] - y[0])
    z0 = z[0] - m * y[0]
    return x, y, z, m, z0


def paper_parabola_coeffs(x, y, a):
    """b, c of x = a y^2 + b y + c through both ends (eq. 10-11)."""
    b = (x[1] - x[0] - a * (y[1] ** 2 - y[0] ** 2)) / (y[1] - y[0])
    c = x[0] - a * y[0] ** 2 - b * y[0]
    return b, c


def paper_image_rows(camera: Camera, ends_px, ranges_m, a, cols_px):
    """Row u = g_a(v) of the candidate parabola at image columns v (eq. 14).

    Pinhole only (the paper has no distortion): alpha = fy, beta = fx,
    u0 = cy, v0 = cx. `a` is the paper's curvature in 1/metre of y.
    """
    x, y, z, m, z0 = paper_plane_and_chord(camera, ends_px, ranges_m)
    b, c = paper_parabola_coeffs(x, y, a)
    alpha, beta = camera.fy_px, camera.fx_px
    vp = (camera.cx_px - cols_px) / beta
    return (
        camera.cy_px
        + alpha * a * z0 * vp**2 / (m * vp - 1.0)
        - alpha * b * vp
        + alpha * c * (m * vp - 1.0) / z0
    )


def paper_sag_m(camera: Camera, ends_px, ranges_m, a):
    """Sag of the paper's parabola: (k1 - b)^2/(4a) + k0 - c = a (y2 - y1)^2 / 4 (eq. 12-13)."""
    _, y, _, _, _ = paper_plane_and_chord(camera, ends_px, ranges_m)
    return a * (y[1] - y[0]) ** 2 / 4.0


def paper_a_from_k(camera: Camera, ends_px, ranges_m, k):
    """The paper's a (1/m) of the parabola with our k: both give the same curve."""
    _, y, _, _, _ = paper_plane_and_chord(camera, ends_px, ranges_m)
    _, S, _ = span_frame(ends_cam(camera, ends_px, ranges_m))
    return k * S / (2.0 * (y[1] - y[0]) ** 2)
