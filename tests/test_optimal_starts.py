"""The multi-start's stop rule, replayed on made-up objective sequences (no NLP runs)."""

from __future__ import annotations

import math

from uavjrc.solvers.optimal import IMPROVE_RTOL, StopRule


def stops_after(rule: StopRule, tops: list[float]) -> int | None:
    """How many starts ``rule`` polishes on the best-so-far sequence ``tops`` (None: it never stops)."""
    for k, top in enumerate(tops, 1):
        if rule.record(top):
            return k
    return None


def test_patience_counts_starts_without_a_relative_improvement():
    """Patience 2: 10 -> 20 improves; 20 (1 idle), 20 (1 + 1e-7 is below the 1e-6 step: 2 idle) stops."""
    assert stops_after(StopRule(2), [10.0, 20.0, 20.0, 20.0 * (1 + 0.1 * IMPROVE_RTOL), 30.0]) == 4
    # a rise by more than 1e-6 relative resets the count
    assert stops_after(StopRule(2), [10.0, 10.0, 10.0 * (1 + 10 * IMPROVE_RTOL), 10.1, 10.1, 10.1]) == 6


def test_the_always_polished_starts_run_before_patience_applies():
    """Patience 1 would stop at the second start; with 4 always polished it stops at the fourth."""
    assert stops_after(StopRule(1), [5.0, 5.0, 5.0, 5.0, 5.0]) == 2
    assert stops_after(StopRule(1, always=4), [5.0, 5.0, 5.0, 5.0, 5.0]) == 4


def test_the_hopeless_stop_needs_every_start_so_far_infeasible():
    """3 starts with nothing feasible stop; one feasible start anywhere before keeps patience in charge."""
    none = -math.inf
    assert stops_after(StopRule(6, infeasible_patience=3), [none] * 8) == 3
    assert stops_after(StopRule(6, infeasible_patience=0), [none] * 8) == 6  # only patience (no improvement)
    assert stops_after(StopRule(6, infeasible_patience=3), [none, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]) == 8


def test_patience_zero_polishes_every_start():
    assert stops_after(StopRule(0, infeasible_patience=3), [-math.inf] * 10 + [1.0] * 10) is None
