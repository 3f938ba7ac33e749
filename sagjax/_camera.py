"""Pinhole camera with OpenCV's 5-term lens distortion, written once in JAX.

Conventions (OpenCV): pixel (x = column, y = row) with the origin at the centre
of the top-left pixel; K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]; distortion
(k1, k2, p1, p2, k3); camera frame X right, Y down, Z forward.

Everything here is a pure function of a `Camera` pytree, so sagjax can
differentiate pixel positions with respect to the intrinsics (for the
uncertainty budget) and `jax.vmap` over points.

Relation to the paper (METHOD.md section 2): u = row = y, v = column = x,
alpha = fy, beta = fx, u0 = cy, v0 = cx, x_paper = -Y, y_paper = -X.
"""

from __future__ import annotations

import json
import os
from functools import partial
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _aot

__all__ = [
    "Camera",
    "CameraError",
    "camera_from_dict",
    "load_camera",
    "distort_normalized",
    "undistort_normalized",
    "project_cam",
    "pixel_to_ray_cam",
    "backproject_cam",
]

_DIST_NAMES = ("k1", "k2", "p1", "p2", "k3")
_STD_NAMES = ("fx", "fy", "cx", "cy", *_DIST_NAMES)


class CameraError(ValueError):
    """A camera description is missing, malformed or inconsistent."""


class Camera(eqx.Module):
    """Intrinsics of one camera (a pytree: arrays are differentiable leaves).

    **Fields:**
    - `fx_px, fy_px`: focal lengths in pixels.
    - `cx_px, cy_px`: principal point in pixels (OpenCV pixel-centre origin).
    - `dist`: (k1, k2, p1, p2, k3), OpenCV's 5-term model.
    - `width_px, height_px`: image size the intrinsics refer to. Leaves, not
      static fields: a static field is part of every jitted function's cache
      key, so each new photo size traced and compiled the whole estimator
      again; traced code never reads them (under jit they are int tracers).
    """

    fx_px: Float[Array, ""]
    fy_px: Float[Array, ""]
    cx_px: Float[Array, ""]
    cy_px: Float[Array, ""]
    dist: Float[Array, 5]
    width_px: int
    height_px: int

    @property
    def K(self) -> Float[Array, "3 3"]:
        z = jnp.zeros_like(self.fx_px)
        o = jnp.ones_like(self.fx_px)
        return jnp.array([[self.fx_px, z, self.cx_px], [z, self.fy_px, self.cy_px], [z, z, o]])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(np.asarray(self.dist) != 0.0))

    def with_params(self, p: Float[Array, 9]) -> Camera:
        """Camera with (fx, fy, cx, cy, k1, k2, p1, p2, k3) replaced by `p`."""
        return Camera(p[0], p[1], p[2], p[3], p[4:9], self.width_px, self.height_px)

    def params(self) -> Float[Array, 9]:
        """(fx, fy, cx, cy, k1, k2, p1, p2, k3) as one vector (see `with_params`)."""
        return jnp.concatenate(
            [jnp.stack([self.fx_px, self.fy_px, self.cx_px, self.cy_px]), self.dist]
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "fx": float(self.fx_px),
            "fy": float(self.fy_px),
            "cx": float(self.cx_px),
            "cy": float(self.cy_px),
            "width": int(self.width_px),
            "height": int(self.height_px),
            "dist": [float(d) for d in np.asarray(self.dist)],
        }


PARAM_NAMES = _STD_NAMES
"""Names of `Camera.params()` entries, in order."""


# ----------------------------------------------------------------------------
# Lens distortion (OpenCV's model) in normalised coordinates (x/z, y/z).


def _distort(dist: Float[Array, 5], xy: Float[Array, "... 2"]) -> Float[Array, "... 2"]:
    k1, k2, p1, p2, k3 = (dist[i] for i in range(5))
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return jnp.stack([xd, yd], axis=-1)


def distort_normalized(camera: Camera, xy: Float[Array, "... 2"]) -> Float[Array, "... 2"]:
    """Apply OpenCV's radial + tangential distortion to ideal normalised points."""
    return _distort(camera.dist, xy)


def _solve2(J, b):
    # 2x2 solve by Cramer's rule: cheaper to compile than a batched LAPACK call.
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    return jnp.stack([J[1, 1] * b[0] - J[0, 1] * b[1], J[0, 0] * b[1] - J[1, 0] * b[0]]) / det


@partial(jax.custom_jvp, nondiff_argnums=(2,))
def _undistort_point(dist, xy_d, n_iter):
    # Newton's method on distort(x) = xy_d, started at xy_d. Unlike OpenCV's
    # fixed-point loop it converges in a few steps even for strong barrel
    # distortion.
    def step(_, x):
        f = _distort(dist, x) - xy_d
        J = jax.jacfwd(lambda z: _distort(dist, z))(x)
        return x - _solve2(J, f)

    return jax.lax.fori_loop(0, n_iter, step, xy_d)


@_undistort_point.defjvp
def _undistort_point_jvp(n_iter, primals, tangents):
    # Implicit function theorem on F(x, dist, xy_d) = distort(x) - xy_d = 0:
    # dx = J^-1 (d xy_d - dF/d dist . d dist). Differentiating the solution,
    # not the loop, keeps gradients exact and compilation small.
    dist, xy_d = primals
    d_dist, d_xy_d = tangents
    x = _undistort_point(dist, xy_d, n_iter)
    J = jax.jacfwd(lambda z: _distort(dist, z))(x)
    _, dF = jax.jvp(lambda d: _distort(d, x), (dist,), (d_dist,))
    return x, _solve2(J, d_xy_d - dF)


def undistort_normalized(
    camera: Camera, xy_d: Float[Array, "... 2"], n_iter: int = 8
) -> Float[Array, "... 2"]:
    """Invert `distort_normalized` (Newton iterations; exact to float precision
    within the region where the distortion polynomial is monotonic)."""
    flat = xy_d.reshape(-1, 2)
    out = jax.vmap(lambda p: _undistort_point(camera.dist, p, n_iter))(flat)
    return out.reshape(xy_d.shape)


# ----------------------------------------------------------------------------
# Pixels <-> camera frame.


def project_cam(camera: Camera, points_cam: Float[Array, "... 3"]) -> Float[Array, "... 2"]:
    """Project camera-frame points (metres) to distorted pixels (x=col, y=row)."""
    xy = points_cam[..., :2] / points_cam[..., 2:3]
    xy_d = distort_normalized(camera, xy)
    return jnp.stack(
        [camera.fx_px * xy_d[..., 0] + camera.cx_px, camera.fy_px * xy_d[..., 1] + camera.cy_px],
        axis=-1,
    )


def pixel_to_ray_cam(camera: Camera, px: Float[Array, "... 2"]) -> Float[Array, "... 3"]:
    """Unit ray in the camera frame through distorted pixel `px` (eq. 2-4)."""
    xy_d = jnp.stack(
        [(px[..., 0] - camera.cx_px) / camera.fx_px, (px[..., 1] - camera.cy_px) / camera.fy_px],
        axis=-1,
    )
    xy = undistort_normalized(camera, xy_d)
    ray = jnp.concatenate([xy, jnp.ones_like(xy[..., :1])], axis=-1)
    return ray / jnp.linalg.norm(ray, axis=-1, keepdims=True)


def backproject_cam(
    camera: Camera, px: Float[Array, "... 2"], range_m: Float[Array, ...]
) -> Float[Array, "... 3"]:
    """3D point (camera frame, metres) seen at pixel `px` at distance `range_m`
    from the optical centre (eq. 5-6: P = d * P'/|P'|)."""
    return pixel_to_ray_cam(camera, px) * jnp.asarray(range_m)[..., None]


# ----------------------------------------------------------------------------
# Camera files.


def _number(d: dict, key: str, where: str) -> float:
    if key not in d:
        raise CameraError(
            f"{where}: missing '{key}'. A camera needs fx, fy, cx, cy, width, height."
        )
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise CameraError(f"{where}: '{key}' must be a finite number, got {v!r}.")
    return float(v)


def camera_from_dict(d: dict[str, Any], where: str = "camera") -> Camera:
    """Build a `Camera` from the JSON schema {fx, fy, cx, cy, width, height, dist}.

    `dist` may have 4 (k3 = 0) or 5 entries, or be absent (no distortion).
    Raises `CameraError` with a message naming the bad field.
    """
    if not isinstance(d, dict):
        raise CameraError(f"{where}: expected an object with fx, fy, cx, cy, width, height.")
    fx, fy = _number(d, "fx", where), _number(d, "fy", where)
    cx, cy = _number(d, "cx", where), _number(d, "cy", where)
    w, h = _number(d, "width", where), _number(d, "height", where)
    if fx <= 0 or fy <= 0:
        raise CameraError(f"{where}: focal lengths must be positive pixels, got fx={fx}, fy={fy}.")
    if w != int(w) or h != int(h) or w < 2 or h < 2:
        raise CameraError(f"{where}: width/height must be positive integers, got {w} x {h}.")
    dist = d.get("dist", [0.0] * 5)
    if not isinstance(dist, (list, tuple)) or len(dist) not in (4, 5):
        raise CameraError(
            f"{where}: 'dist' must list 5 numbers (k1, k2, p1, p2, k3) or 4 (k3 = 0); "
            f"got {dist!r}. Models with more terms (rational, thin prism) are not supported."
        )
    try:
        dist_arr = np.array([float(x) for x in dist] + [0.0] * (5 - len(dist)))
    except (TypeError, ValueError):
        raise CameraError(f"{where}: 'dist' entries must be numbers, got {dist!r}.") from None
    if not np.all(np.isfinite(dist_arr)):
        raise CameraError(f"{where}: 'dist' entries must be finite, got {dist!r}.")
    f = lambda v: _aot.to_device(np.asarray(v, np.float64))  # noqa: E731  (f64 under x64)
    return Camera(f(fx), f(fy), f(cx), f(cy), f(dist_arr), int(w), int(h))


def camera_std_from_dict(d: dict[str, Any]) -> np.ndarray | None:
    """Per-parameter standard deviations (order of `PARAM_NAMES`) from a camera
    dict's optional "std" object; missing entries are 0. None when absent."""
    std = d.get("std") if isinstance(d, dict) else None
    if std is None:
        return None
    if not isinstance(std, dict):
        raise CameraError('camera \'std\' must be an object like {"fx": 3.1, "cx": 1.2}.')
    out = np.zeros(len(_STD_NAMES))
    for i, name in enumerate(_STD_NAMES):
        v = std.get(name, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            raise CameraError(f"camera std '{name}' must be a non-negative number, got {v!r}.")
        out[i] = float(v)
    unknown = set(std) - set(_STD_NAMES)
    if unknown:
        raise CameraError(
            f"camera std has unknown entries {sorted(unknown)}; known: {list(_STD_NAMES)}."
        )
    return out


def _read_filestorage(path: str) -> dict[str, Any]:
    import cv2

    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise CameraError(f"{path}: OpenCV could not open this FileStorage file.")
        K = fs.getNode("camera_matrix").mat()
        D = fs.getNode("distortion_coefficients").mat()
        wn, hn = fs.getNode("image_width"), fs.getNode("image_height")
        if K is None or K.shape != (3, 3):
            raise CameraError(
                f"{path}: needs a 3x3 'camera_matrix' node (as cv2.FileStorage writes)."
            )
        if wn.empty() or hn.empty():
            raise CameraError(
                f"{path}: needs 'image_width' and 'image_height' (the size the calibration "
                "refers to); add them to the file."
            )
        dist = [] if D is None else [float(x) for x in np.asarray(D).ravel()]
        if len(dist) > 5:
            if any(abs(x) > 0 for x in dist[5:]):
                raise CameraError(
                    f"{path}: {len(dist)} distortion terms; only (k1, k2, p1, p2, k3) are supported."
                )
            dist = dist[:5]
        return {
            "fx": float(K[0, 0]),
            "fy": float(K[1, 1]),
            "cx": float(K[0, 2]),
            "cy": float(K[1, 2]),
            "width": int(wn.real()),
            "height": int(hn.real()),
            "dist": dist or [0.0] * 5,
        }
    finally:
        fs.release()


def read_camera_dict(path: str | os.PathLike) -> dict[str, Any]:
    """Read a camera file (JSON, or OpenCV FileStorage .yml/.yaml/.xml) to a dict."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise CameraError(f"camera file not found: {path}")
    ext = os.path.splitext(path)[1].lower()
    if ext in (".yml", ".yaml", ".xml"):
        return _read_filestorage(path)
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise CameraError(f"{path}: not valid JSON ({e}).") from None


def load_camera(source: str | os.PathLike | dict[str, Any]) -> Camera:
    """A `Camera` from a dict or a camera file path (JSON or OpenCV YAML/XML)."""
    if isinstance(source, dict):
        return camera_from_dict(source)
    return camera_from_dict(read_camera_dict(source), where=os.fspath(source))
