"""Problem P for IPOPT: :class:`uavjrc.solvers.nlp.ReducedProblem` as casadi expressions.

casadi differentiates them into IPOPT's exact sparse Jacobian and Hessian; the objective is
``-sum w eta`` over a constant scale (a logarithm would make the Hessian dense), and C3 rows join
lazily (:class:`IpoptPolisher`). Design and measurements: docs/optimal.md.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from typing import Any

import casadi as ca
import numpy as np
from scipy.spatial import cKDTree

from ..core.channel import ChannelModel, ElevationAngleChannel, FixedProbabilityChannel
from ..core.errors import InputError
from ..core.evaluation import close_pairs
from ..core.numeric import Array
from .nlp import Pairs, ReducedProblem, missing_pairs

#: Horizontal offset [m] added in quadrature under the elevation channel, whose elevation angle has no
#: derivative straight below the FBS.
ELEVATION_SMOOTHING_M = 1e-3
#: Each UAV gets C3 rows with at most this many nearest neighbours at the start (others join lazily).
NEIGHBOURS_PER_UAV = 8
#: IPOPT return statuses after which the answer is a local solution (so lazy rows are worth a re-solve).
SOLVED = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
#: IPOPT settings (tolerances on the scaled problem, rows O(1); why adaptive, not monotone: docs/optimal.md).
IPOPT_OPTIONS: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-9,
    "constr_viol_tol": 1e-9,
    "acceptable_tol": 1e-7,
    "acceptable_constr_viol_tol": 1e-9,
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
#: Scalars of :func:`layout_constants` ahead of the per-UAV columns.
N_SCALARS = 9
#: Most solvers :func:`cached_nlp` keeps per process, least recently used dropped first (2.5-3.7 MB each).
CACHE_SIZE = 32
_CACHE: OrderedDict[tuple[Any, ...], IpoptNlp] = OrderedDict()
_CACHE_LOCK = threading.Lock()


def symbolic_gamma(channel: ChannelModel, delta: ca.SX, consts: ca.SX) -> ca.SX:
    """The least power split gamma* (1, M) for UAV-FBS offsets ``delta`` (3, M) [m] and ``consts`` (symbols).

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


def layout_constants(problem: ReducedProblem) -> Array:
    """Every number of one layout the IPOPT model needs, as one parameter vector.

    ``[H_max, eta_min', d_h', d_g', g0, c1..c4, ground (3M, UAV-major), radar_a (M), w (M)]``: primes
    tightened by the margin, g0 = P* K0 / (p_t g^T g_h^R), ``c1..c4`` the elevation channel's mu_LoS,
    mu_NLoS, a and b, or the fixed channel's attenuation and zeros.
    """
    pr, p, ch = problem, problem.params, problem.channel
    g0 = pr.target_power * p.k0 / pr.comm_a
    # symbolic_gamma has refused any other channel model when the solver was built
    fixed = isinstance(ch, FixedProbabilityChannel)
    chan = [ch.attenuation(p), 0.0, 0.0, 0.0] if fixed else [p.mu_los, p.mu_nlos, ch.a, ch.b]
    head = [pr.scale, pr.snr_min, pr.d_h, pr.d_g, g0, *chan]
    return np.concatenate([head, pr.ground.ravel(), pr.radar_a, pr.weights])


def neighbour_pairs(points: Array, radius: float, most: int = NEIGHBOURS_PER_UAV) -> Pairs:
    """Pairs (i < j, sorted) of each point of ``points`` (M, 3) [m] with its ``most`` nearest others within ``radius``.

    The cap keeps the C3 rows (and the Hessian) O(M) where many UAVs heap together.
    """
    if len(points) < 2:
        return np.empty((0, 2), dtype=np.intp)
    k = min(most + 1, len(points))  # the nearest "neighbour" of a point is itself
    dist, idx = cKDTree(points).query(points, k=k, distance_upper_bound=radius)
    rows = np.repeat(np.arange(len(points)), k).reshape(len(points), k)
    keep = np.isfinite(dist) & (idx != rows)
    pairs = np.sort(np.column_stack([rows[keep], idx[keep]]), axis=1)
    return np.unique(pairs, axis=0).astype(np.intp).reshape(-1, 2)


def broken_pairs(problem: ReducedProblem, x: Array) -> Pairs:
    """Every pair (i < j) of the answer ``x`` breaking the (tightened) C3 row, by a k-d tree over all UAVs."""
    return close_pairs(problem.positions(x)[0], problem.d_g)[0]


class IpoptNlp:
    """One casadi/IPOPT solver of the reduced problem with C3 rows for ``pairs`` only, for any layout.

    Every number of the layout is a parameter (:func:`layout_constants`), so one solver serves a shape.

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
        x = ca.SX.sym("x", 3 * m + 3)
        par = ca.SX.sym("p", 1 + N_SCALARS + 5 * m)  # [objective scale, layout_constants(problem)]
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
        objective = -ca.sum2(weights * eta) * par[0]
        c1 = 1.0 - gamma - snr_min * d2**2 / radar_a
        c4 = (fbs[2] - q[2, :] - d_h) / ell
        rows = [c1.T, c4.T]
        if len(pairs):
            gap = q[:, pairs[:, 0].tolist()] - q[:, pairs[:, 1].tolist()]
            rows.append(((ca.sum1(gap**2) - d_g**2) / d_g**2).T)
        g = ca.vertcat(*rows)
        ipopt = {**IPOPT_OPTIONS, **(WARM_OPTIONS if warm else {}), "max_iter": max_iter}
        options = {"ipopt": ipopt, "print_time": False, "error_on_fail": False}
        self.solver = ca.nlpsol("p_reduced", "ipopt", {"x": x, "p": par, "f": objective, "g": g}, options)
        # A Dask worker runs tasks in threads: one call and the statistics it leaves must not interleave.
        self._lock = threading.Lock()

    def parameters(self, problem: ReducedProblem, x0: Array) -> Array:
        """The objective scale for a start at ``x0`` (the objective starts at -1, or 1 / (sum w A / d_g^4) where
        sum w eta <= 0 there), then :func:`layout_constants` of ``problem``."""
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
        b = problem.bounds
        x0 = np.clip(x0, b.lb, b.ub)
        warm = {} if multipliers is None else {"lam_g0": multipliers[0], "lam_x0": multipliers[1]}
        args = {"x0": x0, "p": self.parameters(problem, x0), "lbx": b.lb, "ubx": b.ub, "lbg": 0.0, "ubg": np.inf}
        with self._lock:
            sol = self.solver(**args, **warm)
            stats = self.solver.stats()
        if stats.get("return_status") in ("User_Requested_Stop", "NonIpopt_Exception_Thrown"):
            # casadi swallows an exception a signal handler raised inside IPOPT (Ctrl-C, SIGTERM)
            raise KeyboardInterrupt("IPOPT was interrupted")
        x = np.clip(np.asarray(sol["x"]).ravel(), b.lb, b.ub)
        return x, stats, (np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel())


def cached_nlp(channel: ChannelModel, m: int, pairs: Pairs, max_iter: int, warm: bool = False) -> IpoptNlp:
    """The :class:`IpoptNlp` of this shape, built on first use and kept for later layouts of the process.

    It gives bit for bit the answers of a fresh one: IPOPT keeps no state between calls.
    """
    key = (type(channel), m, np.ascontiguousarray(pairs, dtype=np.int64).tobytes(), max_iter, warm)
    with _CACHE_LOCK:
        nlp = _CACHE[key] = _CACHE.pop(key, None) or IpoptNlp(channel, m, pairs, max_iter, warm)  # now the newest
        if len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
        return nlp


class IpoptPolisher:
    """IPOPT on the reduced problem with lazy C3 rows, shared by every start of one optimum.

    A start's rows are the neighbour pairs (targets within ``neighbour_radius_m`` [m]) and every
    pair an earlier answer broke; a pair an answer breaks joins for good, and the start is solved
    again from that answer, in at most ``max_rounds`` solves of at most ``max_iter`` iterations each.
    """

    name = "ipopt"

    def __init__(self, problem: ReducedProblem, max_iter: int, neighbour_radius_m: float, max_rounds: int):
        self.problem, self.max_iter, self.max_rounds = problem, max_iter, max_rounds
        self.learned: Pairs = np.empty((0, 2), dtype=np.intp)  # pairs some answer broke
        self.base = neighbour_pairs(problem.ground, neighbour_radius_m)

    def polish(self, x0: Array) -> tuple[Array, dict[str, Any]]:
        """Solve from ``x0``, adding the broken pairs and solving again warm (:data:`WARM_OPTIONS`): the answer
        and its report."""
        pr = self.problem
        pairs = _union(self.base, self.learned)
        x, iterations, rounds, added, lam = x0, 0, 0, 0, None
        while True:
            nlp = cached_nlp(pr.channel, pr.m, pairs, self.max_iter, lam is not None)
            x, stats, lam = nlp.solve(pr, x, lam)
            iterations, rounds = iterations + int(stats.get("iter_count", 0)), rounds + 1
            new = missing_pairs(broken_pairs(pr, x), pairs, pr.m)
            # Pairs broken by a failed solve (iteration limit, local infeasibility) say little; stop there.
            if len(new) == 0 or rounds >= self.max_rounds or stats.get("return_status") not in SOLVED:
                break
            grown = _union(pairs, new)
            lam = (_expand_rows(lam[0], pr.m, pairs, grown), lam[1])
            pairs, self.learned = grown, _union(self.learned, new)
            added += len(new)
        report = {"nlp_solver": "ipopt", "ipopt_status": str(stats.get("return_status", "")), "nit": iterations}
        return x, {**report, "pair_rounds": rounds, "pairs_watched": len(pairs), "lazy_pairs_added": added}


def _expand_rows(lam_g: Array, m: int, old: Pairs, new: Pairs) -> Array:
    """Row multipliers (C1 (M), FBS margin (M), C3 per pair) for pairs ``new`` (those of ``old`` and more)."""
    out = np.zeros(2 * m + len(new))
    out[: 2 * m] = lam_g[: 2 * m]
    out[2 * m + np.searchsorted(new[:, 0] * m + new[:, 1], old[:, 0] * m + old[:, 1])] = lam_g[2 * m :]
    return out


def _union(a: Pairs, b: Pairs) -> Pairs:
    """Sorted unique rows of both pair lists."""
    return np.unique(np.vstack([a, b]), axis=0).astype(np.intp).reshape(-1, 2)


__all__ = ["IpoptNlp", "IpoptPolisher", "broken_pairs", "cached_nlp", "layout_constants", "neighbour_pairs"]
