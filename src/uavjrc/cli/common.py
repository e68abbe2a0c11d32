"""What every command shares: ``--set`` parsing, reading inputs, writing outputs, one-line messages."""

from __future__ import annotations

import difflib
import json
import math
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from ..core.errors import InputError
from ..core.numeric import MAX_INTEGER_DIGITS, short_repr
from ..core.params import PARAM_NAMES

EXIT_BAD_INPUT = 2
_INTEGER = re.compile(r"\s*[+-]?\d+\s*")


def parse_value(text: str, name: str = "") -> Any:
    """Turn ``--set`` text into a number, a boolean or a string.

    An integer longer than :data:`~uavjrc.core.numeric.MAX_INTEGER_DIGITS` digits is
    refused (no float holds it; Python would not even parse 4300 digits).
    """
    if _INTEGER.fullmatch(text) and len(text.strip().lstrip("+-")) > MAX_INTEGER_DIGITS:
        digits = len(text.strip().lstrip("+-"))
        raise InputError(f"a {digits}-digit integer is too large for a 64-bit float", "--set", name)
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text.strip()


def split_settings(settings: Sequence[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split ``name=value`` strings into parameter overrides and solver options."""
    params: dict[str, Any] = {}
    options: dict[str, Any] = {}
    for item in settings:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(f"expected name=value, got {item!r}", "--set")
        if name in PARAM_NAMES or name.startswith(("vehicle.", "fbs_vehicle.")):  # the scenario's tables
            number = parse_value(value, name)
            if isinstance(number, bool) or not isinstance(number, int | float):
                raise InputError(f"must be a number, got {short_repr(value)}", "--set", name)
            params[name] = number
        else:
            options[name] = parse_value(value, name)
    return params, options


def _load(path: str, params: dict[str, Any]):
    from ..scenario.scenario import load_scenario

    return load_scenario(path, params)


def _read_json(path: str) -> dict[str, Any]:
    """Parse a JSON object from ``path``; NaN and Infinity (not JSON) are refused by field."""
    from ..core.util import read_text

    text = read_text(path)
    try:
        data = json.loads(text, parse_constant=_NonFinite, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", path) from None
    except RecursionError:
        raise InputError("invalid JSON (nested too deeply)", path) from None
    if not isinstance(data, dict):
        raise InputError("must hold a JSON object with targets, uavs, gamma and fbs", path)
    bad = _find_non_finite(data, "")
    if bad is not None:
        where, constant = bad
        if isinstance(constant, _HugeInt):
            problem = f"a {len(constant.lstrip('-'))}-digit integer is too large for a 64-bit float"
        else:
            problem = f"{constant} is not a valid JSON number (use finite numbers)"
        raise InputError(problem, path, where or None)
    return data


class _NonFinite(str):
    """Marker for a NaN / Infinity / -Infinity literal met while parsing JSON."""


class _HugeInt(_NonFinite):
    """Marker for an integer literal longer than :data:`~uavjrc.core.numeric.MAX_INTEGER_DIGITS` digits."""


def _parse_int(text: str) -> int | _HugeInt:
    return _HugeInt(text) if len(text.lstrip("-")) > MAX_INTEGER_DIGITS else int(text)


def _find_non_finite(value: Any, where: str) -> tuple[str, str] | None:
    """Path (``uavs[0][2]``) and text of the first NaN/Infinity literal (or huge integer) inside parsed JSON."""
    if isinstance(value, _NonFinite):
        return where, value
    if isinstance(value, dict):
        items: Any = ((f"{where}.{k}" if where else str(k), v) for k, v in value.items())
    elif isinstance(value, list):
        items = ((f"{where}[{k}]", v) for k, v in enumerate(value))
    else:
        return None
    for sub, item in items:
        bad = _find_non_finite(item, sub)
        if bad is not None:
            return bad
    return None


def _no_options(options: dict[str, Any]) -> None:
    if options:
        from ..core.params import _unknown_name

        name = sorted(options)[0]
        raise InputError(_unknown_name(name), "--set", name)


def _channel(name: str, source: str = "--channel") -> Any:
    """The channel model called ``name`` (InputError naming ``source`` if there is none)."""
    from ..core.channel import make_channel

    try:
        return make_channel(name)
    except ValueError as exc:
        raise InputError(str(exc), source, None if source == "--channel" else "channel") from None


def _write(out: str, text: str) -> None:
    """Write an output file atomically, turning an OS failure into a one-line error."""
    from ..core.util import atomic_write_text

    try:
        atomic_write_text(Path(out), text)
    except InputError as exc:  # a FIFO, device or socket that appeared since _check_out
        raise InputError(exc.problem, out, "--out") from None
    except OSError as exc:
        raise InputError(f"cannot write file ({exc.strerror or exc})", out, "--out") from None


def check_options(options: dict[str, Any], model: Any, method: str) -> None:
    """Refuse, before any work, a ``--set`` name that is neither a parameter nor an option of ``method``,
    or an option value its ``Options`` model rejects."""
    known = model.model_fields
    for name in options:
        if name not in known:
            close = difflib.get_close_matches(name, [*PARAM_NAMES, *known], n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f" (options: {', '.join(known)})"
            raise InputError(f"neither a parameter name nor an option of method {method!r}{hint}", "--set", name)
    model.parse(options, "--set")


def _check_out(out: str | None, *inputs: str) -> None:
    """Refuse, before any work, an ``--out`` that names a folder, one of the input files, or an
    existing FIFO, device or socket (an output is a regular file or a new name)."""
    from ..core.util import check_output_file

    if out is None:
        return
    if out.endswith(("/", os.sep)) or Path(out).is_dir():
        raise InputError("is a folder; give the name of the file to write", out, "--out")
    check_output_file(out, "--out")
    for given in inputs:
        if _same_file(Path(out), Path(given)):
            raise InputError(f"is the input file {given}; write the output to another file", out, "--out")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def printable(text: str, stream: Any = None) -> str:
    """``text`` as the stream can print it: undecodable file-name bytes (and anything else
    the stream's encoding lacks) as backslash escapes instead of a UnicodeEncodeError."""
    encoding = getattr(stream or sys.stdout, "encoding", None) or "utf-8"
    try:  # file-name bytes that are not UTF-8 arrive as surrogate escapes (PEP 383)
        raw = text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    except UnicodeEncodeError:  # any other lone surrogate (e.g. from JSON "\ud800")
        raw = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return raw.encode(encoding, "backslashreplace").decode(encoding)


def _echo(text: str, err: bool = False) -> None:
    click.echo(printable(text, sys.stderr if err else sys.stdout), err=err)


def _result_json(result: Any) -> str:
    """The result JSON text (``eta_total_db`` is null when every gamma = 1 leaves no radar SNR)."""
    return result.to_json() + "\n"


def _db(value: float) -> float:
    return 10.0 * math.log10(value) if value > 0 else -math.inf


SET_OPTION = click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="NAME=VALUE",
    help="Override a parameter (docs/reference.md §1 names) or a solver option; repeatable.",
)
CHANNEL_OPTION = click.option(
    "--channel",
    default=None,
    help="Channel model: fixed (paper) or elevation, with its defaults [default: the scenario's [channel]].",
)


def _load_result(path: str, need_origin: bool) -> Any:
    """A result JSON as a :class:`SolveResult` (with an origin, when ``need_origin``)."""
    from ..formats.georef import require_geo
    from ..scenario.result import SolveResult

    data = _read_json(path)
    try:
        result = SolveResult.from_dict(data, source=path)
    except InputError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"is not a result JSON ({exc})", path) from None
    if need_origin:
        require_geo(result, path)
    return result


def _number_list(text: str | None, kind: type, option: str) -> list[Any] | None:
    """Parse ``"2,4,6"`` into numbers of ``kind`` (``None`` passes through)."""
    if text is None:
        return None
    try:
        values = [kind(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise InputError(f"expected comma-separated {kind.__name__}s, got {text!r}", option) from None
    if not values:
        raise InputError("name at least one value", option)
    return values


def _method_source(exc: InputError, option: str) -> InputError:
    """A resource refusal of :func:`uavjrc.solve` (source ``method``) re-addressed to the command's option."""
    return InputError(exc.problem, option, exc.field) if exc.source == "method" else exc
