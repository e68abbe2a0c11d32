"""Run several methods on one scenario and tabulate them against the centralised optimum.

``compare(scenario, ["djrc", "froc", "orfc", "optimal"], {"gamma_fixed": 0.4})``
runs each method with the options its ``Options`` model knows, the
reference methods (those registered with ``reference = True``: the optimum)
last -- the optimum warm-started from the other answers, so it is never
worse than any of them that is feasible -- and returns a :class:`CompareTable`.
Without ``methods`` every registered method runs.

The optimality gap of a method is ``10 log10(objective_optimal / objective_method)``
[dB]; it is left blank when the optimum found no feasible deployment, and for
a method whose own answer is infeasible (an infeasible answer can score
above the optimum, so its "gap" would mislead).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.channel import ChannelModel, make_channel
from ..core.errors import InputError
from ..core.resources import check_fits
from ..core.util import atomic_write_text
from ..scenario.result import SolveResult
from ..scenario.scenario import Scenario
from ..solvers import compared_methods, reference_methods, solver_class
from ..solvers.optimal import Optimal

CSV_FIELDS = (
    "method",
    "eta_total_db",
    "rate_total_mbps",
    "feasible",
    "status",
    "iterations",
    "elapsed_s",
    "gap_db",
    "objective",
)


@dataclass(frozen=True)
class CompareRow:
    """One method's figures: eta_t [dB], R_t [Mbit/s], verdict, run length [s], gap [dB] (``None`` = blank)."""

    method: str
    eta_total_db: float
    rate_total_mbps: float
    feasible: bool
    status: str
    iterations: int
    elapsed_s: float
    gap_db: float | None
    objective: float

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in CSV_FIELDS}


@dataclass
class CompareTable:
    """The comparison of methods on one scenario, one :class:`CompareRow` per method in the order asked.

    ``results`` keeps every method's full :class:`~uavjrc.scenario.result.SolveResult`.
    """

    scenario: str
    rows: list[CompareRow]
    results: dict[str, SolveResult] = field(default_factory=dict)

    def row(self, method: str) -> CompareRow:
        """The row of ``method`` (raises ``KeyError`` if it was not run)."""
        for r in self.rows:
            if r.method == method:
                return r
        raise KeyError(method)

    def to_text(self) -> str:
        """A fixed-width table for the terminal."""
        header = (
            f"{'method':<8} {'η_t dB':>9} {'R_t Mbit/s':>11} {'feasible':>8} {'status':>10} "
            f"{'iterations':>10} {'time s':>8} {'gap to optimum dB':>17}"
        )
        lines = [f"scenario {self.scenario}", header]
        for r in self.rows:
            gap = "" if r.gap_db is None else f"{r.gap_db:.3f}"
            lines.append(
                f"{r.method:<8} {r.eta_total_db:>9.3f} {r.rate_total_mbps:>11.4f} {r.feasible!s:>8} {r.status:>10} "
                f"{r.iterations:>10d} {r.elapsed_s:>8.3f} {gap:>17}"
            )
        return "\n".join(lines)

    def to_csv(self, path: str | Path | None = None) -> str:
        """The table as CSV (blank gap where undefined); with ``path``, written atomically."""
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(CSV_FIELDS), lineterminator="\n")
        writer.writeheader()
        for r in self.rows:
            row = r.as_dict()
            row["gap_db"] = "" if r.gap_db is None else repr(r.gap_db)
            writer.writerow(row)
        if path is not None:
            atomic_write_text(Path(path), buf.getvalue())
        return buf.getvalue()


def route_options(methods: Sequence[str], options: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Give each method the options its ``Options`` model has; reject options no chosen method knows.

    ``name=value`` goes to every chosen method that has an option ``name``;
    ``method.name=value`` goes to that method only (e.g. ``froc.max_iter``).

    Raises
    ------
    InputError
        Naming ``--set`` and the option, for an option none of ``methods``
        knows, or for a value a method's options reject.
    """
    fields = {m: set(solver_class(m).Options.model_fields) for m in methods}
    routed: dict[str, dict[str, Any]] = {m: {} for m in methods}
    for name, value in options.items():
        method, dot, option = name.rpartition(".")
        if dot:
            if method not in fields or option not in fields[method]:
                raise InputError(f"{method!r} is not a chosen method with option {option!r}", "--set", name)
            routed[method][option] = value
            continue
        takers = [m for m in methods if name in fields[m]]
        if not takers:
            known = ", ".join(sorted(set().union(*fields.values())))
            raise InputError(
                f"no chosen method ({', '.join(methods)}) has this option; options they know: {known}", "--set", name
            )
        for m in takers:
            routed[m].setdefault(name, value)
    for m, opts in routed.items():
        solver_class(m).Options.parse(opts, "--set")  # fail on a bad value before any work
    return routed


def compare(
    scenario: Scenario,
    methods: Sequence[str] | None = None,
    options: Mapping[str, Any] | None = None,
    *,
    channel: str | ChannelModel | None = None,
) -> CompareTable:
    """Run ``methods`` on ``scenario`` and tabulate them, with the gap to the optimum if it is among them.

    Parameters
    ----------
    scenario : Scenario
    methods : sequence of str, optional
        Registered method names, e.g. ``["djrc", "froc", "orfc", "optimal"]``;
        repeats are run once. Default: every registered method.
    options : mapping, optional
        Solver options; each goes to every chosen method whose ``Options``
        model has it.
    channel : str, mapping or ChannelModel, optional
        UAV-FBS channel model; the scenario's by default.

    Returns
    -------
    CompareTable

    Raises
    ------
    InputError
        For an unknown method, or an option no chosen method knows.
    """
    names = list(dict.fromkeys(compared_methods() + reference_methods() if methods is None else methods))
    if not names:
        raise InputError("name at least one method", "--methods")
    for m in names:
        solver_class(m)  # unknown names fail here, before any work
    routed = route_options(names, dict(options or {}))
    model = scenario.channel if channel is None else make_channel(channel)
    parsed = {m: solver_class(m).Options.parse(routed[m], "--set") for m in names}
    for m in names:  # every method's memory estimate before any of them runs
        check_fits(solver_class(m), scenario, parsed[m])
    references = [n for n in names if solver_class(n).reference]
    results: dict[str, SolveResult] = {}
    for m in [n for n in names if n not in references] + references:
        cls, opts = solver_class(m), parsed[m]
        if issubclass(cls, Optimal):  # the optimum reuses the answers already computed as starts
            warm = {s: results[s] for s in opts.seed_methods if s in results}
            results[m] = cls(scenario, opts, model, warm_starts=warm).run()
        else:
            results[m] = cls(scenario, opts, model).run()
    best = results.get(references[0]) if references else None
    reference = best.objective if best is not None and best.feasible else None
    rows = [_row(results[m], reference) for m in names]
    return CompareTable(scenario.name, rows, results)


def _row(result: SolveResult, reference: float | None) -> CompareRow:
    gap = None
    if reference is not None and result.feasible and result.objective > 0:
        gap = 10.0 * math.log10(reference / result.objective)
    return CompareRow(
        method=result.method,
        eta_total_db=result.eta_total_db,
        rate_total_mbps=result.rate_total_bps / 1e6,
        feasible=result.feasible,
        status=result.status,
        iterations=result.iterations,
        elapsed_s=result.elapsed_s,
        gap_db=gap,
        objective=result.objective,
    )


__all__ = ["CompareRow", "CompareTable", "compare", "route_options"]
