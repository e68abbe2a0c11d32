"""``uavjrc operate``: an operation over time (docs/operations.md)."""

from __future__ import annotations

from pathlib import Path

import click

from ..core.errors import InputError
from .common import _INTEGER, SET_OPTION, _echo, _load, check_options, split_settings


@click.command("operate")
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
