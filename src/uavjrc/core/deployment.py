"""What the audit judges and what it says: a deployment, its figures and its violated constraints.

The data types only; the audit itself is :meth:`uavjrc.core.system.System.evaluate` (and
:func:`uavjrc.core.evaluation.evaluate`), so that these types sit below the system that fills them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .numeric import Array, check_coordinates
from .params import Params
from .validation import as_number_array, normalise_weights

Mask = NDArray[np.bool_]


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
    #: C2 per UAV, as the audit judged it (:meth:`System.meets_rate`: R_min within the tolerance).
    rate_met: Mask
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
        return int(np.count_nonzero(self.rate_met))


__all__ = ["Deployment", "Evaluation", "Violation"]
