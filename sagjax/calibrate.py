"""Camera calibration from photos of a flat chessboard (OpenCV), with parameter uncertainties.

Board size convention: ``board=(10, 7)`` counts SQUARES, as MATLAB's Camera Calibrator does
(the paper used "a 10x7 chessboard with 21 mm squares", calibrated in MATLAB from 31 photos).
OpenCV's ``patternSize`` counts INNER CORNERS, one fewer each way: 10x7 squares = 9x6 inner
corners. Pass ``board_counts="inner_corners"`` to give OpenCV's numbers instead.

Corner detection: :func:`cv2.findChessboardCornersSB` (the "sector-based" detector) finds the
board, because it is markedly more robust than :func:`cv2.findChessboardCorners` on blurred,
noisy or unevenly lit photos and returns either the complete ordered grid or nothing. It runs on
a copy downscaled to at most 2048 px on the long side (with its ACCURACY flag it took 10-20 s on
a 28-megapixel photo at full size); the corners are then re-localised on the full-resolution
photo with :func:`cv2.cornerSubPix`, with a window of 0.4 of the smallest square side. Measured
on synthetic views (blur 0.7 px, noise 2 grey levels, ``sagjax._chessboard``): 0.030 px rms
corner error at 1280x960 (0.13 s a photo), against 0.036 px for the sector-based detector alone
with CALIB_CB_ACCURACY and 0.043 px for cornerSubPix with a fixed 5 px window; 0.023 px at
6144x4608 (0.2-0.5 s a photo).

Uncertainties: :func:`cv2.calibrateCameraExtended` returns the standard deviation of each
intrinsic parameter from the Gauss-Newton covariance scaled by the residual variance; they are
reported in the parameters' own units (pixels for fx, fy, cx, cy; none for k1, k2, p1, p2, k3).
They assume independent corner errors and a correct lens model, so treat them as lower bounds.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from sagjax._imageio import PIXEL_GRIDS, ImageError, read_gray

__all__ = [
    "CalibrationError",
    "CalibrationResult",
    "board_object_points",
    "calibrate",
    "detect_chessboard",
    "inner_corners",
    "write_camera_json",
    "write_opencv_yaml",
]

BOARD_COUNTS = ("squares", "inner_corners")
MIN_VIEWS = 3
_DETECT_MAX_SIDE_PX = 2048
_SUBPIX_WINDOW_FRAC = 0.4
_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


class CalibrationError(ValueError):
    """Calibration cannot be done from the photos given."""


@dataclass(frozen=True)
class CalibrationResult:
    """A calibrated camera and how it was obtained.

    Attributes:
        camera: ``fx, fy, cx, cy`` (px), ``width, height`` (px), ``dist = [k1, k2, p1, p2, k3]``,
            in the pixel grid ``pixel_grid``.
        std: One-sigma standard deviations ``fx, fy, cx, cy`` (px), ``k1, k2, p1, p2, k3``.
        rms_reprojection_px: RMS reprojection error over all corners of all used views, px.
        per_view_rms_px: RMS reprojection error of each used view, px (same order as ``used``).
        used: Paths of the photos the board was found in, in input order.
        rejected: ``(path, reason)`` for every photo not used.
        board_squares: Squares along the board's two sides, e.g. (10, 7).
        inner_corners: Inner corners, OpenCV's ``patternSize``, e.g. (9, 6).
        square_mm: Side of one square, mm.
        pixel_grid: ``"displayed"`` or ``"stored"``, see :mod:`sagjax._imageio`.
    """

    camera: dict
    std: dict
    rms_reprojection_px: float
    per_view_rms_px: tuple[float, ...]
    used: tuple[str, ...]
    rejected: tuple[tuple[str, str], ...]
    board_squares: tuple[int, int]
    inner_corners: tuple[int, int]
    square_mm: float
    pixel_grid: str = field(default="displayed")

    def to_json_dict(self) -> dict:
        """The camera-file schema (JSON-ready: plain floats, ints, lists, strings)."""
        c = self.camera
        return {
            "fx": float(c["fx"]),
            "fy": float(c["fy"]),
            "cx": float(c["cx"]),
            "cy": float(c["cy"]),
            "width": int(c["width"]),
            "height": int(c["height"]),
            "dist": [float(v) for v in c["dist"]],
            "std": {k: float(self.std[k]) for k in _STD_NAMES},
            "rms_reprojection_px": float(self.rms_reprojection_px),
            "pixel_grid": self.pixel_grid,
            "calibration": {
                "n_images_used": len(self.used),
                "board_squares": list(self.board_squares),
                "inner_corners": list(self.inner_corners),
                "square_mm": float(self.square_mm),
                "rejected": [{"path": p, "reason": r} for p, r in self.rejected],
            },
        }


def inner_corners(board: tuple[int, int], board_counts: str = "squares") -> tuple[int, int]:
    """OpenCV's inner-corner pattern size for a board given in squares or inner corners.

    Args:
        board: Two counts along the board's sides.
        board_counts: ``"squares"`` (MATLAB's convention: 10x7 squares) or ``"inner_corners"``
            (OpenCV's: 9x6).

    Returns:
        ``(nx, ny)`` inner corners.

    Raises:
        ValueError: unknown ``board_counts`` or a board too small to calibrate with.
    """
    if board_counts not in BOARD_COUNTS:
        raise ValueError(f"board_counts must be 'squares' or 'inner_corners', got {board_counts!r}")
    try:
        a, b = (int(v) for v in board)
    except (TypeError, ValueError):
        raise ValueError(f"board must be two integers like (10, 7), got {board!r}") from None
    nx, ny = (a - 1, b - 1) if board_counts == "squares" else (a, b)
    if nx < 2 or ny < 2:
        raise ValueError(
            f"board {a}x{b} ({board_counts}) has {nx}x{ny} inner corners; at least 2x2 are "
            "needed (a 10x7-square board has 9x6). Check whether you counted squares or corners."
        )
    return nx, ny


def board_object_points(pattern: tuple[int, int], square_mm: float) -> np.ndarray:
    """3D inner-corner positions on the board plane, metres, in OpenCV's order.

    Args:
        pattern: Inner corners ``(nx, ny)``.
        square_mm: Side of one square, mm.

    Returns:
        (nx * ny, 3) float32, ``z = 0``, x fastest, origin at the first corner.
    """
    nx, ny = pattern
    gx, gy = np.meshgrid(np.arange(nx), np.arange(ny))
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(nx * ny)]) * (square_mm / 1000.0)
    return pts.astype(np.float32)


def _to_uint8(gray: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)


def detect_chessboard(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Find the inner corners of a chessboard, to sub-pixel accuracy.

    Args:
        gray: (H, W) grey image, 0..255 (any real dtype).
        pattern: Inner corners ``(nx, ny)``.

    Returns:
        (nx * ny, 2) float32 pixel coordinates in OpenCV's grid order, or None if the whole
        board was not found.
    """
    gray = np.asarray(gray)
    h, w = gray.shape
    gray8 = gray if gray.dtype == np.uint8 else _to_uint8(gray)
    factor = max(1, math.ceil(max(h, w) / _DETECT_MAX_SIDE_PX))
    small = gray8
    if factor > 1:
        small = cv2.resize(
            gray8, (round(w / factor), round(h / factor)), interpolation=cv2.INTER_AREA
        )
    corners = None
    # No CALIB_CB_ACCURACY: it upsamples (4x slower) and cornerSubPix re-localises anyway.
    # Equalisation (NORMALIZE_IMAGE) helps under uneven light but distorts the grey levels
    # around corners, so it is only a fallback.
    for flags in (
        cv2.CALIB_CB_EXHAUSTIVE,
        cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_NORMALIZE_IMAGE,
    ):
        found, corners = cv2.findChessboardCornersSB(small, pattern, flags=flags)
        if found:
            break
    else:
        return None
    xy = corners.reshape(-1, 2).astype(np.float64)
    if factor > 1:
        # Pixel-centre convention: small pixel i covers full-resolution [s*i - 0.5, s*(i+1) - 0.5].
        scale = np.array([w / small.shape[1], h / small.shape[0]])
        xy = (xy + 0.5) * scale - 0.5
    grid = xy.reshape(pattern[1], pattern[0], 2)
    side = min(
        np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
        np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
    )
    win = int(np.clip(round(_SUBPIX_WINDOW_FRAC * side), 2, 30))
    refined = cv2.cornerSubPix(
        gray.astype(np.float32),
        xy.astype(np.float32).reshape(-1, 1, 2),
        (win, win),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4),
    )
    return refined.reshape(-1, 2)


def _progress(items: Sequence, enabled: bool):
    if not enabled:
        return items
    from tqdm import tqdm  # only imported when asked for

    return tqdm(items, desc="finding chessboards", unit="photo", file=sys.stderr, leave=False)


def calibrate(
    image_paths: Iterable[str | os.PathLike],
    *,
    board: tuple[int, int] = (10, 7),
    square_mm: float = 21.0,
    board_counts: str = "squares",
    pixel_grid: str = "displayed",
    progress: bool = False,
) -> CalibrationResult:
    """Calibrate a camera from photos of a flat chessboard.

    Args:
        image_paths: Photos of the board, all the same size in ``pixel_grid``; 10-30 sharp
            photos at varied tilts (up to ~45 degrees) and positions covering the frame work well.
        board: Board size. By default it counts SQUARES (MATLAB's convention): (10, 7) squares
            is OpenCV's (9, 6) inner corners.
        square_mm: Side of one square, mm (it scales only the board poses, not the intrinsics).
        board_counts: ``"squares"`` (default) or ``"inner_corners"``: what ``board`` counts.
        pixel_grid: ``"displayed"`` (default, EXIF orientation applied) or ``"stored"``.
        progress: Show a tqdm progress bar on stderr.

    Returns:
        A :class:`CalibrationResult`; photos without a detectable board or that cannot be
        decoded are listed in ``rejected`` with a reason.

    Raises:
        CalibrationError: fewer than 3 usable photos, or photos of different sizes.
        ImageError: a photo does not exist.
        ValueError: invalid ``board``, ``square_mm``, ``board_counts`` or ``pixel_grid``.
    """
    pattern = inner_corners(board, board_counts)
    squares = (pattern[0] + 1, pattern[1] + 1)
    if not (math.isfinite(square_mm) and square_mm > 0):
        raise ValueError(f"square_mm must be a positive length in mm, got {square_mm!r}")
    if pixel_grid not in PIXEL_GRIDS:
        raise ValueError(f"pixel_grid must be 'displayed' or 'stored', got {pixel_grid!r}")
    paths = [str(p) for p in image_paths]
    if not paths:
        raise CalibrationError("no photos given; pass 10-30 photos of the chessboard")
    missing = [p for p in paths if not Path(p).is_file()]
    if missing:
        shown = ", ".join(f"'{p}'" for p in missing[:3]) + (" ..." if len(missing) > 3 else "")
        raise ImageError(f"{len(missing)} photo(s) not found: {shown}; check the paths")

    board_text = f"{squares[0]}x{squares[1]}-square ({pattern[0]}x{pattern[1]} inner corners)"
    size: tuple[int, int] | None = None
    first_path = ""
    used: list[str] = []
    rejected: list[tuple[str, str]] = []
    image_points: list[np.ndarray] = []
    for path in _progress(paths, progress):
        try:
            gray, info = read_gray(path, pixel_grid=pixel_grid)
        except ImageError as exc:
            rejected.append((path, f"unreadable: {exc}"))
            continue
        if size is None:
            size, first_path = (info.width, info.height), path
        elif (info.width, info.height) != size:
            raise CalibrationError(
                f"'{path}' is {info.width}x{info.height} px but '{first_path}' is "
                f"{size[0]}x{size[1]} ({pixel_grid} grid); all photos must have the same size. "
                "Photos taken with the phone turned are rotated in the displayed grid: use "
                "photos in one orientation, or pixel_grid='stored'."
            )
        corners = detect_chessboard(gray, pattern)
        if corners is None:
            rejected.append(
                (path, f"no complete {board_text} board found (whole board visible and sharp?)")
            )
            continue
        used.append(path)
        image_points.append(corners)

    if len(used) < MIN_VIEWS:
        raise CalibrationError(
            f"the {board_text} board was found in only {len(used)} of {len(paths)} photos; at "
            f"least {MIN_VIEWS} are needed (10-30 recommended). Take more photos with the whole "
            "board visible, sharp and well lit, at varied tilts, and check the board size "
            "(it counts squares unless inner corners are asked for)."
        )

    assert size is not None
    obj = board_object_points(pattern, square_mm)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, k, dist, _rvecs, _tvecs, std_int, _std_ext, per_view = cv2.calibrateCameraExtended(
            [obj] * len(image_points),
            [p.reshape(-1, 1, 2) for p in image_points],
            size,
            None,
            None,
            criteria=criteria,
        )
    except cv2.error as exc:
        raise CalibrationError(
            f"OpenCV could not calibrate from {len(used)} photos ({exc.err}); the views are "
            "probably too similar: add photos with the board tilted in different directions"
        ) from exc
    dist = np.ravel(dist)
    std = np.ravel(std_int)
    camera = {
        "fx": float(k[0, 0]),
        "fy": float(k[1, 1]),
        "cx": float(k[0, 2]),
        "cy": float(k[1, 2]),
        "width": int(size[0]),
        "height": int(size[1]),
        "dist": [float(v) for v in dist[:5]],
    }
    return CalibrationResult(
        camera=camera,
        std={name: float(std[i]) for i, name in enumerate(_STD_NAMES)},
        rms_reprojection_px=float(rms),
        per_view_rms_px=tuple(float(v) for v in np.ravel(per_view)),
        used=tuple(used),
        rejected=tuple(rejected),
        board_squares=squares,
        inner_corners=pattern,
        square_mm=float(square_mm),
        pixel_grid=pixel_grid,
    )


# ----------------------------------------------------------------------------- writing


def _refuse_input_overwrite(result: CalibrationResult, path: Path) -> None:
    target = path.resolve()
    for src in list(result.used) + [p for p, _ in result.rejected]:
        if Path(src).resolve() == target:
            raise FileExistsError(
                f"refusing to write the camera file over the input photo '{src}'; "
                "choose another output path"
            )


def _atomic_write(path: Path, write) -> None:
    """Write via a temporary file in the same folder, then rename (never a half file)."""
    if not path.parent.is_dir():
        raise FileNotFoundError(
            f"folder '{path.parent}' for '{path.name}' does not exist; create it first"
        )
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_camera_json(result: CalibrationResult, path: str | os.PathLike) -> Path:
    """Write the camera file (schema of :meth:`CalibrationResult.to_json_dict`) atomically.

    Args:
        result: A calibration result.
        path: Output file, usually ``camera.json``.

    Returns:
        The path written.

    Raises:
        FileExistsError: ``path`` is one of the input photos.
        OSError: the folder does not exist or is not writable.
    """
    path = Path(path)
    _refuse_input_overwrite(result, path)
    text = json.dumps(result.to_json_dict(), indent=2) + "\n"

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    _atomic_write(path, write)
    return path


def write_opencv_yaml(result: CalibrationResult, path: str | os.PathLike) -> Path:
    """Write OpenCV's calibration YAML (``cv2.FileStorage``) atomically.

    Keys: ``camera_matrix`` (3x3), ``distortion_coefficients`` (1x5: k1, k2, p1, p2, k3),
    ``image_width``, ``image_height``; the pixel grid is recorded as a YAML comment only.

    Args:
        result: A calibration result.
        path: Output file, e.g. ``camera.yml``.

    Returns:
        The path written.

    Raises:
        FileExistsError: ``path`` is one of the input photos.
        OSError: the folder does not exist or is not writable.
    """
    path = Path(path)
    _refuse_input_overwrite(result, path)
    c = result.camera
    k = np.array([[c["fx"], 0.0, c["cx"]], [0.0, c["fy"], c["cy"]], [0.0, 0.0, 1.0]])
    dist = np.asarray(c["dist"], dtype=float).reshape(1, 5)

    def write(tmp: str) -> None:
        # FORMAT_YAML: the temporary name's extension would otherwise choose the format.
        fs = cv2.FileStorage(tmp, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        if not fs.isOpened():
            raise OSError(f"cannot open '{tmp}' for writing")
        try:
            fs.writeComment(
                f"sagjax camera, pixel_grid: {result.pixel_grid}; "
                f"rms reprojection {result.rms_reprojection_px:.4f} px"
            )
            fs.write("image_width", int(c["width"]))
            fs.write("image_height", int(c["height"]))
            fs.write("camera_matrix", k)
            fs.write("distortion_coefficients", dist)
        finally:
            fs.release()

    _atomic_write(path, write)
    return path
