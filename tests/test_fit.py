"""Estimators on rendered scenes: recovery, refinement properties, jit, x64 scoping."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scenes import END_ZONE_SPEC, curve_rms_px, decode, padded_view, paper_view
from support import XLA_COMPILE, jax_events

import sagjax
from sagjax import _refine as RF
from sagjax._camera import camera_from_dict

# Rows of the paper tables used here (at 0.3 scale): lab level 11.5 cm,
# lab 19.7 cm (large sag/span, where the parabola misfits), inclined lab, field.
ROWS = [0, 12, 18, 24]


@pytest.mark.parametrize("row", ROWS)
def test_refine_recovers_known_sag(row):
    scene, img, rec = paper_view(row)
    m = sagjax.measure(rec, image=img)
    assert m.status == "ok", m.message
    err = m.sag_m / scene.truth["sag_m"] - 1
    # At 0.3 scale (~1700 px span) the curve is pinned to ~0.05 px; the sag to
    # well under 0.3 % (the full-size benchmark holds the 0.05 % claim).
    assert abs(err) < 3e-3, err
    assert curve_rms_px(m.curve_px, scene.truth["centreline_px"]) < 0.5


@pytest.mark.parametrize("row", ROWS)
def test_paper_method_within_its_published_error(row):
    scene, img, rec = paper_view(row)
    m = sagjax.measure(rec, image=img, method="paper")
    assert m.status == "ok", m.message
    assert m.method == "paper" and m.model == "parabola"
    # The paper reports < 1 % mean error. At 0.3 scale (integer-row quantisation
    # of the sag) these four rows measure +0.26, +0.15, -0.70 and +0.15 %: a
    # regression of ~0.3 % in the method, or a 1 % bias, fails.
    assert abs(m.sag_m / scene.truth["sag_m"] - 1) < 0.01


def test_catenary_beats_parabola_at_large_sag():
    """Lab stage 3 (sag/span ~20 %): the parabola is biased by ~0.5 %, the catenary not."""
    scene, img, rec = paper_view(12)
    cat = sagjax.measure(rec, image=img, model="catenary")
    par = sagjax.measure(rec, image=img, model="parabola")
    assert cat.status == "ok"
    # The parabola may be refused for its misfit (its wire points scatter more);
    # its candidate sag is what shows the bias.
    e_cat = abs(cat.sag_m / scene.truth["sag_m"] - 1)
    e_par = abs(par.diagnostics["candidate_sag_m"] / scene.truth["sag_m"] - 1)
    assert e_cat < e_par
    assert e_par > 2e-3
    assert par.diagnostics["wire_residual_rms_px"] > cat.diagnostics["wire_residual_rms_px"]


def test_refinement_never_lowers_seed_fitness_and_reports_solver():
    scene, img, rec = paper_view(0)
    rng = np.random.default_rng(3)
    rec = dict(rec, ends_px=(np.asarray(rec["ends_px"]) + rng.normal(0, 3, (2, 2))).tolist())
    m = sagjax.measure(rec, image=img)
    d = m.diagnostics
    assert m.fitness >= d["fitness_seed"]
    # One entry per solver run: coarse BFGS, 2 px BFGS, then per hypothesis
    # its BFGS (the seed's was the 2 px one) and its polish.
    n_h = len(d["hypotheses"])
    assert len(d["iterations"]) >= 3 and all(i > 0 for i in d["iterations"])
    assert len(d["solver_results"]) == len(d["iterations"])
    assert all(isinstance(r, str) for r in d["solver_results"])
    assert n_h >= 1
    # Ends may slide, but never beyond the tanh bound of 3 click sigmas.
    assert np.all(np.abs(m.ends_px - m.ends_px_clicked) <= 3 * rec["click_sigma_px"] + 1e-9)


def _fitted_span(m, rec):
    """(camera, level Span through the fitted ends) of a measurement; call
    inside `jax.enable_x64(True)`."""
    span = RF.Span(
        jnp.asarray(m.ends_px),
        jnp.asarray(rec["ranges_m"], float),
        jnp.asarray(0.0),
        jnp.asarray(0.0),
    )
    return camera_from_dict(rec["camera"]), span


def test_grad_of_fitness_matches_finite_differences():
    scene, img, rec = paper_view(0)
    m = sagjax.measure(rec, image=img)
    maps = m.fit.fine_maps
    with jax.enable_x64(True):
        cam, span = _fitted_span(m, rec)

        def f(x):
            s = RF.Span(
                span.ends_px + x[1:].reshape(2, 2), span.ranges_m, span.roll_deg, span.pitch_deg
            )
            return RF.curve_fitness(
                maps, RF.span_curve("catenary", cam, s, x[0], RF.curve_samples(2048))
            )

        # Slightly off the optimum, where the gradient is not ~0.
        x0 = jnp.array([m.fit.k * 1.002, 0.4, -0.3, 0.2, 0.5])
        g = np.asarray(jax.grad(f)(x0))
        fd = []
        for i, h in enumerate([1e-6, 1e-3, 1e-3, 1e-3, 1e-3]):
            e = jnp.zeros(5).at[i].set(h)
            fd.append((float(f(x0 + e)) - float(f(x0 - e))) / (2 * h))
    # Bilinear sampling is piecewise linear: central differences with a
    # sub-pixel step agree to a few per cent.
    np.testing.assert_allclose(g, fd, rtol=0.05, atol=1e-3 * np.max(np.abs(fd)))


@pytest.mark.parametrize("method", ["refine", "paper"])
def test_no_xla_compilation_on_a_second_record_of_the_same_size(method):
    """Every XLA compilation counts, eager ops included (an eager loop over a
    fresh closure compiles on every call)."""
    _, img, rec = paper_view(0)
    _, img2, rec2 = paper_view(1)
    sagjax.measure(rec, image=img, method=method)
    n_compiles, _ = jax_events(lambda: sagjax.measure(rec2, image=img2, method=method), XLA_COMPILE)
    assert n_compiles == 0


@pytest.mark.parametrize("method", ["refine", "paper"])
def test_no_xla_compilation_for_another_photo_size_in_the_same_bucket(method):
    """Photos of different sizes share compiled code when the shapes sent to
    jitted code fall in one bucket (tile index, reduced map, curve sample
    counts, camera size as data): a crew's photo of a new size costs no
    compilation."""
    _, img, rec = paper_view(0)
    _, img2, rec2 = padded_view(1)
    assert img2.shape != img.shape
    sagjax.measure(rec, image=img, method=method)
    n_compiles, m2 = jax_events(
        lambda: sagjax.measure(rec2, image=img2, method=method), XLA_COMPILE
    )
    assert n_compiles == 0
    assert m2.diagnostics["image_size_px"] == [img2.shape[1], img2.shape[0]]


def test_padded_curve_samples_change_no_fitness():
    """`Samples` padded beyond n (the end point repeated) give the fitness and
    its gradient of the unpadded n samples, and the same first n points."""
    _, img, rec = paper_view(0)
    m = sagjax.measure(rec, image=img)
    n = 2500
    padded = RF.curve_samples(n)
    assert padded.size > n
    with jax.enable_x64(True):
        cam, span = _fitted_span(m, rec)
        exact = RF.Samples(jnp.asarray(n, jnp.int32), n)

        def f(k, samples):
            return RF.curve_fitness(
                m.fit.fine_maps, RF.span_curve("catenary", cam, span, k, samples)
            )

        k = jnp.asarray(m.fit.k * 1.002)
        np.testing.assert_allclose(
            RF.span_curve("catenary", cam, span, k, padded)[:n],
            RF.span_curve("catenary", cam, span, k, exact),
            rtol=1e-14,
        )
        (va, ga), (vb, gb) = (jax.value_and_grad(f)(k, s) for s in (padded, exact))
    assert float(va) > 0 and np.isfinite(float(ga)) and float(ga) != 0.0
    np.testing.assert_allclose([va, ga], [vb, gb], rtol=1e-12)


def test_no_recompilation_for_same_image_size():
    """A second record of the same image size (other span, other ends) must not trace again."""
    _, img, rec = paper_view(0)
    _, img2, rec2 = paper_view(1)
    assert img.shape == img2.shape
    sagjax.measure(rec, image=img)
    before = {
        f: f._cache_size() for f in (RF.refine, RF.grid_fitness, RF.span_curve, RF.station_profiles)
    }
    sagjax.measure(rec2, image=img2)
    after = {f: f._cache_size() for f in before}
    assert after == before


def test_results_do_not_depend_on_global_x64_flag():
    """sagjax scopes float64 itself: the user's flag is untouched and irrelevant."""
    _, img, rec = paper_view(18)
    assert not jax.config.jax_enable_x64
    a = sagjax.measure(rec, image=img)
    assert not jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        b = sagjax.measure(rec, image=img)
        assert jax.config.jax_enable_x64
    finally:
        jax.config.update("jax_enable_x64", False)
    # Identical computation path under the scoped flag: equal to float64 round-off.
    assert abs(a.sag_m - b.sag_m) <= 1e-9 * a.sag_m


def test_clutter_edge_does_not_capture_ridge_but_captures_paper_filter():
    """The ridge response prefers the thin wire over a strong step edge next to it."""
    from sagjax import _evidence as ev

    img = np.full((120, 200), 190.0, np.float32)
    img[60, :] -= 25.0  # a one-pixel wire
    img[80:, :] -= 90.0  # a roof/horizon edge
    R = ev.ridge_response(img, 1.2)[:, 100]
    G = ev.paper_response(img)[:, 100]
    assert int(np.argmax(R)) == 60
    assert int(np.argmax(G)) in (79, 80)


@pytest.mark.parametrize(
    "shape", [(4426, 5686), (3024, 4032), (3001, 4003), (1500, 2000), (1201, 1601)]
)
def test_coarse_reduction_is_an_area_mean(shape):
    """The coarse image is the f x f block mean of the photo (f the smallest
    integer that brings it to <= COARSE_TARGET_PX), odd sizes included; the
    uint8 roundings bounded."""
    H, W = shape
    f = RF.coarse_factor(W, H)
    assert max(H, W) / f <= RF.COARSE_TARGET_PX and (
        f == 1 or max(H, W) / (f - 1) > RF.COARSE_TARGET_PX
    )
    gray = np.random.default_rng(0).integers(0, 256, (H, W), dtype=np.uint8)
    small, f_out = RF._reduce(gray)
    assert f_out == f and small.dtype == np.float32
    assert small.shape == (H // f, W // f)
    ref = gray[: H // f * f, : W // f * f].reshape(H // f, f, W // f, f).mean(axis=(1, 3))
    if f & (f - 1) == 0:  # halvings: the last in float32, each earlier one rounds by <= 0.5
        tol = 0.5 * max(np.log2(f) - 1, 0)
    else:  # one uint8 area resize
        tol = 0.5
    np.testing.assert_allclose(small, ref, atol=tol + 1e-3)


def test_excess_scatter_removes_station_noise_and_keeps_smooth_deviations():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 200)
    noise = rng.normal(0.0, 0.6, t.size)
    smooth = 0.8 * np.sin(2 * np.pi * 2 * t)  # RMS 0.57 px
    assert RF.excess_scatter(noise) < 0.1  # raw RMS 0.6 px: all noise
    assert RF.excess_scatter(smooth + noise) == pytest.approx(0.8 / np.sqrt(2), abs=0.08)
    gaps = smooth + noise
    gaps[::3] = np.nan  # stations without a wire point are skipped, not bridged
    assert RF.excess_scatter(gaps) == pytest.approx(0.8 / np.sqrt(2), abs=0.1)
    assert np.isnan(RF.excess_scatter(np.array([0.1, np.nan, 0.2])))


def _half_seen_wire(seen_to: float, n: int = 1000, seed: int = 5):
    """Segment-station profiles (offsets -8..8 px) of a clear wire (a ridge of
    std 1 px, 20 noise sigmas) on the curve over arc fractions 0.03..seen_to,
    noise only beyond (an occluded rest of the span)."""
    rng = np.random.default_rng(seed)
    offs = np.linspace(-8.0, 8.0, 65)
    tf = np.linspace(0.03, 0.97, n)
    prof = rng.normal(0.0, 1.0, (n, offs.size))
    prof[tf < seen_to] += 20.0 * np.exp(-0.5 * offs**2)
    return offs, prof, tf


def test_support_is_the_seen_share_of_the_curve_wherever_segment_boundaries_fall():
    # The share follows the occlusion's edge in steps of at most a quarter
    # segment, whichever partition the ends give; one partition (switch:
    # SUPPORT_PHASES = 1) counts the cut segment as seen or unseen, a jump of
    # a whole segment between edges 0.3 % of the span apart.
    edges = np.linspace(0.55, 0.65, 41)
    shares = []
    for e in edges:
        offs, prof, tf = _half_seen_wire(e)
        shares.append(RF.support_share(offs, prof, tf, RF.SEGMENT_SNR_MIN, 1.0))
    shares = np.array(shares)
    assert np.all(np.diff(shares) >= -1e-9)  # more wire seen: never less support
    # a quarter segment of the 94 % of the curve that carries stations
    assert np.max(np.diff(shares)) <= 1.0 / (4 * RF.N_SEGMENTS * 0.94) + 2e-3
    # A clear wire over part of a segment makes its mean a ridge, so the
    # share reads high by up to a segment, never more.
    seen = (edges - 0.03) / 0.94  # the true share of the curve's stations
    assert np.all((shares >= seen - 1e-3) & (shares <= seen + 1.0 / (RF.N_SEGMENTS * 0.94)))


def _jpeg_sky_with_line(contrast: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A JPEG'd 400 x 300 sky (noise std 2 gray) with a dark line of std 1 px
    and `contrast` gray levels along a straight curve; returns (gray, curve)."""
    import cv2

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:300, 0:400]
    line_y = 140.0 + (xx - 20.0) * 30.0 / 360.0
    g = 128.0 + rng.normal(0.0, 2.0, yy.shape) - contrast * np.exp(-0.5 * (yy - line_y) ** 2)
    g = np.clip(np.round(g), 0, 255).astype(np.uint8)
    g = cv2.imdecode(cv2.imencode(".jpg", g, [cv2.IMWRITE_JPEG_QUALITY, 80])[1], 0)
    curve = np.stack([np.linspace(20, 380, 400), np.linspace(140, 170, 400)], axis=1)
    return g.astype(np.float32), curve


def test_scatter_points_need_a_peak_above_the_backgrounds_own_peaks():
    """The edge-penalised station map clips ~40 % of a JPEG'd sky's samples
    to exactly 0, so the wire points' null (a robust sigma of the far
    samples, ~0) calls nearly any positive peak a wire point: on noise
    alone ~40 % of the stations, scattered ~1 px. The scatter check's points
    must beat the maxima of windows far from the curve
    (`_refine.station_threshold`, 10 % false alarms by construction): on
    noise they stay rare, and a visible line still gives one at nearly
    every station, on the line."""
    from sagjax import _evidence as ev

    def stations(gray, curve):
        with jax.enable_x64(True):
            station = RF.dense_maps(ev.ridge_response(gray, RF.STATION_SIGMA_PX), 1.0)
            loc = RF.dense_maps(ev.ridge_response(gray, RF.STATION_SIGMA_PX, 0.0), 1.0)
            return RF.analyse_stations(station, curve, loc=loc)

    for seed in range(3):
        gray, curve = _jpeg_sky_with_line(0.0, seed)
        noise = stations(gray, curve)
        assert noise.supported.mean() > 0.3  # the wire points' own null
        assert noise.detected.mean() < 0.15
        gray, curve = _jpeg_sky_with_line(10.0, seed)
        seen = stations(gray, curve)
        assert seen.detected.mean() > 0.8
        assert seen.detected_rms_px < 0.3


@pytest.mark.parametrize("seed", [1, 3])
def test_an_end_zone_does_not_drag_the_curve_or_the_interval(seed):
    """A conductor that runs over its pin insulators (0.5 m above the
    catenary over the 4 m next to each support, `synth.SceneSpec.end_zone_m`)
    while the clicks stay on the attachment points: the answer is ok, the
    curve stays on the catenary over the middle 90 % of the span (within
    0.15 blur FWHM RMS), and the linear 95 % interval holds the true sag.
    benchmarks/end_zones.py measures the same over zone lengths, rises and
    two views."""
    from sagjax import synth

    scene = synth.render(END_ZONE_SPEC, seed=seed)
    m = sagjax.measure(dict(scene.record, image="x.jpg"), image=decode(scene), uncertainty="linear")
    assert m.status == "ok", m.message
    t = scene.truth
    truth = np.asarray(t["centreline_px"])
    s = np.asarray(t["centreline_s_m"]) / t["span_m"]
    middle = truth[(s >= 0.05) & (s <= 0.95)]
    assert curve_rms_px(middle, np.asarray(m.curve_px)) < 0.15 * t["lsf_fwhm_px"]
    lo, hi = m.uncertainty["linear"]["interval_95_m"]
    assert lo <= t["sag_m"] <= hi
    for end in m.diagnostics["end_zones"] or []:
        assert f"end {end}" in m.message and "overlay" in m.message, m.message


def test_an_end_zone_is_named_in_the_message_without_an_interval_too():
    """`uncertainty="none"` (the library's default) gives the same end-zone
    note as the linear and MCMC messages: the ok answer says where to look."""
    from sagjax import synth

    scene = synth.render(END_ZONE_SPEC, seed=1)
    m = sagjax.measure(dict(scene.record, image="x.jpg"), image=decode(scene))
    assert m.status == "ok" and m.diagnostics["end_zones"] == [2], m.message
    assert "next to end 2 the wire runs beside the curve" in m.message, m.message


def test_the_coarse_grid_counts_only_lines_along_the_curve():
    # A faint wire along one curve; strong texture across another (short
    # lines at right angles to it, as the ridges of a cloud or of foliage cut
    # a deep curve): the isotropic ridge map prefers the texture, the grid's
    # oriented strength (`OrientedMaps`) the wire.
    H, W = 300, 400
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    img = 180.0 - 5.0 * np.exp(-0.5 * ((yy - 80.0) / 0.8) ** 2)
    stripes = (np.abs(yy - 200.0) < 12.0) & (np.mod(xx, 4.0) < 1.0)
    noise = np.random.default_rng(3).normal(0.0, 1.5, (H, W))  # sets the map's saturation
    img = np.asarray(img - 45.0 * stripes + noise, np.float32)
    iso = RF.dense_maps(sagjax._evidence.ridge_response(img, RF.COARSE_SIGMA_PX), 1.0)
    oriented = RF.oriented_maps(img, 1.0, RF.COARSE_SIGMA_PX, float(iso.sat))
    x = np.linspace(20.0, W - 20.0, 300)

    def along(y):
        return jnp.asarray(np.stack([x, np.full_like(x, y)], axis=1))

    wire, texture = along(80.0), along(200.0)
    assert float(RF.curve_fitness(iso, texture)) > float(RF.curve_fitness(iso, wire))
    assert float(RF.oriented_curve_fitness(oriented, wire)) > 3.0 * float(
        RF.oriented_curve_fitness(oriented, texture)
    )


def test_a_curve_touching_a_strong_line_does_not_lead_the_oriented_grid():
    # A faint wire along one curve; a strong line that another curve only
    # touches over a few of its parts (a deep curve tangent to a skyline or a
    # field edge). The isotropic grid's mean prefers the touching curve; the
    # oriented strength's median over the parts, which the second pass's
    # start is ranked by, the wire.
    H, W = 300, 400
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    img = 180.0 - 1.0 * np.exp(-0.5 * ((yy - 80.0) / 0.8) ** 2)
    img -= 60.0 * np.exp(-0.5 * ((yy - 250.0) / 0.8) ** 2)
    img += np.random.default_rng(4).normal(0.0, 1.5, (H, W))
    img = np.asarray(img, np.float32)
    iso = RF.dense_maps(sagjax._evidence.ridge_response(img, RF.COARSE_SIGMA_PX), 1.0)
    oriented = RF.oriented_maps(img, 1.0, RF.COARSE_SIGMA_PX, float(iso.sat))
    x = np.linspace(20.0, W - 20.0, 600)
    wire = jnp.asarray(np.stack([x, np.full_like(x, 80.0)], axis=1))
    # A parabola whose vertex touches the line at y = 250.
    deep = jnp.asarray(np.stack([x, 250.0 - 0.004 * (x - W / 2) ** 2], axis=1))
    assert float(RF.curve_fitness(iso, deep)) > float(RF.curve_fitness(iso, wire))
    assert float(RF.oriented_curve_fitness(oriented, wire)) > 10.0 * float(
        RF.oriented_curve_fitness(oriented, deep)
    )


def test_grid_peaks_are_the_local_maxima_away_from_the_best_highest_first():
    r = np.linspace(0.0, 0.3, 31)
    J = np.linspace(0.0, 0.05, 31)  # a rising floor: no plateaus
    J[[3, 10, 11, 12, 20, 30]] += [0.5, 1.0, 0.9, 0.2, 0.7, 0.6]  # 11, 12: the best's flank
    # min_sep 0.005 (less than a step): the flank is no local maximum, the
    # range's end at 30 is one.
    assert RF._grid_peaks(r, J, 10, 0.005).tolist() == [20, 30, 3]
    j, share = RF._rival_peak(r, J, 10, 0.005)
    assert j == 20 and share == pytest.approx(J[20] / J[10])
    # Maxima within min_sep of the best are not its rivals.
    assert RF._grid_peaks(r, J, 10, 0.09).tolist() == [20, 30]


def _family2_measured(set_seed: int, i: int):
    """(scene, measurement) of family 2's scene i of set `set_seed`, rendered
    and measured as benchmarks/families.py does."""
    from sagjax.synth import family2

    spec = family2.family2_set(i + 1, seed=set_seed)[i]
    scene = family2.render_family2(spec, seed=100003 * set_seed + i)
    rec = dict(scene.record, image="x.jpg")
    return scene, sagjax.measure(rec, image=decode(scene), uncertainty="none")


@pytest.mark.parametrize(
    "set_seed, i, first",
    [
        # 8 MP, a faint wire under a cumulus sky: the isotropic grid's best is
        # a deep curve through the cloud texture, ~300 px off the wire.
        (30, 77, ("no_evidence", "no_wire")),
        # 12 MP, overcast: the isotropic grid's best is on the range's edge
        # (sag/span 0.3), the wire at 0.05. The answer is judged on the grid
        # that seeded it, so it is not `at_grid_edge`.
        (43, 73, ("partial_evidence", "partial")),
    ],
)
def test_a_second_pass_from_the_oriented_grid_finds_the_wire_the_first_pass_missed(
    set_seed, i, first
):
    # The first pass finds no wire near the isotropic grid's choice; the
    # second, from the oriented grid's best, measures the wire.
    scene, m = _family2_measured(set_seed, i)
    assert m.diagnostics["first_pass"] == dict(zip(("status", "reason"), first, strict=True))
    assert m.status == "ok", m.message
    assert curve_rms_px(m.curve_px, scene.truth["centreline_px"]) < 0.5
    assert abs(m.sag_m / scene.truth["sag_m"] - 1) < 5e-3


def test_the_fallback_starts_from_a_grid_maximum_below_the_rival():
    # 2 MP, clear sky above a vertical configuration: both grids' best is a
    # deep curve ~300 px off the wire, and the isotropic grid's rival slot
    # holds a shoulder of that peak. The wire is the oriented grid's third
    # maximum (0.99 of its best): without the grids' further maxima as
    # starts (`_refine._grid_starts`) no hypothesis comes near it and the
    # answer is no_evidence (session 28, benchmarks/grid_starts_probe.py).
    scene, m = _family2_measured(62, 84)
    assert m.diagnostics["grid_fallback"] == {"status": "no_evidence", "reason": "no_wire"}
    assert m.status == "ok", m.message
    assert curve_rms_px(m.curve_px, scene.truth["centreline_px"]) < 0.5
    assert abs(m.sag_m / scene.truth["sag_m"] - 1) < 5e-3


def test_a_fallback_answer_is_at_the_grid_edge_by_its_own_k():
    k = np.linspace(0.0, 2.0, 21)
    r = np.linspace(0.0, 0.3, 21)
    seed = RF._Seed(
        k=0.5,
        ends_px=np.zeros((2, 2)),
        fitness_seed_coarse=1.0,
        grid_ratio=r,
        grid_k=k,
        grid_fitness=np.zeros(21),
        grid_best=20,  # the grid's best on the range's edge ...
        rival_share=0.0,
        rival=None,
    )
    assert RF._at_grid_edge(seed, 0.5)  # ... makes an ordinary answer at_grid_edge
    fallback = dataclasses.replace(seed, grid_starts=((0.5, np.zeros((2, 2))),))
    assert not RF._at_grid_edge(fallback, 0.5)  # far inside the range, whatever the best
    assert RF._at_grid_edge(fallback, 1.95)  # within the last step
    assert RF._at_grid_edge(fallback, 2.05)  # beyond it: the wire may sag more
    assert not RF._at_grid_edge(dataclasses.replace(seed, grid_best=3), 1.95)
