"""The runtime and the env take every option solve takes: the FBS objective and the target weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uavjrc import Scenario, load_scenario, solve
from uavjrc.cli import main
from uavjrc.runtime import run_swarm

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "victims.geojson"


def _same(swarm, ref) -> None:
    assert (swarm.status, swarm.iterations) == (ref.status, ref.iterations)
    np.testing.assert_allclose(swarm.uavs, ref.uavs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(swarm.gamma, ref.gamma, rtol=0, atol=1e-12)
    np.testing.assert_allclose(swarm.fbs, ref.fbs, rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def weighted(tmp_path_factory) -> Scenario:
    """The example victims imported: their weights are not uniform."""
    path = tmp_path_factory.mktemp("weighted") / "s.toml"
    assert main(["scenario", "import", str(EXAMPLE), "--out", str(path)]) == 0
    sc = load_scenario(path)
    assert np.ptp(sc.weights) > 0
    return sc


@pytest.mark.parametrize("objective", ["max_min_rate", pytest.param("least_power", marks=pytest.mark.slow)])
def test_swarm_djrc_takes_the_fbs_objective(objective):
    # main ignored it: the FBS ended 178 m from solve's, the UAVs 129 m
    sc = Scenario.random(8, 1)
    ref = solve(sc, "djrc", fbs_objective=objective)
    assert np.linalg.norm(ref.fbs - solve(sc, "djrc").fbs) > 1.0  # the objective matters here
    _same(run_swarm(sc, "djrc", fbs_objective=objective), ref)


@pytest.mark.parametrize(
    ("method", "options"),
    [("djrc+", {}), pytest.param("djrc", {"fbs_objective": "max_min_rate"}, marks=pytest.mark.slow)],
)
def test_swarm_takes_the_target_weights(weighted, method, options):
    # main ignored them for djrc+: the UAVs ended 0.079 m from solve's
    _same(run_swarm(weighted, method, round_timeout_s=10.0, **options), solve(weighted, method, **options))


def test_env_takes_the_fbs_objective():
    pytest.importorskip("pettingzoo")
    from uavjrc.env import parallel_env
    from uavjrc.solvers.djrc_swarm import HOLD, Broadcast, KdTreeSensor, StepConfig, UavState, uav_step

    sc = Scenario.random(6, 1)
    options = {"fbs_objective": "max_min_rate"}
    env = parallel_env(sc, max_steps=1000, **options)
    obs, _ = env.reset(seed=0)
    config, steps = StepConfig(0.05, 5.0, "straight"), 0
    while env.agents:
        table = np.array([obs[a] for a in env.possible_agents])
        own = UavState(table[:, :3], table[:, 3], table[:, 4:6], table[:, 6], np.arange(len(table)))
        decision = uav_step(
            own,
            Broadcast(table[0, 7:10], float(table[0, 10])),
            KdTreeSensor(own.position),
            sc.params,
            env.channel,
            config,
        )
        obs, *_ = env.step({a: int(decision.action[k]) for k, a in enumerate(env.possible_agents)})
        steps += 1
        if all(decision.action == HOLD):
            break
    ref = solve(sc, "djrc", **options)
    np.testing.assert_allclose(env.state.uavs.position, ref.uavs, atol=1e-9)
    np.testing.assert_allclose(env.state.fbs, ref.fbs, atol=1e-9)
    assert steps == ref.iterations


@pytest.mark.parametrize(
    ("method", "options", "status"),
    [
        ("djrc+", {"patience": 1, "stall_rtol": 0.5}, "converged"),  # the best feasible iterate stalls at once
        ("djrc+", {"max_iter": 20}, "max_iter"),
        ("djrc", {"max_iter": 4}, "max_iter"),
    ],
)
def test_swarm_stops_by_the_solvers_rules(method, options, status):
    # One set of stopping rules (uavjrc.solvers.stopping) for solve and the runtime's FBS.
    sc = Scenario.random(8, 2)
    ref = solve(sc, method, **options)
    assert ref.status == status and ref.iterations < solve(sc, method).iterations
    _same(run_swarm(sc, method, round_timeout_s=10.0, **options), ref)
