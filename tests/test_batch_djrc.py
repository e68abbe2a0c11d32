"""DJRC's batch (``DJRC.run_batch``): layouts in lockstep, each bit-for-bit its own run.

tests/test_batch.py checks every batched method on easy layouts; these are the hard
cases of DJRC's lockstep: layouts that stop at very different iterations and for
different reasons (converged, infeasible, out of iterations, infeasible at the
start), the smallest and largest swarms of the figures, other options and channels.
"""

from __future__ import annotations

import collections

import numpy as np
import pytest

from test_batch import assert_batch_is_solve
from uavjrc import Params, Scenario
from uavjrc.solvers.djrc_swarm import KdTreeSensor, undo_close_moves


def _same_as_one_by_one(layouts: list[Scenario], **options) -> list:
    return assert_batch_is_solve(layouts, "djrc", **options)


def _crowded(n: int, params: Params, seed: int) -> Scenario:
    """Targets so close together that the start layers cannot separate their UAVs (infeasible at setup)."""
    xy = 500.0 + np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, 2))
    return Scenario(xy, params=params)


def test_every_ending_in_one_batch() -> None:
    """N = 20 and N = 2 in one call; runs end at setup, by infeasibility, at T_m and by convergence."""
    strict = Params(rate_min_bps=0.05e6)
    easy = Params(p_total_w=50.0)
    layouts = [Scenario.random(20, seed, params=strict) for seed in range(8)]
    layouts += [_crowded(20, strict, 1), _crowded(20, strict, 2)]
    layouts += [Scenario.random(2, seed, params=easy) for seed in range(8)]
    layouts.insert(3, Scenario.random(20, 99, params=Params(rate_min_bps=0.02e6, p_total_w=50.0)))
    batch = _same_as_one_by_one(layouts, max_iter=85)
    statuses = collections.Counter(r.status for r in batch)
    assert set(statuses) == {"converged", "infeasible", "max_iter"}
    assert 0 in {r.iterations for r in batch}  # the crowded starts
    assert len({r.iterations for r in batch}) >= 8  # the layouts really stopped apart


@pytest.mark.parametrize(
    "options",
    [
        {"fbs_objective": "sensing"},
        {"fbs_objective": "max_min_rate"},
        {"fbs_objective": "least_power"},
        {"fbs_rule": "fixed"},
        {"move": "sphere", "fbs_steps": 3},
        {"history": "totals", "step_gamma": 0.2},
        {"fbs_steps": 0},
        {"max_iter": 0},
        {"channel": "elevation"},
    ],
)
def test_options_and_channels(options: dict) -> None:
    params = Params(p_total_w=50.0)
    layouts = [Scenario.random(6, seed, params=params) for seed in range(6)]
    _same_as_one_by_one(layouts, **options)


def test_power_and_noise_groups() -> None:
    """Layouts of different powers and noise levels interleaved: each group batched, answers in order."""
    layouts = []
    for seed in range(9):
        p = (5.0, 30.0, 50.0)[seed % 3]
        noise = (0.5e-10, 0.5e-12, 0.5e-13)[(seed // 3) % 3]
        layouts.append(Scenario.random(5 + seed % 2, seed, params=Params(p_total_w=p, noise_psd_w_per_hz=noise)))
        layouts.append(Scenario.random(5 + seed % 2, 100 + seed, params=Params(p_total_w=p, noise_psd_w_per_hz=noise)))
    _same_as_one_by_one(layouts)


def test_batch_sensor_senses_each_layout_only() -> None:
    """One k-d tree over L swarms gives every point the clearance of its own swarm's tree, to the bit."""
    rng = np.random.default_rng(3)
    positions = np.round(rng.uniform(0.0, 40.0, size=(12, 9, 3)), 1)  # rounding makes ties
    points = np.round(positions + rng.normal(0.0, 4.0, size=positions.shape), 1)
    owners = np.arange(positions.size // 3)
    batch = KdTreeSensor(positions).clearance(points.reshape(-1, 3), owners, 10.0)
    alone = [KdTreeSensor(p).clearance(q, np.arange(9), 10.0) for p, q in zip(positions, points, strict=True)]
    assert batch.tobytes() == np.concatenate(alone).tobytes()
    assert np.isfinite(batch).any() and np.isinf(batch).any()


def test_batch_repair_round_pairs_within_layouts() -> None:
    """The C3 repair undoes the same moves per layout as alone, and never pairs UAVs of different layouts."""
    rng = np.random.default_rng(4)
    new = rng.uniform(0.0, 30.0, size=(10, 8, 3))
    new[1] = new[0]  # identical layouts side by side must not see each other
    movers = rng.uniform(size=(10, 8)) < 0.7
    batch = undo_close_moves(new, movers, 10.0)
    alone = np.stack([undo_close_moves(n, m, 10.0) for n, m in zip(new, movers, strict=True)])
    assert np.array_equal(batch, alone) and alone.any() and not alone.all()


def test_unbatched_objective_and_channel_run_one_by_one(monkeypatch) -> None:
    """A registered objective or a channel that does not declare batch support is solved layout by layout."""
    from uavjrc.core.channel import FixedProbabilityChannel
    from uavjrc.solvers import stepper
    from uavjrc.solvers.fbs import SumRate
    from uavjrc.solvers.fbs_objectives import BATCHED, OBJECTIVES, register_objective

    class OneLayoutChannel(FixedProbabilityChannel):
        batched = False

    sizes = []  # the layouts of every lockstep run
    real = stepper.Lockstep.__init__
    monkeypatch.setattr(
        stepper.Lockstep, "__init__", lambda self, solvers: sizes.append(len(solvers)) or real(self, solvers)
    )
    register_objective("plain_sum_rate", lambda v, p, c: SumRate(v.uavs, v.gamma, p, c))
    try:
        layouts = [Scenario.random(4, seed) for seed in range(3)]
        assert "plain_sum_rate" not in BATCHED
        _same_as_one_by_one(layouts, fbs_objective="plain_sum_rate")
        _same_as_one_by_one(layouts, channel=OneLayoutChannel())
        assert sizes and set(sizes) == {1}  # every layout a batch of one
    finally:
        del OBJECTIVES["plain_sum_rate"]
