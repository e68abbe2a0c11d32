"""A PettingZoo ``ParallelEnv`` of the DJRC swarm: one agent per UAV (needs the ``rl`` extra).

::

    from uavjrc import Scenario
    from uavjrc.env import parallel_env

    env = parallel_env(Scenario.random(10, seed=0))
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

* **Observations** are what :func:`uavjrc.solvers.djrc_swarm.uav_step` sees, one
  vector per UAV (float64): own position x, y, h [m], gamma, target x, y
  [m], target RCS [m^2]; the FBS broadcast: FBS x, y, h [m] and total
  received power [W]; and the neighbour sensing of C3: the clearance [m] at
  the destination of action a2, capped at d_g (d_g means clear).
* **Actions** are the paper's: ``0`` hold, ``1`` a1 (gamma += Delta_gamma),
  ``2`` a2 (move Delta_r towards the FBS), with DJRC's availability rules (an
  unavailable action holds). ``actions="continuous"`` takes
  (Delta gamma, Delta x, Delta y, Delta h) within +-(Delta_gamma, Delta_r).
* **Reward** is the paper's (19) for the action taken: relative rate gain
  minus relative radar-SNR loss, from the UAV's own view (rates with the
  other UAVs' power as broadcast); 0 for holding. The +inf of a first
  positive rate is clipped to ``reward_cap``.
* **Termination**: every agent terminates when every constraint holds;
  **truncation** after ``max_steps``.

After all UAVs act, simultaneous moves that end closer than d_g are undone
(DJRC's rule) and the FBS solves P2, as in one DJRC iteration.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from ..core import model
from ..core.channel import ChannelModel, make_channel
from ..core.numeric import Array
from ..core.system import System
from ..scenario.scenario import Scenario
from ..solvers.common import initial_fbs, start_positions
from ..solvers.djrc_swarm import (
    MOVE,
    RAISE_GAMMA,
    DjrcOptions,
    KdTreeSensor,
    StepConfig,
    SwarmState,
    UavState,
    _move_towards,
    _reward,
    fbs_ascent,
    measure,
    totals,
    uav_step,
    undo_close_moves,
)

OBSERVATION_FIELDS = (
    "x_m",
    "y_m",
    "h_m",
    "gamma",
    "target_x_m",
    "target_y_m",
    "rcs_m2",
    "fbs_x_m",
    "fbs_y_m",
    "fbs_h_m",
    "total_received_w",
    "clearance_m",
)


def parallel_env(
    scenario: Scenario,
    *,
    actions: Literal["discrete", "continuous"] = "discrete",
    max_steps: int = 200,
    reward_cap: float = 10.0,
    channel: str | ChannelModel | None = None,
    **options: Any,
) -> SwarmEnv:
    """The swarm of ``scenario`` as a PettingZoo ParallelEnv (``options``: DJRC's, e.g. ``step_gamma``)."""
    return SwarmEnv(scenario, actions=actions, max_steps=max_steps, reward_cap=reward_cap, channel=channel, **options)


class SwarmEnv(ParallelEnv):
    """One agent ``uav_<m>`` per UAV; see :mod:`uavjrc.env`."""

    metadata = {"name": "uavjrc_swarm_v0", "render_modes": []}  # noqa: RUF012 (PettingZoo's class attribute)

    def __init__(
        self,
        scenario: Scenario,
        *,
        actions: Literal["discrete", "continuous"] = "discrete",
        max_steps: int = 200,
        reward_cap: float = 10.0,
        channel: str | ChannelModel | None = None,
        **options: Any,
    ):
        if actions not in ("discrete", "continuous"):
            raise ValueError(f"actions must be 'discrete' or 'continuous', got {actions!r}")
        self.scenario = scenario
        self.params = scenario.params
        self.channel = scenario.channel if channel is None else make_channel(channel)
        self.options = DjrcOptions.parse(options)
        self.config = StepConfig(self.options.step_gamma, self.options.step_move_m, self.options.move)
        self.continuous = actions == "continuous"
        self.max_steps = max_steps
        self.reward_cap = reward_cap
        self.possible_agents = [f"uav_{m}" for m in range(scenario.n_targets)]
        self.agents: list[str] = []
        self._observation_spaces = {a: self._observation_space() for a in self.possible_agents}
        self._action_spaces = {a: self._action_space() for a in self.possible_agents}
        self.render_mode = None

    # --- spaces ---------------------------------------------------------------------------
    def _observation_space(self) -> spaces.Box:
        p = self.params
        lo = [p.x_min_m, p.y_min_m, 0.0, 0.0, p.x_min_m, p.y_min_m, 0.0, p.x_min_m, p.y_min_m, 0.0, 0.0, 0.0]
        hi = [p.x_max_m, p.y_max_m, p.h_max_m, 1.0, p.x_max_m, p.y_max_m, np.inf]
        hi += [p.x_max_m, p.y_max_m, p.h_max_m, np.inf, p.d_g_m]
        return spaces.Box(np.array(lo), np.array(hi), dtype=np.float64)

    def _action_space(self) -> spaces.Space:
        if not self.continuous:
            return spaces.Discrete(3)
        o = self.options
        bound = np.array([o.step_gamma, o.step_move_m, o.step_move_m, o.step_move_m])
        return spaces.Box(-bound, bound, dtype=np.float64)

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    # --- episode -----------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """The paper's start (Algorithm 1 lines 1-2); ``seed`` seeds the spaces' samplers."""
        sc = self.scenario
        positions, _ = start_positions(sc.targets, self.params)
        uavs = UavState(positions, np.zeros(sc.n_targets), sc.targets, sc.rcs, np.arange(sc.n_targets), sc.weights)
        self.state = SwarmState(uavs, initial_fbs(sc.targets, positions[:, 2], self.params), 0)
        self.trial_m = float("inf")
        self.steps = 0
        self.agents = list(self.possible_agents)
        if seed is not None:
            for k, agent in enumerate(self.possible_agents):
                self._action_spaces[agent].seed(seed + k)
                self._observation_spaces[agent].seed(seed + k)
        obs = self._observe()
        return obs, {a: {} for a in self.agents}

    def _broadcast_and_a2(self) -> tuple[Any, Array, Array]:
        """The broadcast, the a2 destinations and the sensed clearance at them [m]."""
        u = self.state.uavs
        broadcast = measure(self.state, self.params, self.channel)
        destination = _move_towards(u, broadcast.fbs, self.config, self.params)
        clearance = KdTreeSensor(u.position).clearance(destination, u.ids, self.params.d_g_m)
        return broadcast, destination, clearance

    def _observe(self) -> dict[str, Array]:
        u = self.state.uavs
        broadcast, _, clearance = self._broadcast_and_a2()
        m = len(u.gamma)
        table = np.column_stack(
            [
                u.position,
                u.gamma,
                u.target,
                u.rcs,
                np.broadcast_to(broadcast.fbs, (m, 3)),
                np.full(m, broadcast.total_received_w),
                np.minimum(clearance, self.params.d_g_m),
            ]
        )
        return {agent: table[k] for k, agent in enumerate(self.possible_agents) if agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """All UAVs act at once; C3 repair of moves; FBS update P2; reward (19) per UAV."""
        if not self.agents:
            return {}, {}, {}, {}, {}
        u, p = self.state.uavs, self.params
        broadcast, destination, clearance = self._broadcast_and_a2()
        if self.continuous:
            gamma, position, reward, moved = self._continuous(actions, broadcast)
        else:
            gamma, position, reward, moved = self._discrete(actions, broadcast, destination, clearance)
        undo = undo_close_moves(position, moved, p.d_g_m)
        position = np.where(undo[:, None], u.position, position)
        uavs = replace(u, position=position, gamma=gamma)
        fbs = fbs_ascent(uavs, self.state.fbs, self.trial_m, p, self.channel, self.options)
        self.trial_m = fbs.trial_m
        self.state = SwarmState(uavs, fbs.fbs, self.state.iteration + 1)
        self.steps += 1
        done = totals(self.state, p, self.channel).feasible
        truncated = self.steps >= self.max_steps and not done
        obs = self._observe()
        rewards = {a: float(np.minimum(reward[k], self.reward_cap)) for k, a in enumerate(self.possible_agents)}
        infos = {a: {"undone": bool(undo[k])} for k, a in enumerate(self.possible_agents)}
        terminations = dict.fromkeys(self.agents, done)
        truncations = dict.fromkeys(self.agents, truncated)
        keep = set(self.agents)
        rewards = {a: r for a, r in rewards.items() if a in keep}
        infos = {a: i for a, i in infos.items() if a in keep}
        if done or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _chosen(self, actions: dict[str, Any]) -> NDArray[np.int64]:
        return np.array([int(actions.get(a, 0)) for a in self.possible_agents])

    def _discrete(self, actions: dict[str, Any], broadcast: Any, destination: Array, clearance: Array):
        u, p = self.state.uavs, self.params
        chosen = self._chosen(actions)
        # uav_step scores both actions for every UAV (availability but C3, which it senses only for
        # UAVs below R_min); the clearance sensed here completes a2's availability.
        decision = uav_step(u, broadcast, _Clear(), p, self.channel, self.config)
        ok_a1 = decision.reward_a1 > -np.inf
        ok_a2 = (decision.reward_a2 > -np.inf) & System(p, self.channel).separated(clearance)
        raise_gamma = (chosen == RAISE_GAMMA) & ok_a1
        move = (chosen == MOVE) & ok_a2
        gamma = np.where(raise_gamma, np.minimum(u.gamma + self.config.step_gamma, 1.0), u.gamma)
        position = np.where(move[:, None], destination, u.position)
        reward = np.where(raise_gamma, decision.reward_a1, np.where(move, decision.reward_a2, 0.0))
        return gamma, position, reward, move

    def _continuous(self, actions: dict[str, Any], broadcast: Any):
        u, p = self.state.uavs, self.params
        step = np.array([self._action_spaces[a].high for a in self.possible_agents])
        raw = np.array([np.asarray(actions.get(a, np.zeros(4)), dtype=float) for a in self.possible_agents])
        delta = np.clip(raw, -step, step)
        gamma = np.clip(u.gamma + delta[:, 0], 0.0, 1.0)
        position = u.position + delta[:, 1:]
        position[:, 2] = np.minimum(position[:, 2], broadcast.fbs[2] - p.d_h_m)
        distance = model.target_distance(position, u.target)
        moved = model.row_norm(position - u.position) > 1e-9
        clearance = KdTreeSensor(u.position).clearance(position, u.ids, p.d_g_m)
        system = System(p, self.channel)
        ok = (
            system.inside_box(position)
            & system.in_radar_range(distance, model.radar_range(gamma, u.rcs, p))
            & (~moved | system.separated(clearance))
        )
        gamma = np.where(ok, gamma, u.gamma)
        position = np.where(ok[:, None], position, u.position)
        rate_now, snr_now = self._own_view(u.position, u.gamma, broadcast)
        rate_new, snr_new = self._own_view(position, gamma, broadcast, own_now=(u.position, u.gamma))
        reward = np.where(ok, _reward(rate_now, rate_new, snr_now, snr_new), 0.0)
        return gamma, position, np.nan_to_num(reward, nan=0.0), ok & moved

    def _own_view(self, position: Array, gamma: Array, broadcast: Any, own_now: tuple | None = None):
        """Each UAV's own rate [bit/s] and radar SNR at (position, gamma), interference as broadcast."""
        u, p = self.state.uavs, self.params
        unit = p.full_power_received_w
        pos_now, gamma_now = own_now or (position, gamma)
        received_now = gamma_now * unit * self.channel.gain(pos_now - broadcast.fbs, p)
        interference_noise = np.maximum(broadcast.total_received_w - received_now, 0.0) + p.comm_noise_w
        received = gamma * unit * self.channel.gain(position - broadcast.fbs, p)
        rate = model.rate_from_sinr(received / interference_noise, p)
        snr = model.radar_snr(gamma, model.target_distance(position, u.target), u.rcs, p)
        return rate, snr

    def close(self) -> None:
        pass


class _Clear:
    """Neighbour sensing that reads clear: the env senses C3 itself, for every UAV."""

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        return np.full(len(points), np.inf)


__all__ = ["OBSERVATION_FIELDS", "SwarmEnv", "parallel_env"]
