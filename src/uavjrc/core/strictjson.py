"""The one strict JSON reader: every file and message the package reads as JSON goes through :func:`loads`.

JSON as Python's :mod:`json` reads it is looser than the standard: it takes
``NaN``, ``Infinity`` and ``-Infinity``, integers of any length (Python needs
seconds for a few thousand digits, and no float holds them) and duplicate
keys (the last one silently wins). :func:`loads` refuses all three, naming
the file and the field (``uavs[0][2]``, ``features[3].properties``) in one
:class:`~uavjrc.core.errors.InputError`, and turns a syntax error or a document
nested too deeply into one as well.

The check costs nothing on valid input: the parser's hooks only mark what
they meet, and the document is searched for the mark (to name its field)
only when one was made.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

from .errors import InputError
from .numeric import MAX_INTEGER_DIGITS
from .util import read_text

#: The non-finite constants of Python's JSON reader (none of them is JSON).
NON_FINITE = ("NaN", "Infinity", "-Infinity")


class _Mark(str):
    """What the parser met instead of a value: the refusal, kept until its field is known."""

    __slots__ = ("problem",)

    def __new__(cls, problem: str) -> _Mark:
        mark = super().__new__(cls, problem)
        mark.problem = problem
        return mark


class _DuplicateKeys(dict):
    """An object with a key given twice (the key is :attr:`key`); its first value is kept."""

    key: str = ""


def loads(
    text: str | bytes,
    source: str | None = None,
    *,
    allow: Collection[str] = (),
    max_digits: int = MAX_INTEGER_DIGITS,
) -> Any:
    """Parse strict JSON, raising one :class:`InputError` naming ``source`` and the field on bad input.

    Parameters
    ----------
    text : str or bytes
        The document.
    source : str, optional
        The file (or other origin) named in errors.
    allow : collection of str
        Non-finite constants to accept as floats (e.g. ``{"-Infinity"}`` where a
        decibel value may be -inf); every other one is refused.
    max_digits : int
        Longest integer literal accepted [digits] (400 by default: beyond, no
        64-bit float holds it).

    Returns
    -------
    Any
        The parsed value.

    Raises
    ------
    InputError
        Invalid JSON; a refused constant, an integer longer than ``max_digits``,
        or a key given twice in one object (with the field where it is).
    """
    marked = False

    def constant(name: str) -> float | _Mark:
        nonlocal marked
        if name in allow:
            return float(name)
        marked = True
        return _Mark(f"{name} is not a valid JSON number (use finite numbers)")

    def integer(literal: str) -> int | _Mark:
        nonlocal marked
        digits = len(literal.lstrip("-"))
        if digits > max_digits:
            marked = True
            return _Mark(f"a {digits}-digit integer is too large for a 64-bit float")
        return int(literal)

    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        nonlocal marked
        out = dict(items)
        if len(out) == len(items):
            return out
        marked = True
        seen: set[str] = set()
        twice = next(k for k, _ in items if k in seen or seen.add(k))  # type: ignore[func-returns-value]
        dup = _DuplicateKeys(reversed(items))  # the first value of each key, in no particular order
        dup.key = twice
        return dup

    try:
        data = json.loads(text, parse_constant=constant, parse_int=integer, object_pairs_hook=pairs)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", source) from None
    except RecursionError:
        raise InputError("invalid JSON (nested too deeply)", source) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"invalid JSON (not UTF-8: {exc.reason})", source) from None
    if marked:
        field, problem = _first_mark(data)
        raise InputError(problem, source, field or None)
    return data


def read_json(path: str | Path, **options: Any) -> Any:
    """Read the file at ``path`` (bounded, :func:`~uavjrc.core.util.read_text`) and parse it with :func:`loads`."""
    return loads(read_text(path), str(path), **options)


def _first_mark(data: Any) -> tuple[str, str]:
    """Field and problem of the first refusal in document order (searched without recursion)."""
    for where, value in _walk(data):
        if isinstance(value, _Mark):
            return where, value.problem
        if isinstance(value, _DuplicateKeys):
            key = f"{where}.{value.key}" if where else value.key
            return key, "key given twice in one object"
    raise AssertionError("a parser hook marked a refusal that is not in the document")  # pragma: no cover


def _walk(data: Any) -> Iterator[tuple[str, Any]]:
    """Every value with its field path (``a.b[2]``), parents before children, in document order."""
    stack = [("", data)]
    while stack:
        where, value = stack.pop()
        yield where, value
        if isinstance(value, dict):
            items = [(f"{where}.{k}" if where else str(k), v) for k, v in value.items()]
        elif isinstance(value, list):
            items = [(f"{where}[{k}]", v) for k, v in enumerate(value)]
        else:
            continue
        stack.extend(reversed(items))


__all__ = ["NON_FINITE", "loads", "read_json"]
