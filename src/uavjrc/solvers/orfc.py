"""ORFC, Optimised Radar Fixed Communications: the radar-first baseline (docs/reference.md §4).

Every UAV keeps the fixed power split ``gamma_fixed`` and sits on its path
towards the FBS (see :mod:`uavjrc.solvers.path`) at the point closest to its
target -- the smallest path parameter -- where its rate reaches R_min. For a
fixed interference the rate grows monotonically along the path, so that
point is found by bisection, for all UAVs at once.

Interference couples the UAVs: moving one closer to the FBS raises the
interference of all others. The placement is therefore iterated
simultaneously (Jacobi) to a fixed point. Starting from s = 0 every sweep
can only raise the interference, so the required s only grows and the
sweeps converge monotonically. Placement and the FBS update (P2) alternate
until the FBS moves less than ``fbs_move_tol_m``; the last placement puts
every moved UAV exactly on R_min for the final FBS (on the feasible side of
the bisection bracket, to about 1e-12 in s).

A UAV that cannot reach R_min even at the end of its path (below the FBS)
stays at the path end and is listed in ``result.info["unreachable_uavs"]``.
With ``separate=True`` (the default) a UAV whose R_min point lies closer
than d_g to a UAV of lower index moves on along its path until it is d_g
away (``info["yielded_uavs"]``; its rate then exceeds R_min). UAVs placed on
R_min exactly are ``info["moved_uavs"]``.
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
from .common import Style, names
from .path import Layouts, PathBaseline, PathOptions, Placement
from .path_geometry import Ball, FbsPath, separate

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
    # The memory estimate is the iterative solvers' (O(M) state and the history): where the sweeps' UAVs
    # crowd is known only as they run, so every C3 repair round counts its pairs before listing them and
    # refuses beyond the limit (see :func:`~uavjrc.solvers.path_geometry.separate`).

    def place_layouts(self, rows: Layouts) -> list[Placement]:
        """Jacobi sweeps of the rate bisection from s = 0 to their fixed point, each layout to its own.

        A layout's sweeps stop when its own path parameters settle; the
        others sweep on without it (its rows are left out), so each layout
        gets the sweeps, and the bits, it would get alone.
        """
        p, m = self.params, rows.m
        path = FbsPath.towards(rows.start, rows.fbs, p)
        unit = model.received_power(rows.gamma, 1.0, p)  # received power per unit channel gain [W]
        psi = math.expm1(p.rate_min_bps * (1.0 + RATE_MARGIN) / p.bandwidth_comm_hz * math.log(2.0))
        s, required = np.zeros(len(unit)), np.zeros(len(unit))
        unreachable = np.zeros(len(unit), dtype=bool)
        converged = np.zeros(rows.count, dtype=bool)
        unseparated: list[list[int]] = [[] for _ in range(rows.count)]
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
            need = psi * (total - received + p.comm_noise_w)
            required[idx], unreachable[idx] = sub.smallest(need)
            # The required s only grows from sweep to sweep; max() keeps yields of earlier sweeps monotone too.
            new_s = np.maximum(required[idx], sub_s)
            if self.options.separate:
                # Yield towards the FBS: the rate keeps holding, only the radar suffers.
                sep = separate(
                    sub.path,
                    new_s,
                    p.d_g_m,
                    forward=True,
                    method=self.name,
                    advice=self.resource_advice,
                    layouts=len(going),
                )
                new_s = sep.s
                for k, left in zip(going, Layouts.group_rows(sep.unresolved, len(going), m), strict=True):
                    unseparated[k] = left
            step = np.max(np.abs(new_s - sub_s).reshape(-1, m), axis=1)
            s[idx] = new_s
            settled = step <= self.options.sweep_tol
            converged[going[settled]] = True
            going = going[~settled]
            if len(going) == 0:
                break
        yielded = s > required + self.options.sweep_tol
        moved = (s > 0) & ~yielded & ~unreachable
        return [
            Placement(
                s_k,
                q_k,
                bool(ok),
                {"unreachable_uavs": u, "moved_uavs": mv, "yielded_uavs": y, "unseparated_uavs": left},
            )
            for s_k, q_k, ok, u, mv, y, left in zip(
                rows.split(s),
                rows.split(path.points(s)),
                converged,
                rows.indices(unreachable),
                rows.indices(moved),
                rows.indices(yielded),
                unseparated,
                strict=True,
            )
        ]

    def _notes(self, placement: Placement, unresolved: list[int]) -> str:
        notes = super()._notes(placement, unresolved)
        if not placement.converged:
            notes += f"; the placement sweeps did not settle within sweeps = {self.options.sweeps} (raise sweeps)"
        if placement.info["yielded_uavs"]:
            notes += f"; UAVs {names(placement.info['yielded_uavs'])} move past R_min to keep d_g from another UAV"
        bad = placement.info["unreachable_uavs"]
        if bad:
            notes += f"; UAVs {names(bad)} cannot reach R_min even at the end of the path below the FBS"
        return notes


def smallest_rate_point(
    path: FbsPath, unit: Array, need: Array, params: Params, channel: ChannelModel
) -> tuple[Array, NDArray[np.bool_]]:
    """Smallest path parameter where each UAV's received power reaches ``need`` [W].

    Vectorised bisection on s in [0, 1] (the received power grows along the
    path); returns the upper, feasible end of each bracket. UAVs that meet
    ``need`` at the start get 0; those that miss it at the path end get 1 and
    are flagged unreachable. (:class:`RatePath` keeps what does not change
    from sweep to sweep.)

    Parameters
    ----------
    path : FbsPath
        The paths, towards ``path.fbs``.
    unit : ndarray (M,)
        Received power per unit channel gain p^c g^T g_h^R [W].
    need : ndarray (M,)
        Received power each UAV needs for R_min at its interference [W].
    params : Params
    channel : ChannelModel

    Returns
    -------
    s : ndarray (M,)
        Path parameters.
    unreachable : ndarray of bool (M,)
    """
    return RatePath.of(path, unit, params, channel).smallest(need)


@dataclass(frozen=True)
class RatePath:
    """The paths of :func:`smallest_rate_point` with what stays fixed while the FBS does.

    Attributes
    ----------
    path : FbsPath
    unit : ndarray (M,)
        Received power per unit channel gain [W].
    at_start, at_end : ndarray (M,)
        Received power at the path start and end [W].
    ball : Ball or None
        The paths' distance to the FBS (:meth:`FbsPath.ball`), for the closed
        form of the paper's channel; ``None`` under any other channel (bisection only).
    gain_at_1m : float
        The paper's channel gain at 1 m, c in h = c / d^2 (nan under any other channel).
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
        return RatePath(
            self.path.take(rows),
            self.unit[rows],
            self.at_start[rows],
            self.at_end[rows],
            ball,
            self.gain_at_1m,
            self.params,
            self.channel,
        )

    def received(self, s: Array) -> Array:
        """Received power [W] at path parameters ``s``."""
        return self.unit * self.channel.gain(self.path.points(s) - self.path.fbs, self.params)

    def smallest(self, need: Array) -> tuple[Array, NDArray[np.bool_]]:
        """:func:`smallest_rate_point` for ``need`` (M,) [W]."""
        ok_start, ok_end = self.at_start >= need, self.at_end >= need
        rows = np.flatnonzero(~ok_start & ok_end)
        s = np.where(ok_start, 0.0, 1.0)
        if self.ball is not None and len(rows):
            # h = c / |q - L|^2: the rate point is where the path enters the ball of radius
            # sqrt(unit c / need) around the FBS (closed form); rows a rounding error short are bisected.
            # Computed for every row (row-wise, so the same bits) and kept where it applies.
            # S_TOL past the root: the feasible side, as the bisection's upper bracket end would be.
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


__all__ = ["ORFC", "OrfcOptions", "RatePath", "smallest_rate_point"]
