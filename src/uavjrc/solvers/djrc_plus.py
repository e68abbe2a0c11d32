"""DJRC+, a distributed planner that meets every UAV's rate wherever it can (docs/djrc_plus.md).

It keeps DJRC's information model and machinery (start layout, neighbour
sensing, the undo of simultaneous moves that end too close, the FBS ascent)
and changes the two decisions:

* **UAV best response** (:func:`~uavjrc.solvers.djrc_plus_response.best_response`). From its own state and the
  FBS broadcast, each UAV solves its own small problem exactly: maximise its
  radar SNR eta_m over its position and gamma subject to r_m >= R_min (times a
  small margin) at the broadcast interference. For a fixed received power the
  least gamma is ``a d_mh^2``, so the UAV maximises
  ``(1 - a d_mh^2) / d_mn^4``: its optimum lies in the vertical plane through
  its target and the FBS, either on the target-FBS line (closed form) or on
  one of the height bounds d_g and H_FBS - d_h (one cubic, bisected). Every
  UAV then transmits exactly the power R_min needs, so a satisfied UAV gives
  its slack back to the radar and stops interfering more than it must.
* **A feasibility-seeking FBS** (``fbs_objective="sensing"``, see
  :mod:`uavjrc.solvers.fbs_objectives`): the FBS maximises the radar SNR the
  UAVs would have at R_min, with a barrier that keeps each one inside its
  radar range, instead of the sum rate.

Every iteration: the FBS updates from what it measures, broadcasts, every UAV
best-responds at once (a move that would end closer than d_g to a neighbour
is shortened, then undone, as in DJRC). Row m of :func:`~uavjrc.solvers.djrc_plus_response.best_response`
depends on row m, the broadcast and the neighbour sensing only, so the step is
O(M) numpy plus k-d tree queries, with no loop over UAVs. The answer is the
best feasible iterate (audited as every answer is).

This module is the driver (the iteration, the stopping state, the solver);
the UAV side is :mod:`uavjrc.solvers.djrc_plus_response`, the starts
:mod:`uavjrc.solvers.djrc_plus_start`, the options
:mod:`uavjrc.solvers.djrc_plus_options`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..core import model
from ..core.channel import ChannelModel
from ..core.model import dot, norm
from ..core.numeric import Array
from ..core.params import Params
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from . import register
from .common import Style
from .djrc import DJRC, Broadcast, SwarmState, Totals, UavState, measure, totals
from .djrc_plus_options import DjrcPlusOptions
from .djrc_plus_response import (
    Swarms,
    respond,
)
from .djrc_plus_start import choose_start, plus_start
from .fbs import FbsOutcome, optimise_fbs, optimise_fbs_batch
from .fbs_objectives import FbsView, batch_capable


@dataclass(frozen=True)
class PlusStep:
    """One DJRC+ iteration's outcome: the new state, how far things moved [m], the largest relative gamma change."""

    state: SwarmState
    uav_move_m: float
    fbs_move_m: float
    gamma_change: float = 0.0

    def settled(self, settle_m: float, rate_margin: float) -> bool:
        """Nothing moved more than ``settle_m`` and no power split changed by a tenth of the margin."""
        return max(self.uav_move_m, self.fbs_move_m) < settle_m and self.gamma_change < 0.1 * rate_margin


def fbs_update(state: SwarmState, params: Params, channel: ChannelModel, options: DjrcPlusOptions) -> FbsOutcome:
    """The FBS side of one DJRC+ iteration: its ascent of ``options.fbs_objective`` from what it knows.

    ``state`` is what the FBS knows at the start of the iteration (the UAVs'
    positions [m], power splits, targets, RCS and weights, its own position
    [m], the iteration number and its step-rule state ``fbs_trial_m`` [m]).
    At iteration 0 the FBS does not move: the UAVs answer the start first
    (the FBS's view of them is only first-order right once they sit at their
    best responses to where it is; then their own re-optimisation does not
    change the gradient). ``state`` may be DJRC's batch form (arrays (L, M, ...),
    FBS (L, 3)): then every layout's ascent runs as one batch (fields (L, ...)).
    """
    u = state.uavs
    view = FbsView(u.position, u.gamma, state.fbs, u.target, u.rcs, u.weights())
    objective, tol = options.objective(view, params, channel)
    ascend = optimise_fbs_batch if state.fbs.ndim == 2 else optimise_fbs
    return ascend(
        state.fbs,
        u.position,
        u.gamma,
        params,
        channel,
        max_steps=options.fbs_steps if state.iteration > 0 else 0,
        tol=tol,
        rule=options.step_rule(),
        trial_m=state.fbs_trial_m,
        objective=objective,
    )


def step_change(old_position: Array, old_gamma: Array, position: Array, gamma: Array) -> tuple[float, float]:
    """The largest UAV move [m] and the largest relative gamma change between two iterates (rows matched)."""
    if not len(position):
        return 0.0, 0.0
    move, change = _layout_changes(old_position, old_gamma, position, gamma, len(position))
    return float(move[0]), float(change[0])


def _layout_changes(
    old_position: Array, old_gamma: Array, position: Array, gamma: Array, m: int
) -> tuple[Array, Array]:
    """:func:`step_change` of every layout of ``m`` rows: largest move [m] and relative gamma change, each (L,)."""
    move = model.row_norm(position - old_position).reshape(-1, m)
    with np.errstate(invalid="ignore", divide="ignore"):
        change = np.where(gamma > 0, np.abs(gamma - old_gamma) / gamma, np.abs(gamma - old_gamma))
    return np.max(move, axis=1), np.max(change.reshape(-1, m), axis=1)


def plus_step(state: SwarmState, params: Params, channel: ChannelModel, options: DjrcPlusOptions) -> PlusStep:
    """One DJRC+ iteration: FBS update from its measurements, broadcast, simultaneous best responses."""
    u = state.uavs
    fbs = fbs_update(state, params, channel, options)
    broadcast = measure(replace(state, fbs=fbs.fbs), params, channel)
    position, gamma, short = respond(u, broadcast, Swarms(params.d_g_m), params, channel, options)
    moved = np.any(position != u.position, axis=1)
    short_rows = np.flatnonzero(short)
    new = SwarmState(
        replace(u, position=position, gamma=gamma),
        fbs.fbs,
        state.iteration + 1,
        len(short_rows),
        tuple(int(k) for k in short_rows[:50]),
        int(np.count_nonzero(moved)),
        fbs.trial_m,
    )
    uav_move, gamma_change = step_change(u.position, u.gamma, position, gamma)
    return PlusStep(new, uav_move, float(np.linalg.norm(fbs.fbs - state.fbs)), gamma_change)


class KeepBest:
    """DJRC+'s FBS-side stopping state: the best feasible iterate and when the progress stalled.

    Used by :class:`DjrcPlus` and by the distributed runtime's FBS agent, each
    from what it knows (every UAV's state after an iteration).

    Parameters
    ----------
    options : DjrcPlusOptions
        ``patience`` and ``stall_rtol`` are used.
    """

    def __init__(self, options: DjrcPlusOptions):
        self.options = options
        self.best: tuple[float, Any] | None = None  # (weighted radar SNR, the caller's snapshot)
        self.improved_at = 0
        self.most_satisfied = (-1, 0)

    def keep(self, iteration: int, feasible: bool, uavs: UavState, params: Params, snapshot: Any) -> None:
        """Remember ``snapshot`` if iteration ``iteration`` is feasible and its weighted radar SNR the best so far."""
        if not feasible:
            return
        snr = model.radar_snr(uavs.gamma, model.target_distance(uavs.position, uavs.target), uavs.rcs, params)
        self.keep_value(iteration, float(dot(uavs.weights(), snr)), snapshot)

    def keep_value(self, iteration: int, value: float, snapshot: Any) -> None:
        """:meth:`keep` of a feasible iterate whose weighted radar SNR ``value`` is known."""
        if self.best is None or value > self.best[0] * (1.0 + self.options.stall_rtol):
            self.improved_at = iteration
        if self.best is None or value > self.best[0]:
            self.best = (value, snapshot)

    def stalled(self, iteration: int, n_satisfied: int) -> bool:
        """No better feasible iterate (by more than ``stall_rtol``) for ``patience`` iterations; without
        one, no more UAVs meeting R_min for three times as long."""
        o = self.options
        if self.best is not None:
            return iteration - self.improved_at >= o.patience
        if n_satisfied > self.most_satisfied[0]:
            self.most_satisfied = (n_satisfied, iteration)
        return iteration - self.most_satisfied[1] >= 3 * o.patience


# --- many layouts at once ----------------------------------------------------------------


@dataclass(frozen=True)
class LayoutIterate:
    """One batched iteration of one layout: its :class:`PlusStep`, its totals and its weighted radar SNR."""

    step: PlusStep
    totals: Totals
    value: float


def _stacked(states: list[SwarmState]) -> UavState:
    """The UAVs of equally sized layouts as one swarm of L M rows (ids: rows; weights explicit)."""
    m = len(states[0].uavs.gamma)
    return UavState(
        np.concatenate([s.uavs.position for s in states]),
        np.concatenate([s.uavs.gamma for s in states]),
        np.concatenate([s.uavs.target for s in states]),
        np.concatenate([s.uavs.rcs for s in states]),
        np.arange(m * len(states)),
        np.concatenate([s.uavs.weights() for s in states]),
    )


def _layout_axis(u: UavState, m: int) -> UavState:
    """The rows of :func:`_stacked` with a leading layout axis (L, M, ...) (views): DJRC's batch form."""
    assert u.weight is not None
    return UavState(*(x.reshape(-1, m, *x.shape[1:]) for x in (u.position, u.gamma, u.target, u.rcs, u.ids, u.weight)))


def plus_step_layouts(
    states: list[SwarmState], params: Params, channel: ChannelModel, options: DjrcPlusOptions
) -> list[LayoutIterate]:
    """One DJRC+ iteration of many layouts of M UAVs at once: ``[plus_step(s) for s in states]``, bit for bit.

    The FBS side (ascent, measurement, totals) runs on DJRC's batch form
    (L, M, ...); the UAV side (:func:`~uavjrc.solvers.djrc_plus_response.respond`) on the layouts' UAVs as the
    rows of one swarm (L M, ...), every operation row-wise, the broadcast
    repeated per row, the sensing and the undo of moves within each layout
    (:class:`~uavjrc.solvers.djrc_plus_response.Swarms`). Every per-layout reduction is taken in the same form
    as one layout's, so each layout gets the bits it would get alone. Also
    returns each layout's totals and weighted radar SNR (for :class:`KeepBest`).
    """
    m = len(states[0].uavs.gamma)
    u = _stacked(states)
    trial = np.array([s.fbs_trial_m for s in states])
    before = SwarmState(_layout_axis(u, m), np.array([s.fbs for s in states]), states[0].iteration, fbs_trial_m=trial)
    ascent = fbs_update(before, params, channel, options)
    heard = measure(replace(before, fbs=ascent.fbs), params, channel)
    broadcast = Broadcast(np.repeat(heard.fbs, m, axis=0), np.repeat(heard.total_received_w, m))
    position, gamma, short = respond(u, broadcast, Swarms(params.d_g_m, m), params, channel, options)
    uav_move, gamma_change = _layout_changes(u.position, u.gamma, position, gamma, m)
    fbs_move = norm(ascent.fbs - before.fbs)  # np.linalg.norm of each layout's shift
    moved = np.any(position != u.position, axis=1).reshape(-1, m).sum(axis=1)
    short = short.reshape(-1, m)
    n_short = short.sum(axis=1)
    after = SwarmState(_layout_axis(replace(u, position=position, gamma=gamma), m), ascent.fbs, before.iteration + 1)
    last = totals(after, params, channel)
    snr = model.radar_snr(
        after.uavs.gamma, model.target_distance(after.uavs.position, after.uavs.target), after.uavs.rcs, params
    )
    value = dot(after.uavs.weights(), snr)  # KeepBest's weights @ snr, per layout
    out = []
    for k, s in enumerate(states):
        rows = np.flatnonzero(short[k]) if n_short[k] else ()
        new = SwarmState(
            replace(s.uavs, position=after.uavs.position[k], gamma=after.uavs.gamma[k]),
            ascent.fbs[k],
            s.iteration + 1,
            int(n_short[k]),
            tuple(int(i) for i in rows[:50]),
            int(moved[k]),
            float(ascent.trial_m[k]),
        )
        step = PlusStep(new, float(uav_move[k]), float(fbs_move[k]), float(gamma_change[k]))
        out.append(LayoutIterate(step, last.layout(k), float(value[k])))
    return out


@register
class DjrcPlus(DJRC):
    """DJRC+: UAV best responses and a feasibility-seeking FBS (see the module notes).

    Parameters
    ----------
    scenario : Scenario
    options : DjrcPlusOptions
    channel : ChannelModel
    """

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

    def setup(self) -> None:
        """DJRC's start (positions, gamma = 0, eq. 15), then the FBS picks the best predicted start."""
        super().setup()
        assert self.state is not None
        if self.options.fbs_start == "centroid":
            return
        fbs = choose_start(self.state.uavs, self.state.fbs, self.params, self.channel, self.options)
        self.state = replace(self.state, fbs=fbs)

    def next(self) -> None:
        """One iteration, then stop when the swarm settles or stalls (feasible or not), or at T_m."""
        if self._at_limit():
            return
        self._advance(plus_step(self.state, self.params, self.channel, self.options))

    def _at_limit(self) -> bool:
        """Whether T_m is reached (then the run ends with ``max_iter``)."""
        assert self.state is not None
        if self.state.iteration < self.options.max_iter:
            return False
        self.status = "max_iter"
        self.message = f"T_m = {self.options.max_iter} iterations reached before the swarm settled" + (
            "; the best feasible iterate is returned"
            if self._rule.best
            else f"; {self._unsatisfied()} UAVs below R_min"
        )
        return True

    def _advance(self, step: PlusStep, last: Totals | None = None, value: float | None = None) -> None:
        """Take iteration ``step``: record it, keep it if best, stop when settled or stalled.

        ``last`` and ``value`` (its :class:`~uavjrc.solvers.djrc.Totals` and weighted radar SNR)
        are given by a batch, which computes them for all its layouts at once.
        """
        self.state = step.state
        self._record(last)
        if value is None:
            self._rule.keep(self.state.iteration, self._last.feasible, self.state.uavs, self.params, self.state)
        elif self._last.feasible:
            self._rule.keep_value(self.state.iteration, value, self.state)
        if step.settled(self.options.settle_m, self.options.rate_margin) or self._rule.stalled(
            self.state.iteration, self._last.n_satisfied
        ):
            self._settled()

    def _record(self, last: Totals | None = None) -> None:
        """Record the iterate (its totals computed here unless given)."""
        assert self.state is not None
        self._last = totals(self.state, self.params, self.channel) if last is None else last
        u = self.state.uavs
        self.history.record(
            self._last.eta_total, self._last.rate_total_bps, self._last.n_satisfied, u.position, u.gamma, self.state.fbs
        )

    def _settled(self) -> None:
        if self._rule.best is not None:
            self.status = "converged"
            self.message = (
                f"the swarm settled after {self.state.iteration} iterations; the best feasible iterate is returned"
            )
        else:
            self.status = "infeasible"
            self.message = (
                f"the swarm settled after {self.state.iteration} iterations with {self.state.n_stuck} UAVs that "
                f"cannot meet R_min within their radar range (UAVs {list(self.state.stuck)[:10]}); "
                "raise p_total_w, lower rate_min_bps, or spread the targets"
            )

    @classmethod
    def run_batch(cls, scenarios: list[Scenario], options: DjrcPlusOptions, channel: ChannelModel) -> list[SolveResult]:
        """Solve layouts of one size and parameters in lockstep: the answers of ``solve(s, "djrc+")``, bit for bit.

        Every layout starts as :meth:`setup` starts it; then all layouts
        still running take each iteration together (:func:`plus_step_layouts`),
        and a layout that has stopped is left as it is. An FBS objective or
        a channel model that is not batch-capable (``fbs_objectives.BATCHED``,
        ``ChannelModel.batched``) runs the layouts one by one.
        """
        solvers = [cls(s, options, channel) for s in scenarios]
        batched = batch_capable(options.fbs_objective, channel)
        if len(solvers) < 2 or not batched:  # nothing to share, or parts that map one layout only
            return [s.run() for s in solvers]
        # The errstate of LifecycleSolver.run: trial steps may overflow harmlessly (every answer is audited).
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for solver in solvers:
                DJRC.setup(solver)  # the start layout and eq. (15), layout by layout (once)
            if options.fbs_start != "centroid":
                u = _stacked([s.state for s in solvers])
                starts = choose_start(
                    _layout_axis(u, len(scenarios[0].targets)),
                    np.array([s.state.fbs for s in solvers]),
                    solvers[0].params,
                    channel,
                    options,
                )
                for solver, fbs in zip(solvers, starts, strict=True):
                    solver.state = replace(solver.state, fbs=fbs)
            running = [s for s in solvers if s.has_next()]
            while running:
                due = [s for s in running if not s._at_limit()]
                if due:
                    steps = plus_step_layouts([s.state for s in due], due[0].params, channel, options)
                    for solver, it in zip(due, steps, strict=True):
                        solver._advance(it.step, it.totals, it.value)
                running = [s for s in running if s.has_next()]
            return [s.result() for s in solvers]

    def result(self) -> SolveResult:
        if self._rule.best is not None:
            self.state = self._rule.best[1]
        return super().result()


__all__ = ["DjrcPlus", "KeepBest", "PlusStep", "fbs_update", "plus_step", "step_change"]
