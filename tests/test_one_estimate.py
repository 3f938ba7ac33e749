"""One record, one estimate: `uncertainty` adds an interval, never a different sag.

Twelve varied records (field and lab backgrounds, sky, neighbours, a bright
wire, oblique and inclined views, sagging and taut spans), each with noisy
crew inputs drawn from the uncertainties the record states, are measured
with `uncertainty="none"`, `"linear"` and `"mcmc"`. Status and sag must be
the same to 1e-6 relative. All scenes share one image size, so the JAX
functions compile once for the module.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scenes import decode

from sagjax import measure, synth

BASE = synth.SceneSpec(
    n_trees=1,
    n_buildings=0,
    n_neighbour_phases=0,
    n_crossing_lines=0,
    diameter_m=0.03,
    wire_contrast=70.0,
)
VARIANTS = [
    {},
    {"background": "lab", "n_trees": 0, "poles": False},
    {"background": "sky", "n_trees": 0},
    {"n_neighbour_phases": 2},
    {"polarity": "bright", "background": "sky", "n_trees": 0},
    {"yaw_deg": 80.0, "position_m": (10.0, -45.0, 1.5)},
    {"sag_m": 0.6},
    {"sag_m": 2.2, "psf_sigma_px": 1.6},
    {"pitch_deg": 12.0, "roll_deg": 1.5},
    {"neutral_cable": True, "n_crossing_lines": 1},
    {"noise_std": 5.0, "jpeg_quality": 70},
    {"wire_contrast": 35.0, "n_buildings": 2},
]
MCMC = {"n_steps": 300, "burn": 100, "seed": 2}  # the interval is not what is tested here


def _record(i: int, variant: dict):
    spec = synth.with_image_scale(dataclasses.replace(BASE, **variant), 0.35)
    scene = synth.render(spec, seed=40 + i)
    rng = np.random.default_rng(i)
    rec = dict(scene.record, image="scene.jpg")
    rec["ends_px"] = (np.asarray(rec["ends_px"]) + rng.normal(0, 1.5, (2, 2))).tolist()
    rec["ranges_m"] = (np.asarray(rec["ranges_m"]) + rng.normal(0, 0.05, 2)).tolist()
    rec.update(click_sigma_px=1.5, range_sigma_m=0.05, level_sigma_deg=[0.2, 0.2])
    return rec, decode(scene)


@pytest.fixture(scope="module")
def by_mode():
    out = []
    for i, variant in enumerate(VARIANTS):
        rec, gray = _record(i, variant)
        out.append(
            {
                kind: measure(rec, image=gray, uncertainty=kind, mcmc_options=MCMC)
                for kind in ("none", "linear", "mcmc")
            }
        )
    return out


def test_twelve_records_one_status_one_sag_in_every_mode(by_mode):
    assert len(by_mode) >= 12
    n_ok = 0
    for i, ms in enumerate(by_mode):
        statuses = {k: m.status for k, m in ms.items()}
        # "uncertainty_unreliable" is about an interval only the other modes compute.
        assert len(set(statuses.values()) - {"uncertainty_unreliable"}) == 1, (i, statuses)
        if ms["none"].status != "ok":
            assert all(m.sag_m is None for m in ms.values()), i
            continue
        n_ok += 1
        sag = ms["none"].sag_m
        for kind in ("linear", "mcmc"):
            if ms[kind].status == "ok":
                assert ms[kind].sag_m == pytest.approx(sag, rel=1e-6), (i, kind)
    # A test that measured nothing would prove nothing: most of these are clear.
    assert n_ok >= 8


def test_the_estimate_is_the_refit_and_both_sags_are_kept(by_mode):
    for ms in by_mode:
        m = ms["none"]
        if m.status != "ok":
            continue
        refit = m.diagnostics["refit"]
        assert refit["sag_m"] == m.sag_m
        assert refit["image_fit_sag_m"] == m.diagnostics["candidate_sag_m"]
        # the refit moves the estimate by a fraction of its own uncertainty, not more
        assert abs(refit["shift_u"]) < 2.0
        lin = ms["linear"]
        if lin.status == "ok":
            lo, hi = lin.interval_95_m
            assert lo < m.sag_m < hi
            assert lin.uncertainty["linear"]["sag_m"] == pytest.approx(m.sag_m, rel=1e-12)


def test_mcmc_interval_ends_carry_their_monte_carlo_error(by_mode):
    for ms in by_mode:
        m = ms["mcmc"]
        if m.uncertainty is None:
            continue
        mc = m.uncertainty["mcmc"]
        se = mc["diagnostics"]["interval_se_m"]
        assert all(np.isfinite(se)) and all(s > 0 for s in se)
        lvm = m.uncertainty["linear_vs_mcmc"]
        assert lvm["mc_se_max_u"] == pytest.approx(max(se) / m.uncertainty["linear"]["std_m"])
        # 300 steps cannot pin the ends to 0.02 u: the comparison says so
        assert lvm["conclusive"] == (lvm["mc_se_max_u"] <= 0.02)
