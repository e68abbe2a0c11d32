"""The system: parameters plus channel model, the one owner of equations (1)-(7) and of every constraint check.

:class:`System` binds a :class:`~uavjrc.core.params.Params` to a
:class:`~uavjrc.core.channel.ChannelModel`. Solvers, the audit
(:func:`uavjrc.core.evaluation.evaluate`), the command line and the JSON reader
ask it for figures (radar SNR and range, channel gain, SINR, rate) and for
verdicts (R_min, C1, C3, the box, the FBS floor and margin), so that each
tolerance and each limit is written once, here.

The equations themselves are the vectorised functions of
:mod:`uavjrc.core.model`; the methods here only bind the parameters and the
channel to them. Arrays have a leading axis over UAVs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from . import model
from .channel import ChannelModel, FixedProbabilityChannel
from .deployment import Deployment, Evaluation, Violation
from .numeric import Array
from .params import Params
from .resources import count_close_pairs

Mask = NDArray[np.bool_]

#: Relative tolerance of every constraint check (a figure within this fraction
#: of its limit counts as meeting it), so that answers placed on a constraint
#: boundary by bisection or an NLP solver are not failed by rounding.
FEASIBILITY_RTOL = 1e-9


def meets_rate(rate_bps: ArrayLike, rate_min_bps: float) -> Mask:
    """C2 per UAV: ``r_m >= R_min`` within :data:`FEASIBILITY_RTOL` (NaN fails)."""
    return np.asarray(rate_bps) >= rate_min_bps * (1.0 - FEASIBILITY_RTOL)


def separation_limit(min_distance: float) -> float:
    """Distance [m] below which two UAVs break C3 (``min_distance`` less the tolerance)."""
    return min_distance * (1 - FEASIBILITY_RTOL)


#: Distance [m] between the layouts of a batch along the k-d trees' fourth axis
#: (:func:`layout_coordinates`); a power of two, so that layout times gap is exact.
LAYOUT_GAP_M = 2.0**40


def layout_coordinates(points: Array, layout: NDArray[np.intp]) -> Array:
    """Points (n, 3) [m] of several independent layouts as (n, 4): layout ``layout[i]`` at ``layout * LAYOUT_GAP_M``.

    One k-d tree of these finds each layout's neighbours only, for any search
    radius below :data:`LAYOUT_GAP_M` (points of different layouts are at least
    that far apart), with the same distances, to the bit, as a tree of that
    layout alone: the fourth coordinates of a same-layout pair are equal, so
    their difference adds an exact zero to the squared distance after the
    three others.
    """
    return np.column_stack([points, layout * LAYOUT_GAP_M])


def check_layout_radius(radius: float) -> None:
    """Refuse a neighbour search of a batch whose radius [m] could reach from one layout to another."""
    if not radius < LAYOUT_GAP_M:
        raise ValueError(f"a neighbour radius of {radius:g} m is too large to keep the layouts of a batch apart")


def close_pairs(
    positions: Array, min_distance: float, layout: NDArray[np.intp] | None = None
) -> tuple[NDArray[np.intp], Array]:
    """Pairs (i < j) closer than ``min_distance`` [m] (C3 with its tolerance), found with a k-d tree in O(M log M).

    With ``layout`` (n,), the points of several independent layouts and pairs
    within a layout only (see :func:`layout_coordinates`). Returns the pairs
    sorted by (i, j) and their distances [m].
    """
    limit = separation_limit(min_distance)
    points = positions
    if layout is not None:
        check_layout_radius(limit)
        points = layout_coordinates(positions, layout)
    pairs = cKDTree(points).query_pairs(limit, output_type="ndarray")
    if len(pairs) == 0:
        return pairs.reshape(0, 2), np.empty(0)
    dist = model.row_norm(positions[pairs[:, 0]] - positions[pairs[:, 1]])
    keep = dist < limit
    order = np.lexsort((pairs[keep, 1], pairs[keep, 0]))
    return pairs[keep][order], dist[keep][order]


def fbs_floor(uav_heights: ArrayLike, params: Params) -> float | Array:
    """Lowest allowed FBS height: max_m H_m + d_h, capped at H_max [m].

    ``uav_heights`` (M,) gives a float; (L, M), one floor per layout (L,).
    """
    heights = np.asarray(uav_heights)
    if heights.ndim < 2:
        return min(float(np.max(heights)) + params.d_h_m, params.h_max_m)
    return np.minimum(np.max(heights, axis=-1) + params.d_h_m, params.h_max_m)


@dataclass(frozen=True)
class System:
    """Parameters and channel model of one problem: its equations and its constraint checks.

    Parameters
    ----------
    params : Params
        System parameters (docs/reference.md §1).
    channel : ChannelModel
        UAV-FBS channel model; the paper's fixed-probability model by default.
    """

    params: Params = field(default_factory=Params)
    channel: ChannelModel = field(default_factory=FixedProbabilityChannel)

    # --- equations (1)-(7) -----------------------------------------------------------------
    def radar_snr(self, gamma: ArrayLike, distance: ArrayLike, rcs: ArrayLike) -> Array:
        """Radar SNR eta_m of eq. (1) [linear] at UAV-target ``distance`` [m]."""
        return model.radar_snr(gamma, distance, rcs, self.params)

    def radar_range(self, gamma: ArrayLike, rcs: ArrayLike) -> Array:
        """Radar range R_m of eq. (4) [m]."""
        return model.radar_range(gamma, rcs, self.params)

    def gain(self, delta: Array) -> Array:
        """Channel gain h_m of eq. (5) for UAV-minus-FBS offsets ``delta`` (M, 3) [m]."""
        return self.channel.gain(delta, self.params)

    def channel_gain(self, uavs: Array, fbs: ArrayLike) -> Array:
        """Channel gain h_m of eq. (5) between each UAV (M, 3) and the FBS (3,) [m]."""
        return model.channel_gain(uavs, fbs, self.params, self.channel)

    def received_power(self, gamma: ArrayLike, gain: ArrayLike) -> Array:
        """Received comms power p^c g^T g_h^R h at the FBS [W]."""
        return model.received_power(gamma, gain, self.params)

    def sinr(self, received: Array) -> Array:
        """SINR of eq. (6) from every UAV's received power [W]."""
        return model.sinr(received, self.params)

    def rate_from_sinr(self, sinr: ArrayLike) -> Array:
        """Rate of eq. (7) [bit/s]."""
        return model.rate_from_sinr(sinr, self.params)

    def rates(self, uavs: Array, gamma: ArrayLike, fbs: ArrayLike) -> Array:
        """Rate of every UAV [bit/s] (eqs. 5-7)."""
        return model.rates(uavs, gamma, fbs, self.params, self.channel)

    def sum_rate(self, received_unit: Array, delta: Array) -> float:
        """R_t [bit/s] for received power per unit gain ``received_unit`` [W] and offsets ``delta`` [m]."""
        return model.sum_rate(received_unit, delta, self.params, self.channel)

    def sum_rate_and_grad(self, received_unit: Array, delta: Array) -> tuple[float, Array]:
        """R_t [bit/s] and its gradient with respect to the FBS position [bit/s/m]."""
        return model.sum_rate_and_grad(received_unit, delta, self.params, self.channel)

    # --- constraint checks ---------------------------------------------------------------
    def meets_rate(self, rate_bps: ArrayLike) -> Mask:
        """C2 per UAV: r_m >= R_min (within the tolerance)."""
        return meets_rate(rate_bps, self.params.rate_min_bps)

    def in_radar_range(self, distance: ArrayLike, radar_range: ArrayLike) -> Mask:
        """C1 per UAV: d_mn <= R_m (within the tolerance; NaN fails)."""
        return np.asarray(distance) <= np.asarray(radar_range) * (1 + FEASIBILITY_RTOL)

    def close_pairs(self, positions: Array) -> tuple[NDArray[np.intp], Array]:
        """C3: UAV pairs closer than d_g, and their distances [m]."""
        return close_pairs(positions, self.params.d_g_m)

    def separated(self, distance: ArrayLike) -> Mask:
        """C3 for one distance per row: at least d_g (within the tolerance)."""
        return np.asarray(distance) >= separation_limit(self.params.d_g_m)

    def fbs_floor(self, uav_heights: ArrayLike) -> float:
        """Lowest allowed FBS height: max_m H_m + d_h, capped at H_max [m]."""
        return fbs_floor(uav_heights, self.params)

    def fbs_margin(self, fbs: ArrayLike, uavs: Array) -> Mask:
        """The FBS margin per UAV: H_h - H_m >= d_h (within the tolerance)."""
        p = self.params
        return np.asarray(fbs)[..., 2, None] - uavs[..., 2] >= p.d_h_m - FEASIBILITY_RTOL * p.h_max_m

    def box(self) -> tuple[Array, Array]:
        """Lower and upper corners (x, y, H) of the allowed flight box (C5-C7) [m]."""
        p = self.params
        return np.array([p.x_min_m, p.y_min_m, 0.0]), np.array([p.x_max_m, p.y_max_m, p.h_max_m])

    def outside_box(self, points: Array) -> tuple[Mask, Mask]:
        """Which coordinates (rows x axes) lie below and above the box (C5, C6, C7).

        Each bound has the tolerance relative to the box's extent along
        that axis, except the floor of C7, which is strict (0 < H).
        """
        lo, hi = self.box()
        slack = FEASIBILITY_RTOL * (hi - lo)
        below = points < lo - slack
        below[..., 2] = points[..., 2] <= lo[2]
        return below, points > hi + slack

    def inside_box(self, points: Array) -> Mask:
        """Rows of ``points`` (..., n, 3) inside the box (C5-C7)."""
        below, above = self.outside_box(points)
        return ~(below | above).any(axis=-1)

    def gamma_valid(self, gamma: ArrayLike) -> Mask:
        """C8 per UAV: gamma in [0, 1] (within the tolerance)."""
        g = np.asarray(gamma)
        return (g >= -FEASIBILITY_RTOL) & (g <= 1 + FEASIBILITY_RTOL)

    # --- the audit -------------------------------------------------------------------------
    def evaluate(self, deployment: Deployment) -> Evaluation:
        """Every figure and every constraint verdict of ``deployment`` (see :func:`uavjrc.core.evaluation.evaluate`)."""
        return evaluate_system(deployment, self)


# --- the audit: every figure and every verdict of one deployment ---------------------------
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
        rate_met=system.meets_rate(rate),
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
    "LAYOUT_GAP_M",
    "MAX_LISTED_PAIRS",
    "System",
    "check_layout_radius",
    "close_pairs",
    "evaluate_system",
    "fbs_floor",
    "layout_coordinates",
    "meets_rate",
    "separation_violations",
]
