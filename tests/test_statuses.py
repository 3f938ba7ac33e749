"""Every status the refine method can return, each from a scene built to
produce it, and each check shown to be what produces it: with that check
switched off (its threshold monkeypatched away) the same scene gets another
status.

The scenes are drawn here, not by `sagjax.synth`, so each defect is exactly
the one named: wires are rendered along curves given in pixels (a Gaussian
line-spread function, sky gradient, sensor noise), with the curve of a known
catenary through the record's ends computed by the package's own projection.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sagjax
from sagjax import _conductor as C
from sagjax import _result as R
from sagjax._camera import camera_from_dict
from sagjax._geometry import image_curve_px, k_from_sag_ratio, span_summary

W, H = 1200, 800
CAMERA = {"fx": 1000.0, "fy": 1000.0, "cx": 599.5, "cy": 399.5, "width": W, "height": H}
ENDS = np.array([[150.0, 300.0], [1050.0, 320.0]])
RANGES = np.array([30.0, 30.5])
RATIO = 0.04  # sag / span
CLOSE_SAG = 1.06  # the "close" scene's neighbour: its sag / the clicked wire's


def record(**kw) -> dict:
    rec = {
        "image": "scene.png",
        "camera": dict(CAMERA),
        "ends_px": ENDS.tolist(),
        "ranges_m": RANGES.tolist(),
        "click_sigma_px": 2.0,
    }
    rec.update(kw)
    return rec


@functools.cache
def _curve(ratio: float, ends_key: tuple, n: int = 4000) -> np.ndarray:
    ends = np.asarray(ends_key).reshape(2, 2)
    with jax.enable_x64(True):
        cam = camera_from_dict(CAMERA)
        s = span_summary("catenary", cam, jnp.asarray(ends), jnp.asarray(RANGES), 0.0)
        q = float(s["height_difference_m"] / s["span_m"])
        k = k_from_sag_ratio("catenary", np.array([ratio]), q)[0]
        t = jnp.linspace(0.0, 1.0, n)
        return np.asarray(
            image_curve_px("catenary", cam, jnp.asarray(ends), jnp.asarray(RANGES), k, t)
        )


def wire_curve(ratio: float = RATIO, ends: np.ndarray = ENDS) -> np.ndarray:
    return _curve(float(ratio), tuple(np.asarray(ends, float).ravel()))


def normals(curve: np.ndarray) -> np.ndarray:
    d = np.gradient(curve, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.stack([-d[:, 1], d[:, 0]], axis=1)


def draw(curves, visible=None, contrast=60.0, lsf_px=1.0, noise=2.0, seed=0) -> np.ndarray:
    """Sky (a gentle gradient) with dark wires along `curves` (each N x 2 px);
    `visible[i]` a bool mask per curve point (occlusion)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    img = 200.0 - 20.0 * yy / H + 5.0 * xx / W
    dark = np.zeros((H, W), np.float32)
    contrasts = np.broadcast_to(np.asarray(contrast, float), (len(curves),))
    for i, c in enumerate(curves):
        c = np.asarray(c)
        vis = np.ones(len(c), bool) if visible is None or visible[i] is None else visible[i]
        # Splat each visible curve point as a Gaussian across the line (points
        # ~0.25 px apart, so the sum is a smooth line of unit integral per px).
        for (x, y), v in zip(c, vis, strict=True):
            if not v:
                continue
            x0, y0 = int(round(x)), int(round(y))
            if not (3 <= x0 < W - 3 and 3 <= y0 < H - 3):
                continue
            sx, sy = np.arange(x0 - 3, x0 + 4), np.arange(y0 - 3, y0 + 4)
            g = np.exp(-0.5 * (((sx[None, :] - x) ** 2 + (sy[:, None] - y) ** 2) / lsf_px**2))
            dark[y0 - 3 : y0 + 4, x0 - 3 : x0 + 4] += contrasts[i] * g
    if curves:
        step = np.median(np.linalg.norm(np.diff(np.asarray(curves[0]), axis=0), axis=1))
        dark *= step / (2 * np.pi * lsf_px**2) * np.sqrt(2 * np.pi) * lsf_px
    img = img - dark + rng.normal(0.0, noise, (H, W))
    return np.clip(img, 0, 255).astype(np.float32)


def measure(img, **kw):
    rec = kw.pop("rec", None) or record()
    return sagjax.measure(rec, image=img, **kw)


@functools.cache
def scene(name: str) -> tuple[np.ndarray, dict]:
    """(image, record) of each named defect."""
    c = wire_curve()
    if name == "clean":
        return draw([c]), record()
    if name == "blank":
        return draw([]), record()
    if name == "occluded":
        t = np.linspace(0, 1, len(c))
        return draw([c], visible=[(t < 0.3) | (t > 0.85)]), record()
    if name == "two_wires":
        # A second conductor through the same attachment points (within the
        # click noise) with 15 % more sag: 5 px apart at mid-span. The clicks
        # cannot say which one is meant.
        ends2 = ENDS + np.array([[0.0, 0.6], [0.0, 0.6]])
        return draw([c, wire_curve(RATIO * 1.15, ends2)]), record()
    if name == "bump":
        # A wire that leaves the catenary over 15 % of the span by 4 px (a
        # marker ball, a spacer, a wrong model): the curve runs beside it there.
        t = np.linspace(0, 1, len(c))
        bump = 4.0 * np.clip(1 - np.abs(t - 0.55) / 0.09, 0, 1) ** 0.5
        return draw([c + bump[:, None] * normals(c)]), record()
    if name == "wiggle":
        # Wire points displaced from any catenary (a conductor pulled by a
        # neighbour merged at the blur scale, a curve partly on another wire):
        # +-1.05 px over three waves, inside the on-ridge tolerance so that no
        # segment reads "beside".
        t = np.linspace(0, 1, len(c))
        wig = 1.05 * np.sin(2 * np.pi * 3 * t)
        return draw([c + wig[:, None] * normals(c)]), record()
    if name == "end_off":
        # The wire attaches 3.6 click sigmas below the click at end 1 (the
        # click is on the insulator cap, or on another conductor's insulator).
        ends = ENDS + np.array([[0.0, 3.6], [0.0, 0.0]])
        return draw([wire_curve(RATIO, ends)]), record(click_sigma_px=1.0)
    if name == "ends_off":
        # Both attachments 2.75 click sigmas below the clicks: each end under
        # the per-coordinate limit, together far beyond what click noise does
        # (end chi-square 15 > MAX_END_CHI2).
        ends = ENDS + np.array([[0.0, 2.75], [0.0, 2.75]])
        return draw([wire_curve(RATIO, ends)]), record(click_sigma_px=1.0)
    if name == "close":
        # A weaker conductor through the same attachment points (within the
        # click noise) with 6 % more sag: 2.7 px from the clicked wire at
        # mid-span, 2.7 line-spread stds, one ridge on the station map, so no
        # hypothesis follows it; the two-line fits resolve it beside the
        # curve, and fitted as a curve it passes the clicks as well.
        ends2 = ENDS + np.array([[0.0, 0.5], [0.0, 0.5]])
        return draw([c, wire_curve(RATIO * CLOSE_SAG, ends2)], contrast=[60.0, 36.0]), record()
    if name == "merged":
        # Two conductors 3 line-spread widths apart (LSF 1 px) with the clicks
        # between them: the ridge map shows one ridge, and the curve through
        # the clicks runs on its centre, between the wires (a blend). The
        # wire-point localisation resolves the two, and its points switch
        # between them from one station to the next: scatter, but no more
        # than noise would give, so the scatter check lets it pass and the
        # merge test of rule 4 refuses it.
        n = normals(c)
        return draw([c - 1.5 * n, c + 1.5 * n]), record()
    if name == "striped":
        # The wire in front of a background of parallel lines as strong as it
        # every 8 px (siding, a tiled roof): nothing tells the curve from the
        # background's own lines.
        return draw([c + np.array([0.0, 8.0 * k]) for k in range(-9, 10)], contrast=40.0), record()
    if name in ("band", "thick_cable"):
        # A dark band 9 px wide along the curve (a tree line, a roof edge): at
        # 300 m it is 2.7 m wide, no conductor; the same photo with ranges of
        # 30 m is a 0.27 m thick cable close by, which is measured.
        n = normals(c)
        img = draw([c + o * n for o in np.arange(-4.0, 4.01, 0.25)], contrast=8.0)
        scale = 10.0 if name == "band" else 1.0
        return img, record(ranges_m=(scale * RANGES).tolist())
    if name == "short":
        return draw([c]), record(ends_px=[[500.0, 300.0], [580.0, 302.0]])
    raise KeyError(name)


def test_clean_wire_is_ok_and_on_the_wire():
    img, rec = scene("clean")
    m = measure(img, rec=rec)
    assert m.status == R.OK, m.message
    # the estimate is the refit; the image fit agrees with it to well within its uncertainty
    assert m.sag_m == m.diagnostics["refit"]["sag_m"]
    assert abs(m.diagnostics["refit"]["shift_u"]) < 0.5
    assert m.diagnostics["confidence"] > 0.9
    assert m.diagnostics["lsf_std_px"] == pytest.approx(1.0, rel=0.35)


# (scene, status, reason, the threshold that switches the check off)
CASES = [
    ("blank", R.NO_EVIDENCE, "no_wire", ("NO_EVIDENCE_SUPPORT", -1.0)),
    ("occluded", R.WEAK_EVIDENCE, "partial", ("MIN_SUPPORT", 0.0)),
    ("two_wires", R.AMBIGUOUS, "rival", ("CLICK_MARGIN", -1.0)),
    ("bump", R.AMBIGUOUS, "beside", ("MAX_BESIDE_SEGMENTS", 99)),
    ("wiggle", R.AMBIGUOUS, "scatter", ("MAX_SCATTER_WIDTHS", 99.0)),
    ("end_off", R.AMBIGUOUS, "end_slid", ("MAX_END_SLIDE_SIGMAS", 99.0)),
    ("ends_off", R.AMBIGUOUS, "end_slid", ("MAX_END_CHI2", np.inf)),
    ("merged", R.AMBIGUOUS, "merged_neighbour", ("MERGE_MIN_SEGMENTS", 99)),
    ("close", R.AMBIGUOUS, "close_neighbour", ("CLOSE_MIN_SEGMENTS", 99)),
    ("striped", R.NO_EVIDENCE, "clutter", ("CLUTTER_MAX_RATE", 2.0)),
    ("band", R.NO_EVIDENCE, "too_wide", ("MAX_LINE_WIDTH_M", np.inf)),
]


def test_merged_blend_scatters_like_noise_and_is_refused_as_merged():
    """The blend's wire points scatter beyond the scatter bound, but not
    beyond their own station noise (they switch between the two wires from
    one station to the next), so rule 3 passes it; the two-line test then
    refuses it, and the scatter check would have, counting raw scatter."""
    img, rec = scene("merged")
    m = measure(img, rec=rec)
    assert (m.status, m.diagnostics["choice_reason"]) == (R.AMBIGUOUS, "merged_neighbour")
    w = m.diagnostics["lsf_std_px"]
    assert m.diagnostics["wire_detected_rms_px"] > C.MAX_SCATTER_WIDTHS * w
    assert m.diagnostics["wire_excess_scatter_px"] <= C.MAX_SCATTER_WIDTHS * w


@pytest.mark.parametrize("name,status,reason,off", CASES, ids=[c[0] for c in CASES])
def test_each_refusal_is_produced_and_needs_its_check(name, status, reason, off, monkeypatch):
    img, rec = scene(name)
    m = measure(img, rec=rec)
    assert (m.status, m.diagnostics["choice_reason"]) == (status, reason), m.message
    assert m.sag_m is None and np.isfinite(m.diagnostics["candidate_sag_m"])
    assert m.message and "refined" not in m.message
    # The same photo with that one check switched off: not this refusal.
    monkeypatch.setattr(C, off[0], off[1])
    m_off = measure(img, rec=rec)
    assert (m_off.status, m_off.diagnostics["choice_reason"]) != (status, reason)


def test_a_thick_cable_close_by_is_not_a_band():
    # The band's photo with ranges a tenth as long: the same pixels, a
    # 0.27 m wide line, within what a conductor (bundle) can be.
    img, rec = scene("thick_cable")
    m = measure(img, rec=rec)
    assert m.status == R.OK, m.message
    assert 0.1 < m.diagnostics["line_width_m"] < C.MAX_LINE_WIDTH_M
    band = measure(*scene("band")[:1], rec=scene("band")[1])
    assert band.diagnostics["line_width_m"] == pytest.approx(
        10 * m.diagnostics["line_width_m"], rel=0.05
    )


def test_partial_evidence_says_where_the_wire_is_missing():
    img, rec = scene("occluded")
    m = measure(img, rec=rec)
    # The gap is t = 0.3-0.85 of the span: x ~ 420-915 px.
    assert "not seen at x" in m.message
    xs = [int(v) for v in m.message.split("not seen at x ")[1].split(" px")[0].split("-")]
    assert 330 <= xs[0] <= 500 and 830 <= xs[1] <= 1000, m.message


def test_merged_neighbour_says_where_and_how_far_apart():
    img, rec = scene("merged")
    m = measure(img, rec=rec)
    assert "merge with the fitted curve" in m.message and " px apart" in m.message, m.message
    # The two drawn wires are 3.0 px apart; the two-line fits say so within
    # half a pixel.
    seps = m.fit.choice.detail["merged_separations_px"]
    assert 2.5 <= min(seps) <= max(seps) <= 3.5, seps
    assert "x " in m.message.split("blur scale at")[1]


def test_close_neighbour_is_fitted_and_named():
    img, rec = scene("close")
    m = measure(img, rec=rec)
    (rival,) = m.diagnostics["close_rivals"]
    win = m.fit.hypotheses[m.fit.choice.index]
    # The curve is on the clicked wire; the rival is the drawn neighbour,
    # on the side it was drawn (larger sag: below, +y), sag within 2 %.
    assert C.curves_apart_px(win.curve_px, wire_curve()) < 0.5
    assert rival["sag_m"] / win.sag_m == pytest.approx(CLOSE_SAG, rel=0.02)
    assert rival["side"] == int(np.sign(normals(wire_curve())[2000, 1]))
    assert rival["log_odds"] < C.CLICK_MARGIN
    assert f"{rival['sag_m']:.3f} m" in m.message and "px beside the fitted curve" in m.message
    assert 0.3 < m.diagnostics["confidence"] < 0.8


def test_rival_conductors_keep_both_candidate_sags():
    img, rec = scene("two_wires")
    m = measure(img, rec=rec)
    drawn = [wire_curve(), wire_curve(RATIO * 1.15, ENDS + np.array([[0.0, 0.6], [0.0, 0.6]]))]
    rivals = [m.fit.hypotheses[j] for j in [m.fit.choice.index, *m.fit.choice.competitors]]
    # One candidate on each drawn wire, and each named in the message.
    for c in drawn:
        near = [h for h in rivals if C.curves_apart_px(h.curve_px, c) < 0.6]
        assert len(near) == 1
        assert f"{near[0].sag_m:.3f} m" in m.message
    assert 0.3 < m.diagnostics["confidence"] < 0.8


def _rival_message(mid_gap_px: float) -> str:
    """The message of an `ambiguous/rival` choice between a curve and one
    that bows `mid_gap_px` below it at mid-span (line-spread std 1 px)."""
    from types import SimpleNamespace

    from sagjax._measure import _choice_message

    x = np.linspace(100.0, 1100.0, 400)
    bow = (x - 100.0) * (1100.0 - x) / 500.0**2  # 0 at the ends, 1 at mid-span
    win = SimpleNamespace(curve_px=np.stack([x, 300.0 + 40.0 * bow], 1), sag_m=3.221)
    other = SimpleNamespace(
        curve_px=np.stack([x, 300.0 + (40.0 + mid_gap_px) * bow], 1), sag_m=3.123
    )
    fit = SimpleNamespace(
        choice=C.Choice(0, R.AMBIGUOUS, "rival", 0.58, [1], {}),
        hypotheses=[win, other],
        stations=SimpleNamespace(lsf_std_px=1.0, support_fraction=0.8),
    )
    return _choice_message(fit, {}, "catenary")


def test_a_rival_on_the_same_ridge_is_not_called_another_conductor():
    # Two fits within one ridge (f2 seed 54 #63: 1.4 px apart at most, line
    # spread 1.0 px, no other wire within 17 px) are one wire fitted two
    # ways, or two wires merged: the message must not claim two conductors.
    near = _rival_message(1.5)
    assert near.startswith("2 curves never more than 1.5 px apart") and "conductors" not in near
    assert "3.221 m, 3.123 m" in near
    far = _rival_message(5.0)
    assert far.startswith("2 conductors fit the clicked ends") and "3.221 m, 3.123 m" in far


def test_span_too_short():
    img, rec = scene("short")
    m = measure(img, rec=rec)
    assert m.status == R.TOO_SHORT and m.sag_m is None


def test_at_grid_edge():
    img, rec = scene("clean")
    m = measure(img, rec=rec, grid_ratio=np.linspace(0.0, 0.9 * RATIO, 21))
    assert m.status == R.AT_GRID_EDGE, m.message
    assert m.sag_m is None


def test_the_right_one_of_three_conductors_by_the_clicks():
    """Three conductors a few px apart at mid-span, attached a few px apart:
    the clicked one is measured, whichever of the three is clicked."""
    ends_b = ENDS + np.array([[0.0, 9.0], [0.0, 8.0]])
    ends_c = ENDS + np.array([[0.0, -9.0], [0.0, -8.0]])
    curves = [
        wire_curve(RATIO, ENDS),
        wire_curve(RATIO * 1.04, ends_b),
        wire_curve(RATIO * 0.97, ends_c),
    ]
    img = draw(curves)
    for ends, ratio in ((ENDS, RATIO), (ends_b, RATIO * 1.04), (ends_c, RATIO * 0.97)):
        m = measure(img, rec=record(ends_px=ends.tolist()))
        assert m.status == R.OK, m.message
        true_sag = m.diagnostics["candidate_sag_m"]
        assert m.diagnostics["sag_ratio"] == pytest.approx(ratio, rel=0.01), true_sag


class _Stations:
    """The StationReport fields `_conductor.choose` reads, made by hand."""

    def __init__(
        self,
        support,
        rms=0.3,
        beside=0,
        detected_rms=None,
        segments=None,
        points_px=None,
        offsets_px=None,
        excess=None,
    ):
        self.support_fraction = support
        # Wire points (`shows_own_wire`): none unless given.
        self.points_px = np.zeros((0, 2)) if points_px is None else np.asarray(points_px, float)
        self.offsets_px = np.zeros(0) if offsets_px is None else np.asarray(offsets_px, float)
        self.detected = np.isfinite(self.offsets_px)
        self.residual_rms_px = rms
        self.detected_rms_px = rms if detected_rms is None else detected_rms
        # Scatter beyond the points' own noise: all of it unless given.
        self.excess_scatter_px = self.detected_rms_px if excess is None else excess
        self.lsf_std_px = 1.0
        self.segments = np.array(
            segments
            if segments is not None
            else [1] * int(16 * support) + [-1] * beside + [0] * (16 - int(16 * support) - beside)
        )
        self.segment_offset_px = np.zeros(16)


def _hyp(support, shift, across=None, **kw):
    """A hand-made hypothesis: its support, end shifts (click sigmas) and, if
    given, their across-wire components; `kw` goes to _Stations."""
    return C.Hypothesis(
        k=1.0,
        ends_px=np.zeros((2, 2)),
        curve_px=np.zeros((4, 2)),
        fitness=1.0,
        stations=_Stations(support, **kw),
        polish={},
        end_shift_sigmas=np.asarray(shift, float),
        source="test",
        end_across_sigmas=None if across is None else np.asarray(across, float),
    )


def test_choose_on_hand_made_hypotheses():
    """The rule itself, without images: a fainter curve nearer the clicks doubts a clear one."""
    hyp = _hyp
    clear = hyp(1.0, [2.0, 1.5])
    faint = hyp(0.5, [0.1, 0.1])
    assert C.choose([clear, faint]).reason == "fainter_rival"
    assert C.choose([clear]).status == R.OK
    # ... and so does one that fits them only a little better, beside a ridge
    # in one segment ...
    near_clicks = hyp(1.0, [0.8, 0.8])
    assert C.choose([near_clicks, hyp(0.5, [0.7, 0.7], beside=1)]).reason == "fainter_rival"
    # ... but not one that fits them worse, nor one beside a wire in two segments.
    assert C.choose([near_clicks, hyp(0.5, [0.9, 0.9])]).status == R.OK
    assert C.choose([near_clicks, hyp(0.5, [0.3, 0.3], beside=2)]).status == R.OK
    # A curve on a wire but beside a ridge in two segments still competes: if
    # the clicks prefer it, the answer is not the other wire. Within
    # CLICK_MARGIN of a curve that passes its checks, the passing one leads
    # and the beside curve is its rival; beyond it, the beside curve leads
    # and is refused.
    beside_close = hyp(0.75, [0.1, 0.1], beside=2)
    ch = C.choose([hyp(1.0, [1.0, 1.0]), beside_close])
    assert (ch.status, ch.reason, ch.index, ch.competitors) == (R.AMBIGUOUS, "rival", 0, [1])
    ch = C.choose([hyp(1.0, [1.6, 1.6]), beside_close])
    assert (ch.status, ch.reason, ch.index) == (R.AMBIGUOUS, "beside", 1)
    # A loose-pointed curve near the clicks competes unless its scatter excludes it.
    loose_close = hyp(1.0, [0.2, 0.2], rms=0.7)
    assert C.choose([clear, loose_close]).status != R.OK
    tight = hyp(1.0, [0.5, 0.5], rms=0.3)
    loose_far = hyp(1.0, [0.6, 0.6], rms=0.7)
    ch = C.choose([tight, loose_far])
    assert ch.status == R.OK and ch.index == 0


def test_a_clean_wire_leads_over_a_beside_curve_the_clicks_cannot_exclude():
    """A curve beside a ridge in five segments (clutter) that fits the clicks
    a little better (log-odds 0.2) than a wire on its ridge in all 16 must not
    lead and refuse the answer as "beside": the wire leads and the beside
    curve, its wire points 3x looser, is excluded by them (family 2 seed 7
    #2 and #3 flipped ok <-> ambiguous with 1 px re-clicks). With wire points
    as tight as the wire's it stays a rival."""
    wire = _hyp(1.0, [0.55, 0.55], rms=0.2)
    clutter = _hyp(0.69, [0.1, 0.1], beside=5, rms=0.6)
    assert C.own_checks(clutter)[1] == "beside" and wire.click_chi2 > clutter.click_chi2
    ch = C.choose([clutter, wire])
    assert (ch.status, ch.index) == (R.OK, 1)
    tight = _hyp(0.69, [0.1, 0.1], beside=5, rms=0.2)
    ch = C.choose([tight, wire])
    assert (ch.status, ch.reason, ch.index) == (R.AMBIGUOUS, "rival", 1)


def test_looser_wire_points_exclude_a_rival_that_passes_its_checks():
    """Two curves on a wire along their length, through the clicks about as
    well (log-odds 0.5): the one whose wire points lie 0.5 px RMS from it
    against the winner's 0.3 is a curve partly on a neighbour, not a second
    conductor (16 ln(0.5/0.3) = 8 > CLICK_MARGIN), so the winner is ok; one
    nearly as tight (0.32 px) stays a rival."""
    win = _hyp(1.0, [0.5, 0.5], rms=0.3)
    loose = _hyp(1.0, [0.5, 0.5], [0.87, 0.87], rms=0.5)
    assert C.own_checks(loose)[:2] == (R.OK, "")
    ch = C.choose([win, loose])
    assert (ch.status, ch.index) == (R.OK, 0)
    close = _hyp(1.0, [0.5, 0.5], [0.87, 0.87], rms=0.32)
    ch = C.choose([win, close])
    assert (ch.status, ch.reason) == (R.AMBIGUOUS, "rival")


def test_a_faint_wire_seen_in_a_quarter_of_the_segments_doubts_the_winner():
    """A curve on a ridge in only 4 of 16 segments, that the clicks prefer,
    makes the answer `fainter_rival` when its detected wire points, away from
    the winner's curve, lie tightly on it (a faint wire of its own: family 1
    seed 20 #32, +8.3 % ok on a skyline before); not when they spread over the
    wire-point window as noise peaks do, nor when they lie on the winner's
    ridge."""
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 100.0, 20)
    winner = dataclasses.replace(
        _hyp(0.75, [0.8, 0.8]), curve_px=np.stack([np.linspace(0, 100, 201), np.zeros(201)], 1)
    )

    def faint(y_px, offsets):
        return _hyp(
            0.25, [0.1, 0.1], points_px=np.stack([x, np.full(20, y_px)], 1), offsets_px=offsets
        )

    tight = rng.normal(0.0, 0.2, 20)
    spread = rng.uniform(-1.5, 1.5, 20)
    assert C.choose([winner, faint(8.0, tight)]).reason == "fainter_rival"
    assert C.choose([winner, faint(8.0, spread)]).status == R.OK
    assert C.choose([winner, faint(1.0, tight)]).status == R.OK  # the winner's own ridge
    few = np.where(np.arange(20) < 8, tight, np.nan)
    assert C.choose([winner, faint(8.0, few)]).status == R.OK  # 8 points: too few


def test_scatter_check_reads_only_the_points_above_the_background():
    """Noise peaks that pass as wire points on a faint wire (`_refine.
    station_threshold`) spread the points without the curve being off: the
    scatter check reads the RMS of the points whose peak beats the
    background's own (limit 0.6 line-spread widths, 0.6 px here)."""
    faint = _hyp(1.0, [0.1, 0.1], rms=0.8, detected_rms=0.3)
    assert C.own_checks(faint)[:2] == (R.OK, "")
    blend = _hyp(1.0, [0.1, 0.1], rms=0.3, detected_rms=0.8)
    assert C.own_checks(blend)[:2] == (R.AMBIGUOUS, "scatter")
    # No point above the background: all the points are read, not none.
    unseen = _hyp(1.0, [0.1, 0.1], rms=0.8, detected_rms=float("nan"))
    assert C.own_checks(unseen)[:2] == (R.AMBIGUOUS, "scatter")


def test_scatter_check_refuses_misfit_not_station_noise():
    """Points that scatter 0.8 line-spread widths about the curve (limit 0.6)
    but only 0.2 beyond their own station-to-station noise are a faint wire
    located noisily, which the budget carries: ok. The same scatter as
    misfit, smooth along the curve (excess 0.8), is refused; with too few
    points to tell (NaN excess), the scatter alone decides."""
    noisy = _hyp(1.0, [0.1, 0.1], rms=0.8, detected_rms=0.8, excess=0.2)
    assert C.own_checks(noisy)[:2] == (R.OK, "")
    misfit = _hyp(1.0, [0.1, 0.1], rms=0.8, detected_rms=0.8, excess=0.8)
    assert C.own_checks(misfit)[:2] == (R.AMBIGUOUS, "scatter")
    few = _hyp(1.0, [0.1, 0.1], rms=0.8, detected_rms=0.8, excess=float("nan"))
    assert C.own_checks(few)[:2] == (R.AMBIGUOUS, "scatter")


def test_an_end_sliding_along_its_wire_does_not_make_a_neighbour_win():
    """Wires are told apart by the across-wire part of the end shifts: the
    clicked wire's ends slid 2.2 click sigmas ALONG it (the ranges or the
    levelling bend the catenary slightly) and 0.2 across; a neighbour's ends
    are 1 sigma off, mostly across. The neighbour must not win (with the
    full shifts it would, by a log-odds of 3.8: family 1 seed 8 #51 and #252
    in noisy coverage trials, 7-9 px off, +5-6 % sag "ok")."""

    def hyp(shift, across):
        return _hyp(1.0, shift, across)

    clicked = hyp([2.2, 2.2], [0.2, 0.2])
    neighbour = hyp([1.0, 1.0], [0.9, 0.9])
    assert neighbour.end_chi2 < clicked.end_chi2 and clicked.click_chi2 < neighbour.click_chi2
    ch = C.choose([neighbour, clicked])
    assert (ch.status, ch.reason) == (R.AMBIGUOUS, "rival")
    # Far enough across, the neighbour is excluded and the clicked wire wins.
    far = hyp([1.0, 3.0], [1.0, 3.0])
    ch = C.choose([far, clicked])
    assert (ch.status, ch.index) == (R.OK, 1)


def test_a_ridge_beside_the_end_segments_is_an_end_zone_not_a_refusal():
    """Next to a support the wire may run over its insulator, off the
    catenary through the attachment point: beside a ridge in the first or
    the last segment does not count toward `MAX_BESIDE_SEGMENTS`, and is
    reported; anywhere else, two beside segments still refuse."""

    def checks(beside_at):
        segments = [1] * 16
        for i in beside_at:
            segments[i] = -1
        return C.own_checks(_hyp(0.875, [0.1, 0.1], segments=segments))

    status, reason, detail = checks([0, 15])
    assert (status, reason, detail["end_zones"]) == (R.OK, "", [1, 2])
    assert checks([0, 7])[:2] == (R.OK, "")
    assert checks([0, 7, 9])[:2] == (R.AMBIGUOUS, "beside")
    assert checks([1, 7])[:2] == (R.AMBIGUOUS, "beside")
    assert "end_zones" not in checks([7])[2]
    # ... and the ok answer says where and what to check.
    note = R.end_zone_note({"end_zones": detail["end_zones"]})
    assert "end 1 and end 2" in note and "overlay" in note
    assert R.end_zone_note({}) == R.end_zone_note({"end_zones": None}) == ""


def _excused_checks(field: str, excused_at) -> tuple:
    """`own_checks` of a curve beside a ridge in segments 5 and 9, with the
    Hypothesis mask `field` (rule 3's excused beside segments) set at
    `excused_at`."""
    segments = [1] * 16
    segments[5] = segments[9] = -1
    mask = np.zeros(16, bool)
    mask[list(excused_at)] = True
    h = dataclasses.replace(_hyp(0.875, [0.1, 0.1], segments=segments), **{field: mask})
    return C.own_checks(h)


def test_beside_segments_paired_with_a_neighbour_do_not_refuse():
    """Rule 3: where the station map's ridge beside the curve is a neighbour
    merged with the curve's own wire (`Hypothesis.paired_segments`, from the
    two-line fits), the segment is not beside; unpaired ones still count."""

    def checks(paired_at):
        return _excused_checks("paired_segments", paired_at)

    assert checks([])[:2] == (R.AMBIGUOUS, "beside")
    status, reason, detail = checks([5])
    assert (status, reason, detail["paired_segments"]) == (R.OK, "", [5])
    assert checks([5, 9])[:2] == (R.OK, "")
    assert checks([3])[:2] == (R.AMBIGUOUS, "beside")  # paired where the map saw no ridge beside


def test_beside_segments_within_the_lines_noise_do_not_refuse():
    """Rule 3: a segment whose gray-profile line is not significantly off
    the curve (`Hypothesis.beside_within_noise`) is not beside; the others
    still count, and the detail says which were excused."""

    def checks(noisy_at):
        return _excused_checks("beside_within_noise", noisy_at)

    assert checks([])[:2] == (R.AMBIGUOUS, "beside")
    status, reason, detail = checks([9])
    assert (status, reason, detail["beside_within_noise"]) == (R.OK, "", [9])
    assert checks([3])[:2] == (R.AMBIGUOUS, "beside")


def test_the_thresholds_unit_comes_from_wires_of_one_polarity():
    """The gap between two bright wires is a narrow dark "line" to the ridge
    map (family 2 seed 21 #85: 0.55 px wide between wires of std 1.0-1.2
    px). The unit is the narrowest profile of the polarity of the most
    contrasted on-wire hypothesis, not the gap's."""
    from sagjax._refine import DEFAULT_WIDTH_PX, thresholds_unit_px

    wire, gap, neighbour = (1.22, 0.0, 22.0), (0.55, 0.0, -4.9), (0.98, 0.0, 15.7)
    assert thresholds_unit_px([wire, gap, neighbour]) == pytest.approx(0.98)
    # Dark wires on sky and the bright sky between them: the same, mirrored.
    mirrored = [(w, a, -c) for w, a, c in (wire, gap, neighbour)]
    assert thresholds_unit_px(mirrored) == pytest.approx(0.98)
    # One polarity: the narrowest, clipped at 0.5 px; none measured: the default.
    assert thresholds_unit_px([wire, (0.3, 0.0, 10.0)]) == 0.5
    assert thresholds_unit_px([(float("nan"), float("nan"), float("nan"))]) == DEFAULT_WIDTH_PX
    assert thresholds_unit_px([]) == DEFAULT_WIDTH_PX
    # Where no curve is on a wire along MIN_SUPPORT: the narrowest of all.
    assert thresholds_unit_px([wire, gap, neighbour], by_polarity=False) == pytest.approx(0.55)


def test_a_half_seen_wire_beside_the_winners_wire_doubts_it():
    """A curve on a ridge in 8 of 16 segments and beside one in 7 (the
    winner's own, stronger wire runs close beside it) doubts the winner when
    its detected points away from the winner lie tightly on it and the clicks
    cannot exclude it, even if they fit the winner a little better (family 2
    seed 49 #101: the true wire, seen along 56 %, lost to a neighbour 4 px
    away, -6.3 % ok, click log-odds 0.01). Not when its points spread as
    noise peaks do, nor when the clicks exclude it."""
    rng = np.random.default_rng(1)
    x = np.linspace(0.0, 100.0, 20)
    winner = dataclasses.replace(
        _hyp(1.0, [0.5, 0.5]), curve_px=np.stack([np.linspace(0, 100, 201), np.zeros(201)], 1)
    )

    def half_seen(shift, offsets):
        return _hyp(
            0.5, shift, beside=7, points_px=np.stack([x, np.full(20, 8.0)], 1), offsets_px=offsets
        )

    tight, spread = rng.normal(0.0, 0.2, 20), rng.uniform(-1.5, 1.5, 20)
    assert C.choose([winner, half_seen([0.55, 0.55], tight)]).reason == "fainter_rival"
    assert C.choose([winner, half_seen([0.55, 0.55], spread)]).status == R.OK
    assert C.choose([winner, half_seen([2.5, 2.5], tight)]).status == R.OK  # log-odds 6
