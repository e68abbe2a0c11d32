"""Summary statistics of a sweep table: means with 95 % intervals and feasible shares.

Conventions (also stated in the report):

* eta_t is averaged in dB (the mean of 10 log10 eta_t over layouts, i.e. a
  geometric mean), as the paper plots it; R_t is averaged in bit/s.
* Means use Student-t 95 % confidence intervals, mean +- t_{0.975, n-1} s / sqrt(n).
* The feasible share uses the Wilson score interval (sound near 0 % and 100 %).
* ``basis`` chooses the layouts: ``all`` (every seed, feasible or not),
  ``feasible`` (the method's own feasible layouts) or ``common`` (layouts on
  which every compared method is feasible: a paired, like-for-like comparison).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from ..core.numeric import Array
from .table import Table

BASES = ("all", "feasible", "common")
LEVEL = 0.95


def mean_ci(values: Array, level: float = LEVEL) -> tuple[float, float]:
    """Mean and half-width of its Student-t confidence interval (NaN half-width below 2 values).

    Parameters
    ----------
    values : ndarray
        Samples (any unit; the result has the same unit).
    level : float
        Confidence level.
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return float("nan"), float("nan")
    mean = float(x.mean())
    if x.size < 2 or not np.all(np.isfinite(x)):
        return mean, float("nan")
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    return mean, half


def wilson_interval(successes: int, trials: int, level: float = LEVEL) -> tuple[float, float]:
    """Wilson score interval (low, high) of a proportion; (NaN, NaN) without trials."""
    if trials == 0:
        return float("nan"), float("nan")
    z = float(stats.norm.ppf(0.5 + level / 2))
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


@dataclass(frozen=True)
class Series:
    """One method along one sweep; arrays have one entry per point with data.

    Attributes
    ----------
    x : ndarray
        Sweep values (N or p_t [W]).
    n_layouts : ndarray
        Layouts entering the means at each point.
    eta_db, eta_db_ci : ndarray
        Mean eta_t [dB] and its 95 % half-width.
    rate_bps, rate_bps_ci : ndarray
        Mean R_t [bit/s] and its 95 % half-width.
    feasible_share, feasible_lo, feasible_hi : ndarray
        Share of *all* layouts the method ends feasible, with its Wilson interval.
    rate_ok_share : ndarray
        Share of all layouts where every UAV meets R_min (constraint C2).
    """

    x: Array
    n_layouts: NDArray[np.int64]
    eta_db: Array
    eta_db_ci: Array
    rate_bps: Array
    rate_bps_ci: Array
    feasible_share: Array
    feasible_lo: Array
    feasible_hi: Array
    rate_ok_share: Array

    def at(self, x: float) -> int | None:
        """Index of sweep value ``x``, or ``None`` if the method has no data there."""
        hits = np.flatnonzero(self.x == x)
        return int(hits[0]) if hits.size else None


def common_feasible_mask(table: Table, x_column: str, methods: Sequence[str]) -> NDArray[np.bool_]:
    """Rows whose (point, seed) layout every one of ``methods`` ends feasible."""
    layout = list(zip(table[x_column].tolist(), table["seed"].tolist(), strict=True))
    counts: dict[tuple, int] = {}
    for key, method, ok in zip(layout, table["method"], table["feasible"], strict=True):
        if method in methods and ok:
            counts[key] = counts.get(key, 0) + 1
    return np.array([counts.get(key, 0) == len(methods) for key in layout], dtype=bool)


def summarise(table: Table, x_column: str, method: str, basis: str = "all", compared: Sequence[str] = ()) -> Series:
    """Per-point statistics of ``method`` along the sweep whose variable is ``x_column``.

    Parameters
    ----------
    table : Table
        A sweep table (one row per method, point and seed).
    x_column : str
        ``n_targets`` or ``p_total_w``.
    method : str
        The method to summarise.
    basis : {'all', 'feasible', 'common'}
        Which layouts enter the eta and rate means (see the module notes);
        feasible shares always count all layouts.
    compared : sequence of str
        The methods that define ``common`` feasibility.
    """
    if basis not in BASES:
        raise ValueError(f"basis must be one of {BASES}, got {basis!r}")
    mine = table["method"] == method
    rows = table.where(mine)
    if basis == "all":
        keep = np.ones(len(rows), dtype=bool)
    elif basis == "feasible":
        keep = rows["feasible"].astype(bool)
    else:
        keep = common_feasible_mask(table, x_column, compared)[mine]
    xs = np.unique(rows[x_column]).astype(float)
    out: dict[str, list[float]] = {name: [] for name in Series.__dataclass_fields__ if name != "x"}
    for x in xs:
        at = rows[x_column] == x
        sel = at & keep
        eta, eta_ci = mean_ci(rows["eta_total_db"][sel])
        rate, rate_ci = mean_ci(rows["rate_total_bps"][sel])
        trials, ok = int(at.sum()), int(rows["feasible"][at].sum())
        lo, hi = wilson_interval(ok, trials)
        rate_ok = rows["n_rate_satisfied"][at] == rows["n_targets"][at]
        values = (int(sel.sum()), eta, eta_ci, rate, rate_ci, ok / trials, lo, hi, float(rate_ok.mean()))
        for name, value in zip(out, values, strict=True):
            out[name].append(value)
    return Series(x=xs, **{k: np.array(v) for k, v in out.items()})
