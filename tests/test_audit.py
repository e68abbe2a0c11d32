"""Every solver's ``feasible`` flag against the independent scalar audit of tests/test_model.py.

``reference`` re-derives every figure and constraint from the equations of docs/reference.md §2 with
plain ``math`` loops, sharing no code with ``uavjrc.evaluate``, so a solver whose
flag disagreed with its own deployment would be caught here.
"""

from __future__ import annotations

import pytest

from test_model import reference
from uavjrc import Scenario, solve


def independent_verdict(result) -> bool:
    dep = result.deployment
    fig = reference(
        dep.targets.tolist(),
        dep.uavs.tolist(),
        dep.gamma.tolist(),
        dep.fbs.tolist(),
        result.params.model_dump(),
        dep.weights.tolist(),
        dep.rcs.tolist(),
        result.channel.name,
    )
    return not fig["violations"]


@pytest.mark.parametrize("method", ["djrc", "froc", "orfc"])
@pytest.mark.parametrize("seed", range(300, 316))
def test_flag_agrees_with_independent_audit(method, seed):
    n = 2 + seed % 11  # 2 to 12 targets, layouts no other test uses
    result = solve(Scenario.random(n, seed), method)
    assert result.feasible == independent_verdict(result)
    assert (result.status == "converged") <= result.feasible  # converged implies feasible


@pytest.mark.parametrize("seed", [300, 301, 302])
def test_optimum_flag_agrees_with_independent_audit(seed):
    result = solve(Scenario.random(4, seed), "optimal")
    assert result.feasible == independent_verdict(result)


def test_elevation_channel_flags_agree():
    for seed in (320, 321):
        result = solve(Scenario.random(5, seed), "djrc", channel="elevation")
        assert result.channel.name == "elevation"
        assert result.feasible == independent_verdict(result)
