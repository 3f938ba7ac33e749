"""Clearance, tension and multi-conductor records (`sagjax._engineering`,
`sagjax._photo`).

Truth comes from `sagjax.synth` (its own Catenary and OpenCV projection,
independent of the package's geometry). Every photo here is 700 x 525 px, the
size tests/test_uncertainty.py uses, so JAX compiles the estimator once per
session; the expensive measurements are module fixtures.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scenes import CAMERA_HEIGHT_M, decode, three_phase
from scenes import FIELD_SPAN_SPEC as SPEC

import sagjax
from sagjax import _engineering as E
from sagjax import _result as R
from sagjax import cli, synth
from sagjax._camera import camera_from_dict
from sagjax._record import RecordError, record_from_dict, records_from_dict
from sagjax.synth.truth import _make_cam

HAWK_KG_PER_M = 0.976


def _tension_truth_n(c_m: float, mass_kg_per_m: float = HAWK_KG_PER_M) -> float:
    return mass_kg_per_m * E.G_M_PER_S2 * c_m


@pytest.fixture(scope="module")
def span():
    """One rendered level span (truth: sag 1.2 m, lowest point 7.8 m above the
    ground, camera 1.5 m up) measured with the linear budget, with clearance
    from the camera height and tension for ACSR Hawk."""
    scene = synth.render(SPEC, seed=5)
    gray = decode(scene)
    rec = dict(
        scene.record,
        image="scene.jpg",
        ground={"camera_height_m": CAMERA_HEIGHT_M, "camera_height_sigma_m": 0.02},
        conductor={"name": "ACSR Hawk"},
    )
    m = sagjax.measure(rec, image=gray, uncertainty="linear")
    assert m.status == "ok", m.message
    return scene, gray, rec, m


# ----------------------------------------------------------------------------
# The formulas, without a photo.


def _span_case(end1_m, end2_m, sag_m, model="catenary"):
    """Package quantities and synth truth for a span seen by SPEC's camera."""
    cam = _make_cam(SPEC)
    cat = synth.catenary_from_sag(end1_m, end2_m, sag_m)
    ends = np.array([cat.end_a_m, cat.end_b_m])
    px = cam.project(ends)
    ranges = np.linalg.norm(ends - cam.C, axis=1)
    from sagjax.synth.truth import _levelling_deg

    roll, pitch = _levelling_deg(cam.R)
    gamma = jnp.array([CAMERA_HEIGHT_M, 0.0, 0.0, 0.0, HAWK_KG_PER_M])
    with jax.enable_x64(True):
        camera = camera_from_dict(SPEC.camera)
        k = cat.span_m / cat.c_m  # the package's curve parameter of the true catenary
        out, _ = E.span_quantities(
            model, camera, jnp.asarray(px), jnp.asarray(ranges), k, roll, pitch, gamma, 1.0, False
        )
    return np.asarray(out), cat


def test_clearance_and_tension_formulas_match_synth_truth_level_span():
    out, cat = _span_case((0.0, 0.0, 9.0), (40.0, 0.0, 9.0), 1.2)
    s_low = np.clip(cat.s0_m, 0, cat.span_m)
    low_z = cat.points_m(np.array([s_low]))[0, 2]
    # Projection (cv2) and back-projection (the package) round trip: ~1e-7 relative.
    assert out[0] == pytest.approx(low_z, abs=1e-6)
    assert out[1] == pytest.approx(s_low, abs=1e-6)
    H = _tension_truth_n(cat.c_m)
    assert out[2] == pytest.approx(H, rel=1e-6)
    # T = H + w y at each support, y its height above the vertex (exact for a catenary).
    w = HAWK_KG_PER_M * E.G_M_PER_S2
    for T, z_end in zip(out[3:], (cat.end_a_m[2], cat.end_b_m[2]), strict=True):
        assert T == pytest.approx(H + w * (z_end - low_z), rel=1e-6)


def test_clearance_of_an_inclined_span_with_the_vertex_outside_is_the_lower_support():
    # 5 m rise over 40 m with 0.3 m sag: the vertex lies beyond end 1.
    out, cat = _span_case((0.0, 0.0, 8.0), (40.0, 0.0, 13.0), 0.3)
    assert cat.s0_m < 0
    assert out[1] == pytest.approx(0.0, abs=1e-9)
    assert out[0] == pytest.approx(8.0, abs=1e-6)
    # The supports' tensions differ by w * (height difference).
    w = HAWK_KG_PER_M * E.G_M_PER_S2
    assert out[4] - out[3] == pytest.approx(w * 5.0, rel=1e-6)


def test_parabola_tension_is_the_parabolic_approximation():
    out, cat = _span_case((0.0, 0.0, 9.0), (40.0, 0.0, 9.0), 1.2, model="parabola")
    # The package's k of the true catenary is read here as a parabola's, whose
    # sag is k S / 8: H = w S^2 / (8 sag_parabola) = w c.
    k = cat.span_m / cat.c_m
    sag_parabola = k * cat.span_m / 8
    w = HAWK_KG_PER_M * E.G_M_PER_S2
    assert out[2] == pytest.approx(w * cat.span_m**2 / (8 * sag_parabola), rel=1e-6)
    assert out[3] == pytest.approx(out[2] + w * (cat.span_m / 2) ** 2 / (2 * cat.c_m), rel=1e-6)


@pytest.mark.parametrize(
    "name, kcmil",
    [("Partridge", 266.8), ("Linnet", 336.4), ("Hawk", 477.0), ("Dove", 556.5), ("Drake", 795.0)],
)
def test_conductor_table_agrees_with_the_stranding(name, kcmil):
    """26/7 ACSR: aluminium area = kcmil x 0.5067 mm^2 in 26 wires, 7 steel
    wires of 0.778 the diameter; 2.703 and 7.78 g/cm^3; lay increments ~2.4 %
    (aluminium layers) and ~0.4 % (steel core). A typo in the table shows here."""
    a_al_mm2 = kcmil * 0.506707
    a_st_mm2 = a_al_mm2 * 7 * 0.778**2 / 26
    grams_per_m = a_al_mm2 * 2.703 * 1.024 + a_st_mm2 * 7.78 * 1.004
    assert E.CONDUCTORS[f"ACSR {name}"]["mass_kg_per_m"] == pytest.approx(
        grams_per_m / 1000, rel=0.005
    )


def test_conductor_table_lookup():
    assert E.conductor_by_name("ACSR Drake") == ("ACSR Drake", 1.628)
    assert E.conductor_by_name("drake") == ("ACSR Drake", 1.628)
    assert E.conductor_by_name("ACSR Nonesuch") is None


# ----------------------------------------------------------------------------
# Record fields.

_BASE = {
    "image": None,
    "camera": {"fx": 577.5, "fy": 577.5, "cx": 349.5, "cy": 262.0, "width": 700, "height": 525},
    "ends_px": [[65.0, 235.0], [634.0, 235.0]],
    "ranges_m": [44.7, 44.7],
}


def test_ground_and_conductor_fields_parse():
    rec = record_from_dict(
        dict(_BASE, ground={"camera_height_m": 1.4}, conductor={"mass_kg_per_m": 0.5})
    )
    assert rec.ground.kind == "camera_height" and rec.ground.camera_height_m == 1.4
    assert rec.ground.camera_height_sigma_m == 0.05  # the documented default
    assert rec.conductor_type.mass_kg_per_m == 0.5 and rec.conductor_type.name is None
    rec = record_from_dict(
        dict(_BASE, ground={"point_px": [300, 500], "range_m": 12.0}, conductor={"name": "Dove"})
    )
    assert rec.ground.kind == "point" and rec.ground.range_sigma_m == 0.05
    assert rec.conductor_type.name == "ACSR Dove"


@pytest.mark.parametrize(
    "extra, words",
    [
        ({"ground": {}}, "either 'camera_height_m'"),
        ({"ground": {"camera_height_m": 1.5, "point_px": [1, 2], "range_m": 3}}, "not both"),
        ({"ground": {"camera_height_m": 1500}}, "outside the plausible range"),
        ({"ground": {"point_px": [1, 2]}}, "needs both 'point_px'"),
        ({"ground": {"point_px": [900, 2], "range_m": 10}}, "outside the 700 x 525 image"),
        ({"ground": 1.5}, "'ground' must be an object"),
        ({"conductor": {"name": "ACSR Nonesuch"}}, "not in the built-in table"),
        ({"conductor": {"mass_kg_per_m": -1}}, "outside the plausible range"),
        ({"conductor": {}}, "needs 'mass_kg_per_m'"),
    ],
)
def test_bad_ground_or_conductor_is_refused_with_what_to_do(extra, words):
    with pytest.raises(RecordError, match=words):
        record_from_dict(dict(_BASE, **extra))


def test_unknown_ground_field_warns():
    rec = record_from_dict(dict(_BASE, ground={"camera_height": 1.5, "camera_height_m": 1.5}))
    assert any("did you mean 'camera_height_m'" in w for w in rec.warnings)


def test_conductors_list_parses_and_refuses_its_mistakes():
    multi = {k: v for k, v in _BASE.items() if k not in ("ends_px", "ranges_m")}
    entries = [
        {"name": "A", "ends_px": _BASE["ends_px"], "ranges_m": _BASE["ranges_m"]},
        {"name": "B", "ends_px": [[65.0, 250.0], [634.0, 250.0]], "ranges_m": [44.7, 44.8]},
    ]
    recs = records_from_dict(dict(multi, conductors=entries, roll_deg=1.0))
    assert [r.conductor_name for r in recs] == ["A", "B"]
    assert all(r.roll_deg == 1.0 for r in recs)  # shared fields reach every conductor
    with pytest.raises(RecordError, match="repeats the conductor name 'A'"):
        records_from_dict(dict(multi, conductors=[entries[0], entries[0]]))
    with pytest.raises(RecordError, match="both 'conductors' and a top-level"):
        records_from_dict(dict(_BASE, conductors=entries))
    with pytest.raises(RecordError, match=r"conductors\[2\] \('B'\): 'ranges_m'"):
        records_from_dict(dict(multi, conductors=[entries[0], dict(entries[1], ranges_m=[1])]))
    with pytest.raises(RecordError, match="non-empty list"):
        records_from_dict(dict(multi, conductors=[]))
    recs = records_from_dict(dict(multi, conductors=[dict(entries[0], pitch_deg=3.0)]))
    assert any("'pitch_deg': belongs to the whole photo" in w for w in recs[0].warnings)
    with pytest.raises(RecordError, match="sagjax.measure_photo"):
        record_from_dict(dict(multi, conductors=entries))


# ----------------------------------------------------------------------------
# Measured on a rendered photo.


def test_clearance_within_1_percent_and_covered(span):
    scene, _, _, m = span
    truth = scene.truth["lowest_point_height_m"]  # ground Z = 0, camera at 1.5 m
    d = m.to_dict()
    # At 700 px the sag is good to ~1.5 %, i.e. ~2 cm of a 7.8 m clearance; 1 %
    # is 8 cm.
    assert abs(d["clearance_m"] / truth - 1) < 0.01
    lo, hi = d["clearance_interval_95_m"]
    assert lo < truth < hi
    assert d["clearance_at_m"] == pytest.approx(20.0, abs=0.5)  # level span: mid-span
    assert d["clearance_at_fraction"] == pytest.approx(0.5, abs=0.0125)
    # The lowest point in the photo lies on the fitted curve.
    dist = np.min(np.linalg.norm(np.asarray(m.curve_px) - d["clearance_point_px"], axis=1))
    assert dist < 1.0
    assert "level ground 1.5 m" in d["clearance_ground"]


def test_clearance_budget_has_the_ground_and_the_sag_inputs(span):
    _, _, _, m = span
    rows = {r["input"]: r for r in m.engineering["clearance_budget"]}
    # The camera's height adds to the clearance one to one.
    assert rows["camera height (m)"]["sensitivity"] == pytest.approx(1.0)
    assert rows["camera height (m)"]["contribution_m"] == pytest.approx(0.02)
    assert "pitch (deg)" in rows and "wire localisation" in rows
    # The rows add in quadrature to the combined std (independent inputs).
    total = np.sqrt(sum(r["contribution_m"] ** 2 for r in rows.values()))
    assert total == pytest.approx(m.engineering["clearance_std_m"], rel=0.02)


def test_horizontal_tension_within_3_percent_and_covered(span):
    scene, _, _, m = span
    truth = _tension_truth_n(scene.truth["catenary_c_m"])
    d = m.to_dict()
    assert abs(d["horizontal_tension_n"] / truth - 1) < 0.03
    lo, hi = d["horizontal_tension_interval_95_n"]
    assert lo < truth < hi
    assert d["conductor_type"] == "ACSR Hawk" and d["conductor_mass_kg_per_m"] == HAWK_KG_PER_M
    assert d["tension_model"].startswith("catenary")
    # Level span: both supports carry the same tension, a little above H.
    t1, t2 = d["support_tension_n"]
    assert t1 == pytest.approx(t2, rel=1e-3) and t1 > d["horizontal_tension_n"]
    rows = {r["input"] for r in d["horizontal_tension_budget"]}
    assert "wire localisation, systematic" in rows
    json.dumps(d)  # JSON-ready


def test_linearity_of_the_derived_intervals_is_checked(span):
    """Each derived interval's linearity is measured and a warning names the
    quantity whose linear interval is off by more than LINEARITY_TOL."""
    _, _, _, m = span
    e = m.engineering
    # The clearance is linear in the sag (a shift); the horizontal tension
    # H = w S / k is not: with this 700 px photo's sag known to ~4 % (its
    # systematic wire term, 1.5 x the points' 0.24 px scatter) the +-2 u ends
    # of H are off by ~0.17 u, and the result says so.
    assert 0 <= e["clearance_linearity_u"] < 0.01 < E.LINEARITY_TOL
    dev = e["horizontal_tension_linearity_u"]
    assert 0 <= dev
    flagged = [w for w in m.warnings if "horizontal tension" in w and "not reliable" in w]
    assert bool(flagged) == (dev > E.LINEARITY_TOL), (dev, m.warnings)
    assert not any("clearance" in w and "not reliable" in w for w in m.warnings)
    bad = dict(e, horizontal_tension_linearity_u=0.3)
    (w,) = E.linearity_warnings(bad, "linear")
    assert "horizontal tension is not reliable" in w and "0.30 u" in w
    assert E.linearity_warnings(bad, "mcmc") == ()


def test_uncertainty_none_gives_the_estimates_without_intervals(span):
    _, gray, rec, m_lin = span
    m = sagjax.measure(rec, image=gray, uncertainty="none")
    d = m.to_dict()
    assert d["clearance_interval_95_m"] is None and d["clearance_budget"] is None
    assert d["clearance_m"] == pytest.approx(m_lin.clearance_m, abs=0.02)
    assert d["horizontal_tension_n"] == pytest.approx(m_lin.horizontal_tension_n, rel=0.01)


def test_mcmc_intervals_agree_with_linear(span):
    _, gray, rec, m_lin = span
    m = sagjax.measure(
        rec, image=gray, uncertainty="mcmc", mcmc_options={"n_steps": 400, "burn": 100, "seed": 1}
    )
    assert m.uncertainty and "mcmc" in m.uncertainty
    for key, std_key in (
        ("clearance_interval_95_m", "clearance_std_m"),
        ("horizontal_tension_interval_95_n", "horizontal_tension_std_n"),
    ):
        lin, mc = m_lin.engineering[key], m.engineering[key]
        u = m_lin.engineering[std_key]
        # Short chain: end-points within 0.5 u of the linear ones.
        assert abs(mc[0] - lin[0]) < 0.5 * u and abs(mc[1] - lin[1]) < 0.5 * u


def test_clearance_from_a_clicked_ground_point(span):
    scene, gray, rec, m_cam = span
    cam = _make_cam(SPEC)
    g_world = np.array([20.0, -12.0, 0.0])  # a point of the level ground in front of the span
    g_px = cam.project(g_world[None])[0]
    rec = dict(
        {k: v for k, v in rec.items() if k != "ground"},
        ground={"point_px": g_px.tolist(), "range_m": float(np.linalg.norm(g_world - cam.C))},
    )
    m = sagjax.measure(rec, image=gray, uncertainty="linear")
    truth = scene.truth["lowest_point_height_m"]
    assert abs(m.clearance_m / truth - 1) < 0.01
    lo, hi = m.engineering["clearance_interval_95_m"]
    assert lo < truth < hi
    rows = {r["input"] for r in m.engineering["clearance_budget"]}
    assert {"ground point y (px)", "ground point range (m)"} <= rows
    assert "camera height (m)" not in rows


def test_refused_result_carries_no_engineering_numbers(span):
    _, gray, rec, _ = span
    blank = np.full_like(gray, 180.0)
    m = sagjax.measure(rec, image=blank, uncertainty="linear")
    assert m.status != "ok"
    d = m.to_dict()
    assert d["clearance_m"] is None and d["horizontal_tension_n"] is None
    assert d["conductor_type"] == "ACSR Hawk"  # the inputs are still described


def test_no_ground_no_conductor_keeps_the_keys_empty(span):
    _, gray, rec, _ = span
    plain = {k: v for k, v in rec.items() if k not in ("ground", "conductor")}
    d = sagjax.measure(plain, image=gray).to_dict()
    assert set(R.ENGINEERING_KEYS) <= set(d)
    assert all(d[k] is None for k in R.ENGINEERING_KEYS)


# ----------------------------------------------------------------------------
# Every conductor of one photo.


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    gray, rec, truths = three_phase()
    folder = tmp_path_factory.mktemp("three_phase")
    cv2.imwrite(str(folder / rec["image"]), np.clip(gray, 0, 255).astype(np.uint8))
    rec = dict(rec, ground={"camera_height_m": CAMERA_HEIGHT_M}, conductor={"name": "ACSR Hawk"})
    path = folder / "three.json"
    path.write_text(json.dumps(rec))
    dup = json.loads(json.dumps(rec))
    dup["conductors"][2] = dict(dup["conductors"][1], name="B again")
    dup_path = folder / "dup.json"
    dup_path.write_text(json.dumps(dup))
    return path, dup_path, truths


def test_three_phase_photo_in_one_record(three, monkeypatch):
    path, _, truths = three
    from sagjax import _measure

    calls = []
    real = _measure.read_gray
    monkeypatch.setattr(_measure, "read_gray", lambda *a, **k: calls.append(a) or real(*a, **k))
    ms = sagjax.measure_photo(path, uncertainty="linear")
    assert len(calls) == 1  # one decode for the three conductors
    assert [m.conductor for m in ms] == ["A", "B", "C"]
    for m, t in zip(ms, truths, strict=True):
        assert m.status == "ok", (m.conductor, m.message)
        assert m.record == str(path)
        assert abs(m.sag_m / t["sag_m"] - 1) < 0.02
        assert abs(m.clearance_m / t["clearance_m"] - 1) < 0.01
        lo, hi = m.engineering["clearance_interval_95_m"]
        assert lo < t["clearance_m"] < hi
        assert abs(m.horizontal_tension_n / _tension_truth_n(t["catenary_c_m"]) - 1) < 0.03
    # Heights in order: A lowest, C highest (the drawn stack).
    assert ms[0].clearance_m < ms[1].clearance_m < ms[2].clearance_m


def test_two_conductors_on_the_same_wire_are_flagged(three):
    _, dup_path, _ = three
    ms = sagjax.measure_photo(dup_path, uncertainty="none")
    assert ms[0].status == "ok"
    for m in ms[1:]:
        assert m.status == "ambiguous"
        assert m.diagnostics["choice_reason"] == "same_wire"
        assert m.sag_m is None and m.clearance_m is None
    assert "'B again'" in ms[1].message and "'B'" in ms[2].message


def _run_cli(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_cli_one_line_and_one_json_object_per_conductor(three, tmp_path):
    path, dup_path, _ = three
    code, out, _ = _run_cli("measure", str(path), "--json", "--no-cache", "--uncertainty", "none")
    assert code == 0
    objs = [json.loads(line) for line in out.splitlines()]
    assert [o["conductor"] for o in objs] == ["A", "B", "C"]
    assert all(o["record"] == str(path) and o["clearance_m"] for o in objs)
    plot = tmp_path / "all.png"
    code, out, _ = _run_cli(
        "measure", str(dup_path), "--no-cache", "--uncertainty", "none", "--plot", str(plot)
    )
    assert code == 1  # two conductors refused
    lines = out.splitlines()
    assert len(lines) == 3
    assert lines[0].startswith(f"{dup_path} [A]: sag ") and "clearance" in lines[0]
    assert lines[1].startswith(f"{dup_path} [B]: AMBIGUOUS: ")
    assert plot.is_file()  # one overlay with every curve


def test_cli_a_conductors_list_of_one(three, tmp_path):
    """A "conductors" list with one entry is still measured photo-wise (it was
    refused as a record that "lists several conductors")."""
    path, _, _ = three
    rec = json.loads(path.read_text())
    rec["conductors"] = rec["conductors"][:1]
    one = tmp_path / "one.json"
    one.write_text(json.dumps(dict(rec, image=str(path.parent / rec["image"]))))
    code, out, _ = _run_cli("measure", str(one), "--json", "--no-cache", "--uncertainty", "none")
    assert code == 0, out
    (obj,) = [json.loads(line) for line in out.splitlines()]
    assert obj["conductor"] == "A" and obj["status"] == "ok", obj


def test_measure_many_gives_one_result_per_conductor(three, tmp_path):
    path, _, _ = three
    ms = sagjax.measure_many([path, tmp_path / "missing.json"], uncertainty="none")
    assert [m.conductor for m in ms] == ["A", "B", "C", None]
    assert [m.status for m in ms] == ["ok", "ok", "ok", "error"]
    with pytest.raises(RecordError, match="measure_photo"):
        sagjax.measure(path)


def test_cli_names_the_bad_conductor_entry(three, tmp_path):
    path, _, _ = three
    rec = json.loads(path.read_text())
    rec["conductors"][1]["ranges_m"] = [44.0, 44000.0]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(dict(rec, image=str(path.parent / rec["image"]))))
    code, out, _ = _run_cli("measure", str(bad), "--no-cache")
    assert code == 1
    assert out.startswith(f"{bad}: ERROR: conductors[2] ('B'): 'ranges_m[2]' = 44000 m")
    assert "Millimetres typed as metres?" in out


def test_readme_quotes_the_three_phase_line(three, monkeypatch):
    """The summary line the README quotes for this photo is what the CLI
    prints now (run from the record's folder, as the README's path shows)."""
    path, _, _ = three
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    quoted = re.search(r"```\n(three\.json \[A\]: .*?)\n```", readme, flags=re.S)
    assert quoted, "README quotes no 'three.json [A]:' line"
    monkeypatch.chdir(path.parent)
    code, out, _ = _run_cli("measure", path.name, "--no-cache")
    assert code == 0
    assert out.splitlines()[0] == quoted.group(1)
