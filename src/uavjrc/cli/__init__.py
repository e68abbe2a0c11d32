"""The ``uavjrc`` command line (docs/reference.md §5).

Bad input of any kind ends with exit status 2 and one line on stderr naming
the file, the field and what is wrong; output files are written atomically
and only once everything has succeeded.
"""

from __future__ import annotations

import difflib
import json
import math
import os
import re
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from ..core.errors import InputError
from ..core.numeric import MAX_INTEGER_DIGITS, short_repr
from ..core.params import PARAM_NAMES

EXIT_BAD_INPUT = 2
#: Largest swarm `scenario random` makes: its TOML is about 60 MB and reads back in under a
#: minute; every method refuses far smaller swarms on the default area (see docs/hardening.md).
MAX_TARGETS = 1_000_000
_INTEGER = re.compile(r"\s*[+-]?\d+\s*")


# --- parsing helpers ------------------------------------------------------------------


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


# --- commands -------------------------------------------------------------------------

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


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="uavjrc")
def cli() -> None:
    """Plan UAV swarm deployments for joint radar-communication search and rescue (DJRC)."""


@cli.group()
def scenario() -> None:
    """Make and check scenario files."""


@scenario.command("random")
@click.option("--targets", "n_targets", type=int, required=True, help="Number of targets N (= UAVs M).")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (numpy PCG64).")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Scenario TOML to write.")
@click.option(
    "--layouts",
    "kind",
    default="uniform",
    show_default=True,
    help="uniform (the paper's) or clustered (two victims 5-40 m apart; docs/reproduce.md).",
)
@SET_OPTION
def scenario_random(n_targets: int, seed: int, out: str, kind: str, settings: tuple[str, ...]) -> None:
    """Targets uniform in the area (or clustered), reproducible for a seed."""
    from ..core.params import make_params
    from ..scenario.layouts import check_layout, layout_scenario
    from ..scenario.scenario import blame_override

    params, options = split_settings(settings)
    _no_options(options)
    if not 1 <= n_targets <= MAX_TARGETS:
        raise InputError(
            f"must be between 1 and {MAX_TARGETS}, got {n_targets} (larger files take minutes to write and read)",
            "--targets",
        )
    if seed < 0:
        raise InputError(f"must be a non-negative integer, got {seed}", "--seed")
    check_layout(kind, "--layouts")
    if kind != "uniform" and n_targets < 2:
        raise InputError(f"{kind} layouts need at least 2 targets, got {n_targets}", "--targets")
    _check_out(out)
    try:
        chosen = make_params(params)
    except InputError as exc:
        raise blame_override(exc, params) from None
    sc = layout_scenario(kind, n_targets, seed, chosen)
    _write(out, sc.to_toml())
    _echo(f"wrote {out}: {n_targets} targets, seed {seed}" + ("" if kind == "uniform" else f", {kind}"))


@scenario.command("check")
@click.argument("path", type=str)
@SET_OPTION
def scenario_check(path: str, settings: tuple[str, ...]) -> None:
    """Validate a scenario file and print what it holds."""
    from ..core.params import Params

    params, options = split_settings(settings)
    _no_options(options)
    sc = _load(path, params)
    defaults = Params()
    changed = {k: v for k, v in sc.params.model_dump().items() if getattr(defaults, k) != v}
    _echo(f"{path}: valid scenario {sc.name!r} with {sc.n_targets} targets")
    click.echo(
        "parameters changed from the defaults: " + (", ".join(f"{k}={v:g}" for k, v in changed.items()) or "none")
    )
    if sc.geo is not None:
        fence = sc.geo.geofence_deg
        click.echo(
            f"origin {sc.geo.lat_deg:.7f}, {sc.geo.lon_deg:.7f} deg (x east, y north); "
            + (f"geofence of {len(fence)} vertices" if fence is not None else "no geofence (the area is the box)")
        )
    click.echo(f"{'target':>6} {'x_m':>10} {'y_m':>10} {'weight':>8} {'rcs_m2':>8}  name")
    names = sc.target_names or ("",) * sc.n_targets
    for k, ((x, y), w, r, label) in enumerate(zip(sc.targets, sc.weights, sc.rcs, names, strict=True)):
        click.echo(f"{k:>6} {x:>10.2f} {y:>10.2f} {w:>8.4f} {r:>8.3g}  {label}")


@scenario.command("import")
@click.argument("path", type=str)
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Scenario TOML to write.")
@click.option("--origin", default=None, metavar="LAT,LON", help="Origin of the local frame [deg] (default: centroid).")
@click.option("--margin-m", type=float, default=200.0, show_default=True, help="Margin around the targets [m].")
def scenario_import(path: str, out: str, origin: str | None, margin_m: float) -> None:
    """Make a scenario from a GeoJSON FeatureCollection of Points or a CSV with lat and lon."""
    from ..scenario.geo import import_targets, parse_latlon

    _check_out(out, path)
    where = parse_latlon(origin, "--origin") if origin is not None else None
    sc = import_targets(path, where, margin_m)
    _write(out, sc.to_toml())
    p = sc.params
    _echo(
        f"wrote {out}: {sc.n_targets} targets, origin {sc.geo.lat_deg:.7f}, {sc.geo.lon_deg:.7f}, "
        f"area {p.x_max_m - p.x_min_m:.0f} m x {p.y_max_m - p.y_min_m:.0f} m"
        + (", geofence from the Polygon" if sc.geo.geofence_deg is not None else "")
    )


def _load_result(path: str, need_origin: bool) -> Any:
    """A result JSON as a :class:`SolveResult` (with an origin, when ``need_origin``)."""
    from ..formats.export import require_geo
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


def _mission_of(path: str, launch: Sequence[str]) -> dict[str, Any]:
    """The mission of ``path`` as a dict: a mission JSON as it is, or a result JSON planned first."""
    from ..formats.export import is_mission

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


@cli.command("export")
@click.argument("path", type=str)
@click.option("--format", "fmt", type=click.Choice(["geojson", "kml", "qgc", "wpl", "manifest"]), required=True)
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
    from ..formats import export, plans

    if fmt in export.MISSION_FORMATS:
        if _same_file(Path(out), Path(path)):
            raise InputError(f"is the input file {path}; write the plans into a folder", out, "--out")
    else:
        _check_out(out, path)
        if firmware is not None:
            raise InputError("applies to the qgc and wpl formats only", "--firmware")
    if start is not None and fmt != "kml":
        raise InputError("applies to the kml format only", "--start")
    when = _start_time(start) if start is not None else None
    mission = _mission_of(path, launch)
    if fmt in export.MISSION_FORMATS:
        files = plans.mission_plans(mission, fmt, firmware or "px4", path)
        stale = plans.write_plan_set(out, files)
        _echo(f"wrote {len(files)} {fmt} plans into {out}: {', '.join(files)}")
        if stale:
            _echo(f"removed {len(stale)} stale plans of an earlier export from {out}: {', '.join(stale)}")
        return
    if fmt == "manifest":
        text = plans.manifest_csv(mission, path)
    elif fmt == "geojson":
        text = export.geojson_text(export.mission_geojson(mission, path))
    else:
        text = export.mission_kml(mission, path, when)
    _write(out, text)
    _echo(f"wrote {out}")


def _start_time(text: str) -> Any:
    """``--start`` as an aware UTC datetime (a time without a zone is taken as UTC)."""
    from datetime import UTC, datetime

    try:
        moment = datetime.fromisoformat(text)
    except ValueError:
        raise InputError(f"expected an ISO 8601 time such as 2026-05-01T08:00:00Z, got {text!r}", "--start") from None
    return moment.replace(tzinfo=UTC) if moment.tzinfo is None else moment.astimezone(UTC)


@cli.command("view")
@click.argument("path", type=str)
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="HTML page to write.")
def view_cmd(path: str, out: str) -> None:
    """Write an interactive view of a result (3-D) or a mission (map with a time slider) as one offline page."""
    from ..formats.export import is_mission

    _check_out(out, path)
    if is_mission(_read_json(path)):
        from ..flight import load_mission
        from ..formats.view import mission_view_html

        _write(out, mission_view_html(load_mission(path).to_dict()))
    else:
        from ..formats.view import view_html

        _write(out, view_html(_load_result(path, need_origin=False)))
    _echo(f"wrote {out}")


@cli.command("mission")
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


@cli.command("solve")
@click.argument("path", type=str)
@click.option("--method", default="djrc", show_default=True, help="A registered method (an unknown name lists them).")
@CHANNEL_OPTION
@click.option("--out", type=click.Path(dir_okay=False), help="Result JSON to write.")
@SET_OPTION
def solve_cmd(path: str, method: str, channel: str | None, out: str | None, settings: tuple[str, ...]) -> None:
    """Plan a deployment for a scenario and print a summary."""
    from ..solvers import solve, solver_class

    params, options = split_settings(settings)
    progress = options.pop("progress", True)  # a bar on a terminal only; silent in pipes and CI
    if not isinstance(progress, bool):
        raise InputError(f"must be true or false, got {progress!r}", "--set", "progress")
    model = _channel(channel) if channel else None
    try:
        cls = solver_class(method)
    except InputError as exc:
        raise InputError(exc.problem, "--method") from None
    _check_out(out, path)
    sc = _load(path, params)
    check_options(options, cls.Options, method)
    from ..core.progress import ProgressBar

    with ProgressBar(method, enabled=None if progress else False) as bar:
        try:
            result = solve(sc, method, channel=model, callback=bar, **options)
        except InputError as exc:
            raise _method_source(exc, "--method") from None
    text = _result_json(result) if out else ""
    if out:
        _write(out, text)
    click.echo(result.summary())


@cli.command("evaluate")
@click.argument("path", type=str)
@click.option("--channel", default=None, help="Channel model: fixed or elevation [default: the JSON's, else fixed].")
@click.option("--out", type=click.Path(dir_okay=False), help="Write the re-evaluated result JSON here.")
def evaluate_cmd(path: str, channel: str | None, out: str | None) -> None:
    """Recompute every figure and constraint from targets, uavs, gamma, fbs and params."""
    from dataclasses import replace

    from ..scenario.result import History, SolveResult

    _check_out(out, path)
    data = _read_json(path)
    model = _channel(channel) if channel else None
    parsed = SolveResult.from_dict(data, model, source=path)
    result = replace(
        parsed,
        method=parsed.method if isinstance(data.get("method"), str) else "evaluate",
        message="re-evaluated from positions",
        history=History(mode="totals"),
        elapsed_s=0.0,
        options={},
        info={},
    )
    text = _result_json(result) if out else ""
    click.echo(_evaluation_table(result))
    if out:
        _write(out, text)


def _evaluation_table(result: Any) -> str:
    header = (
        f"{'uav':>4} {'x_m':>9} {'y_m':>9} {'h_m':>7} {'gamma':>6} {'snr_dB':>8} {'d_mn_m':>8} "
        f"{'range_m':>8} {'rate_kbps':>10}"
    )
    lines = [header]
    dep, ev = result.deployment, result.evaluation
    for m, (x, y, h) in enumerate(dep.uavs):
        lines.append(
            f"{m:>4} {x:>9.2f} {y:>9.2f} {h:>7.2f} {dep.gamma[m]:>6.3f} {_db(ev.radar_snr[m]):>8.3f} "
            f"{ev.target_distance_m[m]:>8.2f} {ev.radar_range_m[m]:>8.2f} {ev.rate_bps[m] / 1e3:>10.3f}"
        )
    lines.append(
        f"eta_total {_db(ev.eta_total):.4f} dB, R_total {ev.rate_total_bps / 1e6:.6f} Mbit/s, "
        f"objective {ev.objective:.6g}, feasible {ev.feasible}"
    )
    for v in ev.violations:
        who = "FBS" if v.uav is None else f"UAV {v.uav}"
        lines.append(f"  violates {v.constraint} ({who}): {v.detail}")
    return "\n".join(lines)


@cli.command("compare")
@click.argument("path", type=str)
@click.option("--methods", default=None, help="Comma-separated methods to run [default: every registered method].")
@CHANNEL_OPTION
@click.option("--out", type=click.Path(dir_okay=False), help="Write the table as CSV here.")
@SET_OPTION
def compare_cmd(
    path: str, methods: str | None, channel: str | None, out: str | None, settings: tuple[str, ...]
) -> None:
    """Run several methods on one scenario and tabulate them against the optimum."""
    from ..experiments.compare import compare
    from ..solvers import solver_class

    params, options = split_settings(settings)
    names = None if methods is None else [m.strip() for m in methods.split(",") if m.strip()]
    if names == []:
        raise InputError("name at least one method", "--methods")
    for name in names or []:
        try:
            solver_class(name)
        except InputError as exc:
            raise InputError(exc.problem, "--methods") from None
    _check_out(out, path)
    sc = _load(path, params)
    try:
        table = compare(sc, names, options, channel=_channel(channel) if channel else None)
    except InputError as exc:
        raise _method_source(exc, "--methods") from None
    click.echo(table.to_text())
    if out:
        _write(out, table.to_csv())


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


@cli.command("reproduce")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True, help="Output folder (resumable).")
@click.option("--quick", is_flag=True, help="10 seeds per point instead of 100, and no optimum unless --optimal.")
@click.option("--seeds", type=int, default=None, help="Seeds (random layouts) per point; overrides --quick's 10.")
@click.option("--workers", type=int, default=None, help="Local worker processes (default: all cores).")
@click.option("--scheduler", default=None, help="Address of a running Dask scheduler, e.g. tcp://host:8786.")
@click.option(
    "--optimal/--no-optimal",
    "optimal",
    default=None,
    help="Run the centralised optimum where N <= 20 (default: yes, but no with --quick).",
)
@click.option("--methods", default=None, help="Compared methods, comma-separated (default djrc,froc,orfc,djrc+).")
@click.option("--targets", "targets_grid", default=None, help="Fig. 4 grid of N, comma-separated (default 2,4,...,20).")
@click.option(
    "--powers", "powers_grid", default=None, help="Fig. 5 grid of p_t [W], comma-separated (default 5,...,50)."
)
@click.option("--fresh", is_flag=True, help="Discard the parts already in --out (other options or code) first.")
@click.option(
    "--only", default=None, help="Compute and write only these parts, comma-separated: fig2,fig3,fig4,fig5,noise."
)
@click.option(
    "--layouts",
    default="uniform",
    show_default=True,
    help="Target layouts: uniform (the paper's) or clustered (two victims 5-40 m apart; docs/reproduce.md).",
)
def reproduce_cmd(
    out_dir: str,
    quick: bool,
    seeds: int | None,
    workers: int | None,
    scheduler: str | None,
    optimal: bool | None,
    methods: str | None,
    targets_grid: str | None,
    powers_grid: str | None,
    fresh: bool,
    only: str | None,
    layouts: str,
) -> None:
    """Reproduce the paper's evaluation, figures 2 to 6 and a report, into a folder.

    A run that is interrupted (even killed) resumes where it stopped when
    started again with the same --out and options.
    """
    from ..experiments.reproduce import reproduce

    if seeds is not None and seeds < 1:
        raise InputError(f"must be at least 1, got {seeds}", "--seeds")
    if workers is not None and workers < 1:
        raise InputError(f"must be at least 1, got {workers}", "--workers")
    try:
        summary = reproduce(
            Path(out_dir),
            quick=quick,
            seeds=seeds,
            workers=workers,
            scheduler=scheduler,
            include_optimal=optimal,
            methods=_number_list(methods, str, "--methods"),
            targets=_number_list(targets_grid, int, "--targets"),
            powers_w=_number_list(powers_grid, float, "--powers"),
            fresh=fresh,
            only=_number_list(only, str, "--only"),
            layouts=layouts,
        )
    except OSError as exc:  # a folder that cannot be made or written: read-only, under /proc, below a file
        where = exc.filename if isinstance(exc.filename, str) else out_dir
        raise InputError(f"cannot write the output folder ({exc.strerror or exc})", where, "--out") from None
    _echo(summary)


def _method_source(exc: InputError, option: str) -> InputError:
    """A resource refusal of :func:`uavjrc.solve` (source ``method``) re-addressed to the command's option."""
    return InputError(exc.problem, option, exc.field) if exc.source == "method" else exc


class _Terminated(SystemExit):
    """SIGTERM as an exception, so that ``finally`` blocks remove temporary files."""


#: The SIGTERM received, if any: a library that catches the exception (IPOPT in casadi) turns it into
#: KeyboardInterrupt, which ``main`` then still reports as a termination.
_received: list[int] = []


def _on_sigterm(signum: int, frame: Any) -> None:
    _received.append(signum)
    raise _Terminated(128 + signum)


from .swarm import swarm_cmd  # noqa: E402  (it reuses the helpers above)

cli.add_command(swarm_cmd)


@cli.command("operate")
@click.argument("path", type=str)
@click.option(
    "--events",
    "events_path",
    required=True,
    help="Events: CSV (time_s, kind, name, x_m, y_m or lat_deg, lon_deg) or GeoJSON.",
)
@click.option("--duration-s", type=float, required=True, help="Length of the operation [s].")
@click.option("--out", type=click.Path(file_okay=False), required=True, help="Folder to write the outputs into.")
@click.option("--method", default="djrc+", show_default=True, help="Re-planning method.")
@click.option(
    "--fleet", default=None, help="UAV airframes: a number, or auto for the fewest that keep every victim served."
)
@click.option("--sample-s", type=float, default=10.0, show_default=True, help="Sampling period of the service [s].")
@SET_OPTION
def operate_cmd(
    path: str,
    events_path: str,
    duration_s: float,
    out: str,
    method: str,
    fleet: str | None,
    sample_s: float,
    settings: tuple[str, ...],
) -> None:
    """Simulate an operation over time: victims appear, batteries run down, vehicles fail (docs/operations.md)."""
    from ..formats.operation_report import write_operation
    from ..operations import load_events, operate
    from ..solvers import solver_class

    params, options = split_settings(settings)
    try:
        cls = solver_class(method)
    except InputError as exc:
        raise InputError(exc.problem, "--method") from None
    check_options(options, cls.Options, method)
    size: int | str | None = None
    if fleet is not None:
        if fleet.strip() == "auto":
            size = "auto"
        elif _INTEGER.fullmatch(fleet) and int(fleet) >= 1:
            size = int(fleet)
        else:
            raise InputError(f"must be a positive number of airframes or auto, got {fleet!r}", "--fleet")
    if Path(out).exists() and not Path(out).is_dir():
        raise InputError("is a file; give a folder", out, "--out")
    sc = _load(path, params)
    events = load_events(events_path, sc, duration_s, size if isinstance(size, int) else None)
    op = operate(sc, events, duration_s, method=method, fleet=size, sample_s=sample_s, options=options)
    try:
        write_operation(op, out)
    except OSError as exc:
        raise InputError(f"cannot write ({exc.strerror or exc})", out, "--out") from None
    s = op.summary
    _echo(
        f"served fraction {s['served_fraction']:.3f}, longest wait {s['max_wait_s']:.0f} s, "
        f"fleet {s['fleet_uav']} UAV + {s['fleet_fbs']} FBS (lower bound {s['fleet_lower_bound_uav']:.1f} UAV), "
        f"{s['sorties']} sorties, {s['energy_wh']:.0f} Wh; wrote {out}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: run the CLI, turning bad input into one line and exit status 2."""
    args = list(argv) if argv is not None else sys.argv[1:]
    if not args:  # the help, as help (not squashed into an error line)
        _echo(cli.get_help(click.Context(cli, info_name="uavjrc")))
        return 0
    previous = _install_sigterm()
    try:
        cli.main(args=args, prog_name="uavjrc", standalone_mode=False)
    except InputError as exc:
        _echo(f"uavjrc: error: {exc.one_line()}", err=True)
        return EXIT_BAD_INPUT
    except click.UsageError as exc:
        hint = f" (try 'uavjrc {exc.ctx.command_path.partition(' ')[2]} --help')" if exc.ctx else ""
        _echo(f"uavjrc: error: {' '.join(exc.format_message().split())}{hint}".replace("  ", " "), err=True)
        return EXIT_BAD_INPUT
    except MemoryError:
        _echo("uavjrc: error: out of memory: use a smaller scenario or a lighter method", err=True)
        return EXIT_BAD_INPUT
    except _Terminated as exc:
        _echo("uavjrc: terminated", err=True)
        return int(exc.code or 143)
    except (click.exceptions.Abort, KeyboardInterrupt):
        if _received:
            _echo("uavjrc: terminated", err=True)
            return 128 + _received[-1]
        click.echo("uavjrc: aborted", err=True)
        return 130
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


def _install_sigterm() -> Any:
    """Turn SIGTERM into :class:`_Terminated` (main thread only); return the handler it replaces."""
    try:
        return signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        return None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
