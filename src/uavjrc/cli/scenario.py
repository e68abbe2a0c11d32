"""``uavjrc scenario``: make a random scenario, check one, import victims from a map."""

from __future__ import annotations

import click

from ..core.errors import InputError
from .common import SET_OPTION, _check_out, _echo, _load, _no_options, _write, split_settings

#: Largest swarm `scenario random` makes: its TOML is about 60 MB and reads back in under a
#: minute; every method refuses far smaller swarms on the default area (see docs/hardening.md).
MAX_TARGETS = 1_000_000


@click.group()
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
    from ..scenario.geo import parse_latlon
    from ..scenario.imports import import_targets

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
