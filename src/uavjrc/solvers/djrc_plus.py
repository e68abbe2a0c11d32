"""DJRC+, a distributed planner that meets every UAV's rate wherever it can (docs/djrc_plus.md): the driver.

DJRC's machinery with each UAV's exact best response (:mod:`~uavjrc.solvers.djrc_plus_response`) and a
feasibility-seeking FBS with a predicted start (:mod:`~uavjrc.solvers.djrc_plus_start`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.channel import ChannelModel
from ..core.model import norm
from ..core.numeric import Array
from ..core.params import Params
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from . import register
from .common import Style
from .djrc import DJRC, DjrcBatch, _stack
from .djrc_plus_options import DjrcPlusOptions
from .djrc_plus_response import Swarms, respond
from .djrc_plus_start import choose_start, plus_start
from .djrc_swarm import Broadcast, SwarmState, Totals, UavState, fbs_ascent, measure, totals
from .fbs import FbsOutcome
from .stopping import KeepBest, layout_changes, out_of_iterations, plus_settled, weighted_snr


def fbs_update(state: SwarmState, params: Params, channel: ChannelModel, options: DjrcPlusOptions) -> FbsOutcome:
    """The FBS side of one DJRC+ iteration (:func:`~uavjrc.solvers.djrc_swarm.fbs_ascent`); at iteration 0 the
    FBS holds while the UAVs answer the start (docs/djrc_plus.md)."""
    held = options if state.iteration > 0 else options.model_copy(update={"fbs_steps": 0})
    return fbs_ascent(state.uavs, state.fbs, state.fbs_trial_m, params, channel, held)


@dataclass(frozen=True)
class PlusIterate:
    """One DJRC+ iteration of every layout of a batch: the new state, its totals and how far things moved, (L,)."""

    state: SwarmState
    last: Totals
    uav_move_m: Array
    fbs_move_m: Array
    gamma_change: Array


def plus_step(state: SwarmState, params: Params, channel: ChannelModel, options: DjrcPlusOptions) -> PlusIterate:
    """One DJRC+ iteration of a batch (arrays (L, M, ...)): FBS update, broadcast, simultaneous best responses
    (:func:`~uavjrc.solvers.djrc_plus_response.respond`, the layouts' UAVs as rows, sensing within each layout)."""
    u, (n, m) = state.uavs, state.uavs.gamma.shape
    ascent = fbs_update(state, params, channel, options)
    heard = measure(replace(state, fbs=ascent.fbs), params, channel)
    rows = UavState(
        u.position.reshape(-1, 3), u.gamma.reshape(-1), u.target.reshape(-1, 2), u.rcs.reshape(-1),
        np.arange(n * m), u.weights().reshape(-1),
    )  # fmt: skip
    if n == 1:  # one swarm: the broadcast as it is, sensing without layouts
        broadcast, swarm = Broadcast(heard.fbs[0], heard.total_received_w[0]), Swarms(params.d_g_m)
    else:
        broadcast = Broadcast(np.repeat(heard.fbs, m, axis=0), np.repeat(heard.total_received_w, m))
        swarm = Swarms(params.d_g_m, m)
    position, gamma, short = respond(rows, broadcast, swarm, params, channel, options)
    uav_move, gamma_change = layout_changes(rows.position, rows.gamma, position, gamma, m)
    moved = np.any(position != rows.position, axis=1).reshape(n, m).sum(axis=1)
    short = short.reshape(n, m)
    uavs = replace(u, position=position.reshape(n, m, 3), gamma=gamma.reshape(n, m))
    after = SwarmState(uavs, ascent.fbs, state.iteration + 1, short.sum(axis=1), short, moved, ascent.trial_m)
    last = totals(after, params, channel)
    return PlusIterate(after, last, uav_move, norm(ascent.fbs - state.fbs), gamma_change)


@dataclass(frozen=True)
class PlusBatch(DjrcBatch):
    """DJRC+'s running layouts as one :class:`~uavjrc.solvers.stepper.Batch`, with each layout's :class:`KeepBest`."""

    lead: DjrcPlus
    keep: list[KeepBest]
    stop: NDArray[np.bool_]

    def ends(self, after: bool) -> NDArray[np.bool_]:
        if after:
            return self.stop
        return np.full(len(self.keep), out_of_iterations(self.state.iteration, self.lead.options.max_iter))

    def step(self) -> PlusBatch:
        lead, o = self.lead, self.lead.options
        it = plus_step(self.state, lead.params, lead.batch_channel, o)
        state, last = it.state, it.last
        value = weighted_snr(state.uavs, lead.params)
        settled = plus_settled(it.uav_move_m, it.fbs_move_m, it.gamma_change, o.settle_m, o.rate_margin)
        stop = np.array(settled, dtype=bool)
        for k, keep in enumerate(self.keep):  # each layout's stopping state (a few numbers)
            if last.feasible[k]:  # type: ignore[index]
                keep.keep(state.iteration, float(value[k]), lambda k=k: state.layout(k))
            stop[k] = stop[k] or keep.stalled(state.iteration, int(last.n_satisfied[k]))  # type: ignore[index]
        return PlusBatch(state, last, lead, self.keep, stop)

    def take(self, rows: NDArray[np.intp]) -> PlusBatch:
        keep = [self.keep[k] for k in rows]
        return PlusBatch(self.state.take(rows), self.last.take(rows), self.lead, keep, self.stop[rows])

    def hand_back(self, row: int, solver: DjrcPlus) -> None:
        solver.state, solver._last, solver._rule = self.state.layout(row), self.last.layout(row), self.keep[row]


@register
class DjrcPlus(DJRC):
    """DJRC+: UAV best responses and a feasibility-seeking FBS (see the module notes); built as :class:`DJRC`."""

    name = "djrc+"
    Options = DjrcPlusOptions
    label = "DJRC+"
    style = Style("C3", "P")
    options: DjrcPlusOptions

    def __init__(self, scenario: Scenario, options: DjrcPlusOptions, channel: ChannelModel, **kwargs: Any):
        super().__init__(scenario, options, channel, **kwargs)
        self._rule = KeepBest(options)

    def start_layout(self) -> tuple[Array, list[int]]:
        """Start positions [m] and the UAVs left in breach of C3 (:func:`~.djrc_plus_start.plus_start`)."""
        return plus_start(self.scenario.targets, self.params, self.options)

    @classmethod
    def start_batch(cls, solvers: list[Any]) -> PlusBatch:
        """DJRC's start of each layout (positions, gamma = 0, eq. 15), then each FBS picks its best predicted start."""
        lead = solvers[0]
        state = _stack([s.state for s in solvers])
        if lead.options.fbs_start != "centroid":
            state = replace(state, fbs=choose_start(state.uavs, state.fbs, lead.params, lead.channel, lead.options))
        last = Totals.stack([s._last for s in solvers])
        return PlusBatch(state, last, lead, [s._rule for s in solvers], np.zeros(len(solvers), dtype=bool))

    def conclude(self, after: bool) -> None:
        """Settled or stalled after an iteration (converged with the best feasible iterate, or infeasible); T_m."""
        assert self.state is not None
        kept = "the best feasible iterate is returned"
        if not after:
            self.status = "max_iter"
            self.message = f"T_m = {self.options.max_iter} iterations reached before the swarm settled; " + (
                kept if self._rule.best else f"{self._unsatisfied()} UAVs below R_min"
            )
        elif self._rule.best is not None:
            self.status = "converged"
            self.message = f"the swarm settled after {self.state.iteration} iterations; {kept}"
        else:
            self.status = "infeasible"
            self.message = (
                f"the swarm settled after {self.state.iteration} iterations with {self.state.n_stuck} UAVs that "
                f"cannot meet R_min within their radar range (UAVs {list(self.state.stuck)[:10]}); "
                "raise p_total_w, lower rate_min_bps, or spread the targets"
            )
        self.ended = True

    def result(self) -> SolveResult:
        if self._rule.best is not None:
            self.state = self._rule.best[1]
        return super().result()


__all__ = ["DjrcPlus", "PlusBatch", "PlusIterate", "fbs_update", "plus_step"]
