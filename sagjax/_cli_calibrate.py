"""The ``sagjax calibrate`` sub-command: chessboard photos -> camera file."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from sagjax._imageio import ImageError
from sagjax.calibrate import (
    CalibrationError,
    CalibrationResult,
    calibrate,
    write_camera_json,
    write_opencv_yaml,
)

__all__ = ["add_parser", "parse_board", "run"]

_EPILOG = """\
example:
  sagjax calibrate calib/*.jpg --board 10x7 --square-mm 21 --out camera.json --yaml camera.yml

--board counts SQUARES, as MATLAB's Camera Calibrator does: the paper's "10x7 chessboard,
21 mm squares" is --board 10x7 --square-mm 21, i.e. OpenCV's 9x6 inner corners. To give
OpenCV's inner-corner count instead, add --inner-corners (then --board 9x6 is the same board).

Take 10-30 sharp photos with the whole board visible, at varied tilts (up to ~45 degrees) and
positions covering the frame, with the same camera, zoom and focus as the measurement photo.
Photos where the board is not found are listed and skipped.
"""

_BOARD_RE = re.compile(r"^\s*(\d+)\s*[xX\u00d7]\s*(\d+)\s*$")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``calibrate`` sub-command to an ``argparse`` sub-parsers object.

    Args:
        subparsers: The object returned by ``ArgumentParser.add_subparsers()``.

    Returns:
        The new sub-parser; its ``func`` default is :func:`run`.
    """
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate the camera from chessboard photos and write a camera file",
        description=(
            "Calibrate a camera (focal lengths, principal point, lens distortion, with "
            "standard deviations) from photos of a flat chessboard, using OpenCV."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("images", nargs="+", metavar="IMAGES", help="photos of the chessboard")
    p.add_argument(
        "--board",
        default="10x7",
        metavar="NxM",
        help="board size in SQUARES like MATLAB (default 10x7 = 9x6 inner corners)",
    )
    p.add_argument(
        "--square-mm", type=float, default=21.0, help="side of one square in mm (default 21)"
    )
    p.add_argument(
        "--inner-corners",
        action="store_true",
        help="--board counts inner corners (OpenCV's patternSize) instead of squares",
    )
    p.add_argument("--out", required=True, type=Path, help="camera JSON file to write")
    p.add_argument("--yaml", type=Path, default=None, help="also write OpenCV's YAML here")
    p.add_argument(
        "--pixel-grid",
        choices=("displayed", "stored"),
        default="displayed",
        help="pixel grid of the photos: 'displayed' applies the EXIF orientation as image "
        "viewers do (default; use it when points are clicked in a viewer), 'stored' uses the "
        "pixel array as stored in the file",
    )
    p.set_defaults(func=run)
    return p


def parse_board(text: str) -> tuple[int, int]:
    """Parse ``"10x7"`` (also ``10X7``, ``10×7``) into ``(10, 7)``.

    Raises:
        ValueError: the text is not two positive integers separated by ``x``.
    """
    m = _BOARD_RE.match(text)
    if not m:
        raise ValueError(f"--board {text!r} is not NxM, e.g. --board 10x7 (squares)")
    return int(m.group(1)), int(m.group(2))


def _summary(result: CalibrationResult) -> str:
    c, s = result.camera, result.std
    k1, k2, p1, p2, k3 = c["dist"]
    lines = [
        f"camera {c['width']}x{c['height']} px ({result.pixel_grid} grid), board "
        f"{result.board_squares[0]}x{result.board_squares[1]} squares "
        f"({result.inner_corners[0]}x{result.inner_corners[1]} inner corners), "
        f"{result.square_mm:g} mm",
        f"  fx = {c['fx']:.2f} +/- {s['fx']:.2f} px",
        f"  fy = {c['fy']:.2f} +/- {s['fy']:.2f} px",
        f"  cx = {c['cx']:.2f} +/- {s['cx']:.2f} px",
        f"  cy = {c['cy']:.2f} +/- {s['cy']:.2f} px",
        f"  dist k1 {k1:.5f}  k2 {k2:.5f}  p1 {p1:.6f}  p2 {p2:.6f}  k3 {k3:.5f}",
        f"  rms reprojection error {result.rms_reprojection_px:.3f} px "
        f"(worst photo {max(result.per_view_rms_px):.3f} px)",
        f"  photos used {len(result.used)}, rejected {len(result.rejected)}",
    ]
    lines += [f"    rejected {p}: {r}" for p, r in result.rejected]
    return "\n".join(lines)


def _check_outputs(outputs: list[Path | None], images: list[str]) -> None:
    inputs = {Path(p).resolve() for p in images}
    for out in outputs:
        if out is None:
            continue
        if not out.parent.is_dir():
            raise FileNotFoundError(f"output folder '{out.parent}' does not exist; create it first")
        if out.resolve() in inputs:
            raise FileExistsError(f"output '{out}' is one of the input photos; choose another name")


def run(args: argparse.Namespace) -> int:
    """Run ``sagjax calibrate``; returns the process exit code (0 ok, 1 error)."""
    try:
        board = parse_board(args.board)
        if not args.square_mm > 0:
            raise ValueError(f"--square-mm must be a positive length in mm, got {args.square_mm}")
        _check_outputs([args.out, args.yaml], args.images)  # before minutes of detection
        result = calibrate(
            args.images,
            board=board,
            square_mm=args.square_mm,
            board_counts="inner_corners" if args.inner_corners else "squares",
            pixel_grid=args.pixel_grid,
            progress=sys.stderr.isatty(),
        )
        out = write_camera_json(result, args.out)
        yaml_out = write_opencv_yaml(result, args.yaml) if args.yaml is not None else None
    except (CalibrationError, ImageError, ValueError, OSError) as exc:
        # One clear line, no traceback: these are problems with the input, not bugs.
        print(f"sagjax calibrate: error: {exc}", file=sys.stderr)
        return 1
    print(_summary(result))
    print(f"wrote {out}" + (f" and {yaml_out}" if yaml_out is not None else ""))
    return 0
