"""The gray matched filter that sees a faint wire where the ridge map does not
(`sagjax._matched`, used by `_refine.with_matched_segments`)."""

import numpy as np
import pytest

from sagjax import _matched as mt
from sagjax._refine import N_SEGMENTS, ON_TOL_WIDTHS, segment_of, stations_along

W, H = 900, 300
LSF_STD_PX = 1.2


def _curve(y0: float, sag_px: float = 30.0) -> np.ndarray:
    x = np.linspace(50.0, 850.0, 801)
    t = (x - 50.0) / 800.0
    return np.stack([x, y0 + 4.0 * sag_px * t * (1.0 - t)], axis=1)


def _photo(contrast: float, seed: int, y0: float = 120.0, noise: float = 4.0) -> np.ndarray:
    """A wire of Gaussian cross-profile (std LSF_STD_PX) `contrast` gray
    levels above a flat sky, in white noise of std `noise`."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    t = (xx - 50.0) / 800.0
    centre = y0 + 4.0 * 30.0 * t * (1.0 - t)
    img = 100.0 + contrast * np.exp(-0.5 * ((yy - centre) / LSF_STD_PX) ** 2)
    return (img + rng.normal(0.0, noise, img.shape)).astype(np.float32)


def _z(gray: np.ndarray, curve: np.ndarray) -> np.ndarray:
    pts, normals, tf, _ = stations_along(curve, 1.0, None)
    return mt.segment_z(gray, pts, normals, segment_of(tf), N_SEGMENTS, LSF_STD_PX)


def test_a_faint_wire_stands_out_in_every_segment_and_peaks_on_the_curve():
    # Contrast 4 gray in noise 4: a station's SNR ~1.5 (the template's gain
    # ~1.46), ~50 stations per segment: z ~8 (noise and the null's own
    # scatter move it by ~1.5).
    z = _z(_photo(4.0, seed=1), _curve(120.0))
    assert np.all(z[:, mt.NEAR_STEPS] >= mt.MATCHED_Z_MIN)
    assert np.all(np.abs(np.argmax(z, axis=1) - mt.NEAR_STEPS) <= 2)


@pytest.mark.parametrize("seed", range(4))
def test_noise_alone_stays_under_the_threshold(seed):
    z = _z(_photo(0.0, seed=10 + seed), _curve(120.0))
    # 16 segments x 4 photos: a 3e-5 tail gives none; allow one for the
    # robust null's own scatter (40 curves per side).
    assert np.sum(z[:, mt.NEAR_STEPS] >= mt.MATCHED_Z_MIN) <= 1


def test_segments_added_only_where_empty_on_the_line_and_of_the_wire_polarity():
    gray = _photo(4.0, seed=2)
    on_curve = _z(gray, _curve(120.0))
    seen = np.zeros(N_SEGMENTS, bool)
    seen[:4] = True  # the station map saw the first four
    empty = ~seen
    added = mt.matched_segments(on_curve, seen, empty, ON_TOL_WIDTHS)
    assert added[4:].all() and not added[:4].any()
    # A wire seen nowhere by the station map: no polarity, nothing added.
    assert not mt.matched_segments(on_curve, np.zeros(N_SEGMENTS, bool), empty, 1.0).any()
    # A dark wire: the polarity follows the seen segments, not the sign of z.
    dark = _z(200.0 - gray, _curve(120.0))
    assert mt.matched_segments(dark, seen, empty, ON_TOL_WIDTHS)[4:].all()
    # A curve on the wire in its first four segments and 2.5 line-spread
    # stds beside it beyond: there the filter sees the wire's flank, whose
    # peak lies off the curve, and (the template being zero-mean) a trough
    # of the other polarity on it: nothing added.
    beside = _z(gray, _curve(120.0 + 2.5 * LSF_STD_PX))
    leaving = np.concatenate([on_curve[:4], beside[4:]])
    assert not mt.matched_segments(leaving, seen, empty, ON_TOL_WIDTHS).any()
    # 1.4 stds beside, the filter still answers >= MATCHED_Z_MIN on the curve
    # in some segments, but its peak lies 1.4 stds off: not on the line.
    near = _z(gray, _curve(120.0 + 1.4 * LSF_STD_PX))
    assert (near[4:, mt.NEAR_STEPS] >= mt.MATCHED_Z_MIN).any()
    leaving = np.concatenate([on_curve[:4], near[4:]])
    assert not mt.matched_segments(leaving, seen, empty, ON_TOL_WIDTHS).any()
