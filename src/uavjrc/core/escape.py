"""One escaping rule per output format, for every text that comes from a user's file.

Names of targets, sites and vehicles arrive from GeoJSON, CSV, TOML and JSON
files, so they may hold anything a string can: control characters, markup,
lone surrogates (JSON's ``"\\ud800"``), path separators. Each writer passes
*every* string it writes through its format's rule, so no field is forgotten
(see docs/formats.md):

- XML (KML): characters outside XML 1.0's ``Char`` production (C0 controls
  other than tab, newline and carriage return, lone surrogates, U+FFFE, U+FFFF)
  cannot be written at all, not even as character references; they become
  U+FFFD. ElementTree escapes ``<``, ``&`` and quotes.
- JSON (GeoJSON, plans): lone surrogates are not Unicode scalar values and
  cannot be encoded as UTF-8; they become U+FFFD. ``json.dumps`` escapes the rest.
- HTML (the view): the JSON rule, then every ``<``, ``>``, ``&`` and quote is an
  entity, so a name shows as text and never becomes markup (plotly renders
  hover text and titles as HTML, including ``<a href>``).
- CSV (manifest): the JSON rule; the ``csv`` module quotes separators, quotes
  and line breaks; a text cell starting with ``=``, ``+``, ``-``, ``@``, tab or
  carriage return gets a leading ``'`` so a spreadsheet shows it instead of
  evaluating it as a formula (OWASP's advice on CSV injection).
- File names (one plan per vehicle): a vehicle name becomes a file name only
  when it is a plain name (letters, digits, ``.``, ``_``, ``-``, not starting
  with a dot); anything else is refused, never rewritten, so two vehicles can
  never end up in one file and no plan is written outside its folder.
"""

from __future__ import annotations

import html
import re
from typing import Any

from .errors import InputError

REPLACEMENT = "\ufffd"
_NOT_XML_CHAR = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")
_LONE_SURROGATE = re.compile("[\ud800-\udfff]")
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
_FILE_STEM = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}")


def xml_text(text: str) -> str:
    """``text`` with every character XML 1.0 cannot hold replaced by U+FFFD."""
    return _NOT_XML_CHAR.sub(REPLACEMENT, text)


def json_text(text: str) -> str:
    """``text`` with lone surrogates replaced by U+FFFD (so it encodes as UTF-8)."""
    return _LONE_SURROGATE.sub(REPLACEMENT, text)


def html_text(text: str) -> str:
    """``text`` safe as HTML content or attribute: :func:`json_text`, then entities for markup."""
    return html.escape(json_text(text), quote=True)


def csv_text(text: str) -> str:
    """``text`` for a CSV cell: :func:`json_text`, and a leading ``'`` before a formula-like start."""
    text = json_text(text)
    return "'" + text if text.startswith(_FORMULA_START) else text


def json_strings(value: Any) -> Any:
    """``value`` (JSON-like: dicts, lists, scalars) with :func:`json_text` applied to every string, keys too."""
    if isinstance(value, str):
        return json_text(value)
    if isinstance(value, dict):
        return {json_text(k) if isinstance(k, str) else k: json_strings(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_strings(v) for v in value]
    return value


def file_stem(name: str, source: str | None, field: str) -> str:
    """``name`` if it is safe as a file name in a plan folder, else an :class:`InputError`."""
    if not _FILE_STEM.fullmatch(name):
        shown = json_text(name).encode("unicode_escape").decode("ascii")[:60]
        raise InputError(
            f"{shown!r} cannot name a plan file (use letters, digits, '.', '_', '-', not starting with '.')",
            source,
            field,
        )
    return name


__all__ = ["REPLACEMENT", "csv_text", "file_stem", "html_text", "json_strings", "json_text", "xml_text"]
