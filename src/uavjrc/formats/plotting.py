"""Figures of one result: a deployment in 3-D (:func:`plot_result`) and the paper's Figs. 2-3.

Figs. 4-5 summarise a sweep and live with the experiments
(:func:`uavjrc.experiments.figures.sweep_figure`). Each method's look
(colour, marker, label) comes from the solver registry
(:func:`uavjrc.solvers.method_style`).

The figure builders return :class:`matplotlib.figure.Figure` objects made
without pyplot, so they render with the Agg backend in any process (workers,
servers, tests) and never touch global pyplot state. Only
:func:`plot_result` without an ``ax`` goes through pyplot, so that
``result.plot()`` shows up in a notebook or an interactive session.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..scenario.result import SolveResult, register_output

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.axes3d import Axes3D


UAV_COLOUR, FBS_COLOUR, TARGET_COLOUR, FAIL_COLOUR = "C0", "C3", "k", "red"
DPI = 200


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
    from matplotlib.figure import Figure  # local: importing uavjrc does not load matplotlib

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
    from matplotlib.figure import Figure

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


def save_png(fig: Figure) -> bytes:
    """The figure as PNG bytes (Agg), without a creation-time stamp, so reruns give the same file."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


register_output("plot", plot_result)
