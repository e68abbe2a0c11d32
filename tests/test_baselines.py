"""FROC and ORFC: the shared path geometry, the C3 repair, and the two baselines' defining properties."""

from __future__ import annotations

import numpy as np
import pytest

from test_audit import independent_verdict
from uavjrc import Scenario, solve
from uavjrc.core import model
from uavjrc.core.evaluation import close_pairs
from uavjrc.core.params import Params
from uavjrc.solvers.path_geometry import FbsPath, separate

SEEDS = range(8)
P = Params()


def _ground(result):
    targets = result.deployment.targets
    return np.column_stack([targets, np.zeros(len(targets))])


def _random_paths(rng, m=50):
    """Paths from above random targets to a random FBS at least d_h above them."""
    targets = rng.uniform(0, 1000, (m, 2))
    start = np.column_stack([targets, rng.uniform(P.d_g_m, 60.0, m)])
    fbs = np.array([*rng.uniform(0, 1000, 2), rng.uniform(70.0, 100.0)])
    return targets, FbsPath.towards(start, fbs, P)


def _sample(path, s_grid):
    """Path points for every s in ``s_grid``: (len(grid), M, 3)."""
    return np.stack([path.points(np.full(len(path.start), s)) for s in s_grid])


# --- path geometry ------------------------------------------------------------------------


def test_path_runs_from_start_to_below_the_fbs_with_height_capped():
    rng = np.random.default_rng(1)
    _, path = _random_paths(rng)
    m = len(path.start)
    np.testing.assert_allclose(path.points(np.zeros(m)), path.start)
    end = path.points(np.ones(m))
    np.testing.assert_allclose(end[:, :2], np.broadcast_to(path.fbs[:2], (m, 2)))
    np.testing.assert_allclose(end[:, 2], path.fbs[2] - P.d_h_m)
    pts = _sample(path, np.linspace(0, 1, 201))
    assert np.all(pts[..., 2] <= path.fbs[2] - P.d_h_m + 1e-9)
    # Before the knee the path is the straight line to the FBS.
    s = 0.5 * path.knee
    np.testing.assert_allclose(path.points(s), path.start + s[:, None] * (path.fbs - path.start), atol=1e-9)


def test_target_distance_grows_and_fbs_distance_shrinks_along_the_path():
    rng = np.random.default_rng(2)
    targets, path = _random_paths(rng)
    ground = np.column_stack([targets, np.zeros(len(targets))])
    pts = _sample(path, np.linspace(0, 1, 401))
    d_target = np.linalg.norm(pts - ground[None], axis=2)
    d_fbs = np.linalg.norm(pts - path.fbs, axis=2)
    assert np.all(np.diff(d_target, axis=0) >= -1e-9)
    assert np.all(np.diff(d_fbs, axis=0) <= 1e-9)


def test_exit_sphere_is_where_the_path_reaches_the_radius():
    rng = np.random.default_rng(3)
    targets, path = _random_paths(rng, 200)
    ground = np.column_stack([targets, np.zeros(len(targets))])
    radius = rng.uniform(60.0, 900.0, len(targets))
    s = path.exit_sphere(ground, radius)
    inside = s <= 1.0
    assert inside.any() and (~inside).any()  # both cases are exercised
    dist = model.row_norm(path.points(np.minimum(s, 1.0)) - ground)
    np.testing.assert_allclose(dist[inside], radius[inside], rtol=1e-9)
    # Where the path never reaches the radius, its end is still inside the sphere.
    assert np.all(dist[~inside] < radius[~inside])


def test_exit_sphere_handles_a_target_right_below_the_fbs():
    start = np.array([[500.0, 500.0, 40.0]])
    fbs = np.array([500.0, 500.0, 90.0])
    path = FbsPath.towards(start, fbs, P)
    ground = np.array([[500.0, 500.0, 0.0]])
    # Straight up: s is the share of the 50 m climb to the FBS; the cap (80 m) is at s = 0.8.
    assert path.exit_sphere(ground, np.array([60.0]))[0] == pytest.approx(20.0 / 50.0)
    assert np.isinf(path.exit_sphere(ground, np.array([500.0]))[0])  # never leaves: capped at the path end


def test_back_off_and_move_on_land_exactly_d_g_away():
    rng = np.random.default_rng(4)
    _, path = _random_paths(rng, 100)
    m = len(path.start)
    s = rng.uniform(0.2, 0.9, m)
    here = path.points(s)
    centres = here + rng.normal(0.0, 10.0, (m, 3))  # a neighbour within d_g of each UAV
    back = path.back_off(s, centres, P.d_g_m)
    on = path.move_on(s, centres, P.d_g_m)
    assert np.all(back <= s) and np.all(on >= s)
    for new in (back, on):
        dist = model.row_norm(path.points(new) - centres)
        moved = (new > 0) & (new < 1)
        np.testing.assert_allclose(dist[moved], P.d_g_m, rtol=1e-9)
    # back_off is the *largest* clear point below s: a little further along is inside again.
    ok = back > 1e-3
    nudged = np.where(ok, back + 1e-6, back)
    assert np.all(model.row_norm(path.points(nudged) - centres)[ok] < P.d_g_m)


def test_separate_restores_c3_by_yielding_the_larger_index():
    # Six UAVs from a ring of targets all heading for the point below one FBS.
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    targets = np.column_stack([500 + 300 * np.cos(angles), 500 + 300 * np.sin(angles)])
    start = np.column_stack([targets, np.full(6, P.d_g_m)])
    path = FbsPath.towards(start, np.array([500.0, 500.0, 50.0]), P)
    s = np.ones(6)
    assert len(close_pairs(path.points(s), P.d_g_m)[0]) == 15  # all at one point
    back = separate(path, s, P.d_g_m, forward=False)
    assert back.unresolved == []
    assert len(close_pairs(path.points(back.s), P.d_g_m)[0]) == 0
    assert back.s[0] == 1.0 and not back.yielded[0]  # the lowest index keeps its place
    assert back.yielded[1:].all() and np.all(back.s[1:] < 1.0)


def test_separate_forward_only_moves_towards_the_fbs():
    angles = np.array([0.0, 0.01, 0.02])  # nearly the same bearing: the paths run side by side
    targets = np.column_stack([500 + 300 * np.cos(angles), 500 + 300 * np.sin(angles)])
    start = np.column_stack([targets, np.full(3, P.d_g_m)])
    path = FbsPath.towards(start, np.array([500.0, 500.0, 50.0]), P)
    s = np.full(3, 0.3)
    assert len(close_pairs(path.points(s), P.d_g_m)[0]) == 3
    sep = separate(path, s, P.d_g_m, forward=True)
    assert sep.unresolved == []
    assert len(close_pairs(path.points(sep.s), P.d_g_m)[0]) == 0
    assert sep.s[0] == 0.3 and np.all(sep.s[1:] > 0.3)  # UAV 0 keeps its place, 1 and 2 move on
    assert sep.yielded.tolist() == [False, True, True]


# --- FROC ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_froc_passes_the_independent_audit_and_uavs_sit_at_radar_range(seed):
    r = solve(Scenario.random(6, seed), "froc")
    ev = r.evaluation
    assert (r.status == "converged") == r.feasible or r.status == "max_iter"
    assert np.all(r.gamma == 0.5)
    capped, yielded = set(r.info["capped_uavs"]), set(r.info["yielded_uavs"])
    free = [m for m in range(6) if m not in capped | yielded]
    np.testing.assert_allclose(ev.target_distance_m[free], ev.radar_range_m[free], rtol=1e-6)
    end = r.fbs - np.array([0.0, 0.0, r.params.d_h_m])
    for m in capped - yielded:  # capped and not yielded: at the path end below the FBS
        np.testing.assert_allclose(r.uavs[m], end, atol=1e-6)
    assert np.all(ev.target_distance_m <= ev.radar_range_m * (1 + 1e-9))  # C1 always holds for FROC
    if not r.feasible:
        assert r.status in ("infeasible", "max_iter")
        assert r.violations[0].constraint in r.message or r.status == "max_iter"


def test_froc_without_separation_reports_capped_uavs_colliding():
    r = solve(Scenario.random(6, 2), "froc", separate=False)
    assert len(r.info["capped_uavs"]) >= 2
    assert r.status == "infeasible" and not r.feasible
    assert any(v.constraint == "C3" for v in r.violations)
    assert "C3" in r.message and "capped" in r.message


def test_froc_gamma_fixed_is_honoured_and_full_comms_leaves_no_radar():
    sc = Scenario.random(4, 5)
    r = solve(sc, "froc", gamma_fixed=0.25)
    assert np.all(r.gamma == 0.25)
    r1 = solve(sc, "froc", gamma_fixed=1.0)
    assert r1.status == "infeasible"
    assert sorted(r1.info["out_of_range_uavs"]) == [0, 1, 2, 3]
    assert "C1" in r1.message and "gamma_fixed" in r1.message


@pytest.mark.parametrize("method", ["froc", "orfc"])
def test_answer_is_the_placement_for_the_final_fbs(method):
    r = solve(Scenario.random(6, 0), method)
    assert r.fbs[2] - r.uavs[:, 2].max() >= r.params.d_h_m - 1e-9
    assert len(r.history) == r.iterations + 1
    np.testing.assert_allclose(r.history.fbs[-1], r.fbs)
    np.testing.assert_allclose(r.history.uavs[-1], r.uavs)
    assert r.history.eta_total[-1] == pytest.approx(r.eta_total)
    start = np.column_stack([r.deployment.targets, np.full(6, r.params.d_g_m)])
    np.testing.assert_allclose(FbsPath.towards(start, r.fbs, r.params).points(np.array(r.info["path_s"])), r.uavs)


# --- ORFC ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_orfc_moved_uavs_meet_r_min_with_equality(seed):
    r = solve(Scenario.random(6, seed), "orfc")
    ev = r.evaluation
    rmin = r.params.rate_min_bps
    moved = r.info["moved_uavs"]
    assert moved, "a layout where no UAV moves would not test the bisection"
    ratio = ev.rate_bps[moved] / rmin - 1.0
    assert np.all(ratio >= -1e-9) and np.all(ratio <= 1e-6)
    # Every UAV meets R_min (reachable ones), moved or not.
    reachable = [m for m in range(6) if m not in r.info["unreachable_uavs"]]
    assert np.all(ev.rate_bps[reachable] >= rmin * (1 - 1e-9))
    if r.status == "converged":
        assert r.feasible


@pytest.mark.parametrize("seed", [0, 3])
def test_orfc_point_is_the_closest_to_the_target_meeting_r_min(seed):
    r = solve(Scenario.random(6, seed), "orfc")
    start = np.column_stack([r.deployment.targets, np.full(6, r.params.d_g_m)])
    path = FbsPath.towards(start, r.fbs, r.params)
    s = np.asarray(r.info["path_s"])
    np.testing.assert_allclose(path.points(s), r.uavs, atol=1e-9)
    moved = r.info["moved_uavs"]
    # Stepping each moved UAV back by 1e-6 of its path (others held) drops it below R_min.
    for m in moved:
        uavs = r.uavs.copy()
        back = s.copy()
        back[m] -= 1e-6
        uavs[m] = path.points(back)[m]
        rate = model.rates(uavs, r.gamma, r.fbs, r.params)
        assert rate[m] < r.params.rate_min_bps


def test_orfc_reports_unreachable_uavs():
    sc = Scenario.random(3, 1).with_params(rate_min_bps=5e8)
    r = solve(sc, "orfc")
    assert sorted(r.info["unreachable_uavs"]) == [0, 1, 2]
    assert r.status == "infeasible" and not r.feasible
    assert "cannot reach R_min" in r.message and "C2" in r.message


def test_orfc_stops_at_max_iter_when_not_at_a_fixed_point():
    r = solve(Scenario.random(6, 0), "orfc", max_iter=1)
    assert r.status == "max_iter"
    assert "max_iter" in r.message
    assert r.iterations == 1


def test_orfc_interference_fixed_point_holds():
    """At the answer, re-running the bisection with the final interference moves nobody."""
    from uavjrc.solvers.orfc import RatePath

    sc = Scenario.random(6, 3)
    r = solve(sc, "orfc")
    start = np.column_stack([sc.targets, np.full(6, sc.params.d_g_m)])
    path = FbsPath.towards(start, r.fbs, sc.params)
    unit = model.received_power(r.gamma, 1.0, sc.params)
    received = unit * model.channel_gain(r.uavs, r.fbs, sc.params)
    need = sc.params.sinr_min * (received.sum() - received + sc.params.comm_noise_w)
    s, _ = RatePath.of(path, unit, sc.params, model.PAPER_CHANNEL).smallest(need)
    moved = r.info["moved_uavs"]
    np.testing.assert_allclose(s[moved], np.asarray(r.info["path_s"])[moved], atol=1e-8)


def test_baselines_scale_without_python_loops_over_uavs():
    import time

    sc = Scenario.random(400, 0)
    t0 = time.perf_counter()
    for method in ("froc", "orfc"):
        r = solve(sc, method, max_iter=3)
        assert r.uavs.shape == (400, 3)
    assert time.perf_counter() - t0 < 20.0


@pytest.mark.parametrize("method", ["froc", "orfc"])
def test_crowded_targets_start_in_layers_and_are_reported(method):
    # Three targets at one spot: layers at 40 and 80 m, the third has no layer below H_max - d_h = 90 m.
    sc = Scenario(np.array([[500.0, 500.0], [500.0, 500.0], [500.0, 500.0], [700.0, 600.0]]))
    r = solve(sc, method)
    assert r.info["start_unresolved_uavs"] == [2]
    assert "too crowded" in r.message
    assert r.feasible == independent_verdict(r)
