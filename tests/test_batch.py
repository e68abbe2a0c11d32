"""``solve_batch``: the answers of ``solve`` layout by layout, bit for bit, in the caller's order."""

from __future__ import annotations

import pytest

from uavjrc import Scenario, solve, solve_batch
from uavjrc.solvers import methods, solver_class


def _without_time(result) -> dict:
    data = result.to_dict()
    data.pop("elapsed_s")
    return data


def _mixed_layouts() -> list[Scenario]:
    """Two sizes and two powers interleaved, so the groups are split and put back in order."""
    out = []
    for seed in range(4):
        out.append(Scenario.random(6, seed))
        out.append(Scenario.random(4, seed).with_params(p_total_w=20.0))
    return out


BATCHED = [m for m in methods() if hasattr(solver_class(m), "run_batch")]


@pytest.mark.parametrize("method", ["froc", *BATCHED])
def test_batch_equals_one_by_one(method: str) -> None:
    layouts = _mixed_layouts()
    batch = solve_batch(layouts, method)
    assert [r.method for r in batch] == [method] * len(layouts)
    for scenario, result in zip(layouts, batch, strict=True):
        assert _without_time(result) == _without_time(solve(scenario, method))


def test_batch_rejects_a_non_scenario() -> None:
    with pytest.raises(TypeError, match="Scenario"):
        solve_batch([Scenario.random(3, 0), "layout.toml"], "djrc")
