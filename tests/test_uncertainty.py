"""The uncertainty code: log-probability, linear budget, sampler, x64 scoping.

One small rendered span (a 40 m level span seen from ~45 m, 700 x 525 px)
is measured ONCE with `uncertainty="mcmc"` (short chains) in a module
fixture; the other tests reuse its fit, so the JAX functions compile once
(the problem's shapes stay the same for every call below).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scenes import FIELD_SPAN_SPEC as SPEC

from sagjax import _uncertainty as U
from sagjax import measure, synth
from sagjax._camera import camera_from_dict
from sagjax._measure import prepare

MCMC = {"n_steps": 1500, "burn": 200, "seed": 3}


def _x64() -> bool:
    return bool(jax.config.read("jax_enable_x64"))


@pytest.fixture(scope="module")
def case():
    scene = synth.render(SPEC, seed=5)
    gray = scene.gray()
    cam = scene.record["camera"]
    record = dict(
        scene.record,
        image="scene.jpg",
        click_sigma_px=2.0,
        range_sigma_m=0.05,
        range_scale_sigma=0.001,
        camera_std={"fx": 0.002 * cam["fx"], "fy": 0.002 * cam["fy"], "cx": 2.0, "cy": 2.0},
        level_sigma_deg=[0.2, 0.2],
    )
    x64_before = _x64()
    m = measure(record, image=gray, uncertainty="mcmc", mcmc_options=MCMC)
    x64_after = _x64()
    # A 1500-step chain may fail the sampler's own 50-tau length check; that
    # flag is not what these tests are about.
    assert m.status in ("ok", "uncertainty_unreliable"), m.message
    assert m.uncertainty is not None and "mcmc" in m.uncertainty
    rec, _, cam_dict = prepare(record, gray)
    with jax.enable_x64(True):
        camera = camera_from_dict(cam_dict)
        lin = U.linear_budget(m.fit, rec, camera)
    return {
        "scene": scene,
        "m": m,
        "rec": rec,
        "camera": camera,
        "lin": lin,
        "x64": (x64_before, x64_after),
    }


def test_global_x64_flag_unchanged_by_mcmc(case):
    before, after = case["x64"]
    assert after == before
    assert not after  # the test session runs JAX's default (float32) settings


def test_log_prob_and_grad_finite_over_prior_support(case):
    lin = case["lin"]
    with jax.enable_x64(True):
        problem = lin.problem
        std = np.asarray(problem.prior_std)
        rng = np.random.default_rng(0)
        n = 48
        thetas = np.tile(lin.theta, (n, 1))
        spread = np.where(np.isfinite(std), std, 0.0)
        thetas += 2.0 * spread * rng.standard_normal(thetas.shape)  # +-2 sigma of each prior
        k_sd = 0.2 * abs(lin.theta[0])  # the curve parameter has no prior: +-20 % of it
        thetas[:, 0] = np.abs(lin.theta[0] + k_sd * rng.standard_normal(n))
        th = jnp.asarray(thetas)
        lp, g = jax.jit(jax.vmap(jax.value_and_grad(lambda t: U.log_prob(problem, t))))(th)
        lp, g = np.asarray(lp), np.asarray(g)
    assert np.all(np.isfinite(lp))
    assert np.all(np.isfinite(g))
    assert np.any(g != 0, axis=1).all()
    # The optimum is the most probable of them.
    with jax.enable_x64(True):
        lp0 = float(U.log_prob(problem, jnp.asarray(lin.theta)))
    assert lp0 >= lp.max()


def test_seeded_sampler_reproduces_interval(case):
    lin = case["lin"]
    with jax.enable_x64(True):
        a = U.run_mcmc(lin, n_steps=200, burn=50, seed=11)
        b = U.run_mcmc(lin, n_steps=200, burn=50, seed=11)
        c = U.run_mcmc(lin, n_steps=200, burn=50, seed=12)
    assert a["interval_95_m"] == b["interval_95_m"]
    np.testing.assert_array_equal(a["samples_sag_m"], b["samples_sag_m"])
    assert a["interval_95_m"] != c["interval_95_m"]


def _budget_row(lin, name):
    return next(r for r in lin.budget if r["input"] == name)


# (budget input, record field edit, step). Steps are 0.2-0.5 of each stated
# u: small enough that the curvature of sag(theta*) is negligible in a central
# difference (its error is O(h^2)), large enough to stay far above the
# solver's tolerance (LM rtol 1e-10).
FD_CASES = [
    ("range 1 (m)", lambda r, h: r.with_(ranges_m=r.ranges_m + np.array([h, 0.0])), 0.01),
    ("range 2 (m)", lambda r, h: r.with_(ranges_m=r.ranges_m + np.array([0.0, h])), 0.01),
    (
        "end 1 x (px)",
        lambda r, h: r.with_(ends_px=r.ends_px + np.array([[h, 0.0], [0.0, 0.0]])),
        0.5,
    ),
    (
        "end 2 y (px)",
        lambda r, h: r.with_(ends_px=r.ends_px + np.array([[0.0, 0.0], [0.0, h]])),
        0.5,
    ),
    ("pitch (deg)", lambda r, h: r.with_(pitch_deg=r.pitch_deg + h), 0.05),
    ("roll (deg)", lambda r, h: r.with_(roll_deg=r.roll_deg + h), 0.05),
    ("camera fx", lambda r, h: r.with_(camera=dict(r.camera, fx=r.camera["fx"] + h)), 0.5),
]


@pytest.mark.parametrize("name,edit,h", FD_CASES, ids=[c[0] for c in FD_CASES])
def test_linear_sensitivity_matches_finite_difference(case, name, edit, h):
    """Re-solving the same fit (same wire points) with one input moved by +-h
    must move the sag by sensitivity x h, sign included.

    Tolerance: 1 % of the sensitivity, or a mismatch worth < 0.1 % of u(sag)
    over the input's stated u. The implicit-function derivative is exact to
    first order for a fixed wire scale; the finite difference also re-estimates
    the wire scale from the new residuals, which couples at first order but
    weakly, plus O(h^2) curvature. Measured here: 0.07 % or better for every
    row except roll (2 %, a row worth 0.03 % of u).
    """
    lin, rec = case["lin"], case["rec"]

    def sag(r):
        camera = camera_from_dict(r.camera)  # the edit may move an intrinsic
        return U.linear_budget(case["m"].fit, r, camera).sag_m

    with jax.enable_x64(True):
        up, dn = sag(edit(rec, +h)), sag(edit(rec, -h))
    fd = (up - dn) / (2 * h)
    row = _budget_row(lin, name)
    assert row["contribution_m"] == pytest.approx(abs(row["sensitivity"]) * row["std"], rel=1e-9)
    assert np.sign(row["sensitivity"]) == np.sign(fd), (
        f"{name}: budget sensitivity {row['sensitivity']:.4g} has the opposite sign of the "
        f"finite difference {fd:.4g} m per unit"
    )
    assert row["sensitivity"] == pytest.approx(fd, rel=0.01, abs=1e-3 * lin.std_m / row["std"])


def test_range_sensitivities_obey_scale_homogeneity(case):
    """Scaling both ranges by s scales the whole 3-D scene about the camera
    centre, which leaves the image unchanged: sag is homogeneous of degree 1
    in the ranges, so r1 dS/dr1 + r2 dS/dr2 = S (Euler), and the shared range
    scale's sensitivity equals S as well."""
    lin, rec = case["lin"], case["rec"]
    s1 = _budget_row(lin, "range 1 (m)")["sensitivity"]
    s2 = _budget_row(lin, "range 2 (m)")["sensitivity"]
    r1, r2 = lin.theta[5:7]
    # Exact for the model; the sensitivities come from the Gauss-Newton
    # solution, so it holds to the solver's tolerance, not to a few per cent.
    assert r1 * s1 + r2 * s2 == pytest.approx(lin.sag_m, rel=1e-4)
    assert _budget_row(lin, "range scale")["sensitivity"] == pytest.approx(lin.sag_m, rel=1e-4)
    _ = rec


def test_wire_bias_is_a_stated_input_that_does_not_average_down(case):
    """The systematic wire row carries the record's `wire_bias_px`; without
    it the interval is narrower, with twice the bias wider. Per pixel it is
    worth far more than the random wire row: a bias smooth along the span
    moves every station the same way, while the scatter of m stations
    averages down like 1/sqrt(m)."""
    lin, rec, camera = case["lin"], case["rec"], case["camera"]
    row = _budget_row(lin, U.WIRE_BIAS_ROW)
    # Default: read from the fitted wire, hypot(0.05 lsf, 1.5 scatter).
    assert rec.wire_bias_px is None
    st = case["m"].fit.stations
    assert row["std"] == pytest.approx(np.hypot(0.05 * st.lsf_std_px, 1.5 * st.residual_rms_px))
    assert 0.0 < row["std"] < 2.0 * st.lsf_std_px
    b = row["std"]
    with jax.enable_x64(True):
        none = U.linear_budget(case["m"].fit, rec.with_(wire_bias_px=0.0), camera)
        same = U.linear_budget(case["m"].fit, rec.with_(wire_bias_px=b), camera)
        big = U.linear_budget(case["m"].fit, rec.with_(wire_bias_px=2 * b), camera)
    assert same.std_m == pytest.approx(lin.std_m, rel=1e-9)
    assert all(r["input"] != U.WIRE_BIAS_ROW for r in none.budget)
    assert none.std_m < lin.std_m < big.std_m
    # The rows' quadrature sum without the bias row is the no-bias std.
    others = [r for r in lin.budget if r["input"] != U.WIRE_BIAS_ROW]
    assert np.sqrt(sum(r["contribution_m"] ** 2 for r in others)) < lin.std_m
    wire = _budget_row(lin, U.WIRE_ROW)
    per_px_bias = row["contribution_m"] / row["std"]
    per_px_random = wire["contribution_m"] / wire["std"]
    assert per_px_bias > 3.0 * per_px_random
    # Same sag either way: the bias prior is centred on zero.
    assert none.sag_m == pytest.approx(lin.sag_m, abs=0.2 * lin.std_m)


def test_budget_adds_up_to_the_linear_std(case):
    lin = case["lin"]
    total = np.sqrt(sum(r["contribution_m"] ** 2 for r in lin.budget))
    # Prior rows and wire rows are orthogonal pieces of g^T C J^T: their
    # squares sum to g^T C g exactly.
    assert total == pytest.approx(lin.std_m, rel=1e-6)


def test_mcmc_agrees_with_linear_on_a_well_posed_scene(case):
    """Bounds: with 1500 x 32 draws and tau ~45 the effective sample count is
    ~1000, so the Monte Carlo error of the median is ~0.04 u and of the std
    ~2 %; the scene is nearly linear (linearity deviation < 0.1 u), so the
    posterior median must lie within 0.25 u of the linear sag and its std
    within 10 % of u."""
    m, lin = case["m"], case["lin"]
    mc = m.uncertainty["mcmc"]
    acc = mc["diagnostics"]["acceptance_fraction"]
    assert 0.15 <= acc <= 0.8
    assert lin.valid
    u = lin.std_m
    assert abs(mc["sag_median_m"] - lin.sag_m) <= 0.25 * u
    assert mc["sag_std_m"] == pytest.approx(u, rel=0.10)
    lo, hi = mc["interval_95_m"]
    assert lo < lin.sag_m < hi
    # The measurement carries the MCMC numbers and the same linear budget.
    assert m.sag_std_m == mc["sag_std_m"]
    assert m.uncertainty["linear"]["std_m"] == pytest.approx(u, rel=1e-9)


def test_mcmc_marginals_match_the_gaussian_posterior(case):
    """On this scene the log-posterior is quadratic to 0.1 % within 3 sigma
    along every axis (checked by evaluation), so every parameter's posterior
    std must equal sqrt(diag C) of the Gauss-Newton covariance. The mean of
    the 14 ratios has a Monte Carlo error of ~0.8 % at 1500 steps, so a
    correct sampler lands in [0.97, 1.03].

    Measured: DE moves alone give 0.98-1.01 (4 seeds, 600-2000 steps);
    emcee 3.1.6's DESnookerMove (mixed in at 20 %) gives 0.93-0.95: its
    proposal uses delta / sqrt(|delta|) instead of a unit vector and half the
    Jacobian term, so it does not leave the target invariant (fixed upstream
    in dfm/emcee PR #531, not in a release as of 3.1.6). Snooker moves alone
    give ~0.77 on this covariance.
    """
    m, lin = case["m"], case["lin"]
    samples = np.asarray(m.uncertainty["_samples"])
    ratio = samples.std(axis=0, ddof=1) / np.sqrt(np.diag(lin.cov))
    assert 0.97 <= float(np.mean(ratio)) <= 1.03, np.round(ratio, 3)


def test_truth_inside_the_interval(case):
    lo, hi = case["m"].interval_95_m
    assert lo <= case["scene"].truth["sag_m"] <= hi


def test_corner_plot_of_the_main_parameters(case, tmp_path):
    from sagjax import plot

    m = case["m"]
    main = plot.main_parameters(m)
    ranked = [r["input"] for r in m.budget if r["input"] in m.uncertainty["_names"]]
    assert main == ranked[:4]
    out = tmp_path / "corner.png"
    plot.corner_plot(m, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="uncertainty='mcmc'"):
        plot.corner_plot(dataclasses.replace(m, uncertainty=None))


def test_cov_sqrt_on_disparate_scales_and_singular_covariances():
    rng = np.random.default_rng(4)
    A = rng.standard_normal((6, 6))
    scales = np.array([1e-6, 1e-3, 1.0, 10.0, 1e3, 1e4])
    cov = (A @ A.T + 0.1 * np.eye(6)) * np.outer(scales, scales)
    L = U.cov_sqrt(cov)
    np.testing.assert_allclose(L @ L.T, cov, rtol=1e-9, atol=0)
    # Rank-deficient (two identical parameters) and a round-off negative
    # eigenvalue: still a finite root that reproduces the covariance.
    B = rng.standard_normal((5, 4))
    sing = B @ B.T
    sing[4, :] = sing[3, :]
    sing[:, 4] = sing[:, 3]
    sing -= 1e-14 * np.eye(5)
    Ls = U.cov_sqrt(sing)
    assert np.all(np.isfinite(Ls))
    np.testing.assert_allclose(Ls @ Ls.T, sing, atol=1e-9 * np.abs(sing).max())
