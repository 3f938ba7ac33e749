"""Evidence maps: where in the image does a thin wire run?

Two responses, both computed with OpenCV on float32 crops:

- `paper_response`: the paper's oriented filter bank (eq. 17). Thirteen
  rotations (0, 15, ..., 180 degrees) of a 3 x 11 kernel with rows
  (-1 x 11), (2 x 11), (-1 x 11); G = max over angles of |F * I|. It answers a
  step edge of height H as strongly as a one-pixel line of contrast H/2, so
  horizon, roof and table edges compete with the wire.
- `ridge_response`: the project's default. Scale-normalised Hessian ridge
  strength minus a gradient penalty: on a thin line the gradient vanishes at
  the centre while the second derivative peaks; beside a step edge both are
  large, and the penalty (weight 2, see `_EDGE_WEIGHT`) cancels the
  second-derivative lobes of the edge almost entirely (residual < 3 % of the
  edge's lobe height). Both polarities (dark wire on sky, bright thread on a
  dark wall) respond.

Large photos are never filtered whole. `TiledMap` holds the response on the
square tiles (64 px) that a band around the candidate curves touches, each
with a one-pixel apron so bilinear sampling never crosses a tile; an index
grid maps image tiles to stored tiles (0 = a shared all-zero tile). The tile
array is padded to a power of two so that jit sees few distinct shapes.

Shapes that jitted code sees are bucketed (`bucket_px`): the index grid sent
to the device is padded with zeros (slot 0, the all-zero tile) to at least
128 x 128 tiles, one shape for every photo up to 8192 px a side, and a dense
map is zero-padded with its own size passed along (`sample_dense`'s
`shape_px`), so photos of different sizes share one compiled computation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import jax.numpy as jnp
import numpy as np

from . import _aot

TILE_PX = 64
_APRON = 1
_EDGE_WEIGHT = 2.0
# The index grid on the device: 128 x 128 tiles (64 KB of int32) hold a photo
# of up to 8192 x 8192 px, so 2-25 MP photos of any size or orientation share
# one shape; a larger photo gets the next power of two.
INDEX_MIN_TILES = 128


def bucket_px(n: int, minimum: int) -> int:
    """The size jitted code sees for an axis of length `n`: the smallest
    power of two >= max(n, minimum)."""
    return 1 << max(int(n) - 1, int(minimum) - 1, 0).bit_length()


def pad_to(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`a` zero-padded at the high end of each axis to `shape`."""
    return np.pad(a, [(0, s - n) for s, n in zip(shape, a.shape, strict=True)])

# ----------------------------------------------------------------------------
# The paper's filter bank (eq. 17).


def paper_kernels() -> list[np.ndarray]:
    """The 13 oriented 11 x 11 kernels: the 3 x 11 line kernel rotated by
    0, 15, ..., 180 degrees (bilinear rotation, then the mean removed so that
    each stays blind to flat regions as the unrotated one is)."""
    base = np.zeros((11, 11), np.float32)
    base[4, :], base[5, :], base[6, :] = -1.0, 2.0, -1.0
    out = []
    for theta in range(0, 181, 15):
        R = cv2.getRotationMatrix2D((5.0, 5.0), float(theta), 1.0)
        k = cv2.warpAffine(base, R, (11, 11), flags=cv2.INTER_LINEAR, borderValue=0.0)
        support = np.abs(k) > 1e-6
        k[support] -= k[support].mean()
        out.append(k)
    return out


_PAPER_KERNELS = None


def paper_response(gray: np.ndarray) -> np.ndarray:
    """G(u, v) = max_theta |F_theta * I| (eq. 17) on a float32 image."""
    global _PAPER_KERNELS
    if _PAPER_KERNELS is None:
        _PAPER_KERNELS = paper_kernels()
    img = np.ascontiguousarray(gray, np.float32)
    out = np.zeros_like(img)
    for k in _PAPER_KERNELS:
        # filter2D correlates; the kernels are point-symmetric, so this is convolution.
        np.maximum(
            out, np.abs(cv2.filter2D(img, cv2.CV_32F, k, borderType=cv2.BORDER_REFLECT)), out=out
        )
    return out


PAPER_MARGIN_PX = 6


# ----------------------------------------------------------------------------
# The project's ridge response.


def _gauss_kernels(sigma: float):
    r = max(2, int(math.ceil(3.5 * sigma)))
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    g /= g.sum()
    g1 = -x / sigma**2 * g
    g2 = (x**2 / sigma**4 - 1.0 / sigma**2) * g
    # Remove the DC of the second derivative so flat regions give exactly 0.
    g2 -= g2.mean()
    return [np.asarray(v, np.float32) for v in (g, g1, g2)], r


def _gauss_derivatives(gray: np.ndarray, sigma_px: float):
    """(Ixx, Iyy, Ixy, Ix, Iy) float32: Gaussian derivatives of `gray` at
    `sigma_px` (reflected borders), fresh arrays the caller may overwrite."""
    (g, g1, g2), _ = _gauss_kernels(sigma_px)
    img = np.ascontiguousarray(gray, np.float32)
    b = cv2.BORDER_REFLECT
    return (
        cv2.sepFilter2D(img, cv2.CV_32F, g2, g, borderType=b),
        cv2.sepFilter2D(img, cv2.CV_32F, g, g2, borderType=b),
        cv2.sepFilter2D(img, cv2.CV_32F, g1, g1, borderType=b),
        cv2.sepFilter2D(img, cv2.CV_32F, g1, g, borderType=b),
        cv2.sepFilter2D(img, cv2.CV_32F, g, g1, borderType=b),
    )


def line_derivatives(gray: np.ndarray, sigma_px: float) -> np.ndarray:
    """(4, H, W) float32: the scale-normalised Hessian (sigma^2 Ixx, sigma^2
    Ixy, sigma^2 Iyy) and the edge penalty (`_EDGE_WEIGHT` sigma |grad I|)
    of `ridge_response`, kept apart so that the line strength ACROSS a given
    direction can be read off: for a unit normal n it is
    max(0, |n^T H n| - penalty), the ridge response restricted to lines that
    run along the curve (`_refine.OrientedMaps`). For small images (the
    reduced photo): it holds five full-size images at once."""
    Ixx, Iyy, Ixy, Ix, Iy = _gauss_derivatives(gray, sigma_px)
    s = float(sigma_px)
    grad = cv2.magnitude(Ix, Iy)
    return np.stack([s * s * Ixx, s * s * Ixy, s * s * Iyy, _EDGE_WEIGHT * s * grad])


def ridge_margin_px(sigma_px: float) -> int:
    return _gauss_kernels(sigma_px)[1] + 1


def ridge_response(gray: np.ndarray, sigma_px: float, edge_weight: float = _EDGE_WEIGHT) -> np.ndarray:
    """Thin-line strength at scale `sigma_px`, in gray levels, >= 0.

    R = max(0, sigma^2 * max(lambda_max, -lambda_min) - w * sigma * |grad I|)
    with lambda the Hessian eigenvalues and w = 2. For a line of integrated
    contrast m (gray level x px) and width << sigma the centre value is
    ~0.4 m / sigma.

    `edge_weight=0` gives the plain Hessian line strength: no edge penalty
    and no clipping, so a line's response is a smooth, symmetric bump (the
    penalty's |grad I| term puts a cusp at the line centre and clips its
    flanks to 0) -- what sub-pixel localisation needs.
    """
    Ixx, Iyy, Ixy, Ix, Iy = _gauss_derivatives(gray, sigma_px)
    # max(lambda_max, -lambda_min) = disc + |trace / 2|, with
    # disc = sqrt(((Ixx - Iyy) / 2)^2 + Ixy^2). OpenCV's element-wise ops are
    # multithreaded; writing each result over an input it no longer needs
    # (dst=) keeps the working set at the five derivative images: on a
    # multi-megapixel image every fresh temporary costs page faults.
    s = float(sigma_px)
    half = np.float32(0.5)
    diff = cv2.subtract(Ixx, Iyy)
    diff *= half
    disc = cv2.magnitude(diff, Ixy, diff)
    half_tr = cv2.add(Ixx, Iyy, dst=Ixx)
    half_tr *= half
    half_tr = cv2.absdiff(half_tr, 0.0, dst=half_tr)
    grad = cv2.magnitude(Ix, Iy, Ix)
    strength = cv2.add(disc, half_tr, dst=disc)
    if edge_weight == 0:
        return cv2.multiply(strength, s * s, dst=strength)
    r = cv2.addWeighted(strength, s * s, grad, -edge_weight * s, 0.0, dst=strength)
    return cv2.max(r, 0.0, dst=r)


# ----------------------------------------------------------------------------
# Tiled maps.


@dataclass(frozen=True)
class TiledMap:
    """A response map stored only on selected tiles (see module docstring).

    `index[iy, ix]` is the slot in `tiles` of image tile (iy, ix) or 0;
    `tiles[s]` covers image pixels [iy*T - 1, iy*T + T + 1) x [ix*T - 1, ...).
    """

    index: np.ndarray  # int32 (n_tiles_y, n_tiles_x)
    tiles: np.ndarray  # float32 (n_slots, T + 2, T + 2)
    tile_px: int
    n_used: int

    def arrays(self):
        """(index, tiles) on the device, the index zero-padded to `bucket_px`
        (`INDEX_MIN_TILES`): a padded entry is slot 0, which reads 0 exactly as
        a point off the grid does (`sample_tiled`)."""
        ny, nx = self.index.shape
        shape = (bucket_px(ny, INDEX_MIN_TILES), bucket_px(nx, INDEX_MIN_TILES))
        return _aot.to_device(pad_to(self.index, shape)), _aot.to_device(self.tiles)

    def lookup_int(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Values at integer pixels (NumPy); 0 outside the image or stored tiles."""
        T = self.tile_px
        ny, nx = self.index.shape
        iy, ix = rows // T, cols // T
        inside = (rows >= 0) & (cols >= 0) & (iy < ny) & (ix < nx)
        iy_c, ix_c = np.where(inside, iy, 0), np.where(inside, ix, 0)
        slot = np.where(inside, self.index[iy_c, ix_c], 0)
        # Outside points read slot 0 (all zero) at a clamped, valid position.
        ly = np.where(inside, rows - iy_c * T, 0) + _APRON
        lx = np.where(inside, cols - ix_c * T, 0) + _APRON
        return self.tiles[slot, ly, lx] * inside

    @property
    def covered_px(self) -> int:
        return self.n_used * self.tile_px**2


def tiles_near_points(
    points_px: np.ndarray, band_px: float, image_shape: tuple[int, int], tile_px: int = TILE_PX
) -> np.ndarray:
    """Unique (iy, ix) of the tiles within `band_px` of any point (N x 2, x/y), row-major.

    Each point is shifted over a grid of offsets half a tile apart (so no tile
    the band crosses is skipped) and the tiles hit are marked in a boolean
    tile grid: no sort of the (points x offsets) keys, which on a 25 MP photo
    costs more than the filtering it selects.
    """
    H, W = image_shape
    ny, nx = -(-H // tile_px), -(-W // tile_px)
    pts = np.asarray(points_px, np.float64).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    offs = np.arange(-band_px, band_px + tile_px * 0.5, tile_px * 0.5)
    offs = np.append(offs[offs < band_px], band_px)
    x = (pts[:, 0, None] + offs[None, :])[:, :, None]  # point, dx, (dy)
    y = (pts[:, 1, None] + offs[None, :])[:, None, :]  # point, (dx), dy
    x, y = np.broadcast_arrays(x, y)
    ok = (x >= 0) & (y >= 0) & (x <= W - 1) & (y <= H - 1)
    hit = np.zeros((ny, nx), bool)
    hit[(y[ok] // tile_px).astype(np.int64), (x[ok] // tile_px).astype(np.int64)] = True
    return np.argwhere(hit).astype(np.int64)


def build_tiled_map(
    gray: np.ndarray,
    keys: np.ndarray,
    response: Callable[[np.ndarray], np.ndarray],
    margin_px: int,
    tile_px: int = TILE_PX,
    min_slots: int = 0,
) -> TiledMap:
    """Evaluate `response` on the tiles `keys` of `gray` (with `margin_px` of
    image context around each, so tile borders match a whole-image filter)."""
    if len(keys) == 0:
        keys = np.zeros((0, 2), np.int64)
    H, W = gray.shape
    ny, nx = -(-H // tile_px), -(-W // tile_px)
    n = len(keys)
    # Slot 0 stays all-zero. Power-of-two slot counts (at least `min_slots`)
    # keep the number of distinct array shapes, hence jit traces, small.
    n_slots = 1 << int(math.ceil(math.log2(max(n + 1, min_slots, 2))))
    tiles = np.zeros((n_slots, tile_px + 2 * _APRON, tile_px + 2 * _APRON), np.float32)
    index = np.zeros((ny, nx), np.int32)
    # Process tiles row by row in horizontal runs: one filter call per run keeps
    # OpenCV's per-call overhead off the hot path.
    keys = np.asarray(keys, np.int64).reshape(-1, 2)
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    keys = keys[order]
    slot = 1
    i = 0
    m = margin_px + _APRON
    while i < n:
        iy, ix0 = keys[i]
        j = i
        while j + 1 < n and keys[j + 1, 0] == iy and keys[j + 1, 1] == keys[j, 1] + 1:
            j += 1
        ix1 = keys[j, 1]
        y0, y1 = iy * tile_px - m, (iy + 1) * tile_px + m
        x0, x1 = ix0 * tile_px - m, (ix1 + 1) * tile_px + m
        crop = _crop_reflect(gray, y0, y1, x0, x1)
        resp = response(crop)
        for ix in range(ix0, ix1 + 1):
            oy = margin_px
            ox = (ix - ix0) * tile_px + margin_px
            tiles[slot] = resp[oy : oy + tile_px + 2 * _APRON, ox : ox + tile_px + 2 * _APRON]
            index[iy, ix] = slot
            slot += 1
        i = j + 1
    return TiledMap(index=index, tiles=tiles, tile_px=tile_px, n_used=n)


def _crop_reflect(img: np.ndarray, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    """img[y0:y1, x0:x1] with reflected borders where the window leaves the image."""
    H, W = img.shape
    cy0, cy1, cx0, cx1 = max(y0, 0), min(y1, H), max(x0, 0), min(x1, W)
    crop = img[cy0:cy1, cx0:cx1]
    pads = (cy0 - y0, y1 - cy1, cx0 - x0, x1 - cx1)
    if any(pads):
        crop = cv2.copyMakeBorder(np.ascontiguousarray(crop), *pads, cv2.BORDER_REFLECT)
    return crop


# ----------------------------------------------------------------------------
# Sub-pixel sampling in JAX (differentiable in the point positions).


def _bilinear(img, x, y, h, w):
    """Bilinear samples of img[..., :h, :w] (h, w may be traced)."""
    x0 = jnp.floor(x)
    y0 = jnp.floor(y)
    fx, fy = x - x0, y - y0
    x0i = jnp.clip(x0.astype(jnp.int32), 0, w - 2)
    y0i = jnp.clip(y0.astype(jnp.int32), 0, h - 2)
    v00 = img[..., y0i, x0i]
    v01 = img[..., y0i, x0i + 1]
    v10 = img[..., y0i + 1, x0i]
    v11 = img[..., y0i + 1, x0i + 1]
    return (v00 * (1 - fx) + v01 * fx) * (1 - fy) + (v10 * (1 - fx) + v11 * fx) * fy


def sample_dense(img: jnp.ndarray, pts_px: jnp.ndarray, shape_px=None) -> jnp.ndarray:
    """Bilinear samples of a dense map at points (N x 2, x/y); 0 outside.

    `shape_px` (h, w), possibly traced: the map's own size when `img` is that
    map zero-padded (`pad_to`); samples then never read the padding."""
    h, w = img.shape if shape_px is None else (shape_px[0], shape_px[1])
    x, y = pts_px[:, 0], pts_px[:, 1]
    inside = (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
    return jnp.where(inside, _bilinear(img, x, y, h, w), 0.0)


def sample_tiled(index: jnp.ndarray, tiles: jnp.ndarray, pts_px: jnp.ndarray) -> jnp.ndarray:
    """Bilinear samples of a `TiledMap` (as `arrays()`) at points; 0 off-map."""
    T = tiles.shape[-1] - 2 * _APRON
    ny, nx = index.shape
    x, y = pts_px[:, 0], pts_px[:, 1]
    ixf, iyf = jnp.floor(x / T), jnp.floor(y / T)
    inside = (ixf >= 0) & (iyf >= 0) & (ixf < nx) & (iyf < ny)
    ix = jnp.clip(ixf.astype(jnp.int32), 0, nx - 1)
    iy = jnp.clip(iyf.astype(jnp.int32), 0, ny - 1)
    slot = index[iy, ix]
    lx = x - ix * T + _APRON
    ly = y - iy * T + _APRON
    x0 = jnp.floor(lx)
    y0 = jnp.floor(ly)
    fx, fy = lx - x0, ly - y0
    x0i = jnp.clip(x0.astype(jnp.int32), 0, T + 2 * _APRON - 2)
    y0i = jnp.clip(y0.astype(jnp.int32), 0, T + 2 * _APRON - 2)
    v00 = tiles[slot, y0i, x0i]
    v01 = tiles[slot, y0i, x0i + 1]
    v10 = tiles[slot, y0i + 1, x0i]
    v11 = tiles[slot, y0i + 1, x0i + 1]
    val = (v00 * (1 - fx) + v01 * fx) * (1 - fy) + (v10 * (1 - fx) + v11 * fx) * fy
    return jnp.where(inside & (slot > 0), val, 0.0)
