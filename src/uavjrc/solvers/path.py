"""The path shared by the FROC and ORFC baselines, and their common driver.

Each UAV ``m`` starts at ``p0_m`` (above its target at d_g, or a higher layer
where targets crowd, see :func:`~uavjrc.solvers.common.start_positions`) and
may sit anywhere on the straight path towards the FBS ``L``, with its height
capped d_h below the FBS -- the continuous version of DJRC's action a2
(straight towards the FBS, height clipped so the UAV stays d_h below it)::

    q_m(s) = (xy0_m + s (xy_L - xy0_m),  min(z0_m + s (z_L - z0_m), z_L - d_h)),   s in [0, 1].

So the path is a rising straight segment up to the *knee* ``s = k_m`` where it
reaches the cap, then a level segment that ends at ``s = 1`` directly below
the FBS. The path parameter ``s`` is the share of the horizontal way to the
FBS covered. Why not stop at the cap: P2 puts the FBS at its lowest allowed
height, max_m H_m + d_h, so for the highest UAVs the cap *is* their start
height and a path truncated there would have no length; every UAV would stay
at its start.

Along the path the distance to the target grows and the distance to the FBS
shrinks monotonically (for a UAV that starts above its target), which makes
the FROC point (the sphere of radar range around the target) a closed form and
the ORFC point (a rate threshold) a bisection.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from .. import model
from ..channel import ChannelModel
from ..evaluation import Deployment
from ..params import Params
from ..result import FULL_HISTORY_MAX_UAVS, History, SolveResult, summarise_violations
from ..scenario import Scenario
from .common import FbsOptions, initial_fbs, start_positions
from .fbs import optimise_fbs

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FbsPath:
    """The straight, height-capped paths of all UAVs towards one FBS position.

    Attributes
    ----------
    start : ndarray (M, 3)
        Path starts p0 [m].
    fbs : ndarray (3,)
        FBS position L [m].
    cap : ndarray (M,)
        Height cap z_L - d_h [m], never below the start height (so a path
        never descends).
    knee : ndarray (M,)
        Path parameter where the rising segment reaches the cap, in [0, 1].
    """

    start: Array
    fbs: Array
    cap: Array
    knee: Array

    @classmethod
    def towards(cls, start: Array, fbs: Array, params: Params) -> FbsPath:
        """Paths from ``start`` (M, 3) towards ``fbs`` (3,), capped d_h below the FBS height."""
        fbs = np.asarray(fbs, dtype=float)
        z0 = start[:, 2]
        cap = np.maximum(fbs[2] - params.d_h_m, z0)
        rise = fbs[2] - z0
        with np.errstate(divide="ignore", invalid="ignore"):
            knee = np.where(rise > 0, np.clip((cap - z0) / rise, 0.0, 1.0), 1.0)
        return cls(start, fbs, cap, knee)

    @property
    def direction(self) -> Array:
        """d q / d s on the rising segment, (M, 3) [m]: the full offset to the FBS."""
        return self.fbs[None, :] - self.start

    def points(self, s: Array) -> Array:
        """Positions q_m(s_m) (M, 3) [m] for path parameters ``s`` (M,) in [0, 1]."""
        s = np.asarray(s, dtype=float)
        q = self.start + s[:, None] * self.direction
        q[:, 2] = np.minimum(q[:, 2], self.cap)
        return q

    def exit_sphere(self, centres: Array, radius: Array) -> Array:
        """Path parameter where each path leaves the sphere of ``radius`` (M,) [m] around ``centres`` (M, 3).

        Closed form: the larger root of ``|q(s) - c|^2 = r^2`` on the rising
        segment if it lies before the knee, otherwise on the level segment.
        Returns 0 where the start already lies outside the sphere and ``inf``
        where the (infinitely extended) path never leaves it; the caller
        clips to the path end ``s = 1``.
        """
        d = self.direction
        rising = _larger_root(self.start - centres, d, radius)
        knee_point = self.points(self.knee)
        level_dir = d.copy()
        level_dir[:, 2] = 0.0
        level = self.knee + _larger_root(knee_point - centres, level_dir, radius)
        s = np.where(rising <= self.knee, rising, level)
        outside = model.row_norm(self.start - centres) > radius
        return np.where(outside, 0.0, s)


def _larger_root(offset: Array, direction: Array, radius: Array) -> Array:
    """Larger root s of |offset + s direction|^2 = radius^2, per row.

    ``inf`` where the direction is zero (the point never moves) and the
    point is inside the sphere, ``nan`` where there is no real root.
    """
    a = np.einsum("ij,ij->i", direction, direction)
    b = 2.0 * np.einsum("ij,ij->i", offset, direction)
    c = np.einsum("ij,ij->i", offset, offset) - radius**2
    disc = b * b - 4.0 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(disc)
        # Numerically stable pair of roots: q = -(b + sign(b) sqrt(disc)) / 2.
        q = -0.5 * (b + np.copysign(sq, b))
        r1 = q / a
        r2 = c / q
        root = np.fmax(r1, r2)
    root = np.where(a > 0, root, np.where(c <= 0, np.inf, np.nan))
    return np.where(disc < 0, np.nan, root)


class PathOptions(FbsOptions):
    """Options shared by FROC and ORFC (defaults chosen here; the paper gives none)."""

    gamma_fixed: float = Field(0.5, ge=0, le=1, description="fixed power split factor of every UAV")
    max_iter: int = Field(100, ge=1, description="most alternations of UAV placement and FBS update (P2)")
    fbs_move_tol_m: float = Field(1.0, gt=0, description="stop when an FBS update moves it less than this [m]")
    history: Literal["auto", "full", "totals"] = Field(
        "auto", description="per-iteration record: full state, totals only, or auto (full up to 1000 UAVs)"
    )


@dataclass(frozen=True)
class Placement:
    """Outcome of one UAV placement step for a fixed FBS.

    ``s`` (M,) are the path parameters, ``positions`` (M, 3) [m] the UAV
    positions, ``converged`` whether the placement reached its own fixed
    point (always true for closed-form placements), ``info`` lists of UAV
    indices the solver reports (e.g. ``capped_uavs``).
    """

    s: Array
    positions: Array
    converged: bool
    info: dict[str, list[int]]


class PathBaseline:
    """Driver shared by FROC and ORFC: alternate UAV placement on the paths and P2.

    Subclasses set ``name`` and ``Options`` and implement :meth:`place`.
    The loop: start layout, FBS by eq. (15); then repeatedly place every UAV
    on its path to the current FBS and update the FBS by P2, until an update
    moves the FBS less than ``fbs_move_tol_m``; a last placement puts the
    UAVs exactly where the rule wants them for the final FBS.
    """

    name = "path"
    Options: type[PathOptions] = PathOptions

    def __init__(self, scenario: Scenario, options: PathOptions, channel: ChannelModel):
        self.scenario = scenario
        self.options = options
        self.channel = channel
        self.params = scenario.params
        m = scenario.n_targets
        mode = options.history
        self.history = History(mode=("full" if m <= FULL_HISTORY_MAX_UAVS else "totals") if mode == "auto" else mode)
        self.gamma = np.full(m, options.gamma_fixed)
        self.ground = np.column_stack([scenario.targets, np.zeros(m)])

    def place(self, start: Array, fbs: Array) -> Placement:  # pragma: no cover - abstract
        """Put every UAV on its path towards ``fbs``."""
        raise NotImplementedError

    def run(self) -> SolveResult:
        """Alternate placement and P2 to a fixed point, then audit the deployment."""
        started = time.perf_counter()
        p, opts = self.params, self.options
        start, unresolved = start_positions(self.scenario.targets, p)
        fbs = initial_fbs(self.scenario.targets, start[:, 2], p)
        self._record(start, fbs)
        fixed_point, iterations = False, 0
        placement = Placement(np.zeros(len(start)), start, True, {})
        while iterations < opts.max_iter:
            placement = self.place(start, fbs)
            new_fbs = self._update_fbs(fbs, placement.positions)
            iterations += 1
            moved = float(np.linalg.norm(new_fbs - fbs))
            fbs = new_fbs
            self._record(placement.positions, fbs)
            if moved < opts.fbs_move_tol_m and placement.converged:
                fixed_point = True
                break
        placement = self.place(start, fbs)  # UAVs exactly where the rule wants them for the final FBS
        dep = Deployment(self.scenario.targets, placement.positions, self.gamma, fbs, self.scenario.weights,
                         self.scenario.rcs)  # fmt: skip
        status, message = self._verdict(dep, fixed_point and placement.converged, iterations, unresolved, placement)
        info: dict[str, Any] = {**placement.info, "start_unresolved_uavs": unresolved, "path_s": placement.s.tolist()}
        return SolveResult.build(
            self.name,
            status,
            message,
            iterations,
            dep,
            p,
            history=self.history,
            elapsed_s=time.perf_counter() - started,
            options=opts.model_dump(),
            info=info,
            channel=self.channel,
        )

    # --- helpers ----------------------------------------------------------------------
    def _update_fbs(self, fbs: Array, uavs: Array) -> Array:
        o = self.options
        return optimise_fbs(
            fbs, uavs, self.gamma, self.params, self.channel, max_steps=o.fbs_steps, tol=o.fbs_tol, rule=o.step_rule()
        ).fbs

    def _record(self, uavs: Array, fbs: Array) -> None:
        p = self.params
        rate = model.rates(uavs, self.gamma, fbs, p, self.channel)
        snr = model.radar_snr(self.gamma, model.target_distance(uavs, self.ground), self.scenario.rcs, p)
        n_ok = int(np.count_nonzero(rate >= p.rate_min_bps))
        self.history.record(float(snr.sum()), float(rate.sum()), n_ok, uavs, self.gamma, fbs)

    def _verdict(
        self, dep: Deployment, fixed_point: bool, iterations: int, unresolved: list[int], placement: Placement
    ) -> tuple[str, str]:
        from ..evaluation import evaluate

        ev = evaluate(dep, self.params, self.channel)
        notes = self._notes(placement, unresolved)
        if not fixed_point:
            return "max_iter", (
                f"no fixed point after max_iter = {self.options.max_iter} placement/FBS alternations "
                f"(the FBS still moves at least fbs_move_tol_m = {self.options.fbs_move_tol_m:g} m); "
                "raise max_iter or fbs_move_tol_m" + notes
            )
        if ev.feasible:
            return "converged", f"fixed point after {iterations} placement/FBS alternations; all constraints hold" + notes
        return "infeasible", (
            f"fixed point after {iterations} placement/FBS alternations, but {summarise_violations(ev.violations)}"
            + notes
            + self._advice()
        )

    def _notes(self, placement: Placement, unresolved: list[int]) -> str:
        notes = ""
        if unresolved:
            notes += f"; targets too crowded to start apart (UAVs {names(unresolved)})"
        return notes

    def _advice(self) -> str:
        return "; change gamma_fixed, p_total_w or rate_min_bps, or spread the targets"


def names(indices: list[int], most: int = 10) -> str:
    """UAV indices as short text: ``'1, 4, 7'`` (``'and N more'`` past ``most``)."""
    shown = ", ".join(str(k) for k in indices[:most])
    return shown + (f" and {len(indices) - most} more" if len(indices) > most else "")


__all__ = ["FbsPath", "PathBaseline", "PathOptions", "Placement", "names"]
