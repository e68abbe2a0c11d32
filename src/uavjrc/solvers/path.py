"""The driver shared by FROC and ORFC: UAV placement on the paths towards the FBS and P2, alternated to a
fixed point for every layout of a batch at once (docs/baselines.md)."""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from ..core import model
from ..core.channel import ChannelModel
from ..core.evaluation import Deployment, Evaluation
from ..core.numeric import Array
from ..scenario.result import SolveResult, summarise_violations
from ..scenario.scenario import Scenario
from .common import Iterate, IterativeOptions, initial_fbs, names, start_positions
from .fbs_objectives import FbsView
from .path_geometry import FbsPath, separate
from .stepper import Stepped, stacked


@dataclass
class FbsDamping:
    """Damping of the FBS update (docs/baselines.md): the FBS moves ``factor`` times P2's step, halved whenever
    a step reverses the last one while at least ``persist`` times as long."""

    factor: float = 1.0
    reversals: int = 0
    last: Array | None = None
    persist: float = 0.5

    def step(self, fbs: Array, proposal: Array) -> Array:
        """The next FBS [m] from the current one and P2's proposal [m]."""
        step = proposal - fbs
        reversed_ = self.last is not None and float(step @ self.last) < 0
        if reversed_ and np.linalg.norm(step) >= self.persist * np.linalg.norm(self.last):
            self.factor *= 0.5
            self.reversals += 1
        self.last = step
        return fbs + self.factor * step if self.factor < 1.0 else proposal


class PathOptions(IterativeOptions):
    """Options shared by FROC and ORFC (defaults chosen here; the paper gives none)."""

    gamma_fixed: float = Field(0.5, ge=0, le=1, description="fixed power split factor of every UAV")
    max_iter: int = Field(100, ge=1, description="most alternations of UAV placement and FBS update (P2)")
    fbs_move_tol_m: float = Field(1.0, gt=0, description="stop when an FBS update moves it less than this [m]")
    separate: bool = Field(
        True, description="C3 repair: a UAV ending closer than d_g to one of lower index yields along its path"
    )


@dataclass(frozen=True)
class Placement:
    """One layout's UAV placement for a fixed FBS: path parameters ``s`` (M,), ``positions`` (M, 3) [m], whether
    it reached its own fixed point, and ``masks`` (M,) of the UAVs the solver reports (e.g. ``capped_uavs``)."""

    s: Array
    positions: Array
    converged: bool
    masks: dict[str, NDArray[np.bool_]]

    @functools.cached_property
    def info(self) -> dict[str, list[int]]:
        """The :attr:`masks` as lists of UAV indices."""
        return {name: mask.nonzero()[0].tolist() for name, mask in self.masks.items()}


@dataclass(frozen=True)
class Layouts:
    """Row data of L layouts of M UAVs each, stacked layout after layout (a batch).

    Attributes
    ----------
    start, fbs, ground : ndarray (L M, 3)
        Path starts, each row's FBS (its layout's) and the targets on the ground (z = 0) [m].
    gamma, rcs : ndarray (L M,)
        Power splits and target RCS [m^2].
    count : int
        Number of layouts L.
    """

    start: Array
    fbs: Array
    gamma: Array
    rcs: Array
    ground: Array
    count: int

    @classmethod
    def of(cls, solvers: Sequence[PathBaseline]) -> Layouts:
        """The rows of ``solvers`` (the same M): paths from their start layouts towards their FBS."""
        return cls(
            np.concatenate([s.start for s in solvers]),
            np.repeat(np.stack([s.fbs for s in solvers]), len(solvers[0].start), axis=0),
            np.concatenate([s.gamma for s in solvers]),
            np.concatenate([s.scenario.rcs for s in solvers]),
            np.concatenate([s.ground for s in solvers]),
            len(solvers),
        )

    @property
    def m(self) -> int:
        """UAVs per layout."""
        return len(self.start) // self.count

    def split(self, values: NDArray[Any]) -> list[NDArray[Any]]:
        """Per-row ``values`` (L M, ...) as one array per layout."""
        return list(values.reshape(self.count, self.m, *values.shape[1:]))

    def placements(
        self, path: FbsPath, s: Array, converged: Sequence[bool], **masks: NDArray[np.bool_]
    ) -> list[Placement]:
        """One :class:`Placement` per layout at path parameters ``s`` (L M,), with its rows of ``masks`` (L M,)."""
        split = {name: self.split(mask) for name, mask in masks.items()}
        return [
            Placement(s_k, q_k, bool(ok), {name: v[k] for name, v in split.items()})
            for k, (s_k, q_k, ok) in enumerate(zip(self.split(s), self.split(path.points(s)), converged, strict=True))
        ]


class PathBaseline(Stepped):
    """Driver shared by FROC and ORFC: alternate P2 (damped, :class:`FbsDamping`) and UAV placement on the paths
    until the FBS moves less than ``fbs_move_tol_m`` (docs/baselines.md, "Loop"); subclasses implement
    :meth:`place_layouts`."""

    name = "path"
    Options: type[PathOptions] = PathOptions
    #: ``(key, text)``: what the message says of the UAVs listed in ``info[key]`` (when any are).
    remarks: tuple[tuple[str, str], ...] = ()

    def __init__(self, scenario: Scenario, options: PathOptions, channel: ChannelModel, **kwargs: Any):
        super().__init__(scenario, options, channel, **kwargs)
        m = scenario.n_targets
        self.gamma = np.full(m, options.gamma_fixed)
        self.ground = np.column_stack([scenario.targets, np.zeros(m)])

    def place_layouts(self, rows: Layouts) -> list[Placement]:  # pragma: no cover - abstract
        """Every UAV of every layout on its path towards its layout's FBS, each layout bit for bit as alone."""
        raise NotImplementedError

    def begin(self) -> None:
        """Start layout and FBS by eq. (15) (or the ``warm_start``'s FBS); :meth:`start_batch` places the UAVs."""
        self._started = time.perf_counter()
        targets, warm = self.scenario.targets, self.warm_start
        self.start, self.unresolved = start_positions(targets, self.params)
        self.fbs = initial_fbs(targets, self.start[:, 2], self.params) if warm is None else warm.fbs.copy()
        self.iterations, self.fixed_point = 0, False

    @classmethod
    def start_batch(cls, solvers: list[Any]) -> PathBatch:
        """The start's record and first placement of every layout, at once."""
        _record_together(solvers, [s.start for s in solvers])
        _place_together(solvers)
        for solver in solvers:
            solver.damping = FbsDamping()
        return PathBatch(solvers)

    def conclude(self, after: bool) -> None:
        """A fixed point or ``max_iter`` alternations: the status comes from the audit of the answer."""
        self.ended = True

    def iterate(self) -> Iterate:
        p, last = self.placement, self._last
        return Iterate(self.name, self.iterations, p.positions, self.gamma, self.fbs, *last, self.options.max_iter, p)

    def result(self) -> SolveResult:
        """The last placement and FBS, audited."""
        sc, placement, damping = self.scenario, self.placement, self.damping
        dep = Deployment(sc.targets, placement.positions, self.gamma, self.fbs, sc.weights, sc.rcs)
        ev = self.system.evaluate(dep)  # the audit, once: for the verdict's words and for the result
        status, message = self._verdict(ev)
        if damping.reversals:
            message += (
                f"; the FBS update reversed {damping.reversals} times without shrinking (an oscillation of "
                f"placement and P2), so its steps were damped to {damping.factor:g} of P2's"
            )
        info: dict[str, Any] = {
            **placement.info,
            "start_unresolved_uavs": self.unresolved,
            "path_s": placement.s.tolist(),
            "fbs_damping": damping.factor,
        }
        return self.answer(status, message, self.iterations, dep, self.history, info, ev)

    def _verdict(self, ev: Evaluation) -> tuple[str, str]:
        """Status and message from the audit ``ev`` of the answer."""
        o, n = self.options, self.iterations
        notes = self._notes(self.placement)
        if self.unresolved:
            notes = f"; targets too crowded to start apart (UAVs {names(self.unresolved)})" + notes
        if not self.fixed_point:
            return "max_iter", (
                f"no fixed point after max_iter = {o.max_iter} placement/FBS alternations (the FBS still moves at "
                f"least fbs_move_tol_m = {o.fbs_move_tol_m:g} m); raise max_iter or fbs_move_tol_m" + notes
            )
        if ev.feasible:
            return "converged", f"fixed point after {n} placement/FBS alternations; all constraints hold" + notes
        return "infeasible", (
            f"fixed point after {n} placement/FBS alternations, but {summarise_violations(ev.violations)}"
            + notes
            + "; change gamma_fixed, p_total_w or rate_min_bps, or spread the targets"
        )

    def _notes(self, placement: Placement) -> str:
        """The message's remarks on ``placement``: :attr:`remarks` of its non-empty ``info`` lists."""
        info = placement.info
        return "".join(f"; UAVs {names(info[key])} {text}" for key, text in self.remarks if info[key])

    def _separate(
        self, path: FbsPath, s: Array, forward: bool, layouts: int
    ) -> tuple[Array, NDArray[np.bool_], NDArray[np.bool_]]:
        """The C3 repair (:func:`~uavjrc.solvers.path_geometry.separate`) if option ``separate`` asks for it: the
        path parameters and the masks of the rows that yielded and of those left in a pair too close."""
        unseparated = np.zeros(len(s), dtype=bool)
        if not self.options.separate:
            return s, unseparated, unseparated.copy()
        d_g, advice = self.params.d_g_m, self.resource_advice
        sep = separate(path, s, d_g, forward=forward, method=self.name, advice=advice, layouts=layouts)
        unseparated[sep.unresolved] = True
        return sep.s, sep.yielded, unseparated


@dataclass(frozen=True)
class PathBatch:
    """FROC's or ORFC's running layouts as one :class:`~uavjrc.solvers.stepper.Batch`; their states in their solvers."""

    solvers: list[PathBaseline]

    def ends(self, after: bool) -> NDArray[np.bool_]:
        return np.array([s.fixed_point or s.iterations >= s.options.max_iter for s in self.solvers])

    def step(self) -> PathBatch:
        """P2 from every layout's placement (damped), then every UAV placed for its new FBS and recorded."""
        moved = []
        for solver, proposal in zip(self.solvers, _fbs_proposals(self.solvers), strict=True):
            new_fbs = solver.damping.step(solver.fbs, proposal)
            moved.append(float(np.linalg.norm(new_fbs - solver.fbs)))
            solver.fbs = new_fbs
        # The placement follows the FBS update, so the UAVs end where the rule wants them for the final FBS.
        _place_together(self.solvers)
        _record_together(self.solvers, [s.placement.positions for s in self.solvers])
        for solver, move in zip(self.solvers, moved, strict=True):
            solver.iterations += 1
            solver.fixed_point = move < solver.options.fbs_move_tol_m and solver.placement.converged
        return self

    def record(self) -> None:
        return None  # recorded by the step (:func:`_record_together`)

    def take(self, rows: NDArray[np.intp]) -> PathBatch:
        return PathBatch([self.solvers[k] for k in rows])

    def hand_back(self, row: int, solver: PathBaseline) -> None:
        pass  # the state is the solver's already


def _fbs_proposals(solvers: Sequence[PathBaseline]) -> Array:
    """P2's proposal (L, 3) [m] for every solver's FBS, one ascent of every layout from its placement."""
    first = solvers[0]
    view = FbsView(
        stacked([s.placement.positions for s in solvers]),
        stacked([s.gamma for s in solvers]),
        stacked([s.fbs for s in solvers]),
        stacked([s.scenario.targets for s in solvers]),
        stacked([s.scenario.rcs for s in solvers]),
        stacked([s.scenario.weights for s in solvers]),
    )
    return first.options.ascend(view, first.params, first.batch_channel).fbs


def _record_together(solvers: Sequence[PathBaseline], uavs: Sequence[Array]) -> None:
    """Record every solver's state (UAVs ``uavs``, its current FBS): totals of (L, M) arrays,
    per-layout reductions over C-contiguous rows (the bits of one layout's 1-D sums)."""
    first = solvers[0]
    q, fbs, gamma = np.stack(uavs), np.stack([s.fbs for s in solvers]), np.stack([s.gamma for s in solvers])
    rate = model.rates(q, gamma, fbs, first.params, first.batch_channel)
    distance = model.target_distance(q, np.stack([s.ground for s in solvers]))
    snr = first.system.radar_snr(gamma, distance, np.stack([s.scenario.rcs for s in solvers]))
    eta, total, n_ok = snr.sum(axis=-1), rate.sum(axis=-1), np.count_nonzero(first.system.meets_rate(rate), axis=-1)
    for k, solver in enumerate(solvers):
        solver._last = (float(eta[k]), float(total[k]), int(n_ok[k]))
        solver.history.record(*solver._last, q[k], solver.gamma, solver.fbs)


def _place_together(solvers: Sequence[PathBaseline]) -> None:
    """Set every solver's ``placement`` for its current FBS, all layouts in one vectorised placement."""
    for solver, placement in zip(solvers, solvers[0].place_layouts(Layouts.of(solvers)), strict=True):
        solver.placement = placement


__all__ = ["FbsDamping", "Layouts", "PathBaseline", "PathBatch", "PathOptions", "Placement"]
