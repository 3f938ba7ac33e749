"""Geometry identities: sag formulas, models, closed form vs general projection."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sagjax import _geometry as g
from sagjax._camera import camera_from_dict

CAM0 = {"fx": 4470.9, "fy": 4474.6, "cx": 2843.1, "cy": 2213.1, "width": 5686, "height": 4426}
ENDS = np.array([[412.0, 1630.5], [5301.2, 1588.0]])
RANGES = np.array([31.0, 40.2])


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def test_paper_sag_identity(x64):
    """(k1 - b)^2/(4a) + k0 - c == a (y2 - y1)^2 / 4 (eq. 12-13)."""
    cam = camera_from_dict(CAM0)
    for a in [1e-3, 0.01, 0.05]:
        x, y, _, _, _ = g.paper_plane_and_chord(cam, jnp.asarray(ENDS), jnp.asarray(RANGES))
        b, c = g.paper_parabola_coeffs(x, y, a)
        k1 = (x[1] - x[0]) / (y[1] - y[0])
        k0 = x[0] - k1 * y[0]
        lhs = (k1 - b) ** 2 / (4 * a) + k0 - c
        rhs = g.paper_sag_m(cam, jnp.asarray(ENDS), jnp.asarray(RANGES), a)
        np.testing.assert_allclose(float(lhs), float(rhs), rtol=1e-10)


def test_closed_form_equals_general_projection(x64):
    """Eq. 14 (corrected) and 3D sampling + projection give the same image curve."""
    cam = camera_from_dict(CAM0)
    e, r = jnp.asarray(ENDS), jnp.asarray(RANGES)
    for k in [0.05, 0.4, 1.2]:
        t = jnp.linspace(0, 1, 101)
        pts = g.image_curve_px("parabola", cam, e, r, k, t)
        a = g.paper_a_from_k(cam, e, r, k)
        rows = g.paper_image_rows(cam, e, r, a, pts[:, 0])
        np.testing.assert_allclose(np.asarray(rows), np.asarray(pts[:, 1]), atol=1e-8)
        np.testing.assert_allclose(
            float(g.paper_sag_m(cam, e, r, a)),
            float(g.sag_m("parabola", g.ends_cam(cam, e, r), k)),
            rtol=1e-12,
        )
    # Curve passes through the clicked ends.
    np.testing.assert_allclose(np.asarray(pts)[[0, -1]], ENDS, atol=1e-8)


@pytest.mark.parametrize("model", ["parabola", "catenary"])
@pytest.mark.parametrize("q", [0.0, 0.2, -0.35])
def test_sag_is_max_vertical_distance_to_chord(x64, model, q):
    t = jnp.linspace(0, 1, 400001)
    for k in [1e-5, 0.3, 1.6]:
        z = g.height_ratio(model, t, q, k)
        np.testing.assert_allclose(float(z[0]), 0.0, atol=1e-15)
        np.testing.assert_allclose(float(z[-1]), q, atol=1e-14)
        dense = float(jnp.max(q * t - z))
        np.testing.assert_allclose(float(g.sag_ratio(model, q, k)), dense, rtol=1e-9, atol=1e-15)


def test_level_catenary_sag_formula(x64):
    """Level span: D = c (cosh(S / 2c) - 1) with c = S / k."""
    for k in [0.1, 0.8, 1.6]:
        c = 1.0 / k
        np.testing.assert_allclose(
            float(g.sag_ratio("catenary", 0.0, k)), c * (np.cosh(1 / (2 * c)) - 1), rtol=1e-12
        )


def test_catenary_vs_parabola(x64):
    """A parabola least-squares fitted to a hanging cable (through both ends)
    agrees at small sag/span and misfits/overestimates as METHOD.md s.5 says."""
    t = jnp.linspace(0, 1, 4001)
    basis = np.asarray(-0.5 * t * (1 - t))  # parabola z = k * basis (level span)
    for ratio, misfit_range, bias_range in [
        (0.05, (0.0, 2.5e-4), (0.0003, 0.0008)),
        (0.20, (1.4e-3, 2.0e-3), (0.005, 0.008)),
    ]:
        kc = g.k_from_sag_ratio("catenary", np.array([ratio]), 0.0)[0]
        zc = np.asarray(g.height_ratio("catenary", t, 0.0, kc))
        kp = float(basis @ zc / (basis @ basis))
        misfit = float(np.max(np.abs(zc - kp * basis)))
        bias = (kp / 8) / ratio - 1
        assert misfit_range[0] <= misfit <= misfit_range[1], misfit
        assert bias_range[0] <= bias <= bias_range[1], bias


def test_inclined_catenary_sag_factor(x64):
    """Inclined catenary sag ~ level-parabola sag * sqrt(1 + (h/S)^2) at small k."""
    k, q = 0.05, 0.3
    np.testing.assert_allclose(
        float(g.sag_ratio("catenary", q, k)), k / 8 * np.sqrt(1 + q**2), rtol=2e-3
    )


def test_k_from_sag_ratio_inverts(x64):
    ratios = np.linspace(0, 0.25, 11)
    for q in [0.0, 0.25]:
        k = g.k_from_sag_ratio("catenary", ratios, q)
        back = np.array([float(g.sag_ratio("catenary", q, kk)) for kk in k])
        np.testing.assert_allclose(back, ratios, atol=1e-12)


def test_levelling_rotation_gravity(x64):
    """Gravity in the camera frame is (sin r cos p, cos r cos p, -sin p)."""
    r, p = 3.0, -7.0
    R = g.level_rotation(jnp.asarray(r), jnp.asarray(p))
    g_cam = np.asarray(R.T @ jnp.array([0.0, 1.0, 0.0]))
    rr, pp = np.deg2rad(r), np.deg2rad(p)
    np.testing.assert_allclose(
        g_cam, [np.sin(rr) * np.cos(pp), np.cos(rr) * np.cos(pp), -np.sin(pp)], atol=1e-14
    )
