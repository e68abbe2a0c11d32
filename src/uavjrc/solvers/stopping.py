"""When DJRC and DJRC+ stop, written once for the solvers' drivers and the distributed runtime's FBS.

Each rule takes what the FBS knows after an iteration (or a runtime round): one layout's numbers or (L,) arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core import model
from ..core.model import dot
from ..core.numeric import Array
from ..core.params import Params

# --- DJRC (docs/reference.md §3.7) ------------------------------------------------------------------


def out_of_iterations(iteration: int, max_iter: int) -> bool:
    """T_m: ``max_iter`` iterations (or rounds) taken."""
    return iteration >= max_iter


def djrc_converged(feasible: Any) -> Any:
    """DJRC converges when every constraint holds (``feasible``: a bool, or (L,) for a batch)."""
    return feasible


def djrc_blocked(n_acted: Any, feasible: Any) -> Any:
    """DJRC is infeasible when no UAV acted in the last iteration and a constraint still fails."""
    return (np.asarray(n_acted) == 0) & ~np.asarray(feasible)


# --- DJRC+ (docs/djrc_plus.md) ----------------------------------------------------------------------


def plus_settled(uav_move_m: Any, fbs_move_m: Any, gamma_change: Any, settle_m: float, rate_margin: float) -> Any:
    """DJRC+ settles when nothing moved more than ``settle_m`` [m] and no gamma changed by a tenth of the margin."""
    return (np.maximum(uav_move_m, fbs_move_m) < settle_m) & (np.asarray(gamma_change) < 0.1 * rate_margin)


def step_change(old_position: Array, old_gamma: Array, position: Array, gamma: Array) -> tuple[float, float]:
    """The largest UAV move [m] and the largest relative gamma change between two iterates (rows matched)."""
    if not len(position):
        return 0.0, 0.0
    move, change = layout_changes(old_position, old_gamma, position, gamma, len(position))
    return float(move[0]), float(change[0])


def layout_changes(old_position: Array, old_gamma: Array, position: Array, gamma: Array, m: int) -> tuple[Array, Array]:
    """:func:`step_change` of every layout of ``m`` rows: largest move [m] and relative gamma change, each (L,)."""
    move = model.row_norm(position - old_position).reshape(-1, m)
    with np.errstate(invalid="ignore", divide="ignore"):
        change = np.where(gamma > 0, np.abs(gamma - old_gamma) / gamma, np.abs(gamma - old_gamma))
    return np.max(move, axis=1), np.max(change.reshape(-1, m), axis=1)


class KeepBest:
    """DJRC+'s FBS-side stopping state (one per layout, and the runtime's FBS): the best feasible iterate
    and when the progress stalled.

    Parameters
    ----------
    options : DjrcPlusOptions
        Its ``patience`` and ``stall_rtol``.
    """

    def __init__(self, options: Any):
        self.patience, self.stall_rtol = options.patience, options.stall_rtol
        self.best: tuple[float, Any] | None = None  # (weighted radar SNR, the caller's snapshot)
        self.improved_at = 0
        self.most_satisfied = (-1, 0)

    def keep(self, iteration: int, value: float, snapshot: Any) -> None:
        """Remember ``snapshot`` of feasible iteration ``iteration`` if its :func:`weighted_snr` ``value`` is the
        best so far (``snapshot`` may be a function that makes it, called only if the iterate is kept)."""
        if self.best is None or value > self.best[0] * (1.0 + self.stall_rtol):
            self.improved_at = iteration
        if self.best is None or value > self.best[0]:
            self.best = (value, snapshot() if callable(snapshot) else snapshot)

    def stalled(self, iteration: int, n_satisfied: int) -> bool:
        """No better feasible iterate (by more than ``stall_rtol``) for ``patience`` iterations; without
        one, no more UAVs meeting R_min for three times as long."""
        if self.best is not None:
            return iteration - self.improved_at >= self.patience
        if n_satisfied > self.most_satisfied[0]:
            self.most_satisfied = (n_satisfied, iteration)
        return iteration - self.most_satisfied[1] >= 3 * self.patience


def weighted_snr(uavs: Any, params: Params) -> Any:
    """sum_m w_m eta_m of ``uavs`` (a :class:`~uavjrc.solvers.djrc_swarm.UavState`): a float, or (L,) for a batch."""
    snr = model.radar_snr(uavs.gamma, model.target_distance(uavs.position, uavs.target), uavs.rcs, params)
    return dot(uavs.weights(), snr)


__all__ = [
    "KeepBest",
    "djrc_blocked",
    "djrc_converged",
    "layout_changes",
    "out_of_iterations",
    "plus_settled",
    "step_change",
    "weighted_snr",
]
