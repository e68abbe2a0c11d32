"""``uavjrc solve``, ``evaluate`` and ``compare``: one scenario, one or more methods."""

from __future__ import annotations

from typing import Any

import click

from ..core.errors import InputError
from .common import (
    CHANNEL_OPTION,
    SET_OPTION,
    _channel,
    _check_out,
    _db,
    _load,
    _method_source,
    _read_json,
    _result_json,
    _write,
    check_options,
    split_settings,
)


@click.command("solve")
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
    from .progress import ProgressBar

    with ProgressBar(method, enabled=None if progress else False) as bar:
        try:
            result = solve(sc, method, channel=model, callback=bar, **options)
        except InputError as exc:
            raise _method_source(exc, "--method") from None
    text = _result_json(result) if out else ""
    if out:
        _write(out, text)
    click.echo(result.summary())


@click.command("evaluate")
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


@click.command("compare")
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
