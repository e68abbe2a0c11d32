"""Figures: a deployment in 3-D (:func:`plot_result`) and the paper's Figs. 2-5.

The figure builders return :class:`matplotlib.figure.Figure` objects made
without pyplot, so they render with the Agg backend in any process (workers,
servers, tests) and never touch global pyplot state. Only
:func:`plot_result` without an ``ax`` goes through pyplot, so that
``result.plot()`` shows up in a notebook or an interactive session.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .experiments.stats import Series, summarise
from .experiments.table import Table

if TYPE_CHECKING:
    from mpl_toolkits.mplot3d.axes3d import Axes3D

    from .result import SolveResult

#: Fixed look per method, so a method has the same colour in every figure.
METHOD_STYLE: dict[str, dict[str, Any]] = {
    "djrc": {"color": "C0", "marker": "o", "label": "DJRC"},
    "froc": {"color": "C1", "marker": "s", "label": "FROC"},
    "orfc": {"color": "C2", "marker": "^", "label": "ORFC"},
    "djrc+": {"color": "C3", "marker": "P", "label": "DJRC+"},
    "optimal": {"color": "k", "marker": "*", "label": "optimum", "linestyle": "--"},
}
_EXTRA_COLOURS = ("C4", "C5", "C6", "C8", "C9")
UAV_COLOUR, FBS_COLOUR, TARGET_COLOUR, FAIL_COLOUR = "C0", "C3", "k", "red"
DPI = 200


def method_style(method: str, index: int = 0) -> dict[str, Any]:
    """Colour, marker, label (and line style) of ``method``; unknown methods get spare colours."""
    if method in METHOD_STYLE:
        return dict(METHOD_STYLE[method])
    return {"color": _EXTRA_COLOURS[index % len(_EXTRA_COLOURS)], "marker": "D", "label": method}


# --- a single deployment ------------------------------------------------------------


def plot_result(
    result: SolveResult,
    ax: Axes3D | None = None,
    *,
    trajectories: bool = True,
    links: bool = True,
    legend: bool = True,
    title: str | None = None,
) -> Axes3D:
    """Draw a deployment in 3-D: targets, UAVs, the FBS and, with a full history, their paths.

    Parameters
    ----------
    result : SolveResult
        Any method's result.
    ax : Axes3D, optional
        A 3-D axes (``projection='3d'``); by default a new pyplot figure.
    trajectories : bool
        Draw the paths recorded in a ``full`` history (ignored for ``totals``).
    links : bool
        Dotted radar lines from each UAV to its target.
    legend : bool
        Add a legend.
    title : str, optional
        Axes title; by default the method, status, eta_t [dB] and R_t [Mbit/s].

    Returns
    -------
    Axes3D
        The axes drawn on. Axes in metres; UAVs that break a constraint are ringed in red.
    """
    if ax is None:
        import matplotlib.pyplot as plt

        ax = plt.figure(figsize=(7, 5.5)).add_subplot(projection="3d")
    elif getattr(ax, "name", "") != "3d":
        raise ValueError("ax must be a 3-D Axes, e.g. fig.add_subplot(projection='3d')")
    dep, hist = result.deployment, result.history
    targets = np.column_stack([dep.targets, np.zeros(len(dep.targets))])
    ax.scatter(*targets.T, marker="x", s=40, color=TARGET_COLOUR, label="targets", depthshade=False)
    if links:
        for uav, target in zip(dep.uavs, targets, strict=True):
            ax.plot(*np.column_stack([uav, target]), color="0.5", linestyle=":", linewidth=0.8)
    has_paths = trajectories and hist.mode == "full" and len(hist.uavs) > 1
    if has_paths:
        _draw_paths(ax, np.asarray(hist.uavs), np.asarray(hist.fbs))
    ax.scatter(*dep.uavs.T, color=UAV_COLOUR, s=30, label="UAVs (final)", depthshade=False)
    ax.scatter(*dep.fbs, color=FBS_COLOUR, marker="^", s=60, label="FBS (final)", depthshade=False)
    failing = sorted({v.uav for v in result.violations if v.uav is not None})
    if failing:
        ax.scatter(
            *dep.uavs[failing].T, s=120, facecolors="none", edgecolors=FAIL_COLOUR, label="UAV breaking a constraint"
        )
    _frame_3d(ax, np.vstack([targets, dep.uavs, dep.fbs[None, :]]), result.params.h_max_m)
    ax.set_title(title if title is not None else _result_title(result))
    if legend:
        ax.legend(loc="upper left", fontsize="small")
    return ax


def _draw_paths(ax: Axes3D, uavs: np.ndarray, fbs: np.ndarray) -> None:
    """Paths of every UAV (T+1, M, 3) and the FBS (T+1, 3), with start markers [m]."""
    for m in range(uavs.shape[1]):
        ax.plot(*uavs[:, m].T, color=UAV_COLOUR, linewidth=1.2, label="UAV paths" if m == 0 else None)
    ax.scatter(*uavs[0].T, facecolors="none", edgecolors=UAV_COLOUR, s=30, label="UAVs (start)", depthshade=False)
    ax.plot(*fbs.T, color=FBS_COLOUR, linestyle="--", linewidth=1.2, label="FBS path")
    ax.scatter(*fbs[0], facecolors="none", edgecolors=FBS_COLOUR, marker="^", s=60, label="FBS (start)")


def _frame_3d(ax: Axes3D, points: np.ndarray, h_max_m: float) -> None:
    """Zoom to the drawn points with a margin; heights from 0 to H_max [m]."""
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    pad = np.maximum(0.1 * (hi - lo), 20.0)
    ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    ax.set_zlim(0.0, max(h_max_m, float(points[:, 2].max())))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("height H [m]")
    ax.set_box_aspect((1.0, 1.0, 0.6))  # heights are exaggerated for legibility


def _result_title(result: SolveResult) -> str:
    return (
        f"{result.method.upper()} ({result.status}): $\\eta_t$ = {result.eta_total_db:.2f} dB, "
        f"$R_t$ = {result.rate_total_bps / 1e6:.3f} Mbit/s"
    )


# --- Figs. 2 and 3 ---------------------------------------------------------------------


def trajectories_figure(result: SolveResult) -> Figure:
    """Fig. 2: 3-D trajectories of the UAVs and the FBS during the run."""
    fig = Figure(figsize=(7.5, 6.0), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    plot_result(result, ax, title=f"{_result_title(result)}\nafter {result.iterations} iterations")
    return fig


def convergence_figure(result: SolveResult) -> Figure:
    """Fig. 3: eta_t [dB], R_t [Mbit/s] and UAVs meeting R_min per iteration."""
    hist = result.history
    k = np.arange(len(hist))
    m = len(result.uavs)
    with np.errstate(divide="ignore"):
        eta_db = 10.0 * np.log10(np.asarray(hist.eta_total))
    fig = Figure(figsize=(6.5, 6.5), layout="constrained")
    ax_eta, ax_rate, ax_sat = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [2, 2, 1]})
    ax_eta.plot(k, eta_db, color="C0", marker=".", markersize=3)
    ax_eta.set_ylabel("total radar SNR $\\eta_t$ [dB]")
    ax_rate.plot(k, np.asarray(hist.rate_total_bps) / 1e6, color="C1", marker=".", markersize=3)
    floor = m * result.params.rate_min_bps / 1e6
    ax_rate.axhline(floor, color="0.4", linestyle=":", label=f"$M\\,R_{{\\min}}$ = {floor:g} Mbit/s")
    ax_rate.set_ylabel("sum rate $R_t$ [Mbit/s]")
    ax_rate.legend(loc="lower right", fontsize="small")
    ax_sat.step(k, hist.n_satisfied, where="post", color="C2")
    ax_sat.set_ylim(-0.2, m + 0.2)
    ax_sat.set_yticks(range(m + 1))
    ax_sat.set_ylabel("UAVs with\n$r_m \\geq R_{\\min}$")
    ax_sat.set_xlabel("iteration")
    for ax in (ax_eta, ax_rate, ax_sat):
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{result.method.upper()} on {m} targets: {result.status} after {result.iterations} iterations")
    return fig


# --- Figs. 4 and 5 ---------------------------------------------------------------------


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


def save_png(fig: Figure) -> bytes:
    """The figure as PNG bytes (Agg), without a creation-time stamp, so reruns give the same file."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()
