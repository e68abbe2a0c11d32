"""DJRC+ in lockstep over many layouts (``DjrcPlus.run_batch``): every answer bit for bit that of ``solve``."""

from __future__ import annotations

import numpy as np
import pytest

from test_batch import _without_time
from uavjrc import Params, Scenario, solve, solve_batch
from uavjrc.core.channel import FixedProbabilityChannel
from uavjrc.solvers.djrc_plus_response import ProximitySensor, Swarms
from uavjrc.solvers.djrc_swarm import undo_close_moves
from uavjrc.solvers.fbs_objectives import OBJECTIVES, register_objective


def _assert_batch_is_solve(layouts: list[Scenario], **options) -> list:
    batch = solve_batch(layouts, "djrc+", **options)
    for k, (scenario, result) in enumerate(zip(layouts, batch, strict=True)):
        assert _without_time(result) == _without_time(solve(scenario, "djrc+", **options)), f"layout {k}"
    return batch


def _crowded(n: int, seed: int) -> Scenario:
    """Targets within a few metres of each other in a 20 m x 20 m area: no room to spread them d_g apart,
    and beyond two layers too crowded to start apart (infeasible at the start)."""
    rng = np.random.default_rng(seed)
    return Scenario(500.0 + rng.uniform(0.0, 5.0, (n, 2)), Params(x_min_m=490, x_max_m=510, y_min_m=490, y_max_m=510))


def test_batch_mixes_sizes_stopping_times_and_infeasible_starts():
    # N = 2 and N = 20 in one call; crowded layouts stop at their start while the others run on.
    layouts = [Scenario.random(2, s) for s in range(3)]
    layouts += [Scenario.random(20, s) for s in (0, 1, 3)] + [_crowded(20, 1)]
    layouts.insert(1, _crowded(2, 0))
    batch = _assert_batch_is_solve(layouts)
    assert {r.status for r in batch} >= {"converged", "infeasible"}
    iterations = [r.iterations for r in batch if r.iterations > 0]
    assert max(iterations) >= 5 * min(iterations)  # the layouts stop at very different iterations


@pytest.mark.parametrize(
    "changes",
    [{"p_total_w": 5.0}, {"p_total_w": 50.0}, {"noise_psd_w_per_hz": 0.5e-13}, {"rate_min_bps": 2e6}],
)
def test_batch_under_power_and_noise_changes(changes):
    # Low power and a high R_min make layouts infeasible; low noise changes when they settle.
    layouts = [Scenario.random(8, s).with_params(**changes) for s in range(6)]
    _assert_batch_is_solve(layouts)


@pytest.mark.parametrize(
    "options",
    [
        {"max_iter": 3},  # layouts stop by max_iter in the middle of the batch
        {"fbs_start": "centroid", "history": "totals"},
        {"fbs_objective": "sum_rate", "damping": 0.5},
        {"fbs_rule": "fixed", "fbs_lr": 1e-4, "fbs_starts": 0},
    ],
)
def test_batch_under_options(options):
    _assert_batch_is_solve([Scenario.random(6, s) for s in range(5)], **options)


def test_batch_with_weights_rcs_and_another_channel():
    # Per-target weights and RCS differ between layouts of one group; the elevation channel is not eq. (5).
    rng = np.random.default_rng(11)
    layouts = [
        Scenario(s.targets, weights=rng.uniform(0.5, 2.0, 7), rcs=rng.uniform(0.5, 3.0, 7))
        for s in (Scenario.random(7, k) for k in range(4))
    ]
    _assert_batch_is_solve(layouts)
    batch = solve_batch(layouts[:3], "djrc+", channel="elevation")
    for scenario, result in zip(layouts[:3], batch, strict=True):
        assert _without_time(result) == _without_time(solve(scenario, "djrc+", channel="elevation"))


class _OneLayoutChannel:
    """eq. (5) written for one layout's offsets (M, 3) only, as a third-party model may be (no ``batched``)."""

    name = "one_layout"

    def gain(self, delta, params):
        return FixedProbabilityChannel().gain(delta, params) + 0.0 * np.einsum("ij,ij->i", delta, delta)

    def gain_grad(self, delta, params):
        np.einsum("ij,ij->i", delta, delta)  # fails on (L, M, 3)
        return FixedProbabilityChannel().gain_grad(delta, params)


def test_channels_and_objectives_that_map_one_layout_only():
    # djrc+ still solves with them (its FBS start scores candidates layout by layout), and a batch of
    # them is solved one by one: the same answers as the paper's channel / the sensing objective.
    layouts = [Scenario.random(5, s) for s in range(3)]
    one = solve(layouts[0], "djrc+", channel=_OneLayoutChannel())
    assert _without_time(one) | {"channel": None} == _without_time(solve(layouts[0], "djrc+")) | {"channel": None}
    batch = solve_batch(layouts, "djrc+", channel=_OneLayoutChannel())
    for scenario, result in zip(layouts, batch, strict=True):
        assert _without_time(result) == _without_time(solve(scenario, "djrc+", channel=_OneLayoutChannel()))
    register_objective("plain_sensing", OBJECTIVES["sensing"][0], OBJECTIVES["sensing"][1])
    try:
        _assert_batch_is_solve(layouts, fbs_objective="plain_sensing")
    finally:
        del OBJECTIVES["plain_sensing"]


def test_batch_of_single_uavs():
    _assert_batch_is_solve([Scenario.random(1, s) for s in range(3)])


def test_layout_sensor_reads_as_a_kd_tree_of_each_layout():
    # One sensor of many layouts (ids row-major) against one per layout: distances and positions bit for
    # bit, including neighbours at d_g to within rounding; part of each layout present, as in the retry rounds.
    rng = np.random.default_rng(3)
    m, n_layouts, radius = 7, 40, 40.0
    positions = rng.uniform(0.0, 120.0, (n_layouts * m, 3))
    present = rng.uniform(size=n_layouts * m) < 0.6
    owners = rng.integers(0, n_layouts * m, 500)
    offset = rng.normal(size=(500, 3))
    offset *= (radius * (1 + rng.normal(0.0, 1e-15, 500)) / np.linalg.norm(offset, axis=1))[:, None]
    points = np.concatenate([positions[owners] + rng.normal(0.0, 30.0, (500, 3)), positions[owners] + offset])
    owners = np.concatenate([owners, owners])
    ids = np.flatnonzero(present)
    dist, where = ProximitySensor(positions[ids], ids, layout_size=m).nearest(points, owners, radius)
    for layout in range(n_layouts):
        mine = np.flatnonzero(owners // m == layout)
        keep = ids[ids // m == layout]
        d, w = ProximitySensor(positions[keep], keep).nearest(points[mine], owners[mine], radius)
        np.testing.assert_array_equal(dist[mine], d)
        np.testing.assert_array_equal(where[mine], w)
    assert np.isfinite(dist).any() and np.isinf(dist).any()


def test_swarms_undo_the_moves_one_layout_would_undo():
    rng = np.random.default_rng(5)
    m, n_layouts, d_g = 9, 60, 40.0
    position = rng.uniform(0.0, 150.0, (n_layouts * m, 3))
    movers = rng.uniform(size=n_layouts * m) < 0.7
    undo = Swarms(d_g, m).undo(position, movers)
    for layout in range(n_layouts):
        rows = slice(layout * m, (layout + 1) * m)
        np.testing.assert_array_equal(undo[rows], undo_close_moves(position[rows], movers[rows], d_g))
    assert undo.any() and not undo.all()


@pytest.mark.slow
def test_batch_of_many_random_layouts():
    # 60 layouts at N = 10 with Table I's parameters: the shape of one point of the reproduction.
    _assert_batch_is_solve([Scenario.random(10, s) for s in range(60)])
