"""One entry point for every method: ``solve(scenario, method=..., **options)``.

Each method lives in its own module and registers a solver class with
:func:`register`. A solver class has an ``Options`` model (validated, unknown
names rejected) and is built as ``Solver(scenario, options, channel)``; its
``run()`` returns a :class:`~uavjrc.result.SolveResult`.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol

import numpy as np

from ..channel import ChannelModel, make_channel
from ..errors import InputError
from ..result import SolveResult
from ..scenario import Scenario
from .common import SolverOptions

_REGISTRY: dict[str, type[Solver]] = {}
_BUILTIN_MODULES = ("djrc", "froc", "orfc", "optimal", "djrc_plus")


class Solver(Protocol):
    """What :func:`solve` needs from a method."""

    name: str
    Options: type[SolverOptions]

    def __init__(self, scenario: Scenario, options: SolverOptions, channel: ChannelModel) -> None: ...

    def run(self) -> SolveResult: ...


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
    scenario: Scenario, method: str = "djrc", *, channel: str | ChannelModel | None = None, **options: Any
) -> SolveResult:
    """Plan a deployment for ``scenario`` with ``method``.

    Parameters
    ----------
    scenario : Scenario
        Targets and parameters.
    method : {'djrc', 'djrc+', 'froc', 'orfc', 'optimal'} or any registered name
        The algorithm.
    channel : str or ChannelModel, optional
        UAV-FBS channel model (``'fixed'``, the paper's, by default; ``'elevation'``).
    **options
        The method's options (see each solver's ``Options``), e.g. ``max_iter``.

    Returns
    -------
    SolveResult
        The same result type for every method.
    """
    cls = solver_class(method)
    opts = cls.Options.parse(options)
    # Intermediate overflow/0-by-0 in trial steps is expected and harmless: every figure of
    # the answer is re-audited, and a non-finite one counts as a violation.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return cls(scenario, opts, make_channel(channel)).run()


__all__ = ["Solver", "methods", "register", "solve", "solver_class"]
