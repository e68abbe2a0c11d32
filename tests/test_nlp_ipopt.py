"""The IPOPT formulation of problem P: the same model as the numpy one, lazy C3 rows, and SLSQP agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavjrc import Params, Scenario, evaluate, solve
from uavjrc.core.channel import ElevationAngleChannel, FixedProbabilityChannel
from uavjrc.solvers import nlp_ipopt, optimal
from uavjrc.solvers.nlp import ReducedProblem
from uavjrc.solvers.nlp_ipopt import IpoptNlp, broken_pairs, neighbour_pairs
from uavjrc.solvers.optimal import Optimal, infeasibility_certificate, link_reach_m, random_starts


@pytest.mark.parametrize("channel", [FixedProbabilityChannel(), ElevationAngleChannel()], ids=["fixed", "elevation"])
def test_casadi_model_matches_the_numpy_model(channel):
    """C1, the FBS margin, C3 and sum w eta from casadi equal ReducedProblem's independent numpy formulas."""
    sc = Scenario.random(6, 2)
    pr = ReducedProblem(sc, channel, 1e-7)
    st = random_starts(sc, 1, 5)[0]
    x = pr.encode(st.uavs, st.gamma, st.fbs)
    pairs = np.column_stack(np.triu_indices(6, 1))
    nlp = IpoptNlp(channel, 6, pairs, 10)
    par = nlp.parameters(pr, x)
    g = np.asarray(nlp.solver.get_function("nlp_g")(x, par)).ravel()
    expected = pr.constraints(x)  # C1 (M), C3 (pairs), FBS margin (M)
    m, k = 6, len(pairs)
    np.testing.assert_allclose(g[:m], expected[:m], rtol=1e-6, atol=1e-9)  # C1
    np.testing.assert_allclose(g[m : 2 * m], expected[m + k :], rtol=1e-12, atol=1e-12)  # FBS margin
    np.testing.assert_allclose(g[2 * m :], expected[m : m + k], rtol=1e-12, atol=1e-12)  # C3
    eta = pr._terms(x)[4]  # (1 - gamma*) radar_a / d^4 per UAV, negative where gamma* > 1
    assert float(nlp.total(x, par)) == pytest.approx(float(pr.weights @ eta), rel=1e-9)


def test_neighbour_pairs_are_the_kd_tree_pairs_within_the_radius():
    a = np.array([[0.0, 0, 40], [30, 0, 40], [500, 0, 40]])
    b = np.array([[0.0, 0, 40], [480, 0, 40], [520, 0, 40]])
    assert neighbour_pairs(a, 50.0).tolist() == [[0, 1]]
    assert neighbour_pairs(b, 50.0).tolist() == [[1, 2]]
    assert neighbour_pairs(a, 10.0).shape == (0, 2)


def test_a_far_pair_drawn_together_gets_a_lazy_c3_row():
    """Two targets 400 m apart (no C3 row at the start: 10 d_g away), but R_min pulls one UAV onto the other.

    The FBS sits above target 0; at 1 Mbit/s UAV 1 must come within 24 m of UAV 0 (measured without
    the lazy row). With it, the answer keeps exactly d_g and passes the audit.
    """
    sc = Scenario(np.array([[300.0, 500.0], [700.0, 500.0]])).with_params(rate_min_bps=1e6)
    one = {"seed_methods": "", "starts": 0, "hub_starts": 1, "patience": 0}
    unchecked = solve(sc, "optimal", lazy_rounds=1, **one)  # one solve: no far pair may join
    assert not unchecked.feasible and {v.constraint for v in unchecked.evaluation.violations} == {"C3"}
    lazy = solve(sc, "optimal", **one)
    (polished,) = [c for c in lazy.info["candidates"] if c["polished"]]
    assert polished["lazy_pairs_added"] == 1 and polished["pair_rounds"] == 2
    assert lazy.feasible and evaluate(lazy.deployment, lazy.params).feasible
    gap = float(np.linalg.norm(lazy.uavs[0] - lazy.uavs[1]))
    assert gap == pytest.approx(sc.params.d_g_m, rel=1e-5) and gap >= sc.params.d_g_m


def test_broken_pairs_checks_every_pair():
    sc = Scenario(np.array([[0.0, 0.0], [900.0, 900.0], [10.0, 0.0]]))
    pr = ReducedProblem(sc, FixedProbabilityChannel(), 0.0)
    uavs = np.array([[100.0, 100, 40], [900, 900, 40], [110, 100, 40]])
    x = pr.encode(uavs, None, np.array([500.0, 500, 60]))
    assert broken_pairs(pr, x).tolist() == [[0, 2]]


@pytest.mark.parametrize("seed", [0, 3])
def test_ipopt_matches_slsqp_on_small_layouts(seed):
    sc = Scenario.random(5, seed)
    a = solve(sc, "optimal", nlp_solver="ipopt")
    b = solve(sc, "optimal", nlp_solver="slsqp")
    assert a.feasible and b.feasible
    assert 10 * math.log10(b.objective / a.objective) <= 0.01


def test_far_apart_targets_are_proven_infeasible_without_an_nlp_run():
    """Two targets 3 km apart: R_m (573 m) + r (229 m) each side is 1.6 km, so no FBS serves both."""
    p = Params()
    big = Params(**{**p.model_dump(), "x_max_m": 4000.0, "y_max_m": 4000.0})
    sc = Scenario(np.array([[500.0, 500.0], [3500.0, 500.0]]), big)
    pr = ReducedProblem(sc, FixedProbabilityChannel())
    reach = link_reach_m(pr)
    # At r the least split gamma* = P* / (p_t g g h(r)) is exactly 1.
    h = FixedProbabilityChannel().gain(np.array([[reach, 0.0, 0.0]]), big)[0]
    assert pr.target_power / (pr.comm_a * h) == pytest.approx(1.0, rel=1e-12)
    assert "targets 0 and 1 are 3000 m apart" in infeasibility_certificate(pr)
    r = solve(sc, "optimal")
    assert r.status == "infeasible" and "proven infeasible" in r.message
    assert not any(c["polished"] for c in r.info["candidates"])
    near = Scenario(np.array([[500.0, 500.0], [1900.0, 500.0]]), big)  # 1.4 km: the test cannot tell
    assert infeasibility_certificate(ReducedProblem(near, FixedProbabilityChannel())) is None


def _answer(scenario):
    d = solve(scenario, "optimal").to_dict()
    d.pop("elapsed_s", None)
    return d


def test_a_cached_solver_gives_the_answers_of_a_fresh_one():
    """Solvers are shared across layouts (every number a parameter): the answer must not depend on what ran before."""
    a, b = Scenario.random(3, 1), Scenario.random(3, 2).with_params(p_total_w=20.0)
    nlp_ipopt._CACHE.clear()
    fresh = _answer(b)
    used_by_b = set(nlp_ipopt._CACHE)
    nlp_ipopt._CACHE.clear()
    _answer(a)
    assert used_by_b <= set(nlp_ipopt._CACHE)  # every solver b needs was built (and used) for a
    assert _answer(b) == fresh


@pytest.mark.parametrize(("m", "first", "patience"), [(10, "hub", 6), (11, "random", 3)])
def test_above_ten_uavs_the_random_starts_come_first_with_patience_3(m, first, patience):
    """The measured schedule (docs/optimal.md): up to M = 10 hubs first and patience 6; beyond, random first, 3."""

    def optimum(**options):
        opts = Optimal.Options.parse({"seed_methods": "", **options})
        return Optimal(Scenario.random(m, 0), opts, FixedProbabilityChannel())

    opt = optimum()
    labels = [s.label for s in opt.starts()]
    assert labels[0].startswith(first) and len(labels) == 8 + 2
    opt.setup()
    assert opt.rule.patience == patience
    slsqp = optimum(nlp_solver="slsqp")  # the cross-check keeps the old order and polishes every start
    assert slsqp.starts()[0].label.startswith("hub")
    slsqp.setup()
    assert slsqp.rule.patience == 0


def test_polishing_stops_after_three_starts_that_found_nothing_feasible():
    """p_t = 10 W, N = 10, seed 1: no start leads anywhere feasible (and no certificate proves it).

    With 5 starts, patience 6 alone polishes all 5 (none ever improves on "nothing"); the hopeless
    stop ends after INFEASIBLE_PATIENCE = 3 and keeps the least violating candidate.
    """
    sc = Scenario.random(10, 1).with_params(p_total_w=10.0)
    opts = {"seed_methods": "djrc", "starts": 0, "hub_starts": 4}

    def run(**options):
        return Optimal(sc, Optimal.Options.parse({**opts, **options}), FixedProbabilityChannel()).run()

    quick, patient = run(), run(infeasible_patience=0)
    assert quick.info["infeasibility_certificate"] is None
    assert (quick.feasible, patient.feasible) == (False, False)
    assert quick.info["starts_polished"] == optimal.INFEASIBLE_PATIENCE == 3
    assert patient.info["starts_polished"] == 5
    violations = [c["violation"] for c in quick.info["candidates"]]
    assert quick.info["best_start"] == quick.info["candidates"][int(np.argmin(violations))]["start"]
