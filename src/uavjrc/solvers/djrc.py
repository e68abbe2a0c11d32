"""DJRC, the paper's Algorithm 1, with the decisions of docs/reference.md §3.

The algorithm is split the way it would run in the air:

* :class:`UavState` is what each UAV knows of itself (row m of every array
  is UAV m's own data); :class:`Broadcast` is what the FBS sends to all;
  a :class:`NeighbourSensor` (a protocol; :class:`KdTreeSensor` here) is
  the local collision-avoidance sensing of nearby UAVs, the one thing
  beyond the broadcast a UAV uses (for C3).
* :func:`uav_step` is the UAV-side decision. It is written row-wise: no
  operation mixes rows, so UAV m's decision depends on its own row, the
  broadcast and its neighbour sensing only (the tests check this).
* :func:`swarm_step` is one iteration ``state -> state`` in three phases:
  :func:`observe` (the FBS measures and broadcasts, each UAV senses its
  neighbours), :func:`decide` (every UAV's :func:`uav_step` from what it
  was told) and :func:`apply` (the moves, the explicit C3 repair round that
  undoes simultaneous moves ending too close, then the FBS update P2). A
  distributed runtime replaces :func:`observe` by messages.
* :class:`DJRC` drives it, pymoo style: ``while has_next(): next()``.

Every step is O(M) numpy work plus O(M log M) k-d tree queries.

Batches: every array may lead with a layout axis, (L, M, ...) for L
independent layouts of M UAVs each (:meth:`DJRC.run_batch`). Nothing mixes
layouts: the FBS's sums are per-layout reductions, the neighbour sensing and
the C3 repair search one k-d tree in which layouts lie far apart
(:func:`uavjrc.core.system.layout_coordinates`), and the FBS update is the
batched ascent (:func:`~uavjrc.solvers.fbs.optimise_fbs_batch`). So each
layout gets, bit for bit, the iterations it gets alone.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from scipy.spatial import cKDTree

from ..core import model
from ..core.channel import ChannelModel
from ..core.evaluation import Deployment
from ..core.numeric import Array
from ..core.params import Params
from ..core.system import System, check_layout_radius, close_pairs, layout_coordinates
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from . import register
from .common import FbsOptions, Iterate, IterativeSolver, Style, initial_fbs, start_positions
from .fbs import FbsOutcome, optimise_fbs, optimise_fbs_batch
from .fbs_objectives import FbsView, batch_capable

HOLD, RAISE_GAMMA, MOVE = 0, 1, 2  # a1 = RAISE_GAMMA, a2 = MOVE


class DjrcOptions(FbsOptions):
    """DJRC options (defaults chosen here; the paper gives none)."""

    max_iter: int = Field(1000, ge=0, description="T_m: most outer iterations")
    step_gamma: float = Field(0.05, gt=0, le=1, description="Delta_gamma: power split increment")
    step_move_m: float = Field(5.0, gt=0, description="Delta_r: move length of action a2 [m]")
    move: Literal["straight", "sphere"] = Field(
        "straight", description="a2 geometry: straight towards the FBS (eq. 20) or on a growing sphere"
    )
    history: Literal["auto", "full", "totals"] = Field(
        "auto", description="per-iteration record: full state, totals only, or auto (full up to 1000 UAVs)"
    )


# --- what a UAV knows and hears --------------------------------------------------------


@dataclass(frozen=True)
class UavState:
    """Each UAV's own state; row m belongs to UAV m.

    For a batch of L layouts every array leads with the layout axis (L, M, ...)
    and ``ids`` numbers the UAVs of all layouts together (row-major, 0 .. L M - 1).

    Attributes
    ----------
    position : ndarray (M, 3)
        q_m [m].
    gamma : ndarray (M,)
        Power split factor.
    target : ndarray (M, 2)
        Assigned target (x_n, y_n) [m].
    rcs : ndarray (M,)
        Target RCS [m^2].
    ids : ndarray (M,) of int
        Each UAV's identity (its index in the swarm), by which neighbours
        sense it.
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

    def take(self, rows: NDArray[np.intp]) -> UavState:
        """Layouts ``rows`` of a batch, their UAVs renumbered 0 .. len(rows) M - 1."""
        weight = None if self.weight is None else self.weight[rows]
        m = self.gamma.shape[-1]
        ids = np.arange(len(rows) * m).reshape(len(rows), m)
        return UavState(self.position[rows], self.gamma[rows], self.target[rows], self.rcs[rows], ids, weight)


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
        """Distance from each point (n, 3) [m] to the nearest UAV other than its owner (n,) [m].

        Only neighbours within ``radius`` [m] need be sensed; a farther one
        reads as ``inf``.
        """
        ...


class KdTreeSensor:
    """:class:`NeighbourSensor` of a whole swarm in one process, via a k-d tree of its positions (M, 3) [m].

    Positions (L, M, 3) are L independent swarms (a batch): owners are then
    numbered row-major over all of them and each point senses its owner's
    swarm only (:func:`uavjrc.core.system.layout_coordinates`).
    """

    def __init__(self, positions: Array):
        self._m = positions.shape[-2]
        self._batch = positions.ndim == 3
        if self._batch:
            flat = positions.reshape(-1, 3)
            self._tree = cKDTree(layout_coordinates(flat, np.arange(len(flat)) // self._m))
        else:
            self._tree = cKDTree(positions)

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        """Distance from each point to the nearest UAV other than its owner [m].

        Only neighbours within ``radius`` are sensed (a farther one reads as
        ``inf``), which is all that C3 needs and keeps the query local.
        """
        if self._tree.n < 2:
            return np.full(len(points), np.inf)
        if self._batch:
            check_layout_radius(radius)
            points = layout_coordinates(points, owners // self._m)
        dist, idx = self._tree.query(points, k=2, distance_upper_bound=radius)
        return np.where(idx[:, 0] == owners, dist[:, 1], dist[:, 0])


@dataclass(frozen=True)
class Decision:
    """Outcome of :func:`uavjrc.solvers.djrc.uav_step` for every UAV (rows as in :class:`UavState`).

    ``action`` is HOLD (0), a1 (1) or a2 (2); ``stuck`` marks UAVs below
    R_min with neither action available; ``rate_bps`` is the rate each UAV
    computed for itself before acting.
    """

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
    """Every UAV decides its action from its own state and the broadcast (docs/reference.md §3.2-3.5).

    Only UAVs below R_min act. Each scores a1 (gamma += Delta_gamma) and a2
    (move Delta_r towards the FBS) with reward (19), computing its would-be
    rate with the other UAVs' received power as broadcast. An action is
    unavailable when it cannot be taken (gamma = 1; a move that would leave
    the area, end closer than d_g to another UAV, or not move at all) or when
    it would break the UAV's radar-range constraint C1. Ties go to a1.
    """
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
    """Movers whose simultaneous moves must be undone to keep C3.

    Each mover checked its destination against every other UAV's *current*
    position, so a breach can only be between two destinations. For every
    such pair the mover with the larger index goes back: its old position is
    at least d_g from every destination and every current position, so one
    pass restores C3. For a batch (movers (L, M), destinations (L, M, 3)) only
    pairs within a layout count.
    """
    index = np.flatnonzero(movers)
    undo = np.zeros(movers.shape, dtype=bool)
    if len(index) < 2:
        return undo
    layout = index // movers.shape[-1] if movers.ndim == 2 else None
    pairs, _ = close_pairs(new.reshape(-1, 3)[index], d_g, layout)
    undo.reshape(-1)[index[pairs.max(axis=1)]] = True
    return undo


# --- the swarm ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SwarmState:
    """Everything that changes between iterations (diffrax style: passed in, returned).

    For a batch of layouts (``uavs`` with a layout axis) ``fbs`` is (L, 3),
    ``n_stuck``, ``n_acted`` and ``fbs_trial_m`` are (L,) and ``stuck`` is the
    (L, M) mask of stuck UAVs; ``iteration`` is shared (the layouts of a batch
    advance in lockstep).
    """

    uavs: UavState
    fbs: Array
    iteration: int
    n_stuck: int | NDArray[np.intp] = 0
    stuck: tuple[int, ...] | NDArray[np.bool_] = ()
    n_acted: int | NDArray[np.intp] = 0
    fbs_trial_m: float | Array = float("inf")

    def take(self, rows: NDArray[np.intp]) -> SwarmState:
        """Layouts ``rows`` of a batch."""
        return SwarmState(
            self.uavs.take(rows),
            self.fbs[rows],
            self.iteration,
            np.asarray(self.n_stuck)[rows],
            np.asarray(self.stuck)[rows],
            np.asarray(self.n_acted)[rows],
            np.asarray(self.fbs_trial_m)[rows],
        )

    def layout(self, row: int) -> SwarmState:
        """Layout ``row`` of a batch as the state of one swarm (what :func:`swarm_step` would have made of it)."""
        u = self.uavs
        weight = None if u.weight is None else u.weight[row]
        uavs = UavState(u.position[row], u.gamma[row], u.target[row], u.rcs[row], np.arange(u.gamma.shape[-1]), weight)
        stuck = np.flatnonzero(np.asarray(self.stuck)[row])
        return SwarmState(
            uavs,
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
    """DJRC's FBS update (P2, or the objective ``options.fbs_objective``) over the UAVs as they now are.

    The one place the FBS ascent is called with its objective, by the solver
    (one layout or a batch: ``fbs`` (3,) or (L, 3)), the runtime's FBS and the
    PettingZoo env. ``trial_m`` is the step rule's state [m] from the last call.
    """
    view = FbsView(uavs.position, uavs.gamma, fbs, uavs.target, uavs.rcs, uavs.weights())
    objective, tol = options.objective(view, params, channel)
    ascend = optimise_fbs_batch if fbs.ndim == 2 else optimise_fbs
    return ascend(
        fbs,
        uavs.position,
        uavs.gamma,
        params,
        channel,
        max_steps=options.fbs_steps,
        tol=tol,
        rule=options.step_rule(),
        trial_m=trial_m,
        objective=objective,
    )


def apply(state: SwarmState, decision: Decision, system: System, options: DjrcOptions) -> SwarmState:
    """Phase 3: the moves, the explicit C3 repair round (:func:`undo_close_moves`), then the FBS update (P2)."""
    params = system.params
    movers = decision.action == MOVE
    undo = undo_close_moves(decision.position, movers, params.d_g_m)
    position = np.where(undo[..., None], state.uavs.position, decision.position)
    uavs = replace(state.uavs, position=position, gamma=decision.gamma)
    fbs = fbs_ascent(uavs, state.fbs, state.fbs_trial_m, params, system.channel, options)
    if state.fbs.ndim == 2:
        acted = np.count_nonzero(decision.action != HOLD, axis=-1) - np.count_nonzero(undo, axis=-1)
        n_stuck = np.count_nonzero(decision.stuck, axis=-1)
        return SwarmState(uavs, fbs.fbs, state.iteration + 1, n_stuck, decision.stuck, acted, fbs.trial_m)
    stuck = np.flatnonzero(decision.stuck)
    acted = int(np.count_nonzero(decision.action != HOLD) - np.count_nonzero(undo))
    return SwarmState(
        uavs, fbs.fbs, state.iteration + 1, len(stuck), tuple(int(k) for k in stuck[:50]), acted, fbs.trial_m
    )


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
        return Totals(self.eta_total[rows], self.rate_total_bps[rows], self.n_satisfied[rows], self.feasible[rows])  # type: ignore[index]

    def layout(self, row: int) -> Totals:
        """Layout ``row`` of a batch, as :func:`totals` gives it for one swarm."""
        return Totals(
            float(self.eta_total[row]),  # type: ignore[index]
            float(self.rate_total_bps[row]),  # type: ignore[index]
            int(self.n_satisfied[row]),  # type: ignore[index]
            bool(self.feasible[row]),  # type: ignore[index]
        )

    @classmethod
    def stack(cls, rows: list[Totals]) -> Totals:
        """The totals of one-swarm runs as those of a batch."""
        return cls(
            np.array([t.eta_total for t in rows], dtype=float),
            np.array([t.rate_total_bps for t in rows], dtype=float),
            np.array([t.n_satisfied for t in rows], dtype=np.intp),
            np.array([t.feasible for t in rows], dtype=bool),
        )


def totals(state: SwarmState, params: Params, channel: ChannelModel) -> Totals:
    """eta_t, R_t, UAVs meeting R_min, and whether C1, C2 and the FBS margin hold.

    C3 and the box hold by construction of every step; the final result is
    audited in full by :func:`uavjrc.core.evaluation.evaluate` regardless.
    """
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


@register
class DJRC(IterativeSolver):
    """Distributed Joint Radar-Communication (Algorithm 1); built like every solver
    (:class:`~uavjrc.solvers.common.LifecycleSolver`), with :class:`DjrcOptions`."""

    name = "djrc"
    Options = DjrcOptions
    label = "DJRC"
    style = Style("C0", "o")
    resource_advice = "use fewer targets or history=totals"

    def __init__(self, scenario: Scenario, options: DjrcOptions, channel: ChannelModel, **kwargs: Any):
        super().__init__(scenario, options, channel, **kwargs)
        self.state: SwarmState | None = None
        self.status: str | None = None
        self.message = ""
        self._started = 0.0

    # --- pymoo-style loop ----------------------------------------------------------------
    def setup(self) -> None:
        """Algorithm 1 lines 1-2: start positions, gamma = 0, FBS by eq. (15).

        With ``warm_start`` the swarm starts from its positions, power splits and FBS instead.
        """
        self._started = time.perf_counter()
        p, sc = self.params, self.scenario
        if self.warm_start is not None:
            positions, gamma, fbs = self.warm_start.uavs, self.warm_start.gamma, self.warm_start.fbs
            unresolved = sorted({int(k) for k in self.system.close_pairs(positions)[0].ravel()})
        else:
            positions, unresolved = self.start_layout()
            gamma, fbs = np.zeros(sc.n_targets), initial_fbs(sc.targets, positions[:, 2], p)
        uavs = UavState(positions, gamma, sc.targets, sc.rcs, np.arange(sc.n_targets), sc.weights)
        self.state = SwarmState(uavs, fbs, 0)
        self._record()
        if unresolved and self.warm_start is not None:
            self.status = "infeasible"
            self.message = f"the warm start breaks C3: UAVs {_names(unresolved)} are closer than d_g = {p.d_g_m:g} m"
        elif unresolved:
            self.status = "infeasible"
            self.message = (
                f"targets too crowded to start apart: UAVs {_names(unresolved)} cannot be "
                f"separated by d_g = {p.d_g_m:g} m below H_max - d_h = {p.h_max_m - p.d_h_m:g} m; "
                "spread the targets, lower d_g or raise h_max_m"
            )

    def start_layout(self) -> tuple[Array, list[int]]:
        """Start positions [m] and the UAVs left in breach of C3: Algorithm 1 line 1 (:func:`start_positions`)."""
        return start_positions(self.scenario.targets, self.params)

    def has_next(self) -> bool:
        return self.status is None

    def next(self) -> None:
        """One iteration, then the stopping rules of docs/reference.md §3.7."""
        assert self.state is not None
        if self._stop_before_step():
            return
        self.state = swarm_step(self.state, self.params, self.channel, self.options)
        self._record()
        self._stop_after_step()

    # --- the stopping rules (docs/reference.md §3.7); the tests take a batch's (L,) figures too ----------
    @staticmethod
    def _done(last: Totals) -> Any:
        """Converged: every constraint holds."""
        return last.feasible

    def _out_of_iterations(self, state: SwarmState) -> bool:
        return state.iteration >= self.options.max_iter

    @staticmethod
    def _blocked(state: SwarmState, last: Totals) -> Any:
        """Infeasible: no UAV acted in the last iteration and a constraint still fails."""
        return (state.n_acted == 0) & ~np.asarray(last.feasible)

    def _stop_before_step(self) -> bool:
        """Set the status if the run ends before another step (converged or out of iterations)."""
        assert self.state is not None
        if self._done(self._last):
            self.status, self.message = "converged", f"all constraints hold after {self.state.iteration} iterations"
        elif self._out_of_iterations(self.state):
            self.status = "max_iter"
            self.message = (
                f"T_m = {self.options.max_iter} iterations reached with {self._unsatisfied()} UAVs "
                "below R_min; raise max_iter or step sizes"
            )
        return self.status is not None

    def _stop_after_step(self) -> None:
        """Set the status if the step just taken shows the swarm cannot go on."""
        assert self.state is not None
        if self._blocked(self.state, self._last):
            self.status = "infeasible"
            self.message = self._stuck_message()

    # --- many layouts in lockstep ------------------------------------------------------
    @classmethod
    def run_batch(cls, scenarios: list[Scenario], options: DjrcOptions, channel: ChannelModel) -> list[SolveResult]:
        """Solve layouts of one size and one Params as one batch: the answers of ``run()`` for each, bit for bit.

        Every layout is set up on its own (:meth:`setup`); then all that are
        still running advance together, one :func:`swarm_step` of (L, M, ...)
        arrays per iteration. A layout that stops (converged, infeasible or
        out of iterations) leaves the batch with its state, its status and
        its message exactly as :meth:`next` would have left them. An FBS
        objective or channel that is not batch-capable runs layout by layout
        (:func:`~uavjrc.solvers.fbs_objectives.batch_capable`; a subclass that
        changes the iteration is kept out of here by :func:`uavjrc.solve_batch`).
        """
        if not batch_capable(options.fbs_objective, channel):
            return [cls(scenario, options, channel).run() for scenario in scenarios]
        # the errstate of LifecycleSolver.run
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            solvers = [cls(scenario, options, channel) for scenario in scenarios]
            for solver in solvers:
                solver.setup()
            _Lockstep(solvers).run()
            return [solver.result() for solver in solvers]

    def iterate(self) -> Iterate:
        assert self.state is not None
        u, last = self.state.uavs, self._last
        return Iterate(
            self.name,
            self.state.iteration,
            u.position,
            u.gamma,
            self.state.fbs,
            last.eta_total,
            last.rate_total_bps,
            last.n_satisfied,
            self.options.max_iter,
            self.state,
        )

    def result(self) -> SolveResult:
        assert self.state is not None and self.status is not None
        elapsed = time.perf_counter() - self._started
        u, sc = self.state.uavs, self.scenario
        dep = Deployment(sc.targets, u.position, u.gamma, self.state.fbs, sc.weights, sc.rcs)
        info = {"stuck_uavs": list(self.state.stuck), "n_stuck": self.state.n_stuck}
        return SolveResult.build(
            self.name,
            self.status,
            self.message,
            self.state.iteration,
            dep,
            self.params,
            history=self.history,
            elapsed_s=elapsed,
            options=self.options.model_dump(),
            info=info,
            channel=self.channel,
        )

    # --- helpers ----------------------------------------------------------------------
    def _record(self) -> None:
        assert self.state is not None
        self._last = totals(self.state, self.params, self.channel)
        u = self.state.uavs
        self.history.record(
            self._last.eta_total, self._last.rate_total_bps, self._last.n_satisfied, u.position, u.gamma, self.state.fbs
        )

    def _unsatisfied(self) -> int:
        return self.scenario.n_targets - self._last.n_satisfied

    def _stuck_message(self) -> str:
        s = self.state
        assert s is not None
        unsatisfied = self._unsatisfied()
        if unsatisfied == 0:
            return (
                "no UAV can act: every UAV meets R_min but a constraint still fails (see violations); "
                "check snr_min_db and d_h_m"
            )
        if s.n_stuck == unsatisfied:
            return (
                f"no UAV can act: {s.n_stuck} UAVs below R_min are stuck (UAVs {_names(list(s.stuck))}): "
                "raising gamma or moving towards the FBS would break C1 (radar range), the area or d_g; "
                "lower rate_min_bps, raise p_total_w, or spread the targets"
            )
        return (
            f"no UAV can act: {unsatisfied} UAVs below R_min block each other's moves towards the FBS "
            f"({s.n_stuck} stuck: UAVs {_names(list(s.stuck))}); lower d_g_m or spread the targets"
        )


class _Lockstep:
    """The layouts of :meth:`DJRC.run_batch` that are still running, as one batched :class:`SwarmState`.

    ``rows`` maps the batch's rows to the solvers; the history of every
    iteration is kept as (rows, arrays) and handed to each solver's
    :class:`~uavjrc.scenario.result.History` when the batch ends.
    """

    def __init__(self, solvers: list[DJRC]):
        self.solvers = solvers
        self.rows = np.array([k for k, s in enumerate(solvers) if s.has_next()], dtype=np.intp)
        # Whole states are kept only for a full history; ``history="totals"`` keeps memory O(L M).
        self.full = bool(solvers) and solvers[0].history.mode == "full"
        self.record: list[tuple[NDArray[np.intp], SwarmState | None, Totals]] = []
        if len(self.rows):
            self.state = _stack([solvers[k].state for k in self.rows])  # type: ignore[misc]
            self.last = Totals.stack([solvers[k]._last for k in self.rows])

    def run(self) -> None:
        lead = self.solvers[0] if self.solvers else None
        while len(self.rows):
            assert lead is not None
            self._finish(lead._done(self.last), "_stop_before_step")
            if len(self.rows) and lead._out_of_iterations(self.state):
                self._finish(np.ones(len(self.rows), dtype=bool), "_stop_before_step")
            if not len(self.rows):
                break
            self.state = swarm_step(self.state, lead.params, lead.channel, lead.options)
            self.last = totals(self.state, lead.params, lead.channel)
            self.record.append((self.rows, self.state if self.full else None, self.last))
            self._finish(lead._blocked(self.state, self.last), "_stop_after_step")
        self._histories()

    def _finish(self, stop: NDArray[np.bool_], rule: str) -> None:
        """Hand the layouts ``stop`` back to their solvers, which then set their status by ``rule``."""
        for row in np.flatnonzero(stop):
            solver = self.solvers[self.rows[row]]
            solver.state, solver._last = self.state.layout(int(row)), self.last.layout(int(row))
            getattr(solver, rule)()
            assert solver.status is not None, "the batch's stopping test disagrees with the solver's"
        keep = np.flatnonzero(~np.asarray(stop))
        if len(keep) < len(self.rows):
            self.rows, self.state, self.last = self.rows[keep], self.state.take(keep), self.last.take(keep)

    def _histories(self) -> None:
        """Append every iteration of the batch to the history of each layout that took it.

        The iterations' arrays are regrouped by layout (a stable sort keeps each
        layout's iterations in order), so memory stays that of the histories themselves.
        """
        if not self.record:
            return
        rows = np.concatenate([rows for rows, _, _ in self.record])
        order = np.argsort(rows, kind="stable")
        split = np.cumsum(np.bincount(rows, minlength=len(self.solvers)))[:-1]

        def per_layout(field) -> list[Array]:
            return np.split(np.concatenate([field(state, last) for _, state, last in self.record])[order], split)

        columns = {
            "eta_total": per_layout(lambda state, last: last.eta_total),
            "rate_total_bps": per_layout(lambda state, last: last.rate_total_bps),
            "n_satisfied": per_layout(lambda state, last: last.n_satisfied),
        }
        if self.full:
            columns["uavs"] = per_layout(lambda state, last: state.uavs.position)
            columns["gamma"] = per_layout(lambda state, last: state.uavs.gamma)
            columns["fbs"] = per_layout(lambda state, last: state.fbs)
        for k, solver in enumerate(self.solvers):
            assert solver.state is not None and len(columns["eta_total"][k]) == solver.state.iteration
            for name, blocks in columns.items():
                entries = blocks[k] if name in ("uavs", "gamma", "fbs") else blocks[k].tolist()
                getattr(solver.history, name).extend(entries)


def _stack(states: list[SwarmState]) -> SwarmState:
    """One-swarm start states (iteration 0) of equally many UAVs as one batch."""
    m = states[0].uavs.gamma.shape[-1]
    uavs = UavState(
        np.stack([s.uavs.position for s in states]),
        np.stack([s.uavs.gamma for s in states]),
        np.stack([s.uavs.target for s in states]),
        np.stack([s.uavs.rcs for s in states]),
        np.arange(len(states) * m).reshape(len(states), m),
        np.stack([s.uavs.weights() for s in states]),
    )
    zeros = np.zeros(len(states), dtype=np.intp)
    return SwarmState(
        uavs,
        np.stack([s.fbs for s in states]),
        states[0].iteration,
        zeros,
        np.zeros((len(states), m), dtype=bool),
        zeros,
        np.array([s.fbs_trial_m for s in states], dtype=float),
    )


def _names(indices: list[int], most: int = 10) -> str:
    shown = ", ".join(str(k) for k in indices[:most])
    return shown + (f" and {len(indices) - most} more" if len(indices) > most else "")


__all__ = [
    "DJRC",
    "Broadcast",
    "Decision",
    "DjrcOptions",
    "KdTreeSensor",
    "NeighbourSensor",
    "Observation",
    "StepConfig",
    "SwarmState",
    "UavState",
    "apply",
    "decide",
    "measure",
    "observe",
    "swarm_step",
    "uav_step",
    "undo_close_moves",
]
