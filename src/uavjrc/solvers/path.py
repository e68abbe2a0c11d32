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

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from ..core import model
from ..core.channel import ChannelModel
from ..core.evaluation import Deployment, Evaluation
from ..core.numeric import Array
from ..core.params import Params
from ..core.resources import DIRECT_PAIRS_MAX, all_pairs_fit, check_close_pair_memory
from ..core.system import close_pairs, separation_limit
from ..scenario.result import SolveResult, summarise_violations
from ..scenario.scenario import Scenario
from .common import FbsOptions, Iterate, IterativeSolver, initial_fbs, start_positions
from .fbs import optimise_fbs, optimise_fbs_batch
from .fbs_objectives import FbsView, batch_capable


@dataclass(frozen=True)
class FbsPath:
    """The straight, height-capped paths of UAVs towards the FBS; row m is one UAV.

    The rows may belong to several layouts (a batch): each row then has its
    own FBS. Everything here is row-wise, so a row gets the same bits
    whatever else is in the batch.

    Attributes
    ----------
    start : ndarray (M, 3)
        Path starts p0 [m].
    fbs : ndarray (3,) or (M, 3)
        FBS position L [m], one for all rows or one per row.
    cap : ndarray (M,)
        Height cap z_L - d_h [m], never below the start height (so a path
        never descends).
    knee : ndarray (M,)
        Path parameter where the rising segment reaches the cap, in [0, 1].
    segment_start : ndarray (2, M, 3)
        Where each path's rising and level segment starts [m]: the path
        start and the knee point q(knee).
    segment_direction : ndarray (2, M, 3)
        d q / d s on the rising segment (the full offset to the FBS) and on
        the level one (the same without its height) [m].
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
        fbs = self.fbs[rows] if self.fbs.ndim == 2 else self.fbs
        return FbsPath(
            self.start[rows],
            fbs,
            self.cap[rows],
            self.knee[rows],
            self.segment_start[:, rows],
            self.segment_direction[:, rows],
        )

    @property
    def direction(self) -> Array:
        """d q / d s on the rising segment, (M, 3) [m]: the full offset to the FBS."""
        return self.segment_direction[0]

    def points(self, s: Array) -> Array:
        """Positions q_m(s_m) (M, 3) [m] for path parameters ``s`` (M,) in [0, 1]."""
        s = np.asarray(s, dtype=float)
        return _capped(self.start + s[:, None] * self.direction, self.cap)

    def exit_sphere(self, centres: Array, radius: Array) -> Array:
        """Path parameter where each path leaves the sphere of ``radius`` (M,) [m] around ``centres`` (M, 3).

        Closed form: the larger root of ``|q(s) - c|^2 = r^2`` on the rising
        segment if it lies before the knee, otherwise on the level segment.
        Returns 0 where the start already lies outside the sphere and ``inf``
        where the (infinitely extended) path never leaves it; the caller
        clips to the path end ``s = 1``.
        """
        _, rise_out, _, level_out = self.ball_interval(centres, radius)
        s = np.where(rise_out <= self.knee, rise_out, level_out)
        outside = model.row_norm(self.start - centres) > radius
        return np.where(outside, 0.0, s)

    def ball_interval(self, centres: Array, radius: float | Array) -> tuple[Array, Array, Array, Array]:
        """Where each path runs inside the ball of ``radius`` [m] around ``centres`` (M, 3).

        Returns the entry and exit parameters of the rising segment's line and
        of the level segment's line (``nan`` where a line misses the ball),
        not clipped to the segments: ``(rise_in, rise_out, level_in, level_out)``.
        """
        return self.interval(self.ball(centres), radius)

    def ball(self, centres: Array) -> Ball:
        """The coefficients of both segments' distance to ``centres`` (M, 3) [m], for :meth:`interval`."""
        return Ball(*_coefficients(self.segment_start - centres, self.segment_direction))

    def interval(self, ball: Ball, radius: float | Array) -> tuple[Array, Array, Array, Array]:
        """:meth:`ball_interval` from the coefficients ``ball`` of :meth:`ball` (reused while the centres stay)."""
        lo, hi = _quadratic_roots(ball.a, ball.b, ball.offset_sq, radius)  # rising and level segment at once
        return lo[0], hi[0], self.knee + lo[1], self.knee + hi[1]

    def back_off(self, s: Array, centres: Array, radius: float) -> Array:
        """Largest s' <= s (>= 0) where each path is outside the ball around ``centres``; s inside it."""
        rise_in, _, level_in, _ = self.ball_interval(centres, radius)
        # On the level segment the ball may also cover the knee; then the way out is on the rising one.
        entry = np.where((s > self.knee) & (level_in > self.knee), level_in, rise_in)
        return np.clip(np.where(np.isnan(entry), 0.0, entry), 0.0, s)

    def move_on(self, s: Array, centres: Array, radius: float) -> Array:
        """Smallest s' >= s (<= 1) where each path is outside the ball around ``centres``; s inside it."""
        _, rise_out, _, level_out = self.ball_interval(centres, radius)
        exit_ = np.where((s < self.knee) & (rise_out < self.knee), rise_out, level_out)
        return np.clip(np.where(np.isnan(exit_), 1.0, exit_), s, 1.0)


def _capped(q: Array, cap: Array) -> Array:
    """``q`` (M, 3) with its height clipped to ``cap`` (M,) [m], in place."""
    q[:, 2] = np.minimum(q[:, 2], cap)
    return q


@dataclass(frozen=True)
class Ball:
    """Coefficients of ``|offset + s direction|^2 = a s^2 + b s + offset_sq`` per segment and row, (2, M) each:
    the distance of each path's rising (row 0) and level (row 1) segment to fixed centres (:meth:`FbsPath.ball`)."""

    a: Array
    b: Array
    offset_sq: Array

    def take(self, rows: NDArray[np.intp]) -> Ball:
        """The coefficients of the rows ``rows`` only."""
        return Ball(self.a[:, rows], self.b[:, rows], self.offset_sq[:, rows])


def _coefficients(offset: Array, direction: Array) -> tuple[Array, Array, Array]:
    """``(|direction|^2, 2 offset . direction, |offset|^2)`` over the last axis."""
    return (
        np.einsum("...j,...j->...", direction, direction),
        2.0 * np.einsum("...j,...j->...", offset, direction),
        np.einsum("...j,...j->...", offset, offset),
    )


def _quadratic_roots(a: Array, b: Array, offset_sq: Array, radius: float | Array) -> tuple[Array, Array]:
    """Both roots (smaller, larger) of ``a s^2 + b s + offset_sq = radius^2``, elementwise.

    ``(-inf, inf)`` where ``a = 0`` (a path of no length) and the point is
    inside, ``nan`` where there is no real root.
    """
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
    """Outcome of :func:`separate`: new path parameters, who yielded, pairs left too close.

    ``unresolved`` lists rows (UAV indices, counted over the whole batch when
    there are several layouts), in increasing order.
    """

    s: Array
    yielded: NDArray[np.bool_]
    unresolved: list[int]


def separate(
    path: FbsPath,
    s: Array,
    d_g: float,
    *,
    forward: bool,
    max_rounds: int | None = None,
    method: str = "path",
    advice: str = "set separate=false",
    layouts: int = 1,
) -> Separation:
    """Restore C3 by letting UAVs yield along their own paths.

    In every round, each pair closer than ``d_g`` is settled by moving one
    UAV of the pair along its path just far enough to be ``d_g`` from the
    other: the one with the larger index, unless it has no path left in that
    direction (then the other) -- the same priority DJRC uses to undo
    simultaneous moves. ``forward=False`` yields towards the start (FROC: the
    radar keeps holding), ``forward=True`` towards the FBS (ORFC: the rate
    keeps holding). The path parameters only move one way, so the rounds
    end; pairs that no yield can separate are returned as ``unresolved``.

    Parameters
    ----------
    path : FbsPath
    s : ndarray (L M,)
        Path parameters before the repair.
    d_g : float
        Separation [m].
    forward : bool
        Direction of yielding.
    max_rounds : int, optional
        Most rounds (default 4 M + 10); each round is vectorised over pairs.
    method, advice : str
        Who is repairing and what to do instead, for the refusal of a round whose
        pairs (counted first, see :func:`uavjrc.core.resources.check_close_pair_memory`)
        would not fit in memory; where UAVs meet in one point there are O(M^2).
    layouts : int
        The rows are this many layouts of M UAVs each, one after the other
        (a batch); pairs are only sought within a layout, and each layout's
        rounds end as they would alone.
    """
    s = np.array(s, dtype=float)
    m = len(s) // layouts
    yielded = np.zeros(len(s), dtype=bool)
    unresolved: list[NDArray[np.intp]] = []
    todo = np.arange(layouts)  # layouts whose rounds go on
    counted = not all_pairs_fit(m)  # count each round's pairs before listing them (only for large swarms)
    for _ in range(max_rounds or 4 * m + 10):  # rounds of pairwise settling, each over all pairs at once
        q = path.points(s)
        low, high = _layout_pairs(q, m, todo, d_g, counted, method, advice)
        if len(low) == 0:
            break
        room = s < 1.0 if forward else s > 0.0
        mover = np.where(room[high], high, low)
        other = np.where(room[high], low, high)
        able = room[mover]
        # A layout ends when it has no pair left, or (unresolved) none of its pairs can yield.
        has_pair = np.zeros(layouts, dtype=bool)
        has_pair[low // m] = True
        can_move = np.zeros(layouts, dtype=bool)
        can_move[low[able] // m] = True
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
            target = sub.move_on(s[mover], q[other], d_g)
            np.maximum.at(s, mover, target)
        else:
            target = sub.back_off(s[mover], q[other], d_g)
            np.minimum.at(s, mover, target)
        yielded[mover] = True
    else:
        unresolved += _layout_pairs(path.points(s), m, todo, d_g, counted, method, advice)
    left = np.unique(np.concatenate(unresolved)) if unresolved else np.empty(0, dtype=np.intp)
    return Separation(s, yielded, left.tolist())


def _layout_pairs(
    q: Array, m: int, layouts: NDArray[np.intp], d_g: float, counted: bool, method: str, advice: str
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Row pairs (i, j), i < j, closer than ``d_g`` [m] (C3) within each of ``layouts`` (blocks of ``m`` rows of ``q``).

    With ``counted``, each layout's memory need is checked before its pairs
    are listed (:func:`~uavjrc.core.resources.check_close_pair_memory`). Up to
    :data:`DIRECT_PAIRS_MAX` UAVs every pair is compared at once (the same
    pairs as :func:`~uavjrc.core.system.close_pairs`: the distances of its filter
    below :func:`~uavjrc.core.system.separation_limit`); beyond, one k-d tree per layout.
    """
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
    if len(layouts) == 1 and layouts[0] == 0:
        close = model.row_norm(q[i] - q[j]) < separation_limit(d_g)
        return i[close], j[close]
    # At most about 2^20 pairs at a time (~60 MB of offsets), however many layouts the batch has.
    step = max(1, DIRECT_PAIRS_CHUNK // len(i))
    found = [_direct_pairs(q, m, layouts[k : k + step], i, j, d_g) for k in range(0, len(layouts), step)]
    return np.concatenate([f[0] for f in found]), np.concatenate([f[1] for f in found])


#: Most pairs the direct search of :func:`_layout_pairs` compares at once.
DIRECT_PAIRS_CHUNK = 2**20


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


@dataclass
class FbsDamping:
    """Damping of the FBS update against oscillations of the placement/P2 alternation.

    The FBS moves ``factor`` times P2's proposed step. ``factor`` starts at 1
    and halves whenever the proposed step points backwards (negative dot
    product with the previous proposal) while being at least half as long:
    an oscillation, not a converging overshoot. So a 2-cycle between two
    points a distance D apart stops moving by more than the tolerance after
    about log2(D / tol) reversals.
    """

    factor: float = 1.0
    reversals: int = 0
    last: Array | None = None
    #: A reversed step at least this share of the previous one's length counts as an oscillation.
    persist: float = 0.5

    def step(self, fbs: Array, proposal: Array) -> Array:
        """The next FBS [m] from the current one and P2's proposal [m]."""
        step = proposal - fbs
        reversed_ = self.last is not None and float(step @ self.last) < 0
        if reversed_ and np.linalg.norm(step) >= self.persist * np.linalg.norm(self.last):
            self.factor *= 0.5
            self.reversals += 1
        self.last = step
        return fbs + self.factor * step if self.factor < 1.0 else proposal


class PathOptions(FbsOptions):
    """Options shared by FROC and ORFC (defaults chosen here; the paper gives none)."""

    gamma_fixed: float = Field(0.5, ge=0, le=1, description="fixed power split factor of every UAV")
    max_iter: int = Field(100, ge=1, description="most alternations of UAV placement and FBS update (P2)")
    fbs_move_tol_m: float = Field(1.0, gt=0, description="stop when an FBS update moves it less than this [m]")
    separate: bool = Field(
        True, description="C3 repair: a UAV ending closer than d_g to one of lower index yields along its path"
    )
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


@dataclass(frozen=True)
class Layouts:
    """Row data of one or more layouts of M UAVs each, stacked layout after layout (a batch).

    Attributes
    ----------
    start : ndarray (L M, 3)
        Path starts [m].
    fbs : ndarray (L M, 3)
        Each row's FBS position [m] (its layout's).
    gamma, rcs : ndarray (L M,)
        Power splits and target RCS [m^2].
    ground : ndarray (L M, 3)
        Targets on the ground (z = 0) [m].
    count : int
        Number of layouts L.
    """

    start: Array
    fbs: Array
    gamma: Array
    rcs: Array
    ground: Array
    count: int

    @classmethod
    def of(cls, solvers: Sequence[PathBaseline], starts: Sequence[Array], fbs: Sequence[Array]) -> Layouts:
        """The rows of ``solvers`` (the same M) with paths from ``starts`` towards ``fbs``, one per layout."""
        m = len(starts[0])
        return cls(
            np.concatenate(starts),
            np.repeat(np.stack(fbs), m, axis=0),
            np.concatenate([s.gamma for s in solvers]),
            np.concatenate([s.scenario.rcs for s in solvers]),
            np.concatenate([s.ground for s in solvers]),
            len(solvers),
        )

    @property
    def m(self) -> int:
        """UAVs per layout."""
        return len(self.start) // self.count

    def split(self, values: NDArray[Any]) -> list[NDArray[Any]]:
        """Per-row ``values`` (L M, ...) as one array per layout."""
        return list(values.reshape(self.count, self.m, *values.shape[1:]))

    def indices(self, mask: NDArray[np.bool_]) -> list[list[int]]:
        """Per-row ``mask`` as each layout's list of its UAV indices where it holds."""
        return self.group(np.flatnonzero(mask))

    def group(self, rows: Sequence[int] | NDArray[np.intp]) -> list[list[int]]:
        """Increasing row indices as each layout's list of its UAV indices."""
        return self.group_rows(rows, self.count, self.m)

    @staticmethod
    def group_rows(rows: Sequence[int] | NDArray[np.intp], count: int, m: int) -> list[list[int]]:
        """Increasing row indices of ``count`` layouts of ``m`` rows as each layout's list of its UAV indices."""
        if len(rows) == 0:
            return [[] for _ in range(count)]
        rows = np.asarray(rows, dtype=np.intp)
        ends = np.searchsorted(rows, np.arange(count + 1) * m).tolist()  # each layout's slice of ``rows``
        return [(rows[ends[k] : ends[k + 1]] - k * m).tolist() for k in range(count)]


class PathBaseline(IterativeSolver):
    """Driver shared by FROC and ORFC: alternate UAV placement on the paths and P2.

    Subclasses set ``name`` and ``Options`` and implement :meth:`place_layouts`
    (any number of layouts at once, see :class:`Layouts`; :meth:`run_batch` uses it).
    The loop (:meth:`setup`, then :meth:`next` while :meth:`has_next`):
    start layout, FBS by eq. (15), a first placement; then repeatedly
    update the FBS by P2 and place every UAV on its path to the new FBS,
    until an update moves the FBS less than ``fbs_move_tol_m`` (one
    iteration and one history entry per update). The answer is the last
    placement, so the UAVs sit exactly where the rule wants them for the
    final FBS. A ``warm_start`` gives the first FBS position instead of
    eq. (15) (the UAVs' paths always start at the start layout).

    Oscillation rule (:class:`FbsDamping`): P2 puts the FBS close above one
    UAV (the sum rate peaks there), the placement then pulls other UAVs
    towards it, and P2 can jump back -- the alternation flips between two
    (or a few) points for ever. The FBS therefore moves only a share of
    P2's step, halved whenever the step reverses without having shrunk; a
    run that never oscillates is unchanged. ``info["fbs_damping"]`` is the
    final share (1 when no oscillation was met). See ``docs/baselines.md``.
    """

    name = "path"
    Options: type[PathOptions] = PathOptions

    def __init__(self, scenario: Scenario, options: PathOptions, channel: ChannelModel, **kwargs: Any):
        super().__init__(scenario, options, channel, **kwargs)
        m = scenario.n_targets
        self.gamma = np.full(m, options.gamma_fixed)
        self.ground = np.column_stack([scenario.targets, np.zeros(m)])

    def place_layouts(self, rows: Layouts) -> list[Placement]:  # pragma: no cover - abstract
        """Put every UAV of every layout on its path towards its layout's FBS, one placement per layout.

        Each layout's placement must be bit for bit what it would be alone
        (the rows are processed row-wise, with per-layout reductions).
        """
        raise NotImplementedError

    def place(self, start: Array, fbs: Array) -> Placement:
        """Put every UAV on its path from ``start`` towards ``fbs``."""
        return self.place_layouts(Layouts.of([self], [start], [fbs]))[0]

    @classmethod
    def run_batch(cls, scenarios: Sequence[Scenario], options: PathOptions, channel: ChannelModel) -> list[SolveResult]:
        """The answers of :meth:`run` for layouts of the same size and parameters, placed together.

        The lifecycle of every layout is the one of :meth:`run` (no
        callback); the placements of all layouts still alternating are one
        vectorised :meth:`place_layouts` per iteration, and so are their FBS
        updates (:func:`~uavjrc.solvers.fbs.optimise_fbs_batch`). Bit for bit
        the answers of ``solve`` (``tests/test_batch.py``, ``tests/test_batch_paths.py``).
        A layout whose C3 repair round would not fit in memory raises the
        :class:`~uavjrc.core.errors.InputError` ``solve`` raises for it, for the whole batch.
        """
        solvers = [cls(scenario, options, channel) for scenario in scenarios]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # as run() does
            for solver in solvers:
                solver._begin()
            _record_together(solvers, [s.start for s in solvers])
            _place_together(solvers)
            for solver in solvers:
                solver.damping = FbsDamping()
            going = [solver for solver in solvers if solver.has_next()]
            while going:
                for solver, proposal in zip(going, _fbs_proposals(going), strict=True):
                    solver._move_fbs(proposal)
                _place_together(going)
                _record_together(going, [s.placement.positions for s in going])
                for solver in going:
                    solver._settle()
                going = [solver for solver in going if solver.has_next()]
            return [solver.result() for solver in solvers]

    # --- the lifecycle: alternate placement and P2 to a fixed point ---------------------
    def setup(self) -> None:
        """Start layout, FBS by eq. (15) (or the ``warm_start``'s FBS) and a first placement."""
        self._begin()
        self._record(self.start)
        self.placement = self.place(self.start, self.fbs)
        self.damping = FbsDamping()

    def _begin(self) -> None:
        """Everything of :meth:`setup` before the first record and placement."""
        self._started = time.perf_counter()
        p = self.params
        self.start, self.unresolved = start_positions(self.scenario.targets, p)
        if self.warm_start is not None:
            self.fbs = self.warm_start.fbs.copy()
        else:
            self.fbs = initial_fbs(self.scenario.targets, self.start[:, 2], p)
        self.iterations, self.fixed_point = 0, False

    def has_next(self) -> bool:
        return not self.fixed_point and self.iterations < self.options.max_iter

    def next(self) -> None:
        """One alternation: the FBS update (P2), then every UAV placed for the new FBS."""
        self._move_fbs()
        # Placement always follows the FBS update, so the answer has the UAVs exactly where the
        # rule wants them for the final FBS (and the FBS margin holds by construction).
        self.placement = self.place(self.start, self.fbs)
        self._record(self.placement.positions)
        self._settle()

    def _move_fbs(self, proposal: Array | None = None) -> None:
        """The FBS update of :meth:`next`: P2's ``proposal`` (computed here if not given), damped."""
        if proposal is None:
            proposal = self._update_fbs(self.fbs, self.placement.positions)
        new_fbs = self.damping.step(self.fbs, proposal)
        self._moved = float(np.linalg.norm(new_fbs - self.fbs))
        self.fbs = new_fbs

    def _settle(self) -> None:
        """The end of :meth:`next`, after the placement and its record: count, test for the fixed point."""
        self.iterations += 1
        self.fixed_point = self._moved < self.options.fbs_move_tol_m and self.placement.converged

    def iterate(self) -> Iterate:
        eta, rate, n_ok = self._last
        return Iterate(
            self.name,
            self.iterations,
            self.placement.positions,
            self.gamma,
            self.fbs,
            eta,
            rate,
            n_ok,
            self.options.max_iter,
            self.placement,
        )

    def result(self) -> SolveResult:
        """The last placement and FBS, audited."""
        p, opts, sc, placement = self.params, self.options, self.scenario, self.placement
        dep = Deployment(sc.targets, placement.positions, self.gamma, self.fbs, sc.weights, sc.rcs)
        ev = self.system.evaluate(dep)  # the audit, once: for the verdict's words and for the result
        status, message = self._verdict(ev, self.fixed_point, self.iterations, self.unresolved, placement)
        damping = self.damping
        if damping.reversals:
            message += (
                f"; the FBS update reversed {damping.reversals} times without shrinking (an oscillation of "
                f"placement and P2), so its steps were damped to {damping.factor:g} of P2's"
            )
        info: dict[str, Any] = {
            **placement.info,
            "start_unresolved_uavs": self.unresolved,
            "path_s": placement.s.tolist(),
            "fbs_damping": damping.factor,
        }
        return SolveResult.build(
            self.name,
            status,
            message,
            self.iterations,
            dep,
            p,
            history=self.history,
            elapsed_s=time.perf_counter() - self._started,
            options=opts.model_dump(),
            info=info,
            channel=self.channel,
            evaluation=ev,
        )

    # --- helpers ----------------------------------------------------------------------
    def _update_fbs(self, fbs: Array, uavs: Array) -> Array:
        o, sc = self.options, self.scenario
        view = FbsView(uavs, self.gamma, fbs, sc.targets, sc.rcs, sc.weights)
        objective, tol = o.objective(view, self.params, self.channel)
        return optimise_fbs(
            fbs,
            uavs,
            self.gamma,
            self.params,
            self.channel,
            max_steps=o.fbs_steps,
            tol=tol,
            rule=o.step_rule(),
            objective=objective,
        ).fbs

    def _record(self, uavs: Array) -> None:
        """Add the UAVs ``uavs`` (M, 3) [m] and the current FBS to the history (and to :meth:`iterate`)."""
        _record_together([self], [uavs])

    def _verdict(
        self, ev: Evaluation, fixed_point: bool, iterations: int, unresolved: list[int], placement: Placement
    ) -> tuple[str, str]:
        """Status and message from the audit ``ev`` of the answer."""
        notes = self._notes(placement, unresolved)
        if not fixed_point:
            return "max_iter", (
                f"no fixed point after max_iter = {self.options.max_iter} placement/FBS alternations "
                f"(the FBS still moves at least fbs_move_tol_m = {self.options.fbs_move_tol_m:g} m); "
                "raise max_iter or fbs_move_tol_m" + notes
            )
        if ev.feasible:
            return (
                "converged",
                f"fixed point after {iterations} placement/FBS alternations; all constraints hold" + notes,
            )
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


def _fbs_proposals(solvers: Sequence[PathBaseline]) -> Array:
    """P2's proposal (L, 3) [m] for every solver's FBS, one batched ascent (as :meth:`PathBaseline._update_fbs`).

    Batched only for an objective in :data:`~uavjrc.solvers.fbs_objectives.BATCHED` under a channel
    with ``batched = True`` (a registered model may map only (M, 3) offsets); else layout by layout.
    """
    first = solvers[0]
    o, params, channel = first.options, first.params, first.channel
    if not batch_capable(o.fbs_objective, channel):
        return np.stack([s._update_fbs(s.fbs, s.placement.positions) for s in solvers])
    uavs = np.stack([s.placement.positions for s in solvers])
    gamma = np.stack([s.gamma for s in solvers])
    fbs = np.stack([s.fbs for s in solvers])
    view = FbsView(
        uavs,
        gamma,
        fbs,
        np.stack([s.scenario.targets for s in solvers]),
        np.stack([s.scenario.rcs for s in solvers]),
        np.stack([s.scenario.weights for s in solvers]),
    )
    objective, tol = o.objective(view, params, channel)
    return optimise_fbs_batch(
        fbs, uavs, gamma, params, channel, max_steps=o.fbs_steps, tol=tol, rule=o.step_rule(), objective=objective
    ).fbs


def _record_together(solvers: Sequence[PathBaseline], uavs: Sequence[Array]) -> None:
    """Record every solver's state (UAVs ``uavs``, its current FBS): totals of (L, M) arrays,
    per-layout reductions over C-contiguous rows (the bits of one layout's 1-D sums)."""
    first = solvers[0]
    p = first.params
    q, fbs = np.stack(uavs), np.stack([s.fbs for s in solvers])
    gamma = np.stack([s.gamma for s in solvers])
    # model.rates, with the channel asked for (L M, 3) rows: a model needs to map only (M, 3) offsets.
    gain = first.channel.gain((q - fbs[:, None, :]).reshape(-1, 3), p).reshape(gamma.shape)
    rate = model.rate_from_sinr(model.sinr(model.received_power(gamma, gain, p), p), p)
    distance = model.target_distance(q, np.stack([s.ground for s in solvers]))
    snr = first.system.radar_snr(gamma, distance, np.stack([s.scenario.rcs for s in solvers]))
    eta, total, n_ok = snr.sum(axis=-1), rate.sum(axis=-1), np.count_nonzero(first.system.meets_rate(rate), axis=-1)
    for k, solver in enumerate(solvers):
        solver._last = (float(eta[k]), float(total[k]), int(n_ok[k]))
        solver.history.record(*solver._last, q[k], solver.gamma, solver.fbs)


def _place_together(solvers: Sequence[PathBaseline]) -> None:
    """Set every solver's ``placement`` for its current FBS, all layouts in one vectorised placement."""
    rows = Layouts.of(solvers, [s.start for s in solvers], [s.fbs for s in solvers])
    for solver, placement in zip(solvers, solvers[0].place_layouts(rows), strict=True):
        solver.placement = placement


def names(indices: list[int], most: int = 10) -> str:
    """UAV indices as short text: ``'1, 4, 7'`` (``'and N more'`` past ``most``)."""
    shown = ", ".join(str(k) for k in indices[:most])
    return shown + (f" and {len(indices) - most} more" if len(indices) > most else "")


__all__ = [
    "FbsDamping",
    "FbsPath",
    "Layouts",
    "PathBaseline",
    "PathOptions",
    "Placement",
    "Separation",
    "names",
    "separate",
]
