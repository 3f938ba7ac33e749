"""Camera model: OpenCV agreement, round trips with distortion, files."""

import json

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sagjax._camera import (
    CameraError,
    backproject_cam,
    camera_from_dict,
    distort_normalized,
    load_camera,
    pixel_to_ray_cam,
    project_cam,
    undistort_normalized,
)

CAM = {
    "fx": 4470.9,
    "fy": 4474.6,
    "cx": 2843.1,
    "cy": 2213.1,
    "width": 5686,
    "height": 4426,
    "dist": [-0.12, 0.08, 6e-4, -4e-4, -0.02],
}


@pytest.fixture
def cam():
    with jax.enable_x64(True):
        yield camera_from_dict(CAM)


def _points(rng, n=200):
    xy = rng.uniform(-0.55, 0.55, (n, 2))
    z = rng.uniform(2.0, 80.0, n)
    return np.column_stack([xy * z[:, None], z])


def test_projection_matches_opencv(cam):
    rng = np.random.default_rng(0)
    P = _points(rng)
    K = np.array([[CAM["fx"], 0, CAM["cx"]], [0, CAM["fy"], CAM["cy"]], [0, 0, 1.0]])
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, np.array(CAM["dist"]))
    with jax.enable_x64(True):
        got = np.asarray(project_cam(cam, jnp.asarray(P)))
    np.testing.assert_allclose(got, ref[:, 0, :], atol=1e-6)


def test_undistort_matches_opencv(cam):
    rng = np.random.default_rng(1)
    px = np.column_stack([rng.uniform(0, 5685, 300), rng.uniform(0, 4425, 300)])
    K = np.array([[CAM["fx"], 0, CAM["cx"]], [0, CAM["fy"], CAM["cy"]], [0, 0, 1.0]])
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    ref = cv2.undistortPoints(px[:, None, :], K, np.array(CAM["dist"]), None, None, criteria=crit)[
        :, 0
    ]
    with jax.enable_x64(True):
        xy_d = jnp.asarray((px - [CAM["cx"], CAM["cy"]]) / [CAM["fx"], CAM["fy"]])
        got = np.asarray(undistort_normalized(cam, xy_d))
    # OpenCV's own iteration stops near 1e-10 in normalised units (~5e-7 px).
    np.testing.assert_allclose(got, ref, atol=1e-9)


def test_pixel_range_round_trip(cam):
    """pixel + range -> 3D (eq. 2-6) -> pixel, and the range is kept."""
    rng = np.random.default_rng(2)
    px = np.column_stack([rng.uniform(0, 5685, 100), rng.uniform(0, 4425, 100)])
    r = rng.uniform(1.0, 400.0, 100)
    with jax.enable_x64(True):
        P = backproject_cam(cam, jnp.asarray(px), jnp.asarray(r))
        back = np.asarray(project_cam(cam, P))
        np.testing.assert_allclose(np.linalg.norm(np.asarray(P), axis=1), r, rtol=1e-12)
    np.testing.assert_allclose(back, px, atol=1e-7)


def test_no_distortion_matches_paper_eq2_6():
    """With no distortion the ray is the paper's P' = [(u0-u)/alpha, (v0-v)/beta, 1]
    in its frame (x up = -Y, y left = -X)."""
    d = dict(CAM, dist=[0, 0, 0, 0, 0])
    with jax.enable_x64(True):
        cam = camera_from_dict(d)
        px = np.array([[412.0, 1630.5], [5301.2, 1588.0]])  # (x=col=v, y=row=u)
        P = np.asarray(backproject_cam(cam, jnp.asarray(px), jnp.array([31.0, 40.2])))
    for (v, u), d_m, p in zip(px, [31.0, 40.2], P, strict=True):
        Pp = np.array([(d["cy"] - u) / d["fy"], (d["cx"] - v) / d["fx"], 1.0])
        paper = d_m * Pp / np.linalg.norm(Pp)
        np.testing.assert_allclose([-p[1], -p[0], p[2]], paper, rtol=1e-12)


def test_gradients_through_undistortion_are_finite(cam):
    with jax.enable_x64(True):

        def f(p):
            return jnp.sum(pixel_to_ray_cam(cam.with_params(p), jnp.array([[100.0, 200.0]])))

        g = jax.grad(f)(cam.params())
        eps = 1e-6
        fd = [
            (f(cam.params().at[i].add(eps)) - f(cam.params().at[i].add(-eps))) / (2 * eps)
            for i in range(9)
        ]
    np.testing.assert_allclose(np.asarray(g), np.asarray(fd), rtol=1e-4, atol=1e-9)


def test_distort_is_identity_without_coefficients():
    with jax.enable_x64(True):
        cam = camera_from_dict(dict(CAM, dist=[0, 0, 0, 0]))
        xy = jnp.array([[0.3, -0.2]])
        np.testing.assert_allclose(np.asarray(distort_normalized(cam, xy)), np.asarray(xy))


def test_camera_files_json_and_opencv_yaml_xml(tmp_path):
    (tmp_path / "cam.json").write_text(json.dumps(CAM))
    K = np.array([[CAM["fx"], 0, CAM["cx"]], [0, CAM["fy"], CAM["cy"]], [0, 0, 1.0]])
    for ext in ("yml", "xml"):
        fs = cv2.FileStorage(str(tmp_path / f"cam.{ext}"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", CAM["width"])
        fs.write("image_height", CAM["height"])
        fs.write("camera_matrix", K)
        fs.write("distortion_coefficients", np.array(CAM["dist"]).reshape(1, 5))
        fs.release()
    cams = [load_camera(tmp_path / f"cam.{e}") for e in ("json", "yml", "xml")]
    for c in cams:
        assert c.width_px == 5686 and c.height_px == 4426
        np.testing.assert_allclose(np.asarray(c.params()), np.asarray(cams[0].params()))


@pytest.mark.parametrize(
    "bad, msg",
    [
        ({k: v for k, v in CAM.items() if k != "fx"}, "missing 'fx'"),
        (dict(CAM, fx=-1.0), "positive"),
        (dict(CAM, dist=[0.1, 0.2, 0.3]), "dist"),
        (dict(CAM, width=10.5), "integers"),
        (dict(CAM, cy="2213"), "finite number"),
    ],
)
def test_bad_camera_messages(bad, msg):
    with pytest.raises(CameraError, match=msg):
        camera_from_dict(bad)


def test_missing_and_corrupt_camera_file(tmp_path):
    with pytest.raises(CameraError, match="not found"):
        load_camera(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{fx: 1")
    with pytest.raises(CameraError, match="not valid JSON"):
        load_camera(tmp_path / "bad.json")
