"""A centralised reference for problem P: every UAV position, power split and the FBS at once.

Problem P (docs/reference.md §2) is solved as one smooth nonlinear programme by
scipy's SLSQP with exact analytic gradients and Jacobians; the formulations
are in :mod:`uavjrc.solvers.nlp`:

* ``formulation="reduced"`` (the default): positions only, with every gamma
  at its provably optimal value gamma*(q, L) -- the least power split that
  gives every UAV R_min on the shared channel (all received powers equal
  P* = Psi N / (1 - (M - 1) Psi)). The objective is decreasing in every
  gamma and C1/C8 only bound gamma from above, so no feasible point with a
  larger gamma can be better: the reduction is exact, C2 holds by
  construction, and SLSQP converges far more reliably.
* ``formulation="full"``: all positions, all gamma and the FBS, with C1 as
  ``log eta_m >= log eta_min``, C2 as
  ``[S_m (1 + Psi) - Psi (sum S + N)] / (Psi N) >= 0``, C3 for every pair,
  the FBS margin, and gamma in [0, 1 - 1e-9] -- a cross-check.

Decision: with only 0 < H_m (C7) the objective is unbounded -- eta_m grows as
d_mn^-4 while a UAV descends onto its target -- so the optimum bounds UAV
heights to H_m >= d_g, the paper's start height and safe distance; every
other method stays at or above d_g too.

SLSQP finds local optima, so the solver runs from several starts: the
answers of DJRC, ORFC and FROC, ``hub_starts`` layouts with the FBS above
one target each, and ``starts`` seeded random layouts. Each
start and each polished answer is audited independently by
:func:`uavjrc.core.evaluation.evaluate`, and the best feasible one is kept (a
feasible start is a candidate too, so the optimum is never worse than a
feasible baseline). C1, C2, C3 and the FBS margin are tightened by the
relative ``margin`` so that SLSQP's own tolerance does not fail the audit.
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator
from scipy.optimize import minimize

from ..core.channel import ChannelModel, ElevationAngleChannel, FixedProbabilityChannel
from ..core.evaluation import Deployment
from ..core.numeric import Array
from ..core.resources import count_close_pairs
from ..core.system import close_pairs, fbs_floor
from ..scenario.result import History, SolveResult, summarise_violations
from ..scenario.scenario import Scenario
from . import methods, register, solve, solver_class
from .common import Iterate, LifecycleSolver, SolverOptions, Style, start_positions
from .nlp import FullProblem, ReducedProblem
from .nlp_ipopt import IpoptPolisher

try:  # optional: SLSQP's small dense solves run several times faster on one BLAS thread
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - depends on the environment
    threadpool_limits = None

Problem = FullProblem | ReducedProblem
#: The paper's methods, always registered; :func:`seed_method_names` adds any other registered method.
SEED_METHODS = ("djrc", "orfc", "froc")
#: A polished answer violating the scaled constraints by less than this gets a stricter second run.
NEAR_FEASIBLE = 1e-2
#: C3 rows start with the pairs closer than this many d_g at the start ...
WATCH_D_G = 4.0
#: ... and take in any pair an answer brings closer than this many d_g (then SLSQP runs again).
NEAR_D_G = 2.0
#: Default patience of the IPOPT multi-start (starts in a row without a better answer before stopping) ...
IPOPT_PATIENCE = 6
#: ... and from this many UAVs on, a shorter one for the hub starts, with the random starts moved ahead
#: of them and always polished: there a random start finds a better optimum more often than a hub start
#: (docs/optimal.md).
LARGE_M = 11
IPOPT_PATIENCE_LARGE = 3
#: With a patience, polishing also stops once this many starts have been polished and none gave a feasible
#: candidate: on the 220 layouts studied start by start, wherever any start led to a feasible answer the
#: first polished start did, and the layouts without one took 19 % of the optimum's time; on all 2 200
#: layouts of the full reproduction it kept every answer of the patience rule alone (docs/optimal.md).
INFEASIBLE_PATIENCE = 3
#: A start must raise the best objective by more than this fraction to count as an improvement.
IMPROVE_RTOL = 1e-6
#: Most SLSQP runs per start for that.
PAIR_ROUNDS = 4


class OptimalOptions(SolverOptions):
    """Options of the centralised optimum (defaults chosen here)."""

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
        if isinstance(value, list):
            return tuple(value)
        return value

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


def link_reach_m(problem: ReducedProblem) -> float | None:
    """Longest UAV-FBS distance [m] at which a UAV can still reach R_min (gamma = 1), or None.

    C2's least power split is gamma* = P* / (p_t g^T g_h^R h), and C1 needs
    gamma* <= 1, so h >= P* / (p_t g^T g_h^R). Under both shipped channels
    h <= 1 / (K0 d^2 mu_min), mu_min the smallest attenuation they can give,
    which bounds d. None for other channel models.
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

    Every UAV must lie within its radar range at full power R_m = (p_t c_m / eta_min)^(1/4)
    of its target (C1 with gamma >= 0) and within :func:`link_reach_m` r of the one FBS, so
    the horizontal distance of target m to the FBS is at most R_m + r. Two targets farther
    apart than R_i + R_j + 2 r cannot both be served: no FBS position exists.
    """
    reach = link_reach_m(problem)
    if reach is None or problem.m < 2:
        return None
    radius = (problem.radar_a / problem.snr_min) ** 0.25 + reach  # [m] per target
    xy = problem.ground[:, :2]
    # The farthest pair is what matters; M is at most a few hundred, so the (M, M) distances are cheap.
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


def procedure_note(options: OptimalOptions | None = None) -> str:
    """How the optimum is obtained with ``options`` (default: the defaults), in one paragraph of Markdown.

    The reproduction's report prints it next to the gaps, so that a reader can judge them: the
    optimum is a multi-start local solver, and this says which starts and which stop rule.
    """
    o = options or OptimalOptions()
    seeds = ", ".join(o.seed_methods) or "none"
    if o.nlp_solver == "ipopt":
        solver = (
            f"IPOPT (casadi's build, MUMPS, exact sparse derivatives) on the {o.formulation} formulation, "
            f"at most {o.nlp_max_iter} iterations per solve"
        )
        if o.patience is None:
            rule = (
                f"up to M = {LARGE_M - 1} the starts are polished in that order until {IPOPT_PATIENCE} in a row "
                f"have not raised the best feasible objective by more than {IMPROVE_RTOL:g} relative; from M = "
                f"{LARGE_M} on the random starts come right after the seed methods' answers, all of those are "
                f"polished, and a patience of {IPOPT_PATIENCE_LARGE} then applies to the hub starts"
            )
        if o.patience != 0 and o.infeasible_patience:
            rule += f"; polishing also stops after {o.infeasible_patience} starts when none gave a feasible answer"
        else:
            rule = "every start is polished" if o.patience == 0 else f"patience {o.patience} in the order given"
    else:
        solver = f"SLSQP on the {o.formulation} formulation"
        rule = "every start is polished" if not o.patience else f"patience {o.patience} in the order given"
    return (
        f"The optimum is the best audited feasible candidate of a multi-start local NLP solver: {solver}. "
        f"Starts: the answers of {seeds} (each also a candidate as it is, so the optimum is never below a "
        f"feasible heuristic answer), {o.hub_starts} hub starts (the FBS above one of the most central targets) "
        f"and {o.starts} seeded random starts; {rule}. It is a local method, so a gap is a lower bound on the "
        "distance to the global optimum (docs/optimal.md)."
    )


# --- starts and the multi-start driver -------------------------------------------------------


def single_blas_thread() -> contextlib.AbstractContextManager[Any]:
    """Limit BLAS to one thread while SLSQP runs, when threadpoolctl is installed.

    SLSQP solves many small dense least-squares problems; OpenBLAS's thread
    hand-off costs more than the work (2-10x slower measured on 2 cores).
    """
    if threadpool_limits is None:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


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
        """What ``result.info["candidates"]`` records: origin, audit and SLSQP's own status and message."""
        verdict = {"objective": self.objective, "feasible": self.feasible, "violation": self.violation}
        return {"start": self.label, **verdict, **self.report}


def hub_starts(scenario: Scenario, count: int) -> list[Start]:
    """Starts with every UAV at its start position and the FBS just above one target (a *hub*).

    Local optima of P differ mainly in which UAVs the FBS sits close to, so
    one start per hub covers them systematically. The ``count`` hubs used
    are those with the smallest distance to their farthest target (the most
    central); gamma starts at 0.5.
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
    """``count`` seeded random layouts: each UAV near its target, random gamma, FBS above a random target.

    The FBS above one target mirrors the structure P2 tends to: the sum rate
    is largest when the FBS sits close to some UAV.
    """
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


@register
class Optimal(LifecycleSolver):
    """Centralised multi-start SLSQP reference for problem P.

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

        SLSQP's workspace for n variables and r constraint rows is
        n(n+1)/2 + 3 r n + 8 n^2 + O(n + r) floats (scipy's ``_slsqp_py``),
        its copy of the constraint normals r n more, and the Jacobian this
        module builds (and caches) 2 r n; r counts the C3 rows of the pairs
        watched at the start. It bounds IPOPT's need too: the interference sum couples every rate
        constraint to every UAV, so its Hessian is dense, (3M + 3)^2 / 2 floats before MUMPS' fill-in.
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

    def polish(
        self, start: Start, problem: Problem | None = None, max_iter: int | None = None
    ) -> tuple[Start, dict[str, Any]]:
        """Run SLSQP on ``problem`` (the tightened P by default) from ``start``; the answer and SLSQP's report.

        Up to ``all_pairs_max`` UAV pairs, C3 has a row for every pair. Beyond,
        it covers only the pairs within ``WATCH_D_G`` d_g of each other at the
        start (far pairs cannot be active, and every row makes SLSQP's
        least-squares steps dearer); when the answer brings another pair
        within ``NEAR_D_G`` d_g, it joins and SLSQP runs again from there. The
        audit checks every pair regardless.
        """
        pr_all = problem or self.problem
        if self.options.nlp_solver == "ipopt" and isinstance(pr_all, ReducedProblem):
            return self._ipopt(start, pr_all, max_iter)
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
            near = close_pairs(pr_all.decode(x)[0], NEAR_D_G * d_g)[0]
            key = np.setdiff1d(near[:, 0] * m + near[:, 1], watched[:, 0] * m + watched[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                missed = not np.all(pr.constraints(x) >= -NEAR_FEASIBLE)
            # No new pair, or SLSQP could not even meet the watched rows: more rows will not help.
            if len(key) == 0 or missed or rounds >= PAIR_ROUNDS:
                break
            watched = np.vstack([watched, np.column_stack([key // m, key % m])])
        uavs, gamma, fbs = pr_all.decode(x)
        report = {
            "slsqp_status": int(res.status),
            "slsqp_message": str(res.message),
            "nit": nit,
            "pair_rounds": rounds,
            "pairs_watched": len(watched),
        }
        return Start(f"{start.label}+slsqp", uavs.copy(), gamma.copy(), fbs.copy()), report

    def _ipopt(self, start: Start, problem: ReducedProblem, max_iter: int | None) -> tuple[Start, dict[str, Any]]:
        """IPOPT with lazy C3 rows (:mod:`uavjrc.solvers.nlp_ipopt`) from ``start``; the answer and its report."""
        key = id(problem)
        if key not in self._polishers:
            o = self.options
            radius = o.neighbour_d_g * self.params.d_g_m
            self._polishers[key] = IpoptPolisher(problem, o.nlp_max_iter, radius, o.lazy_rounds)
        x, outcome = self._polishers[key].polish(problem.encode(start.uavs, start.gamma, start.fbs), max_iter)
        uavs, gamma, fbs = problem.decode(x)
        return Start(f"{start.label}+ipopt", uavs.copy(), gamma.copy(), fbs.copy()), outcome.report()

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

    def candidates_from(self, start: Start, max_iter: int | None = None, as_is: bool = True) -> list[Candidate]:
        """The start as is, its SLSQP answer and, if that misses feasibility narrowly, a stricter re-run.

        SLSQP can stop (iteration limit, or no descent direction) a hair
        outside the tightened constraints; a second run from there with a
        hundred times the margin almost always lands inside.
        """
        out = [self.audit(start, {"polished": False})] if as_is else []
        polished, report = self.polish(start, max_iter=max_iter)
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
        self.patience, self._best, self._idle, self._patience_out = patience, -math.inf, 0, False
        # the large-M schedule always polishes the starts ahead of the hubs (warm, seeds, random)
        self._always = (
            len(self.start_list) - min(self.options.hub_starts, self.scenario.n_targets) if self.large() else 0
        )

    def has_next(self) -> bool:
        return not self._patience_out and self.done < len(self.start_list)

    def next(self) -> None:
        """Audit the next start as is and polished (as is only, when provably infeasible).

        With a patience of P > 0, polishing stops once P starts in a row have
        not raised the best audited feasible objective by more than
        ``IMPROVE_RTOL``: IPOPT lands on the same point from most starts, so
        the rest would mostly repeat it. 0 polishes every start. In the
        large-M schedule (:meth:`large`) every start before the hub starts
        (the seed methods' answers and the random starts) is polished first.
        With a patience, polishing also stops after ``infeasible_patience``
        starts when none of them gave a feasible candidate.
        """
        start = self.start_list[self.done]
        self.done += 1
        if self.certificate is not None:  # provably no feasible point: no NLP runs
            self.candidates.append(self.audit(start, {"polished": False}))
            return
        # threadpoolctl's library scan costs ~1.5 ms a call, and IPOPT's MUMPS does not use it
        blas = single_blas_thread() if self.options.nlp_solver == "slsqp" else contextlib.nullcontext()
        with blas:
            self.candidates += self.candidates_from(start)
        top = max((c.objective for c in self.candidates if c.feasible), default=-math.inf)
        best = self._best
        improved = top > best + IMPROVE_RTOL * abs(best) if math.isfinite(best) else math.isfinite(top)
        self._best, self._idle = (top, 0) if improved else (best, self._idle + 1)
        patience_out = self._idle >= self.patience and self.done >= self._always
        # no start has led anywhere feasible: on the layouts measured, later starts did not either
        hopeless = not math.isfinite(self._best) and 0 < self.options.infeasible_patience <= self.done
        self._patience_out = bool(self.patience) and (patience_out or hopeless)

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
    "single_blas_thread",
]
