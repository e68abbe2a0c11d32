"""Clustered layouts, DJRC+'s start and moves near a cluster, and the fairness view (docs/reproduce.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavjrc import Params, Scenario, solve
from uavjrc.cli import main
from uavjrc.core.errors import InputError
from uavjrc.core.model import radar_range
from uavjrc.core.system import close_pairs
from uavjrc.experiments.definitions import RunConfig, Task, make_config
from uavjrc.experiments.fairness import fairness_rows, sacrifices
from uavjrc.experiments.table import Table
from uavjrc.experiments.tasks import least_snr_db, method_row
from uavjrc.scenario.layouts import CLUSTER_DISTANCE_M, layout_scenario
from uavjrc.scenario.scenario import load_scenario
from uavjrc.solvers.djrc_plus_response import (
    CONCESSION_DB,
    ProximitySensor,
    _best_free,
    _clear_move,
    radar_score,
    within_reach,
)
from uavjrc.solvers.djrc_plus_start import spread_start
from uavjrc.solvers.djrc_swarm import UavState

P = Params()


def _pair_distances(xy: np.ndarray) -> np.ndarray:
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
    return d[np.triu_indices(len(xy), 1)]


# --- the layouts -------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 8, 20])
def test_clustered_is_the_uniform_layout_with_one_target_moved_near_another(n):
    for seed in range(20):
        uniform = Scenario.random(n, seed).targets
        clustered = layout_scenario("clustered", n, seed).targets
        moved = np.flatnonzero(np.any(clustered != uniform, axis=1))
        assert len(moved) == 1
        j = moved[0]
        to_others = np.hypot(*(clustered - clustered[j]).T)
        to_others[j] = np.inf
        low, high = CLUSTER_DISTANCE_M
        assert np.any((to_others >= low - 1e-9) & (to_others < high))  # the forced pair, below d_g
        assert np.all((clustered >= 0) & (clustered <= 1000))


def test_clustered_layouts_are_seeded_and_uniform_ones_are_the_papers():
    a, b = layout_scenario("clustered", 10, 3), layout_scenario("clustered", 10, 3)
    np.testing.assert_array_equal(a.targets, b.targets)
    assert not np.array_equal(a.targets, layout_scenario("clustered", 10, 4).targets)
    np.testing.assert_array_equal(layout_scenario("uniform", 10, 3).targets, Scenario.random(10, 3).targets)


def test_clustered_needs_two_targets_and_a_known_kind():
    with pytest.raises(InputError, match="at least 2 targets"):
        layout_scenario("clustered", 1, 0)
    with pytest.raises(InputError, match="choose uniform or clustered"):
        layout_scenario("grid", 5, 0)


def test_scenario_random_writes_clustered_layouts(tmp_path, capsys):
    out = tmp_path / "c.toml"
    assert (
        main(["scenario", "random", "--targets", "6", "--seed", "2", "--layouts", "clustered", "--out", str(out)]) == 0
    )
    np.testing.assert_array_equal(load_scenario(out).targets, layout_scenario("clustered", 6, 2).targets)
    capsys.readouterr()
    bad = tmp_path / "b.toml"
    assert main(["scenario", "random", "--targets", "6", "--layouts", "grid", "--out", str(bad)]) == 2
    assert capsys.readouterr().err.splitlines() == ["uavjrc: error: --layouts: choose uniform or clustered, got 'grid'"]
    assert not bad.exists()


def test_reproduce_tasks_carry_the_layout_kind_and_uniform_stays_as_before():
    uniform, clustered = make_config(quick=True), make_config(quick=True, layouts="clustered")
    assert "layouts" not in uniform.to_dict() and clustered.to_dict()["layouts"] == "clustered"
    assert uniform.tasks()[0].key == "n02-p30-s0000" and "layouts" not in uniform.tasks()[0].to_dict()
    task = clustered.tasks()[0]
    assert task.key == "n02-p30-s0000-clustered" and task.to_dict()["layouts"] == "clustered"
    with pytest.raises(InputError, match="--layouts"):
        make_config(layouts="grid")
    assert isinstance(uniform, RunConfig) and Task(2, 30.0, 0, ("djrc",)).layouts == "uniform"


# --- DJRC+'s start and moves -----------------------------------------------------------------


def test_spread_start_splits_a_close_pair_about_its_midpoint():
    targets = np.array([[500.0, 500.0], [520.0, 500.0], [100.0, 900.0]])
    start, unresolved = spread_start(targets, P)
    assert unresolved == []
    np.testing.assert_allclose(start[:, 2], P.d_g_m)  # nobody raised: the FBS may fly low
    np.testing.assert_allclose(start[:2, :2].mean(axis=0), [510.0, 500.0])
    np.testing.assert_allclose(start[:2, 0], [490.0, 530.0], atol=1e-3)  # 10 m each: half the 20 m shortfall
    np.testing.assert_array_equal(start[2, :2], targets[2])  # a lone target keeps its place
    assert close_pairs(start, P.d_g_m)[0].size == 0


def test_spread_start_separates_a_crowd_and_coincident_targets():
    rng = np.random.default_rng(1)
    crowd = np.vstack([500 + rng.uniform(-15, 15, (5, 2)), [[200.0, 200.0], [200.0, 200.0]]])
    start, unresolved = spread_start(crowd, P)
    assert unresolved == []
    assert close_pairs(start, P.d_g_m)[0].size == 0
    assert np.all(_pair_distances(start[:, :2]) >= P.d_g_m * (1 - 1e-9))


def test_djrc_plus_shares_the_push_between_two_close_victims():
    sc = Scenario(np.array([[480.0, 500.0], [500.0, 500.0], [700.0, 300.0], [300.0, 700.0]]))
    r = solve(sc, "djrc+")
    offsets = np.hypot(*(r.deployment.uavs[:2, :2] - sc.targets[:2]).T)
    assert r.feasible
    assert abs(offsets[0] - offsets[1]) < 0.25 * offsets.sum()  # neither UAV takes the whole 20 m
    layered = solve(sc, "djrc+", start="layers")
    assert r.objective >= layered.objective * (1 - 1e-9)


def _stuck_pair(curvature: float, goal_x: float = 5.0):
    """UAV 0 at x = 495 m wants x = 500 + ``goal_x``; UAV 1 sits d_g away at x = 535 m (y = 500 m).

    Score: 2 - c |p - goal|^2.
    """
    state = UavState(
        np.array([[495.0, 500.0, 40.0], [535.0, 500.0, 40.0]]), np.zeros(2), np.zeros((2, 2)), np.ones(2), np.arange(2)
    )
    goal = np.array([500.0 + goal_x, 500.0, 40.0])

    def score(points, rows):
        return 2.0 - curvature * np.sum((points - goal) ** 2, axis=1)

    wanted = np.vstack([goal, state.position[1]])
    return _clear_move(state, wanted, ProximitySensor(state.position), P, score)


def test_a_stuck_uav_near_its_wanted_point_makes_room_for_its_blocker():
    # Every alternative scores below staying (10 m from the goal: 1.99); the even split, d_g / 2 from
    # the goal away from the blocker, costs 10 log10(1.99 / 1.96) = 0.066 dB < CONCESSION_DB.
    where = _stuck_pair(1e-4)
    np.testing.assert_allclose(where[0], [485.0 - 20.0 * 1e-6, 500.0, 40.0], atol=1e-9)
    np.testing.assert_array_equal(where[1], [535.0, 500.0, 40.0])  # it stays: its own wanted point


def test_no_concession_that_costs_more_than_the_cap_or_from_a_uav_already_pushed_off():
    cost_db = 10 * math.log10((2 - 1e-3 * 100) / (2 - 1e-3 * 400))  # 0.75 dB at ten times the curvature
    assert cost_db > CONCESSION_DB
    np.testing.assert_array_equal(_stuck_pair(1e-3)[0], [495.0, 500.0, 40.0])
    # 25 m from its goal (beyond d_g / 2) the UAV has given way already: it stays.
    np.testing.assert_array_equal(_stuck_pair(1e-4, goal_x=20.0)[0], [495.0, 500.0, 40.0])


def test_best_free_alternative_is_the_argmax_over_the_free_ones():
    # One sensing query for every group: the answer of checking each alternative of each UAV in turn.
    rng = np.random.default_rng(3)
    k, n = 40, 9
    state = UavState(rng.uniform(0, 400, (k, 3)), np.zeros(k), np.zeros((k, 2)), np.ones(k), np.arange(k))
    sensor = ProximitySensor(state.position)
    candidate = rng.uniform(0, 400, (n * k, 3))
    candidate[rng.random(n * k) < 0.1] = np.nan
    values = np.round(rng.uniform(0, 3, n * k), 1)  # ties on purpose
    floor = rng.uniform(0, 1.5, k)
    rows = np.arange(k)

    lookup = {tuple(c): v for c, v in zip(candidate, values, strict=True) if np.all(np.isfinite(c))}

    def score(points, owners):
        return np.array([lookup[tuple(p)] for p in points])

    (found, where), (none, _) = _best_free(
        state, rows, [(candidate, rows, floor), (np.empty((0, 3)), rows[:0], floor[:0])], sensor, P, score
    )
    assert none.shape == (0,)
    for j in range(k):  # brute force: every alternative of UAV j, in option order
        best, at = -np.inf, None
        for i in range(n):
            c = candidate[i * k + j]
            if not np.all(np.isfinite(c)) or lookup[tuple(c)] <= floor[j]:
                continue
            d = np.linalg.norm(state.position - c, axis=1)
            d[j] = np.inf
            if d.min() >= P.d_g_m and lookup[tuple(c)] > best:
                best, at = lookup[tuple(c)], c
        assert found[j] == (at is not None)
        if at is not None:
            np.testing.assert_array_equal(where[j], at)


def test_djrc_plus_meets_every_rate_where_two_far_victims_stand_together():
    # Clustered N = 20, seed 5: victims 25 m apart, about 500 m from the FBS; before the concessions
    # the UAV pushed off by the whole d_g stayed 0.2 % short of R_min (the optimum is feasible).
    r = solve(layout_scenario("clustered", 20, 5), "djrc+")
    assert r.feasible and r.status == "converged"


def test_the_fbs_start_sees_that_two_victims_closer_than_d_g_cannot_both_be_served_from_above():
    # Uniform N = 4, seed 91: a pair 17.3 m apart and a lone victim. Predicting both UAVs of the pair
    # right above their victims drew the FBS to the pair (0.67 dB below the optimum, which serves the
    # lone victim from right above it).
    sc = Scenario.random(4, 91)
    r, best = solve(sc, "djrc+"), solve(sc, "optimal")
    assert r.feasible and best.feasible
    assert 10 * math.log10(best.objective / r.objective) < 0.01


def test_within_reach_brings_a_uav_back_to_its_radar_range():
    reach = radar_range(np.zeros(2), np.ones(2), P)
    target = np.array([[0.0, 0.0], [0.0, 0.0]])
    position = np.array([[700.0, 0.0, 40.0], [100.0, 0.0, 40.0]])
    back = within_reach(position, target, reach)
    np.testing.assert_allclose(np.hypot(back[0, 0], back[0, 2]), reach[0], rtol=1e-4)
    assert back[0, 0] < reach[0] and back[0, 1] == 0.0
    np.testing.assert_array_equal(back[1], position[1])


def test_a_point_beyond_the_full_power_range_never_scores():
    reach = float(radar_range(np.zeros(1), np.ones(1), P)[0])
    state = UavState(np.array([[0.0, 0.0, 40.0]] * 2), np.zeros(2), np.zeros((2, 2)), np.ones(2), np.arange(2))
    points = np.array([[0.5 * reach, 0.0, 40.0], [1.01 * reach, 0.0, 40.0]])
    score = radar_score(points, np.array([reach, 0.0, 100.0]), np.full(2, 1e-15), state, P, Scenario.demo().channel)
    assert np.isfinite(score[0]) and score[1] == -np.inf


# --- the fairness view -------------------------------------------------------------------------


def test_least_snr_column_is_the_weakest_victims_radar_snr():
    r = solve(Scenario.random(4, 0), "froc")
    assert least_snr_db(r) == pytest.approx(10 * math.log10(min(r.evaluation.radar_snr)), abs=1e-12)
    assert method_row(r, 0.1)["min_snr_db"] == least_snr_db(r)


def _table(rows):
    base = {"p_total_w": 30.0, "status": "converged", "iterations": 1, "rate_total_bps": 1e6, "objective": 1.0}
    base |= {"n_rate_satisfied": 2, "gap_db": None, "elapsed_s": 0.1}
    return Table.from_rows([base | row for row in rows])


def test_fairness_counts_victims_at_the_edge_and_the_sacrifices_of_the_sum_optimum():
    rows = []
    # layout 0: the optimum leaves a victim at 0.4 dB (edge), djrc+ serves everyone at >= 9 dB
    rows += [{"method": "djrc+", "n_targets": 2, "seed": 0, "feasible": True, "eta_total_db": 40.0, "min_snr_db": 9.0}]
    rows += [
        {"method": "optimal", "n_targets": 2, "seed": 0, "feasible": True, "eta_total_db": 50.0, "min_snr_db": 0.4}
    ]
    # layout 1: both at the edge; nobody is sacrificed
    rows += [{"method": "djrc+", "n_targets": 2, "seed": 1, "feasible": True, "eta_total_db": 45.0, "min_snr_db": 0.2}]
    rows += [
        {"method": "optimal", "n_targets": 2, "seed": 1, "feasible": True, "eta_total_db": 45.1, "min_snr_db": 0.1}
    ]
    # layout 2: djrc+ infeasible: it cannot show a sacrifice
    rows += [
        {"method": "djrc+", "n_targets": 2, "seed": 2, "feasible": False, "eta_total_db": 45.0, "min_snr_db": 20.0}
    ]
    rows += [
        {"method": "optimal", "n_targets": 2, "seed": 2, "feasible": True, "eta_total_db": 46.0, "min_snr_db": 0.0}
    ]
    table = _table(rows)
    by = {r.method: r for r in fairness_rows(table, "n_targets", 0.0)}
    assert (by["optimal"].at_edge, by["djrc+"].at_edge) == (3, 1)
    assert by["djrc+"].min_snr_db[0] == pytest.approx((9.0 + 0.2 + 20.0) / 3)
    found = sacrifices(table, "n_targets", 0.0)
    assert [(s.seed, s.method, s.optimum_min_db, s.method_min_db) for s in found] == [(0, "djrc+", 0.4, 9.0)]


def test_swarm_runtime_starts_clustered_victims_as_solve_does():
    from uavjrc.runtime import run_swarm

    sc = layout_scenario("clustered", 6, 2)  # one pair of victims closer than d_g
    assert close_pairs(np.column_stack([sc.targets, np.zeros(6)]), P.d_g_m)[0].size > 0
    swarm, clean = run_swarm(sc, "djrc+", round_timeout_s=10.0), solve(sc, "djrc+")
    np.testing.assert_allclose(swarm.deployment.uavs, clean.deployment.uavs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(swarm.deployment.fbs, clean.deployment.fbs, rtol=0, atol=1e-9)


def test_reproduce_solves_the_clustered_layouts(tmp_path):
    from uavjrc.experiments.reproduce import reproduce

    out = tmp_path / "run"
    reproduce(out, seeds=2, targets=[4], only=["fig4"], methods=["djrc+"], include_optimal=False, workers=1,
              progress=False, layouts="clustered")  # fmt: skip
    rows = Table.from_csv_text((out / "fig4.csv").read_text())
    for seed in (0, 1):
        answer = solve(layout_scenario("clustered", 4, seed), "djrc+")
        at = rows["seed"] == seed
        assert rows["objective"][at][0] == answer.objective
        assert rows["min_snr_db"][at][0] == least_snr_db(answer)
    assert (out / "fig4_fairness.png").stat().st_size > 0
    assert "Fairness: the least-served victim" in (out / "report.md").read_text()
