"""Problem P for IPOPT: the reduced formulation with sparse, exact first and second derivatives.

The variables, constants, bounds and constraint rows are those of
:class:`uavjrc.solvers.nlp.ReducedProblem` (positions only, every gamma at its
closed-form optimum gamma*(q, L)); here they are written once as casadi
expressions, so that casadi's algorithmic differentiation gives IPOPT the
exact sparse Jacobian and the exact sparse Hessian of the Lagrangian.

Sparsity, and why the objective is not ``-log(sum w eta)``:

* every eta_m and every C1 row depend on q_m and the FBS L only, so the
  Hessian of the Lagrangian is an *arrow*: one 3x3 block per UAV, its
  coupling to L, and the 3x3 block of L -- O(M) non-zeros. The logarithm
  of a sum would add a dense rank-one term (M^2 non-zeros); the optimum
  maximises sum w eta all the same (log is increasing), so IPOPT minimises
  ``-sum w eta / S_ref`` with the constant scale ``S_ref = sum w A / d_g^4``
  (the best value any UAV could reach, straight above its target at d_g).
* C3 rows exist only for *neighbour* pairs (targets close together), found with a k-d tree
  (:func:`neighbour_pairs`); :class:`IpoptPolisher` checks every pair of
  the answer and adds any pair that breaks C3 (lazy constraints), then
  solves again from there, so the answer is exact.

Every answer is audited afterwards by :func:`uavjrc.core.evaluation.evaluate`
(the caller, :class:`uavjrc.solvers.optimal.Optimal`, does so).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..core.channel import ChannelModel, ElevationAngleChannel, FixedProbabilityChannel
from ..core.errors import InputError
from ..core.evaluation import close_pairs
from ..core.numeric import Array
from .nlp import ReducedProblem

Pairs = NDArray[np.intp]
#: Horizontal offset [m] added in quadrature under the elevation channel: the elevation angle has a
#: cone-shaped peak straight below the FBS, where its derivatives do not exist.
ELEVATION_SMOOTHING_M = 1e-3
#: Each UAV gets C3 rows with at most this many nearest neighbours at the start (others join lazily).
NEIGHBOURS_PER_UAV = 8
#: IPOPT return statuses after which the answer is a local solution (so lazy rows are worth a re-solve).
SOLVED = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
#: IPOPT settings (tolerances are on the scaled problem; constraint rows are O(1)).
IPOPT_OPTIONS: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-9,
    "constr_viol_tol": 1e-9,
    "acceptable_tol": 1e-7,
    "acceptable_constr_viol_tol": 1e-9,
    # adaptive, not monotone: monotone from mu_init = 1e-4 cost ~20 % less CPU at M = 10-20 but found
    # feasible points on 2 of 5 layouts at M = 50 where adaptive found 4 (docs/optimal.md)
    "mu_strategy": "adaptive",
    "linear_solver": "mumps",
}
#: Settings of a lazy re-solve: it starts from the last answer and its multipliers (a new C3 row's
#: multiplier is 0), so the barrier starts small instead of at IPOPT's default 0.1.
WARM_OPTIONS: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-6,
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}


def symbolic_gamma(channel: ChannelModel, delta: ca.SX, consts: ca.SX) -> ca.SX:
    """The least power split gamma* = P* / (p_t g^T g_h^R h) (1, M) for offsets ``delta`` (3, M) [m].

    ``consts`` are the channel entries of :func:`layout_constants` (symbols, so that one solver
    serves every layout of the same shape): ``g0`` = P* K0 / (p_t g^T g_h^R), then mu_LoS, mu_NLoS,
    a and b (used by the elevation channel only).

    Raises
    ------
    InputError
        For a channel model with no symbolic form here (use ``nlp_solver=slsqp``).
    """
    d2 = ca.sum1(delta**2)
    g0 = consts[0]
    if isinstance(channel, FixedProbabilityChannel):
        return g0 * consts[1] * d2  # consts[1] is the channel's fixed attenuation
    if isinstance(channel, ElevationAngleChannel):
        mu_los, mu_nlos, a, b = consts[1], consts[2], consts[3], consts[4]
        dz = ca.fabs(delta[2, :])
        horiz = ca.sqrt(delta[0, :] ** 2 + delta[1, :] ** 2 + ELEVATION_SMOOTHING_M**2)
        theta = ca.atan2(dz, horiz) * (180.0 / math.pi)
        xi = 1.0 / (1.0 + a * ca.exp(-b * (theta - a)))
        return g0 * d2 * (xi * mu_los + (1.0 - xi) * mu_nlos)
    raise InputError(
        f"channel {channel.name!r} has no symbolic form for IPOPT; use --set nlp_solver=slsqp", None, "nlp_solver"
    )


#: Scalars of :func:`layout_constants` ahead of the per-UAV columns.
N_SCALARS = 9


def layout_constants(problem: ReducedProblem) -> Array:
    """Every number of one layout the IPOPT model needs, as one parameter vector.

    Layout: ``[H_max, eta_min', d_h', d_g', g0, c1, c2, c3, c4, ground (3M, UAV-major),
    radar_a (M), w (M)]`` -- primes are tightened by the margin, ``c1..c4`` the channel's entries
    of :func:`symbolic_gamma`. Passing them at solve time (instead of building them into the
    expressions) lets one compiled solver serve every layout with the same M, channel type and
    C3 pairs.
    """
    pr, p, ch = problem, problem.params, problem.channel
    g0 = pr.target_power * p.k0 / pr.comm_a
    if isinstance(ch, FixedProbabilityChannel):
        chan = [ch.attenuation(p), 0.0, 0.0, 0.0]
    elif isinstance(ch, ElevationAngleChannel):
        chan = [p.mu_los, p.mu_nlos, ch.a, ch.b]
    else:
        chan = [0.0] * 4  # symbolic_gamma refuses the model when the solver is built
    head = [pr.scale, pr.snr_min, pr.d_h, pr.d_g, g0, *chan]
    return np.concatenate([head, pr.ground.ravel(), pr.radar_a, pr.weights])


def neighbour_pairs(points: list[Array], radius: float, most: int = NEIGHBOURS_PER_UAV) -> Pairs:
    """Pairs (i < j, sorted): each UAV with its ``most`` nearest others within ``radius`` [m], in any layout.

    ``points`` are layouts (each (M, 3) [m]). Capping the neighbours per UAV
    keeps the C3 rows (and the Hessian) O(M) even where a start heaps many
    UAVs together; any pair left out that an answer brings too close joins
    lazily.
    """
    found = []
    for layout in points:
        if len(layout) < 2:
            continue
        k = min(most + 1, len(layout))  # the nearest "neighbour" of a point is itself
        dist, idx = cKDTree(layout).query(layout, k=k, distance_upper_bound=radius)
        rows = np.repeat(np.arange(len(layout)), k).reshape(len(layout), k)
        keep = np.isfinite(dist) & (idx != rows)
        found.append(np.column_stack([rows[keep], idx[keep]]))
    if not found:
        return np.empty((0, 2), dtype=np.intp)
    pairs = np.sort(np.vstack(found), axis=1)
    return np.unique(pairs, axis=0).astype(np.intp).reshape(-1, 2)


def broken_pairs(problem: ReducedProblem, x: Array) -> Pairs:
    """Every pair (i < j) of the answer ``x`` breaking the (tightened) C3 row, by a k-d tree over all UAVs."""
    q, _ = problem.positions(x)
    return close_pairs(q, problem.d_g)[0]


class IpoptNlp:
    """One casadi/IPOPT solver of the reduced problem with C3 rows for ``pairs`` only, for any layout.

    The solver depends on the layout's *shape* only (channel type, M, the C3 pairs, the
    iteration limit); every number of the layout is a parameter (:func:`layout_constants`) and
    the box is passed at solve time, so :func:`cached_nlp` builds it once per shape and process.
    Building (casadi's symbolic Jacobian and Hessian, IPOPT's set-up) costs 7-60 ms at M = 10-50,
    as much as a solve at M = 10.

    Parameters
    ----------
    channel : ChannelModel
        Its type selects the symbolic gain (its numbers are parameters).
    m : int
        Number of UAVs.
    pairs : ndarray (K, 2)
        The UAV pairs that get a C3 row.
    max_iter : int
        Most IPOPT iterations.
    warm : bool
        Start from given multipliers with :data:`WARM_OPTIONS` (a lazy re-solve).
    """

    def __init__(self, channel: ChannelModel, m: int, pairs: Pairs, max_iter: int, warm: bool = False):
        self.pairs = pairs
        x = ca.SX.sym("x", 3 * m + 3)
        # p = [objective scale, layout_constants(problem)]: see that function for the layout
        par = ca.SX.sym("p", 1 + N_SCALARS + 5 * m)
        ell, snr_min, d_h, d_g = par[1], par[2], par[3], par[4]
        ground = ca.reshape(par[1 + N_SCALARS : 1 + N_SCALARS + 3 * m], 3, m)
        radar_a = par[1 + N_SCALARS + 3 * m : 1 + N_SCALARS + 4 * m].T
        weights = par[1 + N_SCALARS + 4 * m :].T
        q = ca.reshape(x[: 3 * m], 3, m) * ell  # column k is UAV k [m]
        fbs = x[3 * m :] * ell
        gamma = symbolic_gamma(channel, q - ca.repmat(fbs, 1, m), par[5:10])
        d2 = ca.sum1((q - ground) ** 2)
        eta = (1.0 - gamma) * radar_a / d2**2
        self.total = ca.Function("total", [x, par], [ca.sum2(weights * eta)])
        # par[0] = 1 / (sum w eta at the start), so that the objective starts at -1
        objective = -ca.sum2(weights * eta) * par[0]
        c1 = 1.0 - gamma - snr_min * d2**2 / radar_a
        c4 = (fbs[2] - q[2, :] - d_h) / ell
        rows = [c1.T, c4.T]
        if len(pairs):
            gap = q[:, pairs[:, 0].tolist()] - q[:, pairs[:, 1].tolist()]
            rows.append(((ca.sum1(gap**2) - d_g**2) / d_g**2).T)
        g = ca.vertcat(*rows)
        self.n_con = g.shape[0]
        ipopt = {**IPOPT_OPTIONS, **(WARM_OPTIONS if warm else {}), "max_iter": max_iter}
        options = {"ipopt": ipopt, "print_time": False, "error_on_fail": False}
        self.solver = ca.nlpsol("p_reduced", "ipopt", {"x": x, "p": par, "f": objective, "g": g}, options)
        # A cached solver may be shared by threads (a Dask worker runs tasks in threads): one call
        # and the statistics it leaves must not interleave with another's.
        self._lock = threading.Lock()

    def parameters(self, problem: ReducedProblem, x0: Array) -> Array:
        """The parameter vector for ``problem`` started at ``x0``: objective scale, then its constants.

        The scale is 1 / (sum w eta at x0), or 1 / S_ref with S_ref = sum w A / d_g^4 (the best
        value any UAV could reach, straight above its target at d_g) where that sum is not positive.
        """
        consts = layout_constants(problem)
        total = float(self.total(x0, np.concatenate([[1.0], consts])))
        s_ref = float(problem.weights @ problem.radar_a) / problem.params.d_g_m**4
        scale = 1.0 / total if total > 0 and math.isfinite(total) else 1.0 / s_ref
        return np.concatenate([[scale], consts])

    def solve(
        self, problem: ReducedProblem, x0: Array, multipliers: tuple[Array, Array] | None = None
    ) -> tuple[Array, dict[str, Any], tuple[Array, Array]]:
        """IPOPT on ``problem`` from ``x0`` (clipped to the box) and, for a warm solver, ``multipliers``.

        Returns the answer (clipped), IPOPT's statistics and the multipliers (of the rows, of the box).
        """
        b = problem.bounds()
        x0 = np.clip(x0, b.lb, b.ub)
        warm = {} if multipliers is None else {"lam_g0": multipliers[0], "lam_x0": multipliers[1]}
        args = {"x0": x0, "p": self.parameters(problem, x0), "lbx": b.lb, "ubx": b.ub, "lbg": 0.0, "ubg": np.inf}
        with self._lock:
            sol = self.solver(**args, **warm)
            stats = self.solver.stats()
        if stats.get("return_status") in ("User_Requested_Stop", "NonIpopt_Exception_Thrown"):
            # casadi swallows an exception a signal handler raised inside IPOPT (Ctrl-C, SIGTERM) and
            # returns; passing it on stops the multi-start, as the signal meant
            raise KeyboardInterrupt("IPOPT was interrupted")
        x = np.clip(np.asarray(sol["x"]).ravel(), b.lb, b.ub)
        return x, stats, (np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel())


#: Most solvers :func:`cached_nlp` keeps per process (least recently used dropped first). One
#: solver holds 2.5-3.7 MB (measured at M = 20-100), so the cache stays near 100 MB; a layout's
#: starts share their solvers, and layouts share them when their pair sets agree.
CACHE_SIZE = 32
_CACHE: OrderedDict[tuple[Any, ...], IpoptNlp] = OrderedDict()
_CACHE_LOCK = threading.Lock()


def cached_nlp(channel: ChannelModel, m: int, pairs: Pairs, max_iter: int, warm: bool = False) -> IpoptNlp:
    """The solver of this shape, built on first use and kept for every later layout of the process.

    A cached solver gives bit-for-bit the answers of a fresh one: IPOPT keeps no state between
    calls (a warm solver starts from the multipliers it is given), and every number of the layout
    is a parameter.
    """
    key = (type(channel), m, np.ascontiguousarray(pairs, dtype=np.int64).tobytes(), max_iter, warm)
    with _CACHE_LOCK:
        nlp = _CACHE.get(key)
        if nlp is None:
            nlp = _CACHE[key] = IpoptNlp(channel, m, pairs, max_iter, warm)
            if len(_CACHE) > CACHE_SIZE:
                _CACHE.popitem(last=False)
        else:
            _CACHE.move_to_end(key)
        return nlp


@dataclass(frozen=True)
class LazyOutcome:
    """What :meth:`IpoptPolisher.polish` did: IPOPT's last status, iterations, rounds, pairs watched and added."""

    status: str
    success: bool
    iterations: int
    rounds: int
    pairs_watched: int
    pairs_added: int

    def report(self) -> dict[str, Any]:
        """The entries ``result.info["candidates"]`` records for a polished answer."""
        return {
            "nlp_solver": "ipopt",
            "ipopt_status": self.status,
            "nit": self.iterations,
            "pair_rounds": self.rounds,
            "pairs_watched": self.pairs_watched,
            "lazy_pairs_added": self.pairs_added,
        }


class IpoptPolisher:
    """IPOPT on the reduced problem with lazy C3 rows, shared by every start of one optimum.

    A start's C3 rows are the layout's neighbour pairs -- targets within
    ``neighbour_radius_m`` of each other -- plus every pair an earlier answer
    broke. A pair that breaks C3
    in an answer joins for good, and the start is solved again from its
    answer. Solvers come from :func:`cached_nlp`: one per pair set (and M), kept across layouts.

    Parameters
    ----------
    problem : ReducedProblem
    max_iter : int
        Most IPOPT iterations per solve.
    neighbour_radius_m : float
        Neighbour distance [m].
    max_rounds : int
        Most solves per start (each after adding the broken pairs).
    """

    def __init__(self, problem: ReducedProblem, max_iter: int, neighbour_radius_m: float, max_rounds: int):
        self.problem = problem
        self.max_iter = max_iter
        self.radius = neighbour_radius_m
        self.max_rounds = max_rounds
        self.learned: Pairs = np.empty((0, 2), dtype=np.intp)  # pairs some answer broke
        # The rows every start begins with: neighbours at the targets, not in the start layout. One
        # pair set for all starts of a layout means one solver (not one per start), and fewer rows
        # mean cheaper iterations; a pair a start brings close that an answer breaks joins lazily.
        self.base = neighbour_pairs([problem.ground], neighbour_radius_m)

    def nlp(self, pairs: Pairs, max_iter: int, warm: bool = False) -> IpoptNlp:
        """The (cached) solver with C3 rows for ``pairs`` and at most ``max_iter`` iterations."""
        return cached_nlp(self.problem.channel, self.problem.m, pairs, max_iter, warm)

    def polish(self, x0: Array, max_iter: int | None = None) -> tuple[Array, LazyOutcome]:
        """Solve from ``x0``; while the answer breaks C3 for a pair without a row, add it and solve again.

        ``max_iter`` (default: the polisher's) bounds the IPOPT iterations of each solve. A re-solve
        starts warm (:data:`WARM_OPTIONS`) from the last answer and multipliers, the new rows' at 0:
        the answer already met every other row, so a cold start (barrier 0.1) would redo the whole
        path (warm re-solves save 5 % of all iterations at M = 20).
        """
        pr = self.problem
        pairs = _union(self.base, self.learned)
        x, iterations, rounds, added, lam = x0, 0, 0, 0, None
        while True:
            x, stats, lam = self.nlp(pairs, max_iter or self.max_iter, lam is not None).solve(pr, x, lam)
            iterations, rounds = iterations + int(stats.get("iter_count", 0)), rounds + 1
            new = _missing(broken_pairs(pr, x), pairs)
            # Pairs broken by a failed solve (iteration limit, local infeasibility) say little; stop there.
            if len(new) == 0 or rounds >= self.max_rounds or stats.get("return_status") not in SOLVED:
                break
            grown = _union(pairs, new)
            lam = (_expand_rows(lam[0], pr.m, pairs, grown), lam[1])
            pairs, self.learned = grown, _union(self.learned, new)
            added += len(new)
        status, success = str(stats.get("return_status", "")), bool(stats.get("success", False))
        return x, LazyOutcome(status, success, iterations, rounds, len(pairs), added)


def _expand_rows(lam_g: Array, m: int, old: Pairs, new: Pairs) -> Array:
    """Row multipliers for C3 pairs ``new`` (a superset of ``old``): old rows keep theirs, new rows get 0.

    Rows are C1 (M), the FBS margin (M), then one C3 row per pair in the order of the pair list.
    """
    out = np.zeros(2 * m + len(new))
    out[: 2 * m] = lam_g[: 2 * m]
    if len(old):
        where = np.searchsorted(new[:, 0] * m + new[:, 1], old[:, 0] * m + old[:, 1])
        out[2 * m + where] = lam_g[2 * m :]
    return out


def _union(a: Pairs, b: Pairs) -> Pairs:
    """Sorted unique rows of both pair lists."""
    return np.unique(np.vstack([a, b]), axis=0).astype(np.intp).reshape(-1, 2)


def _missing(candidates: Pairs, present: Pairs) -> Pairs:
    """Rows of ``candidates`` (i < j) not in ``present``."""
    if len(candidates) == 0:
        return candidates
    width = int(max(candidates.max(initial=0), present.max(initial=0))) + 1
    keys = candidates[:, 0] * width + candidates[:, 1]
    have = present[:, 0] * width + present[:, 1] if len(present) else np.empty(0, dtype=np.intp)
    return candidates[~np.isin(keys, have)]


__all__ = [
    "IpoptNlp",
    "IpoptPolisher",
    "LazyOutcome",
    "broken_pairs",
    "cached_nlp",
    "layout_constants",
    "neighbour_pairs",
    "symbolic_gamma",
]
