"""A centralised reference for problem P: every UAV position, power split and the FBS at once.

Problem P as one smooth NLP (:mod:`uavjrc.solvers.nlp`), polished by IPOPT or SLSQP from the seed
methods' answers, hub starts and seeded random starts until a :class:`StopRule` ends it. Every start
and answer is audited, and the best feasible one is kept, so the optimum is never worse than a
feasible baseline. Design and measurements: docs/baselines.md and docs/optimal.md.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator
from threadpoolctl import threadpool_limits

from ..core.channel import ChannelModel, ElevationAngleChannel, FixedProbabilityChannel
from ..core.evaluation import Deployment
from ..core.numeric import Array
from ..core.resources import count_close_pairs
from ..core.system import fbs_floor
from ..scenario.result import History, SolveResult, summarise_violations
from ..scenario.scenario import Scenario
from . import methods, optimum_seed_methods, register, solve, solver_class
from .common import Iterate, LifecycleSolver, SolverOptions, Style, start_positions
from .nlp import NEAR_FEASIBLE, WATCH_D_G, FullProblem, ReducedProblem, SlsqpPolisher
from .nlp_ipopt import IpoptPolisher

Problem = FullProblem | ReducedProblem
#: The paper's methods (djrc, orfc, froc by their ``optimum_seed`` rank); :func:`seed_method_names` adds the others.
SEED_METHODS = optimum_seed_methods()
#: Default patience of the IPOPT multi-start (starts in a row without a better answer before stopping) ...
IPOPT_PATIENCE = 6
#: ... and from this many UAVs on, a shorter one for the hub starts, with the random starts moved ahead
#: of them and always polished (there they find better optima more often than hub starts).
LARGE_M = 11
IPOPT_PATIENCE_LARGE = 3
#: With a patience, polishing also stops once this many polished starts gave no feasible candidate.
INFEASIBLE_PATIENCE = 3
#: A start must raise the best objective by more than this fraction to count as an improvement.
IMPROVE_RTOL = 1e-6


def seed_method_names() -> tuple[str, ...]:
    """Every registered method but the optimum itself (the paper's three first): the default starts."""
    others = [m for m in methods() if m not in SEED_METHODS and m != "optimal"]
    return (*SEED_METHODS, *others)


class OptimalOptions(SolverOptions):
    """Options of the centralised optimum (the measurements behind the defaults: docs/optimal.md)."""

    starts: int = Field(2, ge=0, description="seeded random starts, on top of the seed methods and hub starts")
    hub_starts: int = Field(8, ge=0, description="starts with the FBS above one target: the most central ones")
    seed: int = Field(0, description="seed of the random starts (numpy PCG64)")
    seed_methods: tuple[str, ...] = Field(default_factory=seed_method_names, description="methods whose answers start")
    formulation: Literal["reduced", "full"] = Field(
        "reduced", description="NLP: gamma in closed form, or every variable"
    )
    nlp_max_iter: int = Field(300, ge=1, description="most SLSQP / IPOPT iterations per start (per pair round)")
    all_pairs_max: int = Field(
        100, ge=0, description="SLSQP: up to this many UAV pairs C3 covers all, beyond near ones"
    )
    ftol: float = Field(1e-10, gt=0, description="SLSQP tolerance on the objective -log(sum w eta)")
    nlp_solver: Literal["ipopt", "slsqp"] = Field("ipopt", description="IPOPT (reduced form), or SLSQP to cross-check")
    neighbour_d_g: float = Field(2.0, gt=0, description="IPOPT: C3 rows for targets this many d_g apart, others lazily")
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


def procedure_note(options: OptimalOptions | None = None) -> str:
    """How the optimum is obtained with ``options`` (default: the defaults): one Markdown paragraph for the report."""
    o = options or OptimalOptions()
    seeds = ", ".join(o.seed_methods) or "none"
    ipopt = o.nlp_solver == "ipopt"
    engine = "IPOPT (casadi's build, MUMPS, exact sparse derivatives)" if ipopt else "SLSQP"
    limit = f", at most {o.nlp_max_iter} iterations per solve" if ipopt else ""
    patience = o.patience if o.patience is not None or ipopt else 0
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
        f"The optimum is the best audited feasible candidate of a multi-start local NLP solver: {engine} on the "
        f"{o.formulation} formulation{limit}. Starts: the answers of {seeds} (each also a candidate as it is, so "
        f"the optimum is never below a feasible heuristic answer), {o.hub_starts} hub starts (the FBS above one "
        f"of the most central targets) and {o.starts} seeded random starts; {rule}. It is a local method, so a "
        "gap is a lower bound on the distance to the global optimum (docs/optimal.md)."
    )


@dataclass(frozen=True)
class Start:
    """One start: a label and a deployment (UAVs (M, 3) [m], gamma (M,), FBS (3,) [m])."""

    label: str
    uavs: Array
    gamma: Array
    fbs: Array


@dataclass(frozen=True)
class Candidate:
    """An audited answer: where it came from, its variables, the audit and the NLP's report."""

    label: str
    start: Start
    objective: float
    feasible: bool
    violation: float
    report: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """What ``result.info["candidates"]`` records: origin, audit and the NLP's report."""
        verdict = {"objective": self.objective, "feasible": self.feasible, "violation": self.violation}
        return {"start": self.label, **verdict, **self.report}


def hub_starts(scenario: Scenario, count: int) -> list[Start]:
    """Starts with every UAV at its start position, gamma 0.5 and the FBS just above one of ``count`` hubs.

    The hubs are the most central targets (the least distance to the farthest target).
    """
    p, m = scenario.params, scenario.n_targets
    uavs, _ = start_positions(scenario.targets, p)
    spread = np.linalg.norm(scenario.targets[:, None, :] - scenario.targets[None, :, :], axis=2).max(axis=1)
    height = fbs_floor(uavs[:, 2], p)
    return [
        Start(f"hub{k}", uavs.copy(), np.full(m, 0.5), np.array([*scenario.targets[k], height]))
        for k in np.argsort(spread, kind="stable")[:count]
    ]


def random_starts(scenario: Scenario, count: int, seed: int) -> list[Start]:
    """``count`` seeded random layouts: each UAV near its target, random gamma, FBS above a random target."""
    rng = np.random.default_rng(seed)
    p, m = scenario.params, scenario.n_targets
    ceiling = max(p.h_max_m - p.d_h_m, p.d_g_m)
    starts = []
    for k in range(count):  # a handful of starts, each vectorised over UAVs
        uavs = np.column_stack([scenario.targets + rng.normal(0.0, p.d_g_m, (m, 2)), rng.uniform(p.d_g_m, ceiling, m)])
        hub = scenario.targets[rng.integers(m)] + rng.normal(0.0, p.d_g_m, 2)
        floor = fbs_floor(uavs[:, 2], p)
        fbs = np.array([hub[0], hub[1], rng.uniform(floor, max(p.h_max_m, floor))])
        starts.append(Start(f"random{k}", uavs, rng.uniform(0.05, 0.95, m), fbs))
    return starts


def link_reach_m(problem: ReducedProblem) -> float | None:
    """Longest UAV-FBS distance [m] at which a UAV can reach R_min (gamma = 1), or None for other channels.

    gamma* <= 1 needs h >= P* / (p_t g^T g_h^R), and both shipped channels give h <= 1 / (K0 d^2 mu_min).
    """
    p, ch = problem.params, problem.channel
    if isinstance(ch, FixedProbabilityChannel):
        least_attenuation = ch.attenuation(p)
    elif isinstance(ch, ElevationAngleChannel):
        least_attenuation = min(p.mu_los, p.mu_nlos)
    else:
        return None
    return math.sqrt(problem.comm_a / (p.k0 * least_attenuation * problem.target_power))


def infeasibility_certificate(problem: ReducedProblem) -> str | None:
    """A proof that problem P has no feasible point, or None when this test cannot tell.

    Every UAV lies within R_m = (p_t c_m / eta_min)^(1/4) of its target (C1) and :func:`link_reach_m`
    r of the FBS: two targets farther apart than R_i + R_j + 2 r cannot both be served.
    """
    reach = link_reach_m(problem)
    if reach is None or problem.m < 2:
        return None
    radius = (problem.radar_a / problem.snr_min) ** 0.25 + reach  # [m] per target
    xy = problem.ground[:, :2]
    # M is at most a few hundred, so the (M, M) distances are cheap
    excess = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2) - (radius[:, None] + radius[None, :])
    i, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    if excess[i, j] <= 0:
        return None
    i, j = sorted((int(i), int(j)))
    return (
        f"targets {i} and {j} are {excess[i, j] + radius[i] + radius[j]:.0f} m apart, farther than their radar "
        f"ranges at full power plus twice the longest link that reaches R_min ({radius[i]:.0f} + {radius[j]:.0f} m): "
        "no single FBS position can serve both"
    )


@dataclass
class StopRule:
    """When the multi-start stops (counting starts, never time): ``patience`` (> 0) starts in a row without a
    better best feasible objective (:data:`IMPROVE_RTOL`) once ``always`` are done, or ``infeasible_patience``
    (> 0) starts without a feasible candidate."""

    patience: int
    always: int = 0
    infeasible_patience: int = 0
    best: float = -math.inf
    idle: int = 0
    done: int = 0
    stopped: bool = field(default=False, init=False)

    def record(self, top: float) -> bool:
        """Record one more polished start whose candidates make the best feasible objective ``top``."""
        self.done += 1
        best = self.best
        improved = top > best + IMPROVE_RTOL * abs(best) if math.isfinite(best) else math.isfinite(top)
        self.best, self.idle = (top, 0) if improved else (best, self.idle + 1)
        patience_out = self.idle >= self.patience and self.done >= self.always
        hopeless = not math.isfinite(self.best) and 0 < self.infeasible_patience <= self.done
        self.stopped = bool(self.patience) and (patience_out or hopeless)
        return self.stopped


@register
class Optimal(LifecycleSolver):
    """Centralised multi-start NLP reference for problem P: one start per iteration, the best feasible kept.

    Parameters
    ----------
    scenario : Scenario
    options : OptimalOptions
    channel : ChannelModel
    warm_starts : mapping of str to SolveResult, optional
        Seed methods' answers already computed (e.g. by :func:`uavjrc.experiments.compare.compare`).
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
        """Peak memory [bytes] of SLSQP's workspace (n(n+1)/2 + 3 r n + 8 n^2 + O(n + r) floats for n variables
        and r rows; it bounds IPOPT's too), the hub ranking and the seed methods."""
        p, m = scenario.params, scenario.n_targets
        n = (3 if options.formulation == "reduced" else 4) * m + 3
        pairs = m * (m - 1) // 2
        if pairs > options.all_pairs_max:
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
        self._polishers: dict[int, IpoptPolisher | SlsqpPolisher] = {}  # one per problem, built on first use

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
        """The warm start, the seed methods' answers, the hub starts, then the random ones (:meth:`large`: swapped)."""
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
        """Polish ``start`` on ``problem`` (the tightened P by default; the full form always by SLSQP): the answer
        and the NLP's report."""
        pr = problem or self.problem
        polisher = self._polishers.get(id(pr))
        if polisher is None:
            o = self.options
            if o.nlp_solver == "ipopt" and isinstance(pr, ReducedProblem):
                polisher = IpoptPolisher(pr, o.nlp_max_iter, o.neighbour_d_g * self.params.d_g_m, o.lazy_rounds)
            else:
                polisher = SlsqpPolisher(pr, o.nlp_max_iter, o.ftol, o.all_pairs_max)
            self._polishers[id(pr)] = polisher
        x, report = polisher.polish(pr.encode(start.uavs, start.gamma, start.fbs))
        uavs, gamma, fbs = pr.decode(x)
        return Start(f"{start.label}+{polisher.name}", uavs.copy(), gamma.copy(), fbs.copy()), report

    def audit(self, start: Start, report: dict[str, Any]) -> Candidate:
        """Independent verdict on a deployment by :func:`uavjrc.core.evaluation.evaluate`."""
        ev = self.system.evaluate(self._deployment(start))
        violation = self.plain.violation(self.plain.encode(start.uavs, start.gamma, start.fbs))
        return Candidate(start.label, start, ev.objective, ev.feasible, violation, report)

    def candidates_from(self, start: Start) -> list[Candidate]:
        """The start as is, its polished answer and, for a narrow miss, a re-run with a hundred times the margin."""
        out = [self.audit(start, {"polished": False})]
        polished, report = self.polish(start)
        out.append(self.audit(polished, {"polished": True, **report}))
        if not out[-1].feasible and out[-1].violation < NEAR_FEASIBLE:
            again, report = self.polish(polished, self.strict)
            out.append(self.audit(replace(again, label=f"{polished.label}+strict"), {"polished": True, **report}))
        return out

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
        # one BLAS thread speeds SLSQP's small solves; IPOPT's MUMPS does not care, and a limit costs 1.5 ms
        slsqp = self.options.nlp_solver == "slsqp"
        with threadpool_limits(limits=1, user_api="blas") if slsqp else contextlib.nullcontext():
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
        candidates, certificate = self.candidates, self.certificate
        polished = 0 if certificate is not None else self.done
        feasible = [c for c in candidates if c.feasible]
        best = max(feasible, key=lambda c: c.objective) if feasible else min(candidates, key=lambda c: c.violation)
        dep = self._deployment(best.start)
        ev = self.system.evaluate(dep)
        how = best.report.get("slsqp_message") or best.report.get("ipopt_status")
        how = how or "start kept as is: no polished answer was better"
        message = f"best feasible of {len(feasible)} audited candidates from {polished} starts: {best.label} ({how})"
        if not feasible:
            message = (
                f"no start led to a feasible deployment; least violating is {best.label} "
                f"({summarise_violations(ev.violations)}); raise starts, lower rate_min_bps or raise p_total_w"
            )
        if certificate is not None:
            message += f"; proven infeasible: {certificate}"
        info = {
            "formulation": type(self.problem).__name__,
            "nlp_solver": self.options.nlp_solver,
            "starts_polished": polished,
            "starts_total": len(self.start_list),
            "best_start": best.label,
            "infeasibility_certificate": certificate,
            "candidates": [c.summary() for c in candidates],
        }
        history = History(mode="totals")
        history.record(ev.eta_total, ev.rate_total_bps, ev.n_rate_satisfied, dep.uavs, dep.gamma, dep.fbs)
        status = "converged" if feasible else "infeasible"
        return self.answer(status, message, int(best.report.get("nit", 0)), dep, history, info)

    def _deployment(self, start: Start) -> Deployment:
        sc = self.scenario
        return Deployment(sc.targets, start.uavs, start.gamma, start.fbs, sc.weights, sc.rcs)


__all__ = [
    "Candidate",
    "Optimal",
    "OptimalOptions",
    "Start",
    "StopRule",
    "hub_starts",
    "infeasibility_certificate",
    "link_reach_m",
    "procedure_note",
    "random_starts",
    "seed_method_names",
]
