"""DJRC+ (docs/djrc_plus.md): the UAV's own problem, row-wise decisions, honesty, the FBS objectives."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from test_audit import independent_verdict
from uavjrc import Params, Scenario, solve
from uavjrc.cli import main
from uavjrc.core.channel import FixedProbabilityChannel
from uavjrc.solvers.djrc_plus import DjrcPlus
from uavjrc.solvers.djrc_plus_options import DjrcPlusOptions
from uavjrc.solvers.djrc_plus_response import (
    ProximitySensor,
    _on_height,
    best_position,
    best_response,
)
from uavjrc.solvers.djrc_plus_start import PredictedSensing, enclosing_centre
from uavjrc.solvers.djrc_swarm import Broadcast, UavState
from uavjrc.solvers.fbs_objectives import OBJECTIVES, FbsView, LeastPower, MaxMinRate, Sensing, common_power_w

CHANNEL = FixedProbabilityChannel()
P = Params()


def bisect_on_height(a, x_fbs, z_fbs, height, steps=60):
    """The maximiser of :func:`_on_height` by bisection on the sign of the derivative (an independent computation)."""
    e2 = (z_fbs - height) ** 2
    c2 = height**2
    lo, hi = np.zeros_like(a), x_fbs.copy()
    for _ in range(steps):  # bisection steps, every UAV at once
        mid = 0.5 * (lo + hi)
        up = a * (x_fbs - mid) * (mid * mid + c2) - 2.0 * mid * (1.0 - a * ((x_fbs - mid) ** 2 + e2)) > 0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    return 0.5 * (lo + hi)


def test_closed_form_position_matches_bisection():
    # The middle root of the cubic against a bisection of the derivative's sign (an independent computation).
    rng = np.random.default_rng(7)
    n = 5000
    x_fbs = rng.uniform(1.0, 1000.0, n)
    z_fbs, height = np.full(n, 50.0), np.full(n, 40.0)
    a = rng.uniform(0.0, 1.0, n) / (x_fbs**2 + 100.0)  # gamma < 1 below the FBS
    np.testing.assert_allclose(
        _on_height(a, x_fbs, z_fbs, height), bisect_on_height(a, x_fbs, z_fbs, height), atol=1e-6
    )


def test_best_position_beats_every_point_of_a_grid():
    # A brute-force grid over the whole plane at height d_g never beats the closed form.
    target, fbs = np.array([[100.0, 200.0]]), np.array([520.0, 430.0, 50.0])
    state = UavState(np.array([[100.0, 200.0, 40.0]]), np.zeros(1), target, np.ones(1), np.array([0]))
    a = np.array([0.3 / 400.0**2])

    def score(q: np.ndarray) -> np.ndarray:
        d_h2 = np.sum((q - fbs) ** 2, axis=1)
        d_n2 = np.sum((q[:, :2] - target) ** 2, axis=1) + q[:, 2] ** 2
        return (1 - a[0] * d_h2) / d_n2**2

    best = best_position(state.target, fbs, a, P)
    gx, gy = np.meshgrid(np.linspace(0, 1000, 401), np.linspace(0, 1000, 401))
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 40.0)])
    assert score(best)[0] >= score(grid).max()
    assert best[0, 2] == P.d_g_m


def test_best_response_rows_are_independent():
    # UAV m's answer depends on its own row, the broadcast and its neighbour sensing only.
    rng = np.random.default_rng(3)
    m = 12
    targets = rng.uniform(0, 1000, (m, 2))
    pos = np.column_stack([targets + rng.uniform(-50, 50, (m, 2)), np.full(m, 40.0)])
    state = UavState(pos, rng.uniform(0, 0.9, m), targets, np.ones(m), np.arange(m))
    bc = Broadcast(np.array([500.0, 500.0, 50.0]), total_received_w=3e-4)
    sensor = ProximitySensor(pos)
    full = best_response(state, bc, sensor, P, CHANNEL, 1e-3, 1.0)
    for k in range(m):
        rows = slice(k, k + 1)
        alone = UavState(pos[rows], state.gamma[rows], targets[rows], np.ones(1), np.array([k]))
        single = best_response(alone, bc, sensor, P, CHANNEL, 1e-3, 1.0)
        np.testing.assert_array_equal(single.position[0], full.position[k])
        assert single.gamma[0] == full.gamma[k]


def test_uav_meets_the_rate_it_aims_at():
    # One UAV, a known interference: after its best response its SINR is exactly (1 + margin) Psi.
    state = UavState(np.array([[0.0, 0.0, 40.0]]), np.array([0.0]), np.zeros((1, 2)), np.ones(1), np.array([0]))
    interference = 1e-3
    bc = Broadcast(np.array([300.0, 0.0, 50.0]), total_received_w=interference)
    reply = best_response(state, bc, ProximitySensor(state.position), P, CHANNEL, 1e-3, 1.0)
    d2 = float(np.sum((reply.position[0] - bc.fbs) ** 2))
    received = reply.gamma[0] * P.p_total_w * 400 / (P.k0 * d2 * 1.475)
    assert received / (interference + P.comm_noise_w) == pytest.approx(P.sinr_min * 1.001, rel=1e-9)


def test_blocked_uav_keeps_its_distance():
    # A neighbour sits on the best position: the UAV ends at least d_g from it (C3 by local sensing).
    pos = np.array([[0.0, 0.0, 40.0], [150.0, 0.0, 40.0]])
    state = UavState(pos[:1], np.zeros(1), np.zeros((1, 2)), np.ones(1), np.array([0]))
    bc = Broadcast(np.array([400.0, 0.0, 50.0]), total_received_w=0.0)
    free = best_response(state, bc, ProximitySensor(pos[:1]), P, CHANNEL, 1e-3, 1.0)
    blocked_pos = np.array([[0.0, 0.0, 40.0], free.position[0]])
    reply = best_response(state, bc, ProximitySensor(blocked_pos), P, CHANNEL, 1e-3, 1.0)
    assert np.linalg.norm(reply.position[0] - free.position[0]) >= P.d_g_m


@pytest.mark.parametrize("seed", range(6))
def test_feasible_flag_is_the_audit_and_c3_and_box_hold(seed):
    result = solve(Scenario.random(10, seed), "djrc+")
    assert result.feasible == independent_verdict(result)
    broken = {v.constraint for v in result.violations}
    assert not broken & {"C3", "C5", "C6", "C7"}, result.violations
    if result.feasible:
        assert result.status == "converged"


def test_meets_every_rate_where_djrc_does_not():
    # Measured on Scenario.random(10, s): DJRC is feasible on 0 of seeds 2-9, the optimum on all (docs/djrc_plus.md).
    results = [solve(Scenario.random(10, s), "djrc+") for s in range(2, 10)]
    assert all(r.feasible for r in results)
    assert not any(solve(Scenario.random(10, s), "djrc").feasible for s in (2, 3, 4))


def test_registered_and_on_the_command_line(tmp_path):
    scenario = tmp_path / "s.toml"
    assert main(["scenario", "random", "--targets", "4", "--seed", "1", "--out", str(scenario)]) == 0
    out = tmp_path / "r.json"
    assert (
        main(["solve", str(scenario), "--method", "djrc+", "--set", "fbs_objective=sum_rate", "--out", str(out)]) == 0
    )
    data = json.loads(out.read_text())
    assert data["method"] == "djrc+" and data["options"]["fbs_objective"] == "sum_rate"


def test_bad_fbs_objective_is_an_input_error(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    main(["scenario", "random", "--targets", "3", "--seed", "1", "--out", str(scenario)])
    code = main(
        ["solve", str(scenario), "--method", "djrc", "--set", "fbs_objective=fair", "--out", str(tmp_path / "r")]
    )
    assert code == 2 and "fbs_objective" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_enclosing_centre_of_a_triangle():
    # Smallest circle around a right triangle: centred on the hypotenuse's midpoint.
    points = np.array([[0.0, 0.0], [400.0, 0.0], [0.0, 300.0]])
    np.testing.assert_allclose(enclosing_centre(points, rounds=4000), [200.0, 150.0], atol=5.0)


# --- FBS objectives ----------------------------------------------------------------------


def _view(m: int = 8, seed: int = 2) -> FbsView:
    rng = np.random.default_rng(seed)
    targets = rng.uniform(0, 1000, (m, 2))
    uavs = np.column_stack([targets + rng.uniform(-100, 100, (m, 2)), np.full(m, 40.0)])
    return FbsView(
        uavs, rng.uniform(0.05, 0.6, m), np.array([480.0, 520.0, 60.0]), targets, np.ones(m), np.full(m, 1 / m)
    )


@pytest.mark.parametrize("name", sorted(OBJECTIVES))
def test_objective_gradient_matches_finite_differences(name):
    view = _view()
    objective = OBJECTIVES[name][0](view, P, CHANNEL)
    point = np.array([455.0, 530.0, 62.0])
    _, grad = objective.value_and_grad(point)
    step = 1e-3
    numeric = [(objective.value(point + step * e) - objective.value(point - step * e)) / (2 * step) for e in np.eye(3)]
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-9 * max(1.0, float(np.abs(numeric).max())))


def test_least_power_is_the_mean_gamma_at_the_common_power():
    # By hand for two UAVs: P* = Psi N / (1 - Psi), gamma_m = P* / (p_t g g h_m).
    view = FbsView(
        np.array([[0.0, 0.0, 40.0], [300.0, 0.0, 40.0]]),
        np.zeros(2),
        np.zeros(3),
        np.zeros((2, 2)),
        np.ones(2),
        np.ones(2) / 2,
    )
    fbs = np.array([100.0, 0.0, 50.0])
    psi, noise = P.sinr_min, P.comm_noise_w
    p_star = psi * noise / (1 - psi)
    assert common_power_w(2, P) == pytest.approx(p_star)
    gammas = [p_star * P.k0 * d2 * 1.475 / (30 * 400) for d2 in (100.0**2 + 100, 200.0**2 + 100)]
    assert LeastPower(view, P, CHANNEL).value(fbs) == pytest.approx(-np.mean(gammas), rel=1e-12)


def test_max_min_rate_follows_the_worst_uav():
    view = _view()
    objective = MaxMinRate(view, P, CHANNEL)
    _, grad = objective.value_and_grad(view.fbs)
    rates = np.array([objective._margins(CHANNEL.gain(view.uavs - view.fbs, P))[0]])[0]
    worst = view.uavs[np.argmin(rates)] - view.fbs
    assert float(grad @ worst) > 0  # the ascent direction points (partly) towards the worst UAV


def test_sensing_is_the_radar_snr_at_least_power_when_far_inside_range():
    # With every UAV well inside its radar range the barrier is tiny: the value is sum w eta / F.
    targets = np.random.default_rng(4).uniform(420, 580, (6, 2))  # all within reach of an FBS at the centre
    uavs = np.column_stack([targets + 20.0, np.full(6, 40.0)])
    view = FbsView(uavs, np.full(6, 0.01), np.array([500.0, 500.0, 50.0]), targets, np.ones(6), np.full(6, 1 / 6))
    sensing = Sensing(view, P, CHANNEL)
    gain = CHANNEL.gain(view.uavs - view.fbs, P)
    dist = np.sqrt(np.sum((view.uavs[:, :2] - view.targets) ** 2, axis=1) + 40.0**2)
    eta0 = 30 * 400 * 0.06**2 / ((4 * math.pi) ** 3 * P.radar_noise_j * 20e6 * dist**4)
    received = view.gamma * 30 * 400 * gain
    need = P.sinr_min * (received.sum() - received + P.comm_noise_w)
    eta = (1 - need / (30 * 400 * gain)) * eta0
    main_term = float(view.weights @ eta / (view.weights @ eta0))
    barrier = 1e-3 / len(eta) * float(np.sum(np.log(eta / P.snr_min - 1)))
    assert sensing.value(view.fbs) == pytest.approx(main_term + barrier, rel=1e-12)


def test_predicted_value_matches_the_run_it_predicts():
    # The FBS's prediction at the final FBS is what the swarm then reaches (up to C3 and the margin).
    sc = Scenario.random(10, 1)
    result = solve(sc, "djrc+")
    solver = DjrcPlus(sc, DjrcPlusOptions(), CHANNEL)
    solver.setup()
    predicted = PredictedSensing(solver.state.uavs, result.fbs, P, CHANNEL)
    where = best_position(solver.state.uavs.target, result.fbs, predicted.a, P)
    assert np.median(np.linalg.norm(where - result.uavs, axis=1)) < 1.0


def test_does_not_stop_before_the_powers_settle():
    # At delta_0 = 0.5e-13 every UAV's best position is its start, so positions settle at once; the
    # powers still have to absorb the interference (seed 3 stopped after 1 iteration at 98.6 % of R_min).
    result = solve(Scenario.random(10, 3).with_params(noise_psd_w_per_hz=0.5e-13), "djrc+")
    assert result.feasible and result.iterations > 1


def test_compare_runs_djrc_plus_and_routes_the_fbs_objective():
    from uavjrc.experiments.compare import compare

    table = compare(Scenario.random(4, 1), ["djrc", "djrc+"], {"djrc.fbs_objective": "max_min_rate"})
    assert [r.method for r in table.rows] == ["djrc", "djrc+"]
    assert table.results["djrc"].options["fbs_objective"] == "max_min_rate"
    assert table.results["djrc+"].options["fbs_objective"] == "sensing"
