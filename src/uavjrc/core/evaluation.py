"""Evaluate a deployment: every figure of merit and every constraint of problem P.

This is the single audit used by every solver, the command line and the
tests: a result's ``feasible`` flag is whatever this function says about its
positions, power splits and FBS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from . import model
from .channel import ChannelModel
from .errors import InputError
from .numeric import check_coordinates
from .params import Params
from .resources import count_close_pairs
from .system import FEASIBILITY_RTOL, System, close_pairs, meets_rate, separation_limit
from .validation import as_number_array, normalise_weights

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Deployment:
    """Where everything is: the decision variables of problem P plus the targets.

    Attributes
    ----------
    targets : ndarray (M, 2)
        Ground target positions (x_n, y_n) [m]; UAV m serves target m.
    uavs : ndarray (M, 3)
        UAV positions q_m = (x, y, H) [m].
    gamma : ndarray (M,)
        Power split factors (share of p_t for comms).
    fbs : ndarray (3,)
        FBS position L^h [m].
    weights : ndarray (M,)
        Objective weights, summing to one.
    rcs : ndarray (M,)
        Target radar cross-sections [m^2].
    """

    targets: Array
    uavs: Array
    gamma: Array
    fbs: Array
    weights: Array
    rcs: Array

    @classmethod
    def build(
        cls,
        targets: ArrayLike,
        uavs: ArrayLike,
        gamma: ArrayLike,
        fbs: ArrayLike,
        params: Params,
        weights: ArrayLike | None = None,
        rcs: ArrayLike | None = None,
        source: str | None = None,
    ) -> Deployment:
        """Validate shapes and values and build a deployment (raises :class:`InputError`)."""
        t = as_number_array(targets, "targets", source)
        if t.ndim != 2 or t.shape[1] not in (2, 3) or len(t) == 0:
            raise InputError(f"must be a non-empty list of [x, y] or [x, y, 0], got shape {t.shape}", source, "targets")
        if t.shape[1] == 3 and np.any(t[:, 2] != 0):
            k = int(np.flatnonzero(t[:, 2] != 0)[0])
            raise InputError(f"ground targets have z = 0, got {t[k, 2]:g}", source, f"targets[{k}]")
        m = len(t)
        q = as_number_array(uavs, "uavs", source)
        if q.shape != (m, 3):
            raise InputError(f"must be {m} rows of [x, y, h] (one per target), got shape {q.shape}", source, "uavs")
        g = as_number_array(gamma, "gamma", source)
        if g.shape != (m,):
            raise InputError(f"must hold {m} numbers (one per UAV), got shape {g.shape}", source, "gamma")
        f = as_number_array(fbs, "fbs", source)
        if f.shape != (3,):
            raise InputError(f"must be [x, y, h], got shape {f.shape}", source, "fbs")
        for array, label in ((t, "targets"), (q, "uavs"), (f, "fbs")):
            check_coordinates(array, label, source)  # beyond 1e9 m, d^4 in eq. (1) overflows
        w = normalise_weights(np.ones(m) if weights is None else weights, m, source)
        r = np.full(m, params.rcs_m2) if rcs is None else as_number_array(rcs, "rcs_m2", source)
        if r.shape != (m,) or np.any(r <= 0):
            raise InputError(f"must hold {m} positive numbers", source, "rcs_m2")
        return cls(t[:, :2].copy(), q, g, f, w, r)


@dataclass(frozen=True)
class Violation:
    """One failed constraint: which, for whom, the value and the limit it breaks.

    ``uav`` is the UAV index, or ``None`` when the FBS breaks it; ``other`` is
    the second UAV of a C3 pair.
    """

    constraint: str
    uav: int | None
    value: float
    limit: float
    detail: str
    other: int | None = None

    def to_dict(self) -> dict:
        # JSON has no NaN or infinity: a non-finite figure is written as null
        value = self.value if math.isfinite(self.value) else None
        out = {"constraint": self.constraint, "uav": self.uav, "value": value, "limit": self.limit}
        if self.other is not None:
            out["other"] = self.other
        out["detail"] = self.detail
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Violation:
        return cls(
            data["constraint"],
            data.get("uav"),
            float(data["value"]),
            float(data["limit"]),
            data.get("detail", ""),
            data.get("other"),
        )


@dataclass(frozen=True)
class Evaluation:
    """Every figure of a deployment (docs/reference.md §2), per UAV and in total.

    Per-UAV arrays have shape (M,). SNRs are linear, distances in metres,
    rates in bit/s.
    """

    radar_snr: Array
    radar_range_m: Array
    target_distance_m: Array
    fbs_distance_m: Array
    channel_gain: Array
    sinr: Array
    rate_bps: Array
    objective: float
    eta_total: float
    rate_total_bps: float
    rate_min_bps: float
    violations: list[Violation] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        """True when no constraint of problem P fails."""
        return not self.violations

    @property
    def eta_total_db(self) -> float:
        """Total radar SNR eta_t in dB."""
        if self.eta_total <= 0:  # every UAV at gamma = 1 (or out of range): no radar power at all
            return -math.inf
        return 10.0 * math.log10(self.eta_total)

    @property
    def n_rate_satisfied(self) -> int:
        """Number of UAVs meeting R_min (C2)."""
        return int(np.count_nonzero(meets_rate(self.rate_bps, self.rate_min_bps)))


def evaluate(deployment: Deployment, params: Params, channel: ChannelModel = model.PAPER_CHANNEL) -> Evaluation:
    """Compute radar SNR, range, SINR, rate, totals and constraint violations.

    Parameters
    ----------
    deployment : Deployment
        Targets, UAV positions, power splits and FBS position.
    params : Params
        System parameters.
    channel : ChannelModel, optional
        UAV-FBS channel model; the paper's fixed-probability model by default.

    Returns
    -------
    Evaluation
        Every figure and the list of violated constraints (C1-C8 and the FBS
        height margin), each with its value and limit. Figures are computed
        with ``gamma`` clipped to [0, 1]; a ``gamma`` outside is reported as C8.
    """
    if not isinstance(deployment, Deployment):
        raise TypeError(f"deployment must be a Deployment (see Deployment.build), got {type(deployment).__name__}")
    if not isinstance(params, Params):
        raise TypeError(f"params must be a Params object, got {type(params).__name__}")
    if not callable(getattr(channel, "gain", None)):
        raise TypeError(f"channel must be a ChannelModel, got {type(channel).__name__}")
    return evaluate_system(deployment, System(params, channel))


def evaluate_system(deployment: Deployment, system: System) -> Evaluation:
    """:func:`evaluate` for a :class:`~uavjrc.core.system.System` (what :meth:`System.evaluate` runs)."""
    dep, params = deployment, system.params
    # Figures use gamma clipped to [0, 1] (C8 is judged on the raw value): outside it a
    # power would be negative and eq. (4) undefined.
    gamma = np.clip(dep.gamma, 0.0, 1.0)
    d_target = model.target_distance(dep.uavs, dep.targets)
    snr = system.radar_snr(gamma, d_target, dep.rcs)
    rng = system.radar_range(gamma, dep.rcs)
    h = system.channel_gain(dep.uavs, dep.fbs)
    psi = system.sinr(system.received_power(gamma, h))
    rate = system.rate_from_sinr(psi)
    return Evaluation(
        radar_snr=snr,
        radar_range_m=rng,
        target_distance_m=d_target,
        fbs_distance_m=model.row_norm(dep.uavs - dep.fbs),
        channel_gain=h,
        sinr=psi,
        rate_bps=rate,
        objective=float(np.dot(dep.weights, snr)),
        eta_total=float(snr.sum()),
        rate_total_bps=float(rate.sum()),
        rate_min_bps=params.rate_min_bps,
        violations=find_violations(dep, system, d_target, rng, rate),
    )


def find_violations(dep: Deployment, system: System, d_target: Array, rng: Array, rate: Array) -> list[Violation]:
    """List every failed constraint, in the order C1, C2, C3, C5-C8, FBS margin (checks of ``system``)."""
    params = system.params
    out: list[Violation] = []
    for m in np.flatnonzero(~system.in_radar_range(d_target, rng)):
        out.append(
            Violation(
                "C1",
                int(m),
                float(d_target[m]),
                float(rng[m]),
                f"target distance {d_target[m]:.6g} m exceeds radar range {rng[m]:.6g} m",
            )
        )
    for m in np.flatnonzero(~system.meets_rate(rate)):
        out.append(
            Violation(
                "C2",
                int(m),
                float(rate[m]),
                params.rate_min_bps,
                f"rate {rate[m]:.6g} bit/s below R_min {params.rate_min_bps:.6g} bit/s",
            )
        )
    out += separation_violations(dep.uavs, params.d_g_m)
    out += _box_violations(dep, system)
    for m in np.flatnonzero(~system.gamma_valid(dep.gamma)):
        limit = 0.0 if dep.gamma[m] < 0 else 1.0
        out.append(Violation("C8", int(m), float(dep.gamma[m]), limit, f"gamma {dep.gamma[m]:.6g} outside [0, 1]"))
    gap = dep.fbs[2] - dep.uavs[:, 2]
    for m in np.flatnonzero(~system.fbs_margin(dep.fbs, dep.uavs)):
        out.append(
            Violation(
                "FBS_MARGIN",
                int(m),
                float(gap[m]),
                params.d_h_m,
                f"FBS only {gap[m]:.6g} m above this UAV, margin d_h is {params.d_h_m:.6g} m",
            )
        )
    return out


#: Up to this many UAV pairs closer than d_g, C3 lists one violation per pair; beyond, one per UAV.
MAX_LISTED_PAIRS = 10_000


def separation_violations(uavs: Array, d_g: float) -> list[Violation]:
    """C3 violations: every UAV pair closer than ``d_g`` (i < j, ``uav`` i, ``other`` j).

    Where UAVs crowd (more than :data:`MAX_LISTED_PAIRS` pairs; a dense
    layout has O(M^2)), each UAV in breach is listed once instead, with its
    nearest neighbour as ``other``, so the audit stays O(M log M). Either
    way a UAV is in breach exactly when it appears in the list.
    """
    if len(uavs) < 2:
        return []
    limit = separation_limit(d_g)
    nearest, dist = nearest_other(uavs, limit)
    suspects = np.flatnonzero(dist <= limit)  # a superset of every UAV in a close pair
    if len(suspects) < 2:
        return []
    # Every suspect is in a pair, so 2 * MAX_LISTED_PAIRS suspects are too many without counting.
    if len(suspects) <= 2 * MAX_LISTED_PAIRS and count_close_pairs(uavs[suspects], limit) <= MAX_LISTED_PAIRS:
        pairs, pair_dist = close_pairs(uavs[suspects], d_g)
        return [
            Violation(
                "C3", int(i), float(d), d_g, f"only {d:.6g} m from UAV {j}, separation d_g is {d_g:.6g} m", int(j)
            )
            for (i, j), d in zip(suspects[pairs], pair_dist, strict=True)
        ]
    near = model.row_norm(uavs[suspects] - uavs[nearest[suspects]])
    crowded = near < limit
    return [
        Violation("C3", int(i), float(d), d_g, f"only {d:.6g} m from UAV {j} (its nearest), d_g is {d_g:.6g} m", int(j))
        for i, j, d in zip(suspects[crowded], nearest[suspects][crowded], near[crowded], strict=True)
    ]


def nearest_other(points: Array, radius: float) -> tuple[NDArray[np.intp], Array]:
    """Each point's nearest other point within ``radius`` and its distance (``inf`` and M where none).

    Coincident points are merged before the k-d tree query: a tree cannot
    split thousands of equal points (FROC parks every capped UAV on one
    point), and its query would then cost O(k^2) for k of them.
    """
    m = len(points)
    uniq, first, inverse, counts = np.unique(points, axis=0, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    dist, idx = cKDTree(uniq).query(uniq, k=2, distance_upper_bound=radius)
    found = idx[:, 1] < len(uniq)
    nearest = np.where(found, first[np.minimum(idx[:, 1], len(uniq) - 1)], m)[inverse]
    distance = dist[:, 1][inverse]
    # A point sharing its position: the nearest is another of its group, 0 m away.
    shared = counts[inverse] > 1
    mate = np.full(len(uniq), m)
    rest = np.setdiff1d(np.arange(m), first)  # every point but the first of its group
    mate[inverse[rest]] = rest
    own_first = first[inverse]
    nearest = np.where(shared, np.where(own_first == np.arange(m), mate[inverse], own_first), nearest)
    return nearest, np.where(shared, 0.0, distance)


def _box_violations(dep: Deployment, system: System) -> list[Violation]:
    points = np.vstack([dep.uavs, dep.fbs[None, :]])
    below, above = system.outside_box(points)
    lo, hi = system.box()
    fbs_row = len(dep.uavs)
    out: list[Violation] = []
    for axis, (name, label) in enumerate((("C5", "x"), ("C6", "y"), ("C7", "height"))):
        for m in np.flatnonzero(below[:, axis] | above[:, axis]):
            who = None if m == fbs_row else int(m)
            subject = "FBS" if who is None else "UAV"
            coord = points[m, axis]
            out.append(
                Violation(
                    name,
                    who,
                    float(coord),
                    float(lo[axis] if below[m, axis] else hi[axis]),
                    f"{subject} {label} {coord:.6g} m outside [{lo[axis]:.6g}, {hi[axis]:.6g}] m",
                )
            )
    return out


__all__ = [
    "FEASIBILITY_RTOL",
    "Deployment",
    "Evaluation",
    "Violation",
    "as_number_array",
    "close_pairs",
    "evaluate",
    "evaluate_system",
    "normalise_weights",
]
