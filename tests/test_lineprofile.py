"""One line or two (`sagjax._lineprofile`) on synthetic 1-D profiles: a lone
line of the photo's line-spread width, two such lines 1, 1.5, 2 and 3 widths
apart, and a lone wide wire, with Gaussian noise (seeded)."""

from __future__ import annotations

import numpy as np
import pytest

from sagjax import _conductor as C
from sagjax import _lineprofile as L
from sagjax import _refine as RF

WIDTH_PX = 1.0
OFFSETS_PX = np.arange(-6.0, 6.0 + 1e-9, RF.MERGE_STEP_PX)  # as the pipeline samples
SAMPLES_PER_PX = 1.0 / RF.MERGE_STEP_PX
NOISE_GRAY = 1.0
# The pipeline's settings: free blur width, the single line may be a bar.
PIPELINE = dict(
    width_factors=RF.MERGE_WIDTH_FACTORS,
    bar_factors=RF.MERGE_BAR_FACTORS,
    shape_tol=RF.MERGE_SHAPE_TOL,
)


def profile(centres_px, amp=-10.0, width_px=WIDTH_PX, bar_px=0.0, bg=(120.0, 0.4)):
    p = bg[0] + bg[1] * OFFSETS_PX
    for c in np.atleast_1d(centres_px):
        p = p + amp * L.line_design(OFFSETS_PX, [c], width_px, bar_px)[:, 2]
    return p


def trials(centres_px, n=20, seed=0, settings=None, **kw):
    rng = np.random.default_rng(seed)
    clean = profile(centres_px, **kw)
    return [
        L.merge_test(
            OFFSETS_PX,
            clean + rng.normal(0.0, NOISE_GRAY, clean.shape),
            NOISE_GRAY,
            WIDTH_PX,
            SAMPLES_PER_PX,
            **(settings or {}),
        )
        for _ in range(n)
    ]


def merged(tests) -> np.ndarray:
    return C.merged_segments(tests)


def test_fits_recover_noise_free_lines():
    one = L.fit_one_line(OFFSETS_PX, profile(0.3), WIDTH_PX)
    assert one.centres_px[0] == pytest.approx(0.3, abs=1e-9)
    assert one.amplitudes[0] == pytest.approx(-10.0, rel=1e-6)
    assert one.background == pytest.approx([120.0, 0.4], rel=1e-6)
    assert one.rss < 1e-12
    two = L.fit_two_lines(OFFSETS_PX, profile([-0.8, 1.2]), WIDTH_PX)
    assert two.centres_px == pytest.approx([-0.8, 1.2], abs=1e-9)
    assert two.rss < 1e-12
    bar = L.fit_one_line(OFFSETS_PX, profile(0.0, bar_px=2.0), WIDTH_PX, None, [0.0, 1.0, 2.0])
    assert bar.bar_px == 2.0 and bar.rss < 1e-12


def test_a_lone_line_is_one_line():
    # The chi-square drop of the two-line fit on a lone line stays far below
    # the threshold: the second line only fits noise.
    for amp in (-10.0, -40.0, 25.0):  # dark and bright lines, faint and strong
        ts = trials(0.2, amp=amp, seed=int(abs(amp)))
        assert max(t.delta_chi2 for t in ts) < 0.5 * C.MERGE_DELTA_CHI2, amp
        ts = trials(0.2, amp=amp, seed=int(abs(amp)), settings=PIPELINE)
        assert not merged(ts).any(), amp


def test_a_lone_wide_wire_is_one_line():
    # A wire 2.5 blur widths wide (flat-topped profile) is not two lines: two
    # thin lines would fit it better than one thin line, but not better
    # than a blurred bar.
    ts = trials(0.0, amp=-30.0, bar_px=2.5, seed=4, settings=PIPELINE)
    assert not merged(ts).any()
    thin_only = trials(0.0, amp=-30.0, bar_px=2.5, seed=4)
    assert np.median([t.delta_chi2 for t in thin_only]) > C.MERGE_DELTA_CHI2


@pytest.mark.parametrize("sep_widths", [1.5, 2.0, 3.0])
def test_two_lines_apart_by_1_5_to_3_widths_are_two(sep_widths):
    # Contrast 20 gray in noise 1 per sample (a segment's mean profile of a
    # faint wire); the width known: from 1.5 widths apart the pair is
    # clearly two lines, found within a quarter width of where they are.
    c = np.array([-0.5, 0.5]) * sep_widths * WIDTH_PX + 0.3
    ts = trials(c, amp=-20.0, seed=int(10 * sep_widths))
    assert min(t.delta_chi2 for t in ts) > C.MERGE_DELTA_CHI2
    assert np.median([t.separation_widths for t in ts]) == pytest.approx(sep_widths, abs=0.25)
    assert min(t.minor_share for t in ts) > 0.5
    # The curve (offset 0) lies between them, on neither.
    assert np.median([t.curve_off_widths for t in ts]) == pytest.approx(
        0.5 * sep_widths - 0.3, abs=0.25
    )


def test_two_lines_one_width_apart_look_like_one():
    # One width apart the pair is one slightly wider line: not resolved.
    ts = trials([-0.5, 0.5], amp=-20.0, seed=1)
    assert np.median([t.delta_chi2 for t in ts]) < C.MERGE_DELTA_CHI2


def test_the_rule_calls_a_blend_between_two_lines_3_widths_apart():
    # Width unknown (free, bar allowed), contrast 30: the curve between two
    # lines 3 widths apart is called a blend in at least 80 % of noise
    # draws (a single segment; the pipeline sees 16); on one of them, never.
    between = trials([-1.5, 1.5], amp=-30.0, seed=5, settings=PIPELINE)
    assert merged(between).mean() >= 0.8
    on_one = trials([0.0, 3.0], amp=-30.0, seed=6, settings=PIPELINE)
    assert not merged(on_one).any()


def test_a_segment_without_profile_is_skipped():
    prof = np.stack([profile(0.0), np.full(len(OFFSETS_PX), np.nan)])
    out = L.segment_merge_tests(OFFSETS_PX, prof, np.array([1.0, 1.0]), WIDTH_PX, SAMPLES_PER_PX)
    assert out[0] is not None and out[1] is None
