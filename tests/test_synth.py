"""Tests for sagjax.synth: the truth must be exact, the rendering honest."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import cv2
import numpy as np
import pytest

from sagjax import synth
from sagjax.synth import Catenary, SceneSpec, catenary_from_sag, render
from sagjax.synth import family2 as f2
from sagjax.synth.support import supportability

# A small, quick scene (~0.3 MP) with every kind of clutter switched on.
SMALL = synth.with_image_scale(
    SceneSpec(neutral_cable=True, n_crossing_lines=2, n_occluders=1, n_neighbour_phases=3), 0.35
)


@pytest.fixture(scope="module")
def small_scene():
    return render(SMALL, seed=3)


@pytest.fixture(scope="module")
def paper_views():
    return synth.paper_table_views()


def _pinhole(K, dist, R, C, pts_world):
    """Independent projection (numpy, OpenCV's 5-term model)."""
    pc = (np.asarray(pts_world) - C) @ np.asarray(R).T
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K["fx"] * xd + K["cx"], K["fy"] * yd + K["cy"]], 1)


# ----------------------------------------------------------------------------
# Catenary truth.

SPANS = [
    ((0.0, 0.0, 9.0), (40.0, 0.0, 9.0), 1.2),  # level distribution span
    ((0.0, 0.0, 0.75), (1.0, 0.0, 0.75), 0.197),  # lab stage 3 (~20 % sag)
    ((3.0, 1.0, 0.55), (3.6, 1.8, 0.75), 0.115),  # inclined lab span, 20 % grade
    ((0.0, 0.0, 20.0), (70.0, 90.0, 5.0), 3.0),  # steep, skewed field span
    ((0.0, 0.0, 10.0), (100.0, 0.0, 25.0), 20.0),  # low point outside the span
]


@pytest.mark.parametrize("a,b,sag", SPANS)
def test_catenary_through_ends_with_requested_sag(a, b, sag):
    cat = catenary_from_sag(a, b, sag)
    ends = cat.points_m(np.array([0.0, cat.span_m]))
    np.testing.assert_allclose(ends, [a, b], atol=1e-9)
    # Sag = the largest VERTICAL distance to the chord, by dense sampling.
    s = np.linspace(0.0, cat.span_m, 400_001)
    p = cat.points_m(s)
    chord_z = a[2] + (b[2] - a[2]) * s / cat.span_m
    gap = chord_z - p[:, 2]
    assert gap.min() > -1e-12
    assert gap.max() == pytest.approx(sag, rel=1e-9)
    assert cat.sag_m == pytest.approx(sag, rel=1e-12)
    assert s[np.argmax(gap)] == pytest.approx(cat.s_sag_m, abs=2 * cat.span_m / 400_000)
    # The cable hangs in the vertical plane through both ends.
    u = np.array(b[:2]) - np.array(a[:2])
    cross = (p[:, 0] - a[0]) * u[1] - (p[:, 1] - a[1]) * u[0]
    assert np.max(np.abs(cross)) < 1e-9


@pytest.mark.parametrize("S,c", [(1.0, 0.7), (40.0, 170.0), (150.0, 3000.0), (30.0, 1e6)])
def test_level_catenary_sag_formula(S, c):
    cat = Catenary((0.0, 0.0, 9.0), (S, 0.0, 9.0), c)
    x = S / (2 * c)
    # c (cosh x - 1), written with expm1 so the nearly straight case keeps its digits.
    assert cat.sag_m == pytest.approx(c * (math.expm1(x) + math.expm1(-x)) / 2, rel=1e-9)
    assert cat.s_sag_m == pytest.approx(S / 2, abs=1e-9 * S)


def test_catenary_height_is_cosh():
    # The stable sinh-product form must equal the textbook c*cosh((s-s0)/c)+k.
    cat = catenary_from_sag((0, 0, 3.0), (50.0, 0, 11.0), 2.5)
    s = np.linspace(0, 50, 11)
    z = cat.points_m(s)[:, 2]
    ref = cat.c_m * np.cosh((s - cat.s0_m) / cat.c_m)
    np.testing.assert_allclose(z - z[0], ref - ref[0], atol=1e-10)


# ----------------------------------------------------------------------------
# Camera, record, truth.


@pytest.mark.parametrize(
    "yaw,pitch,roll", [(90, 0, 0), (17, 8, -2.5), (-120, 25, 3.9), (200, -10, 30)]
)
def test_pose_and_levelling_convention(yaw, pitch, roll):
    R = synth._rotation_world_to_cam(yaw, pitch, roll)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # Optical axis: heading yaw (counter-clockwise from east), elevation pitch.
    y, p, r = np.deg2rad([yaw, pitch, roll])
    np.testing.assert_allclose(
        R[2], [np.cos(p) * np.cos(y), np.cos(p) * np.sin(y), np.sin(p)], atol=1e-12
    )
    g_cam = R @ np.array([0.0, 0.0, -1.0])
    np.testing.assert_allclose(
        g_cam, [np.sin(r) * np.cos(p), np.cos(r) * np.cos(p), -np.sin(p)], atol=1e-12
    )
    r_rec, p_rec = synth._levelling_deg(R)
    assert (r_rec, p_rec) == (pytest.approx(roll, abs=1e-9), pytest.approx(pitch, abs=1e-9))


def test_levelling_matches_package_model():
    # The package levels with P_lev = level_rotation(roll, pitch) @ P_cam, in
    # which gravity must be exactly +Y.
    from sagjax._geometry import level_rotation

    for yaw, pitch, roll in [(10, 12, -3), (75, 4, 2)]:
        R = synth._rotation_world_to_cam(yaw, pitch, roll)
        r_rec, p_rec = synth._levelling_deg(R)
        g_lev = np.asarray(level_rotation(r_rec, p_rec)) @ (R @ np.array([0.0, 0.0, -1.0]))
        np.testing.assert_allclose(g_lev, [0, 1, 0], atol=1e-6)


def _check_record_truth(scene):
    rec, tr = scene.record, scene.truth
    cam = rec["camera"]
    pose = tr["camera_pose"]
    R, C = np.array(pose["R_world_to_cam"]), np.array(pose["position_m"])
    ends = np.array(tr["ends_world_m"])
    px = _pinhole(cam, cam["dist"], R, C, ends)
    np.testing.assert_allclose(rec["ends_px"], px, atol=1e-6)
    np.testing.assert_allclose(rec["ranges_m"], np.linalg.norm(ends - C, axis=1), rtol=1e-12)
    assert rec["ends_px"][0][0] < rec["ends_px"][1][0]  # end 1 is the left one
    # The recorded levelling obeys the accelerometer formula.
    r, p = np.deg2rad([rec["roll_deg"], rec["pitch_deg"]])
    g_cam = R @ np.array([0.0, 0.0, -1.0])
    np.testing.assert_allclose(
        g_cam, [np.sin(r) * np.cos(p), np.cos(r) * np.cos(p), -np.sin(p)], atol=1e-12
    )
    # Centreline: exact projection, from end 1 to end 2, dense, inside.
    cl = np.array(tr["centreline_px"])
    np.testing.assert_allclose(cl[0], rec["ends_px"][0], atol=1e-9)
    np.testing.assert_allclose(cl[-1], rec["ends_px"][1], atol=1e-9)
    assert np.max(np.linalg.norm(np.diff(cl, axis=0), axis=1)) <= 0.5
    H, W = scene.image.shape[:2]
    assert (cam["width"], cam["height"]) == (W, H)
    assert np.all((cl >= 0) & (cl <= [W - 1, H - 1]))
    cat = Catenary(tuple(ends[0]), tuple(ends[1]), tr["catenary_c_m"])
    np.testing.assert_allclose(
        cl,
        _pinhole(cam, cam["dist"], R, C, cat.points_m(np.array(tr["centreline_s_m"]))),
        atol=1e-6,
    )
    assert tr["sag_m"] == pytest.approx(cat.sag_m, rel=1e-12)
    assert tr["wire_fully_in_frame"]
    json.dumps(rec)
    json.dumps(tr)


def test_record_and_truth_are_exact(small_scene):
    _check_record_truth(small_scene)
    kinds = [c["kind"] for c in small_scene.truth["clutter_conductors"]]
    assert kinds.count("neighbour") == 3 and kinds.count("neutral") == 1 and "crossing" in kinds


def test_record_with_distortion_pitch_and_roll():
    spec = next(
        s
        for s in synth.broad_set(40, seed=11)
        if any(s.camera["dist"]) and s.roll_deg != 0 and s.pitch_deg != 0
    )
    scene = render(synth.with_image_scale(spec, 0.3), seed=0)
    _check_record_truth(scene)
    assert scene.record["pitch_deg"] == pytest.approx(spec.pitch_deg)
    assert scene.record["roll_deg"] == pytest.approx(spec.roll_deg)


def test_projection_matches_package_camera():
    # Same pixels from the package's own camera model (JAX) as from OpenCV.
    from sagjax._camera import camera_from_dict, project_cam

    spec = next(s for s in synth.broad_set(40, seed=11) if any(s.camera["dist"]))
    cam = synth._make_cam(spec)
    ends = np.array([spec.end1_m, spec.end2_m])
    pc = cam.to_cam(ends)
    ours = cam.project_cam(pc)
    theirs = np.asarray(project_cam(camera_from_dict(spec.camera), pc))
    np.testing.assert_allclose(ours, theirs, atol=1e-3)


def test_end_outside_image_is_refused():
    with pytest.raises(ValueError, match="outside the image"):
        render(synth.with_image_scale(SceneSpec(yaw_deg=60.0), 0.2))


# ----------------------------------------------------------------------------
# The paper's geometry.


def test_paper_views_reproduce_reported_distances(paper_views):
    assert len(paper_views) == 18 + 6 + 5  # Table 1: 3 stages x 6, Table 2: 6, Table 3: 5
    span = synth.paper_field_span_m()
    for v in paper_views:
        sp = v.spec
        cam = synth._make_cam(sp)
        ends = np.array([sp.end1_m, sp.end2_m])
        px = cam.project(ends)
        right = int(np.argmax(px[:, 0]))
        C = np.array(sp.position_m)
        assert np.linalg.norm(ends[right] - C) == pytest.approx(v.d_right_m, abs=1e-9)
        assert np.linalg.norm(ends[1 - right] - C) == pytest.approx(v.d_left_m, abs=1e-9)
        assert np.all((px > 0) & (px < [cam.width - 1, cam.height - 1]))
        assert sp.pitch_deg == 0 and sp.roll_deg == 0
        assert catenary_from_sag(ends[0], ends[1], sp.sag_m).sag_m == pytest.approx(v.true_sag_m)
        if v.table == 3:
            assert np.hypot(*(ends[1] - ends[0])[:2]) == pytest.approx(span)
            assert synth._ends_margin_px(sp) >= 0.05 * cam.width
        else:
            assert np.hypot(*(ends[1] - ends[0])[:2]) == pytest.approx(1.0)
    assert [v.reported_sag_m for v in paper_views][:2] == [
        pytest.approx(0.115028),
        pytest.approx(0.116222),
    ]


def test_paper_views_scaled_keep_geometry(paper_views):
    small = synth.paper_table_views(image_scale=0.25)
    for v, s in zip(paper_views, small, strict=True):
        assert s.spec.position_m == v.spec.position_m
        assert s.spec.camera["width"] == 1422 and s.spec.camera["fx"] == pytest.approx(4470.9 / 4)
        assert s.spec.camera["cx"] == pytest.approx((2843.1 + 0.5) / 4 - 0.5)
        assert synth._ends_margin_px(s.spec) > 0


# ----------------------------------------------------------------------------
# Rendering.


def _profile_contrast(scene) -> float:
    """Mean gray on the centreline minus the mean a few px off it (both
    sides, along the local normal), over unoccluded centreline points."""
    img = scene.image.astype(np.float32)
    img = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    cl = np.array(scene.truth["centreline_px"])
    vis = ~np.array(scene.truth["centreline_occluded"])
    t = np.gradient(cl, axis=0)
    nrm = np.stack([-t[:, 1], t[:, 0]], 1) / np.linalg.norm(t, axis=1, keepdims=True)
    off = scene.truth["wire_width_px"][1] / 2 + 4.0

    def sample(p):
        return cv2.remap(
            img,
            p[:, None, 0].astype(np.float32),
            p[:, None, 1].astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )[:, 0]

    on = sample(cl)[vis]
    side = 0.5 * (sample(cl + off * nrm) + sample(cl - off * nrm))[vis]
    return float(np.mean(on - side))


def _expected_contrast(scene) -> float:
    """Peak of a box profile (width w, contrast k) blurred by the PSF and the
    pixel footprint: k erf(w / (2 sqrt(2) s)), s^2 = sigma_psf^2 + 1/12."""
    tr = scene.truth
    k = tr["wire_gray"] - tr["background_gray_median"]
    w = float(np.mean(tr["wire_width_px"]))
    s_eff = math.sqrt(scene.spec.psf_sigma_px**2 + 1.0 / 12.0)
    return k * math.erf(w / (2 * math.sqrt(2) * s_eff))


@pytest.mark.parametrize("which", ["small", "lab", "faint"])
def test_wire_darkens_sky_and_thread_brightens_lab(which, small_scene, paper_views):
    if which == "small":  # dark 12 mm conductor, ~0.17 px wide, clutter around
        scene = small_scene
    elif which == "lab":  # white 1 mm thread, ~1.2 px wide, dark background
        scene = render(synth.with_image_scale(paper_views[0].spec, 0.25), seed=1)
        _check_record_truth(scene)
    else:  # faint sub-pixel wire, JPEG at 85
        spec = SceneSpec(wire_contrast=25.0, n_neighbour_phases=0, jpeg_quality=85, diameter_m=0.02)
        scene = render(synth.with_image_scale(spec, 0.3), seed=2)
    measured, expected = _profile_contrast(scene), _expected_contrast(scene)
    assert (measured > 0) == (scene.spec.polarity == "bright")
    # Loose: sky gradients and clouds bias a one-image estimate of a faint wire.
    assert abs(measured) > 0.3 * abs(expected), (measured, expected)


@pytest.mark.parametrize("diameter_m,contrast", [(0.012, 60.0), (0.02, 25.0), (0.08, 40.0)])
def test_wire_profile_matches_partial_coverage(diameter_m, contrast):
    # The same seed without the wire gives the same background and noise, so
    # the difference isolates the rendered wire (PSF, quantisation and JPEG
    # included): its peak must follow the partial-coverage model.
    spec = synth.with_image_scale(
        SceneSpec(
            diameter_m=diameter_m,
            wire_contrast=contrast,
            n_neighbour_phases=0,
            n_crossing_lines=0,
            jpeg_quality=95,
        ),
        0.3,
    )
    with_wire = render(spec, seed=5)
    without = render(dataclasses.replace(spec, wire_contrast=0.0), seed=5)
    diff = with_wire.image.astype(np.float32) - without.image.astype(np.float32)
    measured = _profile_contrast(dataclasses.replace(with_wire, image=diff))
    expected = _expected_contrast(with_wire)
    # Measured ratio ~0.95 for all three: the bilinear sampling in
    # `_profile_contrast` adds blur (a tent, variance 1/6 px^2) the model
    # leaves out, which alone predicts 0.93.
    assert 0.85 < measured / expected < 1.05, (measured, expected)


def test_occluder_hides_part_but_not_the_ends(small_scene):
    occ = np.array(small_scene.truth["centreline_occluded"])
    assert 0.0 < occ.mean() < 0.5
    assert not occ[:10].any() and not occ[-10:].any()


def test_render_is_deterministic(small_scene):
    again = render(SMALL, seed=3)
    assert again.jpeg_bytes == small_scene.jpeg_bytes
    assert np.array_equal(again.image, small_scene.image)
    assert again.truth == small_scene.truth and again.record == small_scene.record
    other = render(SMALL, seed=4)
    assert other.jpeg_bytes != small_scene.jpeg_bytes
    # The seed varies clutter and noise, never the measured conductor.
    assert other.truth["centreline_px"] == small_scene.truth["centreline_px"]


def test_image_is_the_decoded_jpeg(small_scene):
    decoded = cv2.imdecode(np.frombuffer(small_scene.jpeg_bytes, np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(decoded, small_scene.image)
    gray = render(synth.with_image_scale(SceneSpec(color=False, n_trees=0), 0.2), seed=0)
    assert gray.image.ndim == 2 and gray.image.dtype == np.uint8


# ----------------------------------------------------------------------------
# Random set.


def test_broad_set_is_solvable_and_varied():
    specs = synth.broad_set(40, seed=5)
    assert synth.broad_set(10, seed=5) == specs[:10]
    for s in specs:
        assert synth._scene_ok(s, 0.03)
    spans = [np.hypot(*np.subtract(s.end2_m, s.end1_m)[:2]) for s in specs]
    assert min(spans) < 2.0 and max(spans) > 60.0
    assert any(any(s.camera["dist"]) for s in specs)
    assert any(s.pitch_deg > 0 for s in specs) and any(s.roll_deg != 0 for s in specs)
    assert len({(s.camera["width"], s.camera["height"]) for s in specs}) >= 4
    assert {s.background for s in specs} == {"sky", "field", "lab"}


@pytest.mark.parametrize("difficulty", ["easy", "hard"])
def test_difficulties_render(difficulty):
    spec = synth.random_scene_spec(np.random.default_rng(1), difficulty=difficulty)
    scene = render(synth.with_image_scale(spec, 0.25), seed=0)
    _check_record_truth(scene)


# ----------------------------------------------------------------------------
# Files and CLI.


def test_write_scene_roundtrip_and_refuses_overwrite(small_scene, tmp_path):
    path = synth.write_scene(small_scene, tmp_path / "out", "s1")
    rec = json.loads(path.read_text())
    assert rec["image"] == "s1.jpg"
    assert (tmp_path / "out" / "s1.jpg").read_bytes() == small_scene.jpeg_bytes
    truth = json.loads((tmp_path / "out" / "s1.truth.json").read_text())
    assert truth["sag_m"] == small_scene.truth["sag_m"]
    with pytest.raises(FileExistsError):
        synth.write_scene(small_scene, tmp_path / "out", "s1")
    synth.write_scene(small_scene, tmp_path / "out", "s1", overwrite=True)


def test_cli_writes_then_refuses(tmp_path, capsys):
    from sagjax import _cli_synth

    parser = argparse.ArgumentParser(prog="sagjax")
    _cli_synth.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        ["synth", str(tmp_path), "--kind", "lab", "--seed", "2", "--scale", "0.2"]
    )
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "lab_2.json" in out and "0.1150" in out
    assert (tmp_path / "lab_2.jpg").exists()
    assert _cli_synth.run(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "overwrite" in err[0]


# ----------------------------------------------------------------------------
# Second family and supportability.

_F2_CAMERA = {"fx": 900.0, "fy": 900.0, "cx": 499.5, "cy": 374.5, "width": 1000, "height": 750}


def _clean_f2(**kw) -> f2.Family2Spec:
    """A 40 m span seen from 45 m by a 0.75 MP camera, sky only, no sensor
    noise, no colour fringes: the wire profile alone (sharpening kept)."""
    base = dict(
        camera=_F2_CAMERA,
        position_m=(20.0, -45.0, 1.5),
        yaw_deg=90.0,
        pitch_deg=8.0,
        roll_deg=0.0,
        end1_m=(0.0, 0.0, 9.0),
        end2_m=(40.0, 0.0, 9.0),
        sag_m=1.0,
        diameter_m=0.04,
        configuration="single",
        n_buildings=0,
        n_trees=0,
        treeline=False,
        sky="overcast",
        wire_contrast=60.0,
        glint=0.0,
        chromatic_px=0.0,
        read_noise=0.0,
        shot_noise=0.0,
        grain_px=0.0,
        jpeg_quality=100,
        color=False,
    )
    return f2.Family2Spec(**{**base, **kw})


def test_family2_is_deterministic_and_in_the_first_familys_format(small_scene):
    spec = f2.family2_set(1, seed=3, image_size=(800, 600))[0]
    a, b = f2.render_family2(spec, seed=1), f2.render_family2(spec, seed=1)
    assert a.jpeg_bytes == b.jpeg_bytes and a.truth == b.truth and a.record == b.record
    assert f2.render_family2(spec, seed=2).jpeg_bytes != a.jpeg_bytes
    # the record is the first family's, key for key; the truth has all its keys and more
    assert set(a.record) == set(small_scene.record)
    assert set(small_scene.truth) <= set(a.truth)
    assert a.image.shape[:2] == (600, 800)
    assert len(a.truth["others_centreline_px"]) == len(a.truth["clutter_conductors"])
    assert a.truth["lsf_fwhm_px"] > 0.5 and a.truth["profile_fwhm_px"] >= a.truth["lsf_fwhm_px"]
    _check_record_truth(a)


@pytest.mark.parametrize("lsf", ["cauchy", "disc"])
def test_family2_truth_centreline_is_the_ridge(lsf):
    # Stations over the middle 80 %: the darkest point of the profile across
    # the wire (a parabola through the three lowest samples, 0.25 px apart)
    # sits on the true centreline. The profile is symmetric by construction;
    # what remains is the sky's gradient and 8-bit quantisation (< 0.1 px).
    scene = f2.render_family2(_clean_f2(lsf=lsf, sharpen_amount=0.6), seed=0)
    tp = np.asarray(scene.truth["centreline_px"])
    k = np.arange(int(0.1 * len(tp)), int(0.9 * len(tp)), 10)
    tang = np.gradient(tp, axis=0)[k]
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    nrm = np.stack([-tang[:, 1], tang[:, 0]], 1)
    d = np.arange(-3.0, 3.01, 0.25)
    pts = (tp[k][:, None, :] + d[None, :, None] * nrm[:, None, :]).astype(np.float32)
    gray = scene.image.astype(np.float32)
    prof = cv2.remap(gray, pts[..., 0], pts[..., 1], cv2.INTER_CUBIC)
    i = np.clip(np.argmin(prof, axis=1), 1, len(d) - 2)
    r = np.arange(len(k))
    y0, y1, y2 = prof[r, i - 1], prof[r, i], prof[r, i + 1]
    off = d[i] + 0.25 * 0.5 * (y0 - y2) / np.maximum(y0 - 2 * y1 + y2, 1e-6)
    assert np.median(np.abs(off)) < 0.08 and np.percentile(np.abs(off), 95) < 0.2, off


def test_family2_set_sizes_layouts_and_inputs():
    specs = f2.family2_set(60, seed=0)
    assert f2.family2_set(10, seed=0) == specs[:10]
    mp = np.array([s.camera["width"] * s.camera["height"] / 1e6 for s in specs])
    assert mp.min() >= 2.0 and mp.max() <= 25.0
    assert all(np.any((mp >= lo) & (mp < hi)) for lo, hi in ((2, 5), (5, 12), (12, 25)))
    aspects = {round(s.camera["width"] / s.camera["height"], 2) for s in specs}
    assert {1.33, 1.5, 1.78} <= aspects
    assert {s.configuration for s in specs} == {"flat", "vertical", "delta", "single"}
    assert {s.lsf for s in specs} == {"cauchy", "disc"} and {s.kind for s in specs} == {
        "field",
        "lab",
    }
    assert any(s.neutral for s in specs) and any(s.n_crossing_front for s in specs)
    assert any(s.n_crossing_behind for s in specs) and len({s.jpeg_quality for s in specs}) > 10
    for s in specs:
        assert synth._scene_ok(s, 0.03)


def test_psf_kernel_and_profile_table():
    for lsf in ("cauchy", "disc"):
        spec = _clean_f2(lsf=lsf)
        k = f2.psf_kernel(spec)
        assert k.shape[0] == k.shape[1] and k.shape[0] % 2 == 1
        assert abs(float(k.sum()) - 1.0) < 1e-5 and np.allclose(k, k.T) and np.allclose(k, k[::-1])
    g = f2._ProfileTable.gaussian(1.3)
    assert g.lsf_fwhm_px == pytest.approx(2.3548 * 1.3, rel=2e-3)
    # a wide wire's profile is flat-topped at 1 and as wide as the wire
    assert g.alpha(np.array([0.0]), np.array([20.0]))[0] == pytest.approx(1.0)
    assert g.fwhm_with_width(20.0) == pytest.approx(20.0, abs=0.05)


def test_supportability_rule():
    clean = supportability(f2.render_family2(_clean_f2(read_noise=1.5), seed=0))
    assert clean["supportable"] and clean["median_segment_snr"] > 20 and clean["clear_share"] == 1.0
    faint = supportability(
        f2.render_family2(_clean_f2(read_noise=3.0, wire_contrast=4.0, diameter_m=0.01), seed=0)
    )
    assert not faint["supportable"] and faint["median_segment_snr"] < 5
    # Three phases on a crossarm seen broadside from 45 m: 1 m apart in depth,
    # ~2 px apart in the image, closer than the blur resolves.
    flat = supportability(
        f2.render_family2(_clean_f2(read_noise=1.5, configuration="flat", target_phase=1), seed=0)
    )
    assert not flat["supportable"] and flat["clear_share"] < 0.9
    assert flat["nearest_other_fwhm_median"] < 1.5


def test_supportability_of_a_first_family_scene(small_scene):
    s = supportability(small_scene)
    assert len(s["segment_snr"]) == 16 and s["blur_fwhm_px"] > 2.0
    assert s["nearest_other_px_min"] < s["nearest_other_px_median"] < np.inf
    assert s["occluded_fraction"] == small_scene.truth["occluded_fraction"]
    assert isinstance(s["supportable"], bool) and json.dumps(s)


# ----------------------------------------------------------------------------
# End zones: the painted wire leaves the catenary near a support.


def test_end_zone_paints_the_wire_off_the_catenary_only_there():
    """`end_zone_m` / `end_zone_rise_m`: the painted wire runs above the
    catenary by rise x sin(pi s / length) within the zone (0 at the
    attachment) and on it elsewhere; the truth stays the catenary's, and the
    photo differs from the zone-free one only near that end."""
    base = synth.with_image_scale(SceneSpec(n_neighbour_phases=0, n_crossing_lines=0), 0.35)
    zone = dataclasses.replace(base, end_zone_m=(4.0, 0.0), end_zone_rise_m=0.5)
    plain, lifted = render(base, seed=1), render(zone, seed=1)
    assert "wire_centreline_px" not in plain.truth
    for key in ("sag_m", "centreline_px", "ends_px"):
        assert lifted.truth[key] == plain.truth[key]
    cat = Catenary(*map(tuple, lifted.truth["ends_world_m"]), lifted.truth["catenary_c_m"])
    s = np.linspace(0.0, cat.span_m, 401)
    wire = synth.truth.EndZoneWire(cat, (4.0, 0.0), 0.5)
    lift = wire.points_m(s)[:, 2] - cat.points_m(s)[:, 2]
    assert lift[0] == pytest.approx(0.0, abs=1e-12)
    assert lift[s <= 4.0].max() == pytest.approx(0.5, rel=1e-3)
    assert np.all(lift[s > 4.0] == 0.0)
    # In the image: the painted centreline is up to ~rise x f / depth px off
    # the catenary near end 1, on it at end 2.
    painted, truth = (np.asarray(lifted.truth[k]) for k in ("wire_centreline_px", "centreline_px"))
    off = np.array([np.min(np.linalg.norm(truth - p, axis=1)) for p in painted[::8]])
    x_zone = truth[0, 0] + (truth[-1, 0] - truth[0, 0]) * 4.0 / cat.span_m
    assert off.max() > 3.0
    assert np.all(off[painted[::8, 0] > x_zone + 2.0] < 0.3)
    # Pixels change only near the zone (JPEG's 8 px blocks spread it a little).
    diff = np.abs(lifted.image.astype(float) - plain.image.astype(float)).max(axis=-1)
    changed_x = np.flatnonzero(diff.max(axis=0) > 4)
    assert len(changed_x) and changed_x.max() < x_zone + 10.0


def test_end_zone_spec_is_checked():
    with pytest.raises(ValueError, match="end_zone_m"):
        SceneSpec(end_zone_m=(-1.0, 0.0))
    with pytest.raises(ValueError, match="leave no span"):
        SceneSpec(end_zone_m=(25.0, 20.0))
