"""``report.md``: the figures, the claim verdicts and the per-point numbers, all from the tables.

The report holds no wall-clock figure, so an interrupted and resumed run
writes the same report as an uninterrupted one (timings go to ``timing.md``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.params import Params
from ..solvers import method_label
from ..solvers.optimal import procedure_note
from .definitions import OPTIMAL, RunConfig
from .fairness import fairness_section
from .report import COMPARED, Claim, SweepData, point_verdicts, verdict_table
from .stats import mean_ci, summarise
from .table import Table

FIGURES = {
    "trajectories": "fig2_trajectories.png",
    "convergence": "fig3_convergence.png",
    "targets": "fig4_targets.png",
    "power": "fig5_power.png",
    "noise": "fig6_noise.png",
    "fairness": "fig4_fairness.png",
}
MAX_LISTED = 12


def render_report(
    config: RunConfig,
    targets: SweepData | None,
    power: SweepData | None,
    claims: Sequence[Claim],
    convergence: Sequence[dict[str, Any]] | None,
    convergence_info: dict[str, Any] | None,
    noise: SweepData | None = None,
) -> str:
    """The whole report as Markdown; the parts a run did not compute (``None``) are left out.

    Parameters
    ----------
    config : RunConfig
        The run's configuration.
    targets, power : SweepData or None
        Fig. 4 and Fig. 5 tables.
    claims : sequence of Claim
        From :func:`~.report.evaluate_claims` (empty without both sweeps).
    convergence : sequence of dict or None
        Rows of ``fig3.csv``.
    convergence_info : dict or None
        ``method``, ``status``, ``iterations``, ``feasible`` and ``message`` of the convergence run.
    noise : SweepData, optional
        The noise sweep (Fig. 6).
    """
    parts = [_header(config), _verdicts(claims), _conventions()]
    if convergence is not None and convergence_info is not None:
        parts.append(_convergence(convergence, convergence_info))
    if targets is not None:
        parts.append(_sweep_section(targets, "Fig. 4: number of targets", FIGURES["targets"]))
        parts.append(fairness_section(targets.table, "n_targets", "N", FIGURES["fairness"], Params().snr_min_db))
    if power is not None:
        parts.append(_sweep_section(power, "Fig. 5: power per UAV", FIGURES["power"]))
    if noise is not None:
        parts.append(_noise_section(noise))
    sweeps = [s for s in (targets, power, noise) if s is not None]
    if config.include_optimal and sweeps:
        parts.append(_gaps(sweeps))
    return "\n\n".join(p.rstrip() for p in parts) + "\n"


def _noise_section(data: SweepData) -> str:
    """Fig. 6 and, per noise level, whether each comparison claim of the paper holds there."""
    verdicts = point_verdicts(data)
    levels = data.sweep.x_values()
    lines = [
        "## Fig. 6: noise sensitivity",
        "",
        "The paper's δ0 = 0.5e-10 W/Hz (B^c δ0 = 2 mW) is about 100 dB above thermal noise. The same layouts "
        f"(N = {data.sweep.points[0][0]}, p_t = {data.sweep.points[0][1]:g} W) are solved at lower noise. Each "
        "comparison claim is judged at each level alone, as at one point of Figs. 4–5 (all layouts and commonly "
        "feasible ones). The trend claims need a sweep of N or p_t at each level and are judged at Table I's "
        "noise only (above).",
        "",
        "| claim | " + " | ".join(f"δ0 = {x:g} W/Hz" for x in levels) + " |",
        "|---|" + "---|" * len(levels),
    ]
    for statement, at in verdicts.items():
        lines.append(f"| {statement} | " + " | ".join(f"**{at.get(x, '–')}**" for x in levels) + " |")
    holds = {st: [x for x in levels if at.get(x) == "holds"] for st, at in verdicts.items()}
    lines.append("")
    for statement, xs in holds.items():
        where = ", ".join(f"{x:g}" for x in xs) + " W/Hz" if xs else "no noise level of the sweep"
        lines.append(f"- {statement}: holds at {where}.")
    lines += ["", _sweep_section(data, "Fig. 6 numbers", FIGURES["noise"], heading=False)]
    return "\n".join(lines)


def _header(config: RunConfig) -> str:
    methods = ", ".join(method_label(m) for m in config.methods)
    optimum = (
        f"the centralised optimum at every point with N ≤ {config.optimal_max_targets}"
        if config.include_optimal
        else "no centralised optimum (`--no-optimal`, or `--quick` without `--optimal`)"
    )
    return (
        "# Reproduction of the paper's evaluation (Figs. 2–5)\n\n"
        f"Every point averages **{config.seeds} random layouts** ({_layouts_text(config)}, "
        f"seeds 0–{config.seeds - 1}, "
        f"the same seeds at every point), solved by {methods} and {optimum}, all with default options and the "
        f"parameters of Table I. Fig. 4 sweeps N = M ∈ {{{', '.join(map(str, config.targets))}}} at "
        f"p_t = {config.default_power_w:g} W; Fig. 5 sweeps p_t ∈ {{{', '.join(f'{p:g}' for p in config.powers_w)}}} W "
        f"at N = {config.power_n_targets}. "
        f"{'This is a `--quick` run. ' if config.quick else ''}"
        "The numbers below are computed from `fig4.csv` and `fig5.csv` (one row per method, point and seed); "
        "`fig2.csv` and `fig3.csv` hold the convergence run. Run times are in `timing.md`."
    )


def _layouts_text(config: RunConfig) -> str:
    if config.layouts == "uniform":
        return "`Scenario.random(N, seed)`"
    return f"`layout_scenario('{config.layouts}', N, seed)`, {config.layouts} layouts (docs/reproduce.md)"


def _verdicts(claims: Sequence[Claim]) -> str:
    if not claims:
        return "## The paper's claims\n\nNot judged in this run (it needs both Fig. 4 and Fig. 5)."
    lines = ["## The paper's claims", "", verdict_table(claims)]
    for claim in claims:
        lines += ["", f"### {claim.statement}: {claim.verdict}", ""]
        for check in claim.checks:
            if check.outcome is not None:
                tally = check.note
            else:
                tally = f"{check.passed}/{check.total}" if check.total else "no data"
                tally += f"; {check.note}" if check.note else ""
            lines.append(f"- {check.text}: **{check.verdict}**" + (f" ({tally})" if tally else ""))
            lines += [f"  - {failure}" for failure in check.failures[:MAX_LISTED]]
            if len(check.failures) > MAX_LISTED:
                lines.append(f"  - … and {len(check.failures) - MAX_LISTED} more")
    return "\n".join(lines)


def _conventions() -> str:
    return (
        "## How the numbers are formed\n\n"
        "- η_t is averaged in dB (the mean of 10·log10 η_t, a geometric mean), R_t in bit/s; ± is the half-width "
        "of a Student-t 95 % confidence interval of the mean; feasible shares carry Wilson 95 % intervals.\n"
        "- Infeasible layouts: the figures' solid lines and the *all* columns average **every** layout, feasible "
        "or not (a method's answer is what it returns). The dashed lines and *feasible* columns average each "
        "method's feasible layouts only. The claims compare methods on both all layouts and the layouts on "
        "which DJRC, FROC and ORFC are all feasible (*commonly feasible*), and count a point only if the "
        "comparison holds on both. Each method's feasibility is shown separately, so a mean is never read "
        "without it.\n"
        "- *Feasible* is the final audit of every constraint (C1–C8 and the FBS margin), never a solver's own "
        "claim; *R_min met* means every UAV has r_m ≥ R_min."
    )


def _convergence(rows: Sequence[dict[str, Any]], info: dict[str, Any]) -> str:
    head = [
        "## Figs. 2–3: convergence on the 3-target demo",
        "",
        f"![3-D trajectories]({FIGURES['trajectories']})",
        "",
        f"![convergence]({FIGURES['convergence']})",
        "",
    ]
    if not rows:
        return "\n".join([*head, "No history was recorded."])
    first, last = rows[0], rows[-1]
    m = info.get("n_uavs", "?")
    text = (
        f"{method_label(info['method'])} ends **{info['status']}** "
        f"({'feasible' if info['feasible'] else 'infeasible'}) after {info['iterations']} iterations "
        f"(the paper reports about 40). η_t goes from {first['eta_total_db']:.2f} dB at the start to "
        f"{last['eta_total_db']:.2f} dB ({last['eta_total_db'] - first['eta_total_db']:+.2f} dB), R_t from "
        f"{first['rate_total_bps'] / 1e6:.3f} to {last['rate_total_bps'] / 1e6:.3f} Mbit/s, and the UAVs meeting "
        f"R_min from {first['n_satisfied']}/{m} to {last['n_satisfied']}/{m}: sensing is traded for the rate "
        "constraint, as the paper describes."
    )
    return "\n".join([*head, text])


def _cell(mean: float, half: float, scale: float = 1.0, digits: int = 2) -> str:
    if not math.isfinite(mean):
        return "–"
    if not math.isfinite(half):
        return f"{mean / scale:.{digits}f}"
    return f"{mean / scale:.{digits}f} ± {half / scale:.{digits}f}"


def _sweep_section(data: SweepData, title: str, figure: str, heading: bool = True) -> str:
    sweep, table = data.sweep, data.table
    x_head = {"n_targets": "N", "p_total_w": "p_t [W]"}.get(sweep.x_column, "δ0 [W/Hz]")
    lines = [
        f"## {title}" if heading else "",
        "",
        f"![{title}]({figure})",
        "",
        f"| {x_head} | method | layouts | feasible [%] | R_min met [%] | η_t all [dB] | η_t feasible [dB] "
        "| R_t all [Mbit/s] | R_t feasible [Mbit/s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    methods = table.methods()
    series = {
        m: (summarise(table, sweep.x_column, m, "all"), summarise(table, sweep.x_column, m, "feasible"))
        for m in methods
    }
    for x in np.unique(table[sweep.x_column]).astype(float):
        for m in methods:
            everything, feasible = series[m]
            i = everything.at(x)
            if i is None:
                continue
            lines.append(
                f"| {x:g} | {method_label(m)} | {everything.n_layouts[i]} | {100 * everything.feasible_share[i]:.0f} "
                f"| {100 * everything.rate_ok_share[i]:.0f} | {_cell(everything.eta_db[i], everything.eta_db_ci[i])} "
                f"| {_cell(feasible.eta_db[i], feasible.eta_db_ci[i])} "
                f"| {_cell(everything.rate_bps[i], everything.rate_bps_ci[i], 1e6, 3)} "
                f"| {_cell(feasible.rate_bps[i], feasible.rate_bps_ci[i], 1e6, 3)} |"
            )
    return "\n".join(lines)


def _gaps(sweeps: Sequence[SweepData]) -> str:
    lines = [
        "## Optimality gap",
        "",
        "Gap = 10·log10(objective_optimum / objective_method) [dB] on layouts where both the method and the "
        "optimum are feasible (a negative gap means the method beat the NLP's best start). Median and mean "
        "with 95 % interval.",
        "",
        procedure_note(),
        "",
        "| sweep | point | method | layouts | median gap [dB] | mean gap [dB] |",
        "|---|---|---|---|---|---|",
    ]
    for data in sweeps:
        table, col = data.table, data.sweep.x_column
        for x in np.unique(table[col][table["method"] == OPTIMAL]).astype(float):
            for m in [m for m in table.methods() if m != OPTIMAL]:
                gaps = _gap_values(table, col, x, m)
                if gaps.size:
                    name, median, mean = method_label(m), np.median(gaps), _cell(*mean_ci(gaps))
                    lines.append(f"| {data.sweep.figure_name} | {x:g} | {name} | {gaps.size} | {median:.2f} | {mean} |")
    return "\n".join(lines)


def _gap_values(table: Table, column: str, x: float, method: str) -> np.ndarray:
    sel = (table["method"] == method) & (table[column] == x)
    gaps = table["gap_db"][sel]
    return gaps[np.isfinite(gaps)]


__all__ = ["COMPARED", "FIGURES", "render_report"]
