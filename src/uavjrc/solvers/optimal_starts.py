"""The optimum's multi-start: its starts, its stop rule, and the proof that spares it on hopeless layouts.

:class:`uavjrc.solvers.optimal.Optimal` polishes the starts built here one by
one (:func:`hub_starts`, :func:`random_starts`, next to the seed methods'
answers) and asks a :class:`StopRule` after each whether to go on; where
:func:`infeasibility_certificate` proves problem P infeasible it runs no NLP
at all. The measurements behind every constant are in docs/optimal.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.channel import ElevationAngleChannel, FixedProbabilityChannel
from ..core.numeric import Array
from ..core.system import fbs_floor
from ..scenario.scenario import Scenario
from .common import start_positions
from .nlp import ReducedProblem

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


@dataclass
class StopRule:
    """When the multi-start stops polishing: a patience, the starts polished in any case, a hopeless count.

    After each polished start, :meth:`record` takes the best audited feasible objective so far
    (-inf if none) and says whether to stop: once ``patience`` (> 0) starts in a row have not
    raised it by more than :data:`IMPROVE_RTOL` relative and at least ``always`` starts are done,
    or once ``infeasible_patience`` (> 0) starts are done and none gave a feasible candidate.
    A patience of 0 polishes every start. It counts starts, never time, so the answer is the same
    on any machine, worker or resume.
    """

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
        # no start has led anywhere feasible: on the layouts measured, later starts did not either
        hopeless = not math.isfinite(self.best) and 0 < self.infeasible_patience <= self.done
        self.stopped = bool(self.patience) and (patience_out or hopeless)
        return self.stopped


__all__ = [
    "Candidate",
    "Start",
    "StopRule",
    "hub_starts",
    "infeasibility_certificate",
    "link_reach_m",
    "random_starts",
]
