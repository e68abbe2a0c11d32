"""The path shared by the FROC and ORFC baselines, and the C3 repair along it (docs/baselines.md).

Each UAV starts at ``p0_m`` (:func:`~uavjrc.solvers.common.start_positions`)
and may sit anywhere on the straight path towards the FBS ``L``, its height
capped d_h below the FBS (DJRC's action a2 walked continuously)::

    q_m(s) = (xy0_m + s (xy_L - xy0_m),  min(z0_m + s (z_L - z0_m), z_L - d_h)),   s in [0, 1].

A rising segment up to the *knee* ``s = k_m``, then a level one ending below
the FBS at ``s = 1``. Along it the distance to the target grows and the one
to the FBS shrinks monotonically.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core import model
from ..core.numeric import Array
from ..core.params import Params
from ..core.resources import DIRECT_PAIRS_MAX, all_pairs_fit, check_close_pair_memory
from ..core.system import close_pairs, separation_limit


@dataclass(frozen=True)
class FbsPath:
    """The straight, height-capped paths of UAVs towards the FBS; row m is one UAV (row-wise: a batch's rows
    may belong to several layouts).

    Attributes
    ----------
    start : ndarray (M, 3)
        Path starts p0 [m].
    fbs : ndarray (3,) or (M, 3)
        FBS position L [m], one for all rows or one per row.
    cap : ndarray (M,)
        Height cap z_L - d_h [m], never below the start height (a path never descends).
    knee : ndarray (M,)
        Path parameter where the rising segment reaches the cap, in [0, 1].
    segment_start, segment_direction : ndarray (2, M, 3)
        Start [m] and d q / d s [m] of each path's rising (row 0: the full
        offset to the FBS) and level segment (row 1: the same without its height).
    """

    start: Array
    fbs: Array
    cap: Array
    knee: Array
    segment_start: Array
    segment_direction: Array

    @classmethod
    def towards(cls, start: Array, fbs: Array, params: Params) -> FbsPath:
        """Paths from ``start`` (M, 3) towards ``fbs`` ((3,) or one per row (M, 3)), capped d_h below it."""
        fbs = np.asarray(fbs, dtype=float)
        z0 = start[:, 2]
        fbs_z = fbs[..., 2]
        cap = np.maximum(fbs_z - params.d_h_m, z0)
        rise = fbs_z - z0
        with np.errstate(divide="ignore", invalid="ignore"):
            knee = np.where(rise > 0, np.clip((cap - z0) / rise, 0.0, 1.0), 1.0)
        segment_direction = np.empty((2, *start.shape))
        direction = segment_direction[0]
        np.subtract(fbs, start, out=direction)
        segment_direction[1] = direction
        segment_direction[1, :, 2] = 0.0
        segment_start = np.stack([start, _capped(start + knee[:, None] * direction, cap)])
        return cls(start, fbs, cap, knee, segment_start, segment_direction)

    def take(self, rows: NDArray[np.intp]) -> FbsPath:
        """The paths of the UAVs ``rows`` only."""
        return FbsPath(
            self.start[rows],
            self.fbs[rows] if self.fbs.ndim == 2 else self.fbs,
            self.cap[rows],
            self.knee[rows],
            self.segment_start[:, rows],
            self.segment_direction[:, rows],
        )

    def points(self, s: Array) -> Array:
        """Positions q_m(s_m) (M, 3) [m] for path parameters ``s`` (M,) in [0, 1]."""
        s = np.asarray(s, dtype=float)
        return _capped(self.start + s[:, None] * self.segment_direction[0], self.cap)

    def exit_sphere(self, centres: Array, radius: Array) -> Array:
        """Path parameter where each path leaves the sphere of ``radius`` (M,) [m] around ``centres`` (M, 3) [m]:
        0 where the start is outside, ``inf`` where the extended path never leaves (the caller clips)."""
        _, rise_out, _, level_out = self.interval(self.ball(centres), radius)
        s = np.where(rise_out <= self.knee, rise_out, level_out)
        outside = model.row_norm(self.start - centres) > radius
        return np.where(outside, 0.0, s)

    def ball(self, centres: Array) -> Ball:
        """The coefficients of both segments' distance to ``centres`` (M, 3) [m], for :meth:`interval`."""
        return Ball.of(self.segment_start - centres, self.segment_direction)

    def interval(self, ball: Ball, radius: float | Array) -> tuple[Array, Array, Array, Array]:
        """``(rise_in, rise_out, level_in, level_out)``: where the rising and the level segment's lines enter and
        leave the ball of ``radius`` [m] (``ball`` of :meth:`ball`), unclipped, ``nan`` where a line misses it."""
        lo, hi = _quadratic_roots(ball.a, ball.b, ball.offset_sq, radius)  # rising and level segment at once
        return lo[0], hi[0], self.knee + lo[1], self.knee + hi[1]

    def back_off(self, s: Array, centres: Array, radius: float) -> Array:
        """Largest s' <= s (>= 0) where each path is outside the ball around ``centres``; s inside it."""
        rise_in, _, level_in, _ = self.interval(self.ball(centres), radius)
        # On the level segment the ball may also cover the knee; then the way out is on the rising one.
        entry = np.where((s > self.knee) & (level_in > self.knee), level_in, rise_in)
        return np.clip(np.where(np.isnan(entry), 0.0, entry), 0.0, s)

    def move_on(self, s: Array, centres: Array, radius: float) -> Array:
        """Smallest s' >= s (<= 1) where each path is outside the ball around ``centres``; s inside it."""
        _, rise_out, _, level_out = self.interval(self.ball(centres), radius)
        exit_ = np.where((s < self.knee) & (rise_out < self.knee), rise_out, level_out)
        return np.clip(np.where(np.isnan(exit_), 1.0, exit_), s, 1.0)


def _capped(q: Array, cap: Array) -> Array:
    """``q`` (M, 3) with its height clipped to ``cap`` (M,) [m], in place."""
    q[:, 2] = np.minimum(q[:, 2], cap)
    return q


@dataclass(frozen=True)
class Ball:
    """Coefficients of ``|offset + s direction|^2 = a s^2 + b s + offset_sq``, (2, M) each: the distance of
    each path's rising (row 0) and level (row 1) segment to fixed centres (:meth:`FbsPath.ball`)."""

    a: Array
    b: Array
    offset_sq: Array

    @classmethod
    def of(cls, offset: Array, direction: Array) -> Ball:
        """The coefficients of ``offset + s direction``, both (2, M, 3) [m], over the last axis."""
        return cls(
            np.einsum("...j,...j->...", direction, direction),
            2.0 * np.einsum("...j,...j->...", offset, direction),
            np.einsum("...j,...j->...", offset, offset),
        )

    def take(self, rows: NDArray[np.intp]) -> Ball:
        """The coefficients of the rows ``rows`` only."""
        return Ball(self.a[:, rows], self.b[:, rows], self.offset_sq[:, rows])


def _quadratic_roots(a: Array, b: Array, offset_sq: Array, radius: float | Array) -> tuple[Array, Array]:
    """Both roots (smaller, larger) of ``a s^2 + b s + offset_sq = radius^2``, elementwise; ``(-inf, inf)`` where
    ``a = 0`` and the point is inside, ``nan`` where there is no real root."""
    c = offset_sq - np.asarray(radius) ** 2
    disc = b * b - 4.0 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(disc)
        # Numerically stable pair: q = -(b + sign(b) sqrt(disc)) / 2, roots q / a and c / q.
        q = -0.5 * (b + np.copysign(sq, b))
        r1, r2 = q / a, c / q
        lo, hi = np.fmin(r1, r2), np.fmax(r1, r2)
    still = a <= 0
    if still.any():  # a path of no length (its start below the FBS)
        lo = np.where(still, np.where(c <= 0, -np.inf, np.nan), lo)
        hi = np.where(still, np.where(c <= 0, np.inf, np.nan), hi)
    miss = disc < 0
    if miss.any():
        lo, hi = np.where(miss, np.nan, lo), np.where(miss, np.nan, hi)
    return lo, hi


@dataclass(frozen=True)
class Separation:
    """Outcome of :func:`separate`: new path parameters, who yielded, and the rows (over the whole
    batch, increasing) of the pairs left too close."""

    s: Array
    yielded: NDArray[np.bool_]
    unresolved: list[int]


def separate(
    path: FbsPath,
    s: Array,
    d_g: float,
    *,
    forward: bool,
    method: str = "path",
    advice: str = "set separate=false",
    layouts: int = 1,
) -> Separation:
    """Restore C3 by letting UAVs yield along their own paths, at most 4 M + 10 rounds (docs/baselines.md).

    Parameters
    ----------
    path : FbsPath
    s : ndarray (L M,)
        Path parameters before the repair.
    d_g : float
        Separation [m].
    forward : bool
        Yield towards the FBS (ORFC: the rate keeps holding), else towards the start (FROC: the radar does).
    method, advice : str
        Who repairs and what to do instead, for the refusal of a round whose pairs would not fit in
        memory (:func:`uavjrc.core.resources.check_close_pair_memory`).
    layouts : int
        The rows are this many layouts of M UAVs each, one after the other: pairs are sought within
        a layout, and each layout's rounds end as they would alone.
    """
    s = np.array(s, dtype=float)
    m = len(s) // layouts
    yielded = np.zeros(len(s), dtype=bool)
    unresolved: list[NDArray[np.intp]] = []
    todo = np.arange(layouts)  # layouts whose rounds go on
    counted = not all_pairs_fit(m)  # count each round's pairs before listing them (only for large swarms)
    for _ in range(4 * m + 10):  # rounds of pairwise settling, each over all pairs at once
        q = path.points(s)
        low, high = _layout_pairs(q, m, todo, d_g, counted, method, advice)
        if len(low) == 0:
            break
        room = s < 1.0 if forward else s > 0.0
        mover = np.where(room[high], high, low)
        other = np.where(room[high], low, high)
        able = room[mover]
        # A layout ends when it has no pair left, or (unresolved) none of its pairs can yield.
        has_pair = np.bincount(low // m, minlength=layouts) > 0
        can_move = np.bincount(low[able] // m, minlength=layouts) > 0
        stuck = has_pair & ~can_move
        if stuck.any():
            in_stuck = stuck[low // m]
            unresolved += [low[in_stuck], high[in_stuck]]
        todo = np.flatnonzero(can_move)
        if len(todo) == 0:
            break
        mover, other = mover[able], other[able]
        sub = path.take(mover)
        if forward:
            np.maximum.at(s, mover, sub.move_on(s[mover], q[other], d_g))
        else:
            np.minimum.at(s, mover, sub.back_off(s[mover], q[other], d_g))
        yielded[mover] = True
    else:
        unresolved += _layout_pairs(path.points(s), m, todo, d_g, counted, method, advice)
    left = np.unique(np.concatenate(unresolved)) if unresolved else np.empty(0, dtype=np.intp)
    return Separation(s, yielded, left.tolist())


#: Most pairs the direct search of :func:`_layout_pairs` compares at once (~60 MB of offsets).
DIRECT_PAIRS_CHUNK = 2**20


def _layout_pairs(
    q: Array, m: int, layouts: NDArray[np.intp], d_g: float, counted: bool, method: str, advice: str
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Row pairs (i, j), i < j, closer than ``d_g`` [m] within each of ``layouts`` (blocks of ``m`` rows of ``q``),
    memory checked first with ``counted``: all pairs compared up to :data:`DIRECT_PAIRS_MAX` UAVs, else k-d trees."""
    if len(layouts) == 0:
        return np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp)
    if counted:
        for k in layouts:
            check_close_pair_memory(q[k * m : (k + 1) * m], d_g, method, advice)
    if m > DIRECT_PAIRS_MAX:
        pairs = np.concatenate([close_pairs(q[k * m : (k + 1) * m], d_g)[0] + k * m for k in layouts])
        return pairs[:, 0], pairs[:, 1]
    i, j = _upper_pairs(m)
    if len(i) == 0:  # one UAV per layout: no pairs
        return i, j
    if len(layouts) == 1 and layouts[0] == 0:  # one layout: its rows are the pairs' (the batch of one of solve)
        close = model.row_norm(q[i] - q[j]) < separation_limit(d_g)
        return i[close], j[close]
    step = max(1, DIRECT_PAIRS_CHUNK // len(i))
    found = [_direct_pairs(q, m, layouts[k : k + step], i, j, d_g) for k in range(0, len(layouts), step)]
    return np.concatenate([f[0] for f in found]), np.concatenate([f[1] for f in found])


def _direct_pairs(
    q: Array, m: int, layouts: NDArray[np.intp], i: NDArray[np.intp], j: NDArray[np.intp], d_g: float
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The close pairs among the pairs (``i``, ``j``) of every layout of ``layouts`` (rows of ``q``)."""
    base = (layouts * m)[:, None]
    rows_i, rows_j = (base + i).ravel(), (base + j).ravel()
    close = model.row_norm(q[rows_i] - q[rows_j]) < separation_limit(d_g)
    return rows_i[close], rows_j[close]


@functools.lru_cache(maxsize=64)
def _upper_pairs(m: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Every index pair (i < j) of ``m`` items, sorted by (i, j)."""
    return np.triu_indices(m, 1)


__all__ = ["DIRECT_PAIRS_CHUNK", "Ball", "FbsPath", "Separation", "separate"]
