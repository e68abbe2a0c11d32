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
* C3 rows exist only for *neighbour* pairs, found with a k-d tree
  (:func:`neighbour_pairs`); :class:`IpoptPolisher` checks every pair of
  the answer and adds any pair that breaks C3 (lazy constraints), then
  solves again from there, so the answer is exact.

Every answer is audited afterwards by :func:`uavjrc.evaluation.evaluate`
(the caller, :class:`uavjrc.solvers.optimal.Optimal`, does so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..channel import ChannelModel, ElevationAngleChannel, FixedProbabilityChannel
from ..errors import InputError
from ..evaluation import close_pairs
from ..params import Params
from .nlp import ReducedProblem

Array = NDArray[np.float64]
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
    "mu_strategy": "adaptive",
    "linear_solver": "mumps",
}


def symbolic_gain(channel: ChannelModel, delta: ca.SX, params: Params) -> ca.SX:
    """The channel gain h (1, M) for offsets ``delta`` (3, M) [m] as a casadi expression.

    Raises
    ------
    InputError
        For a channel model with no symbolic form here (use ``nlp_solver=slsqp``).
    """
    d2 = ca.sum1(delta**2)
    if isinstance(channel, FixedProbabilityChannel):
        return 1.0 / (params.k0 * channel.attenuation(params) * d2)
    if isinstance(channel, ElevationAngleChannel):
        dz = ca.fabs(delta[2, :])
        horiz = ca.sqrt(delta[0, :] ** 2 + delta[1, :] ** 2 + ELEVATION_SMOOTHING_M**2)
        theta = ca.atan2(dz, horiz) * (180.0 / math.pi)
        xi = 1.0 / (1.0 + channel.a * ca.exp(-channel.b * (theta - channel.a)))
        atten = xi * params.mu_los + (1.0 - xi) * params.mu_nlos
        return 1.0 / (params.k0 * d2 * atten)
    raise InputError(
        f"channel {channel.name!r} has no symbolic form for IPOPT; use --set nlp_solver=slsqp", None, "nlp_solver"
    )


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
    """One casadi/IPOPT solver of the reduced problem with C3 rows for ``pairs`` only.

    Parameters
    ----------
    problem : ReducedProblem
        Constants, bounds and scaling (its own C3 pairs are ignored).
    pairs : ndarray (K, 2)
        The UAV pairs that get a C3 row.
    max_iter : int
        Most IPOPT iterations.
    """

    def __init__(self, problem: ReducedProblem, pairs: Pairs, max_iter: int):
        pr, m = problem, problem.m
        self.pairs = pairs
        x = ca.SX.sym("x", pr.n)
        q = ca.reshape(x[: 3 * m], 3, m) * pr.scale  # column k is UAV k [m]
        fbs = x[3 * m :] * pr.scale
        h = symbolic_gain(pr.channel, q - ca.repmat(fbs, 1, m), pr.params)
        gamma = pr.target_power / (pr.comm_a * h)
        offset = q - ca.DM(pr.ground.T)
        d2 = ca.sum1(offset**2)
        radar_a = ca.DM(pr.radar_a).T
        eta = (1.0 - gamma) * radar_a / d2**2
        weights = ca.DM(pr.weights).T
        self.s_ref = float(pr.weights @ pr.radar_a) / pr.params.d_g_m**4
        self.total = ca.Function("total", [x], [ca.sum2(weights * eta)])
        scale = ca.SX.sym("scale")  # 1 / (sum w eta at the start), so that the objective starts at -1
        objective = -ca.sum2(weights * eta) * scale
        c1 = 1.0 - gamma - pr.snr_min * d2**2 / radar_a
        c4 = (fbs[2] - q[2, :] - pr.d_h) / pr.scale
        rows = [c1.T, c4.T]
        if len(pairs):
            gap = q[:, pairs[:, 0].tolist()] - q[:, pairs[:, 1].tolist()]
            rows.append(((ca.sum1(gap**2) - pr.d_g**2) / pr.d_g**2).T)
        g = ca.vertcat(*rows)
        self.n_con = g.shape[0]
        options = {"ipopt": {**IPOPT_OPTIONS, "max_iter": max_iter}, "print_time": False, "error_on_fail": False}
        self.solver = ca.nlpsol("p_reduced", "ipopt", {"x": x, "p": scale, "f": objective, "g": g}, options)
        b = pr.bounds()
        self.lb, self.ub = b.lb, b.ub

    def solve(self, x0: Array) -> tuple[Array, dict[str, Any]]:
        """IPOPT from ``x0`` (clipped to the box); the answer (clipped to the box) and IPOPT's statistics."""
        x0 = np.clip(x0, self.lb, self.ub)
        total = float(self.total(x0))
        scale = 1.0 / total if total > 0 and math.isfinite(total) else 1.0 / self.s_ref
        sol = self.solver(x0=x0, p=scale, lbx=self.lb, ubx=self.ub, lbg=0.0, ubg=np.inf)
        stats = self.solver.stats()
        if stats.get("return_status") in ("User_Requested_Stop", "NonIpopt_Exception_Thrown"):
            # casadi swallows an exception a signal handler raised inside IPOPT (Ctrl-C, SIGTERM) and
            # returns; passing it on stops the multi-start, as the signal meant
            raise KeyboardInterrupt("IPOPT was interrupted")
        x = np.clip(np.asarray(sol["x"]).ravel(), self.lb, self.ub)
        return x, stats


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

    A start's C3 rows are its neighbour pairs -- those within
    ``neighbour_radius_m`` of each other in the start layout or at their
    targets -- plus every pair an earlier answer broke. A pair that breaks C3
    in an answer joins for good, and the start is solved again from its
    answer. Solvers are cached by their pair set.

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
        self._solvers: dict[bytes, IpoptNlp] = {}

    def nlp(self, pairs: Pairs, max_iter: int) -> IpoptNlp:
        """The (cached) solver with C3 rows for ``pairs`` and at most ``max_iter`` iterations."""
        key = np.ascontiguousarray(pairs, dtype=np.int64).tobytes() + max_iter.to_bytes(8, "little")
        if key not in self._solvers:
            self._solvers[key] = IpoptNlp(self.problem, pairs, max_iter)
        return self._solvers[key]

    def polish(self, x0: Array, max_iter: int | None = None) -> tuple[Array, LazyOutcome]:
        """Solve from ``x0``; while the answer breaks C3 for a pair without a row, add it and solve again.

        ``max_iter`` (default: the polisher's) bounds the IPOPT iterations of each solve.
        """
        pr = self.problem
        pairs = _union(neighbour_pairs([pr.positions(x0)[0], pr.ground], self.radius), self.learned)
        x, iterations, rounds, added = x0, 0, 0, 0
        while True:
            x, stats = self.nlp(pairs, max_iter or self.max_iter).solve(x)
            iterations, rounds = iterations + int(stats.get("iter_count", 0)), rounds + 1
            new = _missing(broken_pairs(pr, x), pairs)
            # Pairs broken by a failed solve (iteration limit, local infeasibility) say little; stop there.
            if len(new) == 0 or rounds >= self.max_rounds or stats.get("return_status") not in SOLVED:
                break
            pairs, self.learned = _union(pairs, new), _union(self.learned, new)
            added += len(new)
        status, success = str(stats.get("return_status", "")), bool(stats.get("success", False))
        return x, LazyOutcome(status, success, iterations, rounds, len(pairs), added)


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


__all__ = ["IpoptNlp", "IpoptPolisher", "LazyOutcome", "broken_pairs", "neighbour_pairs", "symbolic_gain"]
