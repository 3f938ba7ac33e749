"""The project's default estimator: a smoothed, differentiable fitness refined
continuously with optimistix (METHOD.md section 5).

Data flow (coarse to fine):

1. A reduced copy of the photo (at most 2000 px across, by an integer factor:
   exact block means) and its ridge map.
2. A grid over the sag/span ratio with the clicked ends fixed: the best
   candidate, and any rival local maximum that fits nearly as well (a rival
   is refined too and kept only if it converges to a different curve).
3. BFGS on the reduced map over the curve parameter k and small offsets of
   both ends (bounded by +-3 click sigmas through a tanh, and penalised by the
   click prior, so an end can slide onto the wire but not jump to another).
4. The ridge map at full resolution (2 px), only on the tiles of a narrow
   band around that curve: BFGS again. The 1.2 px map of step 5 covers the
   same tiles and is built meanwhile in a worker thread.
5. Stations along the curve on a 1.2 px ridge map: the sub-pixel ridge peak
   across the wire. A Levenberg-Marquardt polish fits the curve to these wire
   points (with the click prior); the stations then give the support (how
   much of the curve the evidence covers) and the wire-localisation residuals
   used by the uncertainty code.

The fitness is the arc-length-weighted mean of the bilinearly sampled ridge
response along the projected curve, so curves of different image lengths
compare fairly; responses are capped smoothly (`Maps.sat`) so consistent
evidence along the whole curve beats a short strong feature. It is written
once (`curve_fitness`) and used by the grid and both BFGS stages.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from . import _evidence as ev
from ._camera import Camera
from ._geometry import image_curve_px, k_from_sag_ratio, span_summary

# Scales (px) of the full-resolution ridge maps, coarse to fine. 1.2 px
# matches a sub-pixel wire blurred by a typical phone PSF (0.6-1.5 px).
FINE_SIGMAS_PX = (2.0,)  # smoothed-fitness BFGS at full resolution
STATION_SIGMA_PX = 1.2  # ridge map for the wire points and the final polish
COARSE_SIGMA_PX = 1.0  # on the reduced image
COARSE_TARGET_PX = 2000  # reduced image's longer side: faint wires survive a 2-3x reduction
# Step 1e-3 moves mid-span by < 1 reduced pixel for any curve that fits the
# reduced image; the coarse refinement then goes continuous.
GRID_RATIO = np.linspace(0.0, 0.3, 301)
# Weight of the evidence against the click prior: losing all the fitness costs
# as much as moving one end by sqrt(2 * 50) = 10 click sigmas.
EVIDENCE_WEIGHT = 50.0
END_BOUND_SIGMAS = 3.0
# BFGS stops when a step moves the curve by less than about this (px): the
# stations' least-squares polish, not BFGS, sets the final sub-pixel position.
BFGS_TOL_PX = 1e-4
RIVAL_RATIO = 0.8  # a rival local maximum above this share of the best is a doubt
STATION_SPACING_PX = 8.0
PROFILE_HALF_PX = 8.0
PROFILE_STEP_PX = 0.25
MAX_STATIONS = 512


def n_samples_for(width_px: int, height_px: int, spacing_px: float = 0.8) -> int:
    """Samples along a curve: depends on the image size only (no per-record
    recompilation); <= `spacing_px` apart for a curve as long as 1.3x the
    image's longer side (a sagging span across the whole frame is ~1.1x).
    Rounded up to a multiple of 256 (not a power of two: that would sample a
    25 MP photo up to twice as densely as asked)."""
    n = 1.3 * max(width_px, height_px, 1) / spacing_px
    return int(min(max(256 * math.ceil(n / 256), 256), 16384))


# Along-curve sample spacing of the smoothed fitness, in the map's own pixels:
# the maps vary on the scale of their smoothing (>= 1 px), so a trapezoid rule
# at ~0.75 sigma is exact to well below the evidence noise, and the BFGS
# stages cost in proportion to the sample count.
COARSE_SPACING_PX = 1.25
FINE_SPACING_PX = 1.5


# ----------------------------------------------------------------------------
# The fitness, written once.


class Maps(eqx.Module):
    """Evidence to sample: a dense reduced map or a tiled full-resolution one.

    `sat` caps the response smoothly (sat * tanh(R / sat)) before averaging, so
    that a short, very strong feature (a horizon band, a roof line the curve
    grazes) cannot outweigh a faint wire that runs the whole way: the fitness
    rewards evidence that is CONSISTENT along the curve. It is set from the
    map's own background level (`SAT_OVER_BACKGROUND` x its median).
    """

    dense: jax.Array | None
    scale: float  # full px per dense px
    index: jax.Array | None
    tiles: jax.Array | None
    sat: jax.Array

    def sample(self, pts_px):
        if self.dense is not None:
            return ev.sample_dense(self.dense, (pts_px + 0.5) / self.scale - 0.5)
        return ev.sample_tiled(self.index, self.tiles, pts_px)


SAT_OVER_BACKGROUND = 8.0


def _saturation(values: np.ndarray) -> float:
    # The median of a fixed-stride subsample (<= ~250k values): the background
    # level needs no more, and a full median of a multi-megapixel map is a
    # noticeable share of a 25 MP measurement.
    flat = np.ravel(values)
    v = flat[:: max(1, flat.size // 250_000)]
    v = v[v > 0]
    return float(SAT_OVER_BACKGROUND * max(np.median(v) if v.size else 1.0, 1e-3))


def dense_maps(response: np.ndarray, scale: float) -> Maps:
    return Maps(jnp.asarray(response), float(scale), None, None, jnp.asarray(_saturation(response)))


def tiled_maps(tm: ev.TiledMap) -> Maps:
    index, tiles = tm.arrays()
    return Maps(None, 1.0, index, tiles, jnp.asarray(_saturation(tm.tiles[1 : tm.n_used + 1])))


def curve_fitness(maps: Maps, pts_px: jax.Array) -> jax.Array:
    """Arc-length-weighted mean evidence along a polyline (N x 2, full px)."""
    vals = maps.sat * jnp.tanh(maps.sample(pts_px) / maps.sat)
    seg = jnp.linalg.norm(jnp.diff(pts_px, axis=0), axis=1)
    w = jnp.concatenate([seg[:1], seg[1:] + seg[:-1], seg[-1:]]) * 0.5
    return jnp.sum(vals * w) / jnp.maximum(jnp.sum(w), 1e-9)


_fitness_jit = jax.jit(curve_fitness)


class Span(eqx.Module):
    """Inputs that fix the curve's image apart from k: clicks, ranges, levelling."""

    ends_px: jax.Array
    ranges_m: jax.Array
    roll_deg: jax.Array
    pitch_deg: jax.Array


@partial(jax.jit, static_argnames=("model", "n"))
def span_curve(model: str, camera: Camera, span: Span, k, n: int):
    t = jnp.linspace(0.0, 1.0, n)
    return image_curve_px(
        model, camera, span.ends_px, span.ranges_m, k, t, span.roll_deg, span.pitch_deg
    )


GRID_BATCH = 64  # curves per lax.map batch in the grid


@partial(jax.jit, static_argnames=("model", "n"))
def grid_fitness(model: str, camera: Camera, span: Span, maps: Maps, k_values, n: int):
    """Fitness of each k with the ends as given (vectorised over k in batches:
    a single vmap over all ~300 curves streams ~100 MB of float64
    intermediates through memory and runs ~1.7x slower on a CPU)."""
    return jax.lax.map(
        lambda k: curve_fitness(maps, span_curve(model, camera, span, k, n)),
        k_values,
        batch_size=GRID_BATCH,
    )


# ----------------------------------------------------------------------------
# Continuous refinement.


class RefineOut(eqx.Module):
    k: jax.Array
    ends_px: jax.Array
    fitness: jax.Array
    fitness_seed: jax.Array
    steps: jax.Array
    result: optx.RESULTS


@partial(jax.jit, static_argnames=("model", "n", "max_steps"))
def refine(
    model: str,
    camera: Camera,
    span: Span,
    maps: Maps,
    k0,
    ends_clicked,
    click_sigma_px,
    k_per_px,
    sigma_px,
    n: int,
    max_steps: int = 64,
):
    """BFGS over (k, end offsets) from the seed `span.ends_px`, k0.

    Offsets are measured from the clicked ends (`ends_clicked`): the click
    prior and the tanh bound always refer to what the operator clicked.
    `k_per_px` scales the k step so one unit moves mid-span about 1 px.
    `sigma_px` is the evidence map's smoothing scale (full px): the loss is
    divided by its expected curvature, ~EVIDENCE_WEIGHT / sigma^2 per px^2, so
    that BFGS's identity initial Hessian is about right and its first steps
    neither overshoot nor crawl.
    """
    bound = END_BOUND_SIGMAS * click_sigma_px
    off0 = span.ends_px - ends_clicked
    # Inverse of the tanh bound for the seed offsets (clipped inside the bound).
    u_off0 = bound * jnp.arctanh(jnp.clip(off0 / bound, -0.999, 0.999))

    def unpack(u):
        k = jnp.maximum(k0 + u[0] * k_per_px, 0.0)
        off = bound * jnp.tanh(u[1:].reshape(2, 2) / bound)
        return k, off

    def fitness_of(u):
        k, off = unpack(u)
        s = eqx.tree_at(lambda s: s.ends_px, span, ends_clicked + off)
        return curve_fitness(maps, span_curve(model, camera, s, k, n))

    u0 = jnp.concatenate([jnp.zeros(1), u_off0.ravel()])
    J0 = fitness_of(u0)
    scale = EVIDENCE_WEIGHT / jnp.maximum(J0, 1e-6)

    norm = sigma_px**2 / EVIDENCE_WEIGHT

    def loss(u, _):
        _, off = unpack(u)
        return norm * (-scale * fitness_of(u) + 0.5 * jnp.sum((off / click_sigma_px) ** 2))

    # Parameters are in ~pixel units, so the tolerance is ~ a step in px (each
    # BFGS step costs about a millisecond of XLA overhead, whatever the sample count).
    solver = optx.BFGS(rtol=BFGS_TOL_PX, atol=BFGS_TOL_PX)
    sol = optx.minimise(loss, solver, u0, max_steps=max_steps, throw=False)
    J1 = fitness_of(sol.value)
    # Never return something worse than the seed.
    better = J1 >= J0
    u = jnp.where(better, sol.value, u0)
    k, off = unpack(u)
    return RefineOut(
        k=k,
        ends_px=ends_clicked + off,
        fitness=jnp.maximum(J1, J0),
        fitness_seed=J0,
        steps=sol.stats["num_steps"],
        result=sol.result,
    )


# ----------------------------------------------------------------------------
# Stations: the wire across the fitted curve.


@partial(jax.jit, static_argnames=("n_offsets",))
def station_profiles(maps: Maps, pts_px, normals, n_offsets: int):
    offs = jnp.linspace(-PROFILE_HALF_PX, PROFILE_HALF_PX, n_offsets)
    q = pts_px[:, None, :] + offs[None, :, None] * normals[:, None, :]
    vals = maps.sample(q.reshape(-1, 2)).reshape(q.shape[:2])
    return offs, vals


def stations_along(curve_px: np.ndarray, spacing_px: float = STATION_SPACING_PX, max_n: int = 512):
    """Evenly spaced (in image arc length) points and unit normals of a curve
    sampled uniformly in t; also each station's arc fraction and its t."""
    max_n = min(max_n, MAX_STATIONS)
    seg = np.linalg.norm(np.diff(curve_px, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    n = int(np.clip(L // spacing_px, 8, max_n))
    # Skip the last 3 % at each end: insulators and clamps live there.
    si = np.linspace(0.03 * L, 0.97 * L, n)
    x = np.interp(si, s, curve_px[:, 0])
    y = np.interp(si, s, curve_px[:, 1])
    tx = np.gradient(x)
    ty = np.gradient(y)
    nrm = np.hypot(tx, ty)
    normals = np.stack([-ty / nrm, tx / nrm], axis=1)
    t = np.interp(si, s, np.linspace(0.0, 1.0, len(curve_px)))
    return np.stack([x, y], axis=1), normals, si / L, t


N_SEGMENTS = 16


def _segment_support(offs, prof, t_frac, bg_med, bg_mad, snr_min) -> float:
    """Share of N_SEGMENTS equal parts of the curve whose MEAN cross-profile has
    a clear ridge on the curve (|offset| <= 1.5 px, its own maximum, SNR >= snr_min
    against the background scatter shrunk by sqrt(stations in the segment)).

    Averaging over a segment lets a faint but real wire count as present while a
    gap (occlusion, a curve off the wire) still shows: a single station's SNR
    would refuse faint wires the curve fit pins down perfectly.
    """
    seg = np.minimum((t_frac * N_SEGMENTS).astype(int), N_SEGMENTS - 1)
    near = np.abs(offs) <= 1.5
    good = 0
    for i in range(N_SEGMENTS):
        rows = prof[seg == i]
        if len(rows) == 0:
            continue
        mean = rows.mean(axis=0)
        peak = mean[near].max()
        snr = (peak - bg_med) / (bg_mad / np.sqrt(len(rows)))
        good += bool(snr >= snr_min and peak >= mean.max() - 1e-9)
    return good / N_SEGMENTS


@dataclass(frozen=True)
class StationReport:
    offsets_px: np.ndarray  # sub-pixel peak offset across the curve (NaN: no peak)
    supported: np.ndarray  # bool per station
    support_fraction: float
    residual_rms_px: float  # RMS offset of supported stations
    peak_snr_median: float
    points_px: np.ndarray
    normals: np.ndarray
    t_frac: np.ndarray  # arc-length fraction along the image curve
    t_curve: np.ndarray  # curve parameter t of each station


def analyse_stations(maps: Maps, curve_px: np.ndarray, snr_min: float = 5.0) -> StationReport:
    pts, normals, tf, t_curve = stations_along(curve_px)
    n_off = int(round(2 * PROFILE_HALF_PX / PROFILE_STEP_PX)) + 1
    # Pad to a fixed count so jit traces once per process, not per record.
    m = len(pts)
    pad = MAX_STATIONS - m
    offs, prof = station_profiles(
        maps,
        jnp.asarray(np.pad(pts, ((0, pad), (0, 0)), mode="edge")),
        jnp.asarray(np.pad(normals, ((0, pad), (0, 0)), mode="edge")),
        n_off,
    )
    offs, prof = np.asarray(offs), np.asarray(prof)[:m]
    far = np.abs(offs) >= 4.0
    bg = prof[:, far]
    bg_med = float(np.median(bg))
    bg_mad = float(np.median(np.abs(bg - bg_med))) * 1.4826 + 1e-6
    near = np.abs(offs) <= 2.0
    sub = np.where(near[None, :], prof, -np.inf)
    j = np.argmax(sub, axis=1)
    peak = prof[np.arange(len(j)), j]
    # Parabolic sub-pixel interpolation of the peak.
    jl, jr = np.clip(j - 1, 0, len(offs) - 1), np.clip(j + 1, 0, len(offs) - 1)
    yl, yr = prof[np.arange(len(j)), jl], prof[np.arange(len(j)), jr]
    den = yl - 2 * peak + yr
    safe = np.abs(den) > 1e-12
    frac = np.where(safe, 0.5 * (yl - yr) / np.where(safe, den, 1.0), 0.0)
    off = offs[j] + np.clip(frac, -0.5, 0.5) * PROFILE_STEP_PX
    snr = (peak - bg_med) / bg_mad
    # A station supports the curve where a clear ridge peaks near it that is
    # also the strongest thing in its own profile (else clutter beside it).
    local_max = peak >= np.max(prof, axis=1) - 1e-9
    supported = (snr >= snr_min) & local_max & (np.abs(off) <= 1.5)
    off = np.where(supported, off, np.nan)
    rms = float(np.sqrt(np.nanmean(off**2))) if supported.any() else float("nan")
    return StationReport(
        offsets_px=off,
        supported=supported,
        support_fraction=_segment_support(offs, prof, tf, bg_med, bg_mad, snr_min),
        residual_rms_px=rms,
        peak_snr_median=float(np.median(snr)),
        points_px=pts,
        normals=normals,
        t_frac=tf,
        t_curve=t_curve,
    )


def wire_points(stations: StationReport, max_n: int = MAX_STATIONS):
    """Padded (t, wire px, normals, weights) of the supported stations."""
    ok = stations.supported & np.isfinite(stations.offsets_px)
    pts = stations.points_px[ok] + stations.offsets_px[ok, None] * stations.normals[ok]
    t = stations.t_curve[ok]
    m = len(t)
    pad = max_n - m
    w = np.concatenate([np.ones(m), np.zeros(pad)])
    t = np.concatenate([t, np.full(pad, 0.5)])
    pts = np.concatenate([pts, np.zeros((pad, 2))])
    nrm = np.concatenate([stations.normals[ok], np.tile([[0.0, 1.0]], (pad, 1))])
    return t, pts, nrm, w


@partial(jax.jit, static_argnames=("model",))
def polish(
    model: str,
    camera: Camera,
    span: Span,
    k0,
    ends_clicked,
    click_sigma_px,
    t_wire,
    wire_px,
    normals,
    weights,
    wire_sigma_px,
):
    """Levenberg-Marquardt on the wire points (distance along the normal) and
    the click prior: the sub-pixel finish after the smoothed-fitness BFGS."""

    def resid(z, _):
        ends = z[1:].reshape(2, 2)
        p = image_curve_px(
            model, camera, ends, span.ranges_m, z[0], t_wire, span.roll_deg, span.pitch_deg
        )
        rw = weights * jnp.sum((wire_px - p) * normals, axis=1) / wire_sigma_px
        rc = (ends - ends_clicked).ravel() / click_sigma_px
        return jnp.concatenate([rw, rc])

    z0 = jnp.concatenate([jnp.atleast_1d(k0), span.ends_px.ravel()])
    sol = optx.least_squares(
        resid, optx.LevenbergMarquardt(rtol=1e-9, atol=1e-9), z0, max_steps=50, throw=False
    )
    r = resid(sol.value, None)
    return sol.value[0], sol.value[1:].reshape(2, 2), r, sol.stats["num_steps"], sol.result


# ----------------------------------------------------------------------------
# The whole coarse-to-fine fit.


@dataclass(frozen=True)
class RefineFit:
    model: str
    k: float
    ends_px: np.ndarray
    curve_px: np.ndarray
    fitness: float
    fitness_seed: float
    grid_ratio: np.ndarray
    grid_fitness: np.ndarray
    grid_best: int
    rival_share: float  # best rival local max / best (0 if none)
    iterations: list[int]
    solver_results: list[str]
    stations: StationReport
    summary: dict[str, float]
    evidence_px: int
    timings_s: dict[str, float]
    fine_maps: Maps
    polish: dict


def coarse_factor(width_px: int, height_px: int) -> int:
    """Reduction of the coarse image: the smallest integer that brings the
    longer side to <= COARSE_TARGET_PX (3 for a 25 MP or a 12 MP phone photo)."""
    return max(1, int(math.ceil(max(width_px, height_px) / COARSE_TARGET_PX)))


def _reduce(gray: np.ndarray) -> tuple[np.ndarray, float]:
    """The coarse image (float32) and its factor f: the f x f block means, pixel
    i covering full pixels [i f, (i + 1) f), i.e. centre (i + 0.5) f - 0.5, as
    `Maps.sample` assumes.

    The photo is first cropped to a multiple of f (the floor(W / f) pixels kept
    either way): only then is OpenCV's INTER_AREA an exact block mean on its
    fast integer-scale path. Uncropped, an odd width makes the scale slightly
    non-integer, so the grid drifts by up to a pixel across the image and the
    resize is 2-25x slower. A power-of-two f is done by repeated 2 x 2
    halvings, the fastest path; a uint8 photo stays uint8 (a quarter of the
    memory traffic) except in the last halving, done in float32, so the small
    copy carries at most the roundings of the halvings before it (other f:
    one rounding, <= 0.5 gray).
    """
    H, W = gray.shape
    f = coarse_factor(W, H)
    small = gray[: H // f * f, : W // f * f]
    if f & (f - 1) == 0:
        halvings = int(math.log2(f))
        for i in range(halvings):
            h, w = small.shape
            if i == halvings - 1:
                small = small.astype(np.float32)
            small = cv2.resize(small, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    else:
        small = cv2.resize(small, (W // f, H // f), interpolation=cv2.INTER_AREA)
    return np.asarray(small, np.float32), float(f)


def _rival_peak(grid_ratio, J, best, min_sep_ratio) -> tuple[int, float]:
    """Index and share (J / J[best]) of the highest local maximum of J farther
    than `min_sep_ratio` from the best; (-1, 0.0) if none."""
    if J[best] <= 0:
        return -1, 0.0
    interior = (J[1:-1] >= J[:-2]) & (J[1:-1] >= J[2:])
    peaks = np.flatnonzero(interior) + 1
    if J[0] > J[1]:
        peaks = np.append(peaks, 0)
    if J[-1] > J[-2]:
        peaks = np.append(peaks, len(J) - 1)
    far = peaks[np.abs(grid_ratio[peaks] - grid_ratio[best]) > min_sep_ratio]
    if len(far) == 0:
        return -1, 0.0
    j = int(far[np.argmax(J[far])])
    return j, float(J[j] / J[best])


def fit_refine(
    gray: np.ndarray,
    camera: Camera,
    ends_px: np.ndarray,
    ranges_m: np.ndarray,
    *,
    model: str = "catenary",
    click_sigma_px: float = 2.0,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    grid_ratio: np.ndarray | None = None,
) -> RefineFit:
    """Coarse-to-fine fit (module docstring). Call inside `jax.enable_x64(True)`."""
    tick = time.perf_counter()
    timings: dict[str, float] = {}
    H, W = gray.shape
    n = n_samples_for(W, H)
    span = Span(
        jnp.asarray(ends_px, jnp.float64),
        jnp.asarray(ranges_m, jnp.float64),
        jnp.asarray(roll_deg, jnp.float64),
        jnp.asarray(pitch_deg, jnp.float64),
    )
    ends_clicked = span.ends_px
    sigma = jnp.asarray(click_sigma_px, jnp.float64)
    summ = span_summary(
        model, camera, span.ends_px, span.ranges_m, 0.0, span.roll_deg, span.pitch_deg
    )
    q = float(summ["height_difference_m"] / summ["span_m"])

    # 1-2. reduced map and grid.
    small, f = _reduce(gray)
    coarse = dense_maps(ev.ridge_response(small, COARSE_SIGMA_PX), f)
    timings["coarse_evidence"] = time.perf_counter() - tick
    ratios = GRID_RATIO if grid_ratio is None else np.asarray(grid_ratio)
    k_grid = k_from_sag_ratio(model, ratios, q)
    chord_px = float(np.linalg.norm(ends_px[1] - ends_px[0]))
    k_per_px = 8.0 / max(chord_px, 1.0)
    # The reduced map needs only ~1 sample per reduced pixel.
    n_coarse = n_samples_for(int(W / f), int(H / f), COARSE_SPACING_PX)
    J = np.asarray(grid_fitness(model, camera, span, coarse, jnp.asarray(k_grid), n_coarse))
    best = int(np.argmax(J))
    # Rivals must differ by more than ~3 reduced pixels at mid-span.
    rival_idx, rival = _rival_peak(ratios, J, best, 3.0 * f / max(chord_px, 1.0))
    timings["grid"] = time.perf_counter() - tick - sum(timings.values())

    iters, codes = [], []

    def run(maps, span_seed, k_seed, n_pts, sigma_map_px):
        out = refine(
            model,
            camera,
            span_seed,
            maps,
            k_seed,
            ends_clicked,
            sigma,
            k_per_px,
            jnp.asarray(sigma_map_px, jnp.float64),
            n_pts,
        )
        iters.append(int(out.steps))
        codes.append(_result_name(out.result))
        return out

    # 3. refine on the reduced map.
    out = run(coarse, span, jnp.asarray(k_grid[best]), n_coarse, COARSE_SIGMA_PX * f)
    fitness_seed_coarse = float(out.fitness_seed)
    if rival >= RIVAL_RATIO:
        # A strong second peak of the grid. With ends clicked a few px off, the
        # grid often has two peaks that fit either half of the same wire:
        # refine the rival too, and keep it as a rival only if it converges to
        # a different curve (> 2 reduced px RMS away).
        alt = run(coarse, span, jnp.asarray(k_grid[rival_idx]), n_coarse, COARSE_SIGMA_PX * f)
        a_span = eqx.tree_at(lambda s: s.ends_px, span, alt.ends_px)
        b_span = eqx.tree_at(lambda s: s.ends_px, span, out.ends_px)
        ca = np.asarray(span_curve(model, camera, a_span, alt.k, n_coarse))
        cb = np.asarray(span_curve(model, camera, b_span, out.k, n_coarse))
        apart_px = float(np.sqrt(np.mean(np.sum((ca - cb) ** 2, axis=1))))
        if apart_px <= 2.0 * f:
            rival = 0.0
        else:
            if float(alt.fitness) > float(out.fitness):
                out, alt = alt, out
            rival = float(alt.fitness) / max(float(out.fitness), 1e-12)
    timings["coarse_refine"] = time.perf_counter() - tick - sum(timings.values())

    # 4. full-resolution band: BFGS on the 2 px map. The 1.2 px map for the
    # stations covers the same tiles, so it is built meanwhile in a thread
    # (OpenCV and XLA both release the GIL).
    seed_span = eqx.tree_at(lambda s: s.ends_px, span, out.ends_px)
    seed_curve = np.asarray(span_curve(model, camera, seed_span, out.k, n))
    band = 2.0 * f + 10.0
    keys = ev.tiles_near_points(seed_curve, band, (H, W))
    ny, nx = -(-H // ev.TILE_PX), -(-W // ev.TILE_PX)
    min_slots = 4 * (nx + ny)

    def band_map(s_px):
        t0 = time.perf_counter()
        tm = ev.build_tiled_map(
            gray,
            keys,
            partial(ev.ridge_response, sigma_px=s_px),
            ev.ridge_margin_px(s_px),
            min_slots=min_slots,
        )
        return tm, time.perf_counter() - t0

    with ThreadPoolExecutor(max_workers=1) as pool:
        station_job = pool.submit(band_map, STATION_SIGMA_PX)
        n_fine = n_samples_for(W, H, FINE_SPACING_PX)
        for s_px in FINE_SIGMAS_PX:
            tm, timings[f"fine_evidence_{s_px:g}px"] = band_map(s_px)
            t0 = time.perf_counter()
            out = run(tiled_maps(tm), seed_span, out.k, n_fine, s_px)
            seed_span = eqx.tree_at(lambda s: s.ends_px, span, out.ends_px)
            timings[f"fine_refine_{s_px:g}px"] = time.perf_counter() - t0

        # 5. wire points on the finest map, then the least-squares polish
        # (twice: the second pass drops stations beyond 3 robust sigmas).
        t0 = time.perf_counter()
        tm, spent = station_job.result()
    fine = tiled_maps(tm)
    timings[f"fine_evidence_{STATION_SIGMA_PX:g}px (waited)"] = time.perf_counter() - t0
    timings[f"fine_evidence_{STATION_SIGMA_PX:g}px (thread)"] = spent
    t0 = time.perf_counter()
    k_fit, ends_fit = out.k, out.ends_px
    curve = np.asarray(span_curve(model, camera, seed_span, k_fit, n))
    J_before_polish = float(_fitness_jit(fine, jnp.asarray(curve)))
    stations = analyse_stations(fine, curve)
    polish_info = {"applied": False}
    if stations.supported.sum() >= 10:
        tw, wp, nr, w = wire_points(stations)
        sig = max(float(stations.residual_rms_px), 0.05)
        k_p, e_p = k_fit, ends_fit
        for _ in range(2):
            k_p, e_p, r, steps, res = polish(
                model,
                camera,
                eqx.tree_at(lambda s: s.ends_px, span, e_p),
                k_p,
                ends_clicked,
                sigma,
                jnp.asarray(tw),
                jnp.asarray(wp),
                jnp.asarray(nr),
                jnp.asarray(w),
                jnp.asarray(sig),
            )
            rw = np.asarray(r)[: len(w)] * sig
            used = w > 0
            mad = 1.4826 * np.median(np.abs(rw[used])) + 1e-3
            w = np.where(np.abs(rw) <= 3.0 * mad, w, 0.0)
            sig = max(float(np.sqrt(np.sum(w * rw**2) / max(w.sum() - 5, 1))), 0.05)
        iters.append(int(steps))
        codes.append(_result_name(res))
        p_span = eqx.tree_at(lambda s: s.ends_px, span, e_p)
        p_curve = np.asarray(span_curve(model, camera, p_span, k_p, n))
        J_p = float(_fitness_jit(fine, jnp.asarray(p_curve)))
        bound_ok = bool(
            np.all(
                np.abs(np.asarray(e_p) - np.asarray(ends_clicked))
                <= END_BOUND_SIGMAS * click_sigma_px
            )
        )
        # Keep the polish unless it clearly loses evidence or leaves the click bound.
        if J_p >= 0.98 * J_before_polish and bound_ok and float(k_p) >= 0:
            k_fit, ends_fit, curve, seed_span = k_p, e_p, p_curve, p_span
            stations = analyse_stations(fine, curve)
            polish_info = {"applied": True}
        polish_info |= {
            "fitness_before": J_before_polish,
            "fitness_after": J_p,
            "wire_points": int(w.sum()),
            "wire_sigma_px": sig,
        }
    timings["polish"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # "Before" = the grid's best curve through the clicked ends, on the same map
    # as "after", so the two numbers compare.
    grid_seed = span_curve(model, camera, span, jnp.asarray(k_grid[best]), n)
    J_seed_fine = float(_fitness_jit(fine, grid_seed))
    J_final = float(_fitness_jit(fine, jnp.asarray(curve)))
    summary = {
        k: float(v)
        for k, v in span_summary(
            model, camera, seed_span.ends_px, span.ranges_m, k_fit, span.roll_deg, span.pitch_deg
        ).items()
    }
    timings["stations"] = time.perf_counter() - t0
    return RefineFit(
        model=model,
        k=float(k_fit),
        ends_px=np.asarray(ends_fit),
        curve_px=curve,
        fitness=J_final,
        fitness_seed=float(J_seed_fine),
        grid_ratio=ratios,
        grid_fitness=J,
        grid_best=best,
        rival_share=rival,
        iterations=iters,
        solver_results=codes,
        stations=stations,
        summary=summary | {"coarse_fitness_seed": fitness_seed_coarse, "reduction": f},
        polish=polish_info,
        evidence_px=tm.covered_px,
        timings_s=timings,
        fine_maps=fine,
    )


def _result_name(result: optx.RESULTS) -> str:
    for name in ("successful", "nonlinear_max_steps_reached", "nonlinear_divergence"):
        if result == getattr(optx.RESULTS, name, None):
            return name
    return "other"
