"""Options whose choices are a registry's names, read when the command runs.

A method or a runtime adapter registered after import (a plugin, a test) is
a choice as soon as it is registered: there is no list here to edit. The
help shows the choices as the registry has them when it is drawn.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import click

from ..core.errors import InputError


class RegisteredName(click.ParamType):
    """One of the names ``choices()`` gives; ``check(name)`` raises the registry's own error for another.

    Parameters
    ----------
    choices : callable
        The names, e.g. :func:`uavjrc.solvers.methods`.
    check : callable
        Raises :class:`InputError` for a name the registry does not know
        (e.g. :func:`uavjrc.solvers.solver_class`); the error is addressed
        to the option.
    """

    name = "name"

    def __init__(self, choices: Callable[[], Sequence[str]], check: Callable[[str], Any]) -> None:
        self.choices, self.check = choices, check

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "[" + "|".join(self.choices()) + "]"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> str:
        for name in self._names(str(value)):
            try:
                self.check(name)
            except InputError as exc:
                raise InputError(exc.problem, _option(param)) from None
        return str(value)

    def shell_complete(self, ctx: click.Context, param: click.Parameter, incomplete: str) -> list[Any]:
        from click.shell_completion import CompletionItem

        return [CompletionItem(name) for name in self.choices() if name.startswith(incomplete)]

    def _names(self, value: str) -> list[str]:
        return [value]


class RegisteredNames(RegisteredName):
    """A comma-separated list of registered names (``djrc,froc``), kept as the text it was given."""

    name = "names"

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return super().get_metavar(param, ctx) + ",..."

    def _names(self, value: str) -> list[str]:
        return [name.strip() for name in value.split(",") if name.strip()]


def _option(param: click.Parameter | None) -> str:
    """The option's name as typed (``--method``), for the error line."""
    return max(param.opts, key=len) if param is not None and param.opts else "value"


def method_choice() -> RegisteredName:
    """Any method of the solver registry."""
    from ..solvers import methods, solver_class

    return RegisteredName(methods, solver_class)


def method_list(choices: Callable[[], Sequence[str]] | None = None) -> RegisteredNames:
    """Methods of the solver registry, comma-separated; the help lists ``choices()`` (default: all)."""
    from ..solvers import methods, solver_class

    return RegisteredNames(choices or methods, solver_class)


def runtime_method_choice() -> RegisteredName:
    """A method of the runtime's adapter registry (what ``uavjrc swarm`` can run)."""

    def choices() -> Sequence[str]:
        from ..runtime.methods import runtime_methods

        return runtime_methods()

    def check(name: str) -> Any:
        from ..runtime.methods import adapter_class

        return adapter_class(name)

    return RegisteredName(choices, check)


__all__ = ["RegisteredName", "RegisteredNames", "method_choice", "method_list", "runtime_method_choice"]
