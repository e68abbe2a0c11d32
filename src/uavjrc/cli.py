"""The ``uavjrc`` command line (SPEC section 5).

Bad input of any kind ends with exit status 2 and one line on stderr naming
the file, the field and what is wrong; output files are written atomically
and only once everything has succeeded.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from .errors import InputError
from .params import PARAM_NAMES

EXIT_BAD_INPUT = 2
#: Largest swarm `scenario random` makes (memory stays well under 1 GB).
MAX_TARGETS = 10_000_000


# --- parsing helpers ------------------------------------------------------------------


def parse_value(text: str) -> Any:
    """Turn ``--set`` text into a number, a boolean or a string."""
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
        if name in PARAM_NAMES:
            number = parse_value(value)
            if isinstance(number, bool) or not isinstance(number, int | float):
                raise InputError(f"must be a number, got {value!r}", "--set", name)
            params[name] = number
        else:
            options[name] = parse_value(value)
    return params, options


def _load(path: str, params: dict[str, Any]):
    from .scenario import load_scenario

    return load_scenario(path, params)


def _read_json(path: str) -> dict[str, Any]:
    """Parse a JSON object from ``path``; NaN and Infinity (not JSON) are refused by field."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read file ({exc.strerror or exc})", path) from None
    except UnicodeDecodeError:
        raise InputError("is not UTF-8 text", path) from None
    try:
        data = json.loads(text, parse_constant=_NonFinite)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", path) from None
    except RecursionError:
        raise InputError("invalid JSON (nested too deeply)", path) from None
    if not isinstance(data, dict):
        raise InputError("must hold a JSON object with targets, uavs, gamma and fbs", path)
    bad = _find_non_finite(data, "")
    if bad is not None:
        where, constant = bad
        raise InputError(f"{constant} is not a valid JSON number (use finite numbers)", path, where or None)
    return data


class _NonFinite(str):
    """Marker for a NaN / Infinity / -Infinity literal met while parsing JSON."""


def _find_non_finite(value: Any, where: str) -> tuple[str, str] | None:
    """Path (``uavs[0][2]``) and text of the first NaN/Infinity literal inside parsed JSON."""
    if isinstance(value, _NonFinite):
        return where, str(value)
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
        from .params import _unknown_name

        name = sorted(options)[0]
        raise InputError(_unknown_name(name), "--set", name)


def _channel(name: str, source: str = "--channel") -> Any:
    """The channel model called ``name`` (InputError naming ``source`` if there is none)."""
    from .channel import make_channel

    try:
        return make_channel(name)
    except ValueError as exc:
        raise InputError(str(exc), source, None if source == "--channel" else "channel") from None


def _write(out: str, text: str) -> None:
    """Write an output file atomically, turning an OS failure into a one-line error."""
    from .util import atomic_write_text

    try:
        atomic_write_text(Path(out), text)
    except OSError as exc:
        raise InputError(f"cannot write file ({exc.strerror or exc})", out, "--out") from None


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
    help="Override a parameter (SPEC section 1 names) or a solver option; repeatable.",
)


CHANNEL_OPTION = click.option(
    "--channel", default="fixed", show_default=True, help="Channel model: fixed (paper) or elevation."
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
@SET_OPTION
def scenario_random(n_targets: int, seed: int, out: str, settings: tuple[str, ...]) -> None:
    """Targets uniform in the area, reproducible for a seed."""
    from .params import make_params
    from .scenario import Scenario

    params, options = split_settings(settings)
    _no_options(options)
    if not 1 <= n_targets <= MAX_TARGETS:
        raise InputError(f"must be between 1 and {MAX_TARGETS}, got {n_targets}", "--targets")
    if seed < 0:
        raise InputError(f"must be a non-negative integer, got {seed}", "--seed")
    try:
        chosen = make_params(params)
    except InputError as exc:
        raise InputError(exc.problem, "--set", (exc.field or "").removeprefix("params.")) from None
    sc = Scenario.random(n_targets, seed, chosen)
    _write(out, sc.to_toml())
    click.echo(f"wrote {out}: {n_targets} targets, seed {seed}")


@scenario.command("check")
@click.argument("path", type=str)
@SET_OPTION
def scenario_check(path: str, settings: tuple[str, ...]) -> None:
    """Validate a scenario file and print what it holds."""
    from .params import Params

    params, options = split_settings(settings)
    _no_options(options)
    sc = _load(path, params)
    defaults = Params()
    changed = {k: v for k, v in sc.params.model_dump().items() if getattr(defaults, k) != v}
    click.echo(f"{path}: valid scenario {sc.name!r} with {sc.n_targets} targets")
    click.echo(
        "parameters changed from the defaults: " + (", ".join(f"{k}={v:g}" for k, v in changed.items()) or "none")
    )
    click.echo(f"{'target':>6} {'x_m':>10} {'y_m':>10} {'weight':>8} {'rcs_m2':>8}")
    for k, ((x, y), w, r) in enumerate(zip(sc.targets, sc.weights, sc.rcs, strict=True)):
        click.echo(f"{k:>6} {x:>10.2f} {y:>10.2f} {w:>8.4f} {r:>8.3g}")


@cli.command("solve")
@click.argument("path", type=str)
@click.option("--method", default="djrc", show_default=True, help="djrc, djrc+, froc, orfc or optimal.")
@CHANNEL_OPTION
@click.option("--out", type=click.Path(dir_okay=False), help="Result JSON to write.")
@SET_OPTION
def solve_cmd(path: str, method: str, channel: str, out: str | None, settings: tuple[str, ...]) -> None:
    """Plan a deployment for a scenario and print a summary."""
    from .solvers import solve, solver_class

    params, options = split_settings(settings)
    model = _channel(channel)
    try:
        cls = solver_class(method)
    except InputError as exc:
        raise InputError(exc.problem, "--method") from None
    sc = _load(path, params)
    known = cls.Options.model_fields
    for name in options:
        if name not in known:
            raise InputError(
                f"neither a parameter name nor an option of method {method!r} (options: {', '.join(known)})",
                "--set",
                name,
            )
    cls.Options.parse(options, "--set")  # fail on bad options before any work
    if "progress" in known:
        options.setdefault("progress", True)  # a bar on a terminal only; silent in pipes and CI
    result = solve(sc, method, channel=model, **options)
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
    from .evaluation import Deployment, evaluate
    from .params import make_params
    from .result import History, SolveResult
    from .scenario import Scenario

    data = _read_json(path)
    named = data.get("channel")
    model = _channel(channel or (named if isinstance(named, str) else "fixed"), "--channel" if channel else path)
    for key in ("targets", "uavs", "gamma", "fbs"):
        if key not in data:
            raise InputError("missing (need targets, uavs, gamma and fbs)", path, key)
    raw_params = data.get("params")
    if raw_params is None:
        raw_params = {}
    if not isinstance(raw_params, dict):
        raise InputError("must be an object of parameter names and values", path, "params")
    params = make_params(raw_params, path)
    dep = Deployment.build(
        data["targets"],
        data["uavs"],
        data["gamma"],
        data["fbs"],
        params,
        data.get("weights"),
        data.get("rcs_m2"),
        source=path,
    )
    try:  # the scenario checks: targets inside the area
        Scenario(dep.targets, params, dep.weights, dep.rcs)
    except InputError as exc:
        raise exc.with_source(path) from None
    import numpy as np

    with np.errstate(all="ignore"):
        ev = evaluate(dep, params, model)
    _check_finite(ev, path)
    method = data.get("method")
    iterations = data.get("iterations")
    result = SolveResult(
        method if isinstance(method, str) else "evaluate",
        _status_of(data, ev.feasible),
        "re-evaluated from positions",
        iterations if isinstance(iterations, int) and not isinstance(iterations, bool) and iterations >= 0 else 0,
        params,
        dep,
        ev,
        History(mode="totals"),
        0.0,
        channel=model.name,
    )
    text = _result_json(result) if out else ""
    click.echo(_evaluation_table(result))
    if out:
        _write(out, text)


def _check_finite(ev: Any, path: str) -> None:
    """Refuse a deployment where the model is singular (a UAV on its target or at the FBS)."""
    import numpy as np

    for m in range(len(ev.radar_snr)):
        where = f"uavs[{m}]"
        if not np.isfinite(ev.radar_snr[m]):
            raise InputError("sits on its target (distance 0): the radar SNR of eq. (1) is infinite", path, where)
        if not np.isfinite(ev.channel_gain[m]):
            raise InputError("sits on the FBS (distance 0): the channel gain of eq. (5) is infinite", path, where)
    if not (np.all(np.isfinite(ev.sinr)) and np.all(np.isfinite(ev.rate_bps))):
        raise InputError("the SINR of eq. (6) is not finite for this layout", path, "uavs")


def _status_of(data: dict[str, Any], feasible: bool) -> str:
    status = data.get("status")
    if status in ("converged", "infeasible", "max_iter"):
        return "infeasible" if status == "converged" and not feasible else status
    return "converged" if feasible else "infeasible"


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
@click.option(
    "--methods", default="djrc,froc,orfc,djrc+,optimal", show_default=True, help="Comma-separated methods to run."
)
@CHANNEL_OPTION
@click.option("--out", type=click.Path(dir_okay=False), help="Write the table as CSV here.")
@SET_OPTION
def compare_cmd(path: str, methods: str, channel: str, out: str | None, settings: tuple[str, ...]) -> None:
    """Run several methods on one scenario and tabulate them against the optimum."""
    from .experiments.compare import compare

    params, options = split_settings(settings)
    sc = _load(path, params)
    names = [m.strip() for m in methods.split(",") if m.strip()]
    if not names:
        raise InputError("name at least one method", "--methods")
    table = compare(sc, names, options, channel=_channel(channel))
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
    help="Run the centralised optimum where N <= 10 (default: yes, but no with --quick).",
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
) -> None:
    """Reproduce the paper's evaluation, figures 2 to 6 and a report, into a folder.

    A run that is interrupted (even killed) resumes where it stopped when
    started again with the same --out and options.
    """
    from .experiments.reproduce import reproduce

    if seeds is not None and seeds < 1:
        raise InputError(f"must be at least 1, got {seeds}", "--seeds")
    if workers is not None and workers < 1:
        raise InputError(f"must be at least 1, got {workers}", "--workers")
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
    )
    click.echo(summary)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: run the CLI, turning bad input into one line and exit status 2."""
    try:
        cli.main(args=list(argv) if argv is not None else None, prog_name="uavjrc", standalone_mode=False)
    except InputError as exc:
        click.echo(f"uavjrc: error: {exc.one_line()}", err=True)
        return EXIT_BAD_INPUT
    except click.UsageError as exc:
        hint = f" (try 'uavjrc {exc.ctx.command_path.partition(' ')[2]} --help')" if exc.ctx else ""
        click.echo(f"uavjrc: error: {' '.join(exc.format_message().split())}{hint}".replace("  ", " "), err=True)
        return EXIT_BAD_INPUT
    except click.exceptions.Abort:
        click.echo("uavjrc: aborted", err=True)
        return 130
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
