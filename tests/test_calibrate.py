"""Tests for sagjax.calibrate, sagjax._chessboard and the `calibrate` CLI, on synthetic photos."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from sagjax import _cli_calibrate
from sagjax._chessboard import board_corners_px, random_board_poses, render_chessboard
from sagjax.calibrate import (
    CalibrationError,
    calibrate,
    detect_chessboard,
    inner_corners,
    write_camera_json,
    write_opencv_yaml,
)

TRUE_CAMERA = {
    "fx": 1100.0 * 1.001,
    "fy": 1100.0,
    "cx": 643.7,
    "cy": 476.2,
    "width": 1280,
    "height": 960,
    "dist": [-0.12, 0.05, 5e-4, -3e-4, 0.0],
}
N_VIEWS = 14


@pytest.fixture(scope="module")
def photos(tmp_path_factory) -> dict:
    """14 rendered chessboard views plus one photo without a board, as PNG files."""
    rng = np.random.default_rng(20240611)
    folder = tmp_path_factory.mktemp("calib")
    poses = random_board_poses(N_VIEWS, rng, TRUE_CAMERA)
    paths = []
    for i, (rvec, tvec) in enumerate(poses):
        img = render_chessboard(TRUE_CAMERA, rvec, tvec, rng=rng)
        path = folder / f"view{i:02d}.png"
        cv2.imwrite(str(path), img)
        paths.append(str(path))
    blank = folder / "no_board.png"
    noise = rng.normal(120, 3, (TRUE_CAMERA["height"], TRUE_CAMERA["width"]))
    cv2.imwrite(str(blank), np.clip(noise, 0, 255).astype(np.uint8))
    return {"views": paths, "poses": poses, "blank": str(blank), "folder": folder}


@pytest.fixture(scope="module")
def result(photos):
    return calibrate(photos["views"] + [photos["blank"]])


def test_recovers_true_camera(result):
    cam, std = result.camera, result.std
    rel_fx = abs(cam["fx"] / TRUE_CAMERA["fx"] - 1)
    rel_fy = abs(cam["fy"] / TRUE_CAMERA["fy"] - 1)
    dpp = math.hypot(cam["cx"] - TRUE_CAMERA["cx"], cam["cy"] - TRUE_CAMERA["cy"])
    print(
        f"\nfx rel err {rel_fx:.2e}, fy rel err {rel_fy:.2e}, principal point err {dpp:.3f} px, "
        f"rms {result.rms_reprojection_px:.4f} px, std fx {std['fx']:.3f} cx {std['cx']:.3f} px"
    )
    assert rel_fx < 2e-3 and rel_fy < 2e-3
    assert dpp < 2.0
    assert result.rms_reprojection_px < 0.5
    assert cam["dist"][0] == pytest.approx(TRUE_CAMERA["dist"][0], abs=0.02)
    assert (cam["width"], cam["height"]) == (1280, 960)
    for name in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"):
        assert math.isfinite(std[name]) and std[name] > 0, name
    # The stds should be honest: truth within 5 sigma of the estimate.
    for name in ("fx", "fy", "cx", "cy"):
        assert abs(cam[name] - TRUE_CAMERA[name]) < 5 * std[name] + 1e-9, name


def test_views_used_and_rejected(result, photos):
    assert list(result.used) == photos["views"]
    assert len(result.per_view_rms_px) == N_VIEWS
    assert all(0 < v < 0.5 for v in result.per_view_rms_px)
    assert len(result.rejected) == 1
    path, reason = result.rejected[0]
    assert path == photos["blank"] and "no complete" in reason and "9x6" in reason
    assert result.board_squares == (10, 7) and result.inner_corners == (9, 6)


def test_detected_corners_match_truth(photos):
    errs = []
    for path, (rvec, tvec) in zip(photos["views"][:4], photos["poses"][:4], strict=True):
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        found = detect_chessboard(gray, (9, 6))
        truth = board_corners_px(TRUE_CAMERA, rvec, tvec)
        # The detector may number the grid from the opposite corner (a 180-degree symmetry).
        e = min(
            np.linalg.norm(found - truth, axis=1).max(),
            np.linalg.norm(found[::-1] - truth, axis=1).max(),
        )
        errs.append(e)
    assert max(errs) < 0.2, errs


def test_detection_on_large_photo_uses_downscaled_search():
    # A 2200 px wide photo exceeds the 2048 px detection size: exercise the rescaling path.
    rng = np.random.default_rng(11)
    s = 2200 / 1280
    cam = {
        **TRUE_CAMERA,
        "fx": TRUE_CAMERA["fx"] * s,
        "fy": TRUE_CAMERA["fy"] * s,
        "cx": (TRUE_CAMERA["cx"] + 0.5) * s - 0.5,
        "cy": (TRUE_CAMERA["cy"] + 0.5) * s - 0.5,
        "width": 2200,
        "height": 1650,
    }
    ((rvec, tvec),) = random_board_poses(1, rng, cam)
    img = render_chessboard(cam, rvec, tvec, rng=rng, blur_px=1.2)
    found = detect_chessboard(img, (9, 6))
    truth = board_corners_px(cam, rvec, tvec)
    e = min(
        np.linalg.norm(found - truth, axis=1).max(),
        np.linalg.norm(found[::-1] - truth, axis=1).max(),
    )
    assert e < 0.25


def test_json_round_trip_and_schema(result, photos, tmp_path):
    out = write_camera_json(result, tmp_path / "camera.json")
    loaded = json.loads(out.read_text())
    assert loaded == result.to_json_dict()
    assert set(loaded) == {
        "fx",
        "fy",
        "cx",
        "cy",
        "width",
        "height",
        "dist",
        "std",
        "rms_reprojection_px",
        "pixel_grid",
        "calibration",
    }
    assert set(loaded["std"]) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
    assert len(loaded["dist"]) == 5 and loaded["pixel_grid"] == "displayed"
    cal = loaded["calibration"]
    assert cal["n_images_used"] == N_VIEWS
    assert cal["board_squares"] == [10, 7] and cal["inner_corners"] == [9, 6]
    assert cal["square_mm"] == 21.0
    assert cal["rejected"] == [{"path": photos["blank"], "reason": result.rejected[0][1]}]
    assert [p.name for p in tmp_path.iterdir()] == ["camera.json"]  # no temp file left behind

    with pytest.raises(FileExistsError, match="input photo"):
        write_camera_json(result, photos["views"][0])
    with pytest.raises(FileExistsError):
        write_opencv_yaml(result, photos["blank"])


def test_opencv_yaml(result, tmp_path):
    path = write_opencv_yaml(result, tmp_path / "camera.yml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        k = fs.getNode("camera_matrix").mat()
        d = fs.getNode("distortion_coefficients").mat()
        w, h = fs.getNode("image_width").real(), fs.getNode("image_height").real()
    finally:
        fs.release()
    c = result.camera
    np.testing.assert_allclose(k, [[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1]])
    np.testing.assert_allclose(d.ravel(), c["dist"])
    assert (w, h) == (1280, 960)
    assert path.read_text().startswith("%YAML")


def test_too_few_views(photos):
    with pytest.raises(CalibrationError, match="only 2 of 3"):
        calibrate(photos["views"][:2] + [photos["blank"]])


def test_mixed_sizes_refused(photos, tmp_path):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((480, 640), np.uint8))
    with pytest.raises(CalibrationError, match="same size"):
        calibrate([photos["views"][0], str(small)])


def test_missing_photo(tmp_path):
    from sagjax._imageio import ImageError

    with pytest.raises(ImageError, match="not found"):
        calibrate([tmp_path / "nope.jpg"])


def test_board_counts():
    assert inner_corners((10, 7)) == (9, 6)
    assert inner_corners((9, 6), "inner_corners") == (9, 6)
    with pytest.raises(ValueError, match="squares' or 'inner_corners"):
        inner_corners((10, 7), "corners")
    with pytest.raises(ValueError, match="inner corners"):
        inner_corners((2, 7))


# ----------------------------------------------------------------------------- CLI


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="sagjax")
    sub = parser.add_subparsers(dest="command")
    _cli_calibrate.add_parser(sub)
    return parser.parse_args(argv)


def test_cli_bad_board(capsys, tmp_path):
    args = _parse(["calibrate", "a.jpg", "--board", "10by7", "--out", str(tmp_path / "c.json")])
    assert args.func is _cli_calibrate.run
    assert _cli_calibrate.run(args) == 1
    err = capsys.readouterr().err
    assert "10by7" in err and "10x7" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_cli_calibration_error_is_one_line(capsys, photos, tmp_path):
    args = _parse(["calibrate", photos["blank"], "--out", str(tmp_path / "c.json")])
    assert _cli_calibrate.run(args) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "at least 3" in err
    assert not (tmp_path / "c.json").exists()


def test_cli_success(capsys, photos, tmp_path):
    out, yml = tmp_path / "cam.json", tmp_path / "cam.yml"
    args = _parse(
        [
            "calibrate",
            *photos["views"][:5],
            "--board",
            "9x6",
            "--inner-corners",
            "--square-mm",
            "21",
            "--out",
            str(out),
            "--yaml",
            str(yml),
        ]
    )
    assert _cli_calibrate.run(args) == 0
    text = capsys.readouterr().out
    for word in ("fx =", "fy =", "cx =", "cy =", "rms reprojection", "used 5"):
        assert word in text
    cam = json.loads(out.read_text())
    assert cam["calibration"]["inner_corners"] == [9, 6] and yml.is_file()
    assert Path(out).stat().st_size > 0


def test_displayed_grid_calibration_matches_oriented_camera(photos, tmp_path):
    # Phone-style files: the sensor array stored landscape, tagged "rotate 90 CW to display".
    # Calibrating in the displayed grid must give orient_camera(stored camera, 6).
    from PIL import Image

    from sagjax._imageio import orient_camera

    paths = []
    for i, src in enumerate(photos["views"][:7]):
        exif = Image.Exif()
        exif[0x0112] = 6
        path = tmp_path / f"phone{i}.jpg"
        Image.open(src).save(path, exif=exif, quality=95)
        paths.append(str(path))
    stored = calibrate(paths, pixel_grid="stored")
    shown = calibrate(paths)
    want = orient_camera({**stored.camera, "std": stored.std}, 6)
    assert (shown.camera["width"], shown.camera["height"]) == (960, 1280)
    assert shown.to_json_dict()["pixel_grid"] == "displayed"
    for key in ("fx", "fy", "cx", "cy"):
        assert shown.camera[key] == pytest.approx(want[key], abs=0.05), key
        assert shown.std[key] == pytest.approx(want["std"][key], rel=0.05), key
    np.testing.assert_allclose(shown.camera["dist"], want["dist"], atol=1e-4)
    assert stored.camera["fx"] == pytest.approx(TRUE_CAMERA["fx"], rel=3e-3)


def test_cli_checks_outputs_before_calibrating(capsys, photos, tmp_path):
    args = _parse(["calibrate", *photos["views"][:3], "--out", str(tmp_path / "no" / "c.json")])
    assert _cli_calibrate.run(args) == 1
    assert "does not exist" in capsys.readouterr().err
    args = _parse(["calibrate", *photos["views"][:3], "--out", photos["views"][1]])
    assert _cli_calibrate.run(args) == 1
    assert "input photos" in capsys.readouterr().err
