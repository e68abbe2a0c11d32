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
from dataclasses import dataclass, replace

import numpy as np
from scipy import stats as scipy_stats

from ..solvers import method_label, paper_methods
from .definitions import OPTIMAL, Sweep
from .stats import LEVEL, Series, common_feasible_mask, summarise
from .table import Table

HOLDS, PARTLY, FAILS, UNTESTED = "holds", "partly holds", "fails", "not evaluated"
INCONCLUSIVE = "inconclusive"
#: Significance level of the trend statistic (two-sided).
ALPHA = 1.0 - LEVEL
UP, DOWN, FLAT, MIXED = "up", "down", "flat within noise", "mixed"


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
    outcome: str | None = None

    @property
    def verdict(self) -> str:
        if self.outcome is not None:
            return self.outcome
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
        if len(verdicts) == 1:
            return verdicts.pop()
        # A claim that no check supports cannot partly hold: it fails where any check fails.
        if not verdicts & {HOLDS, PARTLY}:
            return FAILS if FAILS in verdicts else INCONCLUSIVE
        return PARTLY


@dataclass(frozen=True)
class SweepData:
    """A sweep and its table."""

    sweep: Sweep
    table: Table


# --- per-point means -------------------------------------------------------------------


def _means(data: SweepData, basis: str) -> dict[str, Series]:
    methods = [m for m in data.table.methods() if m != OPTIMAL]
    compared = [m for m in paper_methods() if m in methods]
    return {m: summarise(data.table, data.sweep.x_column, m, basis, compared) for m in methods}


def _value(series: dict[str, Series], method: str, x: float, metric: str) -> float | None:
    s = series.get(method)
    i = None if s is None else s.at(x)
    if i is None or s.n_layouts[i] == 0:
        return None
    return float(getattr(s, metric)[i])


def _x_name(sweep: Sweep, x: float) -> str:
    if sweep.x_column == "n_targets":
        return f"N = {x:g}"
    if sweep.x_column == "p_total_w":
        return f"p_t = {x:g} W"
    return f"δ0 = {x:g} W/Hz"


def _fmt(metric: str, value: float) -> str:
    return f"{value:.2f} dB" if metric == "eta_db" else f"{value / 1e6:.3f} Mbit/s"


# --- checks ----------------------------------------------------------------------------


def comparison_check(
    data: SweepData,
    text: str,
    metric: str,
    holds: Callable[[dict[str, float]], bool],
    methods: Sequence[str] | None = None,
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
    methods : sequence of str, optional
        Methods that must all have data at a point for it to count (default: the paper's).
    """
    methods = paper_methods() if methods is None else methods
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
    return Check(
        f"{text} at {passed} of {total} points ({data.sweep.figure_name})", passed, total, tuple(failures), note
    )


def _n_layouts(series: dict[str, Series], method: str, x: float) -> int:
    s = series.get(method)
    i = None if s is None else s.at(x)
    return 0 if i is None else int(s.n_layouts[i])


def _listing(means: dict[str, float], metric: str) -> str:
    return ", ".join(f"{method_label(m)} {_fmt(metric, v)}" for m, v in means.items())


def _points(data: SweepData) -> list[float]:
    return data.sweep.x_values()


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
        f"{method_label(method)} meets R_min (every UAV) on every layout at {int(ok.sum())} of {int(ok.size)} points "
        f"({data.sweep.figure_name}; on {100 * overall:.1f} % of layouts overall)"
    )
    return Check(text, int(ok.sum()), int(ok.size), failures)


@dataclass(frozen=True)
class Trend:
    """The trend of per-layout eta_t [dB] along a sweep.

    Attributes
    ----------
    first, last : float
        First and last swept value with at least two layouts.
    change_db, low_db, high_db : float
        End-to-end change of the mean eta_t [dB] and its Welch 95 % interval.
    rho, p_value : float
        Spearman rank correlation of (swept value, eta_t) over every layout, and its p-value.
    n_samples : int
        Layouts the correlation rests on.
    """

    first: float
    last: float
    change_db: float
    low_db: float
    high_db: float
    rho: float
    p_value: float
    n_samples: int

    @property
    def direction(self) -> str:
        """``up``, ``down``, ``flat within noise`` or ``mixed`` (see the module notes)."""
        change_up, change_down = self.low_db > 0, self.high_db < 0
        rank_sig = self.p_value < ALPHA
        if change_up and rank_sig and self.rho > 0:
            return UP
        if change_down and rank_sig and self.rho < 0:
            return DOWN
        if not (change_up or change_down or rank_sig):
            return FLAT
        return MIXED

    def finding(self, sweep: Sweep) -> str:
        """The trend in words with its numbers, e.g. ``rises by 16.60 dB from N = 2 to N = 20 (...)``."""
        verb = {UP: "rises", DOWN: "falls", FLAT: "stays flat within noise", MIXED: "changes"}[self.direction]
        by = {
            UP: f" by {abs(self.change_db):.2f} dB",
            DOWN: f" by {abs(self.change_db):.2f} dB",
            FLAT: f" ({self.change_db:+.2f} dB)",
            MIXED: f" by {self.change_db:+.2f} dB, without a consistent trend,",
        }[self.direction]
        p = "p < 0.001" if self.p_value < 1e-3 else f"p = {self.p_value:.3f}"
        return (
            f"{verb}{by} from {_x_name(sweep, self.first)} to {_x_name(sweep, self.last)} "
            f"(95 % CI {self.low_db:+.2f} to {self.high_db:+.2f} dB; Spearman ρ = {self.rho:+.2f}, {p}, "
            f"{self.n_samples} layouts)"
        )


def trend_statistic(x: np.ndarray, eta_db: np.ndarray) -> Trend | None:
    """The :class:`Trend` of samples ``eta_db`` [dB] at swept values ``x``; ``None`` with too few.

    The end points are the first and last value with at least two samples;
    the interval of the difference of their means is Welch's (unequal
    variances), the rank correlation Spearman's over all samples.
    """
    x, eta_db = np.asarray(x, dtype=float), np.asarray(eta_db, dtype=float)
    keep = np.isfinite(eta_db)
    x, eta_db = x[keep], eta_db[keep]
    values, counts = np.unique(x, return_counts=True)
    ends = values[counts >= 2]
    if ends.size < 2:
        return None
    a, b = eta_db[x == ends[0]], eta_db[x == ends[-1]]
    change = float(b.mean() - a.mean())
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se > 0:
        dof = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
        half = float(scipy_stats.t.ppf(0.5 + LEVEL / 2, dof)) * se
    else:
        half = 0.0
    if np.ptp(eta_db) > 0:
        rho, p_value = scipy_stats.spearmanr(x, eta_db)
        rho, p_value = float(rho), float(p_value)
    else:
        rho, p_value = 0.0, 1.0
    return Trend(float(ends[0]), float(ends[-1]), change, change - half, change + half, rho, p_value, int(x.size))


def _trend_samples(data: SweepData, method: str, basis: str) -> tuple[np.ndarray, np.ndarray]:
    table, col = data.table, data.sweep.x_column
    mine = table["method"] == method
    if basis == "common":
        mine &= common_feasible_mask(table, col, paper_methods())
    return table[col][mine].astype(float), table["eta_total_db"][mine].astype(float)


def trend_check(data: SweepData, method: str, falling: bool) -> Check:
    """Does ``method``'s eta_t fall (or rise) along the sweep? Judged by :func:`trend_statistic`.

    The check's text is the finding on all layouts; the note adds the
    commonly feasible layouts and, along N, the trend of eta_t / N.
    """
    name = method_label(method)
    claimed, opposite = (DOWN, UP) if falling else (UP, DOWN)
    everything = trend_statistic(*_trend_samples(data, method, "all"))
    if everything is None:
        return Check(f"{name}: too few layouts to judge a trend ({data.sweep.figure_name})", 0, 0)
    common = trend_statistic(*_trend_samples(data, method, "common"))
    text = f"{name}: mean η_t {everything.finding(data.sweep)} ({data.sweep.figure_name})"
    notes = []
    if common is None:
        notes.append("too few commonly feasible layouts for a trend")
    else:
        notes.append(f"on commonly feasible layouts it {common.finding(data.sweep)}")
    if data.sweep.x_column == "n_targets":
        # eta_t is a sum over the N UAVs, so it can grow with N while each UAV's share falls.
        x, eta = _trend_samples(data, method, "all")
        per_uav = trend_statistic(x, eta - 10.0 * np.log10(x))
        if per_uav is not None:
            notes.append(f"per UAV, η_t/N {per_uav.finding(data.sweep)}")
    agrees = everything.direction == claimed and (common is None or common.direction == claimed)
    outcome = HOLDS if agrees else FAILS if everything.direction == opposite else INCONCLUSIVE
    return Check(text, int(agrees), 1, (), "; ".join(notes), outcome)


def comparison_claims(sweeps: Sequence[SweepData]) -> list[Claim]:
    """The paper's three comparisons between its methods (the registry's ``paper`` ones), on each of ``sweeps``."""
    d, f, o = paper_methods()
    return [
        Claim(
            "DJRC has the highest η_t while meeting R_min",
            tuple(comparison_check(s, "DJRC has the highest mean η_t", "eta_db", _highest(d)) for s in sweeps)
            + tuple(rate_min_check(s, d) for s in sweeps),
        ),
        Claim(
            "FROC has the highest R_t and the lowest η_t",
            tuple(comparison_check(s, "FROC has the highest mean R_t", "rate_bps", _highest(f)) for s in sweeps)
            + tuple(comparison_check(s, "FROC has the lowest mean η_t", "eta_db", _lowest(f)) for s in sweeps),
        ),
        Claim(
            "ORFC sits between FROC and DJRC",
            tuple(comparison_check(s, "FROC < ORFC < DJRC in mean η_t", "eta_db", _between(o, f, d)) for s in sweeps)
            + tuple(
                comparison_check(s, "ORFC's mean R_t lies between the others'", "rate_bps", _inside(o)) for s in sweeps
            ),
        ),
    ]


def evaluate_claims(targets: SweepData, power: SweepData) -> list[Claim]:
    """The paper's five claims checked on the Fig. 4 (targets) and Fig. 5 (power) tables."""
    return [
        *comparison_claims((targets, power)),
        Claim(
            "η_t falls as N grows",
            tuple(trend_check(targets, m, falling=True) for m in _trend_methods(targets)),
        ),
        Claim("η_t rises with p_t", tuple(trend_check(power, m, falling=False) for m in _trend_methods(power))),
    ]


def point_verdicts(data: SweepData) -> dict[str, dict[float, str]]:
    """Verdict of each comparison claim at each point of ``data`` alone (the noise sweep's section)."""
    out: dict[str, dict[float, str]] = {}
    for x in _points(data):
        single = SweepData(replace(data.sweep, values=(x,)), data.table.where(data.table[data.sweep.x_column] == x))
        for claim in comparison_claims((single,)):
            out.setdefault(claim.statement, {})[x] = claim.verdict
    return out


def verdict_table(claims: Sequence[Claim]) -> str:
    """The claims as a Markdown table: claim, verdict, and the findings behind it (also README's table)."""
    lines = ["| claim | verdict | findings |", "|---|---|---|"]
    for claim in claims:
        findings = "; ".join(c.text.replace("|", "/") for c in claim.checks if c.verdict != UNTESTED)
        lines.append(f"| {claim.statement} | **{claim.verdict}** | {findings} |")
    return "\n".join(lines)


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
