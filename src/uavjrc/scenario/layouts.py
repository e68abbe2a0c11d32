"""Seeded random target layouts: the paper's uniform ones and clustered ones (docs/reproduce.md).

* ``uniform`` -- :meth:`uavjrc.Scenario.random`: N targets uniform in the area
  (numpy PCG64, ``default_rng(seed)``). The paper's layouts.
* ``clustered`` -- the same uniform layout, then one seeded change that puts
  two victims close together (a family, a school yard): from a second
  stream ``default_rng([seed, CLUSTER_STREAM, N])`` draw two distinct targets
  i != j, a distance d uniform in [5, 40) m (below d_g = 40 m, so their UAVs
  cannot both hover over their own victims) and an angle theta uniform in
  [0, 2 pi); target j moves to ``t_i + d (cos theta, sin theta)``. An angle
  whose point falls outside the area is redrawn (at most
  :data:`CLUSTER_TRIES` times; then the point is put at distance d from t_i
  towards the area's centre). Every other target keeps its uniform place,
  so a clustered layout differs from the uniform one of the same seed by one
  target only. Needs N >= 2.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from ..core.errors import InputError
from ..core.params import Params
from .scenario import Scenario

LayoutKind = Literal["uniform", "clustered"]
#: The layout kinds, the paper's first.
LAYOUTS: tuple[str, ...] = get_args(LayoutKind)
#: Second seed word of the clustering stream (``b"cl"``), so it never repeats the uniform stream.
CLUSTER_STREAM = 0x636C
#: The forced pair's distance is uniform in [low, high) [m].
CLUSTER_DISTANCE_M = (5.0, 40.0)
#: Angles drawn before the fallback towards the area's centre.
CLUSTER_TRIES = 64


def check_layout(kind: str, field: str = "layouts") -> LayoutKind:
    """``kind`` if it names a layout kind; else :class:`~uavjrc.core.errors.InputError` on ``field``."""
    if kind not in LAYOUTS:
        raise InputError(f"choose {' or '.join(LAYOUTS)}, got {kind!r}", None, field)
    return kind  # type: ignore[return-value]


def layout_scenario(kind: str, n_targets: int, seed: int, params: Params | None = None) -> Scenario:
    """The seeded layout of ``kind`` with ``n_targets`` targets (module notes give the rule).

    Parameters
    ----------
    kind : {"uniform", "clustered"}
        Layout kind.
    n_targets : int
        Targets N (>= 2 for ``clustered``).
    seed : int
        Layout seed (>= 0).
    params : Params, optional
        System parameters (the area); Table I's by default.
    """
    kind = check_layout(kind)
    uniform = Scenario.random(n_targets, seed, params)
    if kind == "uniform":
        return uniform
    if n_targets < 2:
        raise InputError(f"a clustered layout needs at least 2 targets, got {n_targets}", None, "n_targets")
    targets = clustered_targets(uniform.targets, seed, uniform.params)
    return Scenario(targets, uniform.params, name=f"clustered-{n_targets}-seed{seed}")


def clustered_targets(targets: np.ndarray, seed: int, params: Params) -> np.ndarray:
    """``targets`` (N, 2) [m] with one target moved 5-40 m from another (the rule of the module notes)."""
    rng = np.random.default_rng([seed, CLUSTER_STREAM, len(targets)])
    i, j = rng.choice(len(targets), size=2, replace=False)
    distance = rng.uniform(*CLUSTER_DISTANCE_M)
    lo = np.array([params.x_min_m, params.y_min_m])
    hi = np.array([params.x_max_m, params.y_max_m])
    for _ in range(CLUSTER_TRIES):  # about 1.3 draws on average, at most 4 in a corner
        theta = rng.uniform(0.0, 2.0 * np.pi)
        point = targets[i] + distance * np.array([np.cos(theta), np.sin(theta)])
        if np.all(point >= lo) and np.all(point <= hi):
            break
    else:
        towards = 0.5 * (lo + hi) - targets[i]
        point = np.clip(targets[i] + distance * towards / max(float(np.hypot(*towards)), 1e-12), lo, hi)
    out = targets.copy()
    out[j] = point
    return out


__all__ = ["LAYOUTS", "LayoutKind", "check_layout", "clustered_targets", "layout_scenario"]
