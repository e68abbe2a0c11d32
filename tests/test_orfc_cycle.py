"""The FBS damping that ends the placement/P2 oscillation of ORFC (and FROC)."""

from __future__ import annotations

import numpy as np

from uavjrc import Scenario, solve
from uavjrc.solvers.path import FbsDamping


def test_damping_ends_an_exact_two_cycle():
    """P2 proposing A from B and B from A for ever: the moves halve at every reversal until below 1 m."""
    a, b = np.array([0.0, 0.0, 50.0]), np.array([160.0, 0.0, 50.0])
    damping, fbs, moves = FbsDamping(), a, []
    for _ in range(20):
        proposal = b if fbs[0] < 80.0 else a  # whichever end lies across the middle
        new = damping.step(fbs, proposal)
        moves.append(float(np.linalg.norm(new - fbs)))
        fbs = new
    assert moves[0] == 160.0 and min(moves) < 1.0
    assert damping.reversals >= 7 and damping.factor == 0.5**damping.reversals


def test_damping_leaves_a_converging_sequence_alone():
    damping, fbs = FbsDamping(), np.zeros(3)
    for k in range(10):  # steps shrinking geometrically, alternately overshooting by a quarter
        proposal = fbs + np.array([(-0.25) ** k * 100.0, 0.0, 0.0])
        assert np.array_equal(damping.step(fbs, proposal), proposal)
        fbs = proposal
    assert damping.factor == 1.0 and damping.reversals == 0


def test_orfc_layout_that_cycled_now_settles():
    """Random(4, 1) alternated between two FBS positions 163 m apart until max_iter on the code before damping."""
    r = solve(Scenario.random(4, 1), "orfc")
    assert r.status != "max_iter" and r.iterations < 40
    assert r.info["fbs_damping"] < 1.0 and "damped" in r.message
