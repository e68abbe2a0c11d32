"""Scaling laws and monotonicity of the model (docs/reference.md §2), checked with hypothesis."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from uavjrc import ElevationAngleChannel, FixedProbabilityChannel, Params, Scenario
from uavjrc.core import model
from uavjrc.core.evaluation import FEASIBILITY_RTOL, close_pairs, normalise_weights

SETTINGS = settings(max_examples=60, deadline=None)
PARAMS = Params()
CHANNELS = [FixedProbabilityChannel(), ElevationAngleChannel()]

gammas = st.floats(0.0, 0.99)
distances = st.floats(1.0, 5000.0)
factors = st.floats(1.01, 100.0)


def swarm(min_size: int = 1, max_size: int = 6) -> st.SearchStrategy:
    """(uavs (M, 3), gamma (M,), fbs (3,)): UAVs in the area below 90 m, FBS at 95 m (never at a UAV)."""

    @st.composite
    def build(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = draw(st.integers(min_size, max_size))
        xy = draw(hnp.arrays(float, (n, 2), elements=st.floats(0, 1000)))
        h = draw(hnp.arrays(float, n, elements=st.floats(1, 90)))
        gamma = draw(hnp.arrays(float, n, elements=st.floats(0.01, 0.99)))
        fbs = np.array([draw(st.floats(0, 1000)), draw(st.floats(0, 1000)), 95.0])
        return np.column_stack([xy, h]), gamma, fbs

    return build()


# --- radar --------------------------------------------------------------------------


@SETTINGS
@given(gamma=gammas, d=distances, k=factors, rcs=st.floats(0.01, 100))
def test_snr_falls_as_distance_to_the_fourth(gamma: float, d: float, k: float, rcs: float) -> None:
    near = model.radar_snr([gamma], [d], [rcs], PARAMS)[0]
    far = model.radar_snr([gamma], [k * d], [rcs], PARAMS)[0]
    assert far == pytest.approx(near / k**4, rel=1e-12)
    assert far < near


@SETTINGS
@given(gamma=gammas, d=distances, rcs=st.floats(0.01, 100))
def test_snr_equals_eta_min_at_the_radar_range(gamma: float, d: float, rcs: float) -> None:
    """Eq. (4) is eq. (1) solved for d at eta = eta_min, whatever eta_min is."""
    p = PARAMS.replace(snr_min_db=10 * math.log10(model.radar_snr([gamma], [d], [rcs], PARAMS)[0]))
    assert model.radar_range([gamma], [rcs], p)[0] == pytest.approx(d, rel=1e-12)


@SETTINGS
@given(gamma=gammas, p_t=st.floats(0.1, 1000), k=factors)
def test_radar_range_grows_as_power_to_the_quarter(gamma: float, p_t: float, k: float) -> None:
    low = model.radar_range([gamma], [1.0], PARAMS.replace(p_total_w=p_t))[0]
    high = model.radar_range([gamma], [1.0], PARAMS.replace(p_total_w=k * p_t))[0]
    assert high == pytest.approx(low * k**0.25, rel=1e-12)
    # The radar's share of the power is (1 - gamma): same law in (1 - gamma).
    half = model.radar_range([1 - (1 - gamma) / k], [1.0], PARAMS.replace(p_total_w=p_t))[0]
    assert half == pytest.approx(low / k**0.25, rel=1e-9)


# --- comms --------------------------------------------------------------------------


@SETTINGS
@given(data=swarm(), step=st.floats(0.01, 0.5))
def test_rate_rises_with_own_gamma_and_falls_for_everyone_else(
    data: tuple[np.ndarray, np.ndarray, np.ndarray], step: float
) -> None:
    uavs, gamma, fbs = data
    before = model.rates(uavs, gamma, fbs, PARAMS)
    for m in range(len(gamma)):
        raised = gamma.copy()
        raised[m] = min(gamma[m] + step, 1.0)
        after = model.rates(uavs, raised, fbs, PARAMS)
        assert after[m] > before[m]
        others = np.arange(len(gamma)) != m
        assert np.all(after[others] < before[others])  # more interference for every other UAV


@SETTINGS
@given(data=swarm(), k=st.floats(1.01, 5), channel=st.sampled_from(CHANNELS))
def test_rate_falls_with_distance_to_the_fbs(
    data: tuple[np.ndarray, np.ndarray, np.ndarray], k: float, channel: object
) -> None:
    """Moving UAV m away from the FBS along the same ray (same elevation angle) lowers its rate."""
    uavs, gamma, fbs = data
    before = model.rates(uavs, gamma, fbs, PARAMS, channel)
    for m in range(len(gamma)):
        moved = uavs.copy()
        moved[m] = fbs + k * (uavs[m] - fbs)
        after = model.rates(moved, gamma, fbs, PARAMS, channel)
        assert after[m] < before[m]
        # Its signal is weaker, so the others suffer less interference.
        others = np.arange(len(gamma)) != m
        assert np.all(after[others] >= before[others])


@SETTINGS
@given(data=swarm(max_size=1), k=st.floats(1.01, 5))
def test_single_uav_snr_scales_as_distance_squared(data: tuple[np.ndarray, np.ndarray, np.ndarray], k: float) -> None:
    """Without interference Psi = p^c g^T g^R h / (B^c delta_0), and h ~ d^-2 on a ray (eq. 5)."""
    uavs, gamma, fbs = data
    received = model.received_power(gamma, model.channel_gain(uavs, fbs, PARAMS), PARAMS)
    far = model.received_power(gamma, model.channel_gain(fbs + k * (uavs - fbs), fbs, PARAMS), PARAMS)
    np.testing.assert_allclose(model.sinr(far, PARAMS), model.sinr(received, PARAMS) / k**2, rtol=1e-12)
    assert model.sinr(received, PARAMS)[0] == pytest.approx(received[0] / (40e6 * 0.5e-10), rel=1e-12)


@SETTINGS
@given(data=swarm(min_size=2))
def test_rate_is_shannon_of_the_sinr(data: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    uavs, gamma, fbs = data
    received = model.received_power(gamma, model.channel_gain(uavs, fbs, PARAMS), PARAMS)
    psi = model.sinr(received, PARAMS)
    for m in range(len(gamma)):
        others = sum(received[u] for u in range(len(gamma)) if u != m)
        assert psi[m] == pytest.approx(received[m] / (others + 2e-3), rel=1e-9)
    np.testing.assert_allclose(model.rates(uavs, gamma, fbs, PARAMS), 40e6 * np.log2(1 + psi), rtol=1e-9)


# --- weights ------------------------------------------------------------------------


@SETTINGS
@given(w=hnp.arrays(float, st.integers(1, 30), elements=st.floats(0, 1e6)).filter(lambda w: w.sum() > 0))
def test_weights_normalise_to_one(w: np.ndarray) -> None:
    out = normalise_weights(w, len(w))
    assert math.fsum(out) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(out * w.sum(), w, rtol=1e-12, atol=1e-300)
    np.testing.assert_array_equal(normalise_weights(out, len(w)), out)  # idempotent
    sc = Scenario(np.full((len(w), 2), 500.0), weights=w)
    np.testing.assert_array_equal(sc.weights, out)


# --- C3 detection ------------------------------------------------------------------


def brute_force_pairs(points: np.ndarray, d_g: float) -> list[tuple[int, int, float]]:
    """Every pair i < j closer than d_g (with the documented tolerance), O(M^2)."""
    out = []
    for i, j in itertools.combinations(range(len(points)), 2):
        d = math.dist(points[i], points[j])
        if d < d_g * (1 - FEASIBILITY_RTOL):
            out.append((i, j, d))
    return out


@settings(max_examples=100, deadline=None)
@given(
    points=hnp.arrays(
        float, st.tuples(st.integers(0, 40), st.just(3)), elements=st.floats(0, 200).map(lambda v: round(v / 5) * 5)
    ),
    d_g=st.sampled_from([5.0, 10.0, 25.0, 40.0, 73.3]),
)
def test_close_pairs_equals_brute_force(points: np.ndarray, d_g: float) -> None:
    """Points on a 5 m grid: duplicates, and pairs exactly d_g apart (which meet C3), are common."""
    pairs, dist = close_pairs(points, d_g)
    got = [(int(i), int(j), float(d)) for (i, j), d in zip(pairs, dist, strict=True)]
    expected = brute_force_pairs(points, d_g)
    assert [g[:2] for g in got] == [e[:2] for e in expected]
    np.testing.assert_allclose([g[2] for g in got], [e[2] for e in expected], rtol=1e-12)


def test_close_pairs_boundary_examples() -> None:
    points = np.array([[0.0, 0, 40], [40.0, 0, 40], [0, 39.9, 40], [0, 39.9, 40]])
    pairs, dist = close_pairs(points, 40.0)
    assert pairs.tolist() == [[0, 2], [0, 3], [2, 3]]  # (0, 1) is exactly d_g apart: allowed
    np.testing.assert_allclose(dist, [39.9, 39.9, 0.0])
    empty, none = close_pairs(points[:2], 40.0)
    assert empty.shape == (0, 2) and none.shape == (0,)
