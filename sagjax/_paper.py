"""The paper's estimator, exactly as published (METHOD.md section 3).

Integer columns v between the two clicked ends, rows u = round(g_a(v)) of the
closed-form image parabola (eq. 14), fitness J(a) = sum of the filter-bank
evidence G at those pixels (eq. 16, 18), a* = argmax over a grid (eq. 19),
sag = a* (y2 - y1)^2 / 4 (eq. 12-13). The ends are taken as exact.

The grid. The paper's a carries units (1/cm in the lab, 1/m in the field), so
its "0 to 0.2 in steps of 1e-4" means different curves at different scales.
sagjax grids the unit-free sag/span ratio instead (default 0 to 0.25 in steps
of 1e-4); `paper_a_grid(length_unit)` reproduces the paper's literal grid as
a special case (it is converted to ratios per record).

Lens distortion: the paper has none. When the camera has distortion, the
ideal-image points (v, g_a(v)) are passed through the distortion model before
rounding, which leaves the method unchanged for a distortion-free camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import _evidence as ev
from ._camera import Camera, distort_normalized
from ._geometry import ends_cam, paper_image_rows, paper_plane_and_chord, span_frame

DEFAULT_RATIO_GRID = np.round(np.arange(0.0, 0.25 + 5e-5, 1e-4), 10)


def paper_a_grid(length_unit: str = "m") -> np.ndarray:
    """The paper's literal grid: a in [0, 0.2] step 1e-4 per `length_unit`
    ("cm" in its lab, "m" in the field), returned in 1/metre."""
    per_m = {"m": 1.0, "cm": 100.0, "mm": 1000.0}
    if length_unit not in per_m:
        raise ValueError(f"length_unit must be one of {sorted(per_m)}, got {length_unit!r}")
    return np.arange(0, 2001) * 1e-4 * per_m[length_unit]


@dataclass(frozen=True)
class PaperFit:
    a_per_m: float  # the paper's curvature of the best candidate
    sag_m: float
    sag_ratio: float  # sag / horizontal span
    fitness: float  # J(a*)
    curve_px: np.ndarray  # (N, 2) ideal-image curve of a*, x/y (distorted if dist != 0)
    grid_ratio: np.ndarray  # searched sag/span ratios
    grid_fitness: np.ndarray  # J at each
    best_index: int
    n_columns: int
    evidence_px: int  # pixels whose evidence was computed
    ends_px: np.ndarray
    timings_s: dict


@jax.jit
@jax.jit
def _paper_span(camera, ends_px, ranges_m):
    # Jitted: run eagerly, the undistortion's Newton loop (a fori_loop over a
    # fresh closure) would compile again on every record.
    """(a per unit sag/span ratio, horizontal span S): sag = a dy^2/4 = ratio S."""
    _, y, _, _, _ = paper_plane_and_chord(camera, ends_px, ranges_m)
    _, S, _ = span_frame(ends_cam(camera, ends_px, ranges_m))
    return 4.0 * S / (y[1] - y[0]) ** 2, S


@jax.jit
def _rows_for(camera: Camera, ends_px, ranges_m, a_values, cols):
    return jax.vmap(lambda a: paper_image_rows(camera, ends_px, ranges_m, a, cols))(a_values)


@jax.jit
def _to_image(camera: Camera, cols, rows):
    """Ideal (pinhole) pixels -> pixels of the real, distorted camera."""
    xy = jnp.stack(
        [(cols - camera.cx_px) / camera.fx_px, (rows - camera.cy_px) / camera.fy_px], axis=-1
    )
    d = distort_normalized(camera, xy)
    return d[..., 0] * camera.fx_px + camera.cx_px, d[..., 1] * camera.fy_px + camera.cy_px


def fit_paper(
    gray: np.ndarray,
    camera: Camera,
    ends_px: np.ndarray,
    ranges_m: np.ndarray,
    *,
    grid_ratio: np.ndarray | None = None,
    grid_a_per_m: np.ndarray | None = None,
    chunk: int = 128,
) -> PaperFit:
    """Grid search of the paper (see module docstring). Give at most one grid."""
    ends = jnp.asarray(ends_px, jnp.float64)
    ranges = jnp.asarray(ranges_m, jnp.float64)
    a_per_ratio, S = (float(v) for v in _paper_span(camera, ends, ranges))
    if grid_a_per_m is not None:
        a_values = np.asarray(grid_a_per_m, np.float64)
        ratios = a_values / a_per_ratio
    else:
        ratios = DEFAULT_RATIO_GRID if grid_ratio is None else np.asarray(grid_ratio, np.float64)
        a_values = ratios * a_per_ratio
    import time

    t_start = time.perf_counter()
    H, W = gray.shape
    x_lo, x_hi = np.sort(np.asarray(ends_px)[:, 0])
    cols = np.arange(int(np.ceil(x_lo)), int(np.floor(x_hi)) + 1, dtype=np.float64)
    n_cols = len(cols)
    # Fixed shapes for jit: columns padded (last column repeated) to the image
    # width's bucket (a power of two >= 1024: 2-25 MP photos share 2048, 4096
    # or 8192 columns), a-chunks to `chunk`.
    n_cols_pad = ev.bucket_px(W, 1024)
    cols_pad = np.concatenate([cols, np.full(n_cols_pad - n_cols, cols[-1])])
    distorted = camera.has_distortion

    def pixels(a_chunk):
        n_a = len(a_chunk)
        a_pad = (
            np.concatenate([a_chunk, np.full(chunk - n_a, a_chunk[-1])]) if n_a < chunk else a_chunk
        )
        rows = _rows_for(camera, ends, ranges, jnp.asarray(a_pad), jnp.asarray(cols_pad))
        if distorted:
            c, r = _to_image(camera, jnp.broadcast_to(jnp.asarray(cols_pad), rows.shape), rows)
            r, c = np.asarray(r)[:n_a, :n_cols], np.asarray(c)[:n_a, :n_cols]
            return np.rint(r).astype(np.int64), np.rint(c).astype(np.int64)
        r = np.asarray(rows)[:n_a, :n_cols]
        return np.rint(r).astype(np.int64), np.broadcast_to(cols.astype(np.int64), r.shape)

    # Rows are linear in a (b, c are), so the extreme grid values bound the band
    # the candidates can visit: compute the evidence only there.
    ext_r, ext_c = pixels(a_values[[0, -1]])
    T = ev.TILE_PX
    rr, cc = np.clip(ext_r, 0, H - 1), np.clip(ext_c, 0, W - 1)
    tile_x = np.concatenate([cc[0] // T, cc[1] // T])
    r_min = np.tile(np.minimum(rr[0], rr[1]), 2)
    r_max = np.tile(np.maximum(rr[0], rr[1]), 2)
    keys = []
    for ix in np.unique(tile_x):
        sel = tile_x == ix
        for iy in range(int(r_min[sel].min()) // T, int(r_max[sel].max()) // T + 1):
            keys.append((iy, int(ix)))
    keys_arr = np.array(keys, np.int64).reshape(-1, 2)
    keys_arr = keys_arr[(keys_arr[:, 1] >= 0) & (keys_arr[:, 1] * T < W)]
    t_ev = time.perf_counter()
    G = ev.build_tiled_map(gray, keys_arr, ev.paper_response, ev.PAPER_MARGIN_PX)
    t_ev = time.perf_counter() - t_ev

    J = np.zeros(len(a_values))
    for i in range(0, len(a_values), chunk):
        r, c = pixels(a_values[i : i + chunk])
        J[i : i + chunk] = G.lookup_int(r, c).sum(axis=1)
    best = int(np.argmax(J))
    a_best = float(a_values[best])
    # The curve of a*, one point per image column, computed on the padded
    # columns' shape (no retrace) and cut back to W points.
    dense_cols = np.linspace(x_lo, x_hi, W)
    dense_pad = jnp.asarray(np.concatenate([dense_cols, np.full(n_cols_pad - W, x_hi)]))
    rows_best = _rows_for(camera, ends, ranges, jnp.full(chunk, a_best), dense_pad)
    if distorted:
        cx_, ry_ = _to_image(camera, jnp.broadcast_to(dense_pad, rows_best.shape), rows_best)
        curve = np.stack([np.asarray(cx_)[0, :W], np.asarray(ry_)[0, :W]], axis=1)
    else:
        curve = np.stack([dense_cols, np.asarray(rows_best)[0, :W]], axis=1)
    t_total = time.perf_counter() - t_start
    return PaperFit(
        timings_s={"evidence": t_ev, "search": t_total - t_ev},
        a_per_m=a_best,
        sag_m=float(ratios[best] * S),
        sag_ratio=float(ratios[best]),
        fitness=float(J[best]),
        curve_px=curve,
        grid_ratio=ratios,
        grid_fitness=J,
        best_index=best,
        n_columns=len(cols),
        evidence_px=G.covered_px,
        ends_px=np.asarray(ends_px, np.float64),
    )
