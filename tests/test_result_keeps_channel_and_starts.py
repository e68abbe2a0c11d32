"""Regressions: the channel survives the result JSON; registered methods are valid optimum starts."""

from __future__ import annotations

import json

import pytest

from uavjrc import Scenario, SolveResult, evaluate, solve
from uavjrc.cli import main
from uavjrc.core.channel import ElevationAngleChannel, make_channel
from uavjrc.solvers import _REGISTRY, register
from uavjrc.solvers.froc import FROC
from uavjrc.solvers.optimal import OptimalOptions

STEEP = ElevationAngleChannel(a=2.0, b=0.5)


def test_channel_parameters_survive_the_result_json(tmp_path):
    """A layout feasible under a = 2, b = 0.5 but not under the default S-curve stays feasible when read back."""
    result = solve(Scenario.random(4, 3), "djrc", channel=STEEP)
    assert result.feasible
    assert not evaluate(result.deployment, result.params, ElevationAngleChannel()).feasible  # the defaults differ
    back = SolveResult.from_dict(json.loads(result.to_json()))
    assert back.feasible and back.rate_total_bps == result.rate_total_bps
    assert back.channel == STEEP
    # and `uavjrc evaluate` gives the solve's verdict and figures
    r_path, e_path = tmp_path / "r.json", tmp_path / "e.json"
    result.to_json(r_path)
    assert main(["evaluate", str(r_path), "--out", str(e_path)]) == 0
    evaluated = json.loads(e_path.read_text())
    assert evaluated["feasible"] is True and evaluated["rate_bps"] == result.evaluation.rate_bps.tolist()
    assert evaluated["channel"] == {"name": "elevation", "a": 2.0, "b": 0.5}


@pytest.fixture
def toy_froc():
    """FROC registered under a third-party name (removed again afterwards)."""

    class ToyFroc(FROC):
        name = "toy-froc"

    register(ToyFroc)
    yield ToyFroc.name
    del _REGISTRY[ToyFroc.name]


def test_optimal_accepts_a_registered_method_as_start(toy_froc):
    opts = OptimalOptions.parse({"seed_methods": toy_froc})
    assert opts.seed_methods == (toy_froc,)
    r = solve(Scenario.random(3, 0), "optimal", seed_methods=toy_froc, starts=0, hub_starts=0)
    assert [c["start"] for c in r.info["candidates"]][:2] == [toy_froc, f"{toy_froc}+{opts.nlp_solver}"]


@pytest.mark.parametrize(
    ("environment", "a", "b"),
    [("suburban", 4.88, 0.43), ("urban", 9.61, 0.16), ("dense_urban", 12.08, 0.11), ("high_rise_urban", 27.23, 0.08)],
)
def test_elevation_environments_are_al_hourani_s_curves(environment, a, b):
    """Al-Hourani et al. (2014), Table I; the default is the urban curve, not the suburban one."""
    assert make_channel({"name": "elevation", "environment": environment}) == ElevationAngleChannel(a=a, b=b)


def test_elevation_default_is_the_urban_environment():
    assert ElevationAngleChannel() == ElevationAngleChannel.for_environment("urban")
