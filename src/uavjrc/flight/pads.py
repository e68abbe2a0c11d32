"""Takeoff slots on the pads: the least time to full service over assignments of vehicles to pad slots."""

from __future__ import annotations

import numpy as np

from ..core.numeric import Array


def makespan_lower_bound(direct_s: Array, n_pads: int, spacing_s: float) -> float:
    """Least possible time to full service [s]; see :func:`pad_assignment`.

    ``direct_s`` is (V,) (each vehicle's fastest flight from its best pad, every
    pad taken as that good) or (V, pads) (from each pad).
    """
    return pad_assignment(np.asarray(direct_s, dtype=float), n_pads, spacing_s)[0]


def pad_assignment(direct_s: Array, n_pads: int, spacing_s: float) -> tuple[float, Array, Array]:
    """The least makespan over assignments of vehicles to pad takeoff slots, and one assignment attaining it.

    Parameters
    ----------
    direct_s : ndarray (V,) or (V, n_pads)
        Fastest direct flight of each vehicle from each pad [s] (vertical takeoff,
        then one straight leg at the speed limits): no plan gets the vehicle on
        station sooner after its takeoff. A (V,) array is the same from every pad.
    n_pads : int
        Pads over all sites.
    spacing_s : float
        Least spacing of two takeoffs from one pad [s]: the fastest time any
        vehicle needs to get ``separation_m`` away from the pad.

    Returns
    -------
    bound : float
        ``min over assignments max_j (k_j * spacing_s + direct_s[j, q_j])`` [s].
    pad, slot : ndarray (V,)
        The pad ``q_j`` and slot ``k_j`` of each vehicle in an assignment that attains it.

    Notes
    -----
    Why it is a lower bound: pad ``q``'s ``k``-th takeoff (0-based) is at
    ``k * spacing_s`` or later, and a vehicle taking off from ``q`` at ``t`` is
    on station at ``t + direct_s[j, q]`` or later; any plan is therefore one such
    assignment, and full service waits for its latest arrival. With one pad the
    minimum is the longest-first order (pairing the earliest slot with the
    longest flight: swapping two vehicles that break this order never lowers the
    maximum). With several pads the minimum is found exactly: a makespan ``T`` is
    attainable when every vehicle can be matched to its own (pad, slot) with
    ``k * spacing_s + direct_s[j, q] <= T`` (a bipartite matching); ``T`` is
    searched by bisection over the finitely many values ``k * spacing_s + direct_s[j, q]``.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    p = np.asarray(direct_s, dtype=float)
    if p.ndim == 1:
        p = np.repeat(p[:, None], n_pads, axis=1)
    v, q = p.shape
    slots = np.arange(v) * spacing_s  # no pad needs more than V slots
    arrive = p[:, :, None] + slots[None, None, :]  # (V, pads, slots)
    values = np.unique(arrive)

    def matching(limit: float) -> Array:
        graph = csr_matrix((arrive <= limit).reshape(v, q * v))
        return maximum_bipartite_matching(graph, perm_type="column")

    lo, hi = 0, len(values) - 1  # values[hi] is attainable: every vehicle alone on its own slot
    while lo < hi:
        mid = (lo + hi) // 2
        if (matching(values[mid]) >= 0).all():
            hi = mid
        else:
            lo = mid + 1
    match = matching(values[lo])
    pad, slot = match // v, match % v
    # slots of one pad in the order longest first, numbered 0, 1, ... (this never raises an arrival above the bound)
    for k in range(q):
        on = np.flatnonzero(pad == k)
        slot[on[np.argsort(-p[on, k], kind="stable")]] = np.arange(len(on))
    return float(values[lo]), pad, slot


__all__ = [
    "makespan_lower_bound",
    "pad_assignment",
]
