"""The one driver of the iterative methods: every layout of a run advances together, one batched iteration at a time.

A method's iteration is written once, on a :class:`Batch` (arrays with a leading layout axis);
:func:`uavjrc.solve` runs a batch of one, :func:`uavjrc.solve_batch` one per group of layouts (docs/solvers.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..core.channel import ChannelModel, maps_batches
from ..core.numeric import Array
from ..core.params import Params
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from .common import Callback, IterativeSolver
from .fbs import Rows
from .fbs_objectives import batch_capable

#: The history's per-iteration fields: each a (L,) or (L, ...) array of a batch's record.
TOTALS_FIELDS = ("eta_total", "rate_total_bps", "n_satisfied")
STATE_FIELDS = ("uavs", "gamma", "fbs")
#: The lifecycle steps that only :class:`Stepped` defines (a subclass changing one is run through them).
LIFECYCLE = ("setup", "has_next", "next")


class Batch(Protocol):
    """The running layouts of one method as one state with a leading layout axis (L, ...)."""

    def ends(self, after: bool) -> NDArray[np.bool_]:
        """Which layouts end now: before another iteration (``after`` False) or after the one just taken."""
        ...

    def step(self) -> Batch:
        """One iteration of every layout."""
        ...

    def record(self) -> dict[str, Array] | None:
        """The iteration's history fields (:data:`TOTALS_FIELDS`, :data:`STATE_FIELDS`), or None if recorded."""
        ...

    def take(self, rows: Rows) -> Batch:
        """Layouts ``rows`` only."""
        ...

    def hand_back(self, row: int, solver: Any) -> None:
        """Give layout ``row``'s state to its ``solver``."""
        ...


class Lockstep:
    """:class:`Stepped` solvers (one per layout, the same method and sizes) advanced as one :class:`Batch`.

    ``rows`` maps the batch's rows to the solvers still running; the history is kept until :meth:`sync`.
    """

    def __init__(self, solvers: Sequence[Stepped]):
        self.solvers = list(solvers)
        self.rows = np.array([k for k, s in enumerate(self.solvers) if s.has_next()], dtype=np.intp)
        # Whole states are kept only for a full history; ``history="totals"`` keeps memory O(L M).
        self.full = bool(self.solvers) and self.solvers[0].history.mode == "full"
        self.record: list[tuple[Rows, dict[str, Array]]] = []
        self.batch: Batch | None = None
        if len(self.rows):
            running = [self.solvers[k] for k in self.rows]
            self.batch = type(running[0]).start_batch(running)

    def run(self, callback: Callback | None = None) -> None:
        """Advance until every layout has ended (``callback`` after each iteration: a batch of one only)."""
        while self.batch is not None:
            if self.advance() and callback is not None:
                self.sync()
                callback(self.solvers[0].iterate())
        self.sync()

    def advance(self) -> bool:
        """End the layouts due before an iteration, take one iteration of the others, end those it stopped;
        whether an iteration was taken."""
        if self.batch is None:
            return False
        self._finish(self.batch.ends(after=False), after=False)
        if self.batch is None:
            return False
        self.batch = self.batch.step()
        fields = self.batch.record()
        if fields is not None:
            self.record.append((self.rows, fields))
        self._finish(self.batch.ends(after=True), after=True)
        return True

    def _finish(self, stop: NDArray[np.bool_], after: bool) -> None:
        """Hand the layouts ``stop`` back to their solvers, which conclude by their stopping rules."""
        assert self.batch is not None
        if not stop.any():
            return
        for row in np.flatnonzero(stop):
            solver = self.solvers[self.rows[row]]
            self.batch.hand_back(int(row), solver)
            solver.conclude(after)
        keep = np.flatnonzero(~stop)
        self.rows = self.rows[keep]
        self.batch = self.batch.take(keep) if len(keep) else None

    def sync(self) -> None:
        """Hand every running layout its state, and every solver the history recorded so far."""
        if self.batch is not None:
            for row, k in enumerate(self.rows):
                self.batch.hand_back(row, self.solvers[k])
        self._histories()

    def _histories(self) -> None:
        """Append every recorded iteration to the history of each layout that took it (a stable sort by layout)."""
        if not self.record:
            return
        record, self.record = self.record, []
        names = TOTALS_FIELDS + (STATE_FIELDS if self.full else ())
        if len(self.solvers) == 1:  # a batch of one: its iterations in order, nothing to regroup
            for _, f in record:
                self.solvers[0].history.record(*(f[name][0] for name in TOTALS_FIELDS + STATE_FIELDS))
            return
        rows = np.concatenate([rows for rows, _ in record])
        order = np.argsort(rows, kind="stable")
        split = np.cumsum(np.bincount(rows, minlength=len(self.solvers)))[:-1]
        for name in names:
            blocks = np.split(np.concatenate([fields[name] for _, fields in record])[order], split)
            for solver, block in zip(self.solvers, blocks, strict=True):
                getattr(solver.history, name).extend(block if name in STATE_FIELDS else block.tolist())


class Stepped(IterativeSolver):
    """An iterative method whose iteration is a :class:`Batch`: the lifecycle and ``run_batch`` of all of them.

    Subclasses implement :meth:`begin`, :meth:`start_batch`, :meth:`conclude` and :meth:`result`;
    :func:`uavjrc.solve_batch` batches exactly the classes that keep this ``setup``, ``has_next`` and ``next``.
    """

    def __init__(self, scenario: Scenario, options: Any, channel: ChannelModel, **kwargs: Any):
        super().__init__(scenario, options, channel, **kwargs)
        self.ended = False
        self._lockstep: Lockstep | None = None
        #: The channel as the batch asks it: offsets (L, M, 3), layout by layout if it maps (M, 3) only.
        self.batch_channel = batch_channel(channel)

    def begin(self) -> None:  # pragma: no cover - abstract
        """One layout's start state (and its first history entry); set ``ended`` if it cannot start."""
        raise NotImplementedError

    @classmethod
    def start_batch(cls, solvers: list[Any]) -> Batch:  # pragma: no cover - abstract
        """The start of ``solvers`` (each after :meth:`begin`) as one batch."""
        raise NotImplementedError

    def conclude(self, after: bool) -> None:  # pragma: no cover - abstract
        """Status and message of this layout, ended by the batch before an iteration or ``after`` one."""
        raise NotImplementedError

    def setup(self) -> None:
        """:meth:`begin`, then this layout as a batch of one."""
        self.begin()
        self._lockstep = Lockstep([self])

    def has_next(self) -> bool:
        return not self.ended

    def next(self) -> None:
        """One iteration of the batch of one (or the decision that the run has ended)."""
        assert self._lockstep is not None
        self._lockstep.advance()
        self._lockstep.sync()

    def run(self, callback: Callback | None = None) -> SolveResult:
        """As :meth:`LifecycleSolver.run <uavjrc.solvers.common.LifecycleSolver.run>`, the batch of one in one go
        unless a subclass changes ``setup``, ``has_next`` or ``next``."""
        if any(getattr(type(self), name) is not getattr(Stepped, name) for name in LIFECYCLE):
            return super().run(callback)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # as LifecycleSolver.run
            self.setup()
            assert self._lockstep is not None
            self._lockstep.run(callback)
            return self.result()

    @classmethod
    def run_batch(cls, scenarios: Sequence[Scenario], options: Any, channel: ChannelModel) -> list[SolveResult]:
        """Solve layouts of one size, parameters and channel as one batch: the answers of ``run()`` for each
        (one by one for an objective or channel that maps one layout only, :func:`~.fbs_objectives.batch_capable`)."""
        solvers = [cls(scenario, options, channel) for scenario in scenarios]
        if len(solvers) < 2 or not batch_capable(options.fbs_objective, channel):
            return [solver.run() for solver in solvers]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for solver in solvers:
                solver.begin()
            Lockstep(solvers).run()
            return [solver.result() for solver in solvers]


class LayoutByLayout:
    """A channel model that maps only one layout's offsets (M, 3) (no ``batched = True``) asked layout by layout."""

    batched = True

    def __init__(self, channel: ChannelModel):
        self.channel = channel
        self.name = channel.name

    def gain(self, delta: Array, params: Params) -> Array:
        if delta.ndim < 3:
            return self.channel.gain(delta, params)
        layouts = delta.reshape(-1, *delta.shape[-2:])
        return np.stack([self.channel.gain(d, params) for d in layouts]).reshape(delta.shape[:-1])

    def gain_grad(self, delta: Array, params: Params) -> tuple[Array, Array]:
        if delta.ndim < 3:
            return self.channel.gain_grad(delta, params)
        parts = [self.channel.gain_grad(d, params) for d in delta.reshape(-1, *delta.shape[-2:])]
        gain = np.stack([h for h, _ in parts]).reshape(delta.shape[:-1])
        return gain, np.stack([g for _, g in parts]).reshape(delta.shape)


def batch_channel(channel: ChannelModel) -> ChannelModel:
    """``channel``, or :class:`LayoutByLayout` of it if it maps one layout's offsets (M, 3) only."""
    return channel if maps_batches(channel) else LayoutByLayout(channel)  # type: ignore[return-value]


def stacked(arrays: Sequence[Array]) -> Array:
    """Per-layout arrays with a leading layout axis (a view of the one array of a batch of one)."""
    return arrays[0][None] if len(arrays) == 1 else np.stack(arrays)


__all__ = ["Batch", "LayoutByLayout", "Lockstep", "Stepped", "batch_channel", "stacked"]
