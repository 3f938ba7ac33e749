"""Records: every bad input gets a clear message (library) and a clean exit (CLI)."""

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

import sagjax
from sagjax import RecordError, load_record
from sagjax._record import check_geometry
from sagjax.cli import main
from sagjax.samples import demo_record_path

CAM = {
    "fx": 1000.0,
    "fy": 1000.0,
    "cx": 319.5,
    "cy": 239.5,
    "width": 640,
    "height": 480,
    "dist": [0, 0, 0, 0, 0],
}
GOOD = {
    "image": "photo.png",
    "camera": CAM,
    "ends_px": [[40.0, 100.0], [600.0, 110.0]],
    "ranges_m": [20.0, 21.0],
    "click_sigma_px": 2.0,
    "range_sigma_m": 0.05,
}


@pytest.fixture
def folder(tmp_path):
    img = np.full((480, 640), 180, np.uint8)
    cv2.imwrite(str(tmp_path / "photo.png"), img)
    return tmp_path


def _write(folder, rec, name="rec.json"):
    p = folder / name
    p.write_text(json.dumps(rec))
    return p


def test_good_record_loads(folder):
    r = load_record(_write(folder, GOOD))
    assert r.image_path == folder / "photo.png"
    np.testing.assert_array_equal(r.ends_px, GOOD["ends_px"])
    np.testing.assert_array_equal(r.range_sigma_m, [0.05, 0.05])


def test_camera_may_be_a_file_path(folder):
    (folder / "cam.json").write_text(json.dumps(CAM))
    r = load_record(_write(folder, dict(GOOD, camera="cam.json")))
    assert r.camera["fx"] == 1000.0


BAD = [
    ({k: v for k, v in GOOD.items() if k != "ranges_m"}, "missing field 'ranges_m'"),
    ({k: v for k, v in GOOD.items() if k != "ends_px"}, "missing field 'ends_px'"),
    (dict(GOOD, ranges_m=[20.0, -1.0]), "positive"),
    (dict(GOOD, ranges_m=[20.0, 0.0]), "positive"),
    (dict(GOOD, ranges_m="20, 21"), "ranges_m"),
    (dict(GOOD, ends_px=[[40.0, 100.0]]), "two \\[x, y\\] pixel pairs"),
    (dict(GOOD, ends_px=[[40.0, 100.0], [40.5, 100.5]]), "coincide"),
    (dict(GOOD, ends_px=[[40.0, 100.0], [700.0, 110.0]]), "outside the 640 x 480 image"),
    (dict(GOOD, ends_px=[[40.0, -3.0], [600.0, 110.0]]), "outside"),
    (dict(GOOD, click_sigma_px=0), "click_sigma_px"),
    (dict(GOOD, click_sigma_px="2"), "finite number"),
    (dict(GOOD, wire_bias_px=-0.1), "'wire_bias_px' must not be negative"),
    (dict(GOOD, camera={"fx": 1000.0}), "missing 'fy'"),
    (dict(GOOD, camera="nope.json"), "camera file not found"),
    (dict(GOOD, image=5), "'image' must be a file name"),
]


@pytest.mark.parametrize("rec, msg", BAD)
def test_bad_records_raise_clear_errors(folder, rec, msg):
    with pytest.raises(RecordError, match=msg):
        load_record(_write(folder, rec))


def test_not_json_and_missing_record(folder):
    (folder / "x.json").write_text("{not json")
    with pytest.raises(RecordError, match="not valid JSON"):
        load_record(folder / "x.json")
    with pytest.raises(RecordError, match="not found"):
        load_record(folder / "missing.json")


def test_missing_and_corrupt_image(folder):
    with pytest.raises(sagjax.ImageError, match="relative to the record"):
        sagjax.measure(_write(folder, dict(GOOD, image="gone.jpg")))
    (folder / "broken.jpg").write_bytes(b"\xff\xd8\xff\xe0 this is not a jpeg")
    with pytest.raises(sagjax.ImageError):
        sagjax.measure(_write(folder, dict(GOOD, image="broken.jpg")))


def test_camera_size_must_match_image(folder):
    cam = dict(CAM, width=1280, height=960, cx=639.5, cy=479.5)
    rec = dict(GOOD, camera=cam)
    with pytest.raises(
        sagjax.MeasureError, match="camera is for 1280 x 960 px but the image is 640 x 480"
    ):
        sagjax.measure(_write(folder, rec))


@pytest.mark.parametrize("method", ["refine", "paper"])
def test_blank_photo_is_refused_not_measured(folder, method):
    """No wire between the ends: a status, not a number."""
    rng = np.random.default_rng(0)
    img = np.clip(180 + rng.normal(0, 3, (480, 640)), 0, 255).astype(np.uint8)
    cv2.imwrite(str(folder / "photo.png"), img)
    m = sagjax.measure(_write(folder, GOOD), method=method)
    assert m.status == "no_evidence", (m.status, m.message)
    assert m.sag_m is None
    assert "wire" in m.message


def test_cli_continues_after_a_failing_record(folder, capsys):
    good = _write(folder, GOOD, "good.json")
    bad = _write(folder, dict(GOOD, ranges_m=[20.0, -1.0]), "bad.json")
    missing = folder / "missing.json"
    code = main(
        [
            "measure",
            str(bad),
            str(good),
            str(missing),
            "--json",
            "--no-cache",
            "--uncertainty",
            "none",
        ]
    )
    out = capsys.readouterr()
    lines = [json.loads(line) for line in out.out.strip().splitlines()]
    assert len(lines) == 3
    assert lines[0]["status"] == "error" and "positive" in lines[0]["message"]
    assert lines[1]["status"] == "no_evidence"  # blank photo: processed, refused
    assert lines[2]["status"] == "error" and "not found" in lines[2]["message"]
    assert code == 1
    assert "Traceback" not in out.err


def test_cli_usage_error_exit_code(capsys):
    with pytest.raises(SystemExit) as e:
        main(["measure"])
    assert e.value.code == 2
    assert main([]) == 2


def test_plot_never_overwrites_inputs(folder, capsys):
    rec = _write(folder, GOOD, "good.json")
    before = (folder / "photo.png").read_bytes()
    code = main(
        [
            "measure",
            str(rec),
            "--plot",
            str(folder / "photo.png"),
            "--json",
            "--no-cache",
            "--uncertainty",
            "none",
        ]
    )
    d = json.loads(capsys.readouterr().out.strip())
    assert code == 1 and d["status"] == "error" and "overwrite" in d["message"]
    assert (folder / "photo.png").read_bytes() == before


# ----------------------------------------------------------------------------
# Plausibility limits (sagjax._record.LIMITS): an error beyond the hard limit,
# a warning for an unusual value, silence for a normal one.


def _cam(**kw):
    return dict(CAM, **kw)


def _load(folder, rec, name="rec.json"):
    return load_record(_write(folder, rec, name))


# (mutation of GOOD, what the RecordError must say)
HARD = [
    (dict(ranges_m=[20.0, 35000.0]), r"'ranges_m\[2\]' = 35000 m .*0\.3 to 2000 m.*Millimetres"),
    (dict(ranges_m=[0.02, 21.0]), r"'ranges_m\[1\]' = 0\.02 m .*plausible.*Kilometres"),
    (dict(ranges_m=[1e-6, 1e-6]), r"'ranges_m\[1\]' = 1e-06 m is outside the plausible range"),
    (dict(ranges_m=[2500.0, 2600.0]), r"'ranges_m\[1\]' = 2500 m .*0\.3 to 2000 m"),
    (dict(range_sigma_m=20.0), r"'range_sigma_m\[1\]' = 20 m .*0 to 10 m"),
    (dict(range_sigma_m=[0.05, 6.0]), r"'range_sigma_m\[2\]' = 6 m \(28\.6 % of the 21 m range\)"),
    (dict(range_scale_sigma=0.5), r"'range_scale_sigma' = 0\.5 is outside .*0 to 0\.1"),
    (dict(click_sigma_px=0.0), r"'click_sigma_px' = 0 px is outside the plausible range"),
    (dict(click_sigma_px=-1.0), r"'click_sigma_px' = -1 px"),
    (dict(click_sigma_px=40.0), r"'click_sigma_px' = 40 px \(6\.25 % of the image's longer side"),
    (dict(roll_deg=60.0), r"'roll_deg' = 60 deg .*-45 to 45 deg"),
    (dict(pitch_deg=-85.0), r"'pitch_deg' = -85 deg .*-80 to 80 deg"),
    (dict(level_sigma_deg=1e9), r"'level_sigma_deg\[roll\]' = 1e\+09 deg .*0 to 10 deg"),
    (dict(level_sigma_deg=[0.2, 11.0]), r"'level_sigma_deg\[pitch\]' = 11 deg"),
    (dict(wire_bias_px=12.0), r"'wire_bias_px' = 12 px .*0 to 10 px"),
    (dict(camera=_cam(width=20, cx=9.5)), r"'camera width' = 20 px .*32 to 40000 px"),
    (dict(camera=_cam(fx=5.0, fy=5.0)), r"'camera fx' = 5 px \(a field of view of 178 deg"),
    (dict(camera=_cam(fx=1e6, fy=1e6)), r"'camera fx' = 1e\+06 px .*5 to 150 deg"),
    (dict(camera=_cam(fy=2100.0)), r"'camera fx / fy' = 0\.47619 .*0\.5 to 2"),
    (dict(camera=_cam(cx=700.0)), r"'camera cx' = 700 px .*-0\.5 to 0\.5 of the image side"),
    (dict(camera=_cam(dist=[6.0, 0, 0, 0, 0])), r"'camera dist k1' = 6 .*-5 to 5"),
    (dict(camera=_cam(dist=[0, 60.0, 0, 0, 0])), r"'camera dist k2' = 60 "),
    (dict(camera=_cam(dist=[0, 0, 0.3, 0, 0])), r"'camera dist p1' = 0\.3 "),
    (dict(camera=_cam(dist=[0, 0, 0, 0, -600.0])), r"'camera dist k3' = -600 "),
    # Within each coefficient's limit, but r (1 + k1 r^2) turns round before the corners.
    (dict(camera=_cam(dist=[-1.0, 0, 0, 0, 0])), r"camera 'dist' .* folds back inside the image"),
    (dict(camera_std={"fx": 600.0}), r"'camera_std fx' = 600 px \(60 % of fx\)"),
    (dict(camera_std={"cy": 300.0}), r"'camera_std cy' = 300 px \(62\.5 % of the image side\)"),
    (dict(camera_std={"k2": 20.0}), r"'camera_std k2' = 20 .*0 to 10"),
    (dict(camera_std={"p2": 2.0}), r"'camera_std p2' = 2 .*0 to 1"),
]


@pytest.mark.parametrize("change, msg", HARD)
def test_hard_limits_refuse_naming_field_value_range(folder, change, msg):
    with pytest.raises(RecordError, match=msg) as e:
        _load(folder, dict(GOOD, **change))
    text = str(e.value)
    assert text.startswith(str(folder / "rec.json") + ": ")
    if "plausible" in text:
        # ... the range and the reason, and (capitalised) what to do.
        assert re.search(r"plausible range \(.+\): .+\. [A-Z].+\.$", text), text


# (mutation of GOOD, the warning it must give); each still loads.
UNUSUAL = [
    (dict(ranges_m=[20.0, 350.0]), r"^'ranges_m\[2\]' = 350 m is unusual \(usually 0\.5 to 300 m"),
    (dict(range_sigma_m=2.0), r"^'range_sigma_m\[1\]' = 2 m is unusual"),
    (dict(range_sigma_m=1.5), r"^'range_sigma_m\[1\]' = 1\.5 m \(7\.5 % of the 20 m range\)"),
    (dict(range_scale_sigma=0.05), r"^'range_scale_sigma' = 0\.05 is unusual"),
    (dict(click_sigma_px=12.0), r"^'click_sigma_px' = 12 px is unusual \(usually 0\.1 to 10 px"),
    (dict(click_sigma_px=0.05), r"^'click_sigma_px' = 0\.05 px is unusual"),
    (dict(roll_deg=20.0), r"^'roll_deg' = 20 deg is unusual"),
    (dict(pitch_deg=70.0), r"^'pitch_deg' = 70 deg is unusual"),
    (dict(level_sigma_deg=3.0), r"^'level_sigma_deg\[roll\]' = 3 deg is unusual"),
    (dict(wire_bias_px=5.0), r"^'wire_bias_px' = 5 px is unusual"),
    (dict(camera=_cam(fx=150.0, fy=150.0)), r"^'camera fx' = 150 px \(a field of view of 130 deg"),
    (dict(camera=_cam(fy=1050.0)), r"^'camera fx / fy' = 0\.952381 is unusual"),
    (dict(camera=_cam(cx=400.0)), r"^'camera cx' = 400 px \(\+12\.6 % of the 640 px side"),
    (dict(camera=_cam(dist=[2.0, 0, 0, 0, 0])), r"^'camera dist k1' = 2 is unusual"),
    (dict(camera=_cam(dist=[0, 0, 0, 0.05, 0])), r"^'camera dist p2' = 0\.05 is unusual"),
    (dict(camera_std={"fx": 100.0}), r"^'camera_std fx' = 100 px \(10 % of fx\) is unusual"),
    (dict(camera_std={"k1": 2.0}), r"^'camera_std k1' = 2 is unusual"),
]


@pytest.mark.parametrize("change, msg", UNUSUAL)
def test_unusual_values_warn_and_load(folder, change, msg):
    r = _load(folder, dict(GOOD, **change))
    assert any(re.search(msg, w) for w in r.warnings), r.warnings
    assert all("measured as given" in w for w in r.warnings), r.warnings


def test_normal_records_are_silent(folder):
    r = _load(folder, GOOD)
    assert r.warnings == ()
    assert check_geometry(r, r.camera).warnings == ()
    for path in [*Path(__file__).parents[1].glob("data/*/record.json"), demo_record_path()]:
        r = load_record(path)
        assert r.warnings == (), (path, r.warnings)
        assert check_geometry(r, r.camera).warnings == (), path


def test_implied_span_limits(folder):
    """The span the clicks and ranges imply through the camera (checked once
    the photo's pixel grid is known, from measure)."""

    def geometry(**change):
        r = _load(folder, dict(GOOD, **change))
        return check_geometry(r, r.camera).warnings

    # 0.3 m ranges, 560 px apart at fx = 1000 px: a 16 cm span.
    with pytest.raises(RecordError, match=r"'span' = 0\.16\d* m .*0\.2 to 2000 m"):
        geometry(ranges_m=[0.3, 0.3])
    # A 116 deg lens and ranges of ~2 km: a 2.9 km span.
    with pytest.raises(RecordError, match=r"'span' = 29\d\d\.?\d* m .*outside"):
        geometry(camera=_cam(fx=200.0, fy=200.0), ranges_m=[1900.0, 1990.0])
    with pytest.raises(RecordError, match=r"'chord slope' = 82\.\d deg .*0 to 80 deg"):
        geometry(ends_px=[[300.0, 10.0], [340.0, 470.0]])
    # Unusual: a steep chord, a span nearly along the line of sight, an end at the border.
    (w,) = geometry(ends_px=[[300.0, 10.0], [600.0, 470.0]])
    assert re.match(r"'chord slope' = 56\.7 deg .* is unusual", w), w
    (w,) = geometry(ranges_m=[5.0, 40.0])
    assert re.match(r"'view angle' = 7\.\d+ deg \(the ranges differ by 35 m, 9\d\.\d % of", w), w
    (w,) = geometry(ends_px=[[1.0, 100.0], [600.0, 110.0]])
    assert re.match(r"'ends_px\[1\]' = \(1, 100\) px, 1\.5 px \(0\.75 click sigmas\)", w), w
    assert geometry(ranges_m=[20.0, 30.0]) == ()


def test_wrong_types_name_the_field_and_the_type(folder):
    cases = [
        (dict(roll_deg=float("nan")), r"'roll_deg' must be a finite number \(degrees\), got NaN"),
        (dict(pitch_deg=float("inf")), r"'pitch_deg' must be a finite number .*got Infinity"),
        (dict(click_sigma_px=True), r"'click_sigma_px' must be a finite number \(px\), got true"),
        (dict(click_sigma_px=None), r"'click_sigma_px' must be a finite number \(px\), got null"),
        (dict(wire_bias_px=[1.0]), r"'wire_bias_px' must be a finite number \(px\), got \[1\.0\]"),
        (dict(range_scale_sigma=10**400), r"'range_scale_sigma' must be a finite number"),
        (dict(ranges_m=["20", "21"]), r"'ranges_m' must be numbers like \[31\.0, 40\.2\]"),
        (dict(ranges_m=[20.0, float("nan")]), r"'ranges_m' must be finite numbers"),
        (dict(ranges_m={"a": 1}), r"'ranges_m' must be numbers .*got an object"),
        (dict(level_sigma_deg=[0.2, 0.2, 0.2]), r"'level_sigma_deg' must hold 2 numbers"),
        (dict(ends_px=[[40.0, "100"], [600.0, 110.0]]), r"'ends_px' must be two \[x, y\] pixel"),
        (dict(ends_px=[[40.0, 100.0], [600.0, True]]), r"'ends_px' must be two \[x, y\] pixel"),
        (dict(camera=_cam(fx="1000")), r"camera: 'fx' must be a finite number"),
        (dict(camera=7), r"'camera' must be an object or a camera file path, got 7"),
        (dict(camera_std=[1.0]), r"'camera_std' must be an object"),
        (dict(pixel_grid=["stored"]), r"'pixel_grid' must be 'displayed' or 'stored'"),
        (dict(name={"x": 1}), r"'name' must be a text label"),
    ]
    for change, msg in cases:
        with pytest.raises(RecordError, match=msg):
            _load(folder, dict(GOOD, **change))


# ----------------------------------------------------------------------------
# Unknown and misspelt fields: a warning on the Record, in the Measurement's
# JSON and on the command line's stderr.


def test_misspelt_field_warns_with_the_known_name(folder):
    r = _load(folder, dict(GOOD, click_sigma=3.0, Roll_Deg=1.0, colour="red"))
    assert r.warnings == (
        "'click_sigma': unknown field, ignored; did you mean 'click_sigma_px'?",
        "'Roll_Deg': unknown field, ignored; did you mean 'roll_deg'?",
        "'colour': unknown field, ignored (see the README for the fields).",
    )
    assert r.click_sigma_px == 2.0  # the misspelt value is not used
    r = _load(folder, dict(GOOD, camera=_cam(fxx=3.0), name="n", truth={"sag_m": 1.0}))
    assert r.warnings == ("camera 'fxx': unknown field, ignored; did you mean 'fx'?",)


def test_misspelt_required_field_is_named_in_the_error(folder):
    rec = {k: v for k, v in GOOD.items() if k != "ranges_m"} | {"range_m": [20.0, 21.0]}
    with pytest.raises(
        RecordError, match="missing field 'ranges_m'. The record has 'range_m'"
    ) as e:
        _load(folder, rec)
    assert e.value.warnings == ("'range_m': unknown field, ignored; did you mean 'ranges_m'?",)


def test_warnings_reach_the_measurement_and_the_cli(folder, capsys):
    path = _write(folder, dict(GOOD, click_sigma=3.0, roll_deg=20.0))
    want = [
        "'click_sigma': unknown field, ignored; did you mean 'click_sigma_px'?",
        "'roll_deg' = 20 deg is unusual",
    ]
    m = sagjax.measure(path, method="paper")
    assert len(m.warnings) == 2 and all(
        w.startswith(s) for w, s in zip(m.warnings, want, strict=True)
    )
    assert m.to_dict()["warnings"] == list(m.warnings)
    (mm,) = sagjax.measure_many([path], method="paper")
    assert mm.warnings == m.warnings
    code = main(["measure", str(path), "--method", "paper", "--json", "--no-cache"])
    out = capsys.readouterr()
    (d,) = [json.loads(line) for line in out.out.splitlines()]
    assert d["warnings"] == list(m.warnings) and code == 1  # blank photo: no_evidence
    err = out.err.splitlines()
    assert err == [f"{path}: warning: {w}" for w in m.warnings], err
    # A record refused later (missing photo) still reports its warnings.
    bad = _write(folder, dict(GOOD, click_sigma=3.0, image="gone.png"), "bad.json")
    code = main(["measure", str(bad), "--json", "--no-cache"])
    out = capsys.readouterr()
    d = json.loads(out.out)
    assert code == 1 and d["status"] == "error" and d["warnings"] == [m.warnings[0]]
    assert out.err.splitlines() == [f"{bad}: warning: {m.warnings[0]}"]
    (e,) = sagjax.measure_many([bad])
    assert e.status == "error" and e.warnings == (m.warnings[0],)


# ----------------------------------------------------------------------------
# Error outputs: the record named once, the model asked for (or the default).


def test_error_lines_name_the_record_once(folder, capsys):
    (folder / "x.json").write_text("{not json")
    records = [
        _write(folder, dict(GOOD, ranges_m=[20.0, -1.0]), "neg.json"),
        _write(folder, dict(GOOD, ranges_m=[20.0, 35000.0]), "mm.json"),
        _write(folder, {k: v for k, v in GOOD.items() if k != "camera"}, "nocam.json"),
        _write(folder, dict(GOOD, image="gone.png"), "gone.json"),
        _write(folder, dict(GOOD, camera=_cam(width=1280, cx=639.5)), "size.json"),
        folder / "x.json",
        folder / "missing.json",
    ]
    code = main(["measure", *map(str, records), "--no-cache", "--uncertainty", "none"])
    lines = capsys.readouterr().out.splitlines()
    assert code == 1 and len(lines) == len(records)
    for line, path in zip(lines, records, strict=True):
        assert line.startswith(f"{path}: ERROR: "), line
        assert line.count(str(path)) == 1, line
        assert not line.startswith(f"{path}: ERROR: rec: "), line
    assert "record file not found" in lines[-1]


@pytest.mark.parametrize(
    "args, model",
    [([], "catenary"), (["--method", "paper"], "parabola"), (["--model", "parabola"], "parabola")],
)
def test_error_json_names_the_model(folder, capsys, args, model):
    bad = _write(folder, dict(GOOD, ranges_m=[20.0, -1.0]))
    assert main(["measure", str(bad), "--json", "--no-cache", *args]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == "error" and d["model"] == model
    assert d["message"].startswith("'ranges_m' must be positive")
    (m,) = sagjax.measure_many([bad], **({"method": "paper"} if "paper" in args else {}))
    assert m.model == ("parabola" if "paper" in args else "catenary")


def test_readme_quotes_the_refusal_as_printed(folder, capsys, monkeypatch):
    """The README's example of a refused record is what the CLI prints ("[...]"
    stands for the text it shortens)."""
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    (quoted,) = [line for line in readme.splitlines() if line.startswith("span.json: ERROR: ")]
    _write(folder, dict(GOOD, ranges_m=[35170.0, 30643.0]), "span.json")
    monkeypatch.chdir(folder)
    assert main(["measure", "span.json", "--no-cache"]) == 1
    (line,) = capsys.readouterr().out.splitlines()
    assert re.fullmatch(re.escape(quoted).replace(re.escape("[...]"), ".+"), line), line
