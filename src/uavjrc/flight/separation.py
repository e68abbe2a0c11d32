"""The continuous closest-approach check of piecewise constant-velocity paths.

Each path is a list of waypoints ``[t_s, x_m, y_m, z_m]`` flown at constant
velocity between consecutive points; the vehicle is airborne from its first
waypoint to its last and absent (on the ground) otherwise. For every pair, the
breakpoints of both paths are merged over the time both are airborne; on each
common interval both move at constant velocity, so their squared distance is
a quadratic in time whose minimum over the interval is found in closed form.
The result is exact (up to rounding), not sampled. Everything is vectorised
with numpy over pairs and intervals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..core.numeric import Array

#: Relative rounding allowed below the separation: a pair exactly ``separation_m`` apart passes.
SEPARATION_RTOL = 1e-9
#: Pairs evaluated per numpy block: bounds the (pairs x intervals x legs) temporaries.
_BLOCK_PAIRS = 4096


@dataclass(frozen=True)
class Conflict:
    """Two vehicles closer than the separation: indices, least distance [m] and when [s]."""

    first: int
    second: int
    distance_m: float
    time_s: float


@dataclass(frozen=True)
class SeparationReport:
    """Outcome of :func:`check_separation`.

    Attributes
    ----------
    min_distance_m : float
        Least distance between any two vehicles while both are airborne [m]
        (``inf`` when no two are ever airborne together).
    pair : (int, int) or None
        The vehicles (indices) where it occurs, and ``time_s`` when.
    separation_m : float
        The limit checked against [m].
    conflicts : list of Conflict
        Every pair whose least distance is below the limit (less a relative
        rounding of :data:`SEPARATION_RTOL`), closest first.
    n_pairs : int
        Pairs checked.
    """

    min_distance_m: float
    pair: tuple[int, int] | None
    time_s: float | None
    separation_m: float
    conflicts: list[Conflict] = field(default_factory=list)
    n_pairs: int = 0

    @property
    def ok(self) -> bool:
        """True when no pair comes closer than the separation."""
        return not self.conflicts


def stack_paths(paths: Sequence[ArrayLike]) -> tuple[Array, Array]:
    """Waypoint lists as padded arrays: times (N, K) and positions (N, K, 3).

    Shorter paths repeat their last waypoint, which adds zero-length legs that
    the check ignores.
    """
    arrays = [np.asarray(p, dtype=float).reshape(-1, 4) for p in paths]
    k = max(len(a) for a in arrays)
    out = np.empty((len(arrays), k, 4))
    for i, a in enumerate(arrays):  # one copy per path; the check itself is vectorised
        out[i, : len(a)] = a
        out[i, len(a) :] = a[-1]
    return out[:, :, 0].copy(), out[:, :, 1:].copy()


def _velocities(t: Array, p: Array) -> Array:
    """Velocity of each leg (N, K, 3), zero for zero-length legs and after the last waypoint [m/s]."""
    dt = np.diff(t, axis=1)
    dp = np.diff(p, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(dt[..., None] > 0, dp / dt[..., None], 0.0)
    return np.concatenate([v, np.zeros_like(p[:, :1])], axis=1)


def pair_minima(ta: Array, pa: Array, va: Array, tb: Array, pb: Array, vb: Array) -> tuple[Array, Array]:
    """Least distance [m] and its time [s] for each pair of paths a[i], b[i] (``inf`` without overlap).

    ``t*`` (P, K) times, ``p*`` (P, K, 3) positions, ``v*`` (P, K, 3) leg velocities,
    as :func:`stack_paths` and :func:`_velocities` make them (both sides padded to one K).
    """
    n, k = ta.shape
    lo = np.maximum(ta[:, 0], tb[:, 0])
    hi = np.minimum(ta[:, -1], tb[:, -1])
    times = np.concatenate([ta, tb], axis=1)
    order = np.argsort(times, axis=1, kind="stable")
    cuts = np.take_along_axis(times, order, axis=1)
    # the leg of each side that holds interval m: its waypoints among the first m + 1 cuts, less one
    from_a = order < k
    leg_a = np.minimum(np.cumsum(from_a, axis=1)[:, :-1] - 1, k - 1)
    leg_b = np.minimum(np.cumsum(~from_a, axis=1)[:, :-1] - 1, k - 1)
    start = np.clip(cuts[:, :-1], lo[:, None], hi[:, None])
    end = np.clip(cuts[:, 1:], lo[:, None], hi[:, None])
    # intervals that miss the common time keep their legs only outside it: leave them out
    inside = (cuts[:, 1:] >= lo[:, None]) & (cuts[:, :-1] <= hi[:, None]) & (hi >= lo)[:, None]
    leg_a, leg_b = np.maximum(leg_a, 0), np.maximum(leg_b, 0)
    rows = np.arange(n)[:, None]
    xa = pa[rows, leg_a] + va[rows, leg_a] * (start - ta[rows, leg_a])[..., None]
    xb = pb[rows, leg_b] + vb[rows, leg_b] * (start - tb[rows, leg_b])[..., None]
    r0, dv = xa - xb, va[rows, leg_a] - vb[rows, leg_b]
    dv2 = np.einsum("pij,pij->pi", dv, dv)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(dv2 > 0, -np.einsum("pij,pij->pi", r0, dv) / dv2, 0.0)
    s = np.clip(s, 0.0, end - start)
    closest = r0 + dv * s[..., None]
    d2 = np.where(inside, np.einsum("pij,pij->pi", closest, closest), np.inf)
    best = np.argmin(d2, axis=1)
    r = np.arange(n)
    found = np.isfinite(d2[r, best])
    return np.sqrt(d2[r, best]), np.where(found, start[r, best] + s[r, best], np.nan)


def check_separation(
    paths: Sequence[ArrayLike] | object,
    separation_m: float | None = None,
    pairs: ArrayLike | None = None,
) -> SeparationReport:
    """Continuous closest-approach check of every pair of airborne vehicles.

    Parameters
    ----------
    paths : sequence of (K_i, 4) arrays, or a Mission
        Waypoints ``[t_s, x_m, y_m, z_m]`` of each vehicle, times increasing; a
        :class:`~uavjrc.flight.Mission` checks its vehicles' waypoints.
    separation_m : float, optional
        Least allowed distance [m]; a Mission's own (the larger of its
        vehicle and FBS ``separation_m``) by default.
    pairs : (P, 2) int array, optional
        The pairs to check (default: all).

    Returns
    -------
    SeparationReport
        Least distance over the whole mission, where and when, and every conflict.
    """
    if hasattr(paths, "vehicles"):
        mission = paths
        if separation_m is None:
            separation_m = max(mission.vehicle.separation_m, mission.fbs_vehicle.separation_m)
        paths = [v.waypoints for v in mission.vehicles]
    if separation_m is None:
        raise ValueError("separation_m is needed for a list of paths")
    t, p = stack_paths(paths)
    v = _velocities(t, p)
    n = len(t)
    if pairs is None:
        i, j = np.triu_indices(n, k=1)
    else:
        ij = np.asarray(pairs, dtype=int).reshape(-1, 2)
        i, j = ij[:, 0], ij[:, 1]
    dist = np.empty(len(i))
    when = np.empty(len(i))
    for s in range(0, len(i), _BLOCK_PAIRS):
        a, b = i[s : s + _BLOCK_PAIRS], j[s : s + _BLOCK_PAIRS]
        dist[s : s + _BLOCK_PAIRS], when[s : s + _BLOCK_PAIRS] = pair_minima(t[a], p[a], v[a], t[b], p[b], v[b])
    bad = np.flatnonzero(dist < separation_m * (1.0 - SEPARATION_RTOL))
    bad = bad[np.argsort(dist[bad])]
    conflicts = [Conflict(int(i[c]), int(j[c]), float(dist[c]), float(when[c])) for c in bad]
    if len(dist) == 0 or not np.isfinite(dist).any():
        return SeparationReport(float("inf"), None, None, float(separation_m), conflicts, len(dist))
    c = int(np.argmin(dist))
    return SeparationReport(
        float(dist[c]), (int(i[c]), int(j[c])), float(when[c]), float(separation_m), conflicts, len(dist)
    )


__all__ = ["SEPARATION_RTOL", "Conflict", "SeparationReport", "check_separation", "pair_minima", "stack_paths"]
