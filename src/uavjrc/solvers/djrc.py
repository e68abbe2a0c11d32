"""DJRC, the paper's Algorithm 1, with the decisions of SPEC section 3.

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
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from scipy.spatial import cKDTree

from .. import model
from ..channel import ChannelModel
from ..evaluation import Deployment
from ..params import Params
from ..result import SolveResult
from ..scenario import Scenario
from ..system import System, close_pairs
from . import register
from .common import FbsOptions, Iterate, IterativeSolver, Style, initial_fbs, start_positions
from .fbs import optimise_fbs
from .fbs_objectives import FbsView

Array = NDArray[np.float64]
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
        m = len(self.gamma)
        return np.full(m, 1.0 / m) if self.weight is None else self.weight


@dataclass(frozen=True)
class Broadcast:
    """The FBS's message to every UAV: where it is and how much power it receives.

    Attributes
    ----------
    fbs : ndarray (3,)
        FBS position L^h [m].
    total_received_w : float
        Sum over UAVs of p^c g^T g_h^R h at the FBS [W]; a UAV subtracts its
        own contribution to get its interference.
    """

    fbs: Array
    total_received_w: float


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
    """:class:`NeighbourSensor` of a whole swarm in one process, via a k-d tree of its positions (M, 3) [m]."""

    def __init__(self, positions: Array):
        self._tree = cKDTree(positions)

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        """Distance from each point to the nearest UAV other than its owner [m].

        Only neighbours within ``radius`` are sensed (a farther one reads as
        ``inf``), which is all that C3 needs and keeps the query local.
        """
        if self._tree.n < 2:
            return np.full(len(points), np.inf)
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


def _move_towards(state: UavState, fbs: Array, config: StepConfig, params: Params) -> Array:
    """Action a2's destination: Delta_r towards the FBS, height kept d_h below it."""
    offset = fbs - state.position
    dist = model.row_norm(offset)
    with np.errstate(invalid="ignore", divide="ignore"):
        new = state.position + config.step_move_m * offset / dist[:, None]
    if config.move == "sphere":
        # Same step, then onto the sphere around the target grown by exactly Delta_r.
        ground = np.column_stack([state.target, np.zeros(len(state.target))])
        radius = model.row_norm(state.position - ground) + config.step_move_m
        radial = new - ground
        new = ground + radial * (radius / model.row_norm(radial))[:, None]
    new[:, 2] = np.minimum(new[:, 2], fbs[2] - params.d_h_m)
    return new


def uav_step(
    state: UavState,
    broadcast: Broadcast,
    sensor: NeighbourSensor,
    params: Params,
    channel: ChannelModel,
    config: StepConfig,
) -> Decision:
    """Every UAV decides its action from its own state and the broadcast (SPEC 3.2-3.5).

    Only UAVs below R_min act. Each scores a1 (gamma += Delta_gamma) and a2
    (move Delta_r towards the FBS) with reward (19), computing its would-be
    rate with the other UAVs' received power as broadcast. An action is
    unavailable when it cannot be taken (gamma = 1; a move that would leave
    the area, end closer than d_g to another UAV, or not move at all) or when
    it would break the UAV's radar-range constraint C1. Ties go to a1.
    """
    unit_power = params.full_power_received_w
    fbs = broadcast.fbs
    ground = np.column_stack([state.target, np.zeros(len(state.target))])
    gain_now = channel.gain(state.position - fbs, params)
    received = state.gamma * unit_power * gain_now
    interference_noise = np.maximum(broadcast.total_received_w - received, 0.0) + params.comm_noise_w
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
    received_a2 = state.gamma * unit_power * channel.gain(pos_a2 - fbs, params)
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
        position=np.where((action == MOVE)[:, None], pos_a2, state.position),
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
    pass restores C3.
    """
    index = np.flatnonzero(movers)
    undo = np.zeros(len(movers), dtype=bool)
    if len(index) < 2:
        return undo
    pairs, _ = close_pairs(new[index], d_g)
    undo[index[pairs.max(axis=1)]] = True
    return undo


# --- the swarm ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SwarmState:
    """Everything that changes between iterations (diffrax style: passed in, returned)."""

    uavs: UavState
    fbs: Array
    iteration: int
    n_stuck: int = 0
    stuck: tuple[int, ...] = ()
    n_acted: int = 0
    fbs_trial_m: float = float("inf")


def measure(state: SwarmState, params: Params, channel: ChannelModel) -> Broadcast:
    """What the FBS measures and broadcasts: its position and the total received power."""
    u = state.uavs
    unit = params.full_power_received_w
    total = float(np.sum(u.gamma * unit * channel.gain(u.position - state.fbs, params)))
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


def apply(state: SwarmState, decision: Decision, system: System, options: DjrcOptions) -> SwarmState:
    """Phase 3: the moves, the explicit C3 repair round (:func:`undo_close_moves`), then the FBS update (P2)."""
    params = system.params
    movers = decision.action == MOVE
    undo = undo_close_moves(decision.position, movers, params.d_g_m)
    position = np.where(undo[:, None], state.uavs.position, decision.position)
    uavs = replace(state.uavs, position=position, gamma=decision.gamma)
    view = FbsView(position, decision.gamma, state.fbs, uavs.target, uavs.rcs, uavs.weights())
    objective, tol = options.objective(view, params, system.channel)
    fbs = optimise_fbs(
        state.fbs,
        position,
        decision.gamma,
        params,
        system.channel,
        max_steps=options.fbs_steps,
        tol=tol,
        rule=options.step_rule(),
        trial_m=state.fbs_trial_m,
        objective=objective,
    )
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
    """Figures checked after each iteration (vectorised, no per-UAV Python)."""

    eta_total: float
    rate_total_bps: float
    n_satisfied: int
    feasible: bool


def totals(state: SwarmState, params: Params, channel: ChannelModel) -> Totals:
    """eta_t, R_t, UAVs meeting R_min, and whether C1, C2 and the FBS margin hold.

    C3 and the box hold by construction of every step; the final result is
    audited in full by :func:`uavjrc.evaluation.evaluate` regardless.
    """
    u, system = state.uavs, System(params, channel)
    rate = system.rates(u.position, u.gamma, state.fbs)
    dist = model.target_distance(u.position, u.target)
    snr = system.radar_snr(u.gamma, dist, u.rcs)
    ok_rate = system.meets_rate(rate)
    in_range = system.in_radar_range(dist, system.radar_range(u.gamma, u.rcs))
    feasible = bool(ok_rate.all() and in_range.all() and system.fbs_margin(state.fbs, u.position).all())
    return Totals(float(snr.sum()), float(rate.sum()), int(ok_rate.sum()), feasible)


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
            positions, unresolved = start_positions(sc.targets, p)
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

    def has_next(self) -> bool:
        return self.status is None

    def next(self) -> None:
        """One iteration, then the stopping rules of SPEC 3.7."""
        assert self.state is not None
        if self._last.feasible:
            self.status, self.message = "converged", f"all constraints hold after {self.state.iteration} iterations"
            return
        if self.state.iteration >= self.options.max_iter:
            self.status = "max_iter"
            self.message = (
                f"T_m = {self.options.max_iter} iterations reached with {self._unsatisfied()} UAVs "
                "below R_min; raise max_iter or step sizes"
            )
            return
        self.state = swarm_step(self.state, self.params, self.channel, self.options)
        self._record()
        if self.state.n_acted == 0 and not self._last.feasible:
            self.status = "infeasible"
            self.message = self._stuck_message()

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
