"""``solve_batch``: the answers of ``solve`` layout by layout, bit for bit, in the caller's order."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from uavjrc import Scenario, solve, solve_batch
from uavjrc.core.channel import FixedProbabilityChannel, maps_batches
from uavjrc.solvers import _REGISTRY, methods, solver_class
from uavjrc.solvers.djrc import DJRC


def _without_time(result) -> dict:
    data = result.to_dict()
    data.pop("elapsed_s")
    return data


def assert_batch_is_solve(layouts: list[Scenario], method: str, **options) -> list:
    """``solve_batch(layouts, method)`` and check it against ``solve`` layout by layout (bar ``elapsed_s``)."""
    batch = solve_batch(layouts, method, **options)
    assert len(batch) == len(layouts)
    for k, (scenario, result) in enumerate(zip(layouts, batch, strict=True)):
        assert _without_time(result) == _without_time(solve(scenario, method, **options)), f"layout {k}"
    return batch


def _mixed_layouts() -> list[Scenario]:
    """Two sizes and two powers interleaved, so the groups are split and put back in order."""
    out = []
    for seed in range(4):
        out.append(Scenario.random(6, seed))
        out.append(Scenario.random(4, seed).with_params(p_total_w=20.0))
    return out


BATCHED = [m for m in methods() if hasattr(solver_class(m), "run_batch")]


@pytest.mark.parametrize("method", BATCHED)
def test_batch_equals_one_by_one(method: str) -> None:
    batch = assert_batch_is_solve(_mixed_layouts(), method)
    assert [r.method for r in batch] == [method] * len(batch)


def test_batch_rejects_a_non_scenario() -> None:
    with pytest.raises(TypeError, match="Scenario"):
        solve_batch([Scenario.random(3, 0), "layout.toml"], "djrc")


@pytest.mark.parametrize("method", BATCHED)
def test_one_uav_layouts_batch(method: str) -> None:
    layouts = [Scenario.random(1, seed) for seed in range(3)]
    for scenario, result in zip(layouts, solve_batch(layouts, method), strict=True):
        assert _without_time(result) == _without_time(solve(scenario, method))


@dataclass(frozen=True)
class _OneLayoutChannel(FixedProbabilityChannel):
    """Inherits the built-in model's flag but maps only (M, 3) offsets, as a user's model may."""

    name: str = "one_layout"

    def gain(self, delta, params):
        assert np.ndim(delta) == 2, "fed a batch"
        return super().gain(delta, params)

    def gain_grad(self, delta, params):
        assert np.ndim(delta) == 2, "fed a batch"
        return super().gain_grad(delta, params)


def test_an_inherited_batched_flag_does_not_count() -> None:
    assert maps_batches(FixedProbabilityChannel()) and not maps_batches(_OneLayoutChannel())
    layouts = [Scenario.random(4, seed) for seed in range(3)]
    for method in BATCHED:
        batch = solve_batch(layouts, method, channel=_OneLayoutChannel())
        for scenario, result in zip(layouts, batch, strict=True):
            assert _without_time(result) == _without_time(solve(scenario, method, channel=_OneLayoutChannel()))


@pytest.mark.parametrize("method", BATCHED)
def test_a_subclass_that_changes_the_iteration_runs_layout_by_layout(method: str, monkeypatch) -> None:
    parent = solver_class(method)

    class Counting(parent):  # type: ignore[misc, valid-type]
        name = f"counting_{method}"
        steps = 0

        def next(self) -> None:
            type(self).steps += 1
            super().next()

    monkeypatch.setitem(_REGISTRY, Counting.name, Counting)
    layouts = [Scenario.random(4, seed) for seed in range(3)]
    batch = solve_batch(layouts, Counting.name)
    in_batch, Counting.steps = Counting.steps, 0
    alone = [solve(s, Counting.name) for s in layouts]
    assert in_batch == Counting.steps > 0  # its own next() ran for every iteration
    assert [_without_time(r) for r in batch] == [_without_time(r) for r in alone]


def test_a_group_is_cut_to_fit_the_memory_limit(monkeypatch) -> None:
    layouts = [Scenario.random(6, seed) for seed in range(5)]
    one = DJRC.estimate_bytes(layouts[0], DJRC.Options.parse({}))
    seen: list[int] = []
    original = DJRC.run_batch.__func__

    def spy(cls, scenarios, options, channel):
        seen.append(len(scenarios))
        return original(cls, scenarios, options, channel)

    monkeypatch.setattr(DJRC, "run_batch", classmethod(spy))
    monkeypatch.setenv("UAVJRC_MEMORY_LIMIT", str(2 * one + 1))
    batch = solve_batch(layouts, "djrc")
    assert seen == [2, 2, 1]
    assert [_without_time(r) for r in batch] == [_without_time(solve(s, "djrc")) for s in layouts]


def test_one_scenario_is_not_a_batch() -> None:
    with pytest.raises(TypeError, match="solve\\(scenario\\)"):
        solve_batch(Scenario.random(3, 0), "djrc")
