"""Which conductor: competing curve hypotheses and the rule that picks one.

Several conductors often run within a few pixels of each other (phases on a
crossarm photographed broadside, a neutral below them): they are separated
only by perspective and by a few per cent of sag, so their image curves touch
or cross. The ridge evidence alone cannot say which one the crew meant; the
clicked ends can. The rule, in order:

1. **Wire-like** hypotheses: the curve lies on a ridge along at least
   `MIN_SUPPORT` of its length (`_refine.support_share`).
2. **The clicks decide** among them. Each hypothesis has a click
   chi-square, the sum over both ends of (component of (end - click) across
   the wire / click sigma)^2 (`Hypothesis.click_chi2`; an end may slide
   along its wire): where the wires touch, the catenary through the clicked
   ends is what tells them apart.
   Its log-odds against the best is half the chi-square difference; a
   hypothesis within `CLICK_MARGIN` of the best cannot be excluded by them;
   where the winner passes its own checks, a competitor whose wire points
   lie looser about its curve than the winner's do about its own is
   excluded by them as well (`scatter_log_odds`, the same margin: a curve
   partly on a neighbour passes the checks too). Two or more distinct curves
   left are `ambiguous` (each candidate's sag is kept). A curve that fails
   its own checks (rule 3) does not lead over one that passes them within
   `CLICK_MARGIN`: the passing one leads, and the failing one competes
   against it.
   A fainter curve (seen along `FAINTER_SUPPORT` to `MIN_SUPPORT` of its
   length, beside a wire in at most `MAX_BESIDE_SEGMENTS` segments; or from
   `NO_EVIDENCE_SUPPORT` on, with tight wire points of its own away from the
   winner: `shows_own_wire`) that fits the clicks better than the winner also
   makes the answer ambiguous: the winner may be a stronger neighbour or a
   skyline, and the faint curve the clicked wire.
3. **The winner's own checks**, in units of the wire's line-spread std
   measured in the photo (blur, wire width and defocus together) rather than
   absolute pixels: at most one isolated segment where the curve runs beside
   a ridge instead of on it (the end segments aside: an end zone, where the
   wire may run over its insulator, is reported, not refused; and segments
   where the gray profile's two-line fit puts one line on the curve and the
   other where the ridge was, a neighbour merged with the wire there:
   `paired_segments`; and segments where the gray profile's line at the
   map's ridge lies off the curve by no more than the on-ridge tolerance
   plus `BESIDE_SIGNIFICANCE` of its own location stds: a faint segment's
   noise, not a ridge beside, `beside_within_noise`), scatter of
   the wire points that stand above the background's own peaks below
   `MAX_SCATTER_WIDTHS`, or their scatter beyond their own station noise
   below it (a faint wire's noise is not a misfit),
   and no end that had to slide more than
   `MAX_END_SLIDE_SIGMAS` click sigmas, nor both ends together beyond
   `MAX_END_CHI2` (a slide that far is onto another conductor or off the
   clicked attachment).

4. **What lies around the winner** (`surroundings`), judged only for a
   winner that passed everything above:
   - *A conductor merged with it at the blur scale.* Each segment's mean
     gray profile across the curve is fitted with one line and with two
     lines of one common width (`_lineprofile`); a segment shows a merged
     neighbour when two lines explain it better by at least
     `MERGE_DELTA_CHI2` (noise units of the segment's own mean), the weaker
     has at least `MERGE_MIN_SHARE` of the stronger's contrast, two lines
     also beat one line beside an edge of the background by as much (a wire
     along a skyline is one line), they lie on
     either side of the curve, at least `MERGE_OFF_WIDTHS` from it (from
     `CLOSE_ON_WIDTHS` on where they lie `MERGE_RESOLVED_SEP_WIDTHS` apart or
     more) and at most `MERGE_MAX_SEP_WIDTHS` apart, and the single-line fit
     sits on the curve (within `MERGE_ONE_ON_WIDTHS`): the curve follows the
     centre of a ridge that is two wires, a blend. `MERGE_MIN_SEGMENTS` such
     segments make the answer `ambiguous` ("merged_neighbour"), with where
     on the span.
   - *A conductor beside it that the station map does not resolve.* The
     same two-line fits put the curve on one line and a second line beside
     it, on one side, in at least `CLOSE_MIN_SEGMENTS` segments: the sweep
     saw one ridge, so that wire was never a hypothesis. It is fitted as a
     curve of its own on the two-line centres, ends bound to the clicks, and
     judged by the clicks as in rule 2: within `CLICK_MARGIN` of the winner,
     `ambiguous` ("close_neighbour"), with its sag.
   - *A curve on background texture.* The same segment statistic is
     measured on parallel curves well away from the winner (`_refine.
     clutter_snr`): where the background itself offers a ridge within
     reach on at least `CLUTTER_MAX_RATE` of their segments (median over
     the parallel curves), any curve fitted there would find "support", so
     the winner must stand out: its median segment SNR at least
     `CLUTTER_STANDOUT` times the parallel curves' median. Otherwise
     `no_evidence` ("clutter").

The continuous confidence is the winner's share of the likelihood among the
competing hypotheses, exp(-log-odds) normalised (the clicks' log-odds, or
the scatter's where that excludes a competitor): 1 for a lone wire, ~0.5 for
two indistinguishable ones. It is reported whatever the status.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from . import _result as R

MIN_SUPPORT = 0.6  # share of the curve on a ridge (`_refine.support_share`)
NO_EVIDENCE_SUPPORT = 0.2
# A partly seen curve that fits the clicks better than the winner doubts it
# from this support on (below it, clutter near the clicks would). It once had
# to fit them better by CLICK_MARGIN and be beside no ridge: on family 1 seed 0
# that let through an ok answer 5.3 px off the wire (#79: the true wire, seen
# along 50 % and beside a ridge in one segment, fitted the exact clicks better
# by a log-odds of 1.65).
FAINTER_SUPPORT = 0.4
# Below it (down to NO_EVIDENCE_SUPPORT), a curve that the clicks prefer
# doubts the winner only if it shows a wire of its own (`shows_own_wire`): at
# least FAINT_MIN_POINTS detected wire points (`StationReport.detected`)
# farther than FAINT_FAR_WIDTHS line-spread stds from the winner's curve (not
# the winner's ridge, nor the ends, where every curve through the clicks
# meets the wire), lying within FAINT_TIGHT of the RMS that noise peaks give
# over the wire-point window (uniform over +-WIRE_POINT_WINDOW_PX). Family 1
# seed 20 #32: the true wire, on a ridge in 4 of 16 segments, 19 such points
# at 0.37 px RMS, lost to a curve on the skyline through the same clicks
# (+8.3 % ok); that scene's curves on noise had 0.56-0.88 px. Stated, not tuned.
# From FAINTER_SUPPORT on, a curve that shows such a wire doubts the winner
# whenever the clicks cannot exclude it, however often it runs beside a
# ridge: that ridge may be the winner's own, stronger wire (family 2 seed 49
# #101: the true wire seen along 56 %, beside the neighbour in 7 segments,
# lost to that neighbour, -6.3 % ok; click log-odds 0.01).
FAINT_MIN_POINTS = 10
FAINT_FAR_WIDTHS = 2.0
FAINT_TIGHT = 0.5
# |offset| a station's ridge may have to support the curve (`_refine.analyse_stations`)
WIRE_POINT_WINDOW_PX = 1.5
# Log-odds (natural) by which the clicks must prefer the winner over any other
# wire-like curve: e^2 ~ 7 : 1. Chosen on the first scene family (seed 0).
CLICK_MARGIN = 2.0
# Not a check: the half-width imbalance of the wire's mean cross-profile
# (`Hypothesis.profile_asymmetry`) was tried as a sign of a conductor merged
# at the blur scale. On family 1 seed 0 the two ok answers 1.04-1.06 px off
# (neighbours ~2 px away) had 0.007 and 0.023, right answers up to 0.27: the
# merges there are symmetric, so it separates nothing; it stays a diagnostic.
# Wire-point RMS about the curve / ridge width; the points whose peak beats
# the background's own (`_refine.station_threshold`, `StationReport.
# detected_rms_px`): noise peaks that pass as wire points on a faint wire
# spread the points without the curve being off (session 11, benchmarks/
# results/experiments/station_null.md). 0.6, not 0.5 (session 13, chosen on
# family 1 seed 0, where no wrong curve was refused by this check and four
# right ones at 0.53-0.55 were; a blend that rule 4 flags has its curve at
# least MERGE_OFF_WIDTHS = 0.75 from both wires: benchmarks/results/
# experiments/wire_checks_session13.md).
MAX_SCATTER_WIDTHS = 0.6
# The same bound applies to the scatter beyond the points' own noise
# (`StationReport.excess_scatter_px`): both must exceed it (variant SX,
# session 27). Alone, in place of the scatter, it gained 7 right answers of
# 120 and no wrong one on family 1 seed 0 (session 13), but on fresh seed 7 it
# let through two blends with a neighbour ~2 px away (-0.5 % and -1.2 % sag):
# a curve between two merged wires has points that switch between them from
# one station to the next, which reads as noise. Of the 42 answers the
# scatter check refused on the stored families seeds 50-59, 61 and 62
# (estimator of d2d1ac5), 38 were on the right curve, 15 of them with an
# excess under 0.2 stds (a faint wire's station noise), and 3 of the 4 wrong
# ones had 0.5 stds or more.
# Beside segments a winner may have in all: one is clutter where the wire is
# hidden. Two are too many even when isolated (not one run): in eight
# committed 120-scene sets (benchmarks/results/families_*: family 1 seeds 0,
# 3, 7, 11, 12, family 2 seeds 13-15, estimators of several sessions), the
# `beside` refusals with isolated segments only were 24 right curves and 6
# wrong ones (1.1-117 px off), so counting runs instead would let those 6 on
# to the later checks.
MAX_BESIDE_SEGMENTS = 1
# A segment is beside a ridge only where that is significant: the gray
# profile's line at the station map's ridge, of the wire's polarity
# (`_lineprofile`'s single-line fit, bars allowed, centre within the on-ridge
# tolerance of the ridge's offset: `_refine.beside_pairs`), lies farther from
# the curve than the on-ridge tolerance by more than this many of its own
# noise-only stds (`beside_within_noise`).
# Two stds: a one-sided 2.3 % test per segment. Not tuned.
BESIDE_SIGNIFICANCE = 2.0
# ... and only a line located at least this well (its centre's std, in
# line-spread stds) can say so: a wide or faint feature whose centre is known
# no better than the on-ridge tolerance cannot tell on from beside, and the
# segment stays beside (family 1 seed 36 #9: a 4 px bar at the map's ridge,
# centre std 1.7 px, excused a curve 6 px off the wire).
BESIDE_MAX_STD_WIDTHS = 1.0
# End zones (issue 10, item 3): next to a support a conductor may leave the
# catenary through the attachment point (it runs over a pin insulator, a
# clamp or a jumper), so the curve runs beside it in the segment that
# touches the end. The first and the last segment (1/16 of the curve each)
# beside a ridge do not count toward MAX_BESIDE_SEGMENTS; they are reported
# (`detail["end_zones"]`: which ends). benchmarks/end_zones.py: 4 m zones at
# both ends of a 40 m span were refused as `beside` on exactly those two
# segments while the curve stayed on the catenary elsewhere.
END_ZONE_SEGMENTS = (0, -1)
# The refinement bounds each end to 3 click sigmas (`_refine.END_BOUND_SIGMAS`):
# an end pinned at that bound wanted to go further.
MAX_END_SLIDE_SIGMAS = 2.9
# ... and both ends together, across the wire: an end may slide ALONG its
# wire (off an insulator cap onto the visible wire: the bundled lab sample's
# ends slide 2.8 and 2.9 click sigmas that way), but across it only click
# noise moves it, so on the clicked wire the sum over both ends of the squared
# across-wire shift in click sigmas is chi-square with 2 degrees of freedom;
# beyond 13.8 (p = 0.001) the curve is on something else. Found in
# benchmarks/engineering.py seed 3, #13: exact clicks, both ends slid 2.9
# and 3.4 click sigmas (each under the per-coordinate bound) onto a curve
# 11 px above the wire, sag -6.2 % "ok".
MAX_END_CHI2 = 13.8


# Merged neighbour (rule 4; `_lineprofile.MergeTest`). Chosen on family 1
# seed 0; thresholds in noise units and line-spread widths, not pixels.
MERGE_DELTA_CHI2 = 25.0  # chi-square drop, one line -> two (5 sigma for one extra line)
MERGE_MIN_SHARE = 0.3  # the weaker line's contrast / the stronger's
MERGE_OFF_WIDTHS = 0.75  # the curve this far from both lines: on neither
# Farther apart than this the ridge map resolves the two (and the beside and
# rival checks judge them). A lone wide wire (flat-topped profile) fits as
# two lines ~1.2-1.5 widths apart with the curve ~0.6 widths from each:
# inside MERGE_OFF_WIDTHS.
MERGE_MAX_SEP_WIDTHS = 3.0
# A pair resolved this far apart is two wires, not one wide wire (which fits
# as two lines 1.2-1.5 widths apart, above): the curve is on neither when it
# is farther than CLOSE_ON_WIDTHS from the nearer, the bound within which
# the close-neighbour rule calls the curve on a line. Family 2 seed 21 #39:
# a curve between lines 2.2-2.6 widths apart, 0.59-0.70 widths from the
# nearer along five segments (chi-square drops 13-31), read -2.9 % "ok".
MERGE_RESOLVED_SEP_WIDTHS = 2.0
MERGE_ONE_ON_WIDTHS = (
    0.5  # the single-line fit this close to the curve: it sits on the merged ridge
)
# One segment suffices: with the curve between the two lines and on the
# merged ridge's centre, a crossing line or a clamp does not look like this.
# On family 1 seed 0 (120 scenes) no right answer has such a segment; the
# one blend among the ok answers (#48, 1.41 px off) has one.
MERGE_MIN_SEGMENTS = 1
# An unresolved neighbour (rule 4). Two conductors closer than ~2 line-spread
# stds are one ridge on the station map: the hypothesis sweep sees one peak,
# the curve follows one of the two, and the other is never a hypothesis, so
# the clicks were never asked about it (family 2 seed 22, #47: the true wire
# 2.5-3.6 px from a neighbour that read -4.6 % "ok"). The two-line fit of the
# segment profiles resolves it: where it puts the curve on one line
# (within CLOSE_ON_WIDTHS of the line's width) and a second line on the same
# side in at least CLOSE_MIN_SEGMENTS segments, that line is fitted as a curve
# of its own, ends bound to the clicks like any hypothesis
# (`_refine.close_line_rivals`), and judged by the clicks as in rule 2:
# within CLICK_MARGIN of the winner it is a rival the photo cannot exclude.
CLOSE_ON_WIDTHS = 0.5
# Three segments: the fewest that fix a curve's shape (offset, tilt, sag) on
# their own rather than leave it to the click prior.
CLOSE_MIN_SEGMENTS = 3
# Background clutter (rule 4). A junk curve can reach MIN_SUPPORT where the
# background alone offers a ridge on ~half of the segments; on family 1
# seed 0 the right ok answers have a clutter rate of at most 0.5 and stand
# out by at least 2.4x (the faintest), so neither threshold touches them.
CLUTTER_MAX_RATE = 0.4
CLUTTER_STANDOUT = 2.0
# A band, not a wire (rule 4). The single-line model's bar width (the line's
# own width before the blur, `_lineprofile.LineFit.bar_px`), turned into
# metres with the measured ranges and the focal length, median over the
# segments the curve is on: a single conductor is at most ~5 cm across and a
# bundle's sub-conductors ~0.45 m apart, so a line wider than this is a tree
# line, a roof edge or a road, which a curve can follow for most of the span
# where the true wire is too faint to see (found in benchmarks/engineering.py
# seed 2, #54: a 10 px bar at 250 m, 2.5 m "wide", read +147 % sag "ok").
# In metres, not pixels: the same wire is 10 px wide at 5 m and 0.2 px at 250 m.
MAX_LINE_WIDTH_M = 0.6


@dataclass(frozen=True)
class Hypothesis:
    """One refined candidate curve (all pixels full-resolution)."""

    k: float
    ends_px: np.ndarray  # (2, 2) refined ends
    curve_px: np.ndarray  # (N, 2)
    fitness: float  # mean ridge along the curve, station map
    stations: object  # _refine.StationReport
    polish: dict
    end_shift_sigmas: np.ndarray  # (2,) |end - click| / click sigma
    source: str  # "seed", "sweep" or "rival": where it started
    sag_m: float = float("nan")
    profile_asymmetry: float = float(
        "nan"
    )  # of the wire's mean cross-profile (_refine.wire_profile)
    # (2,) max |x or y offset from the click| / click sigma: the refinement
    # bounds each coordinate, so this, not the distance, says an end is
    # pinned at the bound (a 2-sigma move in x and in y is 2.8 sigmas away
    # but well inside the bound; None: use end_shift_sigmas).
    end_bound_sigmas: np.ndarray | None = None
    # (2,) |component of (end - click) across the curve| / click sigma (None: not measured).
    end_across_sigmas: np.ndarray | None = None
    # (N_SEGMENTS,) bool: a segment beside a ridge on the station map where
    # the gray profile's two-line fit puts one line on the curve and the
    # other where the map saw the ridge (`paired_segments`; None: not tested).
    paired_segments: np.ndarray | None = None
    # (N_SEGMENTS,) bool: a segment beside a ridge on the station map where
    # the gray profile's line lies within ON_TOL of the curve give or take
    # its own location noise (`beside_within_noise`; None: not tested).
    beside_within_noise: np.ndarray | None = None

    @property
    def end_chi2(self) -> float:
        return float(np.sum(self.end_shift_sigmas**2))

    @property
    def click_chi2(self) -> float:
        """How badly the curve's ends miss the clicks, for telling wires
        apart: the across-wire components only (sum over both ends, in click
        sigmas squared; `end_chi2` where they were not measured). An end may
        slide ALONG its wire, and does whenever the ranges, camera or
        levelling put the catenary's shape slightly off, so an along-wire
        slide says nothing about which wire was clicked; a neighbour's ends
        sit on other insulators, across the wire."""
        if self.end_across_sigmas is None:
            return self.end_chi2
        return float(np.sum(np.asarray(self.end_across_sigmas) ** 2))

    @property
    def support(self) -> float:
        return float(self.stations.support_fraction)

    def as_dict(self) -> dict:
        st = self.stations
        return {
            "sag_m": self.sag_m,
            "k": self.k,
            "ends_px": np.asarray(self.ends_px).tolist(),
            "end_shift_sigmas": np.asarray(self.end_shift_sigmas).tolist(),
            "end_bound_sigmas": None
            if self.end_bound_sigmas is None
            else np.asarray(self.end_bound_sigmas).tolist(),
            "end_across_sigmas": None
            if self.end_across_sigmas is None
            else np.asarray(self.end_across_sigmas).tolist(),
            "end_chi2": self.end_chi2,
            "click_chi2": self.click_chi2,
            "fitness": self.fitness,
            "support_fraction": st.support_fraction,
            "beside_segments": int(np.sum(st.segments == -1)),
            "wire_residual_rms_px": st.residual_rms_px,
            "wire_detected_rms_px": st.detected_rms_px,
            "wire_excess_scatter_px": st.excess_scatter_px,
            "lsf_std_px": st.lsf_std_px,
            "profile_asymmetry": self.profile_asymmetry,
            "source": self.source,
        }


@dataclass(frozen=True)
class Choice:
    """The decision: the winner's index, a status and a machine-readable reason."""

    index: int
    status: str
    reason: (
        str  # "", "no_wire", "partial", "rival", "fainter_rival", "beside", "scatter", "end_slid",
        # "merged_neighbour", "close_neighbour", "too_wide", "clutter"
    )
    confidence: float
    competitors: list[int] = field(default_factory=list)  # indices that could not be excluded
    detail: dict = field(default_factory=dict)


def curves_apart_px(a: np.ndarray, b: np.ndarray, n: int = 400) -> float:
    """RMS distance from curve a to curve b as point sets (point to segment),
    middle 90 % of a: two curves along the same wire whose ends slid
    differently along it are 0 apart."""
    return float(np.sqrt(np.mean(_distances_to(a, b, n) ** 2)))


def curves_max_apart_px(a: np.ndarray, b: np.ndarray, n: int = 400) -> float:
    """Largest distance from curve a to curve b (as `curves_apart_px`)."""
    return float(np.max(_distances_to(a, b, n)))


def _distances_to(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """Distance from each of n points along the middle 90 % of curve a to
    curve b (point to segment)."""
    a = _resample(a, n)
    b = _resample(b, n)
    a = a[int(0.05 * n) : int(0.95 * n)]
    # Nearest vertex of b, then the distance to the two segments beside it.
    j = np.argmin(np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=2), axis=1)
    best = np.full(len(a), np.inf)
    for j0 in (j - 1, j):
        j0 = np.clip(j0, 0, n - 2)
        p, q = b[j0], b[j0 + 1]
        d = q - p
        s = np.clip(np.sum((a - p) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-12), 0, 1)
        best = np.minimum(best, np.linalg.norm(a - (p + s[:, None] * d), axis=1))
    return best


def _resample(c: np.ndarray, n: int) -> np.ndarray:
    c = np.asarray(c, np.float64)
    idx = np.linspace(0, len(c) - 1, n)
    i0 = np.minimum(idx.astype(int), len(c) - 2)
    f = (idx - i0)[:, None]
    return c[i0] * (1 - f) + c[i0 + 1] * f


def distinct(hyps: list[Hypothesis], same_widths: float = 0.5) -> list[Hypothesis]:
    """Drop hypotheses that converged onto the same curve as a better one
    (closer than `same_widths` ridge widths RMS; the better fits the clicks
    better, ties broken by evidence)."""
    order = sorted(range(len(hyps)), key=lambda i: (round(hyps[i].end_chi2, 6), -hyps[i].fitness))
    kept: list[Hypothesis] = []
    for i in order:
        if apart_from_all(hyps[i], kept, same_widths):
            kept.append(hyps[i])
    return kept


def apart_from_all(h: Hypothesis, others: list[Hypothesis], same_widths: float = 0.5) -> bool:
    """h's curve is none of `others`': farther than `same_widths` of h's
    ridge widths RMS from each (`distinct`'s criterion)."""
    w = max(h.stations.lsf_std_px, 0.5)
    return all(curves_apart_px(h.curve_px, g.curve_px) > same_widths * w for g in others)


def segment_runs(mask: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous runs of True segments as (start, end) fractions of the curve."""
    n = len(mask)
    runs, i = [], 0
    while i < n:
        if mask[i]:
            j = i
            while j + 1 < n and mask[j + 1]:
                j += 1
            runs.append((i / n, (j + 1) / n))
            i = j + 1
        else:
            i += 1
    return runs


def own_checks(h: Hypothesis) -> tuple[str, str, dict]:
    """(status, reason, detail) of one hypothesis judged on its own."""
    st = h.stations
    detail = {"segments": st.segments.tolist()}
    if st.support_fraction < NO_EVIDENCE_SUPPORT:
        return R.NO_EVIDENCE, "no_wire", detail
    if st.support_fraction < MIN_SUPPORT:
        detail["unsupported_runs"] = segment_runs(st.segments != 1)
        return R.WEAK_EVIDENCE, "partial", detail
    beside = st.segments == -1
    if h.paired_segments is not None and (beside & h.paired_segments).any():
        detail["paired_segments"] = np.flatnonzero(beside & h.paired_segments).tolist()
        beside = beside & ~h.paired_segments
    if h.beside_within_noise is not None and (beside & h.beside_within_noise).any():
        detail["beside_within_noise"] = np.flatnonzero(beside & h.beside_within_noise).tolist()
        beside = beside & ~h.beside_within_noise
    end_zone = np.zeros_like(beside)
    end_zone[list(END_ZONE_SEGMENTS)] = beside[list(END_ZONE_SEGMENTS)]
    if end_zone.any():
        detail["end_zones"] = [1 + int(i != 0) for i in END_ZONE_SEGMENTS if beside[i]]
    if (beside & ~end_zone).sum() > MAX_BESIDE_SEGMENTS:
        detail["beside_runs"] = segment_runs(beside)
        detail["beside_offsets_px"] = st.segment_offset_px[beside].tolist()
        return R.AMBIGUOUS, "beside", detail
    w = st.lsf_std_px
    # No point above the background's own peaks (none expected: 10 % of
    # noise peaks pass): then all the wire points, as before, not none.
    scatter = st.detected_rms_px if np.isfinite(st.detected_rms_px) else st.residual_rms_px
    # ... and beyond the points' own station noise: the localisation noise of
    # a faint wire is carried by the budget, not a misfit (NaN excess, too
    # few points to tell: the scatter alone decides, as before).
    excess = st.excess_scatter_px
    misfit = not np.isfinite(excess) or excess > MAX_SCATTER_WIDTHS * w
    if np.isfinite(scatter) and scatter > MAX_SCATTER_WIDTHS * w and misfit:
        detail["scatter_limit_px"] = MAX_SCATTER_WIDTHS * w
        detail["scatter_px"] = float(scatter)
        detail["excess_scatter_px"] = float(excess)
        return R.AMBIGUOUS, "scatter", detail
    pinned = h.end_shift_sigmas if h.end_bound_sigmas is None else h.end_bound_sigmas
    slid = np.flatnonzero(pinned > MAX_END_SLIDE_SIGMAS)
    across = h.end_across_sigmas
    if not len(slid) and across is not None and np.sum(across**2) > MAX_END_CHI2:
        slid = np.flatnonzero(across >= 0.5 * np.max(across))
        detail["across_wire_chi2"] = float(np.sum(across**2))
    if len(slid):
        detail["slid_ends"] = (slid + 1).tolist()
        return R.AMBIGUOUS, "end_slid", detail
    return R.OK, "", detail


# Reasons of `own_checks` that still leave a hypothesis on a wire along its
# length: "end_slid" is the clicks' verdict, not the evidence's.
WIRE_LIKE = ("", "end_slid")
# ... and those that still let it compete: a real wire biased by a neighbour
# at the blur scale has loose wire points, so "scatter" competes too; and a
# curve on a wire along most of its length but beside a ridge in a few
# segments (an end zone, a crossing line) may still be the clicked wire: if it
# is not let compete, a neighbour through the same clicks wins alone (family 1
# seed 0, #55: the true wire beside a ridge in 2 segments, a second wire
# through the same ends 7.7 px away read +5.8 % "ok"; #49, +5.0 %).
COMPETING = (*WIRE_LIKE, "scatter", "beside")


def scatter_log_odds(h: Hypothesis, ref: Hypothesis) -> float:
    """How much worse h's wire points fit than ref's, as a log-likelihood
    ratio of Gaussian residuals with N_SEGMENTS effective points (stations
    within a segment are correlated along the wire, so counting them all
    would overstate it)."""
    s_h, s_r = h.stations.residual_rms_px, ref.stations.residual_rms_px
    if not (np.isfinite(s_h) and np.isfinite(s_r)) or s_r <= 0:
        return 0.0
    return float(len(h.stations.segments) * np.log(max(s_h / s_r, 1e-9)))


def shows_own_wire(h: Hypothesis, win: Hypothesis) -> bool:
    """h's detected wire points away from the winner's curve lie tightly on
    h's curve: a wire of its own, not noise peaks (see FAINT_MIN_POINTS)."""
    st = h.stations
    det = st.detected & np.isfinite(st.offsets_px)
    if det.sum() < FAINT_MIN_POINTS:
        return False
    gap = st.points_px[det][:, None, :] - np.asarray(win.curve_px)[None, :, :]
    dist_px = np.sqrt(np.min(np.sum(gap**2, axis=-1), axis=1))
    off = st.offsets_px[det][dist_px > FAINT_FAR_WIDTHS * win.stations.lsf_std_px]
    if len(off) < FAINT_MIN_POINTS:
        return False
    noise_rms_px = WIRE_POINT_WINDOW_PX / np.sqrt(3.0)
    return bool(np.sqrt(np.mean(off**2)) <= FAINT_TIGHT * noise_rms_px)


def doubts_winner(h: Hypothesis, win: Hypothesis, log_odds: float) -> bool:
    """A partly seen curve h (support NO_EVIDENCE_SUPPORT..MIN_SUPPORT, not a
    competitor) that still makes the winner ambiguous ("fainter_rival"),
    `log_odds` being how much better the clicks fit the winner:
    - seen along FAINTER_SUPPORT or more, beside a ridge in at most
      MAX_BESIDE_SEGMENTS, and the clicks prefer it;
    - seen along FAINTER_SUPPORT or more with a wire of its own
      (`shows_own_wire`), and the clicks cannot exclude it (CLICK_MARGIN):
      the ridge it runs beside may be the winner's own, stronger wire;
    - seen along less, with a wire of its own, and the clicks prefer it."""
    support = h.support
    if not NO_EVIDENCE_SUPPORT <= support < MIN_SUPPORT:
        return False
    if support >= FAINTER_SUPPORT:
        if log_odds < 0.0 and np.sum(h.stations.segments == -1) <= MAX_BESIDE_SEGMENTS:
            return True
        return log_odds < CLICK_MARGIN and shows_own_wire(h, win)
    return log_odds < 0.0 and shows_own_wire(h, win)


def choose(hyps: list[Hypothesis]) -> Choice:
    """Apply the module's rule to distinct hypotheses (see `distinct`)."""
    if not hyps:
        raise ValueError("choose() needs at least one hypothesis")
    checks = [own_checks(h) for h in hyps]  # (status, reason, detail) each
    wire_like = [reason in WIRE_LIKE for _, reason, _ in checks]
    chi2 = np.array([h.click_chi2 for h in hyps])
    support = np.array([h.support for h in hyps])
    fitness = np.array([h.fitness for h in hyps])
    comp = np.flatnonzero([reason in COMPETING for _, reason, _ in checks])
    if len(comp) == 0:
        # No curve is on a wire along its length: report the best-evidenced
        # one (most support, then fitness), refused by its own checks.
        i = int(np.lexsort((-fitness, -support))[0])
        status, reason, detail = checks[i]
        return Choice(i, status, reason, 0.0, [], detail)
    best = int(comp[np.argmin(chi2[comp])])
    # A curve that fails its own checks does not win over one that passes
    # them when the clicks cannot tell the two apart: the passing one leads
    # and the failing one competes against it (excluded only by the clicks
    # or by its looser wire points, below). Otherwise a clean wire through the
    # clicks was refused as "beside" whenever a curve on clutter fitted the
    # clicks a little better, and which of the two led flipped with a 1 px
    # re-click (family 2 seed 7 #2, #3: log-odds 0.15-0.25).
    passing = [int(j) for j in comp if wire_like[j]]
    if not wire_like[best] and passing:
        lead = min(passing, key=lambda j: chi2[j])
        if 0.5 * (chi2[lead] - chi2[best]) < CLICK_MARGIN:
            best = lead
    win = hyps[best]
    log_odds = 0.5 * (chi2 - chi2[best])
    # A competitor is excluded by the clicks, or by its looser wire points
    # when the winner passes its own checks: a curve partly on a neighbour
    # passes the checks too (T3s1v4), and only its points tell it apart.
    excl = {
        int(j): max(log_odds[j], scatter_log_odds(hyps[j], win) if wire_like[best] else 0.0)
        for j in comp
        if j != best
    }
    confidence = float(1.0 / (1.0 + sum(np.exp(-v) for v in excl.values())))
    rivals = [j for j, v in excl.items() if v < CLICK_MARGIN]
    fainter = [
        int(j) for j in range(len(hyps)) if j != best and doubts_winner(hyps[j], win, log_odds[j])
    ]
    status, reason, detail = checks[best]
    detail["log_odds"] = log_odds.tolist()
    detail["exclusion_log_odds"] = excl
    if status == R.OK and rivals:
        return Choice(best, R.AMBIGUOUS, "rival", confidence, rivals, detail)
    if status == R.OK and fainter:
        return Choice(best, R.AMBIGUOUS, "fainter_rival", confidence, fainter, detail)
    return Choice(best, status, reason, confidence, rivals, detail)


def two_lines_resolved(t) -> bool:
    """A segment's two-line fit (`_lineprofile.MergeTest`, None: no test)
    resolves a second line: the chi-square drop and the weaker line's share
    of rule 4's merge test."""
    return t is not None and t.delta_chi2 >= MERGE_DELTA_CHI2 and t.minor_share >= MERGE_MIN_SHARE


def merged_segments(tests) -> np.ndarray:
    """Bool per segment: its profile shows two conductors merged at the blur
    scale, with the curve on the merged ridge's centre and on neither wire
    (rule 4; `tests` from `_lineprofile.segment_merge_tests`, None for a
    segment without one)."""

    def merged(t) -> bool:
        if not two_lines_resolved(t):
            return False
        c1, c2 = t.two.centres_px
        # Two resolved wires: on neither from CLOSE_ON_WIDTHS of the nearer.
        resolved = t.separation_widths >= MERGE_RESOLVED_SEP_WIDTHS
        off_neither = CLOSE_ON_WIDTHS if resolved else MERGE_OFF_WIDTHS
        return bool(
            c1 < 0.0 < c2  # the curve between the two lines ...
            and t.curve_off_widths >= off_neither  # ... on neither ...
            and t.edge_delta_chi2 >= MERGE_DELTA_CHI2  # ... not one wire beside an edge ...
            and t.separation_widths <= MERGE_MAX_SEP_WIDTHS  # ... which the blur merges ...
            # ... into one ridge that the curve is on.
            and abs(t.one.centres_px[0]) <= MERGE_ONE_ON_WIDTHS * t.one.width_px
        )

    return np.array([merged(t) for t in tests], bool)


def close_line_offsets(tests, side: int) -> np.ndarray:
    """Per segment, the signed offset (px, along the stations' normals) of a
    second line that the two-line fit resolves on `side` (+1 or -1) of the
    curve while the curve sits on the other line; NaN elsewhere (`tests`
    from `_lineprofile.segment_merge_tests`, None for a segment without
    one; resolved as `two_lines_resolved` says). All NaN where fewer than
    `CLOSE_MIN_SEGMENTS` segments show it."""
    off = np.full(len(tests), np.nan)
    for i, t in enumerate(tests):
        if not two_lines_resolved(t):
            continue
        c = np.asarray(t.two.centres_px, np.float64)
        near = int(np.argmin(np.abs(c)))
        if abs(c[near]) <= CLOSE_ON_WIDTHS * t.two.width_px and np.sign(c[1 - near]) == side:
            off[i] = c[1 - near]
    if np.isfinite(off).sum() < CLOSE_MIN_SEGMENTS:
        off[:] = np.nan
    return off


def paired_segments(tests, ridge_offsets_px: np.ndarray) -> np.ndarray:
    """Bool per segment: the station map saw a ridge beside the curve
    (signed offset `ridge_offsets_px`) that is a neighbour merged with the
    curve's own wire at the blur scale. The two-line fit of the segment's
    gray profile resolves two lines (`two_lines_resolved`), the curve on
    one of them (within CLOSE_ON_WIDTHS of the line's width) and the other
    on the side of the map's ridge: the map's single peak is the blend's
    centre, pulled off the wire by the neighbour. Such a segment does not
    count as beside (rule 3); the neighbour is judged by rule 4 like any
    unresolved one."""
    out = np.zeros(len(tests), bool)
    for i, t in enumerate(tests):
        if not (two_lines_resolved(t) and np.isfinite(ridge_offsets_px[i])):
            continue
        c = np.asarray(t.two.centres_px, np.float64)
        near = int(np.argmin(np.abs(c)))
        out[i] = bool(
            abs(c[near]) <= CLOSE_ON_WIDTHS * t.two.width_px
            and np.sign(c[1 - near]) == np.sign(ridge_offsets_px[i])
        )
    return out


def beside_within_noise(
    centres_px: np.ndarray, centre_stds_px: np.ndarray, on_tol_px: float, width_px: float
) -> np.ndarray:
    """Bool per segment: the gray profile's line at the station map's
    ridge (`centres_px`, its offset from the curve, NaN: no line of the
    wire's polarity; `centre_stds_px`, its noise-only std) is not
    significantly farther from the curve than the on-ridge tolerance
    `on_tol_px`: within it plus BESIDE_SIGNIFICANCE stds, the std itself
    at most BESIDE_MAX_STD_WIDTHS line-spread stds (`width_px`). Rule 3 does not
    count such a segment as beside: where a faint wire's segment mean peaks
    just outside the tolerance, the station map's "beside" is its own
    noise, not a second ridge."""
    c = np.asarray(centres_px, np.float64)
    s = np.asarray(centre_stds_px, np.float64)
    # A line located no better than the tolerance says nothing either way.
    ok = np.isfinite(c) & np.isfinite(s) & (s <= BESIDE_MAX_STD_WIDTHS * width_px)
    out = np.zeros(len(c), bool)
    out[ok] = np.abs(c[ok]) <= on_tol_px + BESIDE_SIGNIFICANCE * s[ok]
    return out


def clutter_rate(clutter_snr: np.ndarray, snr_min: float) -> float:
    """Median over the parallel curves of the share of their segments where
    the background alone offers a ridge of at least `snr_min` (the segment
    test's own threshold; rows of `_refine.clutter_snr`)."""
    rates = [np.mean(r[np.isfinite(r)] >= snr_min) for r in clutter_snr if np.isfinite(r).any()]
    return float(np.median(rates)) if rates else 0.0


def line_width_m(merge_tests, on: np.ndarray, m_per_px: np.ndarray) -> float:
    """Median over the segments in `on` (with a test) of the single-line
    fit's bar width in metres (`m_per_px`: the segment's range / focal
    length); NaN if none."""
    w = [
        t.one.bar_px * s
        for t, o, s in zip(merge_tests, on, m_per_px, strict=True)
        if o and t is not None
    ]
    return float(np.median(w)) if w else float("nan")


def surroundings(
    choice: Choice,
    merge_tests,
    own_snr: np.ndarray,
    clutter_snr: np.ndarray,
    snr_min: float,
    width_m: float = float("nan"),
    close_rivals: tuple = (),
) -> Choice:
    """Rule 4 on an ok choice: refuse a winner merged with a neighbour, one
    beside a neighbour the station map does not resolve that the clicks
    cannot exclude (`close_rivals`: dicts with the neighbour's `log_odds`
    against the winner, from `_refine.close_line_rivals`), one that follows
    a band far wider than a conductor (`width_m`, from `line_width_m`), or
    one that does not stand out from the background's own ridges.
    `own_snr`: the winner's segment SNRs (on the curve), `clutter_snr`: the
    parallel curves' (`_refine.segment_snr` / `clutter_snr`), `snr_min`: the
    segment test's threshold."""
    if choice.status != R.OK:
        return choice
    detail = dict(choice.detail) | {"line_width_m": width_m}
    merged = merged_segments(merge_tests)
    detail["merged_segments"] = np.flatnonzero(merged).tolist()
    rate = clutter_rate(clutter_snr, snr_min)
    own = float(np.nanmedian(own_snr)) if np.isfinite(own_snr).any() else 0.0
    bg = float(np.nanmedian(clutter_snr)) if np.isfinite(clutter_snr).any() else 0.0
    detail |= {"clutter_rate": rate, "own_segment_snr": own, "clutter_segment_snr": bg}
    if merged.sum() >= MERGE_MIN_SEGMENTS:
        detail["merged_runs"] = segment_runs(merged)
        detail["merged_separations_px"] = [
            float(abs(t.two.centres_px[1] - t.two.centres_px[0]))
            for t, m in zip(merge_tests, merged, strict=True)
            if m
        ]
        return dataclasses.replace(
            choice, status=R.AMBIGUOUS, reason="merged_neighbour", detail=detail
        )
    if close_rivals:
        detail["close_rivals"] = list(close_rivals)
        # The neighbours join the competition the confidence summarises.
        odds = 1.0 / max(choice.confidence, 1e-12) - 1.0
        odds += sum(np.exp(-r["log_odds"]) for r in close_rivals)
        choice = dataclasses.replace(choice, confidence=float(1.0 / (1.0 + odds)))
        if any(r["log_odds"] < CLICK_MARGIN for r in close_rivals):
            return dataclasses.replace(
                choice, status=R.AMBIGUOUS, reason="close_neighbour", detail=detail
            )
    if width_m > MAX_LINE_WIDTH_M:
        return dataclasses.replace(choice, status=R.NO_EVIDENCE, reason="too_wide", detail=detail)
    if rate >= CLUTTER_MAX_RATE and own < CLUTTER_STANDOUT * bg:
        return dataclasses.replace(choice, status=R.NO_EVIDENCE, reason="clutter", detail=detail)
    return dataclasses.replace(choice, detail=detail)
