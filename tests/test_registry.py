"""A method added by writing one class and registering it shows up everywhere, without editing a list."""

from __future__ import annotations

import csv
from typing import Any

import numpy as np
import pytest
from pydantic import Field

from uavjrc import Scenario
from uavjrc.cli import main
from uavjrc.core.evaluation import Deployment
from uavjrc.experiments.figures import sweep_figure
from uavjrc.experiments.table import Table
from uavjrc.scenario.result import History, SolveResult
from uavjrc.solvers import _REGISTRY, compared_methods, method_label, method_style, register
from uavjrc.solvers.common import Iterate, LifecycleSolver, SolverOptions, Style, initial_fbs, start_positions


class HoverOptions(SolverOptions):
    gamma: float = Field(0.5, ge=0, le=1, description="power split of every UAV")


class Hover(LifecycleSolver):
    """Toy method: every UAV hovers at its start, the FBS at eq. (15); one iteration."""

    name = "hover"
    label = "Hover"
    style = Style("C7", "v")
    Options = HoverOptions

    def setup(self) -> None:
        sc = self.scenario
        self.uavs, _ = start_positions(sc.targets, self.params)
        self.fbs = initial_fbs(sc.targets, self.uavs[:, 2], self.params)
        self.gamma = np.full(sc.n_targets, self.options.gamma)
        self.done = False

    def has_next(self) -> bool:
        return not self.done

    def next(self) -> None:
        self.done = True

    def iterate(self) -> Iterate:
        ev = self.system.evaluate(self._deployment())
        figures = (ev.eta_total, ev.rate_total_bps, ev.n_rate_satisfied)
        return Iterate(self.name, int(self.done), self.uavs, self.gamma, self.fbs, *figures, 1, None)

    def result(self) -> SolveResult:
        status = "converged" if self.system.evaluate(self._deployment()).feasible else "infeasible"
        return SolveResult.build(
            self.name, status, "hovering", 1, self._deployment(), self.params, history=History(mode="totals"),
            channel=self.channel,
        )  # fmt: skip

    def _deployment(self) -> Deployment:
        sc = self.scenario
        return Deployment(sc.targets, self.uavs, self.gamma, self.fbs, sc.weights, sc.rcs)


@pytest.fixture
def hover() -> Any:
    register(Hover)
    yield Hover.name
    del _REGISTRY[Hover.name]


def test_registered_method_has_its_label_and_style(hover):
    assert hover in compared_methods()
    assert method_label(hover) == "Hover"
    assert method_style(hover) == {"color": "C7", "marker": "v", "linestyle": "-", "label": "Hover"}
    assert method_style("djrc")["label"] == "DJRC" and method_style("optimal")["linestyle"] == "--"


def test_registered_method_appears_in_compare(hover, tmp_path, capsys):
    path, out = tmp_path / "s.toml", tmp_path / "c.csv"
    Scenario.random(3, 0).save(path)
    assert (
        main(["compare", str(path), "--methods", f"djrc,{hover}", "--set", "hover.gamma=0.4", "--out", str(out)]) == 0
    )
    rows = list(csv.DictReader(out.open()))
    assert [r["method"] for r in rows] == ["djrc", hover]
    assert f"\n{hover} " in capsys.readouterr().out


def test_registered_method_appears_in_reproduce(hover, tmp_path):
    out = tmp_path / "run"
    argv = ["reproduce", "--out", str(out), "--methods", f"djrc,{hover}", "--targets", "2", "--powers", "30"]
    assert main([*argv, "--seeds", "1", "--workers", "1", "--no-optimal"]) == 0
    rows = list(csv.DictReader((out / "fig4.csv").open()))
    assert {r["method"] for r in rows} == {"djrc", hover}
    assert "Hover" in (out / "report.md").read_text()
    fig = sweep_figure(Table.from_csv_text((out / "fig4.csv").read_text()), "n_targets", "N", ["djrc", hover])
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["DJRC", "Hover"]


class _ToPoint:
    """Toy FBS objective: -|L - c|^2, whose maximum over the FBS box is c clipped to it."""

    def __init__(self, centre: np.ndarray):
        self.centre = centre

    def value(self, fbs: np.ndarray) -> float:
        return -float(np.sum((fbs - self.centre) ** 2))

    def value_and_grad(self, fbs: np.ndarray) -> tuple[float, np.ndarray]:
        return self.value(fbs), -2.0 * (fbs - self.centre)


def test_registered_fbs_objective_is_an_option_of_every_fbs_placing_method():
    from uavjrc import solve
    from uavjrc.solvers.fbs_objectives import OBJECTIVES, register_objective

    centre = np.array([300.0, 700.0, 95.0])
    register_objective("to_point", lambda view, params, channel: _ToPoint(centre))
    try:
        sc = Scenario.random(4, 0)
        for method in ("froc", "orfc"):
            r = solve(sc, method, fbs_objective="to_point", fbs_steps=200, fbs_tol=1e-6)
            np.testing.assert_allclose(r.fbs, centre, atol=1.0)  # P2 would put it over the UAVs instead
        with pytest.raises(Exception, match="not a registered FBS objective"):
            solve(sc, "froc", fbs_objective="to_nowhere")
    finally:
        del OBJECTIVES["to_point"]
