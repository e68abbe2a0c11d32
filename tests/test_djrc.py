"""DJRC (Algorithm 1): convergence, the UAV step alone, stopping rules, invariants."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from test_audit import independent_verdict
from uavjrc import Deployment, Params, Scenario, evaluate, solve
from uavjrc.cli import main
from uavjrc.core.channel import FixedProbabilityChannel
from uavjrc.core.evaluation import close_pairs
from uavjrc.core.system import System
from uavjrc.solvers.common import initial_fbs, start_positions
from uavjrc.solvers.djrc import DJRC
from uavjrc.solvers.djrc_swarm import (
    HOLD,
    MOVE,
    RAISE_GAMMA,
    Broadcast,
    DjrcOptions,
    KdTreeSensor,
    StepConfig,
    SwarmState,
    UavState,
    apply,
    decide,
    observe,
    uav_step,
    undo_close_moves,
)
from uavjrc.solvers.fbs import FixedStep, optimise_fbs

CHANNEL = FixedProbabilityChannel()
P = Params()
CONFIG = StepConfig(step_gamma=0.05, step_move_m=5.0, move="straight")


def audit(result) -> bool:
    """Independent audit: the scalar re-derivation of every constraint in tests/test_model.py."""
    return independent_verdict(result)


# --- hand computations for one UAV (docs/reference.md §2 written out with math) ------------------


def hand_rate(gamma: float, uav, fbs, interference_w: float) -> float:
    d2 = sum((a - b) ** 2 for a, b in zip(uav, fbs, strict=True))
    h = 1.0 / (P.k0 * d2 * (0.95 * 0.5 + 0.5 * 2.0))
    s = gamma * P.p_total_w * 20 * 20 * h
    return 40e6 * math.log2(1 + s / (interference_w + 40e6 * 0.5e-10))


def hand_snr(gamma: float, uav, target) -> float:
    d2 = (uav[0] - target[0]) ** 2 + (uav[1] - target[1]) ** 2 + uav[2] ** 2
    return (1 - gamma) * 30 * 20 * 20 * 0.06**2 / ((4 * math.pi) ** 3 * P.radar_noise_j * 20e6 * d2**2)


def one_uav(position, gamma: float, target=(0.0, 0.0)) -> UavState:
    return UavState(
        np.array([position], float),
        np.array([gamma]),
        np.array([target], float),
        np.ones(1),
        np.zeros(1, dtype=np.intp),
    )


def test_uav_step_at_zero_rate_raises_gamma_first():
    # gamma = 0 means r = 0: a1 makes the rate positive (+inf reward), a2 cannot.
    state = one_uav((0.0, 0.0, 40.0), 0.0)
    bc = Broadcast(np.array([300.0, 0.0, 60.0]), total_received_w=0.0)
    d = uav_step(state, bc, KdTreeSensor(state.position), P, CHANNEL, CONFIG)
    assert d.action[0] == RAISE_GAMMA
    assert d.reward_a1[0] == np.inf
    assert d.gamma[0] == pytest.approx(0.05)
    np.testing.assert_array_equal(d.position, state.position)


def test_uav_step_rewards_match_eq_19_by_hand():
    uav, fbs, target, gamma = (10.0, 0.0, 40.0), (300.0, 40.0, 60.0), (0.0, 0.0), 0.5
    other_w = 2e-4  # what the FBS hears from everyone else
    state = one_uav(uav, gamma, target)
    own = hand_rate(gamma, uav, fbs, 0.0)  # rate without interference, only for the received power below
    del own
    d2 = sum((a - b) ** 2 for a, b in zip(uav, fbs, strict=True))
    own_rx = gamma * 30 * 400 / (P.k0 * d2 * 1.475)
    bc = Broadcast(np.array(fbs), total_received_w=own_rx + other_w)
    dec = uav_step(state, bc, KdTreeSensor(state.position), P, CHANNEL, CONFIG)

    r0, eta0 = hand_rate(gamma, uav, fbs, other_w), hand_snr(gamma, uav, target)
    r1, eta1 = hand_rate(gamma + 0.05, uav, fbs, other_w), hand_snr(gamma + 0.05, uav, target)
    step = [5.0 * (f - u) / math.sqrt(d2) for u, f in zip(uav, fbs, strict=True)]
    moved = tuple(u + s for u, s in zip(uav, step, strict=True))
    r2, eta2 = hand_rate(gamma, moved, fbs, other_w), hand_snr(gamma, moved, target)
    reward_a1 = (r1 - r0) / r0 - (eta0 - eta1) / eta0
    reward_a2 = (r2 - r0) / r0 - (eta0 - eta2) / eta0

    assert dec.rate_bps[0] == pytest.approx(r0, rel=1e-12)
    assert dec.reward_a1[0] == pytest.approx(reward_a1, rel=1e-9)
    assert dec.reward_a2[0] == pytest.approx(reward_a2, rel=1e-9)
    expected = RAISE_GAMMA if reward_a1 >= reward_a2 else MOVE
    assert dec.action[0] == expected


def test_uav_step_moves_when_power_is_maxed():
    # At gamma = 0.95 a1 would set gamma = 1 and leave no radar range (C1): only a2 is left.
    state = one_uav((0.0, 0.0, 40.0), 0.95)
    bc = Broadcast(np.array([200.0, 0.0, 60.0]), total_received_w=1.0)
    dec = uav_step(state, bc, KdTreeSensor(state.position), P, CHANNEL, CONFIG)
    assert dec.action[0] == MOVE
    step = dec.position[0] - state.position[0]
    assert np.linalg.norm(step) == pytest.approx(5.0)
    assert np.allclose(np.cross(step, bc.fbs - state.position[0]), 0.0, atol=1e-9)  # straight at the FBS


def test_uav_step_height_stays_d_h_below_fbs():
    state = one_uav((0.0, 0.0, 49.0), 0.95)
    bc = Broadcast(np.array([3.0, 0.0, 60.0]), total_received_w=1.0)
    dec = uav_step(state, bc, KdTreeSensor(state.position), P, CHANNEL, CONFIG)
    assert dec.action[0] == MOVE
    assert dec.position[0, 2] == pytest.approx(50.0)


def test_uav_step_satisfied_uavs_hold():
    state = one_uav((0.0, 0.0, 40.0), 0.5)
    bc = Broadcast(np.array([0.0, 0.0, 50.0]), total_received_w=0.0)  # FBS 10 m overhead: rate is ample
    dec = uav_step(state, bc, KdTreeSensor(state.position), P, CHANNEL, CONFIG)
    assert dec.rate_bps[0] > P.rate_min_bps
    assert dec.action[0] == HOLD and not dec.stuck[0]


def test_uav_step_is_stuck_without_actions():
    # gamma at the top and the FBS straight overhead at the margin: no move, no more power.
    state = one_uav((0.0, 0.0, 40.0), 0.95)
    bc = Broadcast(np.array([0.0, 0.0, 50.0]), total_received_w=10.0)  # huge interference
    dec = uav_step(state, bc, KdTreeSensor(state.position), P, CHANNEL, CONFIG)
    assert dec.action[0] == HOLD and dec.stuck[0]


def test_uav_step_rows_are_independent():
    # The decision of UAV m depends on its own row and the broadcast only.
    rng = np.random.default_rng(3)
    m = 12
    targets = rng.uniform(0, 1000, (m, 2))
    pos = np.column_stack([targets + rng.uniform(-50, 50, (m, 2)), rng.uniform(40, 80, m)])
    state = UavState(pos, rng.uniform(0, 0.9, m), targets, np.ones(m), np.arange(m))
    bc = Broadcast(np.array([500.0, 500.0, 95.0]), total_received_w=3e-4)
    sensor = KdTreeSensor(pos)
    full = uav_step(state, bc, sensor, P, CHANNEL, CONFIG)
    for k in range(m):
        alone = UavState(pos[k : k + 1], state.gamma[k : k + 1], targets[k : k + 1], np.ones(1), np.array([k]))
        single = uav_step(alone, bc, sensor, P, CHANNEL, CONFIG)
        assert single.action[0] == full.action[k]
        np.testing.assert_array_equal(single.position[0], full.position[k])
        assert single.gamma[0] == full.gamma[k]


def test_move_blocked_by_neighbour():
    # Another UAV sits right where a2 would end: a2 is unavailable.
    pos = np.array([[0.0, 0.0, 40.0], [42.0, 0.0, 40.0]])
    state = UavState(pos[:1], np.array([0.95]), np.zeros((1, 2)), np.ones(1), np.array([0]))
    bc = Broadcast(np.array([300.0, 0.0, 50.0]), total_received_w=1.0)
    dec = uav_step(state, bc, KdTreeSensor(pos), P, CHANNEL, CONFIG)
    assert dec.action[0] == HOLD and dec.stuck[0]


def test_undo_close_moves_keeps_higher_index_back():
    new = np.array([[0.0, 0.0, 40.0], [10.0, 0.0, 40.0], [500.0, 0.0, 40.0]])
    undo = undo_close_moves(new, np.array([True, True, True]), 40.0)
    np.testing.assert_array_equal(undo, [False, True, False])


# --- whole runs ----------------------------------------------------------------------------


def test_demo_converges_and_passes_audit():
    result = solve(Scenario.demo(), "djrc")
    assert result.status == "converged" and result.success
    assert audit(result)
    # The paper reports about 40 iterations for 3 UAVs; the documented defaults give 46.
    assert 20 <= result.iterations <= 80
    assert len(result.history) == result.iterations + 1
    assert result.history.n_satisfied[-1] == 3


def test_history_starts_at_algorithm_1_start():
    sc = Scenario.demo()
    result = solve(sc, "djrc")
    np.testing.assert_array_equal(result.history.uavs[0], np.column_stack([sc.targets, np.full(3, 40.0)]))
    np.testing.assert_array_equal(result.history.gamma[0], np.zeros(3))
    np.testing.assert_allclose(result.history.fbs[0], [*sc.targets.mean(axis=0), 50.0])
    # eta_t only falls: every action costs radar SNR (eq. 1)
    assert np.all(np.diff(result.history.eta_total) <= 1e-9 * result.history.eta_total[0])


def test_unsatisfiable_layout_never_claims_feasible():
    sc = Scenario.random(5, 1).with_params(rate_min_bps=50e6)
    result = solve(sc, "djrc")
    assert result.status in ("infeasible", "max_iter")
    assert not result.feasible and not result.success
    assert not audit(result)
    assert "stuck" in result.message or "block" in result.message


def test_max_iter_status():
    result = solve(Scenario.random(6, 2), "djrc", max_iter=3)
    assert result.status == "max_iter" and result.iterations == 3
    assert "max_iter" in result.message


@pytest.mark.parametrize("seed", range(100, 112))
def test_feasible_flag_agrees_with_audit_on_unseen_layouts(seed):
    n = 2 + seed % 9
    result = solve(Scenario.random(n, seed), "djrc")
    assert result.feasible == audit(result)
    assert (result.status == "converged") == result.feasible


def test_steps_never_break_c3_or_the_box():
    # 30 UAVs converging on one FBS in a 600 m square: simultaneous moves collide.
    params = Params().replace(x_max_m=600.0, y_max_m=600.0, rate_min_bps=1e6)
    sc = Scenario.random(30, 3, params)
    positions, unresolved = start_positions(sc.targets, params)
    assert not unresolved
    state = SwarmState(
        UavState(positions, np.zeros(30), sc.targets, np.ones(30), np.arange(30)),
        initial_fbs(sc.targets, positions[:, 2], params),
        0,
    )
    undone: list[int] = []
    opts = DjrcOptions(step_move_m=15.0, step_gamma=0.3)
    system = System(params, CHANNEL)
    moves = 0
    for _ in range(60):
        before = state.uavs.position
        decision = decide(state, observe(state, system), system, StepConfig.from_options(opts))
        undone.append(int(undo_close_moves(decision.position, decision.action == MOVE, params.d_g_m).sum()))
        state = apply(state, decision, system, opts)
        pos = state.uavs.position
        moves += np.count_nonzero(np.any(before != pos, axis=1))
        assert len(close_pairs(pos, params.d_g_m)[0]) == 0
        assert np.all((pos[:, :2] >= 0) & (pos[:, :2] <= 600)) and np.all((pos[:, 2] > 0) & (pos[:, 2] <= 100))
        assert np.all(state.fbs[2] - pos[:, 2] >= params.d_h_m - 1e-9)
    assert moves > 100 and sum(undone) > 0  # many moves, and some collided and were undone


def test_same_input_same_result():
    a = solve(Scenario.random(8, 4), "djrc").to_dict()
    b = solve(Scenario.random(8, 4), "djrc").to_dict()
    a.pop("elapsed_s"), b.pop("elapsed_s")
    assert json.dumps(a) == json.dumps(b)


def test_crowded_targets_start_on_layers():
    targets = np.array([[100.0, 100.0], [110.0, 100.0], [500.0, 500.0]])
    pos, unresolved = start_positions(targets, P)
    assert not unresolved
    np.testing.assert_array_equal(pos[:, 2], [40.0, 80.0, 40.0])
    assert len(close_pairs(pos, P.d_g_m)[0]) == 0


def test_too_crowded_to_start_is_reported():
    targets = np.array([[100.0, 100.0], [105.0, 100.0], [110.0, 100.0]])  # three layers needed, two fit
    result = solve(Scenario(targets), "djrc")
    assert result.status == "infeasible" and result.iterations == 0
    assert "crowded" in result.message and "2" in result.message


def test_history_modes():
    sc = Scenario.random(4, 0)
    full = solve(sc, "djrc", history="full", max_iter=5).history
    totals = solve(sc, "djrc", history="totals", max_iter=5).history
    assert len(full.uavs) == len(full) and full.uavs[0].shape == (4, 3)
    assert totals.uavs == [] and totals.eta_total == full.eta_total
    assert DJRC(Scenario.random(1001, 0), DjrcOptions(), CHANNEL).history.mode == "totals"


def test_sphere_move_grows_distance_to_target_by_step():
    state = one_uav((0.0, 0.0, 40.0), 0.95)
    bc = Broadcast(np.array([200.0, 0.0, 100.0]), total_received_w=1.0)
    config = StepConfig(step_gamma=0.05, step_move_m=5.0, move="sphere")
    dec = uav_step(state, bc, KdTreeSensor(state.position), P, CHANNEL, config)
    assert dec.action[0] == MOVE
    assert np.linalg.norm(dec.position[0]) == pytest.approx(45.0)


# --- FBS update (P2) -------------------------------------------------------------------------


def test_fbs_update_raises_sum_rate_and_respects_bounds():
    rng = np.random.default_rng(0)
    uavs = np.column_stack([rng.uniform(0, 1000, (6, 2)), rng.uniform(40, 60, 6)])
    gamma = np.full(6, 0.5)
    start = np.array([500.0, 500.0, 100.0])
    before = optimise_fbs(start, uavs, gamma, P, CHANNEL, max_steps=0).value
    for rule in (None, FixedStep(alpha=1e-3)):
        out = optimise_fbs(start, uavs, gamma, P, CHANNEL, max_steps=200, rule=rule)
        assert out.value >= before
        assert uavs[:, 2].max() + P.d_h_m - 1e-12 <= out.fbs[2] <= P.h_max_m
    best = optimise_fbs(start, uavs, gamma, P, CHANNEL, max_steps=500, tol=1e-3)
    # No neighbouring point on a 1 m grid is better: a local maximum of R_t.
    for delta in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T:
        p = np.clip(best.fbs + delta, [0, 0, uavs[:, 2].max() + 10], [1000, 1000, 100])
        ev = evaluate(Deployment.build(uavs[:, :2], uavs, gamma, p, P), P)
        assert ev.rate_total_bps <= best.value * (1 + 1e-9)


def test_cli_solve_djrc_with_options(tmp_path, capsys):
    sc_path, out = tmp_path / "s.toml", tmp_path / "r.json"
    Scenario.demo().save(sc_path)
    code = main(
        [
            "solve",
            str(sc_path),
            "--method",
            "djrc",
            "--set",
            "step_move_m=10",
            "--set",
            "history=totals",
            "--set",
            "fbs_rule=fixed",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    data = json.loads(out.read_text())
    assert data["method"] == "djrc" and data["options"]["step_move_m"] == 10
    assert data["history"]["mode"] == "totals" and "uavs" not in data["history"]
    assert data["feasible"] == (not data["violations"])
    assert "status" in capsys.readouterr().out


def test_cli_rejects_unknown_djrc_option(tmp_path, capsys):
    sc_path, out = tmp_path / "s.toml", tmp_path / "r.json"
    Scenario.demo().save(sc_path)
    assert main(["solve", str(sc_path), "--set", "step_gama=0.1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "step_gama" in err[0]
    assert not out.exists()
