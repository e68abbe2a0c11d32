"""DJRC's swarm: what each UAV knows and hears, its decision, and one iteration of Algorithm 1 (docs/djrc.md).

Every array may lead with a layout axis (L, M, ...): nothing mixes two layouts, so each gets, bit for
bit, the iterations it gets alone.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from scipy.spatial import cKDTree

from ..core import model
from ..core.channel import ChannelModel
from ..core.numeric import Array
from ..core.params import Params
from ..core.system import System, check_layout_radius, close_pairs, layout_coordinates
from .common import FbsOptions, IterativeOptions
from .fbs import FbsOutcome
from .fbs_objectives import FbsView

HOLD, RAISE_GAMMA, MOVE = 0, 1, 2  # a1 = RAISE_GAMMA, a2 = MOVE


class DjrcOptions(IterativeOptions):
    """DJRC options (defaults chosen here; the paper gives none)."""

    max_iter: int = Field(1000, ge=0, description="T_m: most outer iterations")
    step_gamma: float = Field(0.05, gt=0, le=1, description="Delta_gamma: power split increment")
    step_move_m: float = Field(5.0, gt=0, description="Delta_r: move length of action a2 [m]")
    move: Literal["straight", "sphere"] = Field(
        "straight", description="a2 geometry: straight towards the FBS (eq. 20) or on a growing sphere"
    )


@dataclass(frozen=True)
class UavState:
    """Each UAV's own state; row m belongs to UAV m.

    For a batch of L layouts every array leads with the layout axis (L, M, ...)
    and ``ids`` numbers the UAVs of all layouts together (row-major, 0 .. L M - 1).

    Attributes
    ----------
    position, target : ndarray (M, 3), (M, 2)
        q_m and the assigned target (x_n, y_n) [m].
    gamma, rcs : ndarray (M,)
        Power split factor; target RCS [m^2].
    ids : ndarray (M,) of int
        Each UAV's identity (its index in the swarm), by which neighbours sense it.
    weight : ndarray (M,), optional
        Objective weight of the UAV's target (uniform when omitted).
    """

    position: Array
    gamma: Array
    target: Array
    rcs: Array
    ids: NDArray[np.intp]
    weight: Array | None = None

    def weights(self) -> Array:
        """The objective weights, uniform when none were given."""
        m = self.gamma.shape[-1]
        return np.full(self.gamma.shape, 1.0 / m) if self.weight is None else self.weight

    def rows(self, index: Any) -> UavState:
        """The UAVs ``index`` (any numpy index of the UAV axes), ids and weights kept."""
        fields = (self.position, self.gamma, self.target, self.rcs, self.ids, self.weights())
        return UavState(*(x[index] for x in fields))

    def take(self, rows: int | NDArray[np.intp]) -> UavState:
        """Layouts ``rows`` of a batch (an int: that layout as one swarm), their UAVs renumbered row-major from 0."""
        gamma, weight = self.gamma[rows], None if self.weight is None else self.weight[rows]
        ids = np.arange(gamma.size).reshape(gamma.shape)
        return UavState(self.position[rows], gamma, self.target[rows], self.rcs[rows], ids, weight)


@dataclass(frozen=True)
class Broadcast:
    """The FBS's message to every UAV: where it is and how much power it receives.

    Attributes
    ----------
    fbs : ndarray (3,) or (L, 3)
        FBS position L^h [m] (one per layout for a batch).
    total_received_w : float or ndarray (L,)
        Sum over UAVs of p^c g^T g_h^R h at the FBS [W]; a UAV subtracts its
        own contribution to get its interference.
    """

    fbs: Array
    total_received_w: float | Array


@runtime_checkable
class NeighbourSensor(Protocol):
    """Local sensing of other UAVs' current positions (for C3)."""

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        """Distance from each point (n, 3) [m] to the nearest UAV other than its owner (n,) [m];
        ``inf`` beyond ``radius`` [m] (only neighbours within it need be sensed)."""
        ...


class KdTreeSensor:
    """:class:`NeighbourSensor` of a whole swarm in one process: a k-d tree of its positions (M, 3) [m]; of
    (L, M, 3), L swarms, owners numbered row-major over all, each sensing its own swarm only."""

    def __init__(self, positions: Array):
        self._m = positions.shape[-2]
        flat = positions.reshape(-1, positions.shape[-1])
        # A batch of one is one swarm: its owners are its rows already.
        self._batch = positions.ndim == 3 and len(positions) > 1
        self._tree = cKDTree(layout_coordinates(flat, np.arange(len(flat)) // self._m) if self._batch else flat)

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        """As :meth:`NeighbourSensor.clearance`: a query of the tree within ``radius`` [m] only (local)."""
        if self._tree.n < 2:
            return np.full(len(points), np.inf)
        if self._batch:
            check_layout_radius(radius)
            points = layout_coordinates(points, owners // self._m)
        dist, idx = self._tree.query(points, k=2, distance_upper_bound=radius)
        return np.where(idx[:, 0] == owners, dist[:, 1], dist[:, 0])


@dataclass(frozen=True)
class Decision:
    """Outcome of :func:`uav_step` for every UAV: ``action`` HOLD (0), a1 (1) or a2 (2), ``stuck`` UAVs below R_min
    with neither action available, ``rate_bps`` each UAV's own rate before acting [bit/s]."""

    action: NDArray[np.int8]
    gamma: Array
    position: Array
    reward_a1: Array
    reward_a2: Array
    rate_bps: Array
    stuck: NDArray[np.bool_]


@dataclass(frozen=True)
class StepConfig:
    """Per-UAV rule settings, fixed for a run."""

    step_gamma: float
    step_move_m: float
    move: str

    @classmethod
    def from_options(cls, options: DjrcOptions) -> StepConfig:
        return cls(options.step_gamma, options.step_move_m, options.move)


def _reward(rate_now: Array, rate_new: Array, snr_now: Array, snr_new: Array) -> Array:
    """Reward (19); with r^t = 0 the rate term is +inf if the rate becomes positive, else 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(rate_now > 0, (rate_new - rate_now) / rate_now, np.where(rate_new > 0, np.inf, 0.0))
    return gain - (snr_now - snr_new) / snr_now


def _ground(target: Array) -> Array:
    """Targets (..., M, 2) as ground points (..., M, 3) [m]."""
    return np.concatenate([target, np.zeros((*target.shape[:-1], 1))], axis=-1)


def _per_layout(value: float | Array) -> Array:
    """A per-layout figure (a float, or (L,) for a batch) broadcast against (..., M) rows."""
    return np.asarray(value)[..., None]


def _move_towards(state: UavState, fbs: Array, config: StepConfig, params: Params) -> Array:
    """Action a2's destination: Delta_r towards the FBS, height kept d_h below it."""
    offset = fbs[..., None, :] - state.position
    dist = model.row_norm(offset)
    with np.errstate(invalid="ignore", divide="ignore"):
        new = state.position + config.step_move_m * offset / dist[..., None]
    if config.move == "sphere":
        # Same step, then onto the sphere around the target grown by exactly Delta_r.
        ground = _ground(state.target)
        radius = model.row_norm(state.position - ground) + config.step_move_m
        radial = new - ground
        new = ground + radial * (radius / model.row_norm(radial))[..., None]
    new[..., 2] = np.minimum(new[..., 2], fbs[..., 2, None] - params.d_h_m)
    return new


def uav_step(
    state: UavState,
    broadcast: Broadcast,
    sensor: NeighbourSensor,
    params: Params,
    channel: ChannelModel,
    config: StepConfig,
) -> Decision:
    """Every UAV below R_min scores a1 and a2 by reward (19) from its own state and the broadcast, and takes
    the better available one, ties to a1 (docs/reference.md §3.2-3.5; availability: docs/djrc.md)."""
    unit_power = params.full_power_received_w
    fbs = broadcast.fbs
    ground = _ground(state.target)
    gain_now = channel.gain(state.position - fbs[..., None, :], params)
    received = state.gamma * unit_power * gain_now
    interference_noise = np.maximum(_per_layout(broadcast.total_received_w) - received, 0.0) + params.comm_noise_w
    rate_now = model.rate_from_sinr(received / interference_noise, params)
    dist_now = model.row_norm(state.position - ground)
    snr_now = model.radar_snr(state.gamma, dist_now, state.rcs, params)
    system = System(params, channel)
    acting = ~system.meets_rate(rate_now)

    # a1: more comms power
    gamma_a1 = np.minimum(state.gamma + config.step_gamma, 1.0)
    received_a1 = gamma_a1 * unit_power * gain_now
    rate_a1 = model.rate_from_sinr(received_a1 / interference_noise, params)
    snr_a1 = model.radar_snr(gamma_a1, dist_now, state.rcs, params)
    ok_a1 = (state.gamma < 1.0) & system.in_radar_range(dist_now, model.radar_range(gamma_a1, state.rcs, params))

    # a2: move towards the FBS
    pos_a2 = _move_towards(state, fbs, config, params)
    dist_a2 = model.row_norm(pos_a2 - ground)
    received_a2 = state.gamma * unit_power * channel.gain(pos_a2 - fbs[..., None, :], params)
    rate_a2 = model.rate_from_sinr(received_a2 / interference_noise, params)
    snr_a2 = model.radar_snr(state.gamma, dist_a2, state.rcs, params)
    moved = model.row_norm(pos_a2 - state.position)
    in_range_a2 = system.in_radar_range(dist_a2, model.radar_range(state.gamma, state.rcs, params))
    ok_a2 = system.inside_box(pos_a2) & (moved > 1e-9) & in_range_a2
    check = acting & ok_a2  # neighbour sensing only where it can matter
    ok_a2[check] = system.separated(sensor.clearance(pos_a2[check], state.ids[check], params.d_g_m))

    reward_a1 = np.where(ok_a1, _reward(rate_now, rate_a1, snr_now, snr_a1), -np.inf)
    reward_a2 = np.where(ok_a2, _reward(rate_now, rate_a2, snr_now, snr_a2), -np.inf)
    choose_a1 = ok_a1 & (reward_a1 >= reward_a2)
    choose_a2 = ok_a2 & ~choose_a1
    action = np.where(acting & choose_a1, RAISE_GAMMA, np.where(acting & choose_a2, MOVE, HOLD)).astype(np.int8)
    return Decision(
        action=action,
        gamma=np.where(action == RAISE_GAMMA, gamma_a1, state.gamma),
        position=np.where((action == MOVE)[..., None], pos_a2, state.position),
        reward_a1=reward_a1,
        reward_a2=reward_a2,
        rate_bps=rate_now,
        stuck=acting & ~ok_a1 & ~ok_a2,
    )


def undo_close_moves(new: Array, movers: NDArray[np.bool_], d_g: float) -> NDArray[np.bool_]:
    """Movers whose simultaneous moves must be undone to keep C3: of each pair of destinations ``new`` [m]
    closer than ``d_g`` [m] the larger index goes back (one pass restores C3, docs/djrc.md); within layouts."""
    index = np.flatnonzero(movers)
    undo = np.zeros(movers.shape, dtype=bool)
    if len(index) < 2:
        return undo
    layout = index // movers.shape[-1] if movers.size > movers.shape[-1] else None  # one layout needs none
    pairs, _ = close_pairs(new.reshape(-1, 3)[index], d_g, layout)
    undo.reshape(-1)[index[pairs.max(axis=1)]] = True
    return undo


@dataclass(frozen=True)
class SwarmState:
    """Everything that changes between iterations (passed in, returned); for a batch ``fbs`` is (L, 3),
    ``n_stuck``, ``n_acted`` and ``fbs_trial_m`` [m] (L,), ``stuck`` an (L, M) mask; ``iteration`` is shared."""

    uavs: UavState
    fbs: Array
    iteration: int
    n_stuck: int | NDArray[np.intp] = 0
    stuck: tuple[int, ...] | NDArray[np.bool_] = ()
    n_acted: int | NDArray[np.intp] = 0
    fbs_trial_m: float | Array = float("inf")

    def take(self, rows: NDArray[np.intp]) -> SwarmState:
        """Layouts ``rows`` of a batch."""
        per_layout = (self.n_stuck, self.stuck, self.n_acted, self.fbs_trial_m)
        return SwarmState(
            self.uavs.take(rows), self.fbs[rows], self.iteration, *(np.asarray(v)[rows] for v in per_layout)
        )

    def layout(self, row: int) -> SwarmState:
        """Layout ``row`` of a batch as the state of one swarm (what :func:`swarm_step` would have made of it)."""
        stuck = np.flatnonzero(np.asarray(self.stuck)[row])
        return SwarmState(
            self.uavs.take(row),
            self.fbs[row],
            self.iteration,
            int(np.asarray(self.n_stuck)[row]),
            tuple(int(k) for k in stuck[:50]),
            int(np.asarray(self.n_acted)[row]),
            float(np.asarray(self.fbs_trial_m)[row]),
        )


def measure(state: SwarmState, params: Params, channel: ChannelModel) -> Broadcast:
    """What the FBS measures and broadcasts: its position and the total received power (one per layout)."""
    u = state.uavs
    unit = params.full_power_received_w
    gain = channel.gain(u.position - state.fbs[..., None, :], params)
    total = model.scalar(np.sum(u.gamma * unit * gain, axis=-1))
    return Broadcast(fbs=state.fbs.copy(), total_received_w=total)


@dataclass(frozen=True)
class Observation:
    """What the swarm learns in one iteration before deciding: the FBS's broadcast and the neighbour sensing."""

    broadcast: Broadcast
    sensor: NeighbourSensor


def observe(state: SwarmState, system: System) -> Observation:
    """Phase 1: the FBS measures and broadcasts; each UAV senses its neighbours (a k-d tree here)."""
    return Observation(measure(state, system.params, system.channel), KdTreeSensor(state.uavs.position))


def decide(state: SwarmState, observation: Observation, system: System, config: StepConfig) -> Decision:
    """Phase 2: every UAV's :func:`uav_step`, all at once, from what it observed."""
    return uav_step(state.uavs, observation.broadcast, observation.sensor, system.params, system.channel, config)


def fbs_ascent(
    uavs: UavState, fbs: Array, trial_m: Any, params: Params, channel: ChannelModel, options: FbsOptions
) -> FbsOutcome:
    """DJRC's FBS update (P2, or ``options.fbs_objective``) from ``fbs`` (3,) or (L, 3) [m] over the UAVs as they
    now are; ``trial_m`` is the step rule's state [m] from the last call (also the runtime's and the env's)."""
    view = FbsView(uavs.position, uavs.gamma, fbs, uavs.target, uavs.rcs, uavs.weights())
    return options.ascend(view, params, channel, trial_m, options.fbs_steps)


def apply(state: SwarmState, decision: Decision, system: System, options: DjrcOptions) -> SwarmState:
    """Phase 3: the moves, the explicit C3 repair round (:func:`undo_close_moves`), then the FBS update (P2)."""
    params = system.params
    movers = decision.action == MOVE
    undo = undo_close_moves(decision.position, movers, params.d_g_m)
    position = np.where(undo[..., None], state.uavs.position, decision.position)
    uavs = replace(state.uavs, position=position, gamma=decision.gamma)
    fbs = fbs_ascent(uavs, state.fbs, state.fbs_trial_m, params, system.channel, options)
    acted = np.count_nonzero(decision.action != HOLD, axis=-1) - np.count_nonzero(undo, axis=-1)
    n_stuck = np.count_nonzero(decision.stuck, axis=-1)
    return SwarmState(uavs, fbs.fbs, state.iteration + 1, n_stuck, decision.stuck, acted, fbs.trial_m)


def swarm_step(state: SwarmState, params: Params, channel: ChannelModel, options: DjrcOptions) -> SwarmState:
    """One DJRC iteration: :func:`observe`, :func:`decide`, :func:`apply`."""
    system = System(params, channel)
    observation = observe(state, system)
    return apply(state, decide(state, observation, system, StepConfig.from_options(options)), system, options)


@dataclass(frozen=True)
class Totals:
    """Figures checked after each iteration (vectorised, no per-UAV Python); (L,) arrays for a batch."""

    eta_total: float | Array
    rate_total_bps: float | Array
    n_satisfied: int | NDArray[np.intp]
    feasible: bool | NDArray[np.bool_]

    def take(self, rows: NDArray[np.intp]) -> Totals:
        """Layouts ``rows`` of a batch."""
        return Totals(*(np.asarray(v)[rows] for v in vars(self).values()))

    def layout(self, row: int) -> Totals:
        """Layout ``row`` of a batch, as :func:`totals` gives it for one swarm."""
        return Totals(*(kind(np.asarray(v)[row]) for kind, v in zip(_KINDS, vars(self).values(), strict=True)))

    @classmethod
    def stack(cls, rows: list[Totals]) -> Totals:
        """The totals of one-swarm runs as those of a batch."""
        columns = zip(*(vars(t).values() for t in rows), strict=True)
        return cls(*(np.array(c, dtype=k) for k, c in zip(_KINDS, columns, strict=True)))


#: The type of each field of :class:`Totals` for one swarm.
_KINDS = (float, float, int, bool)


def totals(state: SwarmState, params: Params, channel: ChannelModel) -> Totals:
    """eta_t, R_t, UAVs meeting R_min, and whether C1, C2 and the FBS margin hold (C3 and the box
    hold by construction; the answer is audited in full by :func:`uavjrc.core.evaluation.evaluate`)."""
    u, system = state.uavs, System(params, channel)
    rate = system.rates(u.position, u.gamma, state.fbs)
    dist = model.target_distance(u.position, u.target)
    snr = system.radar_snr(u.gamma, dist, u.rcs)
    ok_rate = system.meets_rate(rate)
    in_range = system.in_radar_range(dist, system.radar_range(u.gamma, u.rcs))
    if state.fbs.ndim == 1:  # one swarm: plain numbers, and the FBS margin only when it can matter
        feasible = bool(ok_rate.all() and in_range.all() and system.fbs_margin(state.fbs, u.position).all())
        return Totals(float(snr.sum()), float(rate.sum()), int(ok_rate.sum()), feasible)
    feasible = ok_rate.all(axis=-1) & in_range.all(axis=-1) & system.fbs_margin(state.fbs, u.position).all(axis=-1)
    return Totals(snr.sum(axis=-1), rate.sum(axis=-1), np.count_nonzero(ok_rate, axis=-1), feasible)


__all__ = [
    "HOLD",
    "MOVE",
    "RAISE_GAMMA",
    "Broadcast",
    "Decision",
    "DjrcOptions",
    "KdTreeSensor",
    "NeighbourSensor",
    "Observation",
    "StepConfig",
    "SwarmState",
    "Totals",
    "UavState",
    "apply",
    "decide",
    "fbs_ascent",
    "measure",
    "observe",
    "swarm_step",
    "totals",
    "uav_step",
    "undo_close_moves",
]
