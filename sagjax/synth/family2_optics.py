"""Optics and sensor of the second scene family.

The point-spread function (a truncated 2-D Cauchy, whose line-spread function
is a Lorentzian, or a defocus disc convolved with a Gaussian), the pixel
kernel that blurs the backdrop, the analytic cross profile of a wire of any
width (`_ProfileTable`: the line-spread function convolved with the wire's
width and the pixel aperture) drawn at each pixel's exact distance to the
projected centreline (`_wire_alpha`), and the sensor: signal-dependent,
spatially correlated noise, chroma noise, JPEG.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from .family2 import Family2Spec


def _psf_radial(spec: Family2Spec, r: np.ndarray) -> np.ndarray:
    """Unnormalised PSF at radius r (px) before truncation."""
    if spec.lsf == "cauchy":
        g = max(spec.lsf_gamma_px, 0.05)
        # A 2-D Cauchy whose line-spread function is a Lorentzian of HWHM g.
        return (1.0 + (r / g) ** 2) ** -1.5
    rho = max(spec.defocus_radius_px, 0.05)
    return (r <= rho).astype(np.float64)  # the disc; the Gaussian is applied after


def _psf_reach_px(spec: Family2Spec) -> float:
    if spec.lsf == "cauchy":
        return 6.0 * spec.lsf_gamma_px + 1.0
    return spec.defocus_radius_px + 3.5 * spec.lsf_sigma_px + 1.0


def _psf_fine(spec: Family2Spec, step: float = 1.0 / 9.0) -> tuple[np.ndarray, float]:
    """The PSF on a fine grid (`step` px: an odd number of samples per pixel,
    so that a pixel's box is symmetric about its centre), truncated at its
    reach and normalised, with the disc's Gaussian applied; (kernel, step)."""
    R = _psf_reach_px(spec)
    n = int(math.ceil(R / step))
    x = np.arange(-n, n + 1) * step
    X, Y = np.meshgrid(x, x)
    r = np.hypot(X, Y)
    k = _psf_radial(spec, r) * (r <= R)
    if spec.lsf == "disc" and spec.lsf_sigma_px > 0:
        k = cv2.GaussianBlur(k, (0, 0), spec.lsf_sigma_px / step)
    return k / k.sum(), step


def psf_kernel(spec: Family2Spec) -> np.ndarray:
    """The PSF as a pixel kernel (odd square, sums to 1): the fine PSF
    integrated over each pixel's area (so a pixel-sized feature blurs exactly
    as the analytic wire profile does)."""
    k, step = _psf_fine(spec)
    f = int(round(1.0 / step))
    n = k.shape[0]
    half = (n // 2) // f + 1
    size = 2 * half + 1
    pad = size * f - n
    kp = np.pad(k, ((pad // 2, pad - pad // 2),) * 2)
    out = kp.reshape(size, f, size, f).sum(axis=(1, 3))
    return (out / out.sum()).astype(np.float32)


@dataclass(frozen=True)
class _ProfileTable:
    """Cumulative of the line-spread function convolved with the pixel
    aperture: alpha(d, w) = F(d + w/2) - F(d - w/2) is the rendered profile
    of a wire of width w at distance d from its centreline."""

    x: np.ndarray
    cdf: np.ndarray
    reach_px: float
    lsf_fwhm_px: float

    @classmethod
    def of(cls, spec: Family2Spec) -> _ProfileTable:
        """The table of a second-family spec's optics."""
        k, step = _psf_fine(spec)
        return cls.from_lsf(k.sum(axis=0), step)  # line-spread function = marginal of the PSF

    @classmethod
    def gaussian(cls, sigma_px: float, step: float = 1.0 / 9.0) -> _ProfileTable:
        """The table of a Gaussian PSF (the first family's optics)."""
        s = max(float(sigma_px), 1e-3)
        n = int(math.ceil(5.0 * s / step)) + 1
        x = np.arange(-n, n + 1) * step
        return cls.from_lsf(np.exp(-0.5 * (x / s) ** 2), step)

    @classmethod
    def from_lsf(cls, lsf: np.ndarray, step: float) -> _ProfileTable:
        """From a line-spread function sampled symmetrically at `step` px
        (an odd number of samples per pixel)."""
        lsf = np.asarray(lsf, np.float64)
        lsf = lsf / lsf.sum()
        x = (np.arange(len(lsf)) - len(lsf) // 2) * step
        fwhm = _fwhm(x, lsf)
        box = np.ones(int(round(1.0 / step)))  # the pixel aperture, 1 px
        lsf_px = np.convolve(lsf, box / box.sum(), mode="full")
        xp = (np.arange(len(lsf_px)) - (len(lsf_px) - 1) / 2) * step
        # cumulative at the right edge of each sample's cell, 0 at the far left
        xc = np.concatenate([[xp[0] - 0.5 * step], xp + 0.5 * step])
        cdf = np.concatenate([[0.0], np.cumsum(lsf_px)])
        cdf = cdf / cdf[-1]
        return cls(xc, cdf, float(xc[-1]), fwhm)

    def alpha(self, d: np.ndarray, w: np.ndarray) -> np.ndarray:
        F = lambda z: np.interp(z, self.x, self.cdf, left=0.0, right=1.0)  # noqa: E731
        return F(d + 0.5 * w) - F(d - 0.5 * w)

    def fwhm_with_width(self, w: float) -> float:
        """FWHM (px) of the rendered profile of a wire of width w."""
        d = np.linspace(-self.reach_px - w, self.reach_px + w, 4001)
        return _fwhm(d, self.alpha(np.abs(d), w))


def _fwhm(x: np.ndarray, y: np.ndarray) -> float:
    """Full width at half maximum of a single-peaked sampled profile."""
    m = float(y.max())
    above = np.flatnonzero(y >= 0.5 * m)
    i0, i1 = above[0], above[-1]

    def cross(i, j):
        return x[i] + (0.5 * m - y[i]) * (x[j] - x[i]) / (y[j] - y[i])

    left = cross(i0 - 1, i0) if i0 > 0 else x[0]
    right = cross(i1, i1 + 1) if i1 < len(x) - 1 else x[-1]
    return float(right - left)


def _wire_alpha(
    px: np.ndarray, width_px: np.ndarray, s_m: np.ndarray, table: _ProfileTable, H: int, W: int
):
    """Pixels near a projected conductor and its profile there.

    `px` (n, 2) dense centreline samples (one visible run), `width_px` (n,)
    projected widths, `s_m` (n,) their span positions. Returns flat pixel
    indices (k,), alpha (k,) and the span position (k,) of each pixel's
    nearest centreline point. Distances are to a polyline through every
    ~3 px of the centreline (a chord 3 px long on a curve of radius >= 300 px
    departs from it by < 0.004 px)."""
    if len(px) < 2:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(px, axis=0), axis=1))])
    n_seg = max(1, int(math.ceil(arc[-1] / 3.0)))
    knots = np.interp(np.linspace(0.0, arc[-1], n_seg + 1), arc, np.arange(len(px)))
    i0 = np.floor(knots).astype(int).clip(0, len(px) - 2)
    f = (knots - i0)[:, None]
    P = px[i0] * (1 - f) + px[i0 + 1] * f
    Wd = width_px[i0] * (1 - f[:, 0]) + width_px[i0 + 1] * f[:, 0]
    S = s_m[i0] * (1 - f[:, 0]) + s_m[i0 + 1] * f[:, 0]
    p0, p1 = P[:-1], P[1:]
    mid = 0.5 * (p0 + p1)
    reach = table.reach_px + 0.5 * float(Wd.max())
    inside = (mid[:, 0] > -reach - 4) & (mid[:, 0] < W + reach + 3)
    inside &= (mid[:, 1] > -reach - 4) & (mid[:, 1] < H + reach + 3)
    idx = np.flatnonzero(inside)
    if len(idx) == 0:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    seg = p1 - p0
    L2 = np.maximum(np.sum(seg**2, 1), 1e-12)
    R = int(math.ceil(0.5 * math.sqrt(L2.max()) + reach + 1.0))
    oy, ox = np.mgrid[-R : R + 1, -R : R + 1]
    ox, oy = ox.ravel(), oy.ravel()
    base = np.rint(mid).astype(np.int64)
    chunk = max(1, 1_500_000 // len(ox))
    flats, dists, poss = [], [], []
    for c0 in range(0, len(idx), chunk):
        sl = idx[c0 : c0 + chunk]
        gx = base[sl, 0:1] + ox[None]
        gy = base[sl, 1:2] + oy[None]
        vx, vy = gx - p0[sl, 0:1], gy - p0[sl, 1:2]
        t = np.clip((vx * seg[sl, 0:1] + vy * seg[sl, 1:2]) / L2[sl, None], 0.0, 1.0)
        d = np.hypot(vx - t * seg[sl, 0:1], vy - t * seg[sl, 1:2])
        keep = (d <= reach) & (gx >= 0) & (gx < W) & (gy >= 0) & (gy < H)
        flats.append((gy * W + gx)[keep])
        dists.append(d[keep])
        # span position and width of the nearest point, interpolated along the chord
        poss.append(
            np.stack(
                [
                    (S[sl, None] + t * (S[sl + 1, None] - S[sl, None]))[keep],
                    (Wd[sl, None] + t * (Wd[sl + 1, None] - Wd[sl, None]))[keep],
                ],
                1,
            )
        )
    flat = np.concatenate(flats)
    dist = np.concatenate(dists)
    pos = np.concatenate(poss)
    order = np.lexsort((dist, flat))  # per pixel, nearest chord first
    flat, dist, pos = flat[order], dist[order], pos[order]
    first = np.concatenate([[True], flat[1:] != flat[:-1]])
    flat, dist, pos = flat[first], dist[first], pos[first]
    return flat, table.alpha(dist, pos[:, 1]), pos[:, 0]


def _grain(rng, H: int, W: int, cell_px: float) -> np.ndarray:
    """Band-limited image-space noise (H, W) float32, std about 1."""
    h, w = max(2, int(H / cell_px) + 2), max(2, int(W / cell_px) + 2)
    g = rng.standard_normal((h, w)).astype(np.float32)
    out = cv2.resize(g, (W, H), interpolation=cv2.INTER_CUBIC)
    return out / max(float(out[:: max(1, H // 64), :: max(1, W // 64)].std()), 1e-6)


def _vignette(H: int, W: int, k: float) -> np.ndarray:
    y = (np.arange(H, dtype=np.float32) - (H - 1) / 2) / (H / 2)
    x = (np.arange(W, dtype=np.float32) - (W - 1) / 2) / (W / 2)
    r2 = (x[None, :] ** 2 * (W / max(W, H)) ** 2) + (y[:, None] ** 2 * (H / max(W, H)) ** 2)
    return (1.0 - k * r2).astype(np.float32)


def _sensor2(canvas: np.ndarray, spec: Family2Spec, rng, gray_ref: float):
    """Signal-dependent luminance noise with correlated grain, chroma noise at
    half resolution, 8-bit, JPEG. Returns (decoded image, JPEG bytes, the
    gray noise std at the level `gray_ref`)."""
    H, W = canvas.shape[:2]
    lum = rng.standard_normal((H, W), dtype=np.float32)
    gain = 1.0
    if spec.grain_px > 0.05:
        lum = cv2.GaussianBlur(lum, (0, 0), spec.grain_px, dst=lum)
        k = cv2.getGaussianKernel(int(2 * math.ceil(4 * spec.grain_px) + 1), spec.grain_px)
        gain = float(np.sqrt(np.sum((k @ k.T) ** 2)))  # std of blurred unit white noise
        lum *= np.float32(1.0 / gain)
    gray_now = canvas if canvas.ndim == 2 else canvas @ np.array([0.114, 0.587, 0.299], np.float32)
    sigma = np.sqrt(
        np.float32(spec.read_noise) ** 2 + np.float32(spec.shot_noise) * np.clip(gray_now, 0, 255)
    )
    del gray_now
    lum *= sigma
    del sigma
    chroma_std = 0.0
    if canvas.ndim == 3:
        canvas += lum[..., None]
        del lum
        c = 0.6 * spec.read_noise
        small = rng.standard_normal(((H + 1) // 2, (W + 1) // 2, 3), dtype=np.float32) * np.float32(
            c
        )
        up = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)
        canvas += up
        # bilinear 2x upsampling keeps about 0.47 of the variance (pixel average)
        chroma_std = c * math.sqrt(0.47 * float(np.sum(np.array([0.114, 0.587, 0.299]) ** 2)))
        del up, small
    else:
        canvas += lum
        del lum
    np.clip(canvas, 0, 255, out=canvas)
    np.rint(canvas, out=canvas)
    img8 = canvas.astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img8, [cv2.IMWRITE_JPEG_QUALITY, int(spec.jpeg_quality)])
    if not ok:
        raise RuntimeError("OpenCV failed to encode the JPEG.")
    image = cv2.imdecode(buf, cv2.IMREAD_COLOR if spec.color else cv2.IMREAD_GRAYSCALE)
    noise_gray = math.sqrt(
        spec.read_noise**2 + spec.shot_noise * max(gray_ref, 0.0) + chroma_std**2
    )
    return image, buf.tobytes(), noise_gray
