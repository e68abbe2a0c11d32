"""``uavjrc mission``, ``export`` and ``view``: a result's mission and the files made from it.

``export --format`` offers every registered format (:mod:`uavjrc.formats.registry`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from ..core.errors import InputError
from ..formats import FORMATS, export_format, format_names
from ..formats.registry import check_options as check_format_options
from .common import _check_out, _echo, _load_result, _read_json, _same_file, _write, split_settings

#: ``export --format`` help: every registered format with its line (uavjrc.formats.registry).


class RegisteredFormats(click.Choice):
    """``--format``'s choices: the export formats registered when the command runs (not when it was defined)."""

    def __init__(self) -> None:
        super().__init__([])

    @property  # type: ignore[override]
    def choices(self) -> tuple[str, ...]:
        return format_names()

    @choices.setter
    def choices(self, value: object) -> None:  # click's __init__ assigns it; the registry is the one list
        pass


def _format_help() -> str:
    return "; ".join(f"{f.name}: {f.help}" for f in FORMATS.values()) + "."


def _mission_of(path: str, launch: Sequence[str]) -> dict[str, Any]:
    """The mission of ``path`` as a dict: a mission JSON as it is, or a result JSON planned first."""
    from ..formats.georef import is_mission

    data = _read_json(path)
    if is_mission(data):
        from ..flight import load_mission

        if launch:
            raise InputError(
                "applies to a result; a mission keeps its sites (plan it again with 'uavjrc mission')", "--launch"
            )
        return load_mission(path).to_dict()
    from .flight import plan_from_cli

    result = _load_result(path, need_origin=True)
    return plan_from_cli(result, launch, {}, path).to_dict()


@click.command("export")
@click.argument("path", type=str)
@click.option("--format", "fmt", type=RegisteredFormats(), required=True, help=_format_help())
@click.option(
    "--firmware", type=click.Choice(["px4", "ardupilot"]), default=None, help="qgc, wpl: the autopilot [px4]."
)
@click.option(
    "--out", type=click.Path(), required=True, help="File (geojson, kml, manifest) or folder (qgc, wpl) to write."
)
@click.option("--launch", multiple=True, metavar="LAT,LON[xPADS]", help="Result only: launch sites replacing its own.")
@click.option("--start", default=None, metavar="ISO8601", help="kml: UTC time of mission time 0 [2000-01-01T00:00Z].")
def export_cmd(path: str, fmt: str, firmware: str | None, out: str, launch: tuple[str, ...], start: str | None) -> None:
    """Export a mission (or a result, planned first) to maps, flight plans or the manifest.

    geojson, kml and manifest write one file; qgc and wpl one plan per vehicle into the folder OUT.
    """
    from ..formats import plans

    form = export_format(fmt)
    if form.kind == "plans":
        if _same_file(Path(out), Path(path)):
            raise InputError(f"is the input file {path}; write the plans into a folder", out, "--out")
    else:
        _check_out(out, path)
    check_format_options(form, {"firmware": firmware, "start": start})
    when = _start_time(start) if start is not None else None
    mission = _mission_of(path, launch)
    if form.kind == "plans":
        files = plans.mission_plans(mission, fmt, firmware or "px4", path)
        stale = plans.write_plan_set(out, files)
        _echo(f"wrote {len(files)} {fmt} plans into {out}: {', '.join(files)}")
        if stale:
            _echo(f"removed {len(stale)} stale plans of an earlier export from {out}: {', '.join(stale)}")
        return
    options = {"start": when} if "start" in form.options and when is not None else {}
    _write(out, form.write(mission, path, **options))
    _echo(f"wrote {out}")


def _start_time(text: str) -> Any:
    """``--start`` as an aware UTC datetime (a time without a zone is taken as UTC)."""
    from datetime import UTC, datetime

    try:
        moment = datetime.fromisoformat(text)
    except ValueError:
        raise InputError(f"expected an ISO 8601 time such as 2026-05-01T08:00:00Z, got {text!r}", "--start") from None
    return moment.replace(tzinfo=UTC) if moment.tzinfo is None else moment.astimezone(UTC)


@click.command("view")
@click.argument("path", type=str)
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="HTML page to write.")
def view_cmd(path: str, out: str) -> None:
    """Write an interactive view of a result (3-D) or a mission (map with a time slider) as one offline page."""
    from ..formats.georef import is_mission

    _check_out(out, path)
    if is_mission(_read_json(path)):
        from ..flight import load_mission
        from ..formats.view import mission_view_html

        _write(out, mission_view_html(load_mission(path).to_dict()))
    else:
        from ..formats.view import view_html

        _write(out, view_html(_load_result(path, need_origin=False)))
    _echo(f"wrote {out}")


@click.command("mission")
@click.argument("path", type=str)
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Mission JSON to write.")
@click.option(
    "--launch",
    "launches",
    multiple=True,
    metavar="LAT,LON[xPADS]",
    help="A launch site [deg] with PADS pads (default 1); repeatable; replaces the result's sites.",
)
@click.option("--set", "settings", multiple=True, metavar="vehicle.KEY=VALUE", help="Override a vehicle key.")
def mission_cmd(path: str, out: str, launches: tuple[str, ...], settings: tuple[str, ...]) -> None:
    """Plan the flights of a result's UAVs and FBS from the launch sites to their stations and back."""
    from .flight import plan_from_cli

    _check_out(out, path)
    params, options = split_settings(settings)
    if options or any(not k.startswith(("vehicle.", "fbs_vehicle.")) for k in params):
        name = sorted([*options, *(k for k in params if "." not in k)])[0]
        raise InputError("mission takes only vehicle.KEY and fbs_vehicle.KEY", "--set", name)
    result = _load_result(path, need_origin=bool(launches))
    mission = plan_from_cli(result, launches, params, path)
    _write(out, mission.to_json() + "\n")
    _echo(f"wrote {out}: " + mission.summary_line())
