"""Records: every bad input gets a clear message (library) and a clean exit (CLI)."""

import json

import cv2
import numpy as np
import pytest

import sagjax
from sagjax import RecordError, load_record
from sagjax.cli import main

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
