"""Pieces every solver shares: option models, the lifecycle, the start layout (eq. 15) and FBS options."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from scipy.spatial import cKDTree

from ..core import model
from ..core.channel import ChannelModel
from ..core.errors import InputError
from ..core.evaluation import Deployment, Evaluation
from ..core.numeric import Array, plain_scalar
from ..core.options import StrictOptions
from ..core.params import Params
from ..core.resources import history_bytes, linear_bytes
from ..core.system import System, close_pairs, fbs_floor, separation_limit
from ..scenario.result import FULL_HISTORY_MAX_UAVS, History, SolveResult
from ..scenario.scenario import Scenario
from .fbs import FbsOutcome, StepRule, make_rule, optimise_fbs
from .fbs_objectives import FbsObjectiveName, FbsView, make_objective


class SolverOptions(StrictOptions):
    """Base of every solver's options: validated, immutable, unknown names rejected."""

    error_field, unknown_problem = "options", "unknown option for this method (known: {known})"

    @classmethod
    def parse(cls, values: dict[str, Any], source: str = "options") -> SolverOptions:
        """Validate ``values`` into options, raising :class:`InputError` on bad ones.

        numpy scalars count as the Python numbers they hold (``np.int64(10)`` is an int).
        """
        if not isinstance(values, Mapping):
            raise TypeError(f"options must be a mapping of names to values, got {type(values).__name__}")
        values = {str(k): plain_scalar(v) for k, v in values.items()}
        return super().parse(values, source)


class FbsOptions(SolverOptions):
    """Options of the FBS update P2 (shared by DJRC, FROC and ORFC)."""

    fbs_steps: int = Field(20, ge=0, description="T_F: most gradient steps per FBS update")
    fbs_tol: float = Field(1.0, gt=0, description="epsilon: stop when |grad R_t| < this [bit/s/m]")
    fbs_rule: Literal["backtracking", "fixed"] = Field(
        "backtracking", description="step rule: capped backtracking (default) or the paper's fixed alpha"
    )
    fbs_lr: float = Field(1e-3, gt=0, description="alpha of the fixed rule [m^2 s/bit]")
    fbs_max_step_m: float = Field(10.0, gt=0, description="longest FBS step of the backtracking rule [m]")
    fbs_objective: FbsObjectiveName = Field(
        "sum_rate",
        description="what the FBS maximises: sum_rate (P2), max_min_rate, least_power, sensing or a registered one",
    )

    def step_rule(self) -> StepRule:
        """The ``fbs_rule`` with its ``fbs_lr`` or ``fbs_max_step_m``."""
        return make_rule(self.fbs_rule, self.fbs_lr, self.fbs_max_step_m)

    def ascend(
        self, view: FbsView, params: Params, channel: ChannelModel, trial_m: Any = None, max_steps: int | None = None
    ) -> FbsOutcome:
        """The FBS ascent (:func:`~uavjrc.solvers.fbs.optimise_fbs`) of ``fbs_objective`` from ``view``, of one
        layout or a batch: the one call of every method, runtime and env. ``trial_m`` [m] is the step rule's
        state from the last call, ``max_steps`` T_F (``fbs_steps`` by default)."""
        objective, tol = make_objective(self.fbs_objective, view, params, channel, self.fbs_tol)
        return optimise_fbs(
            view.fbs,
            view.uavs,
            view.gamma,
            params,
            channel,
            max_steps=self.fbs_steps if max_steps is None else max_steps,
            tol=tol,
            rule=self.step_rule(),
            trial_m=trial_m,
            objective=objective,
        )


class IterativeOptions(FbsOptions):
    """Options of the iterative methods (DJRC, DJRC+, FROC, ORFC): the FBS update's and the history's."""

    history: Literal["auto", "full", "totals"] = Field(
        "auto", description="per-iteration record: full state, totals only, or auto (full up to 1000 UAVs)"
    )


@dataclass(frozen=True)
class Iterate:
    """What ``callback=`` sees after each iteration (like scipy's ``intermediate_result``).

    Attributes
    ----------
    method : str
        The solver's registered name.
    iteration, total : int, int or None
        Iterations done so far; the most the method may take (for a progress bar), if it has a limit.
    uavs, gamma, fbs : ndarray (M, 3), (M,), (3,)
        UAV positions [m], power splits, FBS position [m].
    eta_total, rate_total_bps, n_satisfied : float, float, int
        Total radar SNR eta_t (linear), sum rate R_t [bit/s], UAVs meeting R_min.
    state : object
        The method's own state object (e.g. DJRC's :class:`~uavjrc.solvers.djrc_swarm.SwarmState`).
    """

    method: str
    iteration: int
    uavs: Array
    gamma: Array
    fbs: Array
    eta_total: float
    rate_total_bps: float
    n_satisfied: int
    total: int | None
    state: Any


Callback = Callable[[Iterate], Any]


#: A deployment to start from (what :meth:`LifecycleSolver.check_warm_start` reads: uavs, gamma, fbs).
WarmStart = SolveResult | Deployment


@dataclass(frozen=True)
class Style:
    """How a method looks in every figure: matplotlib colour, marker and line style."""

    color: str
    marker: str
    linestyle: str = "-"


class LifecycleSolver:
    """The one lifecycle of every method, pymoo style: ``setup(); while has_next(): next(); result()``.

    Subclasses set ``name`` and ``Options`` (and ``label``, ``style``, ``reference``) and implement
    :meth:`setup`, :meth:`has_next`, :meth:`next`, :meth:`result` and :meth:`iterate`.

    Parameters
    ----------
    scenario : Scenario
        Targets, parameters and channel.
    options : SolverOptions
        The method's validated ``Options``.
    channel : ChannelModel
        The UAV-FBS channel model to plan with.
    warm_start : SolveResult or Deployment, optional
        A deployment to start from, for methods that can use one (each says how); see :meth:`check_warm_start`.
    """

    name: str = "solver"
    Options: type[SolverOptions] = SolverOptions
    #: Name in tables, reports and legends (the registered name if empty).
    label: str = ""
    #: Look in every figure; ``None``: a spare colour.
    style: Style | None = None
    #: A centralised yardstick (the optimum) rather than a compared method: run last, gaps measured to it.
    reference: bool = False

    def __init__(self, scenario: Scenario, options: Any, channel: ChannelModel, *, warm_start: WarmStart | None = None):
        self.scenario = scenario
        self.options = options
        self.channel = channel
        self.params = scenario.params
        self.system = System(scenario.params, channel)
        self.warm_start = None if warm_start is None else self.check_warm_start(warm_start)
        self._started = time.perf_counter()

    def setup(self) -> None:  # pragma: no cover - abstract
        """Build the start state."""
        raise NotImplementedError

    def has_next(self) -> bool:  # pragma: no cover - abstract
        """Whether another iteration is due."""
        raise NotImplementedError

    def next(self) -> None:  # pragma: no cover - abstract
        """One iteration (or the decision that the run has ended)."""
        raise NotImplementedError

    def result(self) -> SolveResult:  # pragma: no cover - abstract
        """The audited answer."""
        raise NotImplementedError

    def iterate(self) -> Iterate:  # pragma: no cover - abstract
        """The state after the latest iteration, as ``callback=`` sees it."""
        raise NotImplementedError

    def run(self, callback: Callback | None = None) -> SolveResult:
        """``setup()``, then ``while has_next(): next()``, calling ``callback(iterate())`` after each iteration."""
        # Overflow or 0/0 in a trial step is harmless: the answer is re-audited (non-finite: a violation).
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            self.setup()
            seen = self.iterate().iteration if callback is not None else 0
            while self.has_next():
                self.next()
                if callback is None:
                    continue
                now = self.iterate()
                if now.iteration != seen:  # a last next() may only decide that the run has ended
                    callback(now)
                seen = now.iteration
            return self.result()

    def check_warm_start(self, start: WarmStart) -> Deployment:
        """``start`` as a deployment of this scenario (raises :class:`InputError` on a shape mismatch)."""
        sc = self.scenario
        try:
            uavs, gamma, fbs = start.uavs, start.gamma, start.fbs
        except AttributeError:
            raise InputError("must have uavs, gamma and fbs (a result or a deployment)", None, "warm_start") from None
        return Deployment.build(sc.targets, uavs, gamma, fbs, self.params, sc.weights, sc.rcs, source="warm_start")

    def answer(
        self,
        status: str,
        message: str,
        iterations: int,
        deployment: Deployment,
        history: History,
        info: dict[str, Any],
        evaluation: Evaluation | None = None,
    ) -> SolveResult:
        """:meth:`SolveResult.build <uavjrc.scenario.result.SolveResult.build>` with this run's name, parameters,
        options, channel and time since ``_started`` [s] (set when the run begins)."""
        return SolveResult.build(
            self.name,
            status,
            message,
            iterations,
            deployment,
            self.params,
            history=history,
            elapsed_s=time.perf_counter() - self._started,
            options=self.options.model_dump(),
            info=info,
            channel=self.channel,
            evaluation=evaluation,
        )


class IterativeSolver(LifecycleSolver):
    """The lifecycle plus a per-iteration history (``options.history``: ``auto``, ``full`` or ``totals``)."""

    def __init__(self, scenario: Scenario, options: Any, channel: ChannelModel, *, warm_start: WarmStart | None = None):
        super().__init__(scenario, options, channel, warm_start=warm_start)
        self.history = History.for_swarm(options.history, scenario.n_targets)

    @classmethod
    def estimate_bytes(cls, scenario: Scenario, options: Any) -> int:
        """Peak memory of a run [bytes]: O(M) state plus the history (see :mod:`uavjrc.core.resources`)."""
        m = scenario.n_targets
        return linear_bytes(m) + history_bytes(options.history, m, options.max_iter, FULL_HISTORY_MAX_UAVS)


def initial_fbs(targets: Array, uav_heights: Array, params: Params) -> Array:
    """Eq. (15): target centroid, height max_m H_m + d_h clipped to H_max [m]."""
    cx, cy = targets.mean(axis=0)
    return np.array([cx, cy, fbs_floor(uav_heights, params)])


def start_positions(targets: Array, params: Params) -> tuple[Array, list[int]]:
    """Algorithm 1 line 1: every UAV at (x_n, y_n, d_g), separated where targets crowd.

    UAVs are stacked in layers d_g apart (within H_max - d_h, the FBS's margin): wherever two UAVs of a
    layer are closer than d_g (a breach of C3), the one with the larger index moves up one layer, at
    O(M log M) per layer however crowded it is.

    Returns
    -------
    positions : ndarray (M, 3)
        Start positions [m].
    unresolved : list of int
        UAVs still in breach of C3 because no layer is left (empty when the start is valid).
    """
    m = len(targets)
    positions = np.column_stack([targets, np.full(m, params.d_g_m)])
    ceiling = params.h_max_m - params.d_h_m
    in_layer = np.arange(m)  # the UAVs of the current layer, in index order
    layer = 0
    while True:
        height = params.d_g_m * (layer + 1)
        movers = in_layer[has_lower_neighbour(targets[in_layer], params.d_g_m)]
        if len(movers) == 0:
            return positions, []
        if height + params.d_g_m > ceiling:
            return positions, movers.tolist()
        positions[movers, 2] = height + params.d_g_m
        in_layer = movers
        layer += 1


def has_lower_neighbour(points: Array, min_distance: float) -> NDArray[np.bool_]:
    """For each point, whether a point of lower index lies closer than ``min_distance`` [m].

    :func:`~uavjrc.core.system.close_pairs`'s verdict without listing the O(M^2) pairs of a crowd: in cells
    of side 0.7 ``min_distance`` every point but a cell's first has a closer lower-index point, so only the
    first points are checked, each against at most 25 cells: O(M log M) at any density.
    """
    m = len(points)
    out = np.zeros(m, dtype=bool)
    if m < 2:
        return out
    scaled = (points - points.min(axis=0)) / (0.7 * min_distance)
    if not np.all(scaled < 2.0**52):  # cells too fine for integers (a tiny d_g): no crowding to exploit
        pairs, _ = close_pairs(points, min_distance)
        out[pairs.max(axis=1)] = True
        return out
    cells = np.floor(scaled).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)  # lowest index of each cell
    out[:] = True
    out[first] = False
    first.sort()
    limit = separation_limit(min_distance)
    near = cKDTree(points[first]).sparse_distance_matrix(cKDTree(points), limit, output_type="ndarray")
    rep, other = first[near["i"]], near["j"].astype(np.intp)
    lower = other < rep
    rep, other = rep[lower], other[lower]
    close = model.row_norm(points[rep] - points[other]) < limit
    out[rep[close]] = True
    return out


def names(indices: list[int], most: int = 10) -> str:
    """UAV indices as short text: ``'1, 4, 7'`` (``'and N more'`` past ``most``)."""
    shown = ", ".join(str(k) for k in indices[:most])
    return shown + (f" and {len(indices) - most} more" if len(indices) > most else "")
