"""Tests for sagjax._imageio: pixel grids, bit depths, errors, and cameras under EXIF orientation."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from sagjax._imageio import (
    ImageError,
    orient_camera,
    orientation_pixel_map,
    read_color,
    read_gray,
)

ORIENTATIONS = range(1, 9)
H, W = 48, 80  # stored size: landscape, not square, so quarter turns change the shape


def _expected_displayed(a: np.ndarray, o: int) -> np.ndarray:
    """Displayed array for EXIF orientation o, written independently of the module (numpy)."""
    return {
        1: lambda x: x,
        2: np.fliplr,
        3: lambda x: np.rot90(x, 2),
        4: np.flipud,
        5: lambda x: np.swapaxes(x, 0, 1),
        6: lambda x: np.rot90(x, -1),  # "rotate 90 CW to display"
        7: lambda x: np.flipud(np.rot90(x, -1)),
        8: lambda x: np.rot90(x, 1),  # "rotate 90 CCW to display"
    }[o](a)


def _pattern_bgr(rng: np.random.Generator) -> np.ndarray:
    """Asymmetric colour pattern with large smooth features (survives JPEG well)."""
    y, x = np.mgrid[0:H, 0:W].astype(float)
    b = 40 + 150 * x / W
    g = 30 + 180 * y / H
    r = np.full_like(x, 60.0)
    r[4:20, 6:30] = 230  # bright block near the top-left corner only
    g[30:44, 60:74] = 10  # dark block near the bottom-right
    img = np.dstack([b, g, r]) + rng.normal(0, 1.0, (H, W, 3))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _write_jpeg_with_orientation(path: Path, bgr: np.ndarray, orientation: int) -> None:
    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.fromarray(np.ascontiguousarray(bgr[..., ::-1])).save(path, exif=exif, quality=95)


def _gray(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)


# ----------------------------------------------------------------------------- grids


@pytest.mark.parametrize("o", ORIENTATIONS)
def test_jpeg_exif_orientation_displayed_and_stored(tmp_path, o):
    rng = np.random.default_rng(100 + o)
    bgr = _pattern_bgr(rng)
    path = tmp_path / f"o{o}.jpg"
    _write_jpeg_with_orientation(path, bgr, o)

    disp, info = read_gray(path)
    stored, sinfo = read_gray(path, pixel_grid="stored")

    # Same decoder as OpenCV's own display-oriented and raw reads: exact equality.
    np.testing.assert_array_equal(disp, cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))
    np.testing.assert_array_equal(
        stored, cv2.imread(str(path), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION)
    )
    # And against the pattern itself (JPEG is lossy): the right grid fits, the others do not.
    want = _expected_displayed(_gray(bgr), o)
    assert disp.shape == want.shape
    assert np.abs(disp - want).mean() < 3.0
    for other in ORIENTATIONS:
        alt = _expected_displayed(_gray(bgr), other)
        if alt.shape == want.shape and not np.array_equal(alt, want):
            assert np.abs(disp - alt).mean() > 10.0
    assert np.abs(stored - _gray(bgr)).mean() < 3.0

    assert disp.dtype == np.float32 and disp.flags.c_contiguous
    assert (info.width, info.height) == (want.shape[1], want.shape[0])
    assert (info.stored_width, info.stored_height) == (W, H)
    assert (sinfo.width, sinfo.height) == (W, H)
    assert info.exif_orientation == sinfo.exif_orientation == o
    assert (info.pixel_grid, sinfo.pixel_grid) == ("displayed", "stored")
    assert (info.bit_depth, info.channels) == (8, 3)

    color = read_color(path)
    assert color.shape == (*want.shape, 3) and color.dtype == np.uint8
    np.testing.assert_array_equal(color, cv2.imread(str(path), cv2.IMREAD_COLOR))
    np.testing.assert_array_equal(
        read_color(path, pixel_grid="stored"),
        cv2.imread(str(path), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION),
    )


@pytest.mark.parametrize("o", [2, 6, 7])
@pytest.mark.parametrize("ext", ["png", "tif"])
def test_lossless_exif_orientation(tmp_path, ext, o):
    # OpenCV 5.1's TIFF decoder applies the tag even with IMREAD_IGNORE_ORIENTATION, and Pillow
    # reports a TIFF's size after orientation; both grids must still come out right.
    rng = np.random.default_rng(200 + o)
    bgr = _pattern_bgr(rng)
    path = tmp_path / f"o{o}.{ext}"
    exif = Image.Exif()
    exif[0x0112] = o
    Image.fromarray(np.ascontiguousarray(bgr[..., ::-1])).save(path, exif=exif)

    disp, info = read_gray(path)
    stored, _ = read_gray(path, pixel_grid="stored")
    # OpenCV's built-in colour->grey rounds slightly differently from cvtColor.
    np.testing.assert_allclose(disp, _expected_displayed(_gray(bgr), o), atol=1.0)
    np.testing.assert_allclose(stored, _gray(bgr), atol=1.0)
    np.testing.assert_array_equal(read_color(path), _expected_displayed(bgr, o))
    np.testing.assert_array_equal(read_color(path, pixel_grid="stored"), bgr)
    assert info.exif_orientation == o
    assert (info.stored_width, info.stored_height) == (W, H)


def test_no_exif_means_orientation_1(tmp_path):
    rng = np.random.default_rng(3)
    bgr = _pattern_bgr(rng)
    path = tmp_path / "plain.png"
    cv2.imwrite(str(path), bgr)
    g1, i1 = read_gray(path)
    g2, i2 = read_gray(path, pixel_grid="stored")
    np.testing.assert_array_equal(g1, g2)
    assert i1.exif_orientation == 1 and (i1.width, i1.height) == (W, H)


# ----------------------------------------------------------------------------- depth/colour


@pytest.mark.parametrize("ext", ["png", "tif"])
def test_8_and_16_bit_grey_and_colour(tmp_path, ext):
    rng = np.random.default_rng(4)
    g8 = rng.integers(0, 256, (H, W), dtype=np.uint8)
    g16 = rng.integers(0, 65536, (H, W), dtype=np.uint16)
    c8 = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    c16 = rng.integers(0, 65536, (H, W, 3), dtype=np.uint16)
    for name, arr in [("g8", g8), ("g16", g16), ("c8", c8), ("c16", c16)]:
        assert cv2.imwrite(str(tmp_path / f"{name}.{ext}"), arr)

    out, info = read_gray(tmp_path / f"g8.{ext}")
    np.testing.assert_array_equal(out, g8.astype(np.float32))
    assert (info.bit_depth, info.channels) == (8, 1)

    out, info = read_gray(tmp_path / f"g16.{ext}")
    np.testing.assert_allclose(out, g16 / 257.0, rtol=0, atol=1e-4)
    assert (info.bit_depth, info.channels) == (16, 1)
    assert out.dtype == np.float32 and 0.0 <= out.min() and out.max() <= 255.0

    out, info = read_gray(tmp_path / f"c8.{ext}")
    np.testing.assert_allclose(out, _gray(c8), atol=1.0)
    assert (info.bit_depth, info.channels) == (8, 3)

    out, info = read_gray(tmp_path / f"c16.{ext}")
    ref16 = cv2.cvtColor(c16.astype(np.float32), cv2.COLOR_BGR2GRAY) / 257.0
    np.testing.assert_allclose(out, ref16, atol=0.05)
    assert (info.bit_depth, info.channels) == (16, 3)

    # read_color: 3-channel uint8 for every input.
    np.testing.assert_array_equal(read_color(tmp_path / f"c8.{ext}"), c8)
    grey_as_bgr = read_color(tmp_path / f"g8.{ext}")
    assert grey_as_bgr.shape == (H, W, 3)
    np.testing.assert_array_equal(grey_as_bgr[..., 1], g8)
    assert read_color(tmp_path / f"c16.{ext}").dtype == np.uint8


def test_colour_jpeg_grey_matches_bgr_weights(tmp_path):
    rng = np.random.default_rng(5)
    bgr = _pattern_bgr(rng)
    path = tmp_path / "c.jpg"
    cv2.imwrite(str(path), bgr, [cv2.IMWRITE_JPEG_QUALITY, 98])
    gray, _ = read_gray(path)
    via_colour = _gray(cv2.imread(str(path), cv2.IMREAD_COLOR))
    # The decoder's luma plane uses the same BT.601 weights; differences are rounding only.
    assert np.abs(gray - via_colour).max() <= 2.0


# ----------------------------------------------------------------------------- errors


def test_missing_file_message(tmp_path):
    path = tmp_path / "photos" / "IMG_0001.jpg"
    with pytest.raises(ImageError) as err:
        read_gray(path)
    msg = str(err.value)
    assert str(path) in msg and "relative to the record's folder" in msg


def test_garbage_and_truncated_files(tmp_path):
    rng = np.random.default_rng(6)
    garbage = tmp_path / "garbage.jpg"
    garbage.write_bytes(rng.bytes(2000))
    with pytest.raises(ImageError, match="cannot decode"):
        read_gray(garbage)

    full = tmp_path / "full.jpg"
    cv2.imwrite(str(full), rng.integers(0, 256, (300, 400), dtype=np.uint8))
    data = full.read_bytes()
    truncated = tmp_path / "truncated.jpg"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageError, match="truncated"):
        read_gray(truncated)
    with pytest.raises(ImageError, match="truncated"):
        read_color(truncated)

    png = tmp_path / "full.png"
    cv2.imwrite(str(png), rng.integers(0, 256, (300, 400), dtype=np.uint8))
    cut_png = tmp_path / "cut.png"
    cut_png.write_bytes(png.read_bytes()[:3000])
    with pytest.raises(ImageError):
        read_gray(cut_png)

    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    with pytest.raises(ImageError, match="empty"):
        read_gray(empty)


def test_float_tiff_is_refused_with_advice(tmp_path):
    rng = np.random.default_rng(7)
    path = tmp_path / "f.tif"
    cv2.imwrite(str(path), rng.random((H, W)).astype(np.float32))
    with pytest.raises(ImageError, match="float"):
        read_gray(path)


def test_bad_pixel_grid(tmp_path):
    path = tmp_path / "a.png"
    cv2.imwrite(str(path), np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="pixel_grid"):
        read_gray(path, pixel_grid="sensor")


# ----------------------------------------------------------------------------- pixel maps


@pytest.mark.parametrize("o", ORIENTATIONS)
def test_orientation_pixel_map_matches_cv2_imread(tmp_path, o):
    rng = np.random.default_rng(300 + o)
    path = tmp_path / f"m{o}.jpg"
    _write_jpeg_with_orientation(path, _pattern_bgr(rng), o)
    stored = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION)
    shown = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)  # OpenCV applies the orientation

    m = orientation_pixel_map(o, W, H)
    assert (m.displayed_height, m.displayed_width) == shown.shape
    xs = np.column_stack([rng.integers(0, W, 200), rng.integers(0, H, 200)]).astype(float)
    xd = m.stored_to_displayed(xs)
    ij = np.rint(xd).astype(int)
    np.testing.assert_array_equal(
        shown[ij[:, 1], ij[:, 0]], stored[xs[:, 1].astype(int), xs[:, 0].astype(int)]
    )
    # Sub-pixel points and the inverse.
    pts = rng.uniform(-0.5, [W - 0.5, H - 0.5], (50, 2))
    np.testing.assert_allclose(m.displayed_to_stored(m.stored_to_displayed(pts)), pts, atol=1e-12)


@pytest.mark.parametrize("o", ORIENTATIONS)
def test_orient_camera_projection(o):
    rng = np.random.default_rng(400 + o)
    w, h = 4000, 3000
    cam = {
        "fx": 3210.0,
        "fy": 3195.0,
        "cx": 2011.5,
        "cy": 1489.25,
        "width": w,
        "height": h,
        "dist": [-0.11, 0.07, 6e-4, -4e-4, -0.02],
        "std": {
            "fx": 3.0,
            "fy": 2.5,
            "cx": 1.5,
            "cy": 1.25,
            "k1": 0.01,
            "k2": 0.02,
            "p1": 1e-4,
            "p2": 2e-4,
            "k3": 0.05,
        },
        "pixel_grid": "stored",
    }
    oriented = orient_camera(cam, o)
    m = orientation_pixel_map(o, w, h)
    a = np.asarray(m.matrix, float)

    pts = np.column_stack(
        [rng.uniform(-2, 2, 300), rng.uniform(-1.5, 1.5, 300), rng.uniform(4, 9, 300)]
    )

    def project(c, p):
        k = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1.0]])
        uv, _ = cv2.projectPoints(
            p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, np.asarray(c["dist"], float)
        )
        return uv.reshape(-1, 2)

    stored_px = project(cam, pts)
    inside = np.all((stored_px > 0) & (stored_px < [w - 1, h - 1]), axis=1)
    assert inside.sum() > 100
    want = m.stored_to_displayed(stored_px)
    # The displayed camera's x/y axes are the stored ones permuted/negated by A.
    pts_disp = np.column_stack([pts[:, :2] @ a.T, pts[:, 2]])
    np.testing.assert_allclose(project(oriented, pts_disp), want, atol=1e-6, rtol=0)

    assert (oriented["width"], oriented["height"]) == (m.displayed_width, m.displayed_height)
    assert oriented["pixel_grid"] == "displayed"
    assert oriented["dist"][0] == cam["dist"][0] and oriented["dist"][4] == cam["dist"][4]
    swap = o >= 5
    s, so = cam["std"], oriented["std"]
    pairs = [("fx", "fy"), ("cx", "cy"), ("p1", "p2")]
    for kx, ky in pairs:
        assert (so[kx], so[ky]) == ((s[ky], s[kx]) if swap else (s[kx], s[ky]))
    assert so["k1"] == s["k1"] and so["k3"] == s["k3"]
    # Orienting back with the inverse orientation returns the original intrinsics.
    inverse = {6: 8, 8: 6}.get(o, o)
    back = orient_camera(oriented, inverse)
    for key in ("fx", "fy", "cx", "cy"):
        assert back[key] == pytest.approx(cam[key], abs=1e-9)
    np.testing.assert_allclose(back["dist"], cam["dist"], atol=1e-15)


def test_orient_camera_rejects_bad_input():
    with pytest.raises(ValueError, match="lacks"):
        orient_camera({"fx": 1.0}, 6)
    cam = {"fx": 1, "fy": 1, "cx": 0, "cy": 0, "width": 2, "height": 2, "dist": [0] * 5}
    with pytest.raises(ValueError, match="1..8"):
        orient_camera(cam, 9)
