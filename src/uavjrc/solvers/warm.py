"""Warm starts across a changed set of targets (victims found, victims rescued).

An operation re-plans whenever its set of victims changes; :func:`adapt_warm_start` builds a start for
the new set from the earlier answer: a shared target (matched by name, else by ground position) keeps
its UAV position and power split, a new one starts cold (:func:`_place_new`), the FBS where it was
(docs/operations.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.evaluation import Deployment
from ..core.numeric import Array
from ..scenario.scenario import Scenario

#: Two ground positions closer than this are the same target [m] (when names cannot tell).
SAME_TARGET_M = 1e-6


def _earlier_targets(start: Any) -> Array | None:
    """The earlier answer's target ground positions (M, 2) [m], if it carries them."""
    dep = getattr(start, "deployment", start)
    targets = getattr(dep, "targets", None)
    return None if targets is None else np.asarray(targets, dtype=float)[:, :2]


def match_targets(scenario: Scenario, start: Any) -> NDArray[np.intp] | None:
    """For each target of ``scenario``, the index of the same target in ``start`` (-1: new); ``None`` when
    ``start`` says nothing about its targets (a bare deployment is then taken as it is)."""
    earlier = _earlier_targets(start)
    if earlier is None:
        return None
    names_now, names_then = scenario.target_names, getattr(start, "target_names", None)
    match = np.full(scenario.n_targets, -1, dtype=np.intp)
    if names_now is not None and names_then is not None:
        index = {name: k for k, name in enumerate(names_then)}
        for k, name in enumerate(names_now):
            match[k] = index.get(name, -1)
        return match
    # Nearest earlier target per target; the same one only within SAME_TARGET_M.
    d = np.linalg.norm(scenario.targets[:, None, :] - earlier[None, :, :], axis=-1)
    nearest = np.argmin(d, axis=1)
    close = d[np.arange(len(nearest)), nearest] <= SAME_TARGET_M
    match[close] = nearest[close]
    return match


def _place_new(target: Array, taken: Array, params: Any) -> Array:
    """A start for a new target's UAV at least d_g from every position in ``taken`` (K, 3) [m].

    The first clear one of the cold start (x, y, d_g), the layers above it (d_g apart, within H_max - d_h)
    and points d_g to 2 d_g aside on each layer; else the cold start (the solver reports the breach of C3).
    """
    d_g, ceiling = params.d_g_m, params.h_max_m - params.d_h_m
    heights = np.arange(d_g, ceiling + 1e-9, d_g) if ceiling >= d_g else np.array([d_g])
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    offsets = [np.zeros(2)] + [r * np.array([np.cos(a), np.sin(a)]) for r in (d_g, 2 * d_g) for a in angles]
    lo = np.array([params.x_min_m, params.y_min_m])
    hi = np.array([params.x_max_m, params.y_max_m])
    for offset in offsets:
        xy = np.clip(target + offset, lo, hi)
        candidates = np.column_stack([np.tile(xy, (len(heights), 1)), heights])
        if len(taken) == 0:
            return candidates[0]
        clear = np.min(np.linalg.norm(candidates[:, None, :] - taken[None, :, :], axis=-1), axis=1) >= d_g
        if clear.any():
            return candidates[int(np.argmax(clear))]
    return np.array([*target, d_g])


def adapt_warm_start(scenario: Scenario, start: Any) -> Any:
    """``start`` (an earlier result or deployment) as a :class:`~uavjrc.core.evaluation.Deployment` for
    ``scenario``'s targets (``start`` itself when it describes the same targets or says nothing of them)."""
    match = match_targets(scenario, start)
    if match is None:
        return start
    if len(_earlier_targets(start)) == scenario.n_targets and np.array_equal(match, np.arange(scenario.n_targets)):
        return start
    uavs_then, gamma_then = np.asarray(start.uavs, dtype=float), np.asarray(start.gamma, dtype=float)
    shared = match >= 0
    uavs = np.zeros((scenario.n_targets, 3))
    gamma = np.zeros(scenario.n_targets)
    uavs[shared], gamma[shared] = uavs_then[match[shared]], gamma_then[match[shared]]
    taken = list(uavs[shared])
    for k in np.flatnonzero(~shared):
        uavs[k] = _place_new(scenario.targets[k], np.array(taken).reshape(-1, 3), scenario.params)
        taken.append(uavs[k])
    fbs = np.asarray(start.fbs, dtype=float)
    return Deployment.build(scenario.targets, uavs, gamma, fbs, scenario.params, scenario.weights, scenario.rcs)


__all__ = ["SAME_TARGET_M", "adapt_warm_start", "match_targets"]
