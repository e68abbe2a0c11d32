"""One entry point for every method: ``solve(scenario, method=..., **options)``.

Each method registers a :class:`~uavjrc.solvers.common.LifecycleSolver` class with :func:`register`.
The registry is the one list of methods: every other list (the CLI's choices, the reproduction's
methods, the report's comparisons, the optimum's starts, the figures' labels and styles) reads the
facts a class states (docs/extending.md). Whether a method also runs distributed is the runtime's
adapter registry (:func:`uavjrc.runtime.runtime_methods`), which sits above this one.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Mapping, Sequence
from typing import Any

from ..core.channel import ChannelModel, make_channel
from ..core.errors import InputError
from ..core.resources import check_fits, memory_limit
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from .common import Callback, LifecycleSolver, SolverOptions, Style, WarmStart
from .stepper import LIFECYCLE
from .warm import adapt_warm_start

_REGISTRY: dict[str, type[Solver]] = {}
_BUILTIN_MODULES = ("djrc", "froc", "orfc", "optimal", "djrc_plus")


#: What :func:`solve` needs from a method: the lifecycle, ``run`` and ``Options``.
Solver = LifecycleSolver


def register(cls: type[Solver]) -> type[Solver]:
    """Class decorator adding a solver under ``cls.name``; third-party methods use it too."""
    _REGISTRY[cls.name] = cls
    return cls


def _load_builtins() -> None:
    for module in _BUILTIN_MODULES:
        try:
            importlib.import_module(f"{__name__}.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{module}":
                raise


def methods() -> list[str]:
    """Names of every registered method."""
    _load_builtins()
    return sorted(_REGISTRY)


def _is_reference(cls: type[Solver]) -> bool:
    return bool(getattr(cls, "reference", False))


def _is_compared(cls: type[Solver]) -> bool:
    return bool(getattr(cls, "compared", not _is_reference(cls)))


def _ordered() -> list[tuple[str, type[Solver]]]:
    """The registry, built-ins first (in their modules' order), then the others in registration order."""
    _load_builtins()
    rank = {f"{__name__}.{module}": k for k, module in enumerate(_BUILTIN_MODULES)}
    items = list(_REGISTRY.items())
    return sorted(items, key=lambda item: rank.get(item[1].__module__, len(rank)))


def _own(cls: type[Solver], fact: str, default: Any) -> Any:
    """A fact the class itself states: a subclass (DJRC+ of DJRC) is another method and does not inherit it."""
    return vars(cls).get(fact, default)


def compared_methods() -> list[str]:
    """Methods the reproduction runs and draws by default (``compared``), built-ins first, in registration order."""
    return [name for name, cls in _ordered() if _is_compared(cls)]


def quick_methods() -> list[str]:
    """Compared methods that the quick reproduction runs too (``quick``, default yes), in registration order."""
    return [name for name, cls in _ordered() if _is_compared(cls) and getattr(cls, "quick", True)]


def reference_methods() -> list[str]:
    """Registered centralised yardsticks (the optimum), in registration order."""
    return [name for name, cls in _ordered() if _is_reference(cls)]


def paper_methods() -> list[str]:
    """The paper's methods (``paper``), whose claims the report checks, in registration order."""
    return [name for name, cls in _ordered() if _own(cls, "paper", False)]


def optimum_seed_methods() -> tuple[str, ...]:
    """Methods with an ``optimum_seed`` rank, lowest rank first: the optimum's first starts."""
    ranked = [(rank, name) for name, cls in _ordered() if (rank := _own(cls, "optimum_seed", None)) is not None]
    return tuple(name for _, name in sorted(ranked))


#: Colours for methods that register no style of their own (the built-ins use C0-C2 and black).
_SPARE_COLOURS = ("C4", "C5", "C6", "C8", "C9")


def method_label(method: str) -> str:
    """The name of ``method`` in tables, reports and legends (its class's ``label``, else the name)."""
    _load_builtins()
    return getattr(_REGISTRY.get(method), "label", "") or method


def method_style(method: str, index: int = 0) -> dict[str, Any]:
    """Colour, marker, label and line style of ``method`` in figures (no ``style``: spare colour ``index``, diamond)."""
    _load_builtins()
    style = getattr(_REGISTRY.get(method), "style", None) or Style(_SPARE_COLOURS[index % len(_SPARE_COLOURS)], "D")
    return {"color": style.color, "marker": style.marker, "linestyle": style.linestyle, "label": method_label(method)}


def solver_class(method: str) -> type[Solver]:
    """The solver class registered as ``method`` (raises :class:`InputError` if none)."""
    _load_builtins()
    try:
        return _REGISTRY[method]
    except KeyError:
        raise InputError(
            f"unknown method {method!r}; choose one of {', '.join(sorted(_REGISTRY))}", None, "method"
        ) from None


def solve(
    scenario: Scenario,
    method: str = "djrc",
    *,
    channel: str | Mapping[str, Any] | ChannelModel | None = None,
    callback: Callback | None = None,
    warm_start: WarmStart | None = None,
    **options: Any,
) -> SolveResult:
    """Plan a deployment for ``scenario`` with ``method``.

    Parameters
    ----------
    scenario : Scenario
        Targets and parameters.
    method : {'djrc', 'djrc+', 'froc', 'orfc', 'optimal'} or any registered name
        The algorithm.
    channel : str, mapping or ChannelModel, optional
        UAV-FBS channel model; overrides ``scenario.channel`` (the paper's ``'fixed'`` by default).
    callback : callable, optional
        Called as ``callback(iterate)`` after every iteration with the state it left (an
        :class:`~uavjrc.solvers.common.Iterate`); e.g. a :class:`~uavjrc.cli.progress.ProgressBar`.
    warm_start : SolveResult or Deployment, optional
        A deployment to start from (DJRC starts the swarm there, FROC/ORFC take its FBS, the optimum adds
        it as a start); one for other targets is adapted first (:func:`~uavjrc.solvers.warm.adapt_warm_start`),
        then raced against the cold start (:func:`_better_of`).
    **options
        The method's options (see each solver's ``Options``), e.g. ``max_iter``.

    Returns
    -------
    SolveResult
        The same result type for every method.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(
            f"scenario must be a Scenario (Scenario(targets) or load_scenario(path)), got {type(scenario).__name__}"
        )
    if not isinstance(method, str):
        raise TypeError(f"method must be a method name such as 'djrc', got {type(method).__name__}")
    cls = solver_class(method)
    opts = cls.Options.parse(options)
    model = scenario.channel if channel is None else make_channel(channel)
    check_fits(cls, scenario, opts)  # refuse, before any work, a run that cannot fit in memory
    start = None if warm_start is None else adapt_warm_start(scenario, warm_start)
    result = cls(scenario, opts, model, warm_start=start).run(callback)
    if start is not warm_start:
        result = _better_of(result, cls(scenario, opts, model).run(callback))
    return _placed(result, scenario)


def _placed(result: SolveResult, scenario: Scenario) -> SolveResult:
    """``result`` with the scenario's geographic frame, target names and vehicles (for exports)."""
    result.geo, result.target_names = scenario.geo, scenario.target_names
    result.vehicle, result.fbs_vehicle, result.launch = scenario.vehicle, scenario.fbs_vehicle, scenario.launch
    return result


#: The cold answer replaces the warm one only when better by more than this [dB]: stations had better stay put.
WARM_SLACK_DB = 0.1


def _better_of(warm: SolveResult, cold: SolveResult) -> SolveResult:
    """The warm-started answer, unless the cold one is feasible and it is not, or beats it by > WARM_SLACK_DB
    (docs/operations.md, "Warm start")."""
    if not cold.feasible:
        return warm
    if warm.feasible and cold.evaluation.eta_total_db <= warm.evaluation.eta_total_db + WARM_SLACK_DB:
        return warm
    cold.info["warm_start"] = "cold start kept: the adapted warm start ended infeasible or worse"
    return cold


def solve_batch(
    scenarios: Sequence[Scenario],
    method: str = "djrc",
    *,
    channel: str | Mapping[str, Any] | ChannelModel | None = None,
    **options: Any,
) -> list[SolveResult]:
    """Plan many independent layouts with one method: the answers of ``[solve(s, method) for s in scenarios]``.

    A class with ``run_batch(scenarios, options, channel)`` solves each group of layouts of one size,
    parameters and channel (:func:`_groups`) as one problem with a leading layout axis, bit-for-bit
    :func:`solve`'s answers; other methods (:func:`_batch_runner`) are solved one by one. Each result's
    ``elapsed_s`` is its group's wall time shared equally.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The layouts; they need not share a size or parameters.
    method, channel, **options
        As for :func:`solve` (the same for every layout).

    Returns
    -------
    list of SolveResult
        One per scenario, in order.
    """
    if isinstance(scenarios, Scenario):
        raise TypeError("scenarios must be a sequence of Scenario objects; for one layout call solve(scenario)")
    scenarios = list(scenarios)
    for scenario in scenarios:
        if not isinstance(scenario, Scenario):
            raise TypeError(f"scenarios must be Scenario objects, got {type(scenario).__name__}")
    cls = solver_class(method)
    run_batch = _batch_runner(cls)
    if run_batch is None:
        return [solve(s, method, channel=channel, **options) for s in scenarios]
    opts = cls.Options.parse(options)
    models = [s.channel if channel is None else make_channel(channel) for s in scenarios]
    results: list[SolveResult | None] = [None] * len(scenarios)
    for group in _groups(scenarios, models, cls, opts):
        members = [scenarios[i] for i in group]
        start = time.perf_counter()
        answers = run_batch(members, opts, models[group[0]])
        share = (time.perf_counter() - start) / len(group)
        for i, answer in zip(group, answers, strict=True):
            answer.elapsed_s = share
            results[i] = _placed(answer, scenarios[i])
    return results  # type: ignore[return-value]


def _batch_runner(cls: type[Solver]) -> Any:
    """``cls.run_batch``, unless a class below the one defining it changes the lifecycle (its batch would skip that)."""
    owner = next((k for k in cls.__mro__ if "run_batch" in vars(k)), None)
    if owner is None:
        return None
    below = cls.__mro__[: cls.__mro__.index(owner)]
    if any(name in vars(k) for k in below for name in LIFECYCLE):
        return None
    return cls.run_batch


def _groups(
    scenarios: Sequence[Scenario], models: Sequence[ChannelModel], cls: type[Solver], options: SolverOptions
) -> list[list[int]]:
    """Indices of the layouts that can share one solve (same size, parameters and channel), each checked
    against the memory limit as :func:`solve` does, a group cut where their estimates together exceed it."""
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, (scenario, model) in enumerate(zip(scenarios, models, strict=True)):
        check_fits(cls, scenario, options)
        key = (len(scenario.targets), scenario.params.model_dump_json(), repr(model))
        groups.setdefault(key, []).append(i)
    estimate = getattr(cls, "estimate_bytes", None)
    if estimate is None:
        return list(groups.values())
    limit, cut = memory_limit(), []
    for group in groups.values():
        each = max(1, int(estimate(scenarios[group[0]], options)))  # same size and parameters in a group
        step = max(1, limit // each)
        cut += [group[k : k + step] for k in range(0, len(group), step)]
    return cut


__all__ = [
    "Solver",
    "compared_methods",
    "method_label",
    "method_style",
    "methods",
    "optimum_seed_methods",
    "paper_methods",
    "quick_methods",
    "reference_methods",
    "register",
    "solve",
    "solve_batch",
    "solver_class",
]
