"""A centralised reference for problem P: every UAV position, power split and the FBS at once.

Problem P (SPEC section 2) is solved as one smooth nonlinear programme with
scipy's SLSQP and exact analytic gradients:

* maximise sum_m w_m eta_m, as minimising ``-log(sum_m w_m eta_m)`` (scale-free);
* C1 as ``log eta_m - log eta_min >= 0``;
* C2 as ``[S_m (1 + Psi_min) - Psi_min (sum_u S_u + N)] / (Psi_min N) >= 0``,
  S_m the received comms power at the FBS and N the noise, so a UAV on R_min
  gives 0 and the scale is one noise-limited link;
* C3 as ``(|q_m - q_m'|^2 - d_g^2) / d_g^2 >= 0`` for every pair;
* the FBS margin as ``(H_h - H_m - d_h) / l >= 0``;
* the box (C5, C6), heights, and gamma in [0, 1) (C8) as bounds.

Positions enter the solver in units of ``l = H_max``, so that every variable
is of order one.

Decision (also in docs/baselines.md): with only 0 < H_m (C7) the objective is
unbounded -- eta_m grows as d_mn^-4 while a UAV descends onto its target --
so the optimum bounds UAV heights to H_m >= d_g, the paper's start height
and safe distance; every other method stays at or above d_g too. gamma = 1
leaves no radar power, which C1 excludes anyway; the bound is 1 - 1e-9 so
that log(1 - gamma) stays finite.

SLSQP finds local optima, so the solver runs from several starts: the
answers of DJRC, ORFC and FROC, and ``starts`` seeded random layouts. Each
start and each polished answer is audited independently by
:func:`uavjrc.evaluation.evaluate`, and the best feasible one is kept (a
feasible start is a candidate too, so the optimum is never worse than a
feasible baseline). C1, C2, C3 and the FBS margin are tightened by the
relative ``margin`` so that SLSQP's own tolerance does not fail the audit.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, field_validator
from scipy.optimize import Bounds, minimize

from .. import model
from ..channel import ChannelModel
from ..evaluation import Deployment, evaluate
from ..result import History, SolveResult, summarise_violations
from ..scenario import Scenario
from . import register, solve
from .common import SolverOptions

Array = NDArray[np.float64]
#: Upper bound of gamma: C1 needs radar power, and log(1 - gamma) must stay finite.
GAMMA_MAX = 1.0 - 1e-9
SEED_METHODS = ("djrc", "orfc", "froc")
#: A polished answer violating the scaled constraints by less than this gets a stricter second run.
NEAR_FEASIBLE = 1e-2


class OptimalOptions(SolverOptions):
    """Options of the centralised optimum (defaults chosen here)."""

    starts: int = Field(4, ge=0, description="seeded random starts, on top of the seed methods' answers")
    seed: int = Field(0, description="seed of the random starts (numpy PCG64)")
    seed_methods: tuple[str, ...] = Field(SEED_METHODS, description="methods whose answers are starts")
    max_iter: int = Field(300, ge=1, description="most SLSQP iterations per start")
    ftol: float = Field(1e-10, gt=0, description="SLSQP tolerance on the objective -log(sum w eta)")
    margin: float = Field(1e-7, ge=0, lt=1e-2, description="relative tightening of C1, C2, C3 and the FBS margin")

    @field_validator("seed_methods", mode="before")
    @classmethod
    def _split(cls, value: Any) -> Any:
        """Accept ``'djrc,orfc'`` (as ``--set seed_methods=djrc,orfc`` gives) as well as a list."""
        if isinstance(value, str):
            return tuple(m.strip() for m in value.split(",") if m.strip())
        return value

    @field_validator("seed_methods")
    @classmethod
    def _known(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        unknown = [m for m in value if m not in SEED_METHODS]
        if unknown:
            raise ValueError(f"unknown seed method {unknown[0]!r}; choose from {', '.join(SEED_METHODS)}")
        return value


# --- problem P as a smooth NLP ------------------------------------------------------------


class ProblemP:
    """Objective, constraints and their exact derivatives in scaled variables.

    The variable vector is ``x = [q (M*3) / l, gamma (M), L (3) / l]``, with
    ``l`` = H_max [m]; :meth:`unpack` and :meth:`pack` convert.

    Parameters
    ----------
    scenario : Scenario
    channel : ChannelModel
    margin : float
        Relative tightening of C1, C2, C3 and the FBS margin (0 for the
        untightened problem used to measure violations).
    """

    def __init__(self, scenario: Scenario, channel: ChannelModel, margin: float = 0.0):
        p = scenario.params
        self.params, self.channel = p, channel
        self.m = m = scenario.n_targets
        self.n = 4 * m + 3
        self.scale = p.h_max_m
        self.ground = np.column_stack([scenario.targets, np.zeros(m)])
        self.weights = scenario.weights
        self.radar_a = p.p_total_w * model.radar_constant(scenario.rcs, p)  # eta = (1 - gamma) radar_a / d^4
        self.log_snr_min = math.log(p.snr_min * (1.0 + margin))
        self.comm_a = p.p_total_w * p.gain_uav_tx * p.gain_fbs_rx  # S = gamma comm_a h
        self.psi = math.expm1(p.rate_min_bps * (1.0 + margin) / p.bandwidth_comm_hz * math.log(2.0))
        self.noise = p.comm_noise_w
        self.d_g = p.d_g_m * (1.0 + margin)
        self.d_h = p.d_h_m + margin * p.h_max_m
        self.pair_i, self.pair_j = np.triu_indices(m, 1)
        self.n_con = 3 * m + len(self.pair_i)

    # --- variables -------------------------------------------------------------------
    def unpack(self, x: Array) -> tuple[Array, Array, Array]:
        """UAV positions (M, 3) [m], gamma (M,), FBS (3,) [m] from the scaled vector."""
        m = self.m
        return x[: 3 * m].reshape(m, 3) * self.scale, x[3 * m : 4 * m], x[4 * m :] * self.scale

    def pack(self, uavs: Array, gamma: Array, fbs: Array) -> Array:
        """The scaled vector from positions [m], gamma and FBS [m]."""
        return np.concatenate([np.ravel(uavs) / self.scale, gamma, np.ravel(fbs) / self.scale])

    def bounds(self) -> Bounds:
        """Box C5/C6, heights d_g <= H_m <= H_max - d_h, d_g + d_h <= H_h <= H_max, 0 <= gamma <= 1 - 1e-9."""
        p, m = self.params, self.m
        h_hi = max(p.h_max_m - p.d_h_m, 0.0)
        h_lo = min(p.d_g_m, h_hi)
        uav_lo = np.tile([p.x_min_m, p.y_min_m, h_lo], m)
        uav_hi = np.tile([p.x_max_m, p.y_max_m, h_hi], m)
        fbs_lo = np.array([p.x_min_m, p.y_min_m, min(h_lo + p.d_h_m, p.h_max_m)])
        fbs_hi = np.array([p.x_max_m, p.y_max_m, p.h_max_m])
        lo = np.concatenate([uav_lo / self.scale, np.zeros(m), fbs_lo / self.scale])
        hi = np.concatenate([uav_hi / self.scale, np.full(m, GAMMA_MAX), fbs_hi / self.scale])
        return Bounds(lo, hi)

    # --- objective ----------------------------------------------------------------------
    def _radar(self, x: Array) -> tuple[Array, Array, Array, Array]:
        q, gamma, _ = self.unpack(x)
        offset = q - self.ground
        d2 = np.einsum("ij,ij->i", offset, offset)
        eta = (1.0 - gamma) * self.radar_a / (d2 * d2)
        return offset, d2, eta, gamma

    def objective(self, x: Array) -> float:
        """-log(sum_m w_m eta_m)."""
        _, _, eta, _ = self._radar(x)
        return -math.log(float(self.weights @ eta))

    def objective_grad(self, x: Array) -> Array:
        """Exact gradient of :meth:`objective` in scaled variables."""
        offset, d2, eta, gamma = self._radar(x)
        total = float(self.weights @ eta)
        grad = np.zeros(self.n)
        # d eta / d q = -4 eta (q - t) / d^2 ;  d eta / d gamma = -radar_a / d^4
        grad[: 3 * self.m] = (4.0 * (self.weights * eta / d2)[:, None] * offset).ravel() * self.scale / total
        grad[3 * self.m : 4 * self.m] = self.weights * self.radar_a / (d2 * d2) / total
        return grad

    # --- constraints --------------------------------------------------------------------
    def constraints(self, x: Array) -> Array:
        """All inequality constraints, each >= 0 when met: C1 (M), C2 (M), C3 (pairs), FBS margin (M)."""
        q, gamma, fbs = self.unpack(x)
        _, d2, _, _ = self._radar(x)
        c1 = np.log1p(-gamma) + np.log(self.radar_a) - self.log_snr_min - 2.0 * np.log(d2)
        s = gamma * self.comm_a * self.channel.gain(q - fbs, self.params)
        c2 = (s * (1.0 + self.psi) - self.psi * (s.sum() + self.noise)) / (self.psi * self.noise)
        gap = q[self.pair_i] - q[self.pair_j]
        c3 = (np.einsum("ij,ij->i", gap, gap) - self.d_g**2) / self.d_g**2
        c4 = (fbs[2] - q[:, 2] - self.d_h) / self.scale
        return np.concatenate([c1, c2, c3, c4])

    def jacobian(self, x: Array) -> Array:
        """Exact Jacobian of :meth:`constraints`, dense (n_con, n), in scaled variables."""
        m, ell = self.m, self.scale
        q, gamma, fbs = self.unpack(x)
        offset, d2, _, _ = self._radar(x)
        jac = np.zeros((self.n_con, self.n))
        rows = np.arange(m)
        cols_q = 3 * rows[:, None] + np.arange(3)[None, :]  # (M, 3) column of each UAV coordinate
        col_g = 3 * m + rows
        col_l = 4 * m + np.arange(3)

        # C1: d/dq = -4 (q - t) / d^2, d/dgamma = -1 / (1 - gamma)
        jac[rows[:, None], cols_q] = -4.0 * offset / d2[:, None] * ell
        jac[rows, col_g] = -1.0 / (1.0 - gamma)

        # C2: c2_m = (alpha S_m - beta sum S) - 1, so J = alpha J_S - beta 1 (sum_u J_S[u]).
        h, dh = self.channel.gain_grad(q - fbs, self.params)
        js = np.zeros((m, self.n))
        js[rows[:, None], cols_q] = (gamma * self.comm_a)[:, None] * dh * ell
        js[rows, col_g] = self.comm_a * h
        js[:, col_l] = -(gamma * self.comm_a)[:, None] * dh * ell  # the gain depends on q - L only
        alpha = (1.0 + self.psi) / (self.psi * self.noise)
        beta = 1.0 / self.noise
        jac[m : 2 * m] = alpha * js - beta * js.sum(axis=0)[None, :]

        # C3: d/dq_i = 2 (q_i - q_j) / d_g^2 = -d/dq_j
        k = len(self.pair_i)
        prow = 2 * m + np.arange(k)
        dgap = 2.0 * (q[self.pair_i] - q[self.pair_j]) / self.d_g**2 * ell
        jac[prow[:, None], cols_q[self.pair_i]] = dgap
        jac[prow[:, None], cols_q[self.pair_j]] = -dgap

        # FBS margin: d/dH_m = -1 / l, d/dH_h = 1 / l (then times l for scaled variables)
        mrow = 2 * m + k + rows
        jac[mrow, cols_q[:, 2]] = -1.0
        jac[mrow, col_l[2]] = 1.0
        return jac

    def violation(self, x: Array) -> float:
        """Total amount by which ``x`` breaks the scaled constraints and bounds (0 when feasible)."""
        b = self.bounds()
        out_of_box = np.maximum(b.lb - x, 0.0).sum() + np.maximum(x - b.ub, 0.0).sum()
        with np.errstate(divide="ignore", invalid="ignore"):
            g = self.constraints(np.clip(x, b.lb, b.ub))
        return float(np.nan_to_num(np.maximum(-g, 0.0), nan=np.inf, posinf=np.inf).sum() + out_of_box)


# --- starts and the multi-start driver -------------------------------------------------------


@dataclass(frozen=True)
class Start:
    """One start: a label and a scaled variable vector."""

    label: str
    x: Array


@dataclass(frozen=True)
class Candidate:
    """An audited answer: where it came from, its vector, the audit and the NLP's report."""

    label: str
    x: Array
    objective: float
    feasible: bool
    violation: float
    report: dict[str, Any]


def random_starts(problem: ProblemP, count: int, seed: int) -> list[Start]:
    """``count`` seeded random layouts: each UAV near its target, random gamma, FBS above a random target.

    The FBS above one target mirrors the structure P2 tends to: the sum rate
    is largest when the FBS sits close to some UAV.
    """
    rng = np.random.default_rng(seed)
    b, m, p = problem.bounds(), problem.m, problem.params
    starts = []
    for k in range(count):  # a handful of starts, each fully vectorised over UAVs
        q = problem.ground + np.column_stack([rng.normal(0.0, p.d_g_m, (m, 2)), np.zeros(m)])
        q[:, 2] = rng.uniform(p.d_g_m, max(p.h_max_m - p.d_h_m, p.d_g_m), m)
        gamma = rng.uniform(0.05, 0.95, m)
        hub = problem.ground[rng.integers(m)]
        fbs = np.array([hub[0], hub[1], 0.0]) + np.array([*rng.normal(0.0, p.d_g_m, 2), 0.0])
        fbs[2] = rng.uniform(q[:, 2].max() + p.d_h_m, max(p.h_max_m, q[:, 2].max() + p.d_h_m))
        starts.append(Start(f"random{k}", np.clip(problem.pack(q, gamma, fbs), b.lb, b.ub)))
    return starts


@register
class Optimal:
    """Centralised multi-start SLSQP reference for problem P.

    Parameters
    ----------
    scenario : Scenario
    options : OptimalOptions
    channel : ChannelModel
    warm_starts : mapping of str to SolveResult, optional
        Answers already computed (e.g. by :func:`uavjrc.experiments.compare.compare`),
        used as starts in place of running those seed methods again.
    """

    name = "optimal"
    Options = OptimalOptions

    def __init__(
        self,
        scenario: Scenario,
        options: OptimalOptions,
        channel: ChannelModel,
        warm_starts: Mapping[str, SolveResult] | None = None,
    ):
        self.scenario = scenario
        self.options = options
        self.channel = channel
        self.params = scenario.params
        self.warm_starts = dict(warm_starts or {})
        self.problem = ProblemP(scenario, channel, options.margin)
        self.plain = ProblemP(scenario, channel, 0.0)  # untightened, to measure violations
        self.strict = ProblemP(scenario, channel, min(100.0 * options.margin, 1e-3))

    def starts(self) -> list[Start]:
        """The seed methods' answers (clipped into the bounds), then the random starts."""
        b = self.problem.bounds()
        out = []
        for method in self.options.seed_methods:
            res = self.warm_starts.get(method) or solve(self.scenario, method, channel=self.channel)
            x = self.problem.pack(res.uavs, res.gamma, res.fbs)
            out.append(Start(method, np.clip(x, b.lb, b.ub)))
        return out + random_starts(self.problem, self.options.starts, self.options.seed)

    def polish(self, start: Start, problem: ProblemP | None = None) -> tuple[Array, dict[str, Any]]:
        """Run SLSQP on ``problem`` (the tightened P by default) from ``start``; the answer and SLSQP's report."""
        pr, o = problem or self.problem, self.options
        cache: dict[str, Any] = {}

        def jac(x: Array) -> Array:  # SLSQP asks for it after the values at the same x; compute once
            if cache.get("x") is None or not np.array_equal(cache["x"], x):
                cache["x"], cache["jac"] = x.copy(), pr.jacobian(x)
            return cache["jac"]

        with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
            # SLSQP may probe points where a log is undefined; it then backtracks on its own.
            warnings.simplefilter("ignore", RuntimeWarning)
            res = minimize(
                pr.objective,
                start.x,
                jac=pr.objective_grad,
                method="SLSQP",
                bounds=pr.bounds(),
                constraints=[{"type": "ineq", "fun": pr.constraints, "jac": jac}],
                options={"maxiter": o.max_iter, "ftol": o.ftol},
            )
        b = pr.bounds()
        x = np.clip(res.x, b.lb, b.ub) if np.all(np.isfinite(res.x)) else start.x
        return x, {"slsqp_status": int(res.status), "slsqp_message": str(res.message), "nit": int(res.nit)}

    def audit(self, label: str, x: Array, report: dict[str, Any]) -> Candidate:
        """Independent verdict on ``x`` by :func:`uavjrc.evaluation.evaluate`."""
        ev = evaluate(self._deployment(x), self.params, self.channel)
        return Candidate(label, x, ev.objective, ev.feasible, self.plain.violation(x), report)

    def candidates_from(self, start: Start) -> list[Candidate]:
        """The start as is, its SLSQP answer and, if that misses feasibility narrowly, a stricter re-run.

        SLSQP can stop (iteration limit, or no descent direction) a hair
        outside the tightened constraints; a second run from there with a
        hundred times the margin almost always lands inside.
        """
        out = [self.audit(start.label, start.x, {"polished": False})]
        x, report = self.polish(start)
        out.append(self.audit(f"{start.label}+slsqp", x, {"polished": True, **report}))
        if not out[-1].feasible and out[-1].violation < NEAR_FEASIBLE:
            x, report = self.polish(Start(out[-1].label, x), self.strict)
            out.append(self.audit(f"{start.label}+slsqp+strict", x, {"polished": True, **report}))
        return out

    def run(self) -> SolveResult:
        """Every start as is and polished; the best feasible candidate (else the least violating)."""
        started = time.perf_counter()
        starts = self.starts()
        candidates = [c for start in starts for c in self.candidates_from(start)]  # a handful of starts
        best, status, message = self._choose(candidates, len(starts))
        dep = self._deployment(best.x)
        info = {
            "best_start": best.label,
            "candidates": [
                {
                    "start": c.label,
                    "objective": c.objective,
                    "feasible": c.feasible,
                    "violation": c.violation,
                    **c.report,
                }  # fmt: skip
                for c in candidates
            ],
        }
        history = History(mode="totals")
        ev = evaluate(dep, self.params, self.channel)
        history.record(ev.eta_total, ev.rate_total_bps, ev.n_rate_satisfied, dep.uavs, dep.gamma, dep.fbs)
        return SolveResult.build(
            self.name,
            status,
            message,
            int(best.report.get("nit", 0)),
            dep,
            self.params,
            history=history,
            elapsed_s=time.perf_counter() - started,
            options=self.options.model_dump(),
            info=info,
            channel=self.channel,
        )

    # --- helpers ------------------------------------------------------------------------
    def _deployment(self, x: Array) -> Deployment:
        q, gamma, fbs = self.problem.unpack(x)
        sc = self.scenario
        return Deployment(sc.targets, q.copy(), gamma.copy(), fbs.copy(), sc.weights, sc.rcs)

    def _choose(self, candidates: list[Candidate], n_starts: int) -> tuple[Candidate, str, str]:
        feasible = [c for c in candidates if c.feasible]
        if feasible:
            best = max(feasible, key=lambda c: c.objective)
            how = best.report.get("slsqp_message", "start kept as is: no polished answer was better")
            return (
                best,
                "converged",
                (f"best feasible of {len(feasible)} audited candidates from {n_starts} starts: {best.label} ({how})"),
            )
        best = min(candidates, key=lambda c: c.violation)
        ev = evaluate(self._deployment(best.x), self.params, self.channel)
        return (
            best,
            "infeasible",
            (
                f"no start led to a feasible deployment; least violating is {best.label} "
                f"({summarise_violations(ev.violations)}); raise starts, lower rate_min_bps or raise p_total_w"
            ),
        )


__all__ = ["Optimal", "OptimalOptions", "ProblemP", "random_starts"]
