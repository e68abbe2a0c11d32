"""What a method contributes to the runtime: a small strategy object per method name.

The runtime (agents, transport, faults, rounds) is the same for every
distributed method. A method only says

* what a UAV computes from its local view (:meth:`MethodAdapter.decide`),
* what the FBS does with the reports (:meth:`MethodAdapter.broadcast` and
  :meth:`MethodAdapter.update_fbs`), and
* where the swarm starts (:meth:`MethodAdapter.start`), and
* when the FBS stops and which iterate it keeps (:meth:`MethodAdapter.rules`).

``djrc`` is registered here on the functions of :mod:`uavjrc.solvers.djrc`,
``djrc+`` on those of :mod:`uavjrc.solvers.djrc_plus`; another method plugs in
by writing one adapter and decorating it with :func:`register_adapter`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..core.channel import ChannelModel
from ..core.errors import InputError
from ..core.numeric import Array
from ..core.params import Params
from ..scenario.scenario import Scenario
from ..solvers.common import SolverOptions, initial_fbs, start_positions
from ..solvers.djrc_plus import fbs_update
from ..solvers.djrc_plus_options import DjrcPlusOptions
from ..solvers.djrc_plus_response import (
    RETRY_ROUNDS,
    BestResponse,
    ProximitySensor,
    UnionSensor,
    best_response,
    least_gamma,
    retry_response,
)
from ..solvers.djrc_plus_start import choose_start, plus_start
from ..solvers.djrc_swarm import (
    Broadcast,
    Decision,
    DjrcOptions,
    NeighbourSensor,
    StepConfig,
    SwarmState,
    Totals,
    UavState,
    fbs_ascent,
    measure,
    uav_step,
)
from ..solvers.stopping import (
    KeepBest,
    djrc_blocked,
    djrc_converged,
    out_of_iterations,
    plus_settled,
    step_change,
    weighted_snr,
)


@dataclass(frozen=True)
class RoundOutcome:
    """What the FBS learnt in one round, for its stopping rules.

    Attributes
    ----------
    round : int
        The round just completed.
    last : Totals
        Totals of the live UAVs as the FBS now knows them.
    fresh : bool
        Whether the report of every live UAV arrived this round.
    acted : int
        How many UAVs reported that they acted.
    stuck : list of int
        UAVs that reported they are stuck (DJRC) or short of R_min (DJRC+).
    before, after : UavState
        The live UAVs as the FBS knew them before and after the round (same rows).
    fbs_move_m : float
        How far the FBS moved in the round [m].
    n_uavs : int
        How many UAVs the FBS counts alive.
    """

    round: int
    last: Totals
    fresh: bool
    acted: int
    stuck: list[int]
    before: UavState
    after: UavState
    fbs_move_m: float
    n_uavs: int


class StopRules(Protocol):
    """A method's stopping rules at the FBS, judged on what the FBS knows."""

    def before_round(self, round_: int, last: Totals, fresh: bool, n_uavs: int) -> tuple[str, str] | None:
        """(status, message) if the run stops before round ``round_ + 1``."""
        ...

    def after_round(self, outcome: RoundOutcome, snapshot: dict[str, Any]) -> tuple[str, str] | None:
        """(status, message) if the run stops after this round; ``snapshot`` is the FBS's view now."""
        ...

    def kept(self) -> dict[str, Any] | None:
        """The snapshot of the iterate the run returns, or None for the last one."""
        ...


class MethodAdapter(Protocol):
    """The per-method part of the runtime.

    Built as ``Adapter(options, params, channel)``; ``Options`` is the
    method's validated option model (the same as for :func:`uavjrc.solve`).
    ``fbs_first`` says whether the FBS moves at the start of a round, before
    its broadcast (DJRC+), or at its end, after the reports (DJRC).
    ``retry_rounds`` > 0 selects the neighbour-list sensing and that many
    retry phases per round for UAVs whose move was undone (DJRC+): the UAV
    side is then :meth:`respond`, :meth:`retry` and :meth:`hold` instead of
    :meth:`decide`.
    """

    name: str
    Options: type[SolverOptions]
    options: Any
    params: Params
    channel: ChannelModel
    fbs_first: bool
    retry_rounds: int

    def __init__(self, options: Any, params: Params, channel: ChannelModel) -> None: ...

    def start(self, scenario: Scenario) -> tuple[Array, list[int]]:
        """Start positions (M, 3) [m] and the UAVs that cannot start apart."""
        ...

    def initial_fbs(self, uavs: UavState) -> Array:
        """The FBS's first position [m] from the UAVs' hellos (targets, start positions, gamma = 0)."""
        ...

    def decide(self, own: UavState, broadcast: Broadcast, sensor: NeighbourSensor) -> Decision:
        """One UAV's decision from its own state, the broadcast and its neighbour sensing.

        Only for ``retry_rounds == 0``; an adapter with retry phases has
        ``respond``, ``retry`` and ``hold`` instead (see :class:`DjrcPlusAdapter`).
        """
        ...

    def broadcast(self, uavs: UavState, fbs: Array) -> Broadcast:
        """What the FBS measures and broadcasts, given the UAVs it hears."""
        ...

    def update_fbs(self, fbs: Array, uavs: UavState, trial_m: float, iteration: int) -> tuple[Array, float]:
        """The FBS's new position [m] (and its step-rule state) from the UAVs it knows."""
        ...

    def rules(self, max_iter: int) -> StopRules:
        """A fresh set of stopping rules for one run."""
        ...


_ADAPTERS: dict[str, type[MethodAdapter]] = {}


def register_adapter(cls: type[MethodAdapter]) -> type[MethodAdapter]:
    """Class decorator: make ``cls`` the runtime adapter of method ``cls.name``."""
    _ADAPTERS[cls.name] = cls
    return cls


def adapter_class(method: str) -> type[MethodAdapter]:
    """The adapter registered for ``method`` (InputError naming the known ones if none)."""
    try:
        return _ADAPTERS[method]
    except KeyError:
        known = ", ".join(sorted(_ADAPTERS))
        raise InputError(f"no distributed runtime for method {method!r}; choose {known}", "--method") from None


def runtime_methods() -> list[str]:
    """Names of the methods the runtime can run."""
    return sorted(_ADAPTERS)


@register_adapter
class DjrcAdapter:
    """The paper's DJRC: :func:`~uavjrc.solvers.djrc_swarm.uav_step` at the UAV, P2 at the FBS."""

    name = "djrc"
    Options = DjrcOptions
    fbs_first = False
    retry_rounds = 0

    def __init__(self, options: DjrcOptions, params: Params, channel: ChannelModel):
        self.options = options
        self.params = params
        self.channel = channel
        self.config = StepConfig(options.step_gamma, options.step_move_m, options.move)

    def start(self, scenario: Scenario) -> tuple[Array, list[int]]:
        return start_positions(scenario.targets, self.params)

    def initial_fbs(self, uavs: UavState) -> Array:
        return initial_fbs(uavs.target, uavs.position[:, 2], self.params)

    def decide(self, own: UavState, broadcast: Broadcast, sensor: NeighbourSensor) -> Decision:
        return uav_step(own, broadcast, sensor, self.params, self.channel, self.config)  # type: ignore[arg-type]

    def broadcast(self, uavs: UavState, fbs: Array) -> Broadcast:
        return measure(SwarmState(uavs, fbs, 0), self.params, self.channel)

    def update_fbs(self, fbs: Array, uavs: UavState, trial_m: float, iteration: int) -> tuple[Array, float]:
        out = fbs_ascent(uavs, fbs, trial_m, self.params, self.channel, self.options)
        return out.fbs, out.trial_m

    def rules(self, max_iter: int) -> StopRules:
        return DjrcRules(max_iter)


class DjrcRules:
    """DJRC's stopping rules (:mod:`uavjrc.solvers.stopping`, docs/reference.md §3.7), judged at the FBS;
    ``converged`` and ``infeasible`` need a round with every report.

    Parameters
    ----------
    max_iter : int
        T_m, the most rounds.
    """

    def __init__(self, max_iter: int):
        self.max_iter = max_iter

    def before_round(self, round_: int, last: Totals, fresh: bool, n_uavs: int) -> tuple[str, str] | None:
        if djrc_converged(last.feasible) and fresh:
            return "converged", f"all constraints hold after {round_} rounds"
        if out_of_iterations(round_, self.max_iter):
            below = n_uavs - last.n_satisfied
            return "max_iter", f"T_m = {self.max_iter} rounds reached with {below} live UAVs below R_min"
        return None

    def after_round(self, outcome: RoundOutcome, snapshot: dict[str, Any]) -> tuple[str, str] | None:
        o = outcome
        if o.fresh and djrc_blocked(o.acted, o.last.feasible):
            message = f"no UAV can act: {o.n_uavs - o.last.n_satisfied} live UAVs below R_min, {len(o.stuck)} stuck"
            if o.stuck:
                message += f" (UAVs {', '.join(str(s) for s in o.stuck[:10])})"
            return "infeasible", message
        return None

    def kept(self) -> dict[str, Any] | None:
        return None


@register_adapter
class DjrcPlusAdapter:
    """DJRC+ (docs/djrc_plus.md): best responses with retry phases at the UAV, the sensing objective at the FBS.

    The UAV side is :func:`~uavjrc.solvers.djrc_plus_response.best_response`, then
    :func:`~uavjrc.solvers.djrc_plus_response.retry_response` in each retry phase its
    move was undone in, and :func:`~uavjrc.solvers.djrc_plus_response.least_gamma` at
    its old position if still undone after the last one. The FBS starts at
    :func:`~uavjrc.solvers.djrc_plus_start.choose_start`, moves at the start of each
    round by :func:`~uavjrc.solvers.djrc_plus.fbs_update`, and stops by
    :class:`PlusRules` (DJRC+'s settle and stall rules, keeping the best feasible iterate).
    """

    name = "djrc+"
    Options = DjrcPlusOptions
    fbs_first = True
    retry_rounds = RETRY_ROUNDS

    def __init__(self, options: DjrcPlusOptions, params: Params, channel: ChannelModel):
        self.options = options
        self.params = params
        self.channel = channel

    def start(self, scenario: Scenario) -> tuple[Array, list[int]]:
        return plus_start(scenario.targets, self.params, self.options)

    def initial_fbs(self, uavs: UavState) -> Array:
        fbs = initial_fbs(uavs.target, uavs.position[:, 2], self.params)
        if self.options.fbs_start == "centroid":
            return fbs
        return choose_start(uavs, fbs, self.params, self.channel, self.options)

    def respond(self, own: UavState, broadcast: Broadcast, sensor: ProximitySensor) -> BestResponse:
        """The UAV's best response to the broadcast (phase 0)."""
        o = self.options
        return best_response(own, broadcast, sensor, self.params, self.channel, o.rate_margin, o.damping)

    def retry(
        self, own: UavState, reply: BestResponse, broadcast: Broadcast, sensor: ProximitySensor | UnionSensor
    ) -> tuple[Array, Array, NDArray[np.bool_]]:
        """Position (1, 3) [m], gamma (1,) and short (1,) of a UAV whose move was undone (phases >= 1)."""
        return retry_response(
            own, reply.target_position, sensor, broadcast.fbs, reply.need_w, self.params, self.channel
        )

    def hold(self, own: UavState, reply: BestResponse, broadcast: Broadcast) -> tuple[Array, NDArray[np.bool_]]:
        """Gamma (1,) and short (1,) of a UAV still undone after the last phase: it stays where it is."""
        return least_gamma(own.position, broadcast.fbs, reply.need_w, own, self.params, self.channel)

    def broadcast(self, uavs: UavState, fbs: Array) -> Broadcast:
        return measure(SwarmState(uavs, fbs, 0), self.params, self.channel)

    def update_fbs(self, fbs: Array, uavs: UavState, trial_m: float, iteration: int) -> tuple[Array, float]:
        out = fbs_update(SwarmState(uavs, fbs, iteration, fbs_trial_m=trial_m), self.params, self.channel, self.options)
        return out.fbs, out.trial_m

    def rules(self, max_iter: int) -> StopRules:
        return PlusRules(self.options, self.params, max_iter)


class PlusRules:
    """DJRC+'s stopping rules at the FBS (:mod:`uavjrc.solvers.stopping`, as the solver stops).

    Stop when nothing moved more than ``settle_m`` and no gamma changed by a
    tenth of the rate margin, or when the best feasible iterate stalled; at
    T_m. The best feasible iterate is kept and returned. Under loss, a stop
    other than T_m is concluded, and an iterate kept, only in a round in
    which every report arrived; when the FBS counts a UAV lost or back, it
    forgets the kept iterate (it was one of another swarm) and starts anew.

    Parameters
    ----------
    options : DjrcPlusOptions
    params : Params
    max_iter : int
        T_m, the most rounds.
    """

    def __init__(self, options: DjrcPlusOptions, params: Params, max_iter: int):
        self.options, self.params, self.max_iter = options, params, max_iter
        self.keep = KeepBest(options)
        self.ids: NDArray[np.intp] | None = None  # the live UAVs the kept iterate belongs to

    def before_round(self, round_: int, last: Totals, fresh: bool, n_uavs: int) -> tuple[str, str] | None:
        if not out_of_iterations(round_, self.max_iter):
            return None
        tail = (
            "; the best feasible iterate is returned"
            if self.keep.best
            else f"; {n_uavs - last.n_satisfied} UAVs below R_min"
        )
        return "max_iter", f"T_m = {self.max_iter} rounds reached before the swarm settled" + tail

    def after_round(self, outcome: RoundOutcome, snapshot: dict[str, Any]) -> tuple[str, str] | None:
        o, opt = outcome, self.options
        if self.ids is None or not np.array_equal(o.after.ids, self.ids):
            # A UAV was lost or came back: an iterate of the old swarm is not one of this one.
            self.keep, self.ids = KeepBest(opt), o.after.ids.copy()
        if o.last.feasible and o.fresh:  # only a round with every report shows the swarm's true state
            self.keep.keep(o.round, float(weighted_snr(o.after, self.params)), snapshot)
        uav_move, gamma_change = step_change(o.before.position, o.before.gamma, o.after.position, o.after.gamma)
        settled = plus_settled(uav_move, o.fbs_move_m, gamma_change, opt.settle_m, opt.rate_margin)
        if not (settled or self.keep.stalled(o.round, o.last.n_satisfied)) or not o.fresh:
            return None
        if self.keep.best is not None:
            return "converged", f"the swarm settled after {o.round} rounds; the best feasible iterate is returned"
        return "infeasible", (
            f"the swarm settled after {o.round} rounds with {len(o.stuck)} UAVs that cannot meet R_min within "
            f"their radar range (UAVs {o.stuck[:10]}); raise p_total_w, lower rate_min_bps, or spread the targets"
        )

    def kept(self) -> dict[str, Any] | None:
        return None if self.keep.best is None else self.keep.best[1]
