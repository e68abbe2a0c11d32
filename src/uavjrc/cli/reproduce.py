"""``uavjrc reproduce``: the paper's figures and claims (docs/reproduce.md)."""

from __future__ import annotations

from pathlib import Path

import click

from ..core.errors import InputError
from .common import _echo, _number_list


@click.command("reproduce")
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
