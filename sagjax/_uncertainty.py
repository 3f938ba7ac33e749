"""Uncertainty of the sag: a GUM-style linear budget and an emcee posterior,
both from ONE residual function written in JAX.

The measurement model. Unknowns theta = (k, both ends in px, both ranges,
the rangefinder's scale, the camera's 9 intrinsics, roll, pitch); each input
the crew stated gives a whitened prior residual (theta_i - x_i) / u(x_i), and
each wire point the image shows (sub-pixel ridge peaks across the fitted
curve, `_refine.analyse_stations`) gives (w_j - p_j(theta)) . n_j / s_wire,
its distance from the curve along the local normal. The wire-localisation
scale s_wire is estimated from those residuals (not guessed) and inflated by
their along-curve autocorrelation, so N correlated stations count as the
number of independent ones they are worth.

- linear: Gauss-Newton at the optimum. With J the residual Jacobian and g the
  gradient of sag(theta), C = (J^T J)^-1, u^2(sag) = g^T C g, and the implicit
  function theorem gives each input's sensitivity g^T C J^T[:, i] / u(x_i) and
  contribution g^T C J^T[:, i] (GUM section 5). k = 2 expanded interval.
  The linearisation is checked by evaluating the sag 2 u along the direction
  that moves it most: if the two sides differ from the linear prediction by
  more than 10 % of u, the interval is flagged.
- mcmc: log p = -0.5 * |residuals|^2, jitted and vectorised over walkers for
  emcee (`vectorize=True`), walkers started around the optimum, moved by an
  independence Metropolis-Hastings proposal (Student-t shaped by the Laplace
  covariance) mixed with differential-evolution moves. Reports the
  acceptance fraction, the integrated autocorrelation time, the effective
  sample count, and flags chains shorter than 50 autocorrelation times.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _aot
from . import _result as R
from ._camera import PARAM_NAMES, Camera
from ._geometry import image_curve_px, span_summary
from ._record import default_wire_bias_px
from ._refine import result_code, wire_points

# Systematic wire-localisation error: a smooth bias b(t) of the located wire
# points along their normals, b(t) = sum_j beta_j P_j(2t - 1) with Legendre
# polynomials P_0..P_{N_BIAS-1} normalised to unit RMS over the wire points
# and beta_j ~ N(0, b^2 / N_BIAS), so the field's expected RMS is b, the
# record's `wire_bias_px` (default: from the wire points' scatter and the
# blur, see _record). Random scatter averages down over hundreds of
# stations; a bias that is smooth along the span does not, and the sag is
# most sensitive to exactly that (a bent-up middle reads as less sag).
N_BIAS = 4

# Layout of the full parameter vector.
NAMES = (
    "curve k",
    "end 1 x (px)",
    "end 1 y (px)",
    "end 2 x (px)",
    "end 2 y (px)",
    "range 1 (m)",
    "range 2 (m)",
    "range scale",
    *[f"camera {n}" for n in PARAM_NAMES],
    "roll (deg)",
    "pitch (deg)",
    *[f"wire bias P{j} (px)" for j in range(N_BIAS)],
)
N_THETA = len(NAMES)
_K, _ENDS, _RANGES, _SCALE, _CAM, _ROLL, _PITCH, _BIAS = (
    0,
    slice(1, 5),
    slice(5, 7),
    7,
    slice(8, 17),
    17,
    18,
    slice(19, 19 + N_BIAS),
)
WIRE_ROW = "wire localisation"
WIRE_BIAS_ROW = "wire localisation, systematic"
LINEARITY_TOL = 0.10  # share of u(sag) the 2u end-points may deviate from linear
MIN_TAU_MULTIPLE = 50.0


class Problem(eqx.Module):
    """Everything fixed for one measurement's residuals."""

    model: str = eqx.field(static=True)
    camera: Camera
    prior_mean: jax.Array  # (N_THETA,), NaN-free; entry 0 (k) unused
    prior_std: jax.Array  # (N_THETA,), 0 = fixed input, inf = free (k)
    t_wire: jax.Array  # (m,) curve parameter of each wire point
    wire_px: jax.Array  # (m, 2)
    normals: jax.Array  # (m, 2)
    weights: jax.Array  # (m,) 1 for a wire point, 0 for padding (fixed shapes: no retrace)
    bias_basis: jax.Array  # (m, N_BIAS) Legendre terms of the bias field at each wire point
    wire_sigma_px: jax.Array  # scalar


def _unpack(problem: Problem, theta):
    cam = problem.camera.with_params(theta[_CAM])
    return (
        theta[_K],
        theta[_ENDS].reshape(2, 2),
        theta[_RANGES] * theta[_SCALE],
        cam,
        theta[_ROLL],
        theta[_PITCH],
    )


def wire_residuals(problem: Problem, theta):
    k, ends, ranges, cam, roll, pitch = _unpack(problem, theta)
    p = image_curve_px(problem.model, cam, ends, ranges, k, problem.t_wire, roll, pitch)
    d = jnp.sum((problem.wire_px - p) * problem.normals, axis=1) - problem.bias_basis @ theta[_BIAS]
    return problem.weights * d / problem.wire_sigma_px


# Eager calls of the residuals would compile their inner loops (undistortion)
# afresh for every record: one jitted entry point, traced once.
_wire_residuals_jit = _aot.jit(wire_residuals)


def prior_residuals(problem: Problem, theta):
    free = problem.prior_std > 0
    std = jnp.where(free & jnp.isfinite(problem.prior_std), problem.prior_std, 1.0)
    r = (theta - problem.prior_mean) / std
    return jnp.where(free & jnp.isfinite(problem.prior_std), r, 0.0)


def residuals(problem: Problem, theta):
    """All whitened residuals: the one objective behind both estimates."""
    return jnp.concatenate([wire_residuals(problem, theta), prior_residuals(problem, theta)])


def sag_of(problem: Problem, theta):
    k, ends, ranges, cam, roll, pitch = _unpack(problem, theta)
    return span_summary(problem.model, cam, ends, ranges, k, roll, pitch)["sag_m"]


def log_prob(problem: Problem, theta):
    lp = -0.5 * jnp.sum(residuals(problem, theta) ** 2)
    return jnp.where((theta[_K] >= 0) & (theta[_SCALE] > 0), lp, -jnp.inf)


# ----------------------------------------------------------------------------
# Building the problem from a refine fit.


def _autocorr_inflation(res: np.ndarray, max_lag: int = 10) -> float:
    """m / N_eff for a residual sequence (Geyer-style initial positive sum)."""
    r = res - res.mean()
    v = np.dot(r, r)
    if len(r) < 8 or v <= 0:
        return 1.0
    s = 0.0
    for lag in range(1, min(max_lag, len(r) // 4) + 1):
        rho = np.dot(r[:-lag], r[lag:]) / v
        if rho <= 0:
            break
        s += rho
    return 1.0 + 2.0 * s


def bias_basis(t: np.ndarray, weights: np.ndarray, n: int = N_BIAS) -> np.ndarray:
    """(m, n) Legendre P_0..P_{n-1} of 2t - 1, each scaled to unit RMS over
    the real (weight > 0) points; zero rows for padding."""
    from numpy.polynomial import legendre

    real = weights > 0
    x = 2.0 * np.asarray(t, float) - 1.0
    cols = []
    for j in range(n):
        phi = legendre.legval(x, np.eye(n)[j])
        rms = np.sqrt(np.mean(phi[real] ** 2)) if real.any() else 1.0
        cols.append(np.where(real, phi / max(rms, 1e-12), 0.0))
    return np.stack(cols, axis=1)


def wire_bias_px(rec, stations) -> float:
    """The record's systematic wire-localisation error, or the default read
    from the fitted wire (`_record.default_wire_bias_px`: its points' RMS
    scatter about the curve and its line-spread std).

    Two defaults were tried before and not kept. A fixed share of the
    image's longer side (1.5e-4) covered lab scenes 100 % and scenes with no
    other conductor 98.4 %, but scenes 60-150 m away 91.4 % (fresh seed 6,
    `results/coverage_seed6.md`). b = sqrt((0.1 lsf)^2 + (0.5 d)^2), with d
    the RMS beyond noise of the disagreement between the located ridge and
    the gray-level line model (`diagnostics["wire_centre_offset_px"]`),
    chosen on seed 1, covered field scenes 89.7 % on fresh seed 5
    (`results/coverage_seed5_evidence_term.md`): d does not see a curve that
    is partly on a neighbour; the scatter about the curve does."""
    if rec.wire_bias_px is not None:
        return float(rec.wire_bias_px)
    return default_wire_bias_px(stations.residual_rms_px, stations.lsf_std_px)


def problem_bias_px(prior_std: np.ndarray) -> float:
    """The systematic wire term b (px) a problem was built with (its N_BIAS
    Legendre coefficients each have std b / sqrt(N_BIAS))."""
    return float(np.sqrt(N_BIAS) * np.asarray(prior_std)[_BIAS][0])


def build_problem(fit, rec, camera: Camera) -> tuple[Problem, np.ndarray]:
    t, wire, normals, weights = wire_points(fit.stations)
    mean = np.zeros(N_THETA)
    std = np.zeros(N_THETA)
    mean[_K], std[_K] = fit.k, np.inf
    mean[_ENDS], std[_ENDS] = np.asarray(rec.ends_px).ravel(), rec.click_sigma_px
    mean[_RANGES], std[_RANGES] = rec.ranges_m, rec.range_sigma_m
    mean[_SCALE], std[_SCALE] = 1.0, rec.range_scale_sigma
    mean[_CAM] = np.asarray(camera.params())
    std[_CAM] = 0.0 if rec.camera_std is None else rec.camera_std
    mean[_ROLL], mean[_PITCH] = rec.roll_deg, rec.pitch_deg
    std[_ROLL], std[_PITCH] = rec.level_sigma_deg
    std[_BIAS] = wire_bias_px(rec, fit.stations) / np.sqrt(N_BIAS)
    problem = Problem(
        model=fit.model,
        camera=camera,
        prior_mean=_aot.to_device(mean),
        prior_std=_aot.to_device(std),
        t_wire=_aot.to_device(t),
        wire_px=_aot.to_device(wire),
        normals=_aot.to_device(normals),
        weights=_aot.to_device(weights),
        bias_basis=_aot.to_device(bias_basis(t, weights)),
        wire_sigma_px=_aot.to_device(1.0),
    )
    theta0 = mean.copy()
    theta0[_ENDS] = np.asarray(fit.ends_px).ravel()
    return problem, theta0


# ----------------------------------------------------------------------------
# Optimum and linear budget.


@_aot.jit(static_argnames=("n_free",))
def _solve(problem: Problem, theta0, free_idx, n_free: int):
    import optimistix as optx  # only when traced (see _refine.result_code)

    def fn(z, _):
        theta = theta0.at[free_idx].set(z)
        return residuals(problem, theta)

    solver = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10)
    sol = optx.least_squares(fn, solver, theta0[free_idx], max_steps=100, throw=False)
    return theta0.at[free_idx].set(sol.value), result_code(sol.result)


@_aot.jit(static_argnames=("n_free",))
def _jacobians(problem: Problem, theta, free_idx, n_free: int):
    def r_of(z):
        return residuals(problem, theta.at[free_idx].set(z))

    def s_of(z):
        return sag_of(problem, theta.at[free_idx].set(z))

    z = theta[free_idx]
    return jax.jacfwd(r_of)(z), jax.grad(s_of)(z), r_of(z), s_of(z)


@_aot.jit
def _sag_batch(problem: Problem, thetas):
    return jax.vmap(lambda th: sag_of(problem, th))(thetas)


@dataclass(frozen=True)
class Linear:
    sag_m: float
    std_m: float
    interval_95_m: tuple[float, float]
    budget: list[dict]
    theta: np.ndarray
    free_idx: np.ndarray
    cov: np.ndarray  # over free parameters
    wire_sigma_px: float
    wire_inflation: float
    n_wire: int
    linearity_deviation: float  # worst |nonlinear - linear| at +-2u, in units of u
    valid: bool
    problem: Problem


def budget_rows(
    contrib, m_pad: int, free_idx, prior_mean, prior_std, wire, bias_std_px: float, key: str
) -> list[dict]:
    """Budget rows of one output from `contrib`, its change per +1 u of each
    whitened residual (the m_pad wire residuals, then one per parameter
    prior): a row per free measured input (`sensitivity` = contribution over
    its std), the wire row (`wire` = (points, sigma px)) and, where
    `bias_std_px` > 0, the systematic wire row. Contributions under `key`;
    unsorted."""
    prior_rows = contrib[m_pad:]
    bias_idx = set(range(N_THETA)[_BIAS])
    rows = []
    for i in free_idx:
        if i == _K or not np.isfinite(prior_std[i]) or i in bias_idx:
            continue
        c = float(prior_rows[i])
        rows.append(
            {
                "input": NAMES[i],
                "estimate": float(prior_mean[i]),
                "std": float(prior_std[i]),
                # r = (theta - x)/u, so d theta*/dx = C J^T e_i / u and
                # d f/dx = (g C J^T)_i / u: the contribution over u.
                "sensitivity": c / float(prior_std[i]),
                key: abs(c),
            }
        )
    n_wire, sigma_wire = wire
    rows.append(
        {
            "input": WIRE_ROW,
            "estimate": n_wire,
            "std": sigma_wire,
            "sensitivity": None,
            key: float(np.sqrt(np.sum(contrib[:m_pad] ** 2))),
        }
    )
    if bias_std_px > 0:
        rows.append(
            {
                "input": WIRE_BIAS_ROW,
                "estimate": 0.0,
                "std": bias_std_px,
                "sensitivity": None,
                key: float(np.sqrt(np.sum(prior_rows[_BIAS] ** 2))),
            }
        )
    return rows


def joint_optimum(fit, rec, camera: Camera):
    """The measurement model's optimum for `fit`'s wire points (anything with
    `k`, `ends_px`, `stations` and `model`: a fit or one conductor
    hypothesis), every stated input free within its prior: (problem with
    its wire scale, theta, free indices, inflation of the wire scale).
    1. optimum with a unit wire scale, 2. wire scale from its residuals
    (dof-corrected, autocorrelation-inflated), 3. optimum again."""
    problem, theta0 = build_problem(fit, rec, camera)
    free_idx = np.flatnonzero(np.asarray(problem.prior_std) > 0)
    fi = _aot.to_device(free_idx)
    real = np.asarray(problem.weights) > 0
    m = int(real.sum())
    theta, _ = _solve(problem, _aot.to_device(theta0), fi, len(free_idx))
    r_w = np.asarray(_wire_residuals_jit(problem, theta))[real]
    n_eff_params = 5  # k and the 4 end coordinates are what the wire points pin down
    s2 = float(np.sum(r_w**2) / max(m - n_eff_params, 1))
    inflation = _autocorr_inflation(r_w)
    sigma_wire = float(np.sqrt(max(s2, 1e-8) * inflation))
    problem = eqx.tree_at(lambda p: p.wire_sigma_px, problem, jnp.asarray(sigma_wire))
    theta, _ = _solve(problem, theta, fi, len(free_idx))
    return problem, theta, free_idx, inflation


def linear_budget(fit, rec, camera: Camera) -> Linear:
    problem, theta, free_idx, inflation = joint_optimum(fit, rec, camera)
    std = np.asarray(problem.prior_std)
    fi = _aot.to_device(free_idx)
    m_pad = int(problem.wire_px.shape[0])
    m = int(np.sum(np.asarray(problem.weights) > 0))
    sigma_wire = float(problem.wire_sigma_px)
    J, g, r, sag = _jacobians(problem, theta, fi, len(free_idx))
    J, g = np.asarray(J), np.asarray(g)
    C = np.linalg.pinv(J.T @ J)
    A = C @ J.T  # d theta* / d (whitened residual)
    contrib = g @ A  # per residual row (sign: change of sag per +1 u of that input)
    u = float(np.sqrt(max(g @ C @ g, 0.0)))
    sag = float(sag)
    rows = budget_rows(
        contrib,
        m_pad,
        free_idx,
        np.asarray(problem.prior_mean),
        std,
        (m, sigma_wire),
        problem_bias_px(std),
        "contribution_m",
    )
    rows.sort(key=lambda r: -r["contribution_m"])
    # Linearity check along the direction that moves the sag most.
    theta_np = np.asarray(theta)
    if u > 0:
        step = C @ g / u  # 1-sigma move of the free parameters along the sag gradient
        probes = []
        for s in (-2.0, 2.0):
            th = theta_np.copy()
            th[free_idx] += s * step
            probes.append(th)
        vals = np.asarray(_sag_batch(problem, _aot.to_device(np.stack(probes))))
        dev = max(abs(vals[0] - (sag - 2 * u)), abs(vals[1] - (sag + 2 * u))) / u
    else:
        dev = 0.0
    return Linear(
        sag_m=sag,
        std_m=u,
        interval_95_m=(sag - 2 * u, sag + 2 * u),
        budget=rows,
        theta=theta_np,
        free_idx=free_idx,
        cov=C,
        wire_sigma_px=sigma_wire,
        wire_inflation=inflation,
        n_wire=m,
        linearity_deviation=float(dev),
        valid=bool(dev <= LINEARITY_TOL and m >= 10),
        problem=problem,
    )


# ----------------------------------------------------------------------------
# MCMC.


@_aot.jit
def _lp_batch(problem: Problem, theta_full, free_idx, z):
    th = jax.vmap(lambda zz: theta_full.at[free_idx].set(zz))(z)
    return jax.vmap(lambda t: log_prob(problem, t))(th)


@_aot.jit
def _sag_free_batch(problem: Problem, theta_full, free_idx, z):
    return jax.vmap(lambda zz: sag_of(problem, theta_full.at[free_idx].set(zz)))(z)


INDEPENDENCE_SHARE = 0.5
PROPOSAL_DOF = 5.0  # Student-t degrees of freedom of the independence proposal
PROPOSAL_SCALE = 1.2  # proposal spread / Laplace spread: a little wider than the guess


def cov_sqrt(cov: np.ndarray) -> np.ndarray:
    """A square root L (L L^T = cov) that also exists for a covariance that
    is singular or slightly indefinite from round-off (pinv of J^T J). The
    parameters' scales differ by many orders (k ~ 1e-3, fx ~ 1e3 px), so the
    root is taken of the correlation matrix, whose eigenvalues are clipped
    at 1e-12, and scaled back by the standard deviations."""
    cov = 0.5 * (cov + cov.T)
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    w, V = np.linalg.eigh(cov / np.outer(d, d))
    return d[:, None] * (V * np.sqrt(np.clip(w, 1e-12, None)))


def independence_move(mode, cov, dof: float = PROPOSAL_DOF, scale: float = PROPOSAL_SCALE):
    """emcee move: independence Metropolis-Hastings with a multivariate
    Student-t proposal q centred on `mode` with shape scale^2 * cov. The
    move's log factor is ln q(x) - ln q(x') (emcee adds it to the log
    posterior difference), which makes the kernel exact for any q that
    covers the posterior."""
    import emcee

    mode = np.asarray(mode, float)
    ndim = len(mode)
    L = scale * cov_sqrt(cov)

    def log_q(x):  # up to a constant
        y = np.linalg.solve(L, (x - mode).T)  # (ndim, K)
        return -0.5 * (dof + ndim) * np.log1p(np.sum(y * y, axis=0) / dof)

    def propose(coords, random):
        K = coords.shape[0]
        z = random.standard_normal((K, ndim))
        w = np.sqrt(dof / random.chisquare(dof, K))
        new = mode + (z * w[:, None]) @ L.T
        return new, log_q(coords) - log_q(new)

    return emcee.moves.MHMove(propose, ndim=ndim)


# Monte Carlo standard error of the interval ends, by batch means: the chain
# (after burn-in) is cut into MC_BATCHES consecutive blocks of all walkers,
# each block's 2.5 % and 97.5 % quantiles are taken, and their scatter over
# sqrt(MC_BATCHES) is the standard error (valid while a block is many
# autocorrelation times long; the chain-length check below ensures that).
MC_BATCHES = 20
COMPARE_SE_U = 0.02  # MC error of the interval ends, in u, when linear and MCMC are compared
COMPARE_TOL_U = 0.10  # GUM S1 section 8: linear adequate if both ends agree to 0.1 u


def interval_se(sags: np.ndarray, n_batches: int = MC_BATCHES) -> tuple[float, float]:
    """Batch-means MC standard errors of the 2.5 % and 97.5 % quantiles of a
    chain of sags shaped (steps, walkers)."""
    blocks = np.array_split(np.asarray(sags), n_batches, axis=0)
    q = np.array([np.quantile(b, [0.025, 0.975]) for b in blocks])  # (n_batches, 2)
    se = np.std(q, axis=0, ddof=1) / np.sqrt(n_batches)
    return float(se[0]), float(se[1])


def run_mcmc(
    lin: Linear,
    *,
    n_walkers=None,
    n_steps=1000,
    burn=200,
    seed=0,
    target_se_u: float | None = None,
    max_steps: int = 16000,
    progress=False,
):
    """emcee posterior of the refit's residual model.

    `target_se_u`: when given, the chain is extended by `n_steps` at a time
    until the MC standard error of both interval ends is at most
    `target_se_u` x u(sag) (linear u), or `max_steps` is reached."""
    import emcee

    problem, free_idx = lin.problem, lin.free_idx
    theta_full = jnp.asarray(lin.theta)
    fi = _aot.to_device(free_idx)
    ndim = len(free_idx)
    n_walkers = n_walkers or max(2 * ndim + 2, 32)

    def lp(z):
        return np.asarray(_lp_batch(problem, theta_full, fi, jnp.asarray(z)))

    rng = np.random.default_rng(seed)
    L = cov_sqrt(lin.cov)
    # Walkers start spread like the Laplace posterior itself: an ensemble started
    # too tight needs many autocorrelation times to inflate (measured: marginal
    # stds ~5 % low after 400 burn-in steps from 0.3 sigma).
    z0 = lin.theta[free_idx] + rng.standard_normal((n_walkers, ndim)) @ L.T
    z0[:, 0] = np.abs(z0[:, 0])  # k >= 0 (the curve parameter leads the free list)
    # Two Metropolis-Hastings kernels, each leaving the posterior invariant:
    # - an independence proposal from a Student-t around the optimum, shaped
    #   by the Laplace covariance: where the posterior is near-Gaussian (the
    #   usual case) most proposals are accepted and the chain decorrelates in
    #   a few steps; the t's heavy tails keep it valid where the posterior has
    #   wider tails than the Laplace guess;
    # - differential-evolution moves, which need no Gaussian guess and carry
    #   the chain where the independence proposal is rejected.
    # No DESnookerMove: in emcee 3.1.6 it does not leave the target invariant
    # (marginal stds come out 5-7 % low; see tests/test_uncertainty.py).
    moves = [
        (independence_move(lin.theta[free_idx], lin.cov), INDEPENDENCE_SHARE),
        (emcee.moves.DEMove(), 1.0 - INDEPENDENCE_SHARE),
    ]
    sampler = emcee.EnsembleSampler(n_walkers, ndim, lp, vectorize=True, moves=moves)
    # emcee draws its moves from its own RandomState; seeding it (not NumPy's
    # global state) makes the run reproducible.
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(z0, n_steps + burn, progress=progress)

    def sag_chain():
        chain = sampler.get_chain(discard=burn, flat=False)  # (steps, walkers, ndim)
        flat = chain.reshape(-1, ndim)
        sags = np.asarray(_sag_free_batch(problem, theta_full, fi, jnp.asarray(flat)))
        return flat, sags.reshape(chain.shape[:2])

    flat, sags = sag_chain()
    se = interval_se(sags)
    total = n_steps
    while target_se_u is not None and max(se) > target_se_u * lin.std_m and total < max_steps:
        step = min(n_steps, max_steps - total)
        sampler.run_mcmc(None, step, progress=progress)
        total += step
        flat, sags = sag_chain()
        se = interval_se(sags)
    tau = sampler.get_autocorr_time(discard=burn, quiet=True, tol=0)
    tau_max = float(np.nanmax(tau))
    acc = float(np.mean(sampler.acceptance_fraction))
    n_eff = float(flat.shape[0] / max(tau_max, 1.0))
    lo, hi = np.quantile(sags, [0.025, 0.975])
    u = lin.std_m if lin.std_m > 0 else float("nan")
    diag = {
        "sampler": "emcee",
        "n_walkers": n_walkers,
        "n_steps": total,
        "burn_in": burn,
        "acceptance_fraction": acc,
        "autocorr_time_max": tau_max,
        "autocorr_time": dict(zip([NAMES[i] for i in free_idx], map(float, tau), strict=True)),
        "effective_samples": n_eff,
        "chain_over_tau": total / max(tau_max, 1e-9),
        "interval_se_m": [se[0], se[1]],
        "interval_se_u": [se[0] / u, se[1] / u],
        "target_se_u": target_se_u,
        "seed": seed,
    }
    ok = (total >= MIN_TAU_MULTIPLE * tau_max) and (0.15 <= acc <= 0.8)
    return {
        "sag_median_m": float(np.median(sags)),
        "sag_std_m": float(np.std(sags, ddof=1)),
        "interval_95_m": (float(lo), float(hi)),
        "diagnostics": diag,
        "valid": bool(ok),
        "samples_sag_m": sags.ravel(),
        "samples": flat,
        "names": [NAMES[i] for i in free_idx],
    }


def compare_linear_mcmc(lin: Linear, mc: dict) -> dict:
    """GUM S1 section 8: the linear interval is adequate where both its ends
    agree with the posterior's to COMPARE_TOL_U x u. The verdict is only
    `conclusive` where the posterior's ends are known to COMPARE_SE_U x u
    (their MC error would otherwise decide it)."""
    (lo_l, hi_l), (lo_m, hi_m) = lin.interval_95_m, mc["interval_95_m"]
    tol = COMPARE_TOL_U * lin.std_m
    se = mc["diagnostics"]["interval_se_m"]
    return {
        "delta_low_m": float(abs(lo_l - lo_m)),
        "delta_high_m": float(abs(hi_l - hi_m)),
        "tolerance_m": float(tol),
        "mc_se_low_m": se[0],
        "mc_se_high_m": se[1],
        "mc_se_max_u": float(max(se) / lin.std_m) if lin.std_m > 0 else float("nan"),
        "linear_adequate": bool(abs(lo_l - lo_m) <= tol and abs(hi_l - hi_m) <= tol),
        "conclusive": bool(max(se) <= COMPARE_SE_U * lin.std_m),
    }


def _confidence(res: R.Measurement) -> str:
    c = res.diagnostics.get("confidence")
    return f"; confidence {c:.2f}" if c is not None else ""


def _ok_message(res: R.Measurement, sag_m: float, how: str, interval_95_m=None) -> str:
    """An ok answer's one line: the sag, its 95 % interval where there is one,
    the curve model, how the sag was found ("refined", "linear", "mcmc"), the
    confidence, and the end zones where there are any."""
    interval = (
        ""
        if interval_95_m is None
        else f", 95 % interval {interval_95_m[0]:.4g}-{interval_95_m[1]:.4g} m"
    )
    return (
        f"sag {sag_m:.4g} m{interval} ({res.model}, {how}{_confidence(res)})"
        f"{R.end_zone_note(res.diagnostics)}"
    )


def add_uncertainty(res: R.Measurement, rec, gray, camera, *, kind, options=None, progress=False):
    """The estimate and, for kind "linear" or "mcmc", its interval.

    The estimate is the same in every mode: the optimum of the one residual
    model (wire points, every stated input, the systematic wire terms), i.e.
    the linear budget's refit. Measured on 640 coverage trials
    (benchmarks/results/coverage_trials_*.jsonl) it is as accurate as the
    image-only fit (median |error| 0.55 % vs 0.56 %) and the interval is
    centred on it (coverage 94.8 % vs 93.0 % when the interval is put around
    the image fit); `diagnostics["refit"]` keeps both. MCMC reports the
    posterior's quantiles as the interval, and its median in `uncertainty`."""
    lin = linear_budget(res.fit, rec, camera)
    image_sag = float(res.diagnostics["candidate_sag_m"])
    diagnostics = res.diagnostics | {
        # The refit itself, for quantities derived from the same parameters
        # (clearance, tension: `sagjax._engineering`) in every mode; not in JSON.
        "_linear": lin,
        "refit": {
            "sag_m": lin.sag_m,
            "image_fit_sag_m": image_sag,
            "shift_m": lin.sag_m - image_sag,
            "shift_u": (lin.sag_m - image_sag) / lin.std_m if lin.std_m > 0 else None,
        },
    }
    sag = lin.sag_m
    if kind == "none":
        return replace(
            res,
            sag_m=sag,
            message=_ok_message(res, sag, "refined"),
            diagnostics=diagnostics,
        )
    unc = {
        "kind": kind,
        "linear": {
            "sag_m": lin.sag_m,
            "std_m": lin.std_m,
            "interval_95_m": list(lin.interval_95_m),
            "coverage_factor": 2.0,
            "valid": lin.valid,
            "linearity_deviation_u": lin.linearity_deviation,
            "wire_sigma_px": lin.wire_sigma_px,
            "wire_autocorr_inflation": lin.wire_inflation,
            "n_wire_points": lin.n_wire,
        },
    }
    status, message = res.status, res.message
    std, interval = lin.std_m, lin.interval_95_m
    if kind == "linear" and not lin.valid:
        status = R.UNCERTAIN
        message = (
            f"the linear uncertainty is not reliable here (sag 2u end-points off by "
            f"{lin.linearity_deviation:.2f} u, {lin.n_wire} wire points); use --uncertainty mcmc"
        )
    if kind == "mcmc":
        mc = run_mcmc(lin, progress=progress, **(options or {}))
        unc["mcmc"] = {
            k: v for k, v in mc.items() if k not in ("samples_sag_m", "samples", "names")
        }
        unc["_sag_samples_m"] = mc["samples_sag_m"]
        unc["_samples"] = mc["samples"]
        unc["_names"] = mc["names"]
        std, interval = mc["sag_std_m"], mc["interval_95_m"]
        unc["linear_vs_mcmc"] = compare_linear_mcmc(lin, mc)
        if not mc["valid"]:
            status = R.UNCERTAIN
            message = (
                "the MCMC chain is too short or mixes badly (chain "
                f"{mc['diagnostics']['chain_over_tau']:.0f} autocorrelation times, acceptance "
                f"{mc['diagnostics']['acceptance_fraction']:.2f}); rerun with more steps"
            )
    if status == R.OK:
        message = _ok_message(res, sag, kind, interval)
    return replace(
        res,
        status=status,
        message=message,
        sag_m=sag if status == R.OK else None,
        sag_std_m=std,
        interval_95_m=(float(interval[0]), float(interval[1])),
        budget=lin.budget,
        uncertainty=unc,
        diagnostics=diagnostics,
    )


# ----------------------------------------------------------------------------
# Further quantities of the same parameters (clearance, tension).


def propagate_linear(lin: Linear, jac_theta: np.ndarray, units) -> tuple[np.ndarray, list]:
    """Linear uncertainty of further quantities f(theta) of the fitted
    parameters, exactly as the sag's (GUM section 5, the same C and J).

    **Arguments:** `lin` from `linear_budget`; `jac_theta` (n_out, N_THETA),
    d f / d theta at `lin.theta`; `units`: one unit tag per output ("m", "n"),
    naming each budget row's `contribution_<unit>`.

    **Returns:** (std (n_out,), budget rows per output), rows as the sag's
    (`input`, `estimate`, `std`, `sensitivity`, `contribution_<unit>`), the
    wire rows included, unsorted.
    """
    problem, free_idx = lin.problem, lin.free_idx
    fi = _aot.to_device(free_idx)
    J, _, _, _ = _jacobians(problem, jnp.asarray(lin.theta), fi, len(free_idx))
    J = np.asarray(J)
    A = lin.cov @ J.T  # d theta* / d (whitened residual), as in linear_budget
    G = np.asarray(jac_theta)[:, free_idx]
    std = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", G, lin.cov, G), 0.0))
    m_pad = int(problem.wire_px.shape[0])
    prior_std = np.asarray(problem.prior_std)
    all_rows = [
        budget_rows(
            g @ A,
            m_pad,
            free_idx,
            np.asarray(problem.prior_mean),
            prior_std,
            (lin.n_wire, lin.wire_sigma_px),
            problem_bias_px(prior_std),
            f"contribution_{unit}",
        )
        for g, unit in zip(G, units, strict=True)
    ]
    return std, all_rows
