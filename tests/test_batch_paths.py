"""FROC and ORFC ``run_batch``: hard batches give, bit for bit, the answers of ``solve``.

The layouts of one batch stop after very different numbers of alternations,
ORFC sweeps and C3 repair rounds; some oscillate and are damped; some are
infeasible; some crowd so that UAVs meet. Each must still get exactly the
answer it gets alone (``tests/test_batch.py`` checks the plain case).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial import cKDTree

from test_batch import _without_time, assert_batch_is_solve
from uavjrc import Scenario, solve, solve_batch
from uavjrc.core.errors import InputError
from uavjrc.core.resources import DIRECT_PAIRS_MAX, count_close_pairs
from uavjrc.core.system import close_pairs
from uavjrc.solvers.path_geometry import _layout_pairs

PATH_METHODS = ["froc", "orfc"]


def _crowded(n: int, side_m: float, seed: int, **params) -> Scenario:
    """``n`` targets in a square of ``side_m`` [m]: UAVs start in layers and meet on their paths."""
    xy = 400.0 + np.random.default_rng(seed).uniform(size=(n, 2)) * side_m
    return Scenario(xy).with_params(**params) if params else Scenario(xy)


def test_orfc_batch_mixes_damped_oscillations_with_quick_fixed_points() -> None:
    # (4, 1), (6, 3), (8, 5) oscillate and are damped (docs/baselines.md); the others settle in 2-3 alternations.
    layouts = [Scenario.random(n, s) for n, s in [(4, 1), (4, 2), (4, 4), (4, 7)]]
    layouts += [Scenario.random(6, s) for s in (2, 3, 4, 7, 11)]
    layouts += [Scenario.random(8, s) for s in (0, 1, 5, 8, 10)]
    batch = assert_batch_is_solve(layouts, "orfc")
    damping = [r.info["fbs_damping"] for r in batch]
    assert min(damping) < 0.01 and max(damping) == 1.0
    assert len({r.iterations for r in batch}) >= 4  # very different stopping iterations in one group
    assert {r.status for r in batch} == {"converged", "infeasible"}
    assert any(r.info["yielded_uavs"] for r in batch)


@pytest.mark.parametrize("method", PATH_METHODS)
@pytest.mark.parametrize("n", [2, 8, 20])
def test_batch_with_c3_repair_rounds(method: str, n: int) -> None:
    # Crowded and spread layouts of the same size in one group: many repair rounds next to none.
    layouts = [_crowded(n, side, seed) for seed, side in enumerate([20.0, 40.0, 80.0, 150.0, 600.0])]
    batch = assert_batch_is_solve(layouts, method)
    if n > 2 or method == "froc":  # two ORFC UAVs stop short of each other on their own
        assert any(r.info["yielded_uavs"] for r in batch)


def test_froc_batch_with_unseparated_uavs() -> None:
    # So crowded that the start needs layers and some pairs cannot be separated along their paths.
    layouts = [_crowded(12, side, seed) for seed, side in enumerate([5.0, 10.0, 30.0, 300.0])]
    batch = assert_batch_is_solve(layouts, "froc")
    assert any(r.info["unseparated_uavs"] for r in batch)
    assert any(not r.info["unseparated_uavs"] for r in batch)


@pytest.mark.parametrize("method", PATH_METHODS)
def test_batch_beyond_the_direct_pair_search(method: str) -> None:
    n = DIRECT_PAIRS_MAX + 6  # pairs found by one k-d tree per layout
    assert_batch_is_solve([_crowded(n, 300.0, seed) for seed in range(2)], method)


@pytest.mark.parametrize("method", PATH_METHODS)
def test_batch_across_powers_noise_and_options(method: str) -> None:
    layouts = []
    for seed in range(3):
        layouts.append(Scenario.random(10, seed).with_params(p_total_w=5.0))  # infeasible
        layouts.append(Scenario.random(10, seed).with_params(noise_psd_w_per_hz=0.5e-13))
        layouts.append(Scenario.random(10, seed))
    batch = assert_batch_is_solve(layouts, method)
    assert "infeasible" in {r.status for r in batch}
    assert_batch_is_solve(layouts[:4], method, separate=False)
    assert_batch_is_solve(layouts[:4], method, fbs_objective="sensing", max_iter=5)


def test_orfc_batch_under_the_elevation_channel_bisects() -> None:
    layouts = [Scenario.random(6, seed) for seed in range(4)]
    batch = solve_batch(layouts, "orfc", channel="elevation")
    for scenario, result in zip(layouts, batch, strict=True):
        assert _without_time(result) == _without_time(solve(scenario, "orfc", channel="elevation"))


@pytest.mark.parametrize("method", PATH_METHODS)
def test_batch_counts_pairs_before_listing_them_under_a_low_memory_limit(
    method: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 8 UAVs: 28 pairs at most, 11,200 bytes listed. At 12 kB every pair fits, but the
    # rounds count first (the branch taken for large swarms at the default limit).
    layouts = [_crowded(8, side, seed) for seed, side in enumerate([10.0, 60.0, 500.0])]
    monkeypatch.setenv("UAVJRC_MEMORY_LIMIT", "12K")
    monkeypatch.setattr("uavjrc.core.resources.check_fits", lambda *args: None)
    monkeypatch.setattr("uavjrc.solvers.check_fits", lambda *args: None)
    assert_batch_is_solve(layouts, method)
    # At 1 kB a round of 3 close pairs cannot be listed: alone and in the batch the same refusal.
    monkeypatch.setenv("UAVJRC_MEMORY_LIMIT", "1K")
    with pytest.raises(InputError, match=r"its C3 repair would list \d+ UAV pairs") as alone:
        solve(layouts[0], method)
    with pytest.raises(InputError, match=r"its C3 repair would list \d+ UAV pairs") as batched:
        solve_batch(layouts, method)
    assert str(alone.value) == str(batched.value)


def test_direct_pair_search_finds_the_k_d_tree_pairs() -> None:
    rng = np.random.default_rng(3)
    for trial in range(200):
        m = int(rng.integers(2, DIRECT_PAIRS_MAX + 1))
        q = rng.uniform(0, 150, (3 * m, 3))
        if trial % 2:  # a grid: duplicates and pairs exactly d_g apart
            q = np.round(q / 20.0) * 20.0
        found = np.column_stack(_layout_pairs(q, m, np.array([0, 2]), 20.0, False, "test", ""))
        expected = np.concatenate([close_pairs(q[k * m : (k + 1) * m], 20.0)[0] + k * m for k in (0, 2)])
        np.testing.assert_array_equal(found, expected.reshape(-1, 2))


def test_direct_pair_count_is_the_k_d_tree_count() -> None:
    rng = np.random.default_rng(4)
    for trial in range(200):
        m = int(rng.integers(2, 65))
        q = rng.uniform(0, 150, (m, 3))
        if trial % 2:
            q = np.round(q / 20.0) * 20.0
        tree = cKDTree(q)
        expected = (tree.count_neighbors(tree, 20.0) - m) // 2  # ordered pairs within 20 m, less (i, i)
        assert count_close_pairs(q, 20.0) == expected


@dataclass(frozen=True)
class _RowsOnlyChannel:
    """A user's channel that maps only (M, 3) offsets (h = 1 / (K0 d^2 loss)), as a registered model may."""

    loss: float = 2.0
    name: str = "rows_only"

    def gain(self, delta: np.ndarray, params) -> np.ndarray:
        return 1.0 / (params.k0 * self.loss * np.einsum("ij,ij->i", delta, delta))

    def gain_grad(self, delta: np.ndarray, params) -> tuple[np.ndarray, np.ndarray]:
        h = self.gain(delta, params)
        return h, (-2.0 * h / np.einsum("ij,ij->i", delta, delta))[:, None] * delta


@pytest.mark.parametrize("method", PATH_METHODS)
def test_batch_under_a_channel_that_maps_only_rows(method: str) -> None:
    channel = _RowsOnlyChannel()
    layouts = [Scenario.random(5, seed) for seed in range(3)]
    batch = solve_batch(layouts, method, channel=channel)
    for scenario, result in zip(layouts, batch, strict=True):
        assert _without_time(result) == _without_time(solve(scenario, method, channel=channel))


def test_direct_pair_search_in_chunks_of_layouts(monkeypatch: pytest.MonkeyPatch) -> None:
    """A batch too large for one direct comparison is compared a few layouts at a time, the same pairs."""
    monkeypatch.setattr("uavjrc.solvers.path_geometry.DIRECT_PAIRS_CHUNK", 50)  # 8 UAVs: 28 pairs, one layout a chunk
    layouts = [_crowded(8, side, seed) for seed, side in enumerate([10.0, 40.0, 80.0, 300.0])]
    for method in PATH_METHODS:
        assert_batch_is_solve(layouts, method)
    q = np.random.default_rng(5).uniform(0, 100, (5 * 8, 3))
    chunked = np.column_stack(_layout_pairs(q, 8, np.arange(5), 40.0, False, "test", ""))
    monkeypatch.setattr("uavjrc.solvers.path_geometry.DIRECT_PAIRS_CHUNK", 2**20)
    np.testing.assert_array_equal(chunked, np.column_stack(_layout_pairs(q, 8, np.arange(5), 40.0, False, "test", "")))
