"""DJRC, the paper's Algorithm 1 (docs/djrc.md): the solver, driving :mod:`uavjrc.solvers.djrc_swarm`'s iteration
as a :class:`~uavjrc.solvers.stepper.Batch` and stopping it by the rules of :mod:`uavjrc.solvers.stopping`.
"""

from __future__ import annotations

import time
from dataclasses import astuple, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.channel import ChannelModel
from ..core.evaluation import Deployment
from ..core.numeric import Array
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from . import register
from .common import Iterate, Style, initial_fbs, names, start_positions
from .djrc_swarm import DjrcOptions, SwarmState, Totals, UavState, swarm_step, totals
from .stepper import TOTALS_FIELDS, Stepped, stacked
from .stopping import djrc_blocked, djrc_converged, out_of_iterations


@register
class DJRC(Stepped):
    """Distributed Joint Radar-Communication (Algorithm 1); built like every solver
    (:class:`~uavjrc.solvers.common.LifecycleSolver`), with :class:`~uavjrc.solvers.djrc_swarm.DjrcOptions`."""

    name = "djrc"
    Options = DjrcOptions
    label = "DJRC"
    style = Style("C0", "o")
    paper, optimum_seed = True, 0  # registry facts (uavjrc.solvers): a paper method, the optimum's first start
    resource_advice = "use fewer targets or history=totals"

    def __init__(self, scenario: Scenario, options: DjrcOptions, channel: ChannelModel, **kwargs: Any):
        super().__init__(scenario, options, channel, **kwargs)
        self.state: SwarmState | None = None
        self.status: str | None = None
        self.message = ""

    def begin(self) -> None:
        """Algorithm 1 lines 1-2: start positions, gamma = 0, FBS by eq. (15) (or the ``warm_start``'s)."""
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
        if unresolved:
            self.status = "infeasible"
            self.message = (
                f"the warm start breaks C3: UAVs {names(unresolved)} are closer than d_g = {p.d_g_m:g} m"
                if self.warm_start is not None
                else f"targets too crowded to start apart: UAVs {names(unresolved)} cannot be separated by "
                f"d_g = {p.d_g_m:g} m below H_max - d_h = {p.h_max_m - p.d_h_m:g} m; "
                "spread the targets, lower d_g or raise h_max_m"
            )
        self.ended = self.status is not None

    def start_layout(self) -> tuple[Array, list[int]]:
        """Start positions [m] and the UAVs left in breach of C3: Algorithm 1 line 1 (:func:`start_positions`)."""
        return start_positions(self.scenario.targets, self.params)

    @classmethod
    def start_batch(cls, solvers: list[Any]) -> DjrcBatch:
        """The running layouts' start states as one batch."""
        return DjrcBatch(_stack([s.state for s in solvers]), Totals.stack([s._last for s in solvers]), solvers[0])

    def conclude(self, after: bool) -> None:
        """The stopping rule that ended this layout (docs/reference.md §3.7): blocked after a step
        (infeasible), else converged or T_m."""
        assert self.state is not None
        if after:
            self.status, self.message = "infeasible", self._stuck_message()
        elif djrc_converged(self._last.feasible):
            self.status, self.message = "converged", f"all constraints hold after {self.state.iteration} iterations"
        else:
            self.status = "max_iter"
            self.message = (
                f"T_m = {self.options.max_iter} iterations reached with {self._unsatisfied()} UAVs "
                "below R_min; raise max_iter or step sizes"
            )
        self.ended = True

    def iterate(self) -> Iterate:
        s, last = self.state, self._last
        assert s is not None
        return Iterate(
            self.name, s.iteration, s.uavs.position, s.uavs.gamma, s.fbs, *astuple(last)[:3], self.options.max_iter, s
        )

    def result(self) -> SolveResult:
        assert self.state is not None and self.status is not None
        u, sc = self.state.uavs, self.scenario
        dep = Deployment(sc.targets, u.position, u.gamma, self.state.fbs, sc.weights, sc.rcs)
        info = {"stuck_uavs": list(self.state.stuck), "n_stuck": self.state.n_stuck}
        return self.answer(self.status, self.message, self.state.iteration, dep, self.history, info)

    def _record(self) -> None:
        s = self.state
        assert s is not None
        self._last = totals(s, self.params, self.channel)
        self.history.record(*astuple(self._last)[:3], s.uavs.position, s.uavs.gamma, s.fbs)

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
                f"no UAV can act: {s.n_stuck} UAVs below R_min are stuck (UAVs {names(list(s.stuck))}): "
                "raising gamma or moving towards the FBS would break C1 (radar range), the area or d_g; "
                "lower rate_min_bps, raise p_total_w, or spread the targets"
            )
        return (
            f"no UAV can act: {unsatisfied} UAVs below R_min block each other's moves towards the FBS "
            f"({s.n_stuck} stuck: UAVs {names(list(s.stuck))}); lower d_g_m or spread the targets"
        )


@dataclass(frozen=True)
class DjrcBatch:
    """DJRC's running layouts as one :class:`~uavjrc.solvers.stepper.Batch`: the state and its totals, (L, ...)."""

    state: SwarmState
    last: Totals
    lead: DJRC

    def ends(self, after: bool) -> NDArray[np.bool_]:
        if after:
            return np.asarray(djrc_blocked(self.state.n_acted, self.last.feasible), dtype=bool)
        ended = out_of_iterations(self.state.iteration, self.lead.options.max_iter)
        return np.asarray(djrc_converged(self.last.feasible), dtype=bool) | ended

    def step(self) -> DjrcBatch:
        lead = self.lead
        state = swarm_step(self.state, lead.params, lead.batch_channel, lead.options)
        return DjrcBatch(state, totals(state, lead.params, lead.batch_channel), lead)

    def record(self) -> dict[str, Array]:
        state_fields = {"uavs": self.state.uavs.position, "gamma": self.state.uavs.gamma, "fbs": self.state.fbs}
        return {name: getattr(self.last, name) for name in TOTALS_FIELDS} | state_fields

    def take(self, rows: NDArray[np.intp]) -> DjrcBatch:
        return DjrcBatch(self.state.take(rows), self.last.take(rows), self.lead)

    def hand_back(self, row: int, solver: DJRC) -> None:
        solver.state, solver._last = self.state.layout(row), self.last.layout(row)


def _stack(states: list[SwarmState]) -> SwarmState:
    """One-swarm start states of equally many UAVs as one batch."""
    n, m, u = len(states), states[0].uavs.gamma.shape[-1], [s.uavs for s in states]
    columns = [stacked([getattr(x, name) for x in u]) for name in ("position", "gamma", "target", "rcs")]
    uavs = UavState(*columns, np.arange(n * m).reshape(n, m), stacked([x.weights() for x in u]))
    zeros, trial_m = np.zeros(n, dtype=np.intp), np.array([s.fbs_trial_m for s in states], dtype=float)
    fbs = stacked([s.fbs for s in states])
    return SwarmState(uavs, fbs, states[0].iteration, zeros, np.zeros((n, m), dtype=bool), zeros, trial_m)


__all__ = ["DJRC", "DjrcBatch"]
