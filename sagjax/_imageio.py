"""Reading photos into arrays whose pixel grid is known, and moving cameras between grids.

Pixel convention (OpenCV): ``x`` is the column, ``y`` the row, and ``(0, 0)`` is the centre of
the top-left pixel, so a ``W``-wide image spans ``x`` in ``[-0.5, W - 0.5]``.

EXIF orientation decision
-------------------------
A phone usually stores a portrait photo as a landscape pixel array plus an EXIF tag
(0x0112, values 1..8) that tells viewers how to rotate/mirror it for display. Two pixel grids
therefore exist for one file:

* **stored**: the pixel array exactly as it is in the file;
* **displayed**: the array after applying the EXIF orientation, i.e. what an image viewer,
  a browser or a click-collecting tool shows.

Clicks (conductor points, attachment points) are made in a viewer, so they are in the
displayed grid. ``pixel_grid="displayed"`` is therefore the default everywhere; a camera
calibrated from displayed-grid photos is then directly valid for clicks on displayed-grid
photos taken in the same orientation. ``pixel_grid="stored"`` returns the raw array, for when a
camera was calibrated on stored arrays; :func:`orient_camera` converts such a camera to the
displayed grid.

How it is done: the file is read into memory once; Pillow parses only its header for the tag
(no pixel decoding; the one exception is a PNG whose eXIf chunk follows the pixel data, which
Pillow must load to find); OpenCV decodes the pixels once from the same bytes
(``cv2.imdecode``, the decoders ``cv2.imread`` uses; for a JPEG a single
``IMREAD_GRAYSCALE`` decode straight to grey) with ``cv2.IMREAD_IGNORE_ORIENTATION``; and the
orientation is then applied here with ``cv2.transpose``/``cv2.flip``. Doing the orientation ourselves,
rather than letting ``cv2.imread`` do it, guarantees that the reported ``exif_orientation``
and the returned grid always agree: Pillow and OpenCV do not read the tag from the same places
for every format, and OpenCV 5.1's TIFF decoder applies the TIFF orientation tag even when asked
not to (this module detects that once at run time and compensates). The transform is the one
``cv2.imread`` applies by default (transpose, then flip), see :func:`orientation_pixel_map`.
A value outside 1..8 (reserved by the EXIF standard) is treated as 1. Formats Pillow cannot
parse are read with orientation 1.

A JPEG without an end-of-image marker after its scan is refused as truncated, because some
libjpeg builds decode such a file "successfully", inventing grey pixels for the missing part.

Bit depth: 8-bit files are returned as is (0..255); 16-bit PNG/TIFF are divided by 257 so that
65535 maps to 255.0 and both depths share one 0..255 scale. Floating-point images (e.g. float
TIFF, EXR) have no agreed white level and are refused with an :class:`ImageError` that says how
to convert them. Colour is converted to grey with OpenCV's ITU-R BT.601 weights
(0.299 R + 0.587 G + 0.114 B); for JPEG this is the decoder's luma plane, which uses the same
weights.
"""

from __future__ import annotations

import functools
import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

__all__ = [
    "ImageError",
    "ImageInfo",
    "OrientationMap",
    "orient_camera",
    "orientation_pixel_map",
    "read_color",
    "read_gray",
]

PIXEL_GRIDS = ("displayed", "stored")
_EXIF_ORIENTATION_TAG = 0x0112

# (transpose, flip_x, flip_y) applied in that order to the stored array gives the displayed
# array; this is exactly OpenCV's ExifTransform (loadsave.cpp): transpose, then cv::flip.
_ORIENTATION_OPS: dict[int, tuple[bool, bool, bool]] = {
    1: (False, False, False),
    2: (False, True, False),
    3: (False, True, True),
    4: (False, False, True),
    5: (True, False, False),
    6: (True, True, False),
    7: (True, True, True),
    8: (True, False, True),
}
# Every orientation is its own inverse except the two quarter turns.
_INVERSE_ORIENTATION = {1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 8, 7: 7, 8: 6}


class ImageError(ValueError):
    """An image file is missing, unreadable, or in a layout this package does not handle."""


@dataclass(frozen=True)
class ImageInfo:
    """What was read, and in which pixel grid.

    Attributes:
        path: The file that was read.
        width: Width in pixels of the returned array (its number of columns).
        height: Height in pixels of the returned array (its number of rows).
        stored_width: Width of the pixel array as stored in the file.
        stored_height: Height of the pixel array as stored in the file.
        exif_orientation: EXIF orientation tag, 1..8 (1 when absent or invalid).
        pixel_grid: ``"displayed"`` (EXIF orientation applied) or ``"stored"``.
        bit_depth: Bits per sample in the file as decoded (8 or 16).
        channels: Samples per pixel as stored (1 grey or palette, 2 grey+alpha, 3 colour,
            4 colour+alpha or CMYK); 0 when the header could not be parsed.
    """

    path: Path
    width: int
    height: int
    stored_width: int
    stored_height: int
    exif_orientation: int
    pixel_grid: str
    bit_depth: int
    channels: int


@dataclass(frozen=True)
class _Header:
    """What Pillow says about a file without decoding its pixels."""

    format: str | None
    mode: str | None
    stored_size: tuple[int, int] | None  # (width, height)
    orientation: int
    channels: int


# ----------------------------------------------------------------------------- orientation


@dataclass(frozen=True)
class OrientationMap:
    """Affine map between the stored and displayed pixel grids of one EXIF orientation.

    ``displayed = matrix @ stored + offset`` for pixel coordinates ``(x, y)``; ``matrix`` is a
    signed permutation (so its inverse is its transpose) and ``offset`` uses the pixel-centre
    origin, e.g. a horizontal flip of a ``W``-wide image maps ``x -> W - 1 - x``.

    Attributes:
        exif_orientation: EXIF orientation, 1..8.
        stored_width: Width of the stored array, pixels.
        stored_height: Height of the stored array, pixels.
        displayed_width: Width of the displayed array, pixels.
        displayed_height: Height of the displayed array, pixels.
        matrix: 2x2 signed permutation, as nested tuples.
        offset: (2,) offset in pixels.
    """

    exif_orientation: int
    stored_width: int
    stored_height: int
    displayed_width: int
    displayed_height: int
    matrix: tuple[tuple[int, int], tuple[int, int]]
    offset: tuple[float, float]

    def stored_to_displayed(self, xy_stored: np.ndarray) -> np.ndarray:
        """Map stored-grid pixel coordinates, shape (N, 2), to the displayed grid (N, 2)."""
        xy = _as_points(xy_stored)
        return xy @ np.asarray(self.matrix, float).T + np.asarray(self.offset)

    def displayed_to_stored(self, xy_displayed: np.ndarray) -> np.ndarray:
        """Map displayed-grid pixel coordinates, shape (N, 2), to the stored grid (N, 2)."""
        xy = _as_points(xy_displayed)
        # Row-vector form of A^T (p - b); A is orthogonal so A^T is its inverse.
        return (xy - np.asarray(self.offset)) @ np.asarray(self.matrix, float)


def _as_points(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"pixel coordinates must have shape (N, 2), got {xy.shape}")
    return xy


def _check_orientation(exif_orientation: int) -> int:
    if exif_orientation not in _ORIENTATION_OPS:
        raise ValueError(
            f"EXIF orientation must be an integer 1..8, got {exif_orientation!r}; "
            "use 1 when the photo has no orientation tag"
        )
    return int(exif_orientation)


def orientation_pixel_map(
    exif_orientation: int, stored_width: int, stored_height: int
) -> OrientationMap:
    """The stored->displayed pixel map that ``cv2.imread`` applies for an EXIF orientation.

    Args:
        exif_orientation: EXIF orientation tag, 1..8.
        stored_width: Width of the stored pixel array, pixels.
        stored_height: Height of the stored pixel array, pixels.

    Returns:
        An :class:`OrientationMap` with ``stored_to_displayed`` and its inverse
        ``displayed_to_stored``, both mapping (N, 2) arrays of ``(x, y)`` pixels.
    """
    transpose, flip_x, flip_y = _ORIENTATION_OPS[_check_orientation(exif_orientation)]
    w, h = (stored_height, stored_width) if transpose else (stored_width, stored_height)
    a = ((0, 1), (1, 0)) if transpose else ((1, 0), (0, 1))
    sx, sy = (-1 if flip_x else 1), (-1 if flip_y else 1)
    matrix = ((sx * a[0][0], sx * a[0][1]), (sy * a[1][0], sy * a[1][1]))
    offset = (float(w - 1) if flip_x else 0.0, float(h - 1) if flip_y else 0.0)
    return OrientationMap(
        exif_orientation=int(exif_orientation),
        stored_width=int(stored_width),
        stored_height=int(stored_height),
        displayed_width=int(w),
        displayed_height=int(h),
        matrix=matrix,
        offset=offset,
    )


def _orient_array(img: np.ndarray, exif_orientation: int) -> np.ndarray:
    """Stored array (H, W[, C]) -> displayed array (contiguous; the input when o == 1)."""
    transpose, flip_x, flip_y = _ORIENTATION_OPS[exif_orientation]
    # OpenCV's transpose/flip are cache-blocked and SIMD: on a 25-megapixel colour photo a
    # numpy column-reversed copy takes ~0.1 s, cv2.flip ~0.015 s (the decode itself ~0.1 s).
    if transpose:
        img = cv2.transpose(np.ascontiguousarray(img))
    if flip_x or flip_y:
        img = cv2.flip(img, -1 if (flip_x and flip_y) else (1 if flip_x else 0))
    return img


def orient_camera(camera: dict, exif_orientation: int) -> dict:
    """Express a camera calibrated in the STORED pixel grid in the DISPLAYED grid.

    With ``A, b`` from :func:`orientation_pixel_map`, displayed pixels are ``A p + b``. The
    displayed camera has its x/y axes permuted/negated by the same ``A`` (for orientations
    2, 4, 5, 7 that is a mirror image, so it is a valid projection model but not a physical
    rotation); poses estimated in one grid must be transformed by ``diag(A, 1)`` to be used
    in the other. Then:

    * focal lengths are permuted: ``(fx, fy) -> (fy, fx)`` when the axes swap (5..8);
    * principal point: ``(cx, cy) -> A (cx, cy) + b``;
    * radial terms ``k1, k2, k3`` are unchanged (they depend on ``r^2`` only);
    * tangential terms: OpenCV's tangential distortion is ``r^2 P + 2 (P . x) x`` with
      ``P = (p2, p1)``, which transforms as a vector, so ``(p2, p1) -> A (p2, p1)``;
    * standard deviations are permuted with ``|A|`` (signs and offsets do not change them);
    * ``width``/``height`` become the displayed size.

    Args:
        camera: Dict with ``fx, fy, cx, cy`` (pixels), ``width, height`` (pixels),
            ``dist = [k1, k2, p1, p2, k3]`` (4 or 5 values) and optionally ``std`` (a dict
            with any of the same scalar names). Other keys are copied unchanged.
        exif_orientation: EXIF orientation of the photos, 1..8.

    Returns:
        A new camera dict in the displayed grid, with ``pixel_grid = "displayed"`` and a
        5-element ``dist``.

    The input is taken to be in the stored grid whatever its ``pixel_grid`` key says: a camera
    calibrated on displayed photos whose orientation was 1 is also a stored-grid camera, and is
    what a photo taken with the phone turned needs converted.

    Raises:
        ValueError: if a key is missing or ``dist`` has an unsupported length.
    """
    o = _check_orientation(exif_orientation)
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height", "dist") if k not in camera]
    if missing:
        raise ValueError(
            f"camera dict lacks {missing}; expected keys fx, fy, cx, cy, width, height, "
            "dist=[k1, k2, p1, p2, k3] (and optionally std)"
        )
    dist = _five_dist(camera["dist"])
    m = orientation_pixel_map(o, int(camera["width"]), int(camera["height"]))
    a = np.asarray(m.matrix, float)
    abs_a = np.abs(a)

    out = dict(camera)
    fx, fy = abs_a @ [camera["fx"], camera["fy"]]
    cx, cy = a @ [camera["cx"], camera["cy"]] + np.asarray(m.offset)
    p2, p1 = a @ [dist[3], dist[2]]
    out.update(
        fx=float(fx),
        fy=float(fy),
        cx=float(cx),
        cy=float(cy),
        width=m.displayed_width,
        height=m.displayed_height,
        dist=[dist[0], dist[1], float(p1), float(p2), dist[4]],
        pixel_grid="displayed",
    )
    if "std" in camera and camera["std"] is not None:
        out["std"] = _orient_std(dict(camera["std"]), abs_a)
    return out


def _five_dist(dist) -> list[float]:
    d = [float(v) for v in np.ravel(np.asarray(dist, dtype=float))]
    if len(d) == 4:
        d.append(0.0)
    if len(d) > 5 and any(v != 0.0 for v in d[5:]):
        raise ValueError(
            f"dist has {len(d)} non-zero coefficients; only OpenCV's 5-term model "
            "[k1, k2, p1, p2, k3] is supported (calibrate without the rational/thin-prism model)"
        )
    if len(d) < 4:
        raise ValueError(f"dist must be [k1, k2, p1, p2, k3], got {len(d)} values")
    return d[:5]


def _orient_std(std: dict, abs_a: np.ndarray) -> dict:
    """Permute standard deviations of axis-paired parameters with |A|.

    A missing entry means 0 (as the camera reader treats it); when only one of a pair is
    given and the axes swap, the other one is written as 0.
    """
    for kx, ky in (("fx", "fy"), ("cx", "cy"), ("p2", "p1")):
        if kx in std or ky in std:
            sx, sy = (float(v) for v in abs_a @ [std.get(kx, 0.0), std.get(ky, 0.0)])
            std[kx], std[ky] = sx, sy
    return std


# ----------------------------------------------------------------------------- reading


def _check_grid(pixel_grid: str) -> None:
    if pixel_grid not in PIXEL_GRIDS:
        raise ValueError(f"pixel_grid must be 'displayed' or 'stored', got {pixel_grid!r}")


def _read_bytes(path: Path) -> bytes:
    if not path.exists():
        raise ImageError(
            f"image file not found: '{path}'. Image paths in a record are relative to the "
            "record's folder; check the file name and where the record lives."
        )
    if not path.is_file():
        raise ImageError(f"'{path}' is not a file; give the path of an image file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ImageError(f"cannot read image '{path}': {exc}") from exc
    if not data:
        raise ImageError(f"image file '{path}' is empty (0 bytes); copy it again from the camera")
    return data


def _parse_header(data: bytes, path: Path) -> _Header:
    """Format, size, channels and EXIF orientation from the header, decoding no pixels."""
    try:
        with warnings.catch_warnings():
            # Header-only access; the pixel-count guard is for decoding, which OpenCV does.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:
                fmt, mode, size = im.format, im.mode, im.size
                if fmt == "TIFF":
                    # Recent Pillow reports a TIFF's size after its orientation (and applies
                    # it on load); the stored size is in the ImageWidth/ImageLength tags.
                    size = (im.tag_v2.get(256, size[0]), im.tag_v2.get(257, size[1]))
                channels = len(im.getbands())
                # Pillow's PNG getexif() decodes the whole image when no eXIf chunk precedes
                # the pixel data; skip it when the file has no eXIf chunk at all.
                if fmt == "PNG" and b"eXIf" not in data:
                    orientation = 1
                else:
                    orientation = _orientation_from(im)
    except Image.DecompressionBombError as exc:
        raise ImageError(f"'{path}' is too large to read safely: {exc}") from exc
    except Exception:
        # Not a format Pillow knows (UnidentifiedImageError) or a damaged header (any of
        # several exception types): let OpenCV try, without an orientation.
        return _Header(None, None, None, 1, 0)
    return _Header(fmt, mode, (int(size[0]), int(size[1])), orientation, channels)


def _orientation_from(im: Image.Image) -> int:
    try:
        value = im.getexif().get(_EXIF_ORIENTATION_TAG, 1)
    except Exception:
        # A damaged EXIF block must not make the photo unreadable; treat it as untagged.
        return 1
    try:
        value = int(value)
    except (TypeError, ValueError):
        return 1
    return value if value in _ORIENTATION_OPS else 1


def _jpeg_truncated(data: bytes) -> bool:
    """True if a JPEG has no end-of-image marker after its first scan.

    Some libjpeg builds decode a truncated file "successfully" and fill the rest with grey,
    which would put clicks on invented pixels. Markers are walked by their lengths so that an
    embedded EXIF thumbnail (a complete JPEG inside APP1) does not hide the truncation.
    """
    if data[:2] != b"\xff\xd8":
        return False  # not a plain JPEG stream: leave it to the decoder
    pos, n = 2, len(data)
    while pos + 4 <= n:
        if data[pos] != 0xFF:
            return False  # not a marker where one must be: leave it to the decoder
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0xD9:  # end of image before any scan: nothing to decode
            return True
        if marker == 0xDA:  # start of scan: entropy data follows, EOI must come after
            return data.rfind(b"\xff\xd9", pos) < 0
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            pos += 2
            continue
        pos += 2 + int.from_bytes(data[pos + 2 : pos + 4], "big")
    return True


@functools.cache
def _opencv_orients_tiff() -> bool:
    """Whether this OpenCV applies the TIFF orientation tag despite IMREAD_IGNORE_ORIENTATION.

    OpenCV 5.1's TIFF decoder does; older ones may not. Probed once on a 2x3 TIFF tagged
    "mirror horizontally".
    """
    a = np.arange(6, dtype=np.uint8).reshape(2, 3)
    exif = Image.Exif()
    exif[_EXIF_ORIENTATION_TAG] = 2
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="TIFF", exif=exif)
    out = cv2.imdecode(
        np.frombuffer(buf.getvalue(), np.uint8),
        cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION,
    )
    return out is not None and np.array_equal(out, a[:, ::-1])


def _decode(path: Path, *, color: bool) -> tuple[np.ndarray, _Header, str]:
    """Decode once. Returns (array, header, grid the array is in: 'stored' or 'displayed')."""
    data = _read_bytes(path)
    header = _parse_header(data, path)
    if header.mode == "F":
        raise ImageError(_float_message(path, "float32"))
    if header.mode in ("LAB", "HSV") or header.channels > 4:
        raise ImageError(
            f"'{path}' has an unsupported pixel layout (Pillow mode {header.mode!r}, "
            f"{header.channels} channels); save it as 8- or 16-bit grey or RGB (JPEG, PNG or TIFF)"
        )
    is_jpeg = header.format in ("JPEG", "MPO")
    if is_jpeg and _jpeg_truncated(data):
        raise ImageError(
            f"'{path}' is a truncated JPEG (no end-of-image marker); copy it again from the camera"
        )
    flags = cv2.IMREAD_IGNORE_ORIENTATION
    if color:
        flags |= cv2.IMREAD_COLOR
    else:
        flags |= cv2.IMREAD_GRAYSCALE
        if not is_jpeg:  # JPEG is always 8-bit: keep it on the plain (fastest) decode
            flags |= cv2.IMREAD_ANYDEPTH
    # imdecode on the bytes already in memory: one file read, one decode.
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None or img.size == 0:
        raise ImageError(
            f"cannot decode '{path}': the file is corrupt, truncated or not an image format "
            "OpenCV reads; open it in an image viewer and re-save it as JPEG, PNG or TIFF"
        )
    grid = "displayed" if header.format == "TIFF" and _opencv_orients_tiff() else "stored"
    return img, header, grid


def _to_grid(
    img: np.ndarray, header: _Header, decoded_grid: str, pixel_grid: str, path: Path
) -> tuple[np.ndarray, int, int]:
    """Re-orient the decoded array into ``pixel_grid``; returns (view, stored_w, stored_h)."""
    o = header.orientation
    if decoded_grid == "stored":
        stored_h, stored_w = img.shape[:2]
        out = _orient_array(img, o) if pixel_grid == "displayed" else img
    else:
        stored = _orient_array(img, _INVERSE_ORIENTATION[o])
        stored_h, stored_w = stored.shape[:2]
        out = img if pixel_grid == "displayed" else stored
    if header.stored_size is not None and header.stored_size != (stored_w, stored_h):
        raise ImageError(
            f"'{path}': decoded size {stored_w}x{stored_h} differs from the header's "
            f"{header.stored_size[0]}x{header.stored_size[1]}; the file may be damaged. "
            "Re-save it as JPEG or PNG."
        )
    return out, stored_w, stored_h


def _float_message(path: Path, dtype) -> str:
    return (
        f"'{path}' has {dtype} pixels; only 8- and 16-bit integer images are read "
        "(a float image has no agreed white level). Convert it to 16-bit, e.g. "
        "np.clip(a / a.max() * 65535, 0, 65535).astype(np.uint16), and save it as PNG or TIFF."
    )


def read_gray(
    path: str | Path, *, pixel_grid: str = "displayed", keep_uint8: bool = False
) -> tuple[np.ndarray, ImageInfo]:
    """Read a photo as grey levels on a 0..255 scale, in a known pixel grid.

    Args:
        path: Image file (JPEG, PNG, TIFF, WebP, ... anything OpenCV decodes).
        pixel_grid: ``"displayed"`` (default; EXIF orientation applied, as viewers show it)
            or ``"stored"`` (the pixel array as stored in the file). See the module docstring.
        keep_uint8: return 8-bit files as uint8 (same 0..255 scale, no float copy): the
            estimators convert only the crops they filter, which saves a full-image pass
            and 4x the memory on a 25 MP photo. 16-bit files are still returned as float32.

    Returns:
        ``(gray, info)``: ``gray`` is a C-contiguous float32 array of shape (height, width),
        0..255 whatever the bit depth (16-bit values are divided by 257); ``info`` is an
        :class:`ImageInfo`.

    Raises:
        ImageError: missing, empty, truncated or undecodable file, floating-point pixels,
            or an unsupported channel layout.
        ValueError: ``pixel_grid`` is not ``"displayed"`` or ``"stored"``.
    """
    _check_grid(pixel_grid)
    path = Path(path)
    img, header, decoded_grid = _decode(path, color=False)
    if img.ndim != 2:
        raise ImageError(f"'{path}' decoded to shape {img.shape}, not a single grey channel")
    if img.dtype == np.uint8:
        bit_depth, scale = 8, None
    elif img.dtype == np.uint16:
        bit_depth, scale = 16, np.float32(257.0)
    else:
        raise ImageError(_float_message(path, img.dtype))
    view, stored_w, stored_h = _to_grid(img, header, decoded_grid, pixel_grid, path)
    # One pass does the float conversion and the 16-bit scaling.
    if keep_uint8 and scale is None:
        gray = np.ascontiguousarray(view)
    else:
        gray = np.empty(view.shape, dtype=np.float32)
    if gray.dtype == np.uint8:
        pass
    elif scale is None:
        np.copyto(gray, view)
    else:
        np.divide(view, scale, out=gray)
    info = ImageInfo(
        path=path,
        width=int(gray.shape[1]),
        height=int(gray.shape[0]),
        stored_width=stored_w,
        stored_height=stored_h,
        exif_orientation=header.orientation,
        pixel_grid=pixel_grid,
        bit_depth=bit_depth,
        channels=header.channels,
    )
    return gray, info


def read_color(path: str | Path, *, pixel_grid: str = "displayed") -> np.ndarray:
    """Read a photo as 8-bit BGR for overlay pictures.

    Args:
        path: Image file.
        pixel_grid: ``"displayed"`` (default) or ``"stored"``, as for :func:`read_gray`.

    Returns:
        C-contiguous uint8 array of shape (height, width, 3), BGR order (OpenCV's). Grey
        files are replicated to 3 channels, alpha is dropped, 16-bit files are reduced to
        8 bits by OpenCV.

    Raises:
        ImageError: as for :func:`read_gray`.
    """
    _check_grid(pixel_grid)
    path = Path(path)
    img, header, decoded_grid = _decode(path, color=True)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ImageError(
            f"'{path}' decoded to {img.dtype} shape {img.shape}, not 8-bit BGR; "
            "re-save it as an 8-bit RGB JPEG or PNG"
        )
    view, _, _ = _to_grid(img, header, decoded_grid, pixel_grid, path)
    return np.ascontiguousarray(view)
