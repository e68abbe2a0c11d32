"""Resource bounds: what a method will need, estimated before it starts, against a limit.

A solver class may define a classmethod ``estimate_bytes(scenario, options)``
returning the peak memory [bytes] its run would take (an upper-side estimate
from its own data structures; see each solver). :func:`uavjrc.solve` calls
:func:`check_fits` before any work, and a run that would not fit is refused
with one line: what it needs, the limit, and what to do instead. A new
backend (say another NLP solver for the optimum) supplies its own estimate;
a method without one is not checked.

The limit is :data:`DEFAULT_LIMIT_BYTES` (2 GiB), or the environment
variable ``UAVJRC_MEMORY_LIMIT`` (bytes, or a number with ``K``, ``M``,
``G``, ``T`` and an optional ``iB``/``B``, e.g. ``8GiB``).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .util import parse_size

DEFAULT_LIMIT_BYTES = 2 * 2**30
LIMIT_ENV = "UAVJRC_MEMORY_LIMIT"
#: Memory per UAV of the O(M) state every iterative method keeps (positions, powers, trial
#: moves, k-d trees, the audit) [bytes]. Measured at M = 1e5 above the imports' 76 MB of peak
#: RSS: DJRC 0.8 kB (20 grid iterations), FROC without its repair 1.4 kB.
BYTES_PER_UAV = 2048
#: Memory per UAV pair closer than d_g while pairs are listed (k-d tree output, index and
#: distance arrays, the per-pair path geometry of a C3 repair round) [bytes].
BYTES_PER_PAIR = 400


def memory_limit() -> int:
    """The memory limit [bytes]: ``UAVJRC_MEMORY_LIMIT`` if set, else 2 GiB."""
    text = os.environ.get(LIMIT_ENV)
    if not text:
        return DEFAULT_LIMIT_BYTES
    return parse_size(text, LIMIT_ENV)


def format_bytes(n: float) -> str:
    """``31_000_000_000`` -> ``'28.9 GiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def check_fits(cls: Any, scenario: Any, options: Any) -> None:
    """Refuse, before it starts, a run of solver class ``cls`` that would need more than the limit.

    Raises
    ------
    InputError
        Source ``method``, field the method name: the estimate, the limit and
        the advice (``cls.resource_advice`` if the class has one).
    """
    estimate = getattr(cls, "estimate_bytes", None)
    if estimate is None:
        return
    need, limit = int(estimate(scenario, options)), memory_limit()
    if need <= limit:
        return
    advice = getattr(cls, "resource_advice", "use fewer targets or a larger area")
    raise InputError(
        f"would need about {format_bytes(need)} of memory for {scenario.n_targets} UAVs, over the limit of "
        f"{format_bytes(limit)}; {advice}, or raise the limit with {LIMIT_ENV}=8GiB",
        "method",
        getattr(cls, "name", cls.__name__),
    )


def check_pair_memory(n_pairs: int, method: str, advice: str) -> None:
    """Refuse a step that would list ``n_pairs`` UAV pairs (e.g. a C3 repair round) beyond the limit.

    The pairs are counted first (:func:`count_close_pairs`, O(M) memory), so
    the refusal comes before the listing would allocate.
    """
    need, limit = BYTES_PER_PAIR * n_pairs, memory_limit()
    if need > limit:
        raise InputError(
            f"its C3 repair would list {n_pairs} UAV pairs closer than d_g, about {format_bytes(need)} of memory, "
            f"over the limit of {format_bytes(limit)}; {advice}, or raise the limit with {LIMIT_ENV}=8GiB",
            "method",
            method,
        )


def all_pairs_fit(n_points: int) -> bool:
    """Whether even all ``n_points (n_points - 1) / 2`` pairs would fit in the memory limit.

    Then no pair listing among ``n_points`` points can be refused, and
    :func:`check_close_pair_memory` need not count (about 3,000 points at the default limit).
    """
    return BYTES_PER_PAIR * (n_points * (n_points - 1) // 2) <= memory_limit()


def check_close_pair_memory(points: np.ndarray, radius: float, method: str, advice: str) -> None:
    """:func:`check_pair_memory` for the pairs of ``points`` closer than ``radius`` [m].

    Counts them (:func:`count_close_pairs`) only where :func:`all_pairs_fit`
    cannot rule a refusal out, so the check costs nothing for small swarms.
    """
    if not all_pairs_fit(len(points)):
        check_pair_memory(count_close_pairs(points, radius), method, advice)


#: Up to this many points every pair is compared directly instead of through a k-d tree (the same
#: pairs, at a fraction of the call overhead): in :func:`count_close_pairs` and the C3 repair of
#: :mod:`uavjrc.solvers.path`.
DIRECT_PAIRS_MAX = 64


def count_close_pairs(points: np.ndarray, radius: float) -> int:
    """Number of point pairs closer than ``radius`` [m], counted without listing them.

    A dual-tree count (``cKDTree.count_neighbors``): it counts whole subtrees
    at once, so it stays fast and O(M) in memory even where the pairs number
    in the billions. Up to :data:`DIRECT_PAIRS_MAX` points every pair is
    compared directly, the same count (squared distance at most
    ``radius**2``, as the tree counts) at a fraction of the call overhead.
    """
    m = len(points)
    if m < 2:
        return 0
    if m <= DIRECT_PAIRS_MAX:
        i, j = np.triu_indices(m, 1)
        diff = points[i] - points[j]
        return int(np.count_nonzero(np.einsum("ij,ij->i", diff, diff) <= radius * radius))
    # Coincident points merged and weighted by their number: a k-d tree cannot split equal points.
    uniq, counts = np.unique(points, axis=0, return_counts=True)
    tree = cKDTree(uniq)
    weights = counts.astype(float)
    ordered = tree.count_neighbors(tree, radius, weights=(weights, weights))  # (i, j), (j, i) and (i, i)
    return round((float(ordered) - len(points)) / 2)


def linear_bytes(n_uavs: int) -> int:
    """The O(M) part every iterative method needs [bytes]."""
    return BYTES_PER_UAV * n_uavs


def history_bytes(mode: str, n_uavs: int, max_iter: int, full_max_uavs: int) -> int:
    """Memory of a history record of ``max_iter`` iterations [bytes] (positions, gamma and FBS per entry when full)."""
    if mode == "totals" or (mode == "auto" and n_uavs > full_max_uavs):
        return 24 * (max_iter + 1)
    return 8 * (4 * n_uavs + 3) * (max_iter + 1)
