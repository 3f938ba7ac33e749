"""One line or two (`sagjax._lineprofile`) on synthetic 1-D profiles: a lone
line of the photo's line-spread width, two such lines 1, 1.5, 2 and 3 widths
apart, and a lone wide wire, with Gaussian noise (seeded)."""

from __future__ import annotations

import dataclasses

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
    return noisy_tests(profile(centres_px, **kw), n, seed, settings)


def noisy_tests(clean, n, seed, settings=None):
    """`merge_test` on n noisy copies of the profile `clean` (seeded)."""
    rng = np.random.default_rng(seed)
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


def pair_trials(near_widths, sep_widths, minor_share=0.6, amp=-45.0, n=20, seed=0):
    """Two lines `sep_widths` apart, the stronger `near_widths` from the curve
    (offset 0) on its negative side, the weaker `minor_share` of its
    contrast on the other: a curve pulled off the wire toward a neighbour."""
    c = near_widths * WIDTH_PX
    clean = profile(-c, amp=amp) + profile(
        sep_widths * WIDTH_PX - c, amp=minor_share * amp, bg=(0, 0)
    )
    return noisy_tests(clean, n, seed, PIPELINE)


def test_a_curve_pulled_toward_a_resolved_neighbour_is_a_blend():
    # Lines 2.5 widths apart (resolved: two wires, not one wide one), the
    # curve 0.65 widths from the stronger: on neither, although nearer than
    # MERGE_OFF_WIDTHS (family 2 seed 21 #39 read -2.9 % "ok" this way).
    # The same pair with the curve 0.15 widths from the stronger line is the
    # close-neighbour case (the curve on a wire), never a blend.
    pulled = pair_trials(0.65, 2.5, seed=7)
    assert np.median([t.curve_off_widths for t in pulled]) < C.MERGE_OFF_WIDTHS
    assert merged(pulled).mean() >= 0.8
    on_wire = pair_trials(0.15, 2.5, seed=8)
    assert not merged(on_wire).any()


def test_a_line_beside_an_edge_fits_as_one():
    # Noise-free: the line-and-edge fit recovers a line at 0.3 beside a step
    # of 25 gray at -1.0 (the fit's grid holds both).
    u = OFFSETS_PX
    clean = profile(0.3, bg=(120.0, 0.0)) + 25.0 * L.edge_design(u, [-1.0], WIDTH_PX)[:, 0]
    fit = L.fit_line_and_edge(u, clean, WIDTH_PX)[0]
    assert fit.centres_px[0] == pytest.approx(0.3, abs=1e-9)
    assert fit.edge_px == pytest.approx(-1.0, abs=1e-9)
    assert fit.background == pytest.approx([120.0, 0.0, 25.0], rel=1e-6) and fit.rss < 1e-9


# A segment's mean gray profile from a photo of the second scene family
# (family 2, seed 19, scene #24, segment index 5; `benchmarks/families.py`):
# a thin wire along the soft top edge of a tree line against the sky, no
# other conductor within 16 px. Offsets from the curve -7.41 px in steps of
# 0.5; the wire's measured line-spread std and the mean's noise.
SKYLINE_PROFILE = dict(
    offsets_px=-7.412435925599635 + 0.5 * np.arange(30),
    profile=np.array(
        [141.02, 134.43, 127.82, 121.23, 114.86, 110.14, 105.79, 103.24, 100.49, 97.49]
        + [94.67, 93.66, 92.83, 93.69, 94.43, 93.22, 91.65, 88.69, 85.72, 84.38]
        + [83.41, 83.87, 84.52, 85.18, 85.71, 87.79, 90.26, 93.79, 97.38, 100.79]
    ),
    noise_gray=3.640482973827724,
    width_px=1.235405987599939,
)


def test_a_real_wire_along_a_skyline_is_not_a_blend():
    # Two lines fit it better than one by a chi-square drop above the
    # threshold, the curve between them: without the line-and-edge
    # alternative the rule called it a blend and refused a right answer.
    p = SKYLINE_PROFILE
    t = L.merge_test(
        p["offsets_px"], p["profile"], p["noise_gray"], p["width_px"], SAMPLES_PER_PX, **PIPELINE
    )
    assert t.delta_chi2 > C.MERGE_DELTA_CHI2 > t.edge_delta_chi2
    assert not merged([t]).any()
    assert merged([dataclasses.replace(t, edge_delta_chi2=np.inf)]).all()


def test_a_segment_without_profile_is_skipped():
    prof = np.stack([profile(0.0), np.full(len(OFFSETS_PX), np.nan)])
    out = L.segment_merge_tests(OFFSETS_PX, prof, np.array([1.0, 1.0]), WIDTH_PX, SAMPLES_PER_PX)
    assert out[0] is not None and out[1] is None


def _segment_tests(centres_per_segment, amp, seed, noise=NOISE_GRAY):
    rng = np.random.default_rng(seed)
    prof = np.stack(
        [profile(c, amp=amp) + rng.normal(0.0, noise, len(OFFSETS_PX)) for c in centres_per_segment]
    )
    noise_gray = np.full(len(prof), noise)
    tests = L.segment_merge_tests(
        OFFSETS_PX, prof, noise_gray, WIDTH_PX, SAMPLES_PER_PX, **PIPELINE
    )
    return tests, noise_gray


def _offsets(tests, noise_gray, use=None):
    use = np.ones(len(tests), bool) if use is None else use
    return L.wire_centre_offsets(
        OFFSETS_PX, tests, noise_gray, SAMPLES_PER_PX, C.MERGE_DELTA_CHI2, C.MERGE_MIN_SHARE, use
    )


def test_centre_offsets_of_a_wire_on_the_curve_are_noise():
    # 16 segments of a lone line on the curve: the line model's centres
    # scatter by their own stated std, so the systematic part is ~0.
    tests, noise = _segment_tests([0.0] * 16, amp=-20.0, seed=11)
    c, s = _offsets(tests, noise)
    assert np.all(np.isfinite(c)) and np.all(s > 0)
    z = c / s
    assert np.sqrt(np.mean(z**2)) < 2.0  # the stated std is the scatter's scale
    assert L.systematic_offset_px(c, s) < 0.1 * WIDTH_PX


def test_centre_offsets_see_a_curve_held_off_the_wire():
    # The curve 0.4 widths beside the wire along the span (a ridge pulled
    # by a neighbour, a bias of the locator): measured as such.
    tests, noise = _segment_tests([0.4 * WIDTH_PX] * 16, amp=-20.0, seed=12)
    c, s = _offsets(tests, noise)
    assert np.median(c) == pytest.approx(0.4 * WIDTH_PX, abs=0.1)
    assert L.systematic_offset_px(c, s) == pytest.approx(0.4 * WIDTH_PX, abs=0.1)


def test_centre_offsets_use_the_line_nearest_the_curve_of_a_resolved_pair():
    # Two lines 3 widths apart, the curve 0.3 widths off the nearer one: the
    # two-line fit is resolved and the nearer line's centre is the wire's.
    tests, noise = _segment_tests([[0.3, -2.7]] * 16, amp=-30.0, seed=13)
    c, s = _offsets(tests, noise)
    assert np.median(c) == pytest.approx(0.3, abs=0.12)
    # Two widths apart the pair is one blurred bar to the fit: the offset is
    # then to the blend's centre, larger than the wire's own (a bias the
    # budget overstates rather than misses).
    tests, noise = _segment_tests([[0.3, -1.7]] * 16, amp=-30.0, seed=13)
    c, s = _offsets(tests, noise)
    assert np.median(c) == pytest.approx(-0.7, abs=0.12)


def test_centre_offsets_skip_unused_other_sign_and_far_lines():
    tests, noise = _segment_tests([0.0, 0.0, 2.5 * WIDTH_PX, 0.0], amp=-20.0, seed=14)
    bright, _ = _segment_tests([0.0], amp=+20.0, seed=15)
    tests = tests + bright
    noise = np.append(noise, NOISE_GRAY)
    use = np.array([True, False, True, True, True])
    c, s = _offsets(tests, noise, use)
    # segment 1 unused, 2's line is beyond a width, 4's line is bright (the
    # wire is dark in most segments): none of them is a centre of this wire.
    assert np.isfinite(c[[0, 3]]).all() and np.isnan(c[[1, 2, 4]]).all()
    assert np.isnan(L.systematic_offset_px(np.full(3, np.nan), np.full(3, np.nan)))


def _with_neighbour(segments, seed, blend=()):
    """Merge tests of 16 segment profiles: a wire on the curve (contrast 60),
    with a weaker one (36) 2.5 widths below it (+u) in `segments`, and the
    curve between two lines 3 widths apart in `blend`."""
    rng = np.random.default_rng(seed)
    prof = []
    for i in range(16):
        if i in blend:
            p = profile([-1.5], amp=-60.0) + profile([1.5], amp=-36.0, bg=(0.0, 0.0))
        elif i in segments:
            p = profile([0.0], amp=-60.0) + profile([2.5], amp=-36.0, bg=(0.0, 0.0))
        else:
            p = profile([0.0], amp=-60.0)
        prof.append(p + rng.normal(0.0, NOISE_GRAY, len(OFFSETS_PX)))
    return L.segment_merge_tests(
        OFFSETS_PX, np.stack(prof), np.full(16, NOISE_GRAY), WIDTH_PX, SAMPLES_PER_PX, **PIPELINE
    )


def test_close_line_offsets_find_the_neighbour_beside_the_curve_on_its_side():
    # The neighbour in 4 segments, a blend (curve between two lines) in one,
    # a lone wire in the rest: only the 4 segments name an offset, on the +1
    # side, near 2.5 px.
    tests = _with_neighbour((5, 6, 7, 8), seed=3, blend=(10,))
    below = C.close_line_offsets(tests, +1)
    assert np.flatnonzero(np.isfinite(below)).tolist() == [5, 6, 7, 8]
    assert np.allclose(below[5:9], 2.5, atol=0.5)
    assert not np.isfinite(C.close_line_offsets(tests, -1)).any()


def test_close_line_offsets_need_enough_segments(monkeypatch):
    tests = _with_neighbour((5, 6), seed=4)
    assert not np.isfinite(C.close_line_offsets(tests, +1)).any()
    monkeypatch.setattr(C, "CLOSE_MIN_SEGMENTS", 2)
    assert np.flatnonzero(np.isfinite(C.close_line_offsets(tests, +1))).tolist() == [5, 6]


def test_a_beside_ridge_is_paired_only_with_a_line_on_the_curve():
    # The station map saw one ridge beside the curve (+u side). It is a
    # neighbour merged with the curve's wire when the two-line fit puts a
    # line on the curve and the other on that side: a wire on the curve with
    # another 3 widths below (closer, at this contrast, the pair fits as one
    # wide line and stays beside); not when the curve runs between two
    # lines (a blend), nor when the second line is on the other side.
    pair = trials([0.0, 3.0], amp=-30.0, seed=31, settings=PIPELINE)
    blend = trials([-1.5, 1.5], amp=-30.0, seed=32, settings=PIPELINE)
    ridge_below = np.full(len(pair), 1.2)
    assert C.paired_segments(pair, ridge_below).mean() >= 0.9
    assert not C.paired_segments(pair, -ridge_below).any()
    assert not C.paired_segments(blend, ridge_below).any()
    # Where the map saw no ridge beside (NaN offset) nothing is paired.
    assert not C.paired_segments(pair, np.full(len(pair), np.nan)).any()


def _line_near(clean, ridge_px, rng):
    """The pipeline's beside judgement of one noisy copy of `clean`: the
    single line (bars allowed) within 1 width of the map's ridge at
    `ridge_px`, and its centre's std."""
    widths = WIDTH_PX * np.asarray(RF.MERGE_WIDTH_FACTORS, float)
    bars = WIDTH_PX * np.asarray(RF.MERGE_BAR_FACTORS, float)
    noisy = clean + rng.normal(0.0, NOISE_GRAY, clean.shape)
    (fit,) = L.fit_lines(
        OFFSETS_PX, noisy, 1, WIDTH_PX, widths, bars, ridge_px, RF.ON_TOL_WIDTHS * WIDTH_PX
    )
    return fit.centres_px[0], L.centre_std_px(OFFSETS_PX, fit, 0, NOISE_GRAY, SAMPLES_PER_PX)


def _excused_share(clean, ridge_px, n=40, seed=0):
    """Share of n noisy copies whose beside segment `beside_within_noise` excuses."""
    rng = np.random.default_rng(seed)
    cs = np.array([_line_near(clean, ridge_px, rng) for _ in range(n)])
    tol = RF.ON_TOL_WIDTHS * WIDTH_PX
    return float(np.mean(C.beside_within_noise(cs[:, 0], cs[:, 1], tol, WIDTH_PX)))


def test_beside_is_judged_against_the_lines_own_location_noise():
    """Rule 3 counts a segment as beside a ridge only where the gray
    profile's line at that ridge is significantly farther off the curve
    than the on-ridge tolerance (1 width): a faint line just past it is the
    segment's own location noise, a clear line at the same place or two
    widths out is a ridge beside the curve."""
    assert _excused_share(profile(1.2, amp=-2.0), 1.2) >= 0.8  # faint: ~2 noise stds per sample
    assert _excused_share(profile(1.2, amp=-40.0), 1.2) <= 0.05
    assert _excused_share(profile(2.0, amp=-40.0), 2.0) == 0.0
    assert _excused_share(profile(0.3, amp=-40.0), 0.3) == 1.0


def test_a_faint_dip_on_the_curve_does_not_excuse_a_ridge_beside_it():
    """The line judged is the one at the map's ridge, not the best line
    anywhere: a faint dip on the curve beside a clear wire 3.5 widths out
    (family 1 seed 36 #9) leaves the segment beside."""
    clean = profile(3.5, amp=-8.0) + profile(-0.3, amp=-3.0) - profile(3.5, amp=0.0)
    assert _excused_share(clean, 3.5) == 0.0


def test_a_line_located_no_better_than_the_tolerance_excuses_nothing():
    """A feature whose centre std exceeds a line-spread std (a wide, faint
    bar) cannot tell on from beside: the segment stays beside, however far
    within its noise the curve lies (family 1 seed 36 #9)."""
    tol = RF.ON_TOL_WIDTHS * WIDTH_PX
    assert C.beside_within_noise(np.array([1.5]), np.array([0.6]), tol, WIDTH_PX).all()
    assert not C.beside_within_noise(np.array([1.5]), np.array([1.2]), tol, WIDTH_PX).any()
    assert not C.beside_within_noise(np.array([0.0]), np.array([1.2]), tol, WIDTH_PX).any()
