"""Synthetic photos of a chessboard with known geometry, for testing calibration.

A flat board (``board`` squares, ``square_mm`` each, with a white margin) is placed in front of
a pinhole camera with OpenCV's 5-term lens distortion and rendered by inverse mapping: every
output pixel centre is undistorted to a ray, the ray is intersected with the board plane, and
the board texture is evaluated there, box-filtered over the pixel's footprint on the board
(analytically, so edges are anti-aliased without supersampling). Gaussian blur and noise follow.

Board frame (OpenCV's object-point convention): origin at the top-left INNER corner, x along
the long side (``board[0]`` squares), y along the short side, z into the board, metres. The
inner corner ``(i, j)`` is at ``(i, j, 0) * square_mm / 1000``. Poses ``(rvec, tvec)`` map
board coordinates to camera coordinates: ``X_cam = R(rvec) X_board + tvec`` (metres).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

__all__ = ["board_corners_px", "random_board_poses", "render_chessboard"]

_BLACK, _WHITE, _BACKGROUND = 25.0, 225.0, 110.0


def _camera_key(camera: dict) -> tuple:
    dist = [float(v) for v in np.ravel(camera.get("dist", [0.0] * 5))]
    dist = (dist + [0.0] * 5)[:5]
    return (
        float(camera["fx"]),
        float(camera["fy"]),
        float(camera["cx"]),
        float(camera["cy"]),
        int(camera["width"]),
        int(camera["height"]),
        tuple(dist),
    )


def _k_matrix(key: tuple) -> np.ndarray:
    fx, fy, cx, cy = key[:4]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


@functools.lru_cache(maxsize=4)
def _undistorted_grid(key: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalised coordinates (x/z, y/z) of every pixel centre, each (H, W).

    Newton's method on OpenCV's distortion model, iterated to 1e-12 (cv2.undistortPoints
    stops after 5 fixed-point steps, which leaves ~1e-3 px near the corners of a strongly
    distorted lens: too coarse for a ground truth). Cached because every view of one camera
    shares it.
    """
    fx, fy, cx, cy, w, h, (k1, k2, p1, p2, k3) = key
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    xd, yd = (u - cx) / fx, (v - cy) / fy
    x, y = xd.copy(), yd.copy()
    for _ in range(30):
        r2 = x * x + y * y
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d rad / d r2
        ex = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xd
        ey = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - yd
        j11 = rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x
        j12 = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
        j22 = rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x
        det = j11 * j22 - j12 * j12
        x -= (j22 * ex - j12 * ey) / det
        y -= (j11 * ey - j12 * ex) / det
        if max(np.abs(ex).max(), np.abs(ey).max()) < 1e-13:
            break
    else:
        raise ValueError(
            "lens distortion could not be inverted over the whole image (the model folds "
            "back); use smaller distortion coefficients for the synthetic camera"
        )
    x.setflags(write=False)
    y.setflags(write=False)
    return x, y


def _square_wave_integral(u: np.ndarray) -> np.ndarray:
    """Integral from 0 to u of the +/-1 square wave that is +1 on [0, 1), period 2."""
    return np.abs(np.mod(u + 1.0, 2.0) - 1.0)


def _box_square_wave(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The square wave averaged over [u - w/2, u + w/2] (u, w in squares)."""
    return (_square_wave_integral(u + 0.5 * w) - _square_wave_integral(u - 0.5 * w)) / w


def _box_interval(u: np.ndarray, w: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Fraction of [u - w/2, u + w/2] that lies inside [lo, hi]."""
    return np.clip((np.minimum(u + 0.5 * w, hi) - np.maximum(u - 0.5 * w, lo)) / w, 0.0, 1.0)


def render_chessboard(
    camera: dict,
    rvec,
    tvec,
    *,
    board: tuple[int, int] = (10, 7),
    square_mm: float = 21.0,
    margin_mm: float | None = None,
    blur_px: float = 0.7,
    noise_std: float = 2.0,
    rng: np.random.Generator,
) -> np.ndarray:
    """Render a grey photo of a chessboard seen by a distorted pinhole camera.

    Args:
        camera: ``fx, fy, cx, cy`` (px), ``width, height`` (px), ``dist = [k1, k2, p1, p2, k3]``.
        rvec: (3,) Rodrigues rotation, board -> camera.
        tvec: (3,) translation, board -> camera, metres.
        board: Number of SQUARES along x and y (10x7 squares = 9x6 inner corners).
        square_mm: Side of one square, mm.
        margin_mm: Width of the white margin around the squares, mm (default one square).
        blur_px: Standard deviation of the Gaussian blur, px (0 for none).
        noise_std: Standard deviation of additive Gaussian noise, grey levels (0..255 scale).
        rng: Source of the noise.

    Returns:
        uint8 array (height, width): black squares ~25, white ~225, background ~110. The
        top-left square (the one at board x, y < 0) is black.
    """
    key = _camera_key(camera)
    xu, yu = _undistorted_grid(key)
    s = square_mm / 1000.0
    m = (square_mm if margin_mm is None else margin_mm) / 1000.0
    rot, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
    homography = np.column_stack([rot[:, 0], rot[:, 1], np.asarray(tvec, float).ravel()])
    # Normalised image point ~ H (bx, by, 1): invert H to go from rays to the board plane.
    hinv = np.linalg.inv(homography)
    q2 = hinv[2, 0] * xu + hinv[2, 1] * yu + hinv[2, 2]
    in_front = q2 > 0  # q2 is 1/depth along the ray: negative means the plane is behind
    q2 = np.where(in_front, q2, 1.0) * s  # divide by s too: board coordinates in squares
    bu = (hinv[0, 0] * xu + hinv[0, 1] * yu + hinv[0, 2]) / q2
    bv = (hinv[1, 0] * xu + hinv[1, 1] * yu + hinv[1, 2]) / q2
    # float32 from here on halves the time; 1e-7 of a square is far below the noise.
    bu, bv = bu.astype(np.float32), bv.astype(np.float32)

    # Footprint of one pixel on the board, from finite differences of the mapping.
    du_dy, du_dx = np.gradient(bu)
    dv_dy, dv_dx = np.gradient(bv)
    wu = np.maximum(np.abs(du_dx) + np.abs(du_dy), np.float32(1e-4))
    wv = np.maximum(np.abs(dv_dx) + np.abs(dv_dy), np.float32(1e-4))

    nx, ny = board
    mu = m / s
    checker = _box_square_wave(bu, wu) * _box_square_wave(bv, wv)
    darkness = np.float32(0.5) * (1 + checker)
    cover_squares = _box_interval(bu, wu, -1.0, nx - 1.0) * _box_interval(bv, wv, -1.0, ny - 1.0)
    cover_board = _box_interval(bu, wu, -1.0 - mu, nx - 1.0 + mu) * _box_interval(
        bv, wv, -1.0 - mu, ny - 1.0 + mu
    )
    img = (
        _BACKGROUND
        + (_WHITE - _BACKGROUND) * cover_board
        - (_WHITE - _BLACK) * cover_squares * darkness
    )
    img = np.where(in_front, img, _BACKGROUND).astype(np.float32)
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=blur_px, sigmaY=blur_px)
    if noise_std > 0:
        img += rng.normal(0.0, noise_std, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def board_corners_px(
    camera: dict, rvec, tvec, *, board: tuple[int, int] = (10, 7), square_mm: float = 21.0
) -> np.ndarray:
    """True pixel positions of the inner corners, in OpenCV's row-major order.

    Args:
        camera, rvec, tvec, board, square_mm: as for :func:`render_chessboard`.

    Returns:
        (N, 2) float64 pixels, N = (board[0] - 1) * (board[1] - 1); x fastest.
    """
    nx, ny = board[0] - 1, board[1] - 1
    gx, gy = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    obj = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)]) * (square_mm / 1000.0)
    return _project(camera, obj, rvec, tvec)


def _project(camera: dict, points: np.ndarray, rvec, tvec) -> np.ndarray:
    key = _camera_key(camera)
    px, _ = cv2.projectPoints(
        points.reshape(-1, 1, 3),
        np.asarray(rvec, float).reshape(3, 1),
        np.asarray(tvec, float).reshape(3, 1),
        _k_matrix(key),
        np.asarray(key[6]),
    )
    return px.reshape(-1, 2)


def _outline(board: tuple[int, int], square_mm: float, margin_mm: float) -> np.ndarray:
    """Points along the outer edge of the board including its margin, metres (M, 3)."""
    s, m = square_mm / 1000.0, margin_mm / 1000.0
    x0, x1 = -s - m, (board[0] - 1) * s + m
    y0, y1 = -s - m, (board[1] - 1) * s + m
    t = np.linspace(0.0, 1.0, 16)
    edges = [
        np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y0)]),
        np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y1)]),
        np.column_stack([np.full_like(t, x0), y0 + (y1 - y0) * t]),
        np.column_stack([np.full_like(t, x1), y0 + (y1 - y0) * t]),
    ]
    xy = np.vstack(edges)
    return np.column_stack([xy, np.zeros(len(xy))])


def _rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    rot, _ = cv2.Rodrigues((np.asarray(axis, float) * angle_rad).reshape(3, 1))
    return rot


def random_board_poses(
    n: int,
    rng: np.random.Generator,
    camera: dict,
    *,
    board: tuple[int, int] = (10, 7),
    square_mm: float = 21.0,
    margin_mm: float | None = None,
    max_tilt_deg: float = 40.0,
    max_roll_deg: float = 30.0,
    fill: tuple[float, float] = (0.3, 0.8),
    border_frac: float = 0.02,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Varied board poses with the whole board (and its margin) in the frame.

    Each pose tilts the board by up to ``max_tilt_deg`` about a random in-plane axis, rolls it
    by up to ``max_roll_deg`` about the optical axis, and places it at a distance where its
    projected bounding box spans a random fraction in ``fill`` of the image (the larger of its
    width and height fractions), shifted at random within the frame.

    Args:
        n: Number of poses.
        rng: Random generator.
        camera: As for :func:`render_chessboard`.
        board, square_mm, margin_mm: The board, as for :func:`render_chessboard`.
        max_tilt_deg: Largest tilt of the board plane away from fronto-parallel, degrees.
        max_roll_deg: Largest rotation about the optical axis, degrees.
        fill: Range of the fraction of the frame the board's bounding box spans.
        border_frac: Keep the board this fraction of the image size away from the edges.

    Returns:
        List of ``n`` ``(rvec, tvec)`` pairs, each a (3,) float64 array (tvec in metres).
    """
    margin_mm = square_mm if margin_mm is None else margin_mm
    w, h = int(camera["width"]), int(camera["height"])
    outline = _outline(board, square_mm, margin_mm)
    s = square_mm / 1000.0
    centre = np.array([(board[0] - 2) * 0.5 * s, (board[1] - 2) * 0.5 * s, 0.0])
    board_w = board[0] * s + 2 * margin_mm / 1000.0
    lo, hi = np.array([border_frac * w, border_frac * h]), np.array([w, h]) * (1 - border_frac) - 1

    poses: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(200 * n):
        if len(poses) == n:
            break
        phi = rng.uniform(0.0, 2.0 * np.pi)
        tilt = np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform())  # uniform over the tilt disc
        roll = np.deg2rad(rng.uniform(-max_roll_deg, max_roll_deg))
        rot = _rotation([0, 0, 1], roll) @ _rotation([np.cos(phi), np.sin(phi), 0.0], tilt)
        target = rng.uniform(*fill)
        z = float(camera["fx"]) * board_w / (target * w)
        for _refine in range(3):  # the projected size scales ~1/z: a few rescalings converge
            tvec = np.array([0.0, 0.0, z]) - rot @ centre
            px = _project(camera, outline, cv2.Rodrigues(rot)[0], tvec)
            span = px.max(axis=0) - px.min(axis=0)
            z *= max(span[0] / w, span[1] / h) / target
        tvec = np.array([0.0, 0.0, z]) - rot @ centre
        px = _project(camera, outline, cv2.Rodrigues(rot)[0], tvec)
        # Random shift of the bounding box inside the allowed area (pixels -> metres at z).
        slack_lo, slack_hi = lo - px.min(axis=0), hi - px.max(axis=0)
        if np.any(slack_lo > slack_hi):
            continue
        shift_px = rng.uniform(slack_lo, slack_hi) * 0.9
        tvec = tvec + np.array([shift_px[0] * z / camera["fx"], shift_px[1] * z / camera["fy"], 0])
        rvec = cv2.Rodrigues(rot)[0].ravel()
        px = _project(camera, outline, rvec, tvec)
        span = px.max(axis=0) - px.min(axis=0)
        frac = max(span[0] / w, span[1] / h)
        if (
            np.all(px.min(axis=0) >= lo)
            and np.all(px.max(axis=0) <= hi)
            and (fill[0] <= frac <= fill[1])
        ):
            poses.append((rvec, tvec))
    if len(poses) < n:
        raise ValueError(
            f"found only {len(poses)} of {n} fully visible board poses; widen `fill`, reduce "
            "`max_tilt_deg`, or use a larger image"
        )
    return poses
