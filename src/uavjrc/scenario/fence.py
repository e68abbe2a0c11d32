"""Geofence geometry in the local frame: the checks of a fence ring, point-in-ring and distance to it.

A fence is a closed ring of (x, y) vertices [m]; :func:`check_fence` refuses rings that no
UAV fits into or that cross themselves (docs/hardening.md).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError
from ..core.numeric import Array

#: Narrowest a geofence may be [m], as its mean width 2 A / P (area A, perimeter P; a long
#: strip of width w has 2 A / P ~ w). Below it the ring is a line (collinear vertices, even
#: ones that a parallel of latitude bends by millimetres in the local frame) and no UAV fits.
MIN_FENCE_WIDTH_M = 1.0
#: Most vertices a geofence may have: it bounds the self-intersection sweep's worst case (a ring
#: whose edges all overlap in x makes it compare every pair).
MAX_FENCE_VERTICES = 10_000
#: Distance [m] within which a vertex counts as touching another edge of its fence: far below any
#: real fence's detail, far above the local frame's rounding.
FENCE_TOUCH_M = 1e-2
#: Edges compared per block in the self-intersection test (bounds its memory to a few MB per array).
_PAIRS_PER_BLOCK = 1 << 18


def check_fence(lon_deg: Array, ring: Array) -> None:
    """The one check of a fence (an open ring): not across the antimeridian, enclosing area, simple.

    Parameters
    ----------
    lon_deg : ndarray (K,)
        The vertices' longitudes [deg].
    ring : ndarray (K, 2)
        The same vertices in local metres.

    Raises
    ------
    InputError
        Field ``geofence[k]`` (``k`` the first vertex of the offending edge) or ``geofence``.
    """
    jump = np.abs(np.diff(np.append(lon_deg, lon_deg[0])))
    across = np.flatnonzero(jump > 180.0)
    if across.size:
        k = int(across[0])
        raise InputError(
            f"the edge from vertex {k} crosses the antimeridian (180 degrees of longitude); uavjrc does not "
            "split areas there: choose an area on one side, or give the targets alone (the box then comes "
            "from --margin-m)",
            None,
            f"geofence[{k}]",
        )
    nxt = np.roll(ring, -1, axis=0)
    same = np.flatnonzero(np.all(ring == nxt, axis=1))
    if same.size:
        k = int(same[0])
        raise InputError(f"vertex {(k + 1) % len(ring)} repeats vertex {k}", None, f"geofence[{k}]")
    area = 0.5 * abs(float(np.sum(ring[:, 0] * nxt[:, 1] - nxt[:, 0] * ring[:, 1])))
    width = 2.0 * area / float(np.sum(np.hypot(*(nxt - ring).T)))
    if width < MIN_FENCE_WIDTH_M:
        raise InputError(
            f"encloses no area: it is {width:.3g} m wide on average (2 x area / perimeter), under "
            f"{MIN_FENCE_WIDTH_M:g} m; its vertices lie on a line",
            None,
            "geofence",
        )
    crossing = _first_crossing(ring)
    if crossing is not None:
        i, j = crossing
        raise InputError(
            f"crosses itself: the edge from vertex {i} meets the edge from vertex {j}; "
            "give the ring's vertices in order around the area",
            None,
            f"geofence[{i}]",
        )


def _orient(a: Array, b: Array, c: Array) -> Array:
    """Sign (-1, 0, 1) of the turn a -> b -> c; 0 when c is within :data:`FENCE_TOUCH_M` of the line a-b."""
    cross = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    length = np.hypot(b[..., 0] - a[..., 0], b[..., 1] - a[..., 1])  # |cross| / length: c's distance from a-b
    return np.where(np.abs(cross) <= FENCE_TOUCH_M * length, 0, np.sign(cross))


def _within_box(a: Array, b: Array, p: Array) -> Array:
    """Whether ``p`` lies in the bounding box of segment a-b (for a collinear p: on the segment)."""
    lo, hi = np.minimum(a, b) - FENCE_TOUCH_M, np.maximum(a, b) + FENCE_TOUCH_M
    return np.all((p >= lo) & (p <= hi), axis=-1)


def _first_crossing(ring: Array) -> tuple[int, int] | None:
    """The first pair of edges (i < j) of the ring that meet, other than neighbours at their shared vertex."""
    k = len(ring)
    start, end = ring, np.roll(ring, -1, axis=0)
    # neighbours i, i+1 share vertex i+1; they overlap only where the ring turns back on itself (a spike)
    after = np.roll(end, -1, axis=0)
    spike = (_orient(start, end, after) == 0) & (np.sum((end - start) * (after - end), axis=1) < 0)
    if spike.any():
        i = int(np.flatnonzero(spike)[0])
        return i, (i + 1) % k
    lo = np.minimum(start, end) - FENCE_TOUCH_M
    hi = np.maximum(start, end) + FENCE_TOUCH_M
    # Sweep along x: with the edges sorted by their lowest x, edge r's x-range overlaps exactly the
    # edges r+1 .. ends[r]-1 after it, so only those pairs (O(k) for a fence of any real shape) are listed.
    order = np.argsort(lo[:, 0], kind="stable")
    ends = np.searchsorted(lo[order, 0], hi[order, 0], side="right")
    counts = np.maximum(ends - np.arange(1, k + 1), 0)
    found: list[tuple[int, int]] = []
    for rows in _blocks(counts, _PAIRS_PER_BLOCK):
        n = counts[rows]
        r = np.repeat(rows, n)
        s = r + 1 + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        a, b = np.minimum(order[r], order[s]), np.maximum(order[r], order[s])
        keep = (b - a >= 2) & ~((a == 0) & (b == k - 1))  # not neighbours, which share a vertex
        keep &= (lo[a, 1] <= hi[b, 1]) & (lo[b, 1] <= hi[a, 1])
        a, b = a[keep], b[keep]
        p1, p2, q1, q2 = start[a], end[a], start[b], end[b]
        d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
        d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
        meet = ((d1 * d2 < 0) & (d3 * d4 < 0)) | (
            ((d1 == 0) & _within_box(q1, q2, p1))
            | ((d2 == 0) & _within_box(q1, q2, p2))
            | ((d3 == 0) & _within_box(p1, p2, q1))
            | ((d4 == 0) & _within_box(p1, p2, q2))
        )
        found += zip(a[meet].tolist(), b[meet].tolist(), strict=True)
    return min(found) if found else None


def _blocks(counts: NDArray[np.int_], most: int) -> list[NDArray[np.int_]]:
    """Split the rows 0..len(counts)-1 into consecutive runs of at most ``most`` pairs (a row alone may exceed it)."""
    bounds = np.searchsorted(np.cumsum(counts), np.arange(most, int(counts.sum()) + most, most), side="right")
    edges = np.unique(np.concatenate([[0], np.minimum(np.maximum(bounds, 1), len(counts)), [len(counts)]]))
    return [np.arange(lo, hi) for lo, hi in itertools.pairwise(edges) if hi > lo]


def distance_to_ring(points: Array, ring: Array) -> Array:
    """Distance [m] from each point (..., 2) to the nearest edge of the closed ``ring`` (K, 2), shape (...)."""
    p = np.asarray(points, dtype=float)[..., None, :]
    a, ab = ring, np.roll(ring, -1, axis=0) - ring
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    gap = a + t[..., None] * ab - p
    return np.min(np.hypot(gap[..., 0], gap[..., 1]), axis=-1)


def inside_ring(xy: Array, ring: Array) -> Array:
    """Which points (N, 2) lie inside the closed ``ring`` (K, 2) or within :data:`FENCE_TOUCH_M` of its edges."""
    from matplotlib.path import Path as PolygonPath

    inside = PolygonPath(ring).contains_points(xy)
    near = np.flatnonzero(~inside)  # outside, or on the boundary within the tolerance?
    rows = max(1, _PAIRS_PER_BLOCK // len(ring))
    for first in range(0, near.size, rows):
        chunk = near[first : first + rows]
        inside[chunk] = distance_to_ring(xy[chunk], ring) <= FENCE_TOUCH_M
    return inside


def _check_inside(xy: Array, fence: Array, source: str | None, labels: Sequence[str] | str) -> None:
    """Every target inside the fence (the solvers only know its bounding box); ``labels`` as for
    :meth:`GeoFrame.check_range`."""
    outside = np.flatnonzero(~inside_ring(xy, fence))
    if outside.size:
        k = int(outside[0])
        where = f"{labels}[{k}]" if isinstance(labels, str) else labels[k]
        raise InputError("lies outside the geofence (the Polygon that gives the area)", source, where)
