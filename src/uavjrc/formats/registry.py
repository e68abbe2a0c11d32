"""The export formats, by name: the one list that ``uavjrc export --format`` and the plan writers read.

A format is one module that registers one writer::

    @register_format("geojson", suffix=".geojson", help="map of the mission (RFC 7946)")
    def mission_geojson_text(mission, source=None): ...

A ``file`` format writes one file: ``write(mission, source, **options) -> str``. A ``plans``
format writes one flight plan per vehicle into a folder: ``write(g, v, **options) -> str`` for
a :class:`~uavjrc.formats.georef.GeoMission` ``g`` and one of its vehicles ``v``; the plan set
(names, suffix, the all-or-nothing folder) is :func:`uavjrc.formats.plans.mission_plans`.
``options`` names the ``export`` options the format takes (``firmware``, ``start``); the
command line refuses an option for a format that does not take it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from ..core.errors import InputError

Kind = Literal["file", "plans"]


@dataclass(frozen=True)
class ExportFormat:
    """One registered export format.

    Attributes
    ----------
    name : str
        The ``--format`` value.
    write : callable
        The writer (see the module's docstring for its two signatures).
    kind : {"file", "plans"}
        One file, or one plan per vehicle into a folder.
    suffix : str
        File suffix of the file or of each plan (``.plan``).
    options : tuple of str
        The ``export`` options it takes.
    help : str
        One line for ``uavjrc export --help`` and docs/formats.md.
    """

    name: str
    write: Callable[..., str]
    kind: Kind
    suffix: str
    options: tuple[str, ...]
    help: str


FORMATS: dict[str, ExportFormat] = {}


def register_format(
    name: str, *, suffix: str, kind: Kind = "file", options: tuple[str, ...] = (), help: str = ""
) -> Callable[[Callable[..., str]], Callable[..., str]]:
    """Register the decorated writer as the export format ``name`` (a second one of that name is refused)."""

    def decorate(write: Callable[..., str]) -> Callable[..., str]:
        if name in FORMATS and FORMATS[name].write is not write:
            raise ValueError(f"export format {name!r} is registered twice")
        FORMATS[name] = ExportFormat(name, write, kind, suffix, tuple(options), help)
        return write

    return decorate


def format_names(kind: Kind | None = None) -> tuple[str, ...]:
    """Names of the registered formats (of one ``kind``), in registration order."""
    return tuple(n for n, f in FORMATS.items() if kind is None or f.kind == kind)


def export_format(name: str, kind: Kind | None = None) -> ExportFormat:
    """The format ``name`` (of ``kind``, if given); an :class:`InputError` on ``--format`` otherwise."""
    fmt = FORMATS.get(name)
    if fmt is None or (kind is not None and fmt.kind != kind):
        choices = format_names(kind)
        raise InputError(
            f"unknown {'plan ' if kind == 'plans' else ''}format {name!r}; choose {_joined(choices, 'or')}", "--format"
        )
    return fmt


def formats_taking(option: str) -> tuple[str, ...]:
    """Names of the formats that take the ``export`` option ``option``."""
    return tuple(n for n, f in FORMATS.items() if option in f.options)


def check_options(fmt: ExportFormat, given: dict[str, Any]) -> None:
    """Refuse each option in ``given`` (name: value or None) that ``fmt`` does not take, as ``--name``."""
    for option, value in given.items():
        if value is not None and option not in fmt.options:
            names = formats_taking(option)
            plural = "formats" if len(names) > 1 else "format"
            raise InputError(f"applies to the {_joined(names, 'and')} {plural} only", f"--{option}")


def _joined(names: tuple[str, ...], word: str) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return f" {word} ".join(names) if len(names) <= 2 else ", ".join(names[:-1]) + f" {word} " + names[-1]


__all__ = [
    "FORMATS",
    "ExportFormat",
    "check_options",
    "export_format",
    "format_names",
    "formats_taking",
    "register_format",
]
