"""A centralised reference for problem P: every UAV position, power split and the FBS at once.

Problem P is solved as one smooth NLP (:mod:`uavjrc.solvers.nlp`) by IPOPT (:mod:`uavjrc.solvers.nlp_ipopt`)
or SLSQP from several starts (:mod:`uavjrc.solvers.optimal_starts`): the seed methods' answers, hub
starts and seeded random starts. Each start and each polished answer is audited by
:func:`uavjrc.core.evaluation.evaluate`, and the best feasible one is kept, so the optimum is never
worse than a feasible baseline. Design and measurements: docs/baselines.md and docs/optimal.md.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from ..core.channel import ChannelModel
from ..core.evaluation import Deployment
from ..core.numeric import Array
from ..core.resources import count_close_pairs
from ..core.system import close_pairs
from ..scenario.result import History, SolveResult, summarise_violations
from ..scenario.scenario import Scenario
from . import methods, optimum_seed_methods, register, solve, solver_class
from .common import Iterate, LifecycleSolver, SolverOptions, Style, start_positions
from .nlp import FullProblem, ReducedProblem, missing_pairs
from .nlp_ipopt import IpoptPolisher
from .optimal_starts import (
    IMPROVE_RTOL,
    INFEASIBLE_PATIENCE,
    IPOPT_PATIENCE,
    IPOPT_PATIENCE_LARGE,
    LARGE_M,
    Candidate,
    Start,
    StopRule,
    hub_starts,
    infeasibility_certificate,
    link_reach_m,
    random_starts,
)

Problem = FullProblem | ReducedProblem
#: The paper's methods, always registered; :func:`seed_method_names` adds any other registered method.
SEED_METHODS = optimum_seed_methods()  # djrc, orfc, froc: their classes' optimum_seed rank
#: A polished answer violating the scaled constraints by less than this gets a stricter second run.
NEAR_FEASIBLE = 1e-2
#: C3 rows start with the pairs closer than this many d_g at the start ...
WATCH_D_G = 4.0
#: ... and take in any pair an answer brings closer than this many d_g (then SLSQP runs again).
NEAR_D_G = 2.0
#: Most SLSQP runs per start for that.
PAIR_ROUNDS = 4


class OptimalOptions(SolverOptions):
    """Options of the centralised optimum (the measurements behind the defaults: docs/optimal.md)."""

    starts: int = Field(2, ge=0, description="seeded random starts, on top of the seed methods and hub starts")
    hub_starts: int = Field(8, ge=0, description="starts with the FBS above one target: the most central ones")
    seed: int = Field(0, description="seed of the random starts (numpy PCG64)")
    seed_methods: tuple[str, ...] = Field(
        default_factory=lambda: seed_method_names(), description="methods whose answers are starts"
    )
    formulation: Literal["reduced", "full"] = Field(
        "reduced", description="NLP: positions with the optimal gamma in closed form, or every variable"
    )
    nlp_max_iter: int = Field(300, ge=1, description="most SLSQP / IPOPT iterations per start (per pair round)")
    all_pairs_max: int = Field(
        100, ge=0, description="up to this many UAV pairs (M <= 14) C3 covers all; beyond, nearby pairs only"
    )
    ftol: float = Field(1e-10, gt=0, description="SLSQP tolerance on the objective -log(sum w eta)")
    nlp_solver: Literal["ipopt", "slsqp"] = Field(
        "ipopt", description="NLP solver: IPOPT with sparse exact derivatives (reduced form), or SLSQP (cross-check)"
    )
    neighbour_d_g: float = Field(
        2.0, gt=0, description="IPOPT: UAVs whose targets are within this many d_g get a C3 row; others join lazily"
    )
    patience: int | None = Field(
        None,
        ge=0,
        description="stop after this many starts in a row gave no better answer (0: every start; default with "
        f"IPOPT {IPOPT_PATIENCE}, or {IPOPT_PATIENCE_LARGE} from M = {LARGE_M} on; 0 with SLSQP)",
    )
    infeasible_patience: int = Field(
        INFEASIBLE_PATIENCE,
        ge=0,
        description="with a patience: stop after this many polished starts when none gave a feasible answer (0: never)",
    )
    lazy_rounds: int = Field(10, ge=1, description="IPOPT: most solves per start while broken C3 pairs are added")
    margin: float = Field(1e-7, ge=0, lt=1e-3, description="relative tightening of C1, C2, C3 and the FBS margin")

    @field_validator("seed_methods", mode="before")
    @classmethod
    def _split(cls, value: Any) -> Any:
        """Accept ``'djrc,orfc'`` (as ``--set seed_methods=djrc,orfc`` gives) as well as a list or tuple."""
        if isinstance(value, str):
            return tuple(m.strip() for m in value.split(",") if m.strip())
        return tuple(value) if isinstance(value, list) else value

    @field_validator("seed_methods")
    @classmethod
    def _known(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        known = seed_method_names()
        unknown = [m for m in value if m not in known]
        if unknown:
            raise ValueError(f"unknown seed method {unknown[0]!r}; choose from {', '.join(known)}")
        return value


def seed_method_names() -> tuple[str, ...]:
    """Every registered method but the optimum itself (the paper's three first): the default starts."""
    others = [m for m in methods() if m not in SEED_METHODS and m != "optimal"]
    return (*SEED_METHODS, *others)


def procedure_note(options: OptimalOptions | None = None) -> str:
    """How the optimum is obtained with ``options`` (default: the defaults), in one paragraph of Markdown.

    The reproduction's report prints it next to the gaps: which starts, which solver, which stop rule.
    """
    o = options or OptimalOptions()
    seeds = ", ".join(o.seed_methods) or "none"
    solver = f"SLSQP on the {o.formulation} formulation"
    if o.nlp_solver == "ipopt":
        solver = (
            f"IPOPT (casadi's build, MUMPS, exact sparse derivatives) on the {o.formulation} formulation, "
            f"at most {o.nlp_max_iter} iterations per solve"
        )
    patience = o.patience if o.patience is not None or o.nlp_solver == "ipopt" else 0
    rule = "every start is polished" if patience == 0 else f"patience {patience} in the order given"
    if patience is None:
        rule = (
            f"up to M = {LARGE_M - 1} the starts are polished in that order until {IPOPT_PATIENCE} in a row "
            f"have not raised the best feasible objective by more than {IMPROVE_RTOL:g} relative; from M = "
            f"{LARGE_M} on the random starts come right after the seed methods' answers, all of those are "
            f"polished, and a patience of {IPOPT_PATIENCE_LARGE} then applies to the hub starts"
        )
    if patience != 0 and o.infeasible_patience:
        rule += f"; polishing also stops after {o.infeasible_patience} starts when none gave a feasible answer"
    return (
        f"The optimum is the best audited feasible candidate of a multi-start local NLP solver: {solver}. "
        f"Starts: the answers of {seeds} (each also a candidate as it is, so the optimum is never below a "
        f"feasible heuristic answer), {o.hub_starts} hub starts (the FBS above one of the most central targets) "
        f"and {o.starts} seeded random starts; {rule}. It is a local method, so a gap is a lower bound on the "
        "distance to the global optimum (docs/optimal.md)."
    )


@register
class Optimal(LifecycleSolver):
    """Centralised multi-start NLP reference for problem P.

    The lifecycle: :meth:`setup` gathers the starts; each :meth:`next`
    audits one start as is, polished and (if needed) polished again;
    :meth:`result` keeps the best feasible candidate.

    Parameters
    ----------
    scenario : Scenario
    options : OptimalOptions
    channel : ChannelModel
    warm_starts : mapping of str to SolveResult, optional
        Answers already computed (e.g. by :func:`uavjrc.experiments.compare.compare`),
        used as starts in place of running those seed methods again.
    warm_start : SolveResult or Deployment, optional
        One more start (labelled ``warm``), tried first.
    """

    name = "optimal"
    Options = OptimalOptions
    label = "optimum"
    style = Style("k", "*", "--")
    reference = True
    resource_advice = (
        "the optimum is a centralised NLP reference for small swarms (up to 100 UAVs in the gap study); "
        "use djrc+, djrc, froc or orfc"
    )

    @classmethod
    def estimate_bytes(cls, scenario: Scenario, options: OptimalOptions) -> int:
        """Peak memory [bytes] of SLSQP on the NLP, the dense Jacobians, the hub ranking and the seed methods.

        SLSQP's workspace for n variables and r rows (the C3 rows watched at the start) is
        n(n+1)/2 + 3 r n + 8 n^2 + O(n + r) floats, its copy of the constraint normals r n more and
        the cached Jacobian 2 r n; this bounds IPOPT's need too.
        """
        p, m = scenario.params, scenario.n_targets
        n = (3 if options.formulation == "reduced" else 4) * m + 3
        if m * (m - 1) // 2 <= options.all_pairs_max:
            pairs = m * (m - 1) // 2
        else:
            pairs = count_close_pairs(start_positions(scenario.targets, p)[0], WATCH_D_G * p.d_g_m)
        rows = (2 if options.formulation == "reduced" else 3) * m + pairs
        floats = n * (n + 1) // 2 + 3 * rows * n + 9 * rows + 8 * n * n + 35 * n + 3 * rows * n
        floats += 3 * m * m  # hub_starts ranks hubs by an M x M distance matrix
        seeds = [solver_class(method) for method in options.seed_methods]
        seed_need = max(
            (c.estimate_bytes(scenario, c.Options()) for c in seeds if hasattr(c, "estimate_bytes")), default=0
        )
        return 8 * floats + seed_need

    def __init__(
        self,
        scenario: Scenario,
        options: OptimalOptions,
        channel: ChannelModel,
        warm_starts: Mapping[str, SolveResult] | None = None,
        **kwargs: Any,
    ):
        super().__init__(scenario, options, channel, **kwargs)
        self.warm_starts = dict(warm_starts or {})
        self.plain = FullProblem(scenario, channel, 0.0)  # untightened, to measure violations
        self.problem, self.strict = self._problems()
        self._polishers: dict[int, IpoptPolisher] = {}  # IPOPT solvers, built once per problem

    def _problems(self) -> tuple[Problem, Problem]:
        """The tightened NLP and a stricter one (a hundred times the margin) for near misses."""
        o, sc, ch = self.options, self.scenario, self.channel
        strict_margin = min(100.0 * o.margin, 1e-3)
        if o.formulation == "reduced":
            try:
                return ReducedProblem(sc, ch, o.margin), ReducedProblem(sc, ch, strict_margin)
            except ValueError:
                pass  # C2 cannot hold at all; the full formulation reports the least violating answer
        return FullProblem(sc, ch, o.margin), FullProblem(sc, ch, strict_margin)

    def starts(self) -> list[Start]:
        """The warm start, the seed methods' answers, the hub starts, then the seeded random starts.

        With IPOPT's short patience (:meth:`large`) the random starts come before the hub starts.
        """
        o, out = self.options, []
        if self.warm_start is not None:
            w = self.warm_start
            out.append(Start("warm", w.uavs.copy(), w.gamma.copy(), w.fbs.copy()))
        for method in o.seed_methods:
            res = self.warm_starts.get(method) or solve(self.scenario, method, channel=self.channel)
            out.append(Start(method, res.uavs.copy(), res.gamma.copy(), res.fbs.copy()))
        hubs, rand = hub_starts(self.scenario, o.hub_starts), random_starts(self.scenario, o.starts, o.seed)
        return out + (rand + hubs if self.large() else hubs + rand)

    def large(self) -> bool:
        """Whether the IPOPT multi-start runs its large-M schedule (patience 3, random starts first)."""
        return self.options.nlp_solver == "ipopt" and self.scenario.n_targets >= LARGE_M

    def polish(self, start: Start, problem: Problem | None = None) -> tuple[Start, dict[str, Any]]:
        """Polish ``start`` on ``problem`` (the tightened P by default); the answer and the NLP's report.

        SLSQP's C3 rows cover every pair up to ``all_pairs_max`` pairs; beyond, the pairs within
        ``WATCH_D_G`` d_g at the start, and a pair the answer brings within ``NEAR_D_G`` d_g joins
        before SLSQP runs again. The audit checks every pair regardless.
        """
        pr_all = problem or self.problem
        if self.options.nlp_solver == "ipopt" and isinstance(pr_all, ReducedProblem):
            return self._ipopt(start, pr_all)
        b = pr_all.bounds()
        x = np.clip(pr_all.encode(start.uavs, start.gamma, start.fbs), b.lb, b.ub)
        d_g, m = self.params.d_g_m, self.scenario.n_targets
        if m * (m - 1) // 2 <= self.options.all_pairs_max:
            watched = np.column_stack(np.triu_indices(m, 1))
        else:
            watched = close_pairs(start.uavs, WATCH_D_G * d_g)[0]
        nit, rounds = 0, 0
        while True:  # a few rounds at most: each adds pairs, never removes
            pr = pr_all.restrict_pairs(watched)
            res = self._slsqp(pr, x)
            nit, rounds = nit + int(res.nit), rounds + 1
            x = np.clip(res.x, b.lb, b.ub) if np.all(np.isfinite(res.x)) else x
            new = missing_pairs(close_pairs(pr_all.decode(x)[0], NEAR_D_G * d_g)[0], watched, m)
            with np.errstate(divide="ignore", invalid="ignore"):
                missed = not np.all(pr.constraints(x) >= -NEAR_FEASIBLE)
            # No new pair, or SLSQP could not even meet the watched rows: more rows will not help.
            if len(new) == 0 or missed or rounds >= PAIR_ROUNDS:
                break
            watched = np.vstack([watched, new])
        uavs, gamma, fbs = pr_all.decode(x)
        report = {
            "slsqp_status": int(res.status),
            "slsqp_message": str(res.message),
            "nit": nit,
            "pair_rounds": rounds,
            "pairs_watched": len(watched),
        }
        return Start(f"{start.label}+slsqp", uavs.copy(), gamma.copy(), fbs.copy()), report

    def _ipopt(self, start: Start, problem: ReducedProblem) -> tuple[Start, dict[str, Any]]:
        """IPOPT with lazy C3 rows (:mod:`uavjrc.solvers.nlp_ipopt`) from ``start``; the answer and its report."""
        key = id(problem)
        if key not in self._polishers:
            o = self.options
            radius = o.neighbour_d_g * self.params.d_g_m
            self._polishers[key] = IpoptPolisher(problem, o.nlp_max_iter, radius, o.lazy_rounds)
        x, report = self._polishers[key].polish(problem.encode(start.uavs, start.gamma, start.fbs))
        uavs, gamma, fbs = problem.decode(x)
        return Start(f"{start.label}+ipopt", uavs.copy(), gamma.copy(), fbs.copy()), report

    def _slsqp(self, pr: Problem, x0: Array) -> Any:
        """One SLSQP run of ``pr`` from ``x0`` (scipy's ``OptimizeResult``)."""
        cache: dict[str, Any] = {}

        def jac(x: Array) -> Array:  # SLSQP asks for it after the values at the same x; compute once
            if cache.get("x") is None or not np.array_equal(cache["x"], x):
                cache["x"], cache["jac"] = x.copy(), pr.jacobian(x)
            return cache["jac"]

        with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # SLSQP may probe points where a log is undefined; it then backtracks on its own.
            warnings.simplefilter("ignore", RuntimeWarning)
            return minimize(
                pr.objective,
                x0,
                jac=pr.objective_grad,
                method="SLSQP",
                bounds=pr.bounds(),
                constraints=[{"type": "ineq", "fun": pr.constraints, "jac": jac}],
                options={"maxiter": self.options.nlp_max_iter, "ftol": self.options.ftol},
            )

    def audit(self, start: Start, report: dict[str, Any]) -> Candidate:
        """Independent verdict on a deployment by :func:`uavjrc.core.evaluation.evaluate`."""
        ev = self.system.evaluate(self._deployment(start))
        violation = self.plain.violation(self.plain.encode(start.uavs, start.gamma, start.fbs))
        return Candidate(start.label, start, ev.objective, ev.feasible, violation, report)

    def candidates_from(self, start: Start) -> list[Candidate]:
        """The start as is, its polished answer and, if that misses feasibility narrowly, a stricter re-run.

        The NLP can stop a hair outside the tightened constraints; a second run from there with a
        hundred times the margin almost always lands inside.
        """
        out = [self.audit(start, {"polished": False})]
        polished, report = self.polish(start)
        out.append(self.audit(polished, {"polished": True, **report}))
        if not out[-1].feasible and out[-1].violation < NEAR_FEASIBLE:
            again, report = self.polish(polished, self.strict)
            strict = Start(f"{polished.label}+strict", again.uavs, again.gamma, again.fbs)
            out.append(self.audit(strict, {"polished": True, **report}))
        return out

    # --- the lifecycle: one start per iteration ----------------------------------------
    def setup(self) -> None:
        """The starts, and the infeasibility certificate that spares the NLP where one exists."""
        self._started = time.perf_counter()
        self.start_list = self.starts()
        self.candidates: list[Candidate] = []
        self.done = 0
        reduced = isinstance(self.problem, ReducedProblem)
        self.certificate = infeasibility_certificate(ReducedProblem(self.scenario, self.channel)) if reduced else None
        patience = self.options.patience
        if patience is None:
            patience = 0 if self.options.nlp_solver == "slsqp" else IPOPT_PATIENCE
            patience = IPOPT_PATIENCE_LARGE if self.large() else patience
        # the large-M schedule always polishes the starts ahead of the hubs (warm, seeds, random)
        always = len(self.start_list) - min(self.options.hub_starts, self.scenario.n_targets) if self.large() else 0
        self.rule = StopRule(patience, always, self.options.infeasible_patience)

    def has_next(self) -> bool:
        return not self.rule.stopped and self.done < len(self.start_list)

    def next(self) -> None:
        """Audit the next start as is and polished (as is only, when provably infeasible); :class:`StopRule` ends it."""
        start = self.start_list[self.done]
        self.done += 1
        if self.certificate is not None:  # provably no feasible point: no NLP runs
            self.candidates.append(self.audit(start, {"polished": False}))
            return
        if self.options.nlp_solver == "slsqp":  # OpenBLAS's thread hand-off costs more than SLSQP's small solves
            with threadpool_limits(limits=1, user_api="blas"):
                self.candidates += self.candidates_from(start)
        else:  # threadpoolctl's library scan costs ~1.5 ms a call, and IPOPT's MUMPS does not use BLAS threads
            self.candidates += self.candidates_from(start)
        self.rule.record(max((c.objective for c in self.candidates if c.feasible), default=-math.inf))

    def iterate(self) -> Iterate:
        """The best candidate so far (feasible ones first), after ``done`` starts."""
        m = self.scenario.n_targets
        if not self.candidates:
            return Iterate(
                self.name, 0, np.zeros((m, 3)), np.zeros(m), np.zeros(3), 0.0, 0.0, 0, len(self.start_list), []
            )
        pool = [c for c in self.candidates if c.feasible] or self.candidates
        best = max(pool, key=lambda c: c.objective).start
        ev = self.system.evaluate(self._deployment(best))
        figures = (ev.eta_total, ev.rate_total_bps, ev.n_rate_satisfied)
        return Iterate(
            self.name, self.done, best.uavs, best.gamma, best.fbs, *figures, len(self.start_list), self.candidates
        )

    def result(self) -> SolveResult:
        """The best feasible candidate (else the least violating)."""
        candidates, starts, certificate = self.candidates, self.start_list, self.certificate
        polished = 0 if certificate is not None else self.done
        best, status, message = self._choose(candidates, polished)
        if certificate is not None:
            message += f"; proven infeasible: {certificate}"
        dep = self._deployment(best.start)
        info = {
            "formulation": type(self.problem).__name__,
            "nlp_solver": self.options.nlp_solver,
            "starts_polished": polished,
            "starts_total": len(starts),
            "best_start": best.label,
            "infeasibility_certificate": certificate,
            "candidates": [c.summary() for c in candidates],
        }
        ev = self.system.evaluate(dep)
        history = History(mode="totals")
        history.record(ev.eta_total, ev.rate_total_bps, ev.n_rate_satisfied, dep.uavs, dep.gamma, dep.fbs)
        return SolveResult.build(
            self.name,
            status,
            message,
            int(best.report.get("nit", 0)),
            dep,
            self.params,
            history=history,
            elapsed_s=time.perf_counter() - self._started,
            options=self.options.model_dump(),
            info=info,
            channel=self.channel,
        )

    # --- helpers ------------------------------------------------------------------------
    def _deployment(self, start: Start) -> Deployment:
        sc = self.scenario
        return Deployment(sc.targets, start.uavs, start.gamma, start.fbs, sc.weights, sc.rcs)

    def _choose(self, candidates: list[Candidate], n_starts: int) -> tuple[Candidate, str, str]:
        feasible = [c for c in candidates if c.feasible]
        if feasible:
            best = max(feasible, key=lambda c: c.objective)
            how = best.report.get("slsqp_message") or best.report.get("ipopt_status")
            how = how or "start kept as is: no polished answer was better"
            message = (
                f"best feasible of {len(feasible)} audited candidates from {n_starts} starts: {best.label} ({how})"
            )
            return best, "converged", message
        best = min(candidates, key=lambda c: c.violation)
        ev = self.system.evaluate(self._deployment(best.start))
        message = (
            f"no start led to a feasible deployment; least violating is {best.label} "
            f"({summarise_violations(ev.violations)}); raise starts, lower rate_min_bps or raise p_total_w"
        )
        return best, "infeasible", message


__all__ = [
    "Optimal",
    "OptimalOptions",
    "hub_starts",
    "infeasibility_certificate",
    "link_reach_m",
    "procedure_note",
    "random_starts",
    "seed_method_names",
]
