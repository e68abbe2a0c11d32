"""Figs. 4-6: a sweep's means with 95 % intervals and feasible shares, per method.

Each method's colour, marker and label come from the solver registry
(:func:`uavjrc.solvers.method_style`), so a registered method is drawn
without editing any list here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..solvers import method_style
from .stats import Series, summarise
from .table import Table


def sweep_figure(
    table: Table,
    x_column: str,
    x_label: str,
    methods: Sequence[str],
    title: str = "",
    rate_min_bps: float | None = None,
    log_x: bool = False,
) -> Figure:
    """Figs. 4-6: mean eta_t [dB], mean R_t [Mbit/s] and feasible share along a sweep.

    Solid lines with shaded 95 % confidence bands average over all layouts;
    dashed lines over each method's feasible layouts only; the third panel
    shows the share of layouts each method ends feasible, with Wilson 95 %
    intervals.

    Parameters
    ----------
    table : Table
        The sweep table.
    x_column : str
        ``n_targets`` or ``p_total_w``.
    x_label : str
        Label (with units) of the swept variable.
    methods : sequence of str
        Methods to draw, in legend order.
    title : str
        Figure title.
    rate_min_bps : float, optional
        R_min [bit/s]; draws N R_min, the least sum rate of a layout where every UAV meets it.
    log_x : bool
        Logarithmic x axis (the noise sweep); error bars are then spread by a factor, not an offset.
    """
    fig = Figure(figsize=(14.0, 4.4), layout="constrained")
    ax_eta, ax_rate, ax_feas = fig.subplots(1, 3)
    grid = np.unique(table[x_column]).astype(float)
    dodge = 0.012 * (grid.max() - grid.min() if grid.size > 1 else 1.0)  # keep error bars apart
    if log_x:
        dodge = 0.0
    for i, method in enumerate(methods):
        style = method_style(method, i)
        everything = summarise(table, x_column, method, "all")
        feasible_only = summarise(table, x_column, method, "feasible")
        _band(ax_eta, everything, everything.eta_db, everything.eta_db_ci, style)
        _band(ax_rate, everything, everything.rate_bps / 1e6, everything.rate_bps_ci / 1e6, style)
        _dashed(ax_eta, feasible_only, feasible_only.eta_db, style)
        _dashed(ax_rate, feasible_only, feasible_only.rate_bps / 1e6, style)
        share, lo, hi = everything.feasible_share, everything.feasible_lo, everything.feasible_hi
        ax_feas.errorbar(
            everything.x + (i - (len(methods) - 1) / 2) * dodge,
            100 * share,
            yerr=100 * np.clip(np.vstack([share - lo, hi - share]), 0.0, None),  # clip rounding
            capsize=3,
            color=style["color"],
            marker=style["marker"],
            linestyle=style.get("linestyle", "-"),
            markersize=5,
        )
    if rate_min_bps is not None:
        n_at = np.array([table["n_targets"][table[x_column] == x][0] for x in grid], dtype=float)
        ax_rate.plot(grid, n_at * rate_min_bps / 1e6, color="0.4", linestyle=":", label="_floor")
    _rate_scale(ax_rate)
    ax_eta.set_ylabel("mean total radar SNR $\\eta_t$ [dB]")
    ax_rate.set_ylabel("mean sum rate $R_t$ [Mbit/s]")
    ax_feas.set_ylabel("layouts ending feasible [%]")
    ax_feas.set_ylim(-3, 103)
    for ax, tag in zip((ax_eta, ax_rate, ax_feas), "abc", strict=True):
        if log_x:
            ax.set_xscale("log")
            ax.minorticks_off()
            ax.set_xticks(grid, [f"{x:g}" for x in grid])
        else:
            ax.set_xticks(grid)
        ax.set_xlabel(x_label)
        ax.grid(True, alpha=0.3)
        ax.set_title(f"({tag})", loc="left")
    ax_eta.legend(handles=_legend_handles(methods), fontsize="small", loc="best")
    ax_rate.legend(handles=_basis_handles(rate_min_bps is not None), fontsize="small", loc="best")
    if title:
        fig.suptitle(title)
    return fig


def _band(ax: Any, s: Series, mean: np.ndarray, half: np.ndarray, style: dict[str, Any]) -> None:
    ax.plot(s.x, mean, color=style["color"], marker=style["marker"], linestyle=style.get("linestyle", "-"), ms=5)
    ok = np.isfinite(half)
    low = np.maximum(mean - half, 0.5 * mean)  # a wide interval must not reach <= 0 on a log rate axis
    ax.fill_between(s.x[ok], low[ok], (mean + half)[ok], color=style["color"], alpha=0.18, linewidth=0)


def _dashed(ax: Any, s: Series, mean: np.ndarray, style: dict[str, Any]) -> None:
    ax.plot(s.x, mean, color=style["color"], linestyle=(0, (4, 2)), linewidth=1.0, alpha=0.9)


def _rate_scale(ax: Any) -> None:
    """Log scale when the rates span more than a factor of 20 (FROC's can dwarf the rest)."""
    ys = np.concatenate([line.get_ydata() for line in ax.get_lines()]).astype(float)
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size and ys.max() / ys.min() > 20:
        ax.set_yscale("log")


def _legend_handles(methods: Sequence[str]) -> list[Line2D]:
    handles = []
    for i, method in enumerate(methods):
        style = method_style(method, i)
        line_style = style.get("linestyle", "-")
        handles.append(
            Line2D([], [], color=style["color"], marker=style["marker"], ls=line_style, label=style["label"])
        )
    return handles


def _basis_handles(with_floor: bool) -> list[Line2D]:
    handles = [
        Line2D([], [], color="0.3", label="mean over all layouts (band: 95 % CI)"),
        Line2D([], [], color="0.3", linestyle=(0, (4, 2)), linewidth=1.0, label="mean over feasible layouts"),
    ]
    if with_floor:
        handles.append(Line2D([], [], color="0.4", linestyle=":", label="$N\\,R_{\\min}$"))
    return handles


__all__ = ["sweep_figure"]
