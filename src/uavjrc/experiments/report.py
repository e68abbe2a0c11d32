"""The paper's claims, checked against the sweep tables, and the Markdown report.

Every number in the report is computed here from the tables (the CSV files),
so the verdicts can be re-derived from ``fig4.csv`` and ``fig5.csv`` alone.

How a claim is checked
----------------------
A comparison between methods (e.g. "DJRC has the highest eta_t") is made at
each point of a sweep on the means of two sets of layouts: *all* layouts
(what the figures draw), and the layouts on which DJRC, FROC and ORFC all end
feasible (*commonly feasible*: a like-for-like comparison that an infeasible
answer cannot win by breaking a constraint). It counts as holding at a point
only if it holds on both (on all layouts alone where no layout is commonly
feasible). A trend ("eta_t falls as N grows") is checked between consecutive
points on the all-layout means of each method. A check *holds* if it holds
at every point (or step), *fails* if at none, and *partly holds* otherwise;
a claim's verdict combines its checks the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..solvers import method_label
from .definitions import BASE_METHODS, OPTIMAL, Sweep
from .stats import Series, summarise
from .table import Table

#: The paper's claims compare its three methods.
COMPARED: tuple[str, ...] = BASE_METHODS
HOLDS, PARTLY, FAILS, UNTESTED = "holds", "partly holds", "fails", "not evaluated"


@dataclass(frozen=True)
class Check:
    """One testable statement, tallied over the points (or steps) of a sweep.

    Attributes
    ----------
    text : str
        What is checked.
    passed, total : int
        Points where it holds, and points where it could be evaluated.
    failures : tuple of str
        The points where it does not hold, with the numbers.
    note : str
        What the tally rests on, e.g. how many points had commonly feasible layouts.
    """

    text: str
    passed: int
    total: int
    failures: tuple[str, ...] = ()
    note: str = ""

    @property
    def verdict(self) -> str:
        if self.total == 0:
            return UNTESTED
        return HOLDS if self.passed == self.total else FAILS if self.passed == 0 else PARTLY


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims and the checks it rests on."""

    statement: str
    checks: tuple[Check, ...]

    @property
    def verdict(self) -> str:
        verdicts = {c.verdict for c in self.checks} - {UNTESTED}
        if not verdicts:
            return UNTESTED
        return verdicts.pop() if verdicts in ({HOLDS}, {FAILS}) else PARTLY


@dataclass(frozen=True)
class SweepData:
    """A sweep and its table."""

    sweep: Sweep
    table: Table


# --- per-point means -------------------------------------------------------------------


def _means(data: SweepData, basis: str) -> dict[str, Series]:
    methods = [m for m in data.table.methods() if m != OPTIMAL]
    compared = [m for m in COMPARED if m in methods]
    return {m: summarise(data.table, data.sweep.x_column, m, basis, compared) for m in methods}


def _value(series: dict[str, Series], method: str, x: float, metric: str) -> float | None:
    s = series.get(method)
    i = None if s is None else s.at(x)
    if i is None or s.n_layouts[i] == 0:
        return None
    return float(getattr(s, metric)[i])


def _x_name(sweep: Sweep, x: float) -> str:
    return f"N = {x:g}" if sweep.x_column == "n_targets" else f"p_t = {x:g} W"


def _fmt(metric: str, value: float) -> str:
    return f"{value:.2f} dB" if metric == "eta_db" else f"{value / 1e6:.3f} Mbit/s"


# --- checks ----------------------------------------------------------------------------


def comparison_check(
    data: SweepData,
    text: str,
    metric: str,
    holds: Callable[[dict[str, float]], bool],
    methods: Sequence[str] = COMPARED,
) -> Check:
    """Tally ``holds(means)`` over the sweep's points on both bases (see the module notes).

    Parameters
    ----------
    data : SweepData
        The sweep.
    text : str
        The statement, for the report.
    metric : {'eta_db', 'rate_bps'}
        Which mean is compared.
    holds : callable
        Takes ``{method: mean}`` and says whether the statement holds.
    methods : sequence of str
        Methods that must all have data at a point for it to count.
    """
    bases = {basis: _means(data, basis) for basis in ("all", "common")}
    passed, total, with_common, failures = 0, 0, 0, []
    for x in _points(data):
        means = {b: {m: _value(s, m, x, metric) for m in methods} for b, s in bases.items()}
        if any(v is None for v in means["all"].values()):
            continue
        total += 1
        n_common = _n_layouts(bases["common"], methods[0], x)
        with_common += n_common > 0
        if holds(means["all"]) and (n_common == 0 or holds(means["common"])):
            passed += 1
            continue
        detail = f"{_x_name(data.sweep, x)}: all layouts {_listing(means['all'], metric)}"
        if n_common:
            detail += f"; commonly feasible ({n_common} layouts) {_listing(means['common'], metric)}"
        else:
            detail += "; no commonly feasible layout"
        failures.append(detail)
    note = f"commonly feasible layouts at {with_common} of {total} points" if total else ""
    return Check(f"{text} ({data.sweep.figure_name})", passed, total, tuple(failures), note)


def _n_layouts(series: dict[str, Series], method: str, x: float) -> int:
    s = series.get(method)
    i = None if s is None else s.at(x)
    return 0 if i is None else int(s.n_layouts[i])


def _listing(means: dict[str, float], metric: str) -> str:
    return ", ".join(f"{method_label(m)} {_fmt(metric, v)}" for m, v in means.items())


def _points(data: SweepData) -> list[float]:
    return [float(n if data.sweep.x_column == "n_targets" else p) for n, p in data.sweep.points]


def rate_min_check(data: SweepData, method: str = "djrc") -> Check:
    """Does ``method`` leave every UAV at r_m >= R_min on every layout, at each point?"""
    s = _means(data, "all").get(method)
    if s is None:
        return Check(f"{method_label(method)} meets R_min on every layout ({data.sweep.figure_name})", 0, 0)
    ok = s.rate_ok_share >= 1.0
    failures = tuple(
        f"{_x_name(data.sweep, x)}: {100 * share:.0f} % of {n} layouts"
        for x, share, n, good in zip(s.x, s.rate_ok_share, s.n_layouts, ok, strict=True)
        if not good
    )
    overall = float(np.mean(s.rate_ok_share)) if s.x.size else math.nan
    text = (
        f"{method_label(method)} meets R_min (every UAV) on every layout ({data.sweep.figure_name}; "
        f"{100 * overall:.1f} % of layouts overall)"
    )
    return Check(text, int(ok.sum()), int(ok.size), failures)


def trend_check(data: SweepData, method: str, falling: bool) -> Check:
    """Does ``method``'s mean eta_t (all layouts) fall (or rise) at every step of the sweep?"""
    s = _means(data, "all").get(method)
    word = "falls" if falling else "rises"
    text = f"{method_label(method)}: mean η_t {word} at every step of {data.sweep.figure_name}"
    if s is None or s.x.size < 2:
        return Check(text, 0, 0)
    steps = np.diff(s.eta_db)
    good = steps < 0 if falling else steps > 0
    failures = tuple(
        f"{_x_name(data.sweep, a)} → {b:g}: {ea:.2f} → {eb:.2f} dB ({eb - ea:+.2f} dB)"
        for a, b, ea, eb, ok in zip(s.x[:-1], s.x[1:], s.eta_db[:-1], s.eta_db[1:], good, strict=True)
        if not ok
    )
    total_change = f"; {s.eta_db[0]:.2f} → {s.eta_db[-1]:.2f} dB end to end"
    note = ""
    if data.sweep.x_column == "n_targets":
        # eta_t is a sum over the N UAVs, so it can grow with N while each UAV's share falls.
        per_uav = s.eta_db - 10.0 * np.log10(s.x)
        note = f"per UAV, η_t/N goes {per_uav[0]:.2f} → {per_uav[-1]:.2f} dB"
    return Check(text + total_change, int(good.sum()), int(good.size), failures, note)


def evaluate_claims(targets: SweepData, power: SweepData) -> list[Claim]:
    """The paper's five claims checked on the Fig. 4 (targets) and Fig. 5 (power) tables."""
    both = (targets, power)
    d, f, o = COMPARED
    claims = [
        Claim(
            "DJRC has the highest η_t while meeting R_min",
            tuple(comparison_check(s, "DJRC has the highest mean η_t", "eta_db", _highest(d)) for s in both)
            + tuple(rate_min_check(s, d) for s in both),
        ),
        Claim(
            "FROC has the highest R_t and the lowest η_t",
            tuple(comparison_check(s, "FROC has the highest mean R_t", "rate_bps", _highest(f)) for s in both)
            + tuple(comparison_check(s, "FROC has the lowest mean η_t", "eta_db", _lowest(f)) for s in both),
        ),
        Claim(
            "ORFC sits between FROC and DJRC",
            tuple(comparison_check(s, "FROC < ORFC < DJRC in mean η_t", "eta_db", _between(o, f, d)) for s in both)
            + tuple(
                comparison_check(s, "ORFC's mean R_t lies between the others'", "rate_bps", _inside(o)) for s in both
            ),
        ),
        Claim(
            "η_t falls as N grows",
            tuple(trend_check(targets, m, falling=True) for m in _trend_methods(targets)),
        ),
        Claim("η_t rises with p_t", tuple(trend_check(power, m, falling=False) for m in _trend_methods(power))),
    ]
    return claims


def _trend_methods(data: SweepData) -> list[str]:
    return [m for m in data.table.methods() if m != OPTIMAL]


def _highest(method: str) -> Callable[[dict[str, float]], bool]:
    return lambda v: all(v[method] > x for m, x in v.items() if m != method)


def _lowest(method: str) -> Callable[[dict[str, float]], bool]:
    return lambda v: all(v[method] < x for m, x in v.items() if m != method)


def _between(mid: str, low: str, high: str) -> Callable[[dict[str, float]], bool]:
    return lambda v: v[low] < v[mid] < v[high]


def _inside(mid: str) -> Callable[[dict[str, float]], bool]:
    return lambda v: min(x for m, x in v.items() if m != mid) < v[mid] < max(x for m, x in v.items() if m != mid)
