"""The PettingZoo interface: API and seed tests, DJRC's policy through the env, speed."""

from __future__ import annotations

import time

import numpy as np
import pytest

pettingzoo = pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

from uavjrc import Scenario, solve  # noqa: E402
from uavjrc.core.model import rates  # noqa: E402
from uavjrc.env import OBSERVATION_FIELDS, parallel_env  # noqa: E402
from uavjrc.solvers.djrc_swarm import HOLD, Broadcast, KdTreeSensor, StepConfig, UavState, uav_step  # noqa: E402


@pytest.mark.parametrize("actions", ["discrete", "continuous"])
def test_pettingzoo_api(actions):
    parallel_api_test(parallel_env(Scenario.random(5, 0), actions=actions, max_steps=60), num_cycles=100)


@pytest.mark.parametrize("actions", ["discrete", "continuous"])
def test_pettingzoo_seed(actions):
    parallel_seed_test(lambda: parallel_env(Scenario.random(5, 0), actions=actions, max_steps=60), num_cycles=60)


def test_djrc_policy_through_the_env_reproduces_solve():
    # The paper's policy, fed only the observation vector, drives the env to DJRC's deployment.
    sc = Scenario.random(6, 1)
    env = parallel_env(sc, max_steps=1000)
    obs, _ = env.reset(seed=0)
    p, config = sc.params, StepConfig(0.05, 5.0, "straight")
    steps = 0
    while env.agents:
        table = np.array([obs[a] for a in env.possible_agents])
        f = dict(zip(OBSERVATION_FIELDS, table.T, strict=True))
        own = UavState(table[:, :3], f["gamma"], table[:, 4:6], f["rcs_m2"], np.arange(len(table)))
        broadcast = Broadcast(table[0, 7:10], float(f["total_received_w"][0]))
        decision = uav_step(own, broadcast, KdTreeSensor(own.position), p, env.channel, config)
        obs, *_ = env.step({a: int(decision.action[k]) for k, a in enumerate(env.possible_agents)})
        steps += 1
        if all(decision.action == HOLD):
            break
    ref = solve(sc, "djrc")
    np.testing.assert_allclose(env.state.uavs.position, ref.uavs, atol=1e-9)
    np.testing.assert_allclose(env.state.uavs.gamma, ref.gamma, atol=1e-12)
    assert steps == ref.iterations


def test_reward_is_equation_19_and_termination_when_feasible():
    sc = Scenario.random(3, 5)
    env = parallel_env(sc, reward_cap=1e9)
    env.reset()
    env.state.uavs.gamma[:] = 0.5  # a positive rate, so (19) is finite
    before = env.state
    u, p = before.uavs, sc.params
    r_before = rates(u.position, u.gamma, before.fbs, p, env.channel)
    _, rewards, terms, _, _ = env.step({"uav_0": 1, "uav_1": 0, "uav_2": 0})
    # a1 for UAV 0 alone: its own view keeps the others' broadcast power, so (19) is
    # (r_new - r)/r - (eta - eta_new)/eta with eta proportional to 1 - gamma
    interference = sum(
        0.5 * p.full_power_received_w * env.channel.gain(u.position[k : k + 1] - before.fbs, p)[0] for k in (1, 2)
    )
    own_new = 0.55 * p.full_power_received_w * env.channel.gain(u.position[:1] - before.fbs, p)[0]
    r_new = p.bandwidth_comm_hz * np.log2(1 + own_new / (interference + p.comm_noise_w))
    expected = (r_new - r_before[0]) / r_before[0] - (0.5 - 0.45) / 0.5
    assert rewards["uav_0"] == pytest.approx(expected, rel=1e-9)
    assert rewards["uav_1"] == 0.0 and rewards["uav_2"] == 0.0
    assert not any(terms.values())


def test_random_rollout_is_fast():
    env = parallel_env(Scenario.random(10, 0), max_steps=10_000)
    env.reset(seed=1)
    started = time.perf_counter()
    for _ in range(100):
        if not env.agents:
            env.reset()
        env.step({a: env.action_space(a).sample() for a in env.agents})
    assert time.perf_counter() - started < 1.0


def test_env_takes_the_scenario_channel() -> None:
    base = Scenario.random(4, 0)
    suburban = Scenario(base.targets, base.params, channel={"name": "elevation", "environment": "suburban"})
    env = parallel_env(suburban)
    assert (env.channel.name, env.channel.a, env.channel.b) == ("elevation", 4.88, 0.43)
    assert parallel_env(suburban, channel="fixed").channel.name == "fixed"
