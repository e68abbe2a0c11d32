"""Problem P as a smooth NLP with exact derivatives, and SLSQP on it, for :mod:`uavjrc.solvers.optimal`.

Both formulations scale positions by ``l = H_max``, minimise ``-log(sum_m w_m eta_m)`` and bound
H_m >= d_g (with only C7 the objective is unbounded); derivations in docs/baselines.md (the optimum).
"""

from __future__ import annotations

import copy
import math
import warnings
from functools import cached_property
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import Bounds, minimize

from ..core import model
from ..core.channel import ChannelModel
from ..core.numeric import Array
from ..core.system import close_pairs
from ..scenario.scenario import Scenario

Pairs = NDArray[np.intp]
#: Upper bound of gamma in the full formulation: C1 needs radar power, and log(1 - gamma) must stay finite.
GAMMA_MAX = 1.0 - 1e-9
#: An answer missing the scaled rows by less than this is a near miss (the optimum then re-runs stricter).
NEAR_FEASIBLE = 1e-2
#: SLSQP's C3 rows start with the pairs closer than this many d_g at the start ...
WATCH_D_G = 4.0
#: ... and take in any pair an answer brings closer than this many d_g (then SLSQP runs again) ...
NEAR_D_G = 2.0
#: ... in at most this many runs per start.
PAIR_ROUNDS = 4


class _Layout:
    """Constants, bounds and the position-only rows shared by both formulations.

    Parameters
    ----------
    scenario : Scenario
    channel : ChannelModel
    margin : float
        Relative tightening of C1 (eta_min), C2 (R_min), C3 (d_g) and the FBS margin (d_h + margin H_max).
    """

    #: Constraint rows per UAV besides C3 (C1 and the FBS margin, plus C2 in the full form).
    rows_per_uav = 2
    #: Whether gamma (M) is a variable, between the UAV and the FBS coordinates.
    has_gamma = False

    def __init__(self, scenario: Scenario, channel: ChannelModel, margin: float = 0.0):
        p = scenario.params
        self.params, self.channel = p, channel
        self.m = m = scenario.n_targets
        self.n = (4 if self.has_gamma else 3) * m + 3
        self.scale = p.h_max_m
        self.ground = np.column_stack([scenario.targets, np.zeros(m)])
        self.weights = scenario.weights
        self.radar_a = p.p_total_w * model.radar_constant(scenario.rcs, p)  # eta = (1 - gamma) radar_a / d^4
        self.snr_min = p.snr_min * (1.0 + margin)
        self.comm_a = p.p_total_w * p.gain_uav_tx * p.gain_fbs_rx  # S = gamma comm_a h
        self.psi = math.expm1(p.rate_min_bps * (1.0 + margin) / p.bandwidth_comm_hz * math.log(2.0))
        self.noise = p.comm_noise_w
        self.d_g = p.d_g_m * (1.0 + margin)
        self.d_h = p.d_h_m + margin * p.h_max_m
        self.pair_i, self.pair_j = np.triu_indices(m, 1)  # C3 rows: every pair unless restricted
        self.rows = np.arange(m)
        self.cols_q = 3 * self.rows[:, None] + np.arange(3)[None, :]  # (M, 3) column of each UAV coordinate

    @property
    def n_con(self) -> int:
        """Number of constraint rows."""
        return self.rows_per_uav * self.m + len(self.pair_i)

    def restrict_pairs(self, pairs: Pairs) -> Self:
        """A copy whose C3 rows cover only ``pairs`` (K, 2), each ``i < j`` (the caller checks the others)."""
        new = copy.copy(self)
        new.pair_i, new.pair_j = pairs[:, 0].copy(), pairs[:, 1].copy()
        return new

    def positions(self, x: Array) -> tuple[Array, Array]:
        """UAV positions (M, 3) [m] and the FBS (3,) [m] from the scaled vector."""
        m = self.m
        return x[: 3 * m].reshape(m, 3) * self.scale, x[-3:] * self.scale

    def encode(self, uavs: Array, gamma: Array | None, fbs: Array) -> Array:
        """The scaled vector from positions [m], gamma (ignored unless a variable) and FBS [m]."""
        middle = gamma if self.has_gamma else []
        return np.concatenate([np.ravel(uavs) / self.scale, middle, np.ravel(fbs) / self.scale])

    @cached_property
    def bounds(self) -> Bounds:
        """C5/C6 box, d_g <= H_m <= H_max - d_h, d_g + d_h <= H_h <= H_max (0 <= gamma <= GAMMA_MAX), scaled."""
        p, m, ell = self.params, self.m, self.scale
        h_hi = max(p.h_max_m - p.d_h_m, 0.0)
        h_lo = min(p.d_g_m, h_hi)
        n_gamma = m if self.has_gamma else 0
        lo = [np.tile([p.x_min_m, p.y_min_m, h_lo], m) / ell, np.zeros(n_gamma)]
        hi = [np.tile([p.x_max_m, p.y_max_m, h_hi], m) / ell, np.full(n_gamma, GAMMA_MAX)]
        lo.append(np.array([p.x_min_m, p.y_min_m, min(h_lo + p.d_h_m, p.h_max_m)]) / ell)
        hi.append(np.array([p.x_max_m, p.y_max_m, p.h_max_m]) / ell)
        return Bounds(np.concatenate(lo), np.concatenate(hi))

    def radar(self, q: Array, gamma: Array) -> tuple[Array, Array, Array]:
        """Offsets of the UAVs to their targets (M, 3) [m], d_mn^2 [m^2] and eta (M,)."""
        offset = q - self.ground
        d2 = np.einsum("ij,ij->i", offset, offset)
        return offset, d2, (1.0 - gamma) * self.radar_a / (d2 * d2)

    def separation_and_margin(self, q: Array, fbs: Array) -> tuple[Array, Array]:
        """C3 rows (one per pair) and FBS-margin rows (one per UAV), each >= 0 when met."""
        gap = q[self.pair_i] - q[self.pair_j]
        c3 = (np.einsum("ij,ij->i", gap, gap) - self.d_g**2) / self.d_g**2
        c4 = (fbs[2] - q[:, 2] - self.d_h) / self.scale
        return c3, c4

    def separation_and_margin_jac(self, q: Array, jac: Array, row0: int, col_fbs_z: int) -> None:
        """Write the C3 and FBS-margin Jacobian rows (scaled variables) into ``jac`` from ``row0``."""
        k = len(self.pair_i)
        prow = row0 + np.arange(k)
        dgap = 2.0 * (q[self.pair_i] - q[self.pair_j]) / self.d_g**2 * self.scale
        jac[prow[:, None], self.cols_q[self.pair_i]] = dgap
        jac[prow[:, None], self.cols_q[self.pair_j]] = -dgap
        mrow = row0 + k + self.rows
        jac[mrow, self.cols_q[:, 2]] = -1.0
        jac[mrow, col_fbs_z] = 1.0


class FullProblem(_Layout):
    """Problem P over ``x = [q / l (M*3), gamma (M), L / l (3)]``.

    Rows: C1 as ``log eta_m - log eta_min``, C2 as ``[S_m (1 + Psi) - Psi (sum_u S_u + N)] / (Psi N)``
    (S_m the received comms power, N the noise), C3 and the FBS margin.
    """

    rows_per_uav = 3
    has_gamma = True

    def decode(self, x: Array) -> tuple[Array, Array, Array]:
        """UAV positions (M, 3) [m], gamma (M,), FBS (3,) [m] from the scaled vector."""
        q, fbs = self.positions(x)
        return q, x[3 * self.m : 4 * self.m], fbs

    def objective(self, x: Array) -> float:
        """-log(sum_m w_m eta_m)."""
        q, gamma, _ = self.decode(x)
        return -math.log(float(self.weights @ self.radar(q, gamma)[2]))

    def objective_grad(self, x: Array) -> Array:
        """Exact gradient of :meth:`objective` in scaled variables."""
        q, gamma, _ = self.decode(x)
        offset, d2, eta = self.radar(q, gamma)
        total = float(self.weights @ eta)
        grad = np.zeros(self.n)
        # d eta / d q = -4 eta (q - t) / d^2 ;  d eta / d gamma = -radar_a / d^4
        grad[: 3 * self.m] = (4.0 * (self.weights * eta / d2)[:, None] * offset).ravel() * self.scale / total
        grad[3 * self.m : 4 * self.m] = self.weights * self.radar_a / (d2 * d2) / total
        return grad

    def constraints(self, x: Array) -> Array:
        """C1 (M), C2 (M), C3 (pairs), FBS margin (M); each >= 0 when met."""
        q, gamma, fbs = self.decode(x)
        d2 = self.radar(q, gamma)[1]
        c1 = np.log1p(-gamma) + np.log(self.radar_a / self.snr_min) - 2.0 * np.log(d2)
        s = gamma * self.comm_a * self.channel.gain(q - fbs, self.params)
        c2 = (s * (1.0 + self.psi) - self.psi * (s.sum() + self.noise)) / (self.psi * self.noise)
        return np.concatenate([c1, c2, *self.separation_and_margin(q, fbs)])

    def jacobian(self, x: Array) -> Array:
        """Exact Jacobian of :meth:`constraints`, dense (n_con, n), in scaled variables."""
        m, ell, rows, cols_q = self.m, self.scale, self.rows, self.cols_q
        q, gamma, fbs = self.decode(x)
        offset, d2, _ = self.radar(q, gamma)
        jac = np.zeros((self.n_con, self.n))
        col_g = 3 * m + rows
        col_l = 4 * m + np.arange(3)
        # C1: d/dq = -4 (q - t) / d^2, d/dgamma = -1 / (1 - gamma)
        jac[rows[:, None], cols_q] = -4.0 * offset / d2[:, None] * ell
        jac[rows, col_g] = -1.0 / (1.0 - gamma)
        # C2: c2_m = alpha S_m - beta sum_u S_u - 1, so J = alpha J_S - beta 1 (sum_u J_S[u]).
        h, dh = self.channel.gain_grad(q - fbs, self.params)
        js = np.zeros((m, self.n))
        js[rows[:, None], cols_q] = (gamma * self.comm_a)[:, None] * dh * ell
        js[rows, col_g] = self.comm_a * h
        js[:, col_l] = -(gamma * self.comm_a)[:, None] * dh * ell  # the gain depends on q - L only
        alpha, beta = (1.0 + self.psi) / (self.psi * self.noise), 1.0 / self.noise
        jac[m : 2 * m] = alpha * js - beta * js.sum(axis=0)[None, :]
        self.separation_and_margin_jac(q, jac, 2 * m, col_l[2])
        return jac

    def violation(self, x: Array) -> float:
        """Total amount by which ``x`` breaks the scaled constraints and bounds (0 when feasible)."""
        b = self.bounds
        out_of_box = float(np.maximum(b.lb - x, 0.0).sum() + np.maximum(x - b.ub, 0.0).sum())
        with np.errstate(divide="ignore", invalid="ignore"):
            g = self.constraints(np.clip(x, b.lb, b.ub))
        shortfall = np.nan_to_num(np.maximum(-g, 0.0), nan=np.inf, posinf=np.inf)
        return float(shortfall.sum()) + out_of_box


class ReducedProblem(_Layout):
    """Problem P over positions only, ``x = [q / l (M*3), L / l (3)]``, gamma = gamma*(q, L).

    gamma*_m = P* / (p_t g^T g_h^R h_m), P* = Psi N / (1 - (M - 1) Psi) the received power each UAV
    needs for R_min. Rows: C1 as ``1 - gamma*_m - eta_min d_mn^4 / (p_t c_m)``, C3, the FBS margin.

    Raises
    ------
    ValueError
        When no power split can give every UAV R_min, (M - 1) Psi_min >= 1, whatever the positions.
    """

    def __init__(self, scenario: Scenario, channel: ChannelModel, margin: float = 0.0):
        super().__init__(scenario, channel, margin)
        share = 1.0 - (self.m - 1) * self.psi
        if share <= 0:
            raise ValueError(
                f"{self.m} UAVs cannot all reach R_min on one shared channel: (M - 1) Psi_min = "
                f"{(self.m - 1) * self.psi:.4g} >= 1; lower rate_min_bps or use fewer targets"
            )
        self.target_power = self.psi * self.noise / share  # P*, the same received power for every UAV [W]

    def decode(self, x: Array) -> tuple[Array, Array, Array]:
        """UAV positions (M, 3) [m], the optimal gamma* (M,) and the FBS (3,) [m]."""
        q, fbs = self.positions(x)
        return q, np.clip(self.gamma(q, fbs), 0.0, 1.0), fbs

    def gamma(self, q: Array, fbs: Array) -> Array:
        """gamma*_m = P* / (p_t g^T g_h^R h_m): the least power split meeting C2 for every UAV."""
        return self.target_power / (self.comm_a * self.channel.gain(q - fbs, self.params))

    def _terms(self, x: Array) -> tuple[Array, Array, Array, Array, Array, Array]:
        """Offsets to targets, d_mn^2, gamma*, d gamma*/d q (M, 3), eta, positions."""
        q, fbs = self.positions(x)
        h, dh = self.channel.gain_grad(q - fbs, self.params)
        gamma = self.target_power / (self.comm_a * h)
        dgamma = -(gamma / h)[:, None] * dh  # d gamma*/d q_m; d gamma*/d L is its negative
        offset, d2, eta = self.radar(q, gamma)
        return offset, d2, gamma, dgamma, eta, q

    def objective(self, x: Array) -> float:
        """-log(sum_m w_m eta_m), or +inf-like where no radar power is left (gamma* >= 1)."""
        total = float(self.weights @ self._terms(x)[4])
        return -math.log(total) if total > 0 else 1e3 - total

    def objective_grad(self, x: Array) -> Array:
        """Exact gradient of :meth:`objective` in scaled variables."""
        offset, d2, _, dgamma, eta, _ = self._terms(x)
        total = float(self.weights @ eta)
        # d eta/d q = -(A / d^4) d gamma*/d q - 4 eta (q - t) / d^2 ;  d eta/d L = (A / d^4) d gamma*/d q
        weight = self.weights * self.radar_a / (d2 * d2)
        d_eta_q = -weight[:, None] * dgamma - 4.0 * (self.weights * eta / d2)[:, None] * offset
        d_eta_l = (weight[:, None] * dgamma).sum(axis=0)
        scale = -self.scale / total if total > 0 else -self.scale
        return np.concatenate([d_eta_q.ravel(), d_eta_l]) * scale

    def constraints(self, x: Array) -> Array:
        """C1 (M), C3 (pairs), FBS margin (M); each >= 0 when met."""
        _, d2, gamma, _, _, q = self._terms(x)
        c1 = 1.0 - gamma - self.snr_min * d2 * d2 / self.radar_a
        return np.concatenate([c1, *self.separation_and_margin(q, self.positions(x)[1])])

    def jacobian(self, x: Array) -> Array:
        """Exact Jacobian of :meth:`constraints`, dense (n_con, n), in scaled variables."""
        m, ell, rows, cols_q = self.m, self.scale, self.rows, self.cols_q
        offset, d2, _, dgamma, _, q = self._terms(x)
        jac = np.zeros((self.n_con, self.n))
        col_l = 3 * m + np.arange(3)
        # C1: d/dq = -d gamma*/dq - 4 eta_min d^2 (q - t) / A ;  d/dL = +d gamma*/dq
        jac[rows[:, None], cols_q] = (-dgamma - 4.0 * (self.snr_min * d2 / self.radar_a)[:, None] * offset) * ell
        jac[rows[:, None], col_l[None, :]] = dgamma * ell
        self.separation_and_margin_jac(q, jac, m, col_l[2])
        return jac


class SlsqpPolisher:
    """scipy's SLSQP on either formulation, with C3 rows for the pairs near enough to matter.

    Up to ``all_pairs_max`` pairs every pair has a row; beyond, the pairs within ``WATCH_D_G`` d_g at
    the start (rows make SLSQP's dense steps dearer), and a pair an answer brings within ``NEAR_D_G``
    d_g joins before SLSQP runs again. Parameters: as :class:`uavjrc.solvers.optimal.OptimalOptions`.
    """

    name = "slsqp"

    def __init__(self, problem: FullProblem | ReducedProblem, max_iter: int, ftol: float, all_pairs_max: int):
        self.problem, self.options = problem, {"maxiter": max_iter, "ftol": ftol}
        self.all_pairs = problem.m * (problem.m - 1) // 2 <= all_pairs_max

    def polish(self, x0: Array) -> tuple[Array, dict[str, Any]]:
        """Solve from ``x0`` (clipped to the box); the answer and SLSQP's report."""
        pr_all, m = self.problem, self.problem.m
        b, d_g = pr_all.bounds, pr_all.params.d_g_m
        x = np.clip(x0, b.lb, b.ub)
        watched = np.column_stack(np.triu_indices(m, 1))
        if not self.all_pairs:
            watched = close_pairs(pr_all.positions(x0)[0], WATCH_D_G * d_g)[0]
        nit, rounds = 0, 0
        while True:  # a few rounds at most: each adds pairs, never removes
            pr = pr_all.restrict_pairs(watched)
            res = self._run(pr, x)
            nit, rounds = nit + int(res.nit), rounds + 1
            x = np.clip(res.x, b.lb, b.ub) if np.all(np.isfinite(res.x)) else x
            new = missing_pairs(close_pairs(pr_all.positions(x)[0], NEAR_D_G * d_g)[0], watched, m)
            with np.errstate(divide="ignore", invalid="ignore"):
                missed = not np.all(pr.constraints(x) >= -NEAR_FEASIBLE)
            # No new pair, or SLSQP could not even meet the watched rows: more rows will not help.
            if len(new) == 0 or missed or rounds >= PAIR_ROUNDS:
                break
            watched = np.vstack([watched, new])
        report = {"slsqp_status": int(res.status), "slsqp_message": str(res.message), "nit": nit}
        return x, {**report, "pair_rounds": rounds, "pairs_watched": len(watched)}

    def _run(self, pr: FullProblem | ReducedProblem, x0: Array) -> Any:
        """One SLSQP run of ``pr`` from ``x0`` (scipy's ``OptimizeResult``)."""
        cache: dict[str, Any] = {}

        def jac(x: Array) -> Array:  # SLSQP asks for it after the values at the same x; compute once
            if cache.get("x") is None or not np.array_equal(cache["x"], x):
                cache["x"], cache["jac"] = x.copy(), pr.jacobian(x)
            return cache["jac"]

        with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # SLSQP may probe points where a log is undefined; it then backtracks on its own.
            warnings.simplefilter("ignore", RuntimeWarning)
            constraints = [{"type": "ineq", "fun": pr.constraints, "jac": jac}]
            return minimize(
                pr.objective,
                x0,
                jac=pr.objective_grad,
                method="SLSQP",
                bounds=pr.bounds,
                constraints=constraints,
                options=self.options,
            )


def missing_pairs(candidates: Pairs, present: Pairs, m: int) -> Pairs:
    """Rows of ``candidates`` (i < j, sorted) not in ``present``, among ``m`` UAVs."""
    have = present[:, 0] * m + present[:, 1]
    return candidates[~np.isin(candidates[:, 0] * m + candidates[:, 1], have)]


__all__ = ["GAMMA_MAX", "FullProblem", "Pairs", "ReducedProblem", "SlsqpPolisher", "missing_pairs"]
