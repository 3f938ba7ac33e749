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
4. The ridge maps at full resolution (2 px, and 1.2 px for the stations,
   built meanwhile in a worker thread), only on the tiles of a band around
   the seed curve wide enough for its neighbours: BFGS again on the 2 px map.
5. Hypotheses: besides that seed (and a distinct coarse rival), every local
   maximum of the fitness on the 1.2 px map when curves through the ends are
   swept over +-12 px (at least 4 reduced px) at mid-span: the other phases,
   the neutral, an edge, a blend between two wires. Each is refined by BFGS
   on the 1.2 px map and polished on its own wire points (step 6).
6. Stations along each curve: the sub-pixel ridge peak across the wire. A
   Levenberg-Marquardt polish fits the curve to these wire points (with the
   click prior); the stations then give, per segment of the curve, whether
   it lies on a ridge, beside one, or over none (occlusion), and the
   wire-localisation residuals used by the uncertainty code.
7. The conductor choice (`_conductor.choose`): the clicks decide between the
   curves that lie on a wire along their length; the winner must win
   clearly, and its own checks are in units of the wire's line-spread std
   measured in the photo (`wire_profile`).
8. A second pass, only where the first found no curve on a wire along its
   length (`no_evidence` "no_wire" or `partial_evidence`): the grid's best
   by the line strength ACROSS each curve's own normal, median over the
   curve's parts (`OrientedMaps`, `oriented_curve_fitness`), is one more
   start, and steps 4-7 run again with it beside the first pass's starts.
   Texture of every orientation (cloud, foliage) and a skyline a deep curve
   touches lead the isotropic mean off a faint wire; they do not lead this
   ranking. The answer then says so (`diagnostics["first_pass"]`).
9. A fallback, only where the passes before still found no such curve: each
   grid's (isotropic, oriented) next local maxima are more starts beside all
   the earlier ones, and steps 4-7 run again. Its answer is taken only when
   it is ok on a curve no earlier pass had; otherwise the earlier refusal
   stands unchanged (`diagnostics["grid_fallback"]` says when it answered).

The fitness is the arc-length-weighted mean of the bilinearly sampled ridge
response along the projected curve, so curves of different image lengths
compare fairly; responses are capped smoothly (`Maps.sat`) so consistent
evidence along the whole curve beats a short strong feature. It is written
once (`curve_fitness`) and used by the grid and both BFGS stages.
"""

from __future__ import annotations

import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _aot
from . import _evidence as ev
from . import _lineprofile as lp
from . import _result as R
from ._camera import Camera
from ._conductor import (
    MERGE_DELTA_CHI2,
    MERGE_MIN_SHARE,
    MIN_SUPPORT,
    WIRE_POINT_WINDOW_PX,
    Hypothesis,
    apart_from_all,
    beside_within_noise,
    choose,
    close_line_offsets,
    curves_apart_px,
    distinct,
    line_width_m,
    paired_segments,
    surroundings,
)
from ._geometry import image_curve_px, k_from_sag_ratio, sag_ratio, span_summary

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
STATION_SPACING_PX = 8.0
PROFILE_HALF_PX = 8.0
PROFILE_STEP_PX = 0.25
N_PROFILE_OFFSETS = int(round(2 * PROFILE_HALF_PX / PROFILE_STEP_PX)) + 1
MAX_STATIONS = 512
# The segment statistic (`_segments`, `segment_snr`) averages stations this
# far apart: the station map's ridge (sigma 1.2 px) decorrelates along the
# wire within ~2-3 px, so the 8 px wire-point stations use about a third of a
# faint wire's evidence. On family 1 seed 0 the true wire's median segment SNR
# was 0.55x its matched-filter SNR (`synth.support`) at 8 px, 0.82x at 2 px.
SEGMENT_SPACING_PX = 2.0


def n_samples_for(width_px: int, height_px: int, spacing_px: float = 0.8) -> int:
    """Samples along a curve: depends on the image size only (no per-record
    recompilation); <= `spacing_px` apart for a curve as long as 1.3x the
    image's longer side (a sagging span across the whole frame is ~1.1x).
    Rounded up to a multiple of 256 (not a power of two: that would sample a
    25 MP photo up to twice as densely as asked)."""
    n = 1.3 * max(width_px, height_px, 1) / spacing_px
    return int(min(max(256 * math.ceil(n / 256), 256), 16384))


def padded_count(n: int) -> int:
    """Room for `n` curve samples in jitted code: the next 2^j or 1.5 x 2^j
    (at least 64). Counts that depend on the photo's size (`n_samples_for`,
    multiples of 256) then share a few compiled computations: 3072, 4096,
    6144, 8192 and 12288 hold every 2-25 MP photo's full-resolution count,
    at most 1.5x the samples computed (the padding repeats t = 1, see
    `Samples`)."""
    n = max(int(n), 64)
    p = 1 << (n - 1).bit_length()  # the power of two >= n
    return 3 * p // 4 if 3 * p // 4 >= n else p


class Samples(eqx.Module):
    """`n` samples evenly spaced in t, t = i / (n - 1) as `jnp.linspace(0, 1, n)`,
    stored in `size` >= n slots (`padded_count`); the last size - n repeat t = 1,
    so they are copies of the curve's end point: zero-length segments that
    `curve_fitness` gives no weight. `n` is data and `size` static, so all
    counts of one size share a compiled computation."""

    n: jax.Array  # int scalar
    size: int = eqx.field(static=True)

    def t(self) -> jax.Array:
        i = jnp.arange(self.size, dtype=jnp.result_type(float))
        return jnp.minimum(i / (self.n - 1).astype(i.dtype), 1.0)


def curve_samples(n: int) -> Samples:
    return Samples(_aot.to_device(np.int32(n)), padded_count(n))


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

    dense: jax.Array | None  # zero-padded to DENSE_MIN_PX (`dense_maps`)
    scale: float  # full px per dense px
    index: jax.Array | None
    tiles: jax.Array | None
    sat: jax.Array
    dense_shape_px: jax.Array | None = None  # (h, w) of `dense` before the padding

    def sample(self, pts_px):
        if self.dense is not None:
            pts = (pts_px + 0.5) / self.scale - 0.5
            return ev.sample_dense(self.dense, pts, self.dense_shape_px)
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


# The reduced map on the device: 2048 x 2048 float32 (16 MB) holds every
# reduced photo (longer side <= COARSE_TARGET_PX), so all photos share one shape.
DENSE_MIN_PX = 2048


def dense_maps(response: np.ndarray, scale: float) -> Maps:
    h, w = response.shape
    shape = (ev.bucket_px(h, DENSE_MIN_PX), ev.bucket_px(w, DENSE_MIN_PX))
    return Maps(
        _aot.to_device(ev.pad_to(np.asarray(response, np.float32), shape)),
        float(scale),
        None,
        None,
        _aot.to_device(_saturation(response)),
        _aot.to_device(np.array([h, w], np.int32)),
    )


def tiled_maps(tm: ev.TiledMap) -> Maps:
    index, tiles = tm.arrays()
    return Maps(None, 1.0, index, tiles, _aot.to_device(_saturation(tm.tiles[1 : tm.n_used + 1])))


def curve_fitness(maps: Maps, pts_px: jax.Array) -> jax.Array:
    """Arc-length-weighted mean evidence along a polyline (N x 2, full px).
    Repeated points (a `Samples` padding) weigh nothing."""
    vals = maps.sat * jnp.tanh(maps.sample(pts_px) / maps.sat)
    d2 = jnp.sum(jnp.diff(pts_px, axis=0) ** 2, axis=1)
    # The length, with a zero (not NaN) gradient at a zero-length segment.
    seg = jnp.where(d2 > 0, jnp.sqrt(jnp.where(d2 > 0, d2, 1.0)), 0.0)
    w = jnp.concatenate([seg[:1], seg[1:] + seg[:-1], seg[-1:]]) * 0.5
    return jnp.sum(vals * w) / jnp.maximum(jnp.sum(w), 1e-9)


_fitness_jit = _aot.jit(curve_fitness)


def fitness_of_curve(maps: Maps, curve_px: np.ndarray) -> float:
    """`curve_fitness` of a curve of any length, padded (its end point repeated)
    to `padded_count` points so that lengths share a compiled computation."""
    curve = np.asarray(curve_px, np.float64)
    pad = padded_count(len(curve)) - len(curve)
    return float(_fitness_jit(maps, _aot.to_device(np.pad(curve, ((0, pad), (0, 0)), mode="edge"))))


class OrientedMaps(eqx.Module):
    """The reduced photo's line derivatives (`_evidence.line_derivatives`),
    each zero-padded like a dense `Maps`: the line strength across a given
    normal, for the coarse grid.

    The grid ranks whole curves through the clicked ends, and the isotropic
    ridge map answers to texture of every orientation: behind a long span a
    cumulus or a hazy sky offers ridges everywhere, and a deep curve through
    them collected more than a faint wire along its own curve (family 2
    seed 30 #5, #12, #77: the grid's best at sag ratios 0.24-0.30 for wires
    at 0.02-0.07, curves 300-380 px off; every hypothesis was then swept
    near the cloud). Only lines that run along the curve count here; the
    grid's best by this measure is one more start (`_Seed.oriented`) in a
    second pass after a refusal for want of a wire, beside the isotropic
    seed and rival, not a replacement (variant O, which replaced them, lost
    the rivals behind some refusals, and O2, which added it in every scene,
    made a new wrong answer: benchmarks/results/experiments/
    oriented_grid_session16.md, second_pass_session18.md)."""

    hxx: Maps
    hxy: Maps
    hyy: Maps
    penalty: Maps
    sat: jax.Array

    def strength(self, pts_px, normals):
        nx, ny = normals[:, 0], normals[:, 1]
        across = (
            nx * nx * self.hxx.sample(pts_px)
            + 2.0 * nx * ny * self.hxy.sample(pts_px)
            + ny * ny * self.hyy.sample(pts_px)
        )
        return jnp.maximum(jnp.abs(across) - self.penalty.sample(pts_px), 0.0)


def oriented_maps(small: np.ndarray, scale: float, sigma_px: float, sat: float) -> OrientedMaps:
    """`OrientedMaps` of the reduced photo `small` (`scale` full px per px),
    saturated like the isotropic map (`sat`: its `Maps.sat`)."""
    hxx, hxy, hyy, pen = (dense_maps(d, scale) for d in ev.line_derivatives(small, sigma_px))
    return OrientedMaps(hxx, hxy, hyy, pen, _aot.to_device(np.float32(sat)))


def oriented_curve_fitness(om: OrientedMaps, pts_px: jax.Array) -> jax.Array:
    """The line strength across the curve's own normal (central differences
    of the polyline), saturated as `curve_fitness` is: its median over
    `N_SEGMENTS` equal parts of the curve of each part's mean (a repeated
    padding point weighs nothing). The median, not the mean: a wire answers
    along its whole length, while a curve that touches a skyline or a field
    edge over a few parts collects that edge's strength in the mean (family
    2 seed 37 #10: the mean, on this map too, preferred a deep curve tangent
    to the horizon, ratio 0.22, to the faint wire at 0.05)."""
    tangent = jnp.gradient(pts_px, axis=0)
    norm = jnp.sqrt(jnp.maximum(jnp.sum(tangent**2, axis=1, keepdims=True), 1e-18))
    tangent = tangent / norm
    normals = jnp.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    vals = om.sat * jnp.tanh(om.strength(pts_px, normals) / om.sat)
    d2 = jnp.sum(jnp.diff(pts_px, axis=0) ** 2, axis=1)
    seg = jnp.where(d2 > 0, jnp.sqrt(jnp.where(d2 > 0, d2, 1.0)), 0.0)
    w = jnp.concatenate([seg[:1], seg[1:] + seg[:-1], seg[-1:]]) * 0.5
    along = (jnp.cumsum(w) - 0.5 * w) / jnp.maximum(jnp.sum(w), 1e-9)
    part = jnp.clip((along * N_SEGMENTS).astype(jnp.int32), 0, N_SEGMENTS - 1)
    sums = jax.ops.segment_sum(vals * w, part, num_segments=N_SEGMENTS)
    weights = jax.ops.segment_sum(w, part, num_segments=N_SEGMENTS)
    return jnp.median(sums / jnp.maximum(weights, 1e-9))


class Span(eqx.Module):
    """Inputs that fix the curve's image apart from k: clicks, ranges, levelling."""

    ends_px: jax.Array
    ranges_m: jax.Array
    roll_deg: jax.Array
    pitch_deg: jax.Array


@_aot.jit(static_argnames=("model",))
def span_curve(model: str, camera: Camera, span: Span, k, samples: Samples):
    """The image curve (samples.size x 2 px; rows from samples.n on repeat the end)."""
    return image_curve_px(
        model, camera, span.ends_px, span.ranges_m, k, samples.t(), span.roll_deg, span.pitch_deg
    )


GRID_BATCH = 64  # curves per lax.map batch in the grid


@_aot.jit(static_argnames=("model",))
def grid_fitness(model: str, camera: Camera, span: Span, maps: Maps, k_values, samples: Samples):
    """Fitness of each k with the ends as given (vectorised over k in batches:
    a single vmap over all ~300 curves streams ~100 MB of float64
    intermediates through memory and runs ~1.7x slower on a CPU)."""
    return jax.lax.map(
        lambda k: curve_fitness(maps, span_curve(model, camera, span, k, samples)),
        k_values,
        batch_size=GRID_BATCH,
    )


@_aot.jit(static_argnames=("model",))
def oriented_grid_fitness(
    model: str, camera: Camera, span: Span, om: OrientedMaps, k_values, samples: Samples
):
    """`grid_fitness` on `OrientedMaps`: the coarse grid's ranking."""
    return jax.lax.map(
        lambda k: oriented_curve_fitness(om, span_curve(model, camera, span, k, samples)),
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
    result: jax.Array  # the solver's outcome, an index into RESULT_NAMES


# `refine` returns these: tell `jax.export` how to name them.
_aot.register_constant_node(RefineOut(*(np.zeros(()),) * 6), "sagjax.RefineOut")

# Solver outcomes leave the jitted code as int32 codes, not as optimistix's
# RESULTS: a loaded computation whose output held that type would need
# optimistix (and lineax) imported to rebuild it, ~0.2 s of a cold command
# line that otherwise never runs a solver's Python. Optimistix is imported
# where a solver is traced.
RESULT_NAMES = ("successful", "nonlinear_max_steps_reached", "nonlinear_divergence", "other")


def result_code(result):
    """The index in RESULT_NAMES of an optimistix result (inside a trace)."""
    import optimistix as optx

    code = jnp.int32(len(RESULT_NAMES) - 1)
    for i in reversed(range(len(RESULT_NAMES) - 1)):
        item = getattr(optx.RESULTS, RESULT_NAMES[i], None)
        if item is not None:
            code = jnp.where(result == item, jnp.int32(i), code)
    return code


@_aot.jit(static_argnames=("model", "max_steps"))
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
    samples: Samples,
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
        return curve_fitness(maps, span_curve(model, camera, s, k, samples))

    u0 = jnp.concatenate([jnp.zeros(1), u_off0.ravel()])
    J0 = fitness_of(u0)
    scale = EVIDENCE_WEIGHT / jnp.maximum(J0, 1e-6)

    norm = sigma_px**2 / EVIDENCE_WEIGHT

    def loss(u, _):
        _, off = unpack(u)
        return norm * (-scale * fitness_of(u) + 0.5 * jnp.sum((off / click_sigma_px) ** 2))

    import optimistix as optx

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
        result=result_code(sol.result),
    )


# ----------------------------------------------------------------------------
# Stations: the wire across the fitted curve.


@_aot.jit(static_argnames=("n_offsets",))
def station_profiles(maps: Maps, pts_px, normals, n_offsets: int):
    offs = jnp.linspace(-PROFILE_HALF_PX, PROFILE_HALF_PX, n_offsets)
    q = pts_px[:, None, :] + offs[None, :, None] * normals[:, None, :]
    vals = maps.sample(q.reshape(-1, 2)).reshape(q.shape[:2])
    return offs, vals


def stations_along(
    curve_px: np.ndarray, spacing_px: float = STATION_SPACING_PX, max_n: int | None = MAX_STATIONS
):
    """Evenly spaced (in image arc length) points and unit normals of a curve
    sampled uniformly in t; also each station's arc fraction and its t.
    At most `max_n` stations (None: as many as the spacing gives)."""
    seg = np.linalg.norm(np.diff(curve_px, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    n = int(max(L // spacing_px, 8)) if max_n is None else int(np.clip(L // spacing_px, 8, max_n))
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
# Segment states (`StationReport.segments`).
SEG_NONE, SEG_ON, SEG_BESIDE = 0, 1, -1
# Thresholds in units of the wire's line-spread std in the photo
# (`wire_profile`: blur, wire width and defocus together), so that they mean
# the same at 2 and at 25 megapixels.
ON_TOL_WIDTHS = 1.0  # a segment's ridge peak this close to the curve: the curve is on it
BESIDE_REACH_WIDTHS = 4.0  # a ridge this close but not on the curve: the curve is beside a wire
# A segment's mean ridge must stand this far above the same statistic far
# from the curve (robust sigmas) to count as a wire. 3.0 found ~2 % more
# right answers on family 1 seed 0, but noise-only curves then reached 25 %
# support on a blank 640 x 480 photo (the best of ~7 hypotheses): 3.5 keeps
# them under 7 %.
SEGMENT_SNR_MIN = 3.5
DEFAULT_WIDTH_PX = 1.0  # LSF std when too few wire points to measure it


def _local_maxima(v: np.ndarray) -> np.ndarray:
    """Indices of interior local maxima (plateaus count once, at their left end)."""
    i = np.flatnonzero((v[1:-1] > v[:-2]) & (v[1:-1] >= v[2:])) + 1
    return i


def _half_widths(offs: np.ndarray, mean: np.ndarray, i: int, bg: float):
    """(left, right) distances (px) from the peak at i to where the profile
    falls to half its height above bg (linear interpolation); None if a flank
    never falls that far within the profile."""
    half = bg + 0.5 * (mean[i] - bg)
    if mean[i] <= bg:
        return None
    hw = []
    for step in (-1, 1):
        j = i
        while 0 <= j + step < len(mean) and mean[j + step] > half:
            j += step
        if not 0 <= j + step < len(mean):
            return None
        a, b = mean[j], mean[j + step]
        x = offs[j] + (offs[j + step] - offs[j]) * (a - half) / max(a - b, 1e-12)
        hw.append(abs(x - offs[i]))
    return hw[0], hw[1]


def segment_of(t_frac: np.ndarray) -> np.ndarray:
    """Segment index (0..N_SEGMENTS - 1) of each station's arc fraction."""
    return np.minimum((np.asarray(t_frac) * N_SEGMENTS).astype(int), N_SEGMENTS - 1)


def _segment_means(prof: np.ndarray, t_frac: np.ndarray) -> np.ndarray:
    """(N_SEGMENTS, n_offsets) mean cross-profile of each segment (NaN rows
    where a segment has no station)."""
    seg = segment_of(t_frac)
    return np.stack(
        [
            prof[seg == i].mean(axis=0) if np.any(seg == i) else np.full(prof.shape[1], np.nan)
            for i in range(N_SEGMENTS)
        ]
    )


def _segment_null(offs: np.ndarray, means: np.ndarray) -> tuple[float, float]:
    """(median, robust sigma) of the segment means far (>= 4 px) from the curve."""
    far = means[:, np.abs(offs) >= 4.0]
    far = far[np.isfinite(far)]
    bg = float(np.median(far))
    return bg, float(1.4826 * np.median(np.abs(far - bg))) + 1e-6


def _segments(offs, prof, t_frac, snr_min, width_px):
    """Per segment of N_SEGMENTS equal parts of the curve: state (on / beside /
    none) and the offset of its ridge (px).

    Each segment's MEAN cross-profile is used, so a faint but real wire counts
    as present, while a curve that runs beside a wire (a ridge clearly there,
    but off the curve by more than ON_TOL_WIDTHS) or a gap (occlusion: no
    ridge at all) still shows. "Clearly there" is judged against the same
    segment means far from the curve (|offset| >= 4 px): their robust spread
    is the null distribution of exactly this statistic, correlations along
    the curve included (a per-station scatter shrunk by sqrt(stations) lets a
    curve fitted to noise find "ridges"). Merging segments to find fainter
    wires was tried and rejected: a curve fitted to noise collects a bias
    that does not average down, so a blank photo then showed a "wire" along a
    quarter of its span. `width_px`: the wire's LSF std (px)."""
    means = _segment_means(prof, t_frac)
    bg, scale = _segment_null(offs, means)
    tol, reach = ON_TOL_WIDTHS * width_px, BESIDE_REACH_WIDTHS * width_px
    state = np.zeros(N_SEGMENTS, int)
    peak_off = np.full(N_SEGMENTS, np.nan)
    for i, m in enumerate(means):
        if not np.all(np.isfinite(m)):
            continue
        pk = _local_maxima(m)
        pk = pk[((m[pk] - bg) / scale >= snr_min) & (np.abs(offs[pk]) <= reach)]
        if len(pk) == 0:
            continue
        on = pk[np.abs(offs[pk]) <= tol]
        if len(on):
            state[i], peak_off[i] = SEG_ON, offs[on[np.argmax(m[on])]]
        else:
            state[i], peak_off[i] = SEG_BESIDE, offs[pk[np.argmax(m[pk])]]
    return state, peak_off


# The support fraction is averaged over this many partitions of the curve,
# each shifted by 1 / SUPPORT_PHASES of a segment (`support_share`).
SUPPORT_PHASES = 4


def support_share(offs, prof, t_frac, snr_min, width_px) -> float:
    """Share of the curve (0-1) that runs on a ridge: the share of segment
    stations in segments ON (`_segments`), averaged over SUPPORT_PHASES
    partitions shifted by a fraction of a segment.

    Why not one partition: its boundaries move with the curve's ends, so a
    segment that an occlusion cuts in two counts as wholly seen or not at
    all depending on where the crew clicked; 1 px at the ends moved a wire
    seen along 10 of 16 segments to 9 (re-click family 2 seed 7, #22: SNR
    50-100 on the wire, the curve itself moved < 0.02 px). Averaged over
    shifted partitions, the share follows where the wire ends, not where a
    boundary falls. Each segment counts by its station count, so the short
    end segments of a shifted partition weigh what they cover."""
    shares = []
    for phase in np.arange(SUPPORT_PHASES) / SUPPORT_PHASES:
        tf = t_frac + phase / N_SEGMENTS
        state, _ = _segments(offs, prof, tf, snr_min, width_px)
        n = np.bincount(segment_of(tf), minlength=N_SEGMENTS)
        shares.append(float(np.sum(n * (state == SEG_ON)) / max(np.sum(n), 1)))
    return float(np.mean(shares))


@dataclass(frozen=True)
class StationReport:
    offsets_px: np.ndarray  # sub-pixel peak offset across the curve (NaN: no peak)
    supported: np.ndarray  # bool per station
    support_fraction: float  # share of the curve on a ridge (`support_share`)
    residual_rms_px: float  # RMS offset of supported stations
    detected: np.ndarray  # bool per station: supported and its peak beats `station_threshold`
    excess_scatter_px: float  # its part beyond the stations' noise (`excess_scatter`; diagnostic)
    peak_snr_median: float
    points_px: np.ndarray
    normals: np.ndarray
    t_frac: np.ndarray  # arc-length fraction along the image curve
    t_curve: np.ndarray  # curve parameter t of each station
    segments: np.ndarray  # SEG_ON / SEG_BESIDE / SEG_NONE per segment
    segment_offset_px: np.ndarray  # offset of each segment's ridge (NaN: none)
    lsf_std_px: float  # the wire's line-spread std in the photo: the thresholds' unit

    @property
    def detected_rms_px(self) -> float:
        """RMS offset of the `detected` stations, the scatter check's (NaN: none)."""
        off = self.offsets_px[self.detected]
        return float(np.sqrt(np.mean(off**2))) if len(off) else float("nan")


# The profiles are sampled from the evidence map by bilinear interpolation,
# which is piecewise linear between pixel centres: its maximum always falls
# ON a pixel row or column, and a parabola through samples 0.25 px apart
# around it finds that node, not the ridge ("pixel locking": wire points on
# a near-horizontal wire came out on integer rows, errors up to 0.5 px that
# the polish then fits; a 40 m span seen at 570 px read 7 % too much sag).
# The parabola is therefore put through samples one pixel apart, i.e.
# through the map's own grid values where the normal is axis-aligned: the
# classic 3-point estimate, unbiased to a few hundredths of a px for a
# ridge of the map's width (std >= 1 px).
SUBPIXEL_SPAN_PX = 1.0
# The scatter check's wire points (`StationReport.detected`): a
# station whose ridge peak near the curve (a window 4 px wide) beats this
# share of the maxima of windows as wide far from the curve
# (`station_threshold`): 0.9, a 10 % false-alarm rate per station on the
# background alone. Stated, not tuned.
STATION_NULL_QUANTILE = 0.9


def subpixel_peak(prof: np.ndarray, j: np.ndarray, span_samples: float) -> np.ndarray:
    """Offset of each row's peak from its sample j, in units of the span:
    the vertex of the parabola through the samples j - span, j, j + span,
    clipped to +-1 span (a vertex further out means no clear peak at j)."""
    h = int(round(span_samples))
    rows = np.arange(len(j))
    y0 = prof[rows, j]
    yl = prof[rows, np.clip(j - h, 0, prof.shape[1] - 1)]
    yr = prof[rows, np.clip(j + h, 0, prof.shape[1] - 1)]
    den = yl - 2 * y0 + yr
    safe = den < -1e-12  # a maximum: the parabola opens downwards
    frac = np.where(safe, 0.5 * (yl - yr) / np.where(safe, den, -1.0), 0.0)
    return np.clip(frac, -1.0, 1.0)


def profiles_at(maps: Maps, pts: np.ndarray, normals: np.ndarray, n_offsets: int):
    """(offsets (n_offsets,), profiles (len(pts), n_offsets)) of `maps` across
    each station, as NumPy. The stations go to the jitted sampler in chunks
    padded to MAX_STATIONS so that it traces once per process, not per curve
    length."""
    chunks, offs = [], None
    for a in range(0, max(len(pts), 1), MAX_STATIONS):
        p, n = pts[a : a + MAX_STATIONS], normals[a : a + MAX_STATIONS]
        pad = MAX_STATIONS - len(p)
        offs, prof = station_profiles(
            maps,
            _aot.to_device(np.pad(p, ((0, pad), (0, 0)), mode="edge")),
            _aot.to_device(np.pad(n, ((0, pad), (0, 0)), mode="edge")),
            n_offsets,
        )
        chunks.append(np.asarray(prof)[: len(p)])
    return np.asarray(offs), np.concatenate(chunks)


def segment_stations(curve_px: np.ndarray, image_shape=None):
    """(points, normals, arc fractions) of the segment statistic's stations,
    SEGMENT_SPACING_PX apart; with `image_shape` (H, W), those within
    PROFILE_HALF_PX of its border dropped."""
    pts, normals, tf, _ = stations_along(curve_px, SEGMENT_SPACING_PX, None)
    if image_shape is None:
        return pts, normals, tf
    H, W = image_shape
    m = PROFILE_HALF_PX
    inside = (
        (pts[:, 0] >= m) & (pts[:, 1] >= m) & (pts[:, 0] <= W - 1 - m) & (pts[:, 1] <= H - 1 - m)
    )
    return pts[inside], normals[inside], tf[inside]


def _locate(loc: Maps, pts, normals, offs, prof, j) -> np.ndarray:
    """Sub-pixel ridge centre per station on the smooth map: its maximum
    within SUBPIXEL_SPAN_PX of the detected peak j, then the 3-point
    parabola one pixel wide."""
    m = len(pts)
    _, lprof = profiles_at(loc, pts, normals, len(offs))
    h = int(round(SUBPIXEL_SPAN_PX / PROFILE_STEP_PX))
    idx = np.clip(j[:, None] + np.arange(-h, h + 1)[None, :], 0, len(offs) - 1)
    jj = idx[np.arange(m), np.argmax(np.take_along_axis(lprof, idx, axis=1), axis=1)]
    return offs[jj] + subpixel_peak(lprof, jj, h) * SUBPIXEL_SPAN_PX


def excess_scatter(offsets_px: np.ndarray) -> float:
    """RMS of the wire points about the curve beyond their own noise (px):
    sqrt(max(mean(o^2) - var_noise, 0)), var_noise = mean((o[i+1] - o[i])^2) / 2
    over consecutive wire points (NaN offsets: no wire point). Stations
    STATION_SPACING_PX apart on a ridge map of sigma STATION_SIGMA_PX have
    independent noise, while a neighbour pulling the points, a curve partly
    on another wire or an end zone moves them smoothly along the span and
    cancels in the differences. A diagnostic, not the scatter check: points
    that switch between two merged wires from one station to the next read
    as noise here (`_conductor.MAX_SCATTER_WIDTHS`). NaN with fewer than 4
    points or 3 differences."""
    o = np.asarray(offsets_px, np.float64)
    d = np.diff(o)
    d = d[np.isfinite(d)]
    v = o[np.isfinite(o)]
    if len(v) < 4 or len(d) < 3:
        return float("nan")
    return float(np.sqrt(max(np.mean(v**2) - 0.5 * np.mean(d**2), 0.0)))


def station_threshold(offs: np.ndarray, prof: np.ndarray) -> float:
    """The ridge value a station's peak near the curve (|offset| <= 2 px)
    must exceed to count in the scatter check: the `STATION_NULL_QUANTILE`
    quantile, over the stations, of the maximum in a window as wide far from
    the curve (offsets 4-8 px), on the side where it is lower (a neighbour
    wire runs along one side, not both).

    The null of a window's maximum, not of single samples, because the peak
    is a maximum over its window too. Not the wire points' own test (a
    robust sigma of the far samples): on a smooth sky the edge-penalised map
    clips most of them to exactly 0, that sigma is ~0 and any positive peak
    passes, so on a faint wire the points include noise peaks spread over
    the +-1.5 px a point may lie off the curve, and their RMS reads as a
    misfit. That test stays for the points themselves (polish, line-spread
    width, budget): with this one there, the measured width moved and a
    blend's merge test no longer fired (family 1 seed 0, #97)."""
    side = [prof[:, (offs >= 4.0) & (offs <= 8.0)], prof[:, (offs <= -4.0) & (offs >= -8.0)]]
    return float(min(np.quantile(np.max(v, axis=1), STATION_NULL_QUANTILE) for v in side))


def analyse_stations(
    maps: Maps,
    curve_px: np.ndarray,
    snr_min: float = 5.0,
    width_px: float = DEFAULT_WIDTH_PX,
    loc: Maps | None = None,
) -> StationReport:
    """Wire evidence at stations along a curve: which stations see a ridge
    (on `maps`, the edge-penalised line strength) and where its centre is,
    to sub-pixel, on `loc` (the smooth line strength; `maps` if None)."""
    pts, normals, tf, t_curve = stations_along(curve_px)
    offs, prof = profiles_at(maps, pts, normals, N_PROFILE_OFFSETS)
    far = np.abs(offs) >= 4.0
    bg = prof[:, far]
    bg_med = float(np.median(bg))
    bg_mad = float(np.median(np.abs(bg - bg_med))) * 1.4826 + 1e-6
    near = np.abs(offs) <= 2.0
    sub = np.where(near[None, :], prof, -np.inf)
    j = np.argmax(sub, axis=1)
    peak = prof[np.arange(len(j)), j]
    rows = np.arange(len(j))
    jl, jr = np.clip(j - 1, 0, len(offs) - 1), np.clip(j + 1, 0, len(offs) - 1)
    yl, yr = prof[rows, jl], prof[rows, jr]
    off = (
        _locate(loc, pts, normals, offs, prof, j)
        if loc is not None
        else (
            offs[j] + subpixel_peak(prof, j, SUBPIXEL_SPAN_PX / PROFILE_STEP_PX) * SUBPIXEL_SPAN_PX
        )
    )
    snr = (peak - bg_med) / bg_mad
    # A station supports the curve where a clear ridge peaks near it: a true
    # local maximum (inside the +-2 px window, not its rim, which would be
    # the flank of something beside). A stronger line a few px away does not
    # veto it: which of two parallel ridges is the wire is decided between
    # hypotheses (`_conductor.choose`), not per station.
    inner = (peak >= yl) & (peak >= yr) & (np.abs(offs[j]) < 2.0 - 1e-9)
    supported = (snr >= snr_min) & inner & (np.abs(off) <= WIRE_POINT_WINDOW_PX)
    off = np.where(supported, off, np.nan)
    rms = float(np.sqrt(np.nanmean(off**2))) if supported.any() else float("nan")
    detected = supported & (peak > station_threshold(offs, prof))
    seg_pts, seg_normals, seg_tf = segment_stations(curve_px)
    _, seg_prof = profiles_at(maps, seg_pts, seg_normals, N_PROFILE_OFFSETS)
    state, seg_off = _segments(offs, seg_prof, seg_tf, SEGMENT_SNR_MIN, width_px)
    return StationReport(
        offsets_px=off,
        supported=supported,
        support_fraction=support_share(offs, seg_prof, seg_tf, SEGMENT_SNR_MIN, width_px),
        residual_rms_px=rms,
        detected=detected,
        excess_scatter_px=excess_scatter(off),
        peak_snr_median=float(np.median(snr)),
        points_px=pts,
        normals=normals,
        t_frac=tf,
        t_curve=t_curve,
        segments=state,
        segment_offset_px=seg_off,
        lsf_std_px=float(width_px),
    )


class WireProfile(NamedTuple):
    """The wire's mean cross-profile in the photo (`wire_profile`)."""

    std_px: float  # line-spread std: blur, wire width and defocus together
    asymmetry: float  # |w_left - w_right| / (w_left + w_right) of its half-widths
    contrast_gray: float  # centre minus far median: < 0 dark wire, > 0 bright


NO_PROFILE = WireProfile(float("nan"), float("nan"), float("nan"))


def wire_profile(gray: np.ndarray, stations: StationReport) -> WireProfile:
    """(std, asymmetry, contrast) of the wire's line-spread function in the
    photo itself: the mean gray-level profile across the supported stations,
    each centred on its sub-pixel peak. The std (px) comes from the
    half-width at half depth (robust to a neighbour beyond ~2 std): blur,
    wire width and defocus together, the unit of the refusal thresholds. The
    asymmetry is |w_left - w_right| / (w_left + w_right) of the two
    half-widths: ~0 for a lone wire, large where another conductor merges
    with it on one side at the blur scale (the peak then sits between two
    wires, or on the flank of the pair). The contrast (gray levels) is the
    profile's centre minus its median beyond 4.5 px: negative for a dark
    wire on sky, positive for a bright one (the ridge map sees both). NaNs
    with fewer than 10 wire points."""
    ok = stations.supported & np.isfinite(stations.offsets_px)
    if ok.sum() < 10:
        return NO_PROFILE
    u = np.arange(-6.0, 6.0 + 1e-9, 0.25)
    centre = stations.points_px[ok] + stations.offsets_px[ok, None] * stations.normals[ok]
    q = centre[:, None, :] + u[None, :, None] * stations.normals[ok][:, None, :]
    mx, my = q[..., 0].astype(np.float32), q[..., 1].astype(np.float32)
    img = np.ascontiguousarray(gray, np.float32)
    prof = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).mean(axis=0)
    base = float(np.median(prof[np.abs(u) >= 4.5]))
    i0 = int(np.argmin(np.abs(u)))
    dip = prof - base
    contrast = float(dip[i0])
    if dip[i0] < 0:  # dark wire: measure the depth
        dip = -dip
    i = i0 + int(np.argmax(dip[i0 - 2 : i0 + 3])) - 2
    hw = _half_widths(u, dip, i, 0.0)
    if hw is None:
        return NO_PROFILE._replace(contrast_gray=contrast)
    left, right = hw
    return WireProfile(
        float((left + right) / 2 / 1.1774),
        float(abs(left - right) / max(left + right, 1e-9)),
        contrast,
    )


def thresholds_unit_px(profiles: list[WireProfile], by_polarity: bool = True) -> float:
    """The line-spread std (px) the checks are measured in, from the
    `wire_profile`s of the on-wire hypotheses: the narrowest, among those of
    the polarity (dark or bright) of the one with the largest |contrast| if
    `by_polarity`, clipped to 0.5-8 px; DEFAULT_WIDTH_PX where none was
    measured. (A profile with a width always has a contrast.)"""
    good = [pr for pr in map(WireProfile._make, profiles) if np.isfinite(pr.std_px)]
    if not good:
        return DEFAULT_WIDTH_PX
    if by_polarity:
        sign = np.sign(max(good, key=lambda pr: abs(pr.contrast_gray)).contrast_gray)
        good = [pr for pr in good if np.sign(pr.contrast_gray) == sign]
    return float(np.clip(min(pr.std_px for pr in good), 0.5, 8.0))


def segment_snr(maps: Maps, curve_px: np.ndarray, reach_px: float, image_shape=None) -> np.ndarray:
    """Per segment, the highest ridge of its mean cross-profile within
    `reach_px` of the curve, in robust sigmas of the same segment means far
    (>= 4 px) from the curve: the statistic `_segments` thresholds with
    SEGMENT_SNR_MIN. Stations outside `image_shape` (H, W) are dropped; NaN
    for a segment without stations."""
    pts, normals, tf = segment_stations(curve_px, image_shape)
    if len(pts) < N_SEGMENTS:
        return np.full(N_SEGMENTS, np.nan)
    offs, prof = profiles_at(maps, pts, normals, N_PROFILE_OFFSETS)
    means = _segment_means(prof, tf)
    bg, scale = _segment_null(offs, means)
    near = means[:, np.abs(offs) <= reach_px]
    out = np.full(N_SEGMENTS, np.nan)
    ok = np.all(np.isfinite(near), axis=1)
    out[ok] = (near[ok].max(axis=1) - bg) / scale
    return out


def offset_curve(curve_px: np.ndarray, offset_px: float) -> np.ndarray:
    """The curve moved `offset_px` along its normals (a parallel curve)."""
    c = np.asarray(curve_px, np.float64)
    d = np.gradient(c, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return c + offset_px * np.stack([-d[:, 1], d[:, 0]], axis=1)


# Parallel curves on which the background's own "wire evidence" is measured:
# 3, 5 and 7 profile half-lengths to either side, beyond the reach of a
# curve's own profile and of the conductors merged with it.
CLUTTER_OFFSETS_PX = tuple(s * m * PROFILE_HALF_PX for m in (3, 5, 7) for s in (-1, 1))


def clutter_snr(p_gray: np.ndarray, curve_px: np.ndarray, reach_px: float) -> np.ndarray:
    """(len(CLUTTER_OFFSETS_PX), N_SEGMENTS) `segment_snr` on the parallel
    curves, on a station-scale ridge map of their own band: what the
    background alone offers a curve there (sky texture, foliage, roofs)."""
    H, W = p_gray.shape
    curves = [offset_curve(curve_px, d) for d in CLUTTER_OFFSETS_PX]
    keys = ev.tiles_near_points(np.concatenate(curves), PROFILE_HALF_PX + 2.0, (H, W))
    ny, nx = -(-H // ev.TILE_PX), -(-W // ev.TILE_PX)
    tm = ev.build_tiled_map(
        p_gray,
        keys,
        partial(ev.ridge_response, sigma_px=STATION_SIGMA_PX),
        ev.ridge_margin_px(STATION_SIGMA_PX),
        min_slots=4 * (nx + ny),
    )
    maps = tiled_maps(tm)
    return np.stack([segment_snr(maps, c, reach_px, (H, W)) for c in curves])


MERGE_STEP_PX = 0.5  # gray profile samples across the curve: two per pixel
MERGE_HALF_WIDTHS = 6.0  # profile half-length in line-spread widths (at least 4 px)


def segment_gray_profiles(gray: np.ndarray, stations: StationReport):
    """Mean gray-level profile across the curve per segment (offset 0 = the
    curve itself, not the ridge peak: the question is what lies under the
    curve) and the noise std of each mean, from the scatter of the segment's
    stations about it (background changes along the segment count as
    noise, which only makes the merge test more cautious).

    Returns (offsets_px (n,), profiles (N_SEGMENTS, n), noise_gray
    (N_SEGMENTS,)); a segment without stations has NaN rows."""
    w = stations.lsf_std_px
    half = max(4.0, MERGE_HALF_WIDTHS * w)
    u = np.arange(-half, half + 1e-9, MERGE_STEP_PX)
    q = stations.points_px[:, None, :] + u[None, :, None] * stations.normals[:, None, :]
    img = np.ascontiguousarray(gray, np.float32)
    prof = cv2.remap(
        img,
        q[..., 0].astype(np.float32),
        q[..., 1].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)
    seg = segment_of(stations.t_frac)
    means = np.full((N_SEGMENTS, len(u)), np.nan)
    noise = np.full(N_SEGMENTS, np.nan)
    for i in range(N_SEGMENTS):
        rows = prof[seg == i]
        if len(rows) < 3:
            continue
        means[i] = rows.mean(axis=0)
        # Per offset, the std of the mean; the median over offsets is robust
        # to the few where an edge crosses the segment.
        noise[i] = float(np.median(rows.std(axis=0, ddof=1))) / np.sqrt(len(rows))
    return u, means, noise


def wire_points(stations: StationReport, max_n: int = MAX_STATIONS):
    """Padded (t, wire px, normals, weights) of the supported stations."""
    ok = stations.supported & np.isfinite(stations.offsets_px)
    pts = stations.points_px[ok] + stations.offsets_px[ok, None] * stations.normals[ok]
    return padded_points(stations.t_curve[ok], pts, stations.normals[ok], max_n)


def padded_points(t, pts, normals, max_n: int = MAX_STATIONS):
    """(t, points, normals, weights) padded to `max_n` rows with weight 0,
    so that the jitted polish sees one shape whatever the point count (at
    most `max_n` points are kept)."""
    t, pts, normals = t[:max_n], pts[:max_n], normals[:max_n]
    m = len(t)
    pad = max_n - m
    w = np.concatenate([np.ones(m), np.zeros(pad)])
    t = np.concatenate([t, np.full(pad, 0.5)])
    pts = np.concatenate([pts, np.zeros((pad, 2))])
    nrm = np.concatenate([normals, np.tile([[0.0, 1.0]], (pad, 1))])
    return t, pts, nrm, w


@_aot.jit(static_argnames=("model",))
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

    import optimistix as optx

    z0 = jnp.concatenate([jnp.atleast_1d(k0), span.ends_px.ravel()])
    sol = optx.least_squares(
        resid, optx.LevenbergMarquardt(rtol=1e-9, atol=1e-9), z0, max_steps=50, throw=False
    )
    r = resid(sol.value, None)
    code = result_code(sol.result)
    return sol.value[0], sol.value[1:].reshape(2, 2), r, sol.stats["num_steps"], code


# ----------------------------------------------------------------------------
# The whole coarse-to-fine fit, in stages (`fit_refine` reads top to bottom):
# problem setup -> coarse seed -> fine maps -> hypotheses -> each refined and
# polished -> the conductor choice (`_conductor.choose`).

# Neighbouring conductors closer than the coarse grid can separate are looked
# for within this reach (full px, mid-span) of the seed: 4 reduced pixels, and
# never less than 12 px.
HYP_REACH_MIN_PX = 12.0
HYP_SWEEP_STEP_PX = 0.5
HYP_MIN_SHARE = 0.3  # a sweep maximum below this share of the best is not a hypothesis
MAX_HYPOTHESES = 6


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
    # The answer lies on the searched sag/span range's edge: the wire may sag
    # more than the grid looked for (`_at_grid_edge`).
    at_grid_edge: bool
    rival_share: float  # best rival local max of the coarse grid / best (0 if none)
    iterations: list[int]
    solver_results: list[str]
    stations: StationReport
    summary: dict[str, float]
    evidence_px: int
    timings_s: dict[str, float]
    fine_maps: Maps
    polish: dict
    hypotheses: list = dataclasses.field(default_factory=list)  # distinct _conductor.Hypothesis
    choice: object = None  # _conductor.Choice (index into hypotheses)
    surroundings: dict = dataclasses.field(default_factory=dict)  # `_surroundings` of the winner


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


def _grid_peaks(grid_ratio, J, best, min_sep_ratio) -> np.ndarray:
    """Indices of the local maxima of J (the range's ends included) farther
    than `min_sep_ratio` from the best, highest first."""
    interior = (J[1:-1] >= J[:-2]) & (J[1:-1] >= J[2:])
    peaks = np.flatnonzero(interior) + 1
    if J[0] > J[1]:
        peaks = np.append(peaks, 0)
    if J[-1] > J[-2]:
        peaks = np.append(peaks, len(J) - 1)
    far = peaks[np.abs(grid_ratio[peaks] - grid_ratio[best]) > min_sep_ratio]
    return far[np.argsort(-J[far], kind="stable")]


def _rival_peak(grid_ratio, J, best, min_sep_ratio) -> tuple[int, float]:
    """Index and share (J / J[best]) of the highest local maximum of J farther
    than `min_sep_ratio` from the best; (-1, 0.0) if none."""
    if J[best] <= 0:
        return -1, 0.0
    far = _grid_peaks(grid_ratio, J, best, min_sep_ratio)
    if len(far) == 0:
        return -1, 0.0
    j = int(far[0])
    return j, float(J[j] / J[best])


@dataclass
class _Problem:
    """What every stage needs: the model, camera, photo, clicked span, and
    the solver log (iterations, result codes, timings) the stages append to."""

    model: str
    camera: Camera
    gray: np.ndarray
    span: Span
    click_sigma_px: float
    q: float  # chord slope dh / S at the clicked ends
    chord_px: float
    n: int  # samples along a full-resolution curve
    iterations: list = dataclasses.field(default_factory=list)
    codes: list = dataclasses.field(default_factory=list)
    timings: dict = dataclasses.field(default_factory=dict)
    loc: Maps | None = None  # the smooth map wire points are located on (`analyse_stations`)

    @property
    def sigma(self):
        return _aot.to_device(np.float64(self.click_sigma_px))

    @property
    def k_per_px(self) -> float:
        return 8.0 / max(self.chord_px, 1.0)

    def with_ends(self, ends_px) -> Span:
        ends = _aot.to_device(np.asarray(ends_px, np.float64))
        return eqx.tree_at(lambda s: s.ends_px, self.span, ends)

    def curve(self, k, ends_px, n: int | None = None) -> np.ndarray:
        # k as a float64 array whether it comes as a Python float or from a
        # solver: a weak-typed scalar is another signature (another trace,
        # another compiled computation) for the same numbers.
        k = _aot.to_device(np.float64(k))
        n = n or self.n
        curve = span_curve(self.model, self.camera, self.with_ends(ends_px), k, curve_samples(n))
        return np.asarray(curve)[:n]

    def sag_m(self, k, ends_px) -> float:
        """The sag (m) of the curve with parameter k through `ends_px`."""
        summary = span_summary(
            self.model,
            self.camera,
            _aot.to_device(np.asarray(ends_px, np.float64)),
            self.span.ranges_m,
            k,
            self.span.roll_deg,
            self.span.pitch_deg,
        )
        return float(summary["sag_m"])

    def polish_points(self, k, ends_px, t_wire, wire_px, normals, weights, wire_sigma_px: float):
        """`polish` from (k, ends) on padded wire points (`padded_points`),
        with the click prior. k goes in as a strong float64 and the sigma as
        a Python float whatever the caller holds, so that every caller shares
        one compiled signature. Returns (k, ends, residuals, steps, code)."""
        return polish(
            self.model,
            self.camera,
            self.with_ends(ends_px),
            _aot.to_device(np.float64(k)),
            self.span.ends_px,
            self.sigma,
            _aot.to_device(t_wire),
            _aot.to_device(wire_px),
            _aot.to_device(normals),
            _aot.to_device(weights),
            _aot.to_device(float(wire_sigma_px)),
        )

    def bfgs(self, maps: Maps, k_seed, ends_seed, n_pts: int, sigma_map_px: float) -> RefineOut:
        out = refine(
            self.model,
            self.camera,
            self.with_ends(ends_seed),
            maps,
            _aot.to_device(k_seed),
            self.span.ends_px,
            self.sigma,
            self.k_per_px,
            _aot.to_device(np.float64(sigma_map_px)),
            curve_samples(n_pts),
        )
        self.iterations.append(int(out.steps))
        self.codes.append(_result_name(out.result))
        return out

    def lap(self, name: str, t0: float) -> float:
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - t0
        return now


@dataclass(frozen=True)
class _Seed:
    k: float
    ends_px: np.ndarray
    fitness_seed_coarse: float
    grid_ratio: np.ndarray
    grid_k: np.ndarray
    # The grid that seeded the answer: the isotropic one, or in a second
    # pass the oriented one (`_oriented_start`); its best on the range's
    # edge makes an ok answer `at_grid_edge`.
    grid_fitness: np.ndarray
    grid_best: int
    rival_share: float
    rival: tuple | None  # (k, ends) of a distinct coarse rival, refined
    # (k, ends) of the oriented grid's best, refined: one more start in a
    # second pass (`_oriented_start`; None: first pass).
    oriented: tuple | None = None
    # (k, ends) of both grids' further maxima, refined: more starts in the
    # fallback pass (`_grid_starts`; empty before it).
    grid_starts: tuple = ()


def _seed_starts(seed: _Seed) -> list[tuple]:
    """Every (k, ends) start of `seed`: the seed, its rival, the oriented
    start and the grid starts."""
    out = [(seed.k, seed.ends_px)] + ([seed.rival] if seed.rival is not None else [])
    out += [seed.oriented] if seed.oriented is not None else []
    return out + list(seed.grid_starts)


def _coarse_apart(a: np.ndarray, b: np.ndarray, f: float) -> bool:
    """Two coarse curves (same samples) are distinct starts: more than 2
    reduced px apart RMS (`f` full px per reduced px)."""
    return bool(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))) > 2.0 * f)


class _Coarse(NamedTuple):
    """The reduced photo and what the coarse stages sample on it."""

    small: np.ndarray  # the reduced photo (`_reduce`)
    f: float  # full px per reduced px
    maps: Maps  # its isotropic ridge map
    n: int  # samples along a curve on it


def _coarse_evidence(p: _Problem) -> _Coarse:
    """Steps 1-2's reduced photo and ridge map (`_Coarse`)."""
    H, W = p.gray.shape
    small, f = _reduce(p.gray)
    maps = dense_maps(ev.ridge_response(small, COARSE_SIGMA_PX), f)
    return _Coarse(small, f, maps, n_samples_for(int(W / f), int(H / f), COARSE_SPACING_PX))


def _rival_sep_ratio(p: _Problem, f: float) -> float:
    """Grid maxima within this sag/span ratio of the best (~3 reduced px at
    mid-span) are the best's own peak, not a rival."""
    return 3.0 * f / max(p.chord_px, 1.0)


def _oriented_grid(p: _Problem, c: _Coarse, grid_k: np.ndarray) -> np.ndarray:
    """The oriented fitness (`OrientedMaps`) of the grid's curves through the
    clicked ends, on the reduced photo `c`."""
    oriented = oriented_maps(c.small, c.f, COARSE_SIGMA_PX, float(c.maps.sat))
    return np.asarray(
        oriented_grid_fitness(
            p.model,
            p.camera,
            p.span,
            oriented,
            _aot.to_device(grid_k),
            curve_samples(c.n),
        )
    )


def _coarse_seed(p: _Problem, grid_ratio) -> _Seed:
    """Steps 1-3: reduced image, ridge map, grid over sag/span with the
    clicked ends, BFGS from the best (and from a strong distinct rival)."""
    t0 = time.perf_counter()
    c = _coarse_evidence(p)
    coarse, f, n_coarse = c.maps, c.f, c.n
    t0 = p.lap("coarse_evidence", t0)
    ratios = GRID_RATIO if grid_ratio is None else np.asarray(grid_ratio)
    k_grid = k_from_sag_ratio(p.model, ratios, p.q)
    J = np.asarray(
        grid_fitness(
            p.model, p.camera, p.span, coarse, _aot.to_device(k_grid), curve_samples(n_coarse)
        )
    )
    best = int(np.argmax(J))
    rival_idx, rival = _rival_peak(ratios, J, best, _rival_sep_ratio(p, f))
    t0 = p.lap("grid", t0)
    clicked = np.asarray(p.span.ends_px)
    out = p.bfgs(coarse, k_grid[best], clicked, n_coarse, COARSE_SIGMA_PX * f)
    alt_seed = None
    if rival >= HYP_MIN_SHARE:
        # A distinct second peak of the grid becomes a hypothesis of its own
        # (the conductor choice compares them), unless BFGS merges it.
        alt = p.bfgs(coarse, k_grid[rival_idx], clicked, n_coarse, COARSE_SIGMA_PX * f)
        ca = p.curve(alt.k, alt.ends_px, n_coarse)
        cb = p.curve(out.k, out.ends_px, n_coarse)
        if _coarse_apart(ca, cb, f):
            if float(alt.fitness) > float(out.fitness):
                out, alt = alt, out
            alt_seed = (float(alt.k), np.asarray(alt.ends_px))
    p.lap("coarse_refine", t0)
    return _Seed(
        k=float(out.k),
        ends_px=np.asarray(out.ends_px),
        fitness_seed_coarse=float(out.fitness_seed),
        grid_ratio=ratios,
        grid_k=k_grid,
        grid_fitness=J,
        grid_best=best,
        rival_share=rival,
        rival=alt_seed,
    )


# The first pass's refusals that a second start may answer: no curve near the
# isotropic grid's choice lies on a wire along its length.
SECOND_PASS_REASONS = ("no_wire", "partial")


def _oriented_start(p: _Problem, seed: _Seed, hyps) -> _Seed | None:
    """`seed` for a second pass: the oriented grid's best (`OrientedMaps`),
    refined on the reduced photo's isotropic map like the seed, as one more
    start (`_Seed.oriented`), and that grid as the one the answer's grid
    diagnostics and `at_grid_edge` refer to. None where that start lies
    within 2 reduced px RMS of the seed, its rival or a first-pass
    hypothesis: a second pass from there would find the same curves."""
    t0 = time.perf_counter()
    # The reduced photo and its map again, not kept from `_coarse_seed`: only
    # refused scenes pay for them, rather than every fit holding them.
    c = _coarse_evidence(p)
    coarse, f, n_coarse = c.maps, c.f, c.n
    J_or = _oriented_grid(p, c, seed.grid_k)
    best = int(np.argmax(J_or))
    clicked = np.asarray(p.span.ends_px)
    ori = p.bfgs(coarse, seed.grid_k[best], clicked, n_coarse, COARSE_SIGMA_PX * f)
    p.lap("oriented_start", t0)
    start = (float(ori.k), np.asarray(ori.ends_px))
    known = _seed_starts(seed) + [(h.k, h.ends_px) for h in hyps]
    co = p.curve(*start, n_coarse)
    if all(_coarse_apart(co, p.curve(k, e, n_coarse), f) for k, e in known):
        return dataclasses.replace(seed, oriented=start, grid_fitness=J_or, grid_best=best)
    return None


# The fallback pass's starts, per grid (isotropic, oriented): at most this
# many kept, of at most this many of its next maxima tried. Each try costs a
# BFGS on the reduced map, each kept start a band, a sweep and its hypotheses
# at full resolution: counts that bound the cost, not thresholds on evidence
# (where a lost wire was near the top of a grid at all, it was its 2nd-4th
# maximum: family 2 seeds 61-62, noisy seed 34; benchmarks/grid_starts_probe.py).
GRID_STARTS_KEPT = 2
GRID_STARTS_TRIED = 6


def _grid_starts(p: _Problem, seed: _Seed, known) -> _Seed | None:
    """`seed` for the fallback pass: besides its own starts, each coarse
    grid's next local maxima (isotropic, then oriented; highest first, down
    to HYP_MIN_SHARE of the grid's best), each refined on the reduced photo's
    isotropic map like the seed and kept where it lies more than 2 reduced px
    RMS from every curve in `known` ((k, ends) pairs: the earlier passes'
    starts and hypotheses) and from the starts kept before it. The isotropic
    grid's rival slot holds only its second maximum, and that may be a
    shoulder of the best's own peak, which BFGS merges back into it, while
    the wire's maximum is the third (family 2 seed 62 #19 in the isotropic
    grid, #84 in the oriented one: 0.99 of the best, the best a deep curve
    through sky texture). None where no start is new."""
    t0 = time.perf_counter()
    c = _coarse_evidence(p)
    clicked = np.asarray(p.span.ends_px)
    known_curves = [p.curve(k, e, c.n) for k, e in known]
    J_iso = np.asarray(
        grid_fitness(
            p.model, p.camera, p.span, c.maps, _aot.to_device(seed.grid_k), curve_samples(c.n)
        )
    )
    min_sep = _rival_sep_ratio(p, c.f)
    starts = []
    for J in (J_iso, _oriented_grid(p, c, seed.grid_k)):
        best = int(np.argmax(J))
        peaks = _grid_peaks(seed.grid_ratio, J, best, min_sep)
        peaks = peaks[J[peaks] >= HYP_MIN_SHARE * max(float(J[best]), 1e-12)]
        kept = 0
        for j in peaks[:GRID_STARTS_TRIED]:
            out = p.bfgs(c.maps, seed.grid_k[j], clicked, c.n, COARSE_SIGMA_PX * c.f)
            start = (float(out.k), np.asarray(out.ends_px))
            curve = p.curve(*start, c.n)
            if all(_coarse_apart(curve, kc, c.f) for kc in known_curves):
                known_curves.append(curve)
                starts.append(start)
                kept += 1
                if kept == GRID_STARTS_KEPT:
                    break
    p.lap("grid_starts", t0)
    return dataclasses.replace(seed, grid_starts=tuple(starts)) if starts else None


def _fine_maps(p: _Problem, curves_px: list[np.ndarray], reach_px: float):
    """Step 4's maps at full resolution on the tiles of a band around the
    seed curves, wide enough for the hypothesis sweep: the 2 px map (seed
    BFGS) and the 1.2 px station map, built in a worker thread meanwhile
    (OpenCV and XLA both release the GIL). Returns `band_map(sigma_px)`,
    which builds one map on those tiles: (TiledMap, seconds spent)."""
    H, W = p.gray.shape
    band = reach_px + 10.0
    keys = ev.tiles_near_points(np.concatenate(curves_px), band, (H, W))
    ny, nx = -(-H // ev.TILE_PX), -(-W // ev.TILE_PX)
    min_slots = 4 * (nx + ny)

    def band_map(s_px, edge_weight=ev._EDGE_WEIGHT):
        t0 = time.perf_counter()
        tm = ev.build_tiled_map(
            p.gray,
            keys,
            partial(ev.ridge_response, sigma_px=s_px, edge_weight=edge_weight),
            ev.ridge_margin_px(s_px),
            min_slots=min_slots,
        )
        return tm, time.perf_counter() - t0

    return band_map


def _polish_on_wire(p: _Problem, fine: Maps, k, ends_px, width_px: float):
    """Step 5: wire points on the station map, then the least-squares polish
    (twice: the second pass drops stations beyond 3 robust sigmas). Returns
    (k, ends, curve, stations, info); the polish is kept unless it clearly
    loses evidence or leaves the click bound."""
    curve = p.curve(k, ends_px)
    J_before = fitness_of_curve(fine, curve)
    stations = analyse_stations(fine, curve, width_px=width_px, loc=p.loc)
    info = {"applied": False}
    if stations.supported.sum() < 10:
        return float(k), np.asarray(ends_px), curve, stations, info
    tw, wp, nr, w = wire_points(stations)
    sig = max(float(stations.residual_rms_px), 0.05)
    # The second pass starts from the first one's output (`polish_points`
    # gives both passes one signature: one computation, not two).
    k_p, e_p = k, np.asarray(ends_px)
    for _ in range(2):
        k_p, e_p, r, steps, res = p.polish_points(k_p, e_p, tw, wp, nr, w, sig)
        rw = np.asarray(r)[: len(w)] * sig
        used = w > 0
        mad = 1.4826 * np.median(np.abs(rw[used])) + 1e-3
        w = np.where(np.abs(rw) <= 3.0 * mad, w, 0.0)
        sig = max(float(np.sqrt(np.sum(w * rw**2) / max(w.sum() - 5, 1))), 0.05)
    p.iterations.append(int(steps))
    p.codes.append(_result_name(res))
    p_curve = p.curve(k_p, e_p)
    J_p = fitness_of_curve(fine, p_curve)
    clicked = np.asarray(p.span.ends_px)
    bound_ok = bool(
        np.all(np.abs(np.asarray(e_p) - clicked) <= END_BOUND_SIGMAS * p.click_sigma_px)
    )
    if J_p >= 0.98 * J_before and bound_ok and float(k_p) >= 0:
        k, ends_px, curve = k_p, e_p, p_curve
        stations = analyse_stations(fine, curve, width_px=width_px, loc=p.loc)
        info = {"applied": True}
    info |= {
        "fitness_before": J_before,
        "fitness_after": J_p,
        "wire_points": int(w.sum()),
        "wire_sigma_px": sig,
    }
    return float(k), np.asarray(ends_px), curve, stations, info


def _sweep_seeds(p: _Problem, fine: Maps, k0: float, ends_px, reach_px: float) -> list[float]:
    """k values of the local maxima of the fitness on the station map when the
    curve through `ends_px` is swept over +-reach_px at mid-span (step
    HYP_SWEEP_STEP_PX): every ridge parallel to the seed, not just the one
    the seed converged to."""
    r0 = float(sag_ratio(p.model, p.q, k0))
    # Mid-span image displacement per unit of sag/span, measured, since it
    # depends on the view (larger than the chord for an oblique span).
    dr = 1e-3
    c0 = p.curve(k0, ends_px, 65)
    c1 = p.curve(float(k_from_sag_ratio(p.model, np.array([r0 + dr]), p.q)[0]), ends_px, 65)
    px_per_ratio = max(float(np.linalg.norm(c1[32] - c0[32])) / dr, 1e-6)
    n_steps = int(round(reach_px / HYP_SWEEP_STEP_PX))
    offs = np.arange(-n_steps, n_steps + 1) * HYP_SWEEP_STEP_PX
    ratios = np.maximum(r0 + offs / px_per_ratio, 0.0)
    ks = k_from_sag_ratio(p.model, ratios, p.q)
    n_fine = n_samples_for(p.gray.shape[1], p.gray.shape[0], FINE_SPACING_PX)
    J = np.asarray(
        grid_fitness(
            p.model, p.camera, p.with_ends(ends_px), fine, _aot.to_device(ks), curve_samples(n_fine)
        )
    )
    peaks = _local_maxima(np.concatenate([[-np.inf], J, [-np.inf]])) - 1
    peaks = peaks[J[peaks] >= HYP_MIN_SHARE * max(J.max(), 1e-12)]
    peaks = peaks[np.argsort(-J[peaks])][:MAX_HYPOTHESES]
    return [float(ks[i]) for i in peaks]


def across_curve(offset: np.ndarray, curve_px: np.ndarray) -> np.ndarray:
    """(2,) |component across the curve| of each end's (2,) offset (rows: end
    1 at curve_px[0], end 2 at curve_px[-1]), from the curve's direction there."""
    tangent = np.stack([curve_px[1] - curve_px[0], curve_px[-1] - curve_px[-2]])
    tangent = tangent / np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return np.abs(np.sum(np.asarray(offset) * normal, axis=1))


def _hypothesis(p: _Problem, fine: Maps, k, ends_px, source: str) -> Hypothesis:
    k, ends, curve, stations, info = _polish_on_wire(p, fine, k, ends_px, DEFAULT_WIDTH_PX)
    offset = (ends - np.asarray(p.span.ends_px)) / p.click_sigma_px
    shift = np.linalg.norm(offset, axis=1)
    return Hypothesis(
        k=k,
        ends_px=ends,
        curve_px=curve,
        fitness=fitness_of_curve(fine, curve),
        stations=stations,
        polish=info,
        end_shift_sigmas=shift,
        end_bound_sigmas=np.max(np.abs(offset), axis=1),
        end_across_sigmas=across_curve(offset, curve),
        source=source,
        sag_m=p.sag_m(k, ends),
    )


MERGE_WIDTH_FACTORS = np.geomspace(0.4, 1.5, 8)  # line widths tried, x the measured LSF std
# A lone wire as wide as sqrt(12) LSF stds measures as one LSF std (a bar's
# std is its width / sqrt(12)): bar widths tried for the single line.
MERGE_BAR_FACTORS = np.arange(0.0, 3.51, 0.5)
MERGE_SHAPE_TOL = 0.05  # line-shape model error per sample, share of the line's contrast


def _merge_tests(u, prof, noise, lsf_std_px: float, with_edge: bool = True):
    """Rule 4's per-segment one-vs-two-line tests of gray profiles across a
    curve, at the module's widths, bars and shape tolerance
    (`_lineprofile.segment_merge_tests`)."""
    return lp.segment_merge_tests(
        u,
        prof,
        noise,
        lsf_std_px,
        1.0 / MERGE_STEP_PX,
        MERGE_WIDTH_FACTORS,
        MERGE_BAR_FACTORS,
        MERGE_SHAPE_TOL,
        with_edge=with_edge,
    )


def _surroundings(p: _Problem, fine: Maps, win: Hypothesis) -> dict:
    """Step 6's evidence: per-segment one-vs-two-line tests of the gray
    profile across the winner (blur widths from 0.4 to 1.5 times the
    measured line-spread std: the measurement is widened by a merged
    neighbour and by the wire's own width; the single line may be a wide
    wire), and the segment SNRs of the winner and of parallel curves away
    from it."""
    st = win.stations
    u, prof, noise = segment_gray_profiles(p.gray, st)
    tests = _merge_tests(u, prof, noise, st.lsf_std_px)
    w = st.lsf_std_px
    centres, centre_std = lp.wire_centre_offsets(
        u,
        tests,
        noise,
        1.0 / MERGE_STEP_PX,
        MERGE_DELTA_CHI2,
        MERGE_MIN_SHARE,
        st.segments == SEG_ON,
    )
    # Metres per pixel across the wire at each segment: its range (linear
    # between the two ends' ranges) over the focal length.
    t_seg = (np.arange(N_SEGMENTS) + 0.5) / N_SEGMENTS
    f_px = 0.5 * (float(p.camera.fx_px) + float(p.camera.fy_px))
    m_per_px = np.interp(t_seg, [0.0, 1.0], np.asarray(p.span.ranges_m)) / f_px
    return {
        "merge_tests": tests,
        "line_width_m": line_width_m(tests, st.segments == SEG_ON, m_per_px),
        "centre_offsets_px": centres,
        "centre_std_px": centre_std,
        "systematic_offset_px": lp.systematic_offset_px(centres, centre_std),
        "own_snr": segment_snr(fine, win.curve_px, ON_TOL_WIDTHS * w, p.gray.shape),
        "clutter_snr": clutter_snr(p.gray, win.curve_px, BESIDE_REACH_WIDTHS * w),
    }


def beside_pairs(gray: np.ndarray, st: StationReport) -> tuple[np.ndarray, np.ndarray]:
    """Rule 3's excused beside segments of one hypothesis: (paired, within
    noise). Paired (`_conductor.paired_segments`): the two-line fits, as in
    `_surroundings`, of the segments where the station map saw a ridge
    beside the curve. Within noise (`_conductor.beside_within_noise`): that
    ridge located in the gray profile, a single line (bars allowed) whose
    centre lies within the on-ridge tolerance of the map's ridge offset,
    of the wire's polarity (the sign of most on-ridge segments' best
    lines), and the noise-only std of its centre. The line is looked for at
    the map's ridge, not anywhere: the best line over the whole profile may
    be a faint dip beside the curve while the ridge beside it is a wire
    (family 1 seed 36 #9, in an unadopted variant that fitted it anywhere)."""
    n = len(st.segments)
    beside = st.segments == SEG_BESIDE
    if not beside.any():
        return np.zeros(n, bool), np.zeros(n, bool)
    u, prof, noise = segment_gray_profiles(gray, st)
    # The pairing reads only the one- and two-line fits, not the edge's.
    beside_prof = np.where(beside[:, None], prof, np.nan)
    tests = _merge_tests(u, beside_prof, noise, st.lsf_std_px, with_edge=False)
    paired = paired_segments(tests, np.where(beside, st.segment_offset_px, np.nan))
    on = (st.segments == SEG_ON) & np.all(np.isfinite(prof), axis=1)
    if not on.any():
        return paired, np.zeros(n, bool)
    w = st.lsf_std_px
    widths = w * np.asarray(MERGE_WIDTH_FACTORS, float)
    bars = w * np.asarray(MERGE_BAR_FACTORS, float)
    on_fits = lp.fit_lines(u, prof[on], 1, w, widths, bars)
    wire_sign = 1.0 if np.sum([np.sign(f.amplitudes[0]) for f in on_fits]) >= 0 else -1.0
    centres, stds = np.full(n, np.nan), np.full(n, np.nan)
    for i in np.flatnonzero(beside & np.all(np.isfinite(prof), axis=1) & np.isfinite(noise)):
        ridge = float(st.segment_offset_px[i])
        (fit,) = lp.fit_lines(u, prof[i], 1, w, widths, bars, ridge, ON_TOL_WIDTHS * w)
        if np.sign(fit.amplitudes[0]) != wire_sign:
            continue
        centres[i] = float(fit.centres_px[0])
        stds[i] = lp.centre_std_px(u, fit, 0, float(noise[i]), 1.0 / MERGE_STEP_PX)
    return paired, beside_within_noise(centres, stds, ON_TOL_WIDTHS * w, w)


def close_line_rivals(p: _Problem, win: Hypothesis, tests) -> list[dict]:
    """Rule 4's unresolved neighbours: on each side of the winner where the
    two-line fits resolve a second line in enough segments
    (`_conductor.close_line_offsets`), that line's centres (each station of
    a segment moved by the segment's offset) are fitted with the curve
    model, ends bound to the clicks as in the polish, and the result is
    judged as any hypothesis is: its across-wire click chi-square against
    the winner's. The points carry the winner's own wire-point scatter as
    their sigma (the two-line centre is no better located than the ridge
    peak). One dict per side found (`_conductor.surroundings` reads
    `log_odds`; the rest is for the diagnostics)."""
    st = win.stations
    seg = segment_of(st.t_frac)
    sig = max(float(st.residual_rms_px), 0.1) if np.isfinite(st.residual_rms_px) else 0.5
    clicked = np.asarray(p.span.ends_px)
    out = []
    for side in (-1, 1):
        off = close_line_offsets(tests, side)
        if not np.isfinite(off).any():
            continue
        idx = np.flatnonzero(np.isfinite(off[seg]))
        pts = st.points_px[idx] + off[seg[idx], None] * st.normals[idx]
        tw, wp, nr, w = padded_points(st.t_curve[idx], pts, st.normals[idx])
        k, ends, _, _, _ = p.polish_points(win.k, win.ends_px, tw, wp, nr, w, sig)
        k, ends = float(k), np.asarray(ends)
        if not (np.isfinite(k) and np.all(np.isfinite(ends)) and k >= 0):
            continue
        curve = p.curve(k, ends)
        across = across_curve((ends - clicked) / p.click_sigma_px, curve)
        chi2 = float(np.sum(across**2))
        out.append(
            {
                "side": side,
                "segments": np.flatnonzero(np.isfinite(off)).tolist(),
                "offsets_px": off[np.isfinite(off)].tolist(),
                "sag_m": p.sag_m(k, ends),
                "k": k,
                "ends_px": ends.tolist(),
                "end_across_sigmas": across.tolist(),
                "click_chi2": chi2,
                "log_odds": 0.5 * (chi2 - win.click_chi2),
            }
        )
    return out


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
    """Coarse-to-fine fit with conductor hypotheses (module docstring), in
    the stages below: seed, full-resolution maps, hypotheses, choice,
    surroundings; after a refusal for want of a wire a second pass, and
    then a fallback that answers only when it can.
    Call inside `jax.enable_x64(True)`."""
    p = _problem(gray, camera, ends_px, ranges_m, model, click_sigma_px, roll_deg, pitch_deg)
    seed = _coarse_seed(p, grid_ratio)  # 1-3: coarse seed and a distinct coarse rival
    reach = max(HYP_REACH_MIN_PX, 4.0 * coarse_factor(*gray.shape[::-1]))
    fine, tiles, hyps, choice, around = _judge(p, seed, reach)  # 4-6
    # 8. A first pass that found no wire near the isotropic grid's choice may
    # have been led off by texture: a deep curve through a cumulus or hazy
    # sky collects the isotropic map's answer to texture of every orientation
    # (family 2 seed 30 #5, #12, #77: the grid's best 300-380 px off a faint
    # wire). The oriented grid's best (only lines along the curve count) is
    # then one more start, beside the first pass's: a second pass, judged by
    # the same rule (module docstring, step 8). Only after such a refusal:
    # every other answer stays the first pass's (variants O and O2, which
    # changed every scene's hypothesis set, made new wrong answers elsewhere:
    # benchmarks/results/experiments/oriented_grid_session16.md).
    earlier = list(hyps)
    second = _oriented_start(p, seed, hyps) if choice.reason in SECOND_PASS_REASONS else None
    if second is not None:
        first, seed = choice, second
        fine, tiles, hyps, choice, around = _judge(p, seed, reach)
        earlier += hyps
        first_pass = {"status": first.status, "reason": first.reason}
        choice = dataclasses.replace(choice, detail=choice.detail | {"first_pass": first_pass})
    # 9. Still no wire: each grid's further maxima are more starts, beside
    # all the earlier ones (`_grid_starts`). Their pass answers only when it
    # is ok on a curve no earlier pass had; else the refusal stands as it
    # was. Joined to the second pass instead (variant GM, session 28), they
    # rescued the same wires but changed 60 of 240 refusals' candidates and 4
    # their kind, as each new hypothesis moves the checks' unit (the
    # narrowest on-wire profile among them all): a fallback leaves a refusal
    # as it was unless it can answer.
    fallback = None
    if choice.reason in SECOND_PASS_REASONS:
        known = _seed_starts(seed) + [(h.k, h.ends_px) for h in earlier]
        fallback = _grid_starts(p, seed, known)
    if fallback is not None:
        f_fine, f_tiles, f_hyps, f_choice, f_around = _judge(p, fallback, reach)
        if f_choice.status == R.OK and apart_from_all(f_hyps[f_choice.index], earlier):
            detail = f_choice.detail | {
                "grid_fallback": {"status": choice.status, "reason": choice.reason}
            }
            if "first_pass" in choice.detail:
                detail["first_pass"] = choice.detail["first_pass"]
            seed, fine, tiles, hyps, around = fallback, f_fine, f_tiles, f_hyps, f_around
            choice = dataclasses.replace(f_choice, detail=detail)
    return _refine_fit(p, seed, fine, tiles, hyps, choice, around)


def _judge(p: _Problem, seed: _Seed, reach: float):
    """Steps 4-6 from `seed`: (fine maps, their TiledMap, hypotheses,
    choice, surroundings)."""
    fine, station_tiles, k_s, e_s, ori, grid_starts = _fine_stage(p, seed, reach)  # 4
    seed = dataclasses.replace(seed, oriented=ori, grid_starts=grid_starts)
    hyps = _hypotheses(p, fine, seed, k_s, e_s, reach)  # 5
    t0 = time.perf_counter()
    choice = choose(hyps)
    win = hyps[choice.index]
    t0 = p.lap("choice", t0)
    # 6. what lies around an accepted winner: a conductor merged with it at
    # the blur scale, and the background's own ridges (`_conductor.surroundings`).
    around = _surroundings(p, fine, win) if choice.status == R.OK else {}
    if around:
        choice = surroundings(
            choice,
            around["merge_tests"],
            around["own_snr"],
            around["clutter_snr"],
            SEGMENT_SNR_MIN,
            around["line_width_m"],
            close_line_rivals(p, win, around["merge_tests"]),
        )
    p.lap("surroundings", t0)
    return fine, station_tiles, hyps, choice, around


def _problem(gray, camera, ends_px, ranges_m, model, click_sigma_px, roll_deg, pitch_deg):
    """The fit's fixed inputs (`_Problem`)."""
    H, W = gray.shape
    span = Span(
        _aot.to_device(np.asarray(ends_px, np.float64)),
        _aot.to_device(np.asarray(ranges_m, np.float64)),
        _aot.to_device(np.float64(roll_deg)),
        _aot.to_device(np.float64(pitch_deg)),
    )
    summ = span_summary(
        model, camera, span.ends_px, span.ranges_m, 0.0, span.roll_deg, span.pitch_deg
    )
    return _Problem(
        model=model,
        camera=camera,
        gray=gray,
        span=span,
        click_sigma_px=float(click_sigma_px),
        q=float(summ["height_difference_m"]) / float(summ["span_m"]),
        chord_px=float(np.linalg.norm(np.asarray(ends_px)[1] - np.asarray(ends_px)[0])),
        n=n_samples_for(W, H),
    )


def _fine_stage(p: _Problem, seed, reach: float):
    """Step 4: full-resolution maps in a band around the seed curves, and the
    seed refined on the 2 px maps. The station map and the localisation map
    (`p.loc`) are built in a thread meanwhile. Returns (station maps, their
    TiledMap, k, ends, and the oriented start and grid starts refined the
    same way)."""
    H, W = p.gray.shape
    seed_curves = [p.curve(k, e) for k, e in _seed_starts(seed)]
    t0 = time.perf_counter()
    band_map = _fine_maps(p, seed_curves, reach)
    n_fine = n_samples_for(W, H, FINE_SPACING_PX)
    with ThreadPoolExecutor(max_workers=1) as pool:
        station_job = pool.submit(band_map, STATION_SIGMA_PX)
        loc_job = pool.submit(band_map, STATION_SIGMA_PX, 0.0)
        k_s, e_s = seed.k, seed.ends_px
        ori, grid_starts = seed.oriented, seed.grid_starts
        for s_px in FINE_SIGMAS_PX:
            tm, p.timings[f"fine_evidence_{s_px:g}px"] = band_map(s_px)
            t0 = time.perf_counter()
            maps = tiled_maps(tm)

            def refined(k, e, maps=maps, s_px=s_px):
                out = p.bfgs(maps, k, e, n_fine, s_px)
                return float(out.k), np.asarray(out.ends_px)

            k_s, e_s = refined(k_s, e_s)
            # The oriented start and the grid starts, refined the same way.
            ori = None if ori is None else refined(*ori)
            grid_starts = tuple(refined(k, e) for k, e in grid_starts)
            t0 = p.lap(f"fine_refine_{s_px:g}px", t0)
        tm, spent = station_job.result()
        tm_loc, spent_loc = loc_job.result()
    p.loc = tiled_maps(tm_loc)
    p.timings[f"localisation_map_{STATION_SIGMA_PX:g}px (thread)"] = spent_loc
    p.lap(f"fine_evidence_{STATION_SIGMA_PX:g}px (waited)", t0)
    p.timings[f"fine_evidence_{STATION_SIGMA_PX:g}px (thread)"] = spent
    return tiled_maps(tm), tm, k_s, e_s, ori, grid_starts


def _hypotheses(p: _Problem, fine: Maps, seed, k_s: float, e_s, reach: float) -> list[Hypothesis]:
    """Step 5: the seed, the coarse rival, and every other ridge the sweep
    finds near the seed (through the clicks and through the seed's ends);
    in a second pass the oriented start and the ridges near it as well;
    each refined on the station map and polished on its own wire; then every
    one's stations judged in the same unit, the wire's line-spread width.
    Distinct curves only."""
    t0 = time.perf_counter()
    n_fine = n_samples_for(p.gray.shape[1], p.gray.shape[0], FINE_SPACING_PX)
    hyps: list[Hypothesis] = []
    starts = [] if seed.rival is None else [(seed.rival[0], seed.rival[1], "rival")]
    # The seed and, in a second pass, the oriented start (both refined on the
    # 2 px map), each with every ridge the sweep finds beside it.
    centres = [(k_s, e_s, "seed")]
    if seed.oriented is not None:
        centres.append((*seed.oriented, "oriented"))
    centres += [(k, e, "grid") for k, e in seed.grid_starts]
    for k_c, e_c, source in centres:
        if all(curves_apart_px(p.curve(k_c, e_c), h.curve_px) >= 0.5 for h in hyps):
            hyps.append(_hypothesis(p, fine, k_c, e_c, source))
        for ends in (np.asarray(p.span.ends_px), e_c):
            starts += [(k, ends, "sweep") for k in _sweep_seeds(p, fine, k_c, ends, reach)]
    for k, ends, source in starts:
        if any(curves_apart_px(p.curve(k, ends), h.curve_px) < 0.5 for h in hyps):
            continue  # starts on a curve already refined
        out = p.bfgs(fine, k, ends, n_fine, STATION_SIGMA_PX)
        hyps.append(_hypothesis(p, fine, float(out.k), np.asarray(out.ends_px), source))
    # The thresholds' unit: the narrowest wire profile among the hypotheses
    # that lie on a ridge along most of their length (a curve between two
    # merged wires sees both, and only ever a wider one; a curve on noise
    # "finds" a narrow dip, so it has no say), of the polarity of the one
    # with the most contrast: the gap between two bright wires is a narrow
    # dark "line" to the ridge map, as is the sky between two dark ones
    # (family 2 seed 21 #85: a gap 0.55 px wide set the unit for wires of
    # std 1.2 px, the true wire's points then scattered by "2 units" and a
    # curve along the gap was ok, 2.9 px off). Only where some curve is on a
    # ridge along MIN_SUPPORT: curves on noise have no polarity to speak of,
    # and filtering them only left fewer to take the narrowest from (family
    # 2 seed 21 #20, #67 and seed 7 #23: curves 170-520 px off the wire then
    # read partial_evidence instead of no_evidence).
    best_support = max(h.stations.support_fraction for h in hyps)
    on_wire = [h.stations.support_fraction >= min(MIN_SUPPORT, best_support) for h in hyps]
    profiles = [wire_profile(p.gray, h.stations) for h in hyps]
    lsf = thresholds_unit_px(
        [pr for pr, on in zip(profiles, on_wire, strict=True) if on],
        by_polarity=best_support >= MIN_SUPPORT,
    )
    hyps = [
        dataclasses.replace(
            h,
            stations=analyse_stations(fine, h.curve_px, width_px=lsf, loc=p.loc),
            profile_asymmetry=pr.asymmetry,
        )
        for h, pr in zip(hyps, profiles, strict=True)
    ]
    excused = [beside_pairs(p.gray, h.stations) for h in hyps]  # (paired, within noise)
    hyps = [
        dataclasses.replace(h, paired_segments=pair, beside_within_noise=noisy)
        for h, (pair, noisy) in zip(hyps, excused, strict=True)
    ]
    p.lap("hypotheses", t0)
    return distinct(hyps)


def _refine_fit(p: _Problem, seed, fine: Maps, station_tiles, hyps, choice, around) -> RefineFit:
    """The winner's fit with everything the checks and the budget use."""
    t0 = time.perf_counter()
    win = hyps[choice.index]
    # "Before" = the grid's best curve through the clicked ends, on the same map
    # as "after", so the two numbers compare.
    grid_seed = p.curve(seed.grid_k[seed.grid_best], p.span.ends_px)
    summary = {
        key: float(v)
        for key, v in span_summary(
            p.model,
            p.camera,
            jnp.asarray(win.ends_px),
            p.span.ranges_m,
            win.k,
            p.span.roll_deg,
            p.span.pitch_deg,
        ).items()
    }
    p.lap("stations", t0)
    reduction = float(coarse_factor(*p.gray.shape[::-1]))
    return RefineFit(
        model=p.model,
        k=win.k,
        ends_px=win.ends_px,
        curve_px=win.curve_px,
        fitness=win.fitness,
        fitness_seed=fitness_of_curve(fine, grid_seed),
        grid_ratio=seed.grid_ratio,
        grid_fitness=seed.grid_fitness,
        grid_best=seed.grid_best,
        at_grid_edge=_at_grid_edge(seed, win.k),
        rival_share=seed.rival_share,
        iterations=p.iterations,
        solver_results=p.codes,
        stations=win.stations,
        summary=summary | {"coarse_fitness_seed": seed.fitness_seed_coarse, "reduction": reduction},
        polish=win.polish,
        evidence_px=station_tiles.covered_px,
        timings_s=p.timings,
        fine_maps=fine,
        hypotheses=hyps,
        choice=choice,
        surroundings=around,
    )


def _at_grid_edge(seed: _Seed, k: float) -> bool:
    """Whether the answer lies on the searched sag/span range's edge: the
    seeding grid's best on its last step, or, for an answer from the
    fallback's grid starts (which need not come from the grid's best), its
    own k at or beyond the grid's second-last step (k grows with the sag)."""
    if seed.grid_starts:
        return len(seed.grid_k) > 1 and float(k) >= float(seed.grid_k[-2])
    return seed.grid_best == len(seed.grid_ratio) - 1


def _result_name(code) -> str:
    """The name of a solver outcome that `result_code` made."""
    return RESULT_NAMES[int(code)]
