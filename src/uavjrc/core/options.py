"""The one base of every validated settings model: :class:`StrictOptions`.

Parameters, airframes, solver options and network options are pydantic
models that share one policy: immutable, unknown names refused, a boolean is
not a number and a string not a float, NaN and infinities refused. A bad
value ends as one :class:`~uavjrc.core.errors.InputError` naming the field
(``params.p_total_w``, ``max_iter``), never as pydantic's multi-line report.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, Self

from pydantic import BaseModel, ConfigDict, ValidationError

from .errors import InputError


def pydantic_problem(err: Mapping[str, Any]) -> str:
    """One short line from one pydantic error: ``must be greater than 0, got -1.0``.

    Parameters
    ----------
    err : mapping
        One entry of :meth:`pydantic.ValidationError.errors`.
    """
    msg = str(err.get("msg", "invalid value")).removeprefix("Value error, ")
    if msg.startswith("Input should be "):
        msg = "must be " + msg.removeprefix("Input should be ")
    value = err.get("input")
    if err.get("loc") and not isinstance(value, Mapping | list | tuple) and "got" not in msg:
        msg += f", got {value!r}"
    return " ".join(msg.split())


class StrictOptions(BaseModel):
    """Validated, immutable settings; a bad one raises :class:`InputError` naming its field.

    Subclasses say how errors name fields: ``error_prefix`` goes before the
    field's path (``"params."``), ``error_field`` is named when the error
    has no field (a check across fields), and ``unknown_problem`` (with
    ``{known}``, the field names) replaces pydantic's text for an unknown name.
    """

    # strict: a boolean is not an integer and a string is not a number
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

    error_prefix: ClassVar[str] = ""
    error_field: ClassVar[str | None] = None
    unknown_problem: ClassVar[str | None] = None

    def __init__(self, **values: Any) -> None:
        try:
            super().__init__(**values)
        except ValidationError as exc:
            raise self.input_error(exc) from None

    @classmethod
    def input_error(cls, exc: ValidationError, source: str | None = None) -> InputError:
        """The first error of ``exc`` as one :class:`InputError` naming ``source`` and the field."""
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err.get("loc", ()))
        if err["type"] == "extra_forbidden" and cls.unknown_problem is not None:
            problem = cls.unknown_problem.format(known=", ".join(cls.model_fields))
        else:
            problem = pydantic_problem(err)
        return InputError(problem, source, f"{cls.error_prefix}{loc}" if loc else cls.error_field)

    @classmethod
    def parse(cls, values: Mapping[str, Any], source: str | None = None) -> Self:
        """Validate ``values`` into a model; an :class:`InputError` names ``source`` (if it names none)."""
        try:
            return cls(**values)
        except InputError as exc:
            raise (exc.with_source(source) if source else exc) from None


__all__ = ["StrictOptions", "pydantic_problem"]
