"""The centralised optimum: exact derivatives, a closed-form case, the gamma reduction, and the yardstick property."""

from __future__ import annotations

import math

import numpy as np
import pytest

from test_audit import independent_verdict
from uavjrc import InputError, Scenario, solve
from uavjrc.core import model
from uavjrc.core.channel import ElevationAngleChannel, FixedProbabilityChannel
from uavjrc.solvers.nlp import FullProblem, ReducedProblem
from uavjrc.solvers.optimal import Optimal, random_starts

FAST = {"starts": 1, "hub_starts": 3}


def _central_diff(f, x, h=1e-6):
    return np.array([(np.atleast_1d(f(x + h * e)) - np.atleast_1d(f(x - h * e))) / (2 * h) for e in np.eye(len(x))]).T


@pytest.mark.parametrize("problem_cls", [FullProblem, ReducedProblem])
@pytest.mark.parametrize("channel", [FixedProbabilityChannel(), ElevationAngleChannel()], ids=["fixed", "elevation"])
def test_gradients_and_jacobians_are_exact(problem_cls, channel):
    sc = Scenario.random(5, 1)
    pr = problem_cls(sc, channel, 1e-7)
    st = random_starts(sc, 1, 3)[0]
    x = pr.encode(st.uavs, st.gamma, st.fbs)
    grad = _central_diff(pr.objective, x)[0]
    np.testing.assert_allclose(pr.objective_grad(x), grad, rtol=1e-5, atol=1e-7 * np.abs(grad).max())
    jac = _central_diff(pr.constraints, x)
    assert jac.shape == (pr.n_con, pr.n)
    np.testing.assert_allclose(pr.jacobian(x), jac, rtol=1e-5, atol=1e-7 * np.abs(jac).max())


def test_reduced_gamma_gives_every_uav_exactly_r_min():
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    targets = np.column_stack([500 + 120 * np.cos(angles), 500 + 120 * np.sin(angles)])
    sc = Scenario(targets)
    pr = ReducedProblem(sc, FixedProbabilityChannel(), 0.0)
    uavs = np.column_stack([targets, np.linspace(40.0, 60.0, 6)])
    uavs, gamma, fbs = pr.decode(pr.encode(uavs, None, np.array([520.0, 480.0, 75.0])))
    assert np.all((gamma > 0.05) & (gamma < 1))
    rate = model.rates(uavs, gamma, fbs, sc.params)
    np.testing.assert_allclose(rate, sc.params.rate_min_bps, rtol=1e-9)
    # Any smaller gamma for one UAV breaks its C2: gamma* is the least split.
    lower = gamma.copy()
    lower[2] *= 1 - 1e-6
    assert model.rates(uavs, lower, fbs, sc.params)[2] < sc.params.rate_min_bps


@pytest.mark.parametrize("formulation", ["reduced", "full"])
def test_single_uav_matches_the_closed_form_optimum(formulation):
    """One UAV: straight above its target at d_g, FBS d_h above it, least gamma for R_min."""
    sc = Scenario(np.array([[500.0, 400.0]]))
    p = sc.params
    r = solve(sc, "optimal", formulation=formulation, **FAST)
    h = 1.0 / (p.k0 * FixedProbabilityChannel.attenuation(p) * p.d_h_m**2)
    gamma = p.sinr_min * p.comm_noise_w / (p.p_total_w * p.gain_uav_tx * p.gain_fbs_rx * h)
    eta = (1 - gamma) * p.p_total_w * float(model.radar_constant(1.0, p)) / p.d_g_m**4
    assert r.status == "converged" and r.feasible
    assert r.objective == pytest.approx(eta, rel=1e-5)
    np.testing.assert_allclose(r.uavs[0], [500.0, 400.0, p.d_g_m], atol=1e-2)
    np.testing.assert_allclose(r.fbs, [500.0, 400.0, p.d_g_m + p.d_h_m], atol=1e-2)


def test_full_and_reduced_formulations_agree():
    sc = Scenario.random(3, 4)
    a = solve(sc, "optimal", formulation="reduced", **FAST)
    b = solve(sc, "optimal", formulation="full", **FAST)
    assert a.feasible and b.feasible
    assert 10 * math.log10(a.objective / b.objective) == pytest.approx(0.0, abs=1e-3)
    assert a.info["formulation"] == "ReducedProblem" and b.info["formulation"] == "FullProblem"


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_optimum_passes_the_audit_and_beats_every_feasible_method(seed):
    sc = Scenario.random(4, seed)
    opt = solve(sc, "optimal", **FAST)
    ev = opt.evaluation
    assert opt.feasible and independent_verdict(opt), "these layouts are feasible"
    assert opt.status == "converged"
    assert np.all(opt.uavs[:, 2] >= sc.params.d_g_m - 1e-9)  # the H >= d_g decision
    # At the optimum every UAV sits on R_min (the power-control reduction), within the margin.
    ratio = ev.rate_bps / sc.params.rate_min_bps - 1
    assert np.all((ratio >= -1e-9) & (ratio <= 1e-5))
    for method in ("djrc", "froc", "orfc"):
        other = solve(sc, method)
        if other.feasible:
            assert opt.objective >= other.objective * (1 - 1e-12), method


@pytest.mark.parametrize(("solver", "status_key"), [("slsqp", "slsqp_message"), ("ipopt", "ipopt_status")])
def test_every_start_reports_the_nlp_status(solver, status_key):
    r = solve(Scenario.random(3, 0), "optimal", nlp_solver=solver, patience=0, **FAST)
    polished = [c for c in r.info["candidates"] if c["polished"]]
    assert len(polished) >= 3 + FAST["starts"] + FAST["hub_starts"]
    assert all(status_key in c and "nit" in c for c in polished)
    labels = [c["start"] for c in r.info["candidates"]]
    assert {"djrc", "orfc", "froc", "random0", f"djrc+{solver}"} <= set(labels)
    assert sum(label.startswith("hub") and label.endswith(solver) for label in labels) == FAST["hub_starts"]
    assert r.info["best_start"] in labels and r.info["nlp_solver"] == solver


def test_warm_starts_replace_the_seed_runs():
    sc = Scenario.random(3, 0)
    froc = solve(sc, "froc")
    opts = Optimal.Options.parse({"seed_methods": "djrc", "starts": 0, "hub_starts": 0})
    r = Optimal(sc, opts, FixedProbabilityChannel(), warm_starts={"djrc": froc}).run()
    first = r.info["candidates"][0]
    assert first["start"] == "djrc" and first["objective"] == pytest.approx(froc.objective)


def test_infeasible_problem_reports_the_least_violating_answer():
    sc = Scenario.random(3, 1).with_params(rate_min_bps=5e8)  # no power split reaches 500 Mbit/s
    r = solve(sc, "optimal", starts=0, hub_starts=1)
    assert r.status == "infeasible" and not r.feasible
    assert r.info["formulation"] == "FullProblem"  # (M-1) Psi_min >= 1: the reduction does not exist
    assert "no start led to a feasible deployment" in r.message and "C2" in r.message
    best = min(c["violation"] for c in r.info["candidates"])
    assert [c["violation"] for c in r.info["candidates"] if c["start"] == r.info["best_start"]] == [best]


def test_option_validation():
    with pytest.raises(InputError, match="seed_methods"):
        solve(Scenario.random(2, 0), "optimal", seed_methods="djrc,bogus")
    assert Optimal.Options.parse({"seed_methods": "orfc, froc"}).seed_methods == ("orfc", "froc")
    assert Optimal.Options.parse({"seed_methods": ["djrc"]}).seed_methods == ("djrc",)
    assert Optimal.Options.parse({"seed_methods": ""}).seed_methods == ()
    with pytest.raises(InputError, match="formulation"):
        solve(Scenario.random(2, 0), "optimal", formulation="exact")


@pytest.mark.slow
def test_twenty_uavs_are_practical():
    import time

    t0 = time.perf_counter()
    r = solve(Scenario.random(20, 1), "optimal")
    assert time.perf_counter() - t0 < 120.0
    assert r.feasible and independent_verdict(r)


def test_watching_only_nearby_pairs_still_keeps_c3():
    """With all_pairs_max=0 only nearby pairs get C3 rows; the answer must still pass the full audit."""
    sc = Scenario.random(5, 3)
    r = solve(sc, "optimal", nlp_solver="slsqp", all_pairs_max=0, **FAST)
    assert r.feasible and independent_verdict(r)  # every pair passes an audit that shares no code
    polished = [c for c in r.info["candidates"] if c["polished"]]
    assert min(c["pairs_watched"] for c in polished) < 10  # fewer rows than all 10 pairs
    assert max(c["pair_rounds"] for c in polished) >= 2  # an answer brought a new pair near: re-run
    full = solve(sc, "optimal", nlp_solver="slsqp", **FAST)
    assert all(c["pairs_watched"] == 10 for c in full.info["candidates"] if c["polished"])
    assert 10 * math.log10(full.objective / r.objective) == pytest.approx(0.0, abs=0.05)
