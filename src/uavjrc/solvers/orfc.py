"""ORFC, Optimised Radar Fixed Communications: the radar-first baseline (docs/baselines.md, docs/reference.md §4).

Each UAV, at ``gamma_fixed``, sits at the first point of its path towards the FBS where its rate reaches
R_min, swept simultaneously (Jacobi) to a fixed point; the C3 repair yields towards the FBS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from ..core import model
from ..core.channel import ChannelModel, FixedProbabilityChannel
from ..core.numeric import Array
from ..core.params import Params
from . import register
from .common import Style
from .path import Layouts, PathBaseline, PathOptions, Placement
from .path_geometry import Ball, FbsPath

#: Aim this fraction above R_min, so the audit's own arithmetic never finds a moved UAV a rounding error short.
RATE_MARGIN = 1e-10
#: Bisection stops when every bracket is this narrow (path parameter, dimensionless).
S_TOL = 1e-13


class OrfcOptions(PathOptions):
    """ORFC options: those of :class:`~uavjrc.solvers.path.PathOptions` plus the Jacobi sweeps."""

    sweeps: int = Field(200, ge=1, description="most simultaneous placement sweeps per FBS position")
    sweep_tol: float = Field(1e-12, gt=0, description="sweeps stop when no path parameter changes by more")


@register
class ORFC(PathBaseline):
    """Optimised Radar Fixed Communications; built like every solver, with :class:`OrfcOptions`."""

    name = "orfc"
    Options = OrfcOptions
    label = "ORFC"
    style = Style("C2", "^")
    paper, optimum_seed = True, 1  # registry facts (uavjrc.solvers)
    options: OrfcOptions
    resource_advice = (
        "UAVs that cannot reach R_min all meet at their path end below the FBS and every C3 repair round lists "
        "their pairs; set separate=false (C3 is then reported, not repaired), lower rate_min_bps, spread the "
        "targets or use djrc"
    )
    remarks = (
        ("yielded_uavs", "move past R_min to keep d_g from another UAV"),
        ("unreachable_uavs", "cannot reach R_min even at the end of the path below the FBS"),
    )

    def place_layouts(self, rows: Layouts) -> list[Placement]:
        """Jacobi sweeps of the rate point from s = 0 to each layout's own fixed point (a settled layout leaves,
        so each gets the bits it gets alone; the interference only grows, and so does the required s)."""
        p, m = self.params, rows.m
        path = FbsPath.towards(rows.start, rows.fbs, p)
        unit = model.received_power(rows.gamma, 1.0, p)  # received power per unit channel gain [W]
        psi = math.expm1(p.rate_min_bps * (1.0 + RATE_MARGIN) / p.bandwidth_comm_hz * math.log(2.0))
        s, required = np.zeros(len(unit)), np.zeros(len(unit))
        unreachable, unseparated = np.zeros(len(unit), dtype=bool), np.zeros(len(unit), dtype=bool)
        converged = np.zeros(rows.count, dtype=bool)
        rates = RatePath.of(path, unit, p, self.channel)
        going = np.arange(rows.count)  # layouts still sweeping
        for _ in range(self.options.sweeps):  # sweeps of the whole swarm, not a loop over UAVs
            if len(going) < rows.count:
                idx = (going[:, None] * m + np.arange(m)).ravel()
                sub, sub_s = rates.take(idx), s[idx]
            else:  # all layouts still sweep (always so for one layout)
                idx, sub, sub_s = slice(None), rates, s
            received = sub.received(sub_s)
            # Each layout's total received power, a per-row sum of a C-contiguous (L, M) array (as 1-D sums).
            total = np.repeat(received.reshape(-1, m).sum(axis=1), m)
            required[idx], unreachable[idx] = sub.smallest(psi * (total - received + p.comm_noise_w))
            # max() keeps the yields of earlier sweeps monotone too; the repair yields towards the FBS.
            new_s, _, unseparated[idx] = self._separate(sub.path, np.maximum(required[idx], sub_s), True, len(going))
            step = np.max(np.abs(new_s - sub_s).reshape(-1, m), axis=1)
            s[idx] = new_s
            settled = step <= self.options.sweep_tol
            converged[going[settled]] = True
            going = going[~settled]
            if len(going) == 0:
                break
        yielded = s > required + self.options.sweep_tol
        return rows.placements(
            path,
            s,
            converged,
            unreachable_uavs=unreachable,
            moved_uavs=(s > 0) & ~yielded & ~unreachable,
            yielded_uavs=yielded,
            unseparated_uavs=unseparated,
        )

    def _notes(self, placement: Placement) -> str:
        unsettled = f"; the placement sweeps did not settle within sweeps = {self.options.sweeps} (raise sweeps)"
        return ("" if placement.converged else unsettled) + super()._notes(placement)


@dataclass(frozen=True)
class RatePath:
    """Paths towards the FBS with what stays fixed while the FBS does, for the rate point of each UAV.

    Attributes
    ----------
    path : FbsPath
    unit, at_start, at_end : ndarray (M,)
        Received power per unit channel gain, and at the path start and end [W].
    ball : Ball or None
        The paths' distance to the FBS (:meth:`FbsPath.ball`) for the closed form
        of the paper's channel, whose gain at 1 m is ``gain_at_1m`` (h = c / d^2);
        ``None`` (and nan) under any other channel (bisection only).
    params : Params
    channel : ChannelModel
    """

    path: FbsPath
    unit: Array
    at_start: Array
    at_end: Array
    ball: Ball | None
    gain_at_1m: float
    params: Params
    channel: ChannelModel

    @classmethod
    def of(cls, path: FbsPath, unit: Array, params: Params, channel: ChannelModel) -> RatePath:
        """The paths ``path`` of UAVs with received power per unit channel gain ``unit`` (M,) [W]."""
        m = len(unit)
        at_start = unit * channel.gain(path.points(np.zeros(m)) - path.fbs, params)
        at_end = unit * channel.gain(path.points(np.ones(m)) - path.fbs, params)
        closed = isinstance(channel, FixedProbabilityChannel)
        ball = path.ball(np.broadcast_to(path.fbs, path.start.shape)) if closed else None
        gain_at_1m = float(channel.gain(np.eye(1, 3), params)[0]) if closed else math.nan  # c [m^2 * 1/m^2]
        return cls(path, unit, at_start, at_end, ball, gain_at_1m, params, channel)

    def take(self, rows: NDArray[np.intp]) -> RatePath:
        """The paths ``rows`` only."""
        ball = None if self.ball is None else self.ball.take(rows)
        fixed = (self.gain_at_1m, self.params, self.channel)
        return RatePath(self.path.take(rows), self.unit[rows], self.at_start[rows], self.at_end[rows], ball, *fixed)

    def received(self, s: Array) -> Array:
        """Received power [W] at path parameters ``s``."""
        return self.unit * self.channel.gain(self.path.points(s) - self.path.fbs, self.params)

    def smallest(self, need: Array) -> tuple[Array, NDArray[np.bool_]]:
        """Smallest path parameter where each UAV's received power reaches ``need`` (M,) [W] (1 and unreachable
        where the path end misses it): the closed form or a bisection to :data:`S_TOL`, the power growing along s."""
        ok_start, ok_end = self.at_start >= need, self.at_end >= need
        rows = np.flatnonzero(~ok_start & ok_end)
        s = np.where(ok_start, 0.0, 1.0)
        if self.ball is not None and len(rows):
            # h = c / |q - L|^2: the path enters the ball of radius sqrt(unit c / need) around the FBS there;
            # S_TOL past it is the feasible side (as the bisection's); rows a rounding error short are bisected.
            entry = np.minimum(self._ball_entry(self.unit * self.gain_at_1m / need) + S_TOL, 1.0)
            ok = (self.received(entry) >= need)[rows]
            s[rows[ok]] = entry[rows[ok]]
            rows = rows[~ok]
            if len(rows) == 0:
                return s, ~ok_start & ~ok_end
        sub, sub_need = self.take(rows), need[rows]
        lo, hi = np.zeros(len(rows)), np.ones(len(rows))
        while len(rows) and float(np.max(hi - lo)) > S_TOL:  # bisection steps, all UAVs at once
            mid = 0.5 * (lo + hi)
            ok = sub.received(mid) >= sub_need
            hi = np.where(ok, mid, hi)
            lo = np.where(ok, lo, mid)
        s[rows] = hi
        return s, ~ok_start & ~ok_end

    def _ball_entry(self, radius_sq: Array) -> Array:
        """Path parameter where each path (its start outside, its end inside) enters the ball of
        squared radius ``radius_sq`` [m^2] around the FBS; the distance to the FBS falls monotonically."""
        assert self.ball is not None
        rise_in, _, level_in, _ = self.path.interval(self.ball, np.sqrt(radius_sq))
        entry = np.where(rise_in <= self.path.knee, rise_in, level_in)
        # nan (no entry) -> 1; the clip takes +-inf to the path ends as nan_to_num's +-1.8e308 would.
        return np.clip(np.where(np.isnan(entry), 1.0, entry), 0.0, 1.0)


__all__ = ["ORFC", "OrfcOptions", "RatePath"]
