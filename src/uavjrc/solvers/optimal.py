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
