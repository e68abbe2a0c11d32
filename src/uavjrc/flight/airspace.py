"""The exact check of candidate paths against the paths already planned (vectorised over candidates).

:class:`Airspace` holds what is planned; a candidate is clear when no other
path comes within the separation of it (closest approach of constant-velocity
legs, in closed form). The proof of a finished mission stays
:func:`~uavjrc.flight.separation.check_separation`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..core.numeric import Array
from .separation import SEPARATION_RTOL, _velocities, stack_paths


class Airspace:
    """Paths already planned, stacked for the vectorised check of one candidate against all."""

    def __init__(self, n: int, sep: float) -> None:
        self.paths: list[Array | None] = [None] * n
        self.sep = sep
        self._stack: tuple[Array, Array, Array, Array] | None = None

    def set(self, i: int, path: Array | None) -> None:
        self.paths[i] = path
        self._stack = None

    def _stacked(self) -> tuple[Array, Array, Array, Array]:
        if self._stack is None:
            idx = np.array([i for i, p in enumerate(self.paths) if p is not None], dtype=int)
            if idx.size:
                t, p = stack_paths([self.paths[i] for i in idx])
                self._stack = (idx, t, p, _velocities(t, p))
            else:
                self._stack = (idx, np.empty((0, 1)), np.empty((0, 1, 3)), np.empty((0, 1, 3)))
        return self._stack

    def first_clear(self, i: int, count: int, build: Callable[[int], Array]) -> int | None:
        """The first of ``count`` candidate paths (``build(k)`` makes the k-th) of vehicle ``i`` that keeps the
        separation from every other path, or ``None``.

        Candidates go to the vectorised check in chunks of growing size (1, 8, 32, ...):
        the first usually passes, and a long search costs few numpy calls.
        """
        done, size = 0, 1
        while done < count:
            chunk = [build(k) for k in range(done, min(done + size, count))]
            hits = np.flatnonzero(self._clear_all(i, chunk))
            if hits.size:
                return done + int(hits[0])
            done += len(chunk)
            size = 8 if size == 1 else min(4 * size, 128)
        return None

    def conflict_point(self, i: int, path: Array, above_m: float) -> Array | None:
        """Where on ``path`` (vehicle ``i``) it comes closest to a vehicle it conflicts with, higher than
        ``above_m`` (conflicts at the pad are a matter of timing, not of a detour); ``None`` if nowhere."""
        pairs = self._pair_distances(i, [path])
        if pairs is None:
            return None
        _, dist, when = pairs
        points = np.column_stack([np.interp(when, path[:, 0], path[:, c]) for c in (1, 2, 3)]) if dist.size else None
        bad = np.flatnonzero(dist < self.sep * (1.0 - SEPARATION_RTOL))
        bad = bad[points[bad, 2] > above_m] if bad.size else bad
        if bad.size == 0:
            return None
        return points[bad[np.argmin(dist[bad])]]

    def _clear_all(self, i: int, candidates: Sequence[Array]) -> Array:
        ok = np.ones(len(candidates), dtype=bool)
        pairs = self._pair_distances(i, candidates)
        if pairs is not None:
            cand, dist, _ = pairs
            ok[cand[dist < self.sep * (1.0 - SEPARATION_RTOL)]] = False
        return ok

    def _pair_distances(self, i: int, candidates: Sequence[Array]) -> tuple[Array, Array, Array] | None:
        """Least distance (and when) of each candidate to each other path that can come within the separation.

        Broad phase first: every other path is cut to the candidates' time span,
        and a pair whose bounding boxes stay the separation apart cannot conflict.
        Returns (candidate index, distance, time) per remaining pair.
        """
        idx, t, p, v = self._stacked()
        keep = idx != i
        if not candidates or not keep.any():
            return None
        tc, pc = stack_paths(candidates)
        t, p, v = _window(t[keep], p[keep], v[keep], float(tc[:, 0].min()), float(tc[:, -1].max()))
        lo_o, hi_o = p.min(axis=1), p.max(axis=1)
        lo_c, hi_c = pc.min(axis=1), pc.max(axis=1)
        gap = np.maximum(0.0, np.maximum(lo_o[None] - hi_c[:, None], lo_c[:, None] - hi_o[None]))
        near = np.einsum("cnk,cnk->cn", gap, gap) < self.sep**2
        overlap = (t[None, :, 0] <= tc[:, None, -1]) & (tc[:, None, 0] <= t[None, :, -1])
        cand, other = np.nonzero(near & overlap)
        dist, when = leg_pair_minima(tc[cand], pc[cand], t[other], p[other], self.sep)
        found = np.isfinite(dist)
        return cand[found], dist[found], when[found]


def leg_pair_minima(ta: Array, pa: Array, tb: Array, pb: Array, sep: float) -> tuple[Array, Array]:
    """Least distance [m] and its time [s] of each pair of paths a[i], b[i], exact wherever it is below ``sep``.

    Only the pairs of legs flown at overlapping times whose bounding boxes lie closer than
    ``sep`` are solved (the closest approach of two constant-velocity legs, in closed form):
    two vehicles closer than ``sep`` at an instant are on such legs then. A pair with no such
    legs gets ``inf``. The proof of a finished mission is :func:`check_separation`, which
    solves every interval of every pair.
    """
    # legs flown at overlapping times first (cheap), then the boxes of just those
    q, i, j = np.nonzero((tb[:, None, :-1] <= ta[:, 1:, None]) & (ta[:, :-1, None] <= tb[:, None, 1:]))
    a0, a1, b0, b1 = pa[q, i], pa[q, i + 1], pb[q, j], pb[q, j + 1]
    gap = np.maximum(0.0, np.maximum(np.minimum(b0, b1) - np.maximum(a0, a1), np.minimum(a0, a1) - np.maximum(b0, b1)))
    close = np.einsum("ij,ij->i", gap, gap) < sep**2
    q, i, j = q[close], i[close], j[close]
    dist, when = np.full(len(ta), np.inf), np.full(len(ta), np.nan)
    if q.size == 0:
        return dist, when
    t0, t1 = np.maximum(ta[q, i], tb[q, j]), np.minimum(ta[q, i + 1], tb[q, j + 1])
    (xa, va), (xb, vb) = _on_leg(ta, pa, q, i, t0), _on_leg(tb, pb, q, j, t0)
    r0, dv = xa - xb, va - vb
    dv2 = np.einsum("ij,ij->i", dv, dv)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(dv2 > 0, -np.einsum("ij,ij->i", r0, dv) / dv2, 0.0)
    s = np.clip(s, 0.0, np.maximum(t1 - t0, 0.0))
    closest = r0 + dv * s[:, None]
    d2 = np.einsum("ij,ij->i", closest, closest)
    order = np.lexsort((d2, q))  # by pair, nearest first
    first = order[np.r_[True, q[order][1:] != q[order][:-1]]]
    dist[q[first]], when[q[first]] = np.sqrt(d2[first]), t0[first] + s[first]
    return dist, when


def _on_leg(t: Array, p: Array, q: Array, leg: Array, at: Array) -> tuple[Array, Array]:
    """Position at time ``at`` [s] and velocity [m/s] of path ``q`` on its leg ``leg`` (vectorised over rows)."""
    dt = t[q, leg + 1] - t[q, leg]
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(dt[:, None] > 0, (p[q, leg + 1] - p[q, leg]) / dt[:, None], 0.0)
    return p[q, leg] + v * (at - t[q, leg])[:, None], v


def _window(t: Array, p: Array, v: Array, t0: float, t1: float) -> tuple[Array, Array, Array]:
    """Stacked paths cut to the waypoints that bracket [t0, t1] (the last one repeated where a path is shorter)."""
    k = t.shape[1]
    first = np.clip((t <= t0).sum(axis=1) - 1, 0, k - 1)
    last = np.maximum(np.minimum((t < t1).sum(axis=1), k - 1), first)
    width = int((last - first).max()) + 1
    cols = np.minimum(first[:, None] + np.arange(width), last[:, None])
    rows = np.arange(len(t))[:, None]
    v = np.where((cols < last[:, None])[..., None], v[rows, cols], 0.0)
    return t[rows, cols], p[rows, cols], v


__all__ = [
    "Airspace",
    "leg_pair_minima",
]
