"""One line or two: is a wire's cross-profile a single conductor, or two
conductors merged at the blur scale?

Phases on a crossarm photographed broadside run a few pixels apart; where
they come within ~2-3 line-spread widths of each other the ridge map shows a
single, wider ridge, and a curve fitted to it may sit on either wire or
between them. The gray-level profile across the wire still tells them apart
when it is averaged along a segment of the span: two lines of the photo's own
line-spread width w, a distance d apart, are not one line of width w.

The model of a profile sampled at offsets u (px, across the curve):

    p(u) = b0 + b1 u + sum_i a_i exp(-(u - c_i)^2 / (2 w^2))

with w fixed (the wire's line-spread std measured in the photo,
`_refine.wire_profile`), a straight background (b0, b1: a sky gradient or the
flank of an edge), and one or two lines. Given the centres the model is
linear, so each fit is an exact least-squares solve on a grid of centres
(no optimiser, no start point to get wrong). The comparison is the drop in
chi-square from one line to two, in units of the noise of the profile
itself: a likelihood ratio (Gaussian noise), judged against a threshold in
noise units, with the separation and the curve's position in units of w.

A wire along an edge of the background (the skyline of a tree, a roof) is
the one lone line that two lines fit far better than one: the straight
background cannot follow the step, and a line on each shoulder can. So
the alternative to two lines is also one line beside a blurred step (a flat
background with one edge, `fit_line_and_edge`), and two lines count as two
wires only when they beat that as well (`MergeTest.edge_delta_chi2`).

Pure NumPy functions on one profile; `merged_segments` applies them to the
mean profiles of the segments of a curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_erf = np.vectorize(math.erf, otypes=[np.float64])

CENTRE_STEP_WIDTHS = 0.1  # grid of line centres, in units of w
CENTRE_REACH_WIDTHS = 3.0  # centres searched within +-this many w of the curve


@dataclass(frozen=True)
class LineFit:
    """Least-squares fit of n lines of fixed width (px) plus a straight background."""

    centres_px: np.ndarray  # (n,) offsets across the curve
    amplitudes: np.ndarray  # (n,) gray levels (negative: a dark line)
    background: np.ndarray  # (2,) b0, b1
    rss: float  # residual sum of squares (gray^2)
    width_px: float  # the lines' std
    bar_px: float = 0.0  # the line's own width before the blur (0: thin)
    # `fit_line_and_edge`: where the edge is (background: b0, 0, the step).
    edge_px: float = float("nan")


def line_design(
    offsets_px: np.ndarray, centres_px: np.ndarray, width_px: float, bar_px: float = 0.0
) -> np.ndarray:
    """Design matrix (n_samples, 2 + n_lines) for the given centres: columns
    1, u, then one unit-height line per centre: a Gaussian of std
    `width_px`, or with `bar_px` > 0 a bar that wide blurred by it (a wire
    wider than the blur: flat-topped), as the mean of Gaussians across the
    bar (no more than a third of a std apart)."""
    u = np.asarray(offsets_px, np.float64)
    c = np.atleast_1d(np.asarray(centres_px, np.float64))
    n = 1 if bar_px <= 0 else int(np.ceil(3.0 * bar_px / width_px)) + 1
    x = np.linspace(-0.5 * bar_px, 0.5 * bar_px, n)
    g = np.exp(-0.5 * ((u[:, None, None] - c[None, :, None] - x) / width_px) ** 2).mean(axis=2)
    g /= np.exp(-0.5 * (x / width_px) ** 2).mean()
    return np.column_stack([np.ones_like(u), u, g])


def centre_grid(width_px: float) -> np.ndarray:
    """Candidate centres (px): +-CENTRE_REACH_WIDTHS w in steps of CENTRE_STEP_WIDTHS w."""
    n = int(round(CENTRE_REACH_WIDTHS / CENTRE_STEP_WIDTHS))
    return np.arange(-n, n + 1) * CENTRE_STEP_WIDTHS * width_px


def _pairs(n_lines: int, n_grid: int) -> np.ndarray:
    """Rows of centre-grid indices to try: each grid point (one line), or
    each ordered pair at least half a width apart (two lines: closer is one
    line of another width)."""
    if n_lines == 1:
        return np.arange(n_grid)[:, None]
    i, j = np.triu_indices(n_grid, k=1)
    keep = (j - i) * CENTRE_STEP_WIDTHS >= 0.5
    return np.stack([i[keep], j[keep]], axis=1)


def fit_lines(
    offsets_px,
    profiles,
    n_lines: int,
    width_px: float,
    widths_px=None,
    bars_px=(0.0,),
    near_px: float = 0.0,
    reach_px: float | None = None,
) -> list[LineFit]:
    """The least-squares best `n_lines` lines for each profile (rows of
    `profiles`), all lines of one width: `width_px`, or the best of
    `widths_px`, and one bar width, the best of `bars_px` (0: a thin line).
    Centres on `centre_grid(width_px)` shifted to `near_px`, and within
    `reach_px` of it if given (a line looked for where something was seen).

    Every candidate's normal equations come from one Gram matrix of the
    basis (background and a line at every grid centre), so a grid of ~2000
    pairs costs one small batched solve, shared by all profiles."""
    u = np.asarray(offsets_px, np.float64)
    Y = np.atleast_2d(np.asarray(profiles, np.float64))  # (S, n)
    g = near_px + centre_grid(width_px)
    if reach_px is not None:
        g = g[np.abs(g - near_px) <= reach_px + 1e-9]
    rows = _pairs(n_lines, len(g))
    idx = np.concatenate([np.broadcast_to([0, 1], (len(rows), 2)), 2 + rows], axis=1)
    yy = np.sum(Y * Y, axis=1)
    best_rss = np.full(len(Y), np.inf)
    best: list[LineFit | None] = [None] * len(Y)
    shapes = [
        (float(w), float(b))
        for w in np.atleast_1d(width_px if widths_px is None else widths_px)
        for b in bars_px
    ]
    for w, b in shapes:
        basis = line_design(u, g, w, b).T  # (2 + m, n)
        M = basis @ basis.T
        AtA = M[idx[:, :, None], idx[:, None, :]]  # (P, k, k)
        # A tiny ridge keeps near-coincident pairs solvable; it is far below
        # any real line's contribution.
        AtA = AtA + 1e-9 * np.eye(idx.shape[1])
        Atb = (basis @ Y.T)[idx]  # (P, k, S)
        coef = np.linalg.solve(AtA, Atb)
        rss = yy[None, :] - np.sum(coef * Atb, axis=1)  # (P, S)
        k = np.argmin(rss, axis=0)
        for s_i, k_i in enumerate(k):
            if rss[k_i, s_i] < best_rss[s_i]:
                best_rss[s_i] = rss[k_i, s_i]
                c = coef[k_i, :, s_i]
                # The RSS again from the residuals: the Gram form above
                # cancels digits when the lines fit almost exactly.
                r = Y[s_i] - line_design(u, g[rows[k_i]], w, b) @ c
                best[s_i] = LineFit(g[rows[k_i]], c[2:], c[:2], float(r @ r), w, b)
    return best


def edge_design(offsets_px: np.ndarray, edges_px: np.ndarray, width_px: float) -> np.ndarray:
    """(n_samples, n_edges) unit steps at `edges_px`, blurred like a line:
    the Gaussian CDF of std `width_px` (0 before the edge, 1 after)."""
    z = (np.asarray(offsets_px, np.float64)[:, None] - np.asarray(edges_px)[None, :]) / width_px
    return 0.5 * (1.0 + _erf(z / math.sqrt(2.0)))


def fit_line_and_edge(offsets_px, profiles, width_px: float, widths_px=None) -> list[LineFit]:
    """The least-squares best single thin line beside a blurred edge (a
    step in a flat background: a wire along the skyline of a tree, a roof or
    a wall), for each profile: line centre and edge position each on
    `centre_grid(width_px)`, one width for both (the best of `widths_px`).
    The alternative to two lines that an edge offers: a wire with a step on
    one side fits two lines better than one line, without a second wire."""
    u = np.asarray(offsets_px, np.float64)
    Y = np.atleast_2d(np.asarray(profiles, np.float64))
    g = centre_grid(width_px)
    m = len(g)
    li, ei = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    # No slope beside the step: a step at the rim of the grid and a slope
    # together make a second bump, which is what two lines are.
    idx = np.stack([np.zeros(m * m, int), 2 + m + ei.ravel(), 2 + li.ravel()], axis=1)
    yy = np.sum(Y * Y, axis=1)
    best_rss = np.full(len(Y), np.inf)
    best: list[LineFit | None] = [None] * len(Y)
    for w in np.atleast_1d(width_px if widths_px is None else widths_px):
        w = float(w)
        basis = np.column_stack([line_design(u, g, w), edge_design(u, g, w)]).T  # (2 + 2m, n)
        M = basis @ basis.T
        AtA = M[idx[:, :, None], idx[:, None, :]] + 1e-9 * np.eye(3)
        Atb = (basis @ Y.T)[idx]
        coef = np.linalg.solve(AtA, Atb)
        rss = yy[None, :] - np.sum(coef * Atb, axis=1)
        k = np.argmin(rss, axis=0)
        for s_i, k_i in enumerate(k):
            if rss[k_i, s_i] < best_rss[s_i]:
                best_rss[s_i] = rss[k_i, s_i]
                c = coef[k_i, :, s_i]
                cols = basis[idx[k_i]].T
                r = Y[s_i] - cols @ c
                best[s_i] = LineFit(
                    np.array([g[li.ravel()[k_i]]]),
                    c[2:],
                    np.array([c[0], 0.0, c[1]]),
                    float(r @ r),
                    w,
                    0.0,
                    float(g[ei.ravel()[k_i]]),
                )
    return best


def fit_one_line(offsets_px, profile, width_px: float, widths_px=None, bars_px=(0.0,)) -> LineFit:
    """The best single line (see `fit_lines`)."""
    return fit_lines(offsets_px, profile, 1, width_px, widths_px, bars_px)[0]


def fit_two_lines(offsets_px, profile, width_px: float, widths_px=None) -> LineFit:
    """The best pair of lines of one common width, centres ordered c1 < c2
    (see `fit_lines`)."""
    return fit_lines(offsets_px, profile, 2, width_px, widths_px)[0]


@dataclass(frozen=True)
class MergeTest:
    """One profile judged: one line, or two merged at the blur scale."""

    delta_chi2: float  # chi-square drop from one line to two (noise units)
    separation_widths: float  # |c2 - c1| / w of the two-line fit
    minor_share: float  # weaker line's |amplitude| / stronger's (0 if opposite signs)
    curve_off_widths: float  # min |c_i| / w: how far the curve (u = 0) is from either line
    one: LineFit
    two: LineFit
    # chi-square drop from one line beside an edge to two lines (inf: not
    # fitted): two lines that an edge explains as well are not two wires.
    edge_delta_chi2: float = float("inf")
    edge: LineFit | None = None


def merge_test(
    offsets_px,
    profile,
    noise_gray: float,
    width_px: float,
    samples_per_px: float = 1.0,
    width_factors=None,
    bar_factors=(0.0,),
    shape_tol: float = 0.0,
) -> MergeTest:
    """One line vs two on one profile.

    `width_px`: the line-spread std (px); with `width_factors` (e.g.
    0.5-1.5) both models also choose their width among `width_px` times
    those (one common width for a pair: the same optics blur both wires), so
    that a measured width that is off, or a wire that is simply wider, is
    not taken for a second line. `noise_gray`: the std of the profile's
    noise per sample; `samples_per_px`: how many samples share one pixel of
    independent noise (profiles sampled every half pixel carry about half as
    much information per sample), so that the chi-square counts independent
    pixels. `bar_factors` (x `width_px`): the single line may also be a wire
    that wide before the blur (flat-topped: a near, thick conductor), which
    two thin lines would otherwise fit better. Separations and the curve's
    offset are in units of the two-line fit's width."""
    widths = None if width_factors is None else width_px * np.asarray(width_factors, float)
    bars = width_px * np.asarray(bar_factors, float)
    one = fit_one_line(offsets_px, profile, width_px, widths, bars)
    two = fit_two_lines(offsets_px, profile, width_px, widths)
    edge = fit_line_and_edge(offsets_px, profile, width_px, widths)[0]
    return _judge(one, two, noise_gray, samples_per_px, shape_tol, edge)


def _judge(
    one: LineFit,
    two: LineFit,
    noise_gray: float,
    samples_per_px: float,
    shape_tol: float,
    edge: LineFit | None = None,
) -> MergeTest:
    # The line model is only as good as the real line-spread shape (a
    # rendered or photographed wire is not exactly a blurred bar): a shape
    # error of `shape_tol` of the line's contrast per sample counts as noise,
    # so a strong lone wire is not "two lines" for its shape alone.
    var = max(noise_gray, 1e-9) ** 2 + (shape_tol * float(np.abs(one.amplitudes[0]))) ** 2
    chi2_unit = var * max(samples_per_px, 1.0)
    delta = (one.rss - two.rss) / chi2_unit
    edge_delta = float("inf") if edge is None else (edge.rss - two.rss) / chi2_unit
    a = two.amplitudes
    same_sign = np.sign(a[0]) == np.sign(a[1]) and np.sign(a[0]) == np.sign(one.amplitudes[0])
    big = max(float(np.max(np.abs(a))), 1e-12)
    minor = float(np.min(np.abs(a)) / big) if same_sign else 0.0
    return MergeTest(
        delta_chi2=float(max(delta, 0.0)),
        separation_widths=float(abs(two.centres_px[1] - two.centres_px[0]) / two.width_px),
        minor_share=minor,
        curve_off_widths=float(np.min(np.abs(two.centres_px)) / two.width_px),
        one=one,
        two=two,
        edge_delta_chi2=float(max(edge_delta, 0.0)),
        edge=edge,
    )


def segment_merge_tests(
    offsets_px: np.ndarray,
    profiles: np.ndarray,
    noise_gray: np.ndarray,
    width_px: float,
    samples_per_px: float,
    width_factors=None,
    bar_factors=(0.0,),
    shape_tol: float = 0.0,
    with_edge: bool = True,
) -> list[MergeTest | None]:
    """`merge_test` on each segment's mean profile (rows of `profiles`);
    None where a segment has no profile. `with_edge=False` skips the
    line-beside-an-edge fit (the costliest of the three; `edge_delta_chi2`
    is then inf) for callers that read only the one- and two-line fits."""
    ok = np.all(np.isfinite(profiles), axis=1) & np.isfinite(noise_gray) & (noise_gray > 0)
    out: list[MergeTest | None] = [None] * len(profiles)
    if not ok.any():
        return out
    widths = None if width_factors is None else width_px * np.asarray(width_factors, float)
    bars = width_px * np.asarray(bar_factors, float)
    ones = fit_lines(offsets_px, profiles[ok], 1, width_px, widths, bars)
    twos = fit_lines(offsets_px, profiles[ok], 2, width_px, widths)
    edges = (
        fit_line_and_edge(offsets_px, profiles[ok], width_px, widths)
        if with_edge
        else [None] * len(ones)
    )
    for i, one, two, edge in zip(np.flatnonzero(ok), ones, twos, edges, strict=True):
        out[i] = _judge(one, two, float(noise_gray[i]), samples_per_px, shape_tol, edge)
    return out


def _centre_std(offsets_px, fit: LineFit, k: int, noise_gray: float, samples_per_px: float) -> float:
    """Std (px) of line k's centre in the least-squares fit `fit`, from the
    Jacobian of the full model (background, every amplitude and every centre
    free) at the fit: the noise-only scatter of that centre."""
    u = np.asarray(offsets_px, np.float64)
    c = np.asarray(fit.centres_px, np.float64)
    h = 1e-3 * fit.width_px
    cols = [line_design(u, c, fit.width_px, fit.bar_px)]
    for i in range(len(c)):
        up, dn = c.copy(), c.copy()
        up[i] += h
        dn[i] -= h
        d = (line_design(u, up, fit.width_px, fit.bar_px) - line_design(u, dn, fit.width_px, fit.bar_px))
        cols.append((d[:, 2 + i] * fit.amplitudes[i] / (2 * h))[:, None])
    J = np.concatenate(cols, axis=1)
    cov = np.linalg.pinv(J.T @ J) * max(noise_gray, 1e-9) ** 2 * max(samples_per_px, 1.0)
    return float(np.sqrt(max(cov[2 + len(c) + k, 2 + len(c) + k], 0.0)))


def centre_std_px(offsets_px, fit: LineFit, k: int, noise_gray: float, samples_per_px: float) -> float:
    """Std (px) of line k's centre in `fit`: the noise-only scatter
    (`_centre_std`) and the centre grid's rounding together."""
    step = CENTRE_STEP_WIDTHS * fit.width_px
    return float(np.hypot(_centre_std(offsets_px, fit, k, noise_gray, samples_per_px), step / np.sqrt(12.0)))


def wire_centre_offsets(
    offsets_px,
    tests,
    noise_gray,
    samples_per_px: float,
    two_min_delta_chi2: float,
    two_min_share: float,
    use: np.ndarray,
    reach_widths: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Per segment, where the line model puts the wire's centre relative to
    the curve (px; 0 = on the curve) and that centre's noise-only std
    (the grid step's rounding included).

    The curve sits on the ridge the localisation map finds; the gray-level
    line fit is a second, independent estimator of the same centre, which
    models a neighbour explicitly (the two-line fit, where it is resolved:
    delta chi-square and the weaker line's share at least the given values)
    where the ridge filter is pulled by it. Their disagreement beyond the
    noise is the systematic localisation error this photo shows.

    Only segments in `use` (bool: those where the curve is on a ridge) whose
    line has the wire's contrast sign (the sign of most segments' lines) and
    lies within `reach_widths` line widths of the curve count: a line
    further out is something else the profile holds (an insulator beside
    the end, a stronger neighbour), which the conductor checks judge, not a
    wire centre. NaN elsewhere."""
    n = len(tests)
    c, s = np.full(n, np.nan), np.full(n, np.nan)
    fits = [None] * n
    for i, t in enumerate(tests):
        if t is None or not use[i] or not np.isfinite(noise_gray[i]):
            continue
        two = t.delta_chi2 >= two_min_delta_chi2 and t.minor_share >= two_min_share
        fit = t.two if two else t.one
        k = int(np.argmin(np.abs(fit.centres_px)))
        fits[i] = (fit, k)
    signs = [np.sign(f.amplitudes[k]) for f, k in (x for x in fits if x is not None)]
    if not signs:
        return c, s
    wire_sign = 1.0 if np.sum(signs) >= 0 else -1.0
    for i, x in enumerate(fits):
        if x is None:
            continue
        fit, k = x
        if np.sign(fit.amplitudes[k]) != wire_sign or abs(fit.centres_px[k]) > reach_widths * fit.width_px:
            continue
        c[i] = float(fit.centres_px[k])
        s[i] = centre_std_px(offsets_px, fit, k, float(noise_gray[i]), samples_per_px)
    return c, s


def systematic_offset_px(centres_px: np.ndarray, stds_px: np.ndarray) -> float:
    """RMS of the segments' centre offsets beyond their noise: sqrt(mean(c^2
    - s^2)) over segments with an estimate, each term floored at 0 (NaN if none)."""
    ok = np.isfinite(centres_px) & np.isfinite(stds_px)
    if not ok.any():
        return float("nan")
    return float(np.sqrt(np.mean(np.maximum(centres_px[ok] ** 2 - stds_px[ok] ** 2, 0.0))))
