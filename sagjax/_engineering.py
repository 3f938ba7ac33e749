"""Beyond the sag: ground clearance and conductor tension, as further derived
quantities of the one fitted parameter vector.

The sag is `sag_of(problem, theta)` of the uncertainty model's parameters
theta (curve k, both ends, both ranges, the range scale, the camera, roll,
pitch; `sagjax._uncertainty`). Clearance and tension are more functions of
the same theta, so their estimates come from the same fit, their linear
intervals from the same covariance and Jacobian, their MCMC intervals from the
same posterior samples, and their budgets name the same inputs. Inputs that
only these quantities use (the camera's height above the ground, a clicked
ground point and its range, the conductor's mass per metre) do not enter the
wire residuals, so their posterior is their prior: they are independent extra
inputs `gamma` with their own budget rows.

Frames (see `sagjax._geometry`): the level frame is the camera frame turned so
that gravity is +Y (roll and pitch from the record); heights are up = -Y_lev,
measured from the camera's optical centre.

- **Clearance**: the lowest point of the fitted curve *inside the span*
  (the vertex, or the lower support when the vertex lies outside an inclined
  span) above the ground. Ground: level ground `camera_height_m` below the
  camera, or the level through a clicked ground point (pixel and laser range)
  for ground that is not level with the camera's foot.
- **Tension**: horizontal tension H = w c with w = m g the weight per metre and
  c = S / k the catenary parameter (S the horizontal span, k the fitted curve
  parameter). At each support T = H cosh(x / c) = H + w y, x the horizontal
  distance from the vertex, y the support's height above it (exact for a
  catenary). With the parabola model c is the parabola's c = S^2 / (8 sag)
  (k = 8 sag / S) and T = H + w y with y = x^2 / (2 c): the parabolic
  approximation of the catenary, said so in the result.

Physics assumed: still air, no ice, uniform weight per length along the span
(README, Limitations); g = 9.80665 m/s^2 (standard gravity).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import _aot
from ._camera import backproject_cam
from ._geometry import height_ratio, level_rotation, span_frame

G_M_PER_S2 = 9.80665  # standard gravity (CGPM 1901), m/s^2

# Mass per metre of common bare overhead conductors, kg/m.
# Source: ASTM B232 concentric-lay-stranded ACSR, 26 aluminium + 7 steel wires,
# with the total weights manufacturers tabulate for these code words (e.g. the
# Southwire and General Cable ACSR data sheets: Partridge 367, Linnet 463,
# Hawk 656, Dove 766, Drake 1094 lb/1000 ft), converted with 1 lb/1000 ft =
# 1.48816e-3 kg/m. The sheets could not be re-read where this table was
# written (no web access), so each value was checked independently against the
# stranding (aluminium 2.703 g/cm^3, steel 7.78 g/cm^3, steel wire 0.778 of the
# aluminium wire's diameter, ~2 % lay increment): all agree to 0.2 %. Only
# conductors checked both ways are listed; for any other conductor give
# `mass_kg_per_m` from its data sheet.
CONDUCTORS: dict[str, dict[str, Any]] = {
    "ACSR Partridge": {"mass_kg_per_m": 0.546, "size": "266.8 kcmil 26/7"},
    "ACSR Linnet": {"mass_kg_per_m": 0.689, "size": "336.4 kcmil 26/7"},
    "ACSR Hawk": {"mass_kg_per_m": 0.976, "size": "477 kcmil 26/7"},
    "ACSR Dove": {"mass_kg_per_m": 1.140, "size": "556.5 kcmil 26/7"},
    "ACSR Drake": {"mass_kg_per_m": 1.628, "size": "795 kcmil 26/7"},
}
CONDUCTOR_SOURCE = (
    "ASTM B232 ACSR, manufacturer tables (e.g. Southwire ACSR data sheet), lb/1000 ft -> kg/m"
)

TENSION_MODEL_TEXT = {
    "catenary": "catenary: H = m g c from the fitted catenary parameter c; "
    "T = H cosh(x/c) = H + m g y at each support",
    "parabola": "parabola (approximation): c = S^2/(8 sag), H = m g S^2/(8 sag); "
    "T = H + m g y with y = x^2/(2c) at each support",
}


def conductor_by_name(name: str) -> tuple[str, float] | None:
    """(table name, mass kg/m) for 'ACSR Drake', 'drake', ...; None if unknown."""
    key = " ".join(str(name).lower().replace("acsr", " ").split())
    for full, row in CONDUCTORS.items():
        if key == full.lower().replace("acsr", "").strip():
            return full, float(row["mass_kg_per_m"])
    return None


# ----------------------------------------------------------------------------
# Ground and conductor inputs (validated by `sagjax._record`).


@dataclass(frozen=True)
class Ground:
    """Where the ground is. `kind` "camera_height": level ground `camera_height_m`
    below the camera's optical centre; "point": the level through a clicked
    ground point `point_px` (OpenCV px) at laser range `range_m`."""

    kind: str
    camera_height_m: float = 0.0
    camera_height_sigma_m: float = 0.0
    point_px: tuple[float, float] = (0.0, 0.0)
    range_m: float = 0.0
    range_sigma_m: float = 0.0

    def describe(self) -> str:
        if self.kind == "camera_height":
            return (
                f"level ground {self.camera_height_m:.3g} m (+- {self.camera_height_sigma_m:.2g} m)"
                " below the camera"
            )
        x, y = self.point_px
        return f"the level of the ground point at ({x:.1f}, {y:.1f}) px, range {self.range_m:.3g} m"


@dataclass(frozen=True)
class ConductorType:
    """The conductor's weight: `mass_kg_per_m` (and its standard uncertainty),
    `name` when taken from `CONDUCTORS`."""

    mass_kg_per_m: float
    mass_sigma_kg_per_m: float = 0.0
    name: str | None = None


# Extra inputs gamma, in this order (none of them enters the wire residuals).
GAMMA_NAMES = (
    "camera height (m)",
    "ground point x (px)",
    "ground point y (px)",
    "ground point range (m)",
    "conductor mass (kg/m)",
)
# Derived quantities, in this order.
OUTPUTS = (
    "clearance_m",
    "clearance_at_m",
    "horizontal_tension_n",
    "support_tension_1_n",
    "support_tension_2_n",
)


def gamma_of(ground: Ground | None, cond: ConductorType | None, click_sigma_px: float):
    """(mean (5,), std (5,)) of the extra inputs; unused ones fixed (std 0)."""
    mean = np.zeros(5)
    std = np.zeros(5)
    if ground is not None and ground.kind == "camera_height":
        mean[0], std[0] = ground.camera_height_m, ground.camera_height_sigma_m
    elif ground is not None:
        mean[1:3], std[1:3] = ground.point_px, click_sigma_px
        mean[3], std[3] = ground.range_m, ground.range_sigma_m
    if cond is not None:
        mean[4], std[4] = cond.mass_kg_per_m, cond.mass_sigma_kg_per_m
    return mean, std


# ----------------------------------------------------------------------------
# The derived quantities: pure JAX functions of one curve.


def vertex_t(model: str, q, k):
    """Span fraction of the vertex (lowest point of the whole curve; may lie
    outside [0, 1] on an inclined span). q = dh / S, k the curve parameter."""
    ks = jnp.maximum(k, 1e-8)
    if model == "parabola":
        return 0.5 - q / ks  # z = q t - (k/2) t (1 - t): z'(t0) = 0
    # z = (1/k)[cosh(k(t - t0)) - cosh(k t0)] with t0 = 1/2 - beta/k (_geometry.height_ratio)
    beta = jnp.arcsinh(q * ks / (2.0 * jnp.sinh(0.5 * ks)))
    return 0.5 - beta / ks


def span_quantities(
    model: str, camera, ends_px, ranges_m, k, roll_deg, pitch_deg, gamma, scale, use_point: bool
):
    """OUTPUTS (5,) of one curve and ground, plus the lowest point (camera frame, m).

    `gamma` = extra inputs (GAMMA_NAMES order), `scale` the range scale (it
    also multiplies the ground point's range: one rangefinder). `use_point`
    (static): ground from the clicked point, else from the camera height.
    """
    R = level_rotation(jnp.asarray(roll_deg), jnp.asarray(pitch_deg))
    P_lev = backproject_cam(camera, ends_px, ranges_m) @ R.T
    _, S, dh = span_frame(P_lev)
    q = dh / S
    t0 = vertex_t(model, q, k)
    t_low = jnp.clip(t0, 0.0, 1.0)
    up1 = -P_lev[0, 1]  # height of end 1 above the camera (Y_lev points down)
    low_up = up1 + S * height_ratio(model, t_low[None], q, k)[0]
    if use_point:
        G_lev = backproject_cam(camera, gamma[1:3], gamma[3] * scale) @ R.T
        clearance = low_up + G_lev[1]  # ground height above the camera is -G_lev[1]
    else:
        clearance = low_up + gamma[0]
    c = S / jnp.maximum(k, 1e-12)
    w = gamma[4] * G_M_PER_S2  # weight per metre, N/m
    H = w * c
    x_ends = S * (jnp.array([0.0, 1.0]) - t0)  # horizontal distance of each support from the vertex
    if model == "catenary":
        T = H * jnp.cosh(x_ends / c)
    else:
        T = H + w * x_ends**2 / (2.0 * c)
    low_lev = P_lev[0] + t_low * (P_lev[1] - P_lev[0]).at[1].set(0.0)
    low_lev = low_lev.at[1].set(-low_up)
    out = jnp.stack([clearance, t_low * S, H, T[0], T[1]])
    return out, low_lev @ R  # R is a rotation: P_cam = R^T P_lev


def quantities_of(problem, theta, gamma, use_point: bool):
    """OUTPUTS (5,) at the uncertainty model's full parameter vector theta."""
    from . import _uncertainty as U

    k, ends, ranges, cam, roll, pitch = U._unpack(problem, theta)
    out, _ = span_quantities(
        problem.model, cam, ends, ranges, k, roll, pitch, gamma, theta[U._SCALE], use_point
    )
    return out


@_aot.jit(static_argnames=("use_point",))
def _quantities_and_point(problem, theta, gamma, use_point: bool):
    from . import _uncertainty as U

    k, ends, ranges, cam, roll, pitch = U._unpack(problem, theta)
    out, low_cam = span_quantities(
        problem.model, cam, ends, ranges, k, roll, pitch, gamma, theta[U._SCALE], use_point
    )
    from ._camera import project_cam

    return out, project_cam(cam, low_cam[None])[0]


@_aot.jit(static_argnames=("use_point",))
def _jac(problem, theta, gamma, use_point: bool):
    """d OUTPUTS / d theta (5, N_THETA) and d OUTPUTS / d gamma (5, 5)."""
    f = partial(quantities_of, problem, use_point=use_point)
    return jax.jacfwd(lambda th: f(th, gamma))(theta), jax.jacfwd(lambda g: f(theta, g))(gamma)


@_aot.jit(static_argnames=("use_point",))
def _quantities_batch(problem, thetas, gammas, use_point: bool):
    return jax.vmap(lambda th, g: quantities_of(problem, th, g, use_point))(thetas, gammas)


# ----------------------------------------------------------------------------
# Estimates, intervals and budgets.


def _row(name, estimate, std, contribution, unit):
    return {
        "input": name,
        "estimate": float(estimate),
        "std": float(std),
        "sensitivity": float(contribution / std) if std > 0 else None,
        f"contribution_{unit}": abs(float(contribution)),
    }


def _extra_rows(grad_gamma, gamma_mean, gamma_std, unit) -> list[dict]:
    return [
        _row(GAMMA_NAMES[i], gamma_mean[i], gamma_std[i], grad_gamma[i] * gamma_std[i], unit)
        for i in range(len(GAMMA_NAMES))
        if gamma_std[i] > 0 and grad_gamma[i] != 0
    ]


def engineering(res, rec, camera) -> dict[str, Any]:
    """The flat engineering keys of `Measurement.engineering` for a refine
    result `res` (its fit, and its linear budget / posterior when computed).

    Values are None unless `res.status == "ok"` (as for `sag_m`) or the record
    asks for nothing (no `ground`, no `conductor`).
    """
    from . import _uncertainty as U
    from ._result import empty_engineering

    out = empty_engineering()
    ground, cond = rec.ground, rec.conductor_type
    if (ground is None and cond is None) or res.fit is None or res.method != "refine":
        return out
    if ground is not None:
        out["clearance_ground"] = ground.describe()
    if cond is not None:
        out["conductor_mass_kg_per_m"] = cond.mass_kg_per_m
        out["conductor_type"] = cond.name
        out["tension_model"] = TENSION_MODEL_TEXT[res.model]
    if res.status != "ok":
        return out
    use_point = ground is not None and ground.kind == "point"
    g_mean, g_std = gamma_of(ground, cond, rec.click_sigma_px)
    if cond is None:
        g_mean[4] = 1.0  # tension not asked: any weight keeps the clearance's graph finite
    unc = res.uncertainty or {}
    # One estimate in every mode, as the sag's: the refit's parameters
    # (`_uncertainty.add_uncertainty`); the mode only adds intervals.
    refit = res.diagnostics.get("_linear")
    lin = refit if unc.get("kind") in ("linear", "mcmc") else None
    if refit is not None:
        problem, theta = refit.problem, jnp.asarray(refit.theta)
    else:
        problem, theta0 = U.build_problem(res.fit, rec, camera)
        theta = jnp.asarray(theta0)
    gamma = jnp.asarray(g_mean)
    vals, low_px = _quantities_and_point(problem, theta, gamma, use_point)
    vals = np.asarray(vals)
    std = interval = rows = None
    if lin is not None:
        Jt, Jg = (np.asarray(a) for a in _jac(problem, theta, gamma, use_point))
        std, rows = U.propagate_linear(lin, Jt, ["m", "m", "n", "n", "n"])
        var_g = (Jg * g_std) ** 2
        std = np.sqrt(std**2 + var_g.sum(axis=1))
        interval = np.stack([vals - 2 * std, vals + 2 * std], axis=1)
        rows = [
            r + _extra_rows(Jg[j], g_mean, g_std, "m" if j < 2 else "n") for j, r in enumerate(rows)
        ]
        dev = _linearity(lin, problem, theta, gamma, Jt, Jg, g_std, vals, std, use_point)
        if ground is not None:
            out["clearance_linearity_u"] = float(dev[0])
        if cond is not None:
            out["horizontal_tension_linearity_u"] = float(dev[2])
        if "mcmc" in unc and unc.get("_samples") is not None:
            _, std, interval = _from_posterior(lin, unc, problem, g_mean, g_std, use_point)
    low_px = np.asarray(low_px)

    def pick(j):
        return (
            float(vals[j]),
            None if std is None else float(std[j]),
            None if interval is None else [float(interval[j, 0]), float(interval[j, 1])],
        )

    if ground is not None:
        out["clearance_m"], out["clearance_std_m"], out["clearance_interval_95_m"] = pick(0)
        out["clearance_at_m"], out["clearance_at_std_m"], _ = pick(1)
        out["clearance_at_fraction"] = float(vals[1] / res.diagnostics["span_m"])
        out["clearance_point_px"] = low_px.tolist()
        if rows is not None:
            out["clearance_budget"] = _sorted(rows[0], "m")
    if cond is not None:
        h, h_std, h_int = pick(2)
        out["horizontal_tension_n"], out["horizontal_tension_std_n"] = h, h_std
        out["horizontal_tension_interval_95_n"] = h_int
        ends = [pick(3), pick(4)]
        out["support_tension_n"] = [e[0] for e in ends]
        if std is not None:
            out["support_tension_std_n"] = [e[1] for e in ends]
            out["support_tension_interval_95_n"] = [e[2] for e in ends]
        if rows is not None:
            out["horizontal_tension_budget"] = _sorted(rows[2], "n")
    return out


LINEARITY_TOL = 0.10  # as the sag's (sagjax._uncertainty.LINEARITY_TOL)


def _linearity(lin, problem, theta, gamma, Jt, Jg, g_std, vals, std, use_point) -> np.ndarray:
    """Per output, how far the value 2 u along the direction that moves it most
    departs from the linear prediction, in units of u (the sag's check)."""
    theta = np.asarray(theta)
    probes_t, probes_g = [], []
    for j in range(len(vals)):
        u = max(float(std[j]), 1e-300)
        step_t = lin.cov @ Jt[j, lin.free_idx] / u  # with step_g: moves output j by u
        step_g = g_std**2 * Jg[j] / u
        for sign in (-2.0, 2.0):
            th = theta.copy()
            th[lin.free_idx] += sign * step_t
            probes_t.append(th)
            probes_g.append(np.asarray(gamma) + sign * step_g)
    q = np.asarray(
        _quantities_batch(
            problem, jnp.asarray(np.stack(probes_t)), jnp.asarray(np.stack(probes_g)), use_point
        )
    )
    dev = np.zeros(len(vals))
    for j in range(len(vals)):
        u = float(std[j])
        if u > 0:
            lo, hi = q[2 * j, j], q[2 * j + 1, j]
            dev[j] = max(abs(lo - (vals[j] - 2 * u)), abs(hi - (vals[j] + 2 * u))) / u
    return dev


def linearity_warnings(eng: dict, kind: str) -> tuple[str, ...]:
    """Warnings for linear intervals of clearance / tension that fail the check."""
    if kind != "linear":
        return ()
    out = []
    for key, what in (
        ("clearance_linearity_u", "clearance"),
        ("horizontal_tension_linearity_u", "horizontal tension"),
    ):
        dev = eng.get(key)
        if dev is not None and dev > LINEARITY_TOL:
            out.append(
                f"the linear 95 % interval of the {what} is not reliable here (its 2u end-points "
                f"are off by {dev:.2f} u, more than {LINEARITY_TOL:g} u); use --uncertainty mcmc"
            )
    return tuple(out)


def _sorted(rows, unit):
    return sorted(rows, key=lambda r: -r[f"contribution_{unit}"])


def _from_posterior(lin, unc, problem, g_mean, g_std, use_point):
    """Median, std and 2.5-97.5 % quantiles of the outputs over the posterior
    samples (the extra inputs drawn from their priors, seeded)."""
    z = np.asarray(unc["_samples"])
    thetas = np.repeat(np.asarray(lin.theta)[None], len(z), axis=0)
    thetas[:, lin.free_idx] = z
    seed = int((unc.get("mcmc") or {}).get("diagnostics", {}).get("seed", 0))
    rng = np.random.default_rng([seed, 13])
    gammas = g_mean + rng.standard_normal((len(z), len(g_mean))) * g_std
    q = np.asarray(_quantities_batch(problem, jnp.asarray(thetas), jnp.asarray(gammas), use_point))
    lo, med, hi = np.quantile(q, [0.025, 0.5, 0.975], axis=0)
    return med, q.std(axis=0, ddof=1), np.stack([lo, hi], axis=1)


__all__ = ["CONDUCTORS", "ConductorType", "Ground", "conductor_by_name", "engineering"]
