"""Figures: a deployment in 3-D and the Figs. 2-5 builders."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # before pyplot: tests never open a window

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure

from uavjrc import Scenario, solve
from uavjrc.core.evaluation import Deployment
from uavjrc.experiments.figures import sweep_figure
from uavjrc.experiments.table import Table
from uavjrc.formats.plotting import convergence_figure, plot_result, save_png, trajectories_figure
from uavjrc.scenario.result import History, SolveResult


@pytest.fixture(scope="module")
def demo() -> SolveResult:
    return solve(Scenario.demo(), "djrc")


def legend_labels(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_plot_result_draws_paths_from_a_full_history(demo: SolveResult) -> None:
    ax = Figure().add_subplot(projection="3d")
    assert plot_result(demo, ax, links=False) is ax
    m = len(demo.uavs)
    assert len(ax.lines) == m + 1  # one path per UAV and the FBS path
    for line, k in zip(ax.lines[:m], range(m), strict=True):
        xs, ys, zs = line.get_data_3d()
        assert np.allclose(np.column_stack([xs, ys, zs]), np.asarray(demo.history.uavs)[:, k])
    assert {"targets", "UAV paths", "FBS path", "UAVs (final)", "FBS (final)"} <= set(legend_labels(ax))
    assert ax.get_xlabel() == "x [m]" and ax.get_zlabel() == "height H [m]"


def test_plot_result_links_and_totals_history(demo: SolveResult) -> None:
    totals = SolveResult(
        demo.method,
        demo.status,
        demo.message,
        demo.iterations,
        demo.params,
        demo.deployment,
        demo.evaluation,
        History(mode="totals", eta_total=demo.history.eta_total),
        demo.elapsed_s,
    )
    ax = Figure().add_subplot(projection="3d")
    plot_result(totals, ax, links=True)
    assert len(ax.lines) == len(demo.uavs)  # only the UAV-target radar links
    assert "UAV paths" not in legend_labels(ax)


def test_plot_result_rings_uavs_that_break_constraints() -> None:
    sc = Scenario(np.array([[100.0, 200.0], [600.0, 300.0]]))
    dep = Deployment.build(sc.targets, [[130, 240, 50], [600, 300, 40]], [0.3, 0.5], [400, 500, 80], sc.params)
    result = SolveResult.build("manual", "infeasible", "worked example", 0, dep, sc.params)
    assert not result.feasible
    ax = plot_result(result, Figure().add_subplot(projection="3d"))
    assert "UAV breaking a constraint" in legend_labels(ax)


def test_plot_result_needs_3d_axes_and_makes_its_own(demo: SolveResult) -> None:
    with pytest.raises(ValueError, match="3-D"):
        plot_result(demo, Figure().add_subplot())
    ax = demo.plot()  # SolveResult.plot goes through plot_result with a new pyplot figure
    try:
        assert ax.name == "3d" and "DJRC" in ax.get_title()
    finally:
        plt.close(ax.figure)


def test_convergence_figure_plots_every_iteration(demo: SolveResult) -> None:
    fig = convergence_figure(demo)
    ax_eta, ax_rate, ax_sat = fig.axes
    eta = ax_eta.lines[0].get_ydata()
    assert len(eta) == len(demo.history)
    assert eta[-1] == pytest.approx(demo.eta_total_db)
    assert ax_rate.lines[0].get_ydata()[-1] == pytest.approx(demo.rate_total_bps / 1e6)
    assert "[dB]" in ax_eta.get_ylabel() and "[Mbit/s]" in ax_rate.get_ylabel()
    assert ax_sat.get_xlabel() == "iteration"
    assert save_png(trajectories_figure(demo))[:4] == b"\x89PNG"


def sweep_table() -> Table:
    rows = []
    for method, eta, rate in (("djrc", 30.0, 1e6), ("froc", 20.0, 4e7), ("orfc", 25.0, 2e6)):
        for n in (2, 4, 6):
            for seed in range(4):
                ok = seed < 3
                rows.append(
                    {
                        "method": method,
                        "n_targets": n,
                        "p_total_w": 30.0,
                        "seed": seed,
                        "status": "converged" if ok else "infeasible",
                        "feasible": ok,
                        "iterations": 3,
                        "eta_total_db": eta - n + seed,
                        "rate_total_bps": rate * (1 + seed / 10),
                        "objective": 1.0,
                        "n_rate_satisfied": n if ok else 0,
                        "gap_db": None,
                        "elapsed_s": 0.01,
                    }
                )
    return Table.from_rows(rows)


def test_sweep_figure_has_means_bands_and_feasible_shares() -> None:
    table = sweep_table()
    fig = sweep_figure(table, "n_targets", "number of targets N", ["djrc", "froc", "orfc"], "test", rate_min_bps=1e5)
    ax_eta, ax_rate, ax_feas = fig.axes
    djrc_mean = ax_eta.lines[0].get_ydata()
    assert np.allclose(djrc_mean, [30 - n + 1.5 for n in (2, 4, 6)])  # mean over all 4 layouts
    assert np.allclose(ax_eta.lines[1].get_ydata(), [30 - n + 1.0 for n in (2, 4, 6)])  # feasible ones only
    assert len(ax_eta.collections) == 3  # one 95 % band per method
    assert ax_rate.get_yscale() == "log"  # FROC's rates are 40x the others'
    floor = [line for line in ax_rate.lines if line.get_label() == "_floor"]
    assert len(floor) == 1 and np.allclose(floor[0].get_ydata(), [0.2, 0.4, 0.6])  # N R_min [Mbit/s]
    assert list(ax_eta.get_xticks()) == [2, 4, 6]
    shares = [container.lines[0].get_ydata() for container in ax_feas.containers]
    assert len(shares) == 3 and all(np.allclose(s, 75.0) for s in shares)  # 3 of 4 layouts feasible
    assert {"DJRC", "FROC", "ORFC"} <= set(legend_labels(ax_eta))
    assert "%" in ax_feas.get_ylabel() and "[dB]" in ax_eta.get_ylabel()


def test_png_bytes_are_reproducible() -> None:
    make = lambda: sweep_figure(sweep_table(), "n_targets", "N", ["djrc"], "")  # noqa: E731
    assert save_png(make()) == save_png(make())
