"""What the paper's evaluation computes (docs/reference.md §6): the grid, the seeds and the tasks.

This layer only *describes* work. A :class:`RunConfig` fixes everything that
determines the numbers (seeds, grids, methods); :meth:`RunConfig.jobs` turns
it into a list of small, independent, picklable jobs, each a pure function of
its own fields, so that any engine (serial, process pool, Dask) and any
order of execution give the same answers.

The two sweeps share their scenarios: a task is keyed by the scenario point
``(n_targets, p_total_w, seed)``, not by the sweep, so the point N = 10,
p_t = 30 W that lies on both sweeps is solved once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from ..core.errors import InputError
from ..core.params import Params
from ..scenario.layouts import check_layout

#: Fig. 4: number of targets N = M (the paper sweeps 2 to 20).
PAPER_TARGETS: tuple[int, ...] = tuple(range(2, 21, 2))
#: Fig. 5: total power per UAV p_t [W] (the paper sweeps 5 to 50 W).
PAPER_POWERS_W: tuple[float, ...] = tuple(float(p) for p in range(5, 51, 5))
#: Fig. 5 holds the number of targets at 10 (the paper's setting).
POWER_SWEEP_TARGETS = 10
#: The centralised optimum runs up to this many targets: every N of Fig. 4 (IPOPT, see docs/optimal.md).
OPTIMAL_MAX_TARGETS = 20
DEFAULT_SEEDS = 100
QUICK_SEEDS = 10
BASE_METHODS: tuple[str, ...] = ("djrc", "froc", "orfc", "djrc+")
#: The noise sweep (Fig. 6): comms noise PSD delta_0 [W/Hz], Table I's value first, then 10 to 30 dB lower.
NOISE_LEVELS: tuple[float, ...] = (0.5e-10, 0.5e-11, 0.5e-12, 0.5e-13)
#: The noise sweep holds N at 10 and p_t at Table I's value.
NOISE_N_TARGETS = 10
#: What ``--only`` can choose; a run computes and writes only these parts.
PARTS: tuple[str, ...] = ("fig2", "fig3", "fig4", "fig5", "noise")
OPTIMAL = "optimal"
#: The 3-target run of Figs. 2-3.
CONVERGENCE_METHOD = "djrc"


@dataclass(frozen=True)
class Sweep:
    """One of the paper's sweeps: which scenario points it visits, in plotting order.

    Attributes
    ----------
    name : str
        ``targets`` (Fig. 4) or ``power`` (Fig. 5).
    figure : str
        Output stem, e.g. ``fig4``.
    x_column : str
        The CSV column that varies along the sweep.
    x_label : str
        Axis label with units.
    points : tuple of (int, float)
        The ``(n_targets, p_total_w [W])`` of each point.
    values : tuple of float
        The swept values in plotting order, when they are not N or p_t (the noise sweep).
    """

    name: str
    figure: str
    x_column: str
    x_label: str
    points: tuple[tuple[int, float], ...]
    values: tuple[float, ...] = ()

    def x_values(self) -> list[float]:
        """The value of ``x_column`` at every point, in plotting order."""
        if self.values:
            return list(self.values)
        return [float(n if self.x_column == "n_targets" else p) for n, p in self.points]

    @property
    def figure_name(self) -> str:
        """``Fig. 4`` for ``fig4``."""
        return f"Fig. {self.figure.removeprefix('fig')}"


@dataclass(frozen=True, order=True)
class Task:
    """One random layout at one scenario point, solved by every method in ``methods``.

    Attributes
    ----------
    n_targets : int
        Number of targets N (= UAVs M).
    p_total_w : float
        Total power per UAV p_t [W].
    seed : int
        Seed of :meth:`uavjrc.Scenario.random`.
    methods : tuple of str
        Methods to run, in the order their rows are stored.
    noise_psd_w_per_hz : float, optional
        delta_0 [W/Hz] if not Table I's (the noise sweep); ``None`` keeps the default.
    layouts : str
        Layout kind of :mod:`uavjrc.scenario.layouts`: ``uniform`` (the paper's) or ``clustered``.
    """

    n_targets: int
    p_total_w: float
    seed: int
    methods: tuple[str, ...]
    noise_psd_w_per_hz: float | None = None
    layouts: str = "uniform"

    @property
    def key(self) -> str:
        """File-name-safe identity, e.g. ``n10-p30-s0007`` (``n10-p30-s0007-d5e-12`` off Table I's noise,
        ``n10-p30-s0007-clustered`` for a clustered layout)."""
        base = f"n{self.n_targets:02d}-p{self.p_total_w:g}-s{self.seed:04d}"
        base = base if self.noise_psd_w_per_hz is None else f"{base}-d{self.noise_psd_w_per_hz:g}"
        return base if self.layouts == "uniform" else f"{base}-{self.layouts}"

    @property
    def scenario_params(self) -> dict[str, float]:
        """The parameters this task sets on :meth:`uavjrc.Scenario.random`'s layout."""
        params = {"p_total_w": self.p_total_w}
        if self.noise_psd_w_per_hz is not None:
            params["noise_psd_w_per_hz"] = self.noise_psd_w_per_hz
        return params

    @property
    def cost(self) -> float:
        """Rough run time [s], used only to start long tasks first (better load balance).

        Measured orders of magnitude: about 0.01 N s per heuristic, 0.05 N s for the IPOPT optimum.
        """
        n = self.n_targets
        return sum(0.05 * n if m == OPTIMAL else 0.01 * n for m in self.methods)

    def to_dict(self) -> dict[str, Any]:
        data = {
            "kind": "layout",
            "n_targets": self.n_targets,
            "p_total_w": self.p_total_w,
            "seed": self.seed,
            "methods": list(self.methods),
        }
        if self.noise_psd_w_per_hz is not None:
            data["noise_psd_w_per_hz"] = self.noise_psd_w_per_hz
        if self.layouts != "uniform":
            data["layouts"] = self.layouts
        return data


@dataclass(frozen=True)
class ConvergenceTask:
    """The 3-target run of Figs. 2-3: DJRC on :meth:`uavjrc.Scenario.demo` with the full history."""

    method: str = CONVERGENCE_METHOD
    key: str = field(default="convergence", init=False)

    @property
    def cost(self) -> float:
        """Rough run time [s] (a 3-UAV DJRC run)."""
        return 0.1

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "convergence", "method": self.method}


#: Layouts of one scenario point solved together by :func:`uavjrc.solve_batch` (one vectorised solve
#: per method). Any size gives the same numbers (the batched answers are bit-for-bit those of
#: ``solve``). A whole point (100 layouts) was fastest: 25 s for the full run without the optimum
#: against 30-34 s with 50 (docs/reproduce.md).
BATCH_LAYOUTS = 100
#: With the optimum too: the heuristics then solve 100 layouts per vectorised call, as without it
#: (batches of 20 cost them 103 s of summed solve time in the full run against 44 s with 100), and
#: the longest points, started first, still leave both cores busy to the end (docs/optimal.md).
OPTIMAL_BATCH_LAYOUTS = 100


@dataclass(frozen=True)
class Batch:
    """Tasks of one scenario point (same N, p_t, delta_0 and methods) run as one job.

    Only the execution is grouped: each task keeps its own key, part and rows,
    so a resumed run may batch the remaining tasks differently and still
    write the same CSVs.
    """

    tasks: tuple[Task, ...]

    @property
    def key(self) -> str:
        """E.g. ``n10-p30-s0000..s0049`` (first and last task)."""
        first, last = self.tasks[0], self.tasks[-1]
        return f"{first.key}..s{last.seed:04d}"

    @property
    def cost(self) -> float:
        """Rough run time [s], the sum of its tasks'."""
        return sum(task.cost for task in self.tasks)


def batched(tasks: Sequence[Task], size: int | None = None) -> list[Batch]:
    """Group ``tasks`` by scenario point, in their order, into batches of at most ``size`` layouts.

    ``size`` defaults to :data:`BATCH_LAYOUTS`, or :data:`OPTIMAL_BATCH_LAYOUTS` for tasks with the optimum.
    """
    groups: dict[tuple[Any, ...], list[Task]] = {}
    for task in tasks:
        point = (task.n_targets, task.p_total_w, task.noise_psd_w_per_hz, task.layouts, task.methods)
        groups.setdefault(point, []).append(task)
    batches = []
    for group in groups.values():
        step = size or (OPTIMAL_BATCH_LAYOUTS if OPTIMAL in group[0].methods else BATCH_LAYOUTS)
        batches += [Batch(tuple(group[i : i + step])) for i in range(0, len(group), step)]
    return batches


Job = Task | ConvergenceTask


@dataclass(frozen=True)
class RunConfig:
    """Everything that determines the numbers of a reproduction (not how it is executed).

    Attributes
    ----------
    seeds : int
        Random layouts per point (seeds 0 .. seeds-1).
    quick : bool
        Whether ``--quick`` chose the defaults (recorded so that runs are not mixed).
    include_optimal : bool
        Whether the centralised optimum runs where N <= ``optimal_max_targets``.
    methods : tuple of str
        The compared methods (the optimum excluded).
    targets : tuple of int
        Fig. 4 grid of N.
    powers_w : tuple of float
        Fig. 5 grid of p_t [W].
    power_n_targets : int
        N held fixed along Fig. 5.
    optimal_max_targets : int
        Largest N at which the optimum runs.
    noise_levels : tuple of float
        delta_0 grid of the noise sweep [W/Hz].
    noise_n_targets : int
        N held fixed along the noise sweep.
    parts : tuple of str
        Which of :data:`PARTS` the run computes and writes.
    layouts : str
        Layout kind of every sweep (:mod:`uavjrc.scenario.layouts`): ``uniform`` (the paper's) or ``clustered``.
    """

    seeds: int
    quick: bool
    include_optimal: bool
    methods: tuple[str, ...] = BASE_METHODS
    targets: tuple[int, ...] = PAPER_TARGETS
    powers_w: tuple[float, ...] = PAPER_POWERS_W
    power_n_targets: int = POWER_SWEEP_TARGETS
    optimal_max_targets: int = OPTIMAL_MAX_TARGETS
    noise_levels: tuple[float, ...] = NOISE_LEVELS
    noise_n_targets: int = NOISE_N_TARGETS
    parts: tuple[str, ...] = PARTS
    layouts: str = "uniform"

    @property
    def default_power_w(self) -> float:
        """p_t along Fig. 4: the parameter default (Table I) [W]."""
        return Params().p_total_w

    @property
    def all_methods(self) -> tuple[str, ...]:
        """Every method that appears somewhere in the run, in row order."""
        return self.methods + ((OPTIMAL,) if self.include_optimal else ())

    def methods_at(self, n_targets: int) -> tuple[str, ...]:
        """Methods run at a point with ``n_targets`` targets."""
        with_optimal = self.include_optimal and n_targets <= self.optimal_max_targets
        return self.methods + ((OPTIMAL,) if with_optimal else ())

    def sweeps(self) -> tuple[Sweep, Sweep]:
        """Fig. 4 (targets at the default p_t) and Fig. 5 (power at ``power_n_targets``)."""
        p0 = self.default_power_w
        return (
            Sweep("targets", "fig4", "n_targets", "number of targets N = M", tuple((n, p0) for n in self.targets)),
            Sweep(
                "power",
                "fig5",
                "p_total_w",
                "total power per UAV $p_t$ [W]",
                tuple((self.power_n_targets, p) for p in self.powers_w),
            ),
        )

    def noise_sweep(self) -> Sweep:
        """Fig. 6: delta_0 swept at N = ``noise_n_targets`` and Table I's p_t."""
        point = (self.noise_n_targets, self.default_power_w)
        return Sweep(
            "noise",
            "fig6",
            "noise_psd_w_per_hz",
            "comms noise PSD $\\delta_0$ [W/Hz]",
            tuple(point for _ in self.noise_levels),
            tuple(self.noise_levels),
        )

    def chosen_sweeps(self) -> tuple[Sweep, ...]:
        """The sweeps of Figs. 4-5 that :attr:`parts` asks for."""
        return tuple(s for s in self.sweeps() if s.figure in self.parts)

    def noise_task(self, level: float, seed: int) -> Task:
        """The noise-sweep task at delta_0 = ``level`` [W/Hz]; at Table I's value it is Fig. 4's task."""
        noise = None if level == Params().noise_psd_w_per_hz else level
        methods = self.methods_at(self.noise_n_targets)
        return Task(self.noise_n_targets, self.default_power_w, seed, methods, noise, self.layouts)

    def task(self, n_targets: int, p_total_w: float, seed: int) -> Task:
        """The task of layout ``seed`` at the sweep point (``n_targets``, ``p_total_w`` [W])."""
        return Task(n_targets, p_total_w, seed, self.methods_at(n_targets), layouts=self.layouts)

    def tasks(self) -> list[Task]:
        """Every (point, seed) task of the chosen sweeps, each once, in a fixed order."""
        points = sorted({pt for sweep in self.chosen_sweeps() for pt in sweep.points})
        tasks = [self.task(n, p, s) for n, p in points for s in range(self.seeds)]
        if "noise" in self.parts:
            tasks += [self.noise_task(level, s) for level in self.noise_levels for s in range(self.seeds)]
        return list({t.key: t for t in tasks}.values())

    def jobs(self) -> list[Job]:
        """The convergence run (for Figs. 2-3) followed by every sweep task."""
        convergence = [ConvergenceTask()] if {"fig2", "fig3"} & set(self.parts) else []
        return [*convergence, *self.tasks()]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        if self.layouts == "uniform":  # the paper's layouts: the record of runs made before the choice existed
            del data["layouts"]
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}


def make_config(
    *,
    quick: bool = False,
    seeds: int | None = None,
    include_optimal: bool | None = None,
    methods: Sequence[str] | None = None,
    targets: Sequence[int] | None = None,
    powers_w: Sequence[float] | None = None,
    power_n_targets: int = POWER_SWEEP_TARGETS,
    only: Sequence[str] | None = None,
    layouts: str = "uniform",
) -> RunConfig:
    """Resolve the user's choices into a :class:`RunConfig` (raises :class:`InputError`).

    Parameters
    ----------
    quick : bool
        10 seeds per point instead of 100, and no optimum unless asked for.
    seeds : int, optional
        Overrides the number of seeds.
    include_optimal : bool, optional
        Run the centralised optimum where N <= 20. ``None`` (the default)
        means yes for a full run and no for ``quick``: the optimum alone
        would exceed the quick run's 60 s budget (see ``docs/reproduce.md``).
    methods : sequence of str, optional
        The compared methods (default djrc, froc, orfc, djrc+).
    targets, powers_w : sequence, optional
        Shrink or change the grids of Fig. 4 (N) and Fig. 5 (p_t [W]).
    power_n_targets : int
        N held fixed along Fig. 5 (the paper's 10).
    only : sequence of str, optional
        Compute and write only these of :data:`PARTS` (default: all).
    layouts : str
        ``uniform`` (the paper's layouts, the default) or ``clustered`` (:mod:`uavjrc.scenario.layouts`).
    """
    parts = tuple(dict.fromkeys(only)) if only is not None else PARTS
    unknown = [part for part in parts if part not in PARTS]
    if not parts or unknown:
        raise InputError(f"choose among {', '.join(PARTS)}, got {', '.join(unknown) or 'nothing'}", "--only")
    n_seeds = seeds if seeds is not None else (QUICK_SEEDS if quick else DEFAULT_SEEDS)
    if n_seeds < 1:
        raise InputError(f"must be at least 1, got {n_seeds}", "--seeds")
    names = tuple(dict.fromkeys(methods if methods is not None else BASE_METHODS))
    if not names or OPTIMAL in names:
        raise InputError("name at least one method; the optimum is chosen with --optimal/--no-optimal", "--methods")
    grid_n = tuple(sorted(set(targets if targets is not None else PAPER_TARGETS)))
    grid_p = tuple(sorted({float(p) for p in (powers_w if powers_w is not None else PAPER_POWERS_W)}))
    if not grid_n or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in grid_n):
        raise InputError(f"need whole numbers of targets >= 1, got {list(grid_n)}", "--targets")
    if not grid_p or any(not (math.isfinite(p) and p > 0) for p in grid_p):
        raise InputError(f"need powers > 0 W, got {list(grid_p)}", "--powers")
    if isinstance(power_n_targets, bool) or not isinstance(power_n_targets, int) or power_n_targets < 1:
        raise InputError(f"must be a whole number >= 1, got {power_n_targets!r}", "power_n_targets")
    optimal = (not quick) if include_optimal is None else bool(include_optimal)
    kind = check_layout(layouts, "--layouts")
    fewest = min(*grid_n, power_n_targets)
    if kind != "uniform" and fewest < 2:
        raise InputError(f"{kind} layouts need at least 2 targets, got {fewest}", "--targets")
    return RunConfig(n_seeds, bool(quick), optimal, names, grid_n, grid_p, power_n_targets, parts=parts, layouts=kind)
