"""Pieces every solver shares: option models, the start layout (eq. 15) and FBS options."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..channel import ChannelModel
from ..errors import InputError
from ..evaluation import close_pairs
from ..params import Params, pydantic_problem
from ..result import History
from ..scenario import Scenario
from .fbs import FbsObjective, StepRule, make_rule
from .fbs_objectives import FbsObjectiveName, FbsView, make_objective

Array = NDArray[np.float64]


class SolverOptions(BaseModel):
    """Base of every solver's options: validated, immutable, unknown names rejected."""

    # strict: a boolean is not an integer and a string is not a number
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    @classmethod
    def parse(cls, values: dict[str, Any], source: str = "options") -> SolverOptions:
        """Validate ``values`` into options, raising :class:`InputError` on bad ones."""
        try:
            return cls(**values)
        except ValidationError as exc:
            err = exc.errors()[0]
            name = ".".join(str(p) for p in err.get("loc", ())) or "options"
            if err["type"] == "extra_forbidden":
                known = ", ".join(cls.model_fields)
                raise InputError(f"unknown option for this method (known: {known})", source, name) from None
            raise InputError(pydantic_problem(err), source, name) from None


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
        "sum_rate", description="what the FBS maximises: sum_rate (P2), max_min_rate, least_power or sensing"
    )

    def step_rule(self) -> StepRule:
        return make_rule(self.fbs_rule, self.fbs_lr, self.fbs_max_step_m)

    def objective(self, view: FbsView, params: Params, channel: ChannelModel) -> tuple[FbsObjective, float]:
        """The FBS objective named by ``fbs_objective`` for ``view``, and ``fbs_tol`` in its gradient unit."""
        return make_objective(self.fbs_objective, view, params, channel, self.fbs_tol)


class IterativeSolver:
    """Shared set-up of the iterative methods: scenario, options, channel, parameters, history.

    ``options`` must have a ``history`` field (``auto``, ``full`` or ``totals``).
    """

    def __init__(self, scenario: Scenario, options: Any, channel: ChannelModel):
        self.scenario = scenario
        self.options = options
        self.channel = channel
        self.params = scenario.params
        self.history = History.for_swarm(options.history, scenario.n_targets)


def initial_fbs(targets: Array, uav_heights: Array, params: Params) -> Array:
    """Eq. (15): target centroid, height max_m H_m + d_h clipped to H_max [m]."""
    cx, cy = targets.mean(axis=0)
    return np.array([cx, cy, min(float(uav_heights.max()) + params.d_h_m, params.h_max_m)])


def start_positions(targets: Array, params: Params) -> tuple[Array, list[int]]:
    """Algorithm 1 line 1: every UAV at (x_n, y_n, d_g), separated where targets crowd.

    Targets closer than d_g to each other would start in breach of C3. The
    rule: UAVs are stacked in layers d_g apart; wherever two UAVs of a layer
    are closer than d_g, the one with the larger index moves up one layer.
    Layers stay within H_max - d_h so the FBS keeps its margin. Layers are
    d_g apart vertically, so only UAVs of the same layer can conflict.

    Returns
    -------
    positions : ndarray (M, 3)
        Start positions [m].
    unresolved : list of int
        UAVs still in breach of C3 because no layer is left (empty when the
        start is valid).
    """
    m = len(targets)
    positions = np.column_stack([targets, np.full(m, params.d_g_m)])
    ceiling = params.h_max_m - params.d_h_m
    layer = 0
    while True:
        height = params.d_g_m * (layer + 1)
        in_layer = np.flatnonzero(np.isclose(positions[:, 2], height))
        pairs, _ = close_pairs(positions[in_layer], params.d_g_m)
        if len(pairs) == 0:
            return positions, []
        movers = np.unique(in_layer[pairs.max(axis=1)])
        if height + params.d_g_m > ceiling:
            return positions, sorted(int(k) for k in movers)
        positions[movers, 2] = height + params.d_g_m
        layer += 1
