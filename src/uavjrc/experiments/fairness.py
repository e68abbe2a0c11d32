"""The fairness view: the least-served victim beside eta_t, from the sweep tables (column ``min_snr_db``).

eta_t and the objective sum the victims' radar SNRs, so a deployment may
raise them by serving one victim very well and leaving another at the edge
of its radar range (eta_m = eta_min, constraint C1 binding). The column
``min_snr_db`` = 10 log10(min_m eta_m) of every row shows it. Here:

* :func:`fairness_rows` -- per point and method, the means (all layouts) of
  eta_t [dB] and of the least per-victim SNR [dB], and how many layouts end
  with a victim *at the edge*: feasible, least SNR within :data:`EDGE_DB`
  of eta_min.
* :func:`sacrifices` -- the layouts on which the optimum leaves a victim at
  the edge while a compared method's feasible answer serves that layout's
  least victim at least :data:`SACRIFICE_DB` better: where the sum
  optimum sacrifices a victim.
* :func:`fairness_figure` -- the means along a sweep, and per layout the
  optimum against a compared method (difference of eta_t against
  difference of the least SNR).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from ..solvers import method_label, method_style
from .definitions import OPTIMAL
from .stats import mean_ci
from .table import Table

#: A feasible victim whose radar SNR is within this of eta_min [dB] sits at the edge of its radar range.
EDGE_DB = 1.0
#: The optimum *sacrifices* a victim where another feasible answer serves the least victim this much better [dB].
SACRIFICE_DB = 3.0
#: The method the optimum is set against in the figure's second panel, if it ran (the distributed extension).
FAIR_REFERENCE = "djrc+"


@dataclass(frozen=True)
class FairnessRow:
    """One method at one point: means over all layouts and the count of layouts with a victim at the edge."""

    x: float
    method: str
    layouts: int
    eta_db: tuple[float, float]
    min_snr_db: tuple[float, float]
    at_edge: int


def _finite_mean(values: NDArray[np.float64]) -> tuple[float, float]:
    """Mean and 95 % half-width of the finite values (a UAV at gamma = 1 has -inf dB; it is left out)."""
    return mean_ci(values[np.isfinite(values)])


def fairness_rows(table: Table, x_column: str, snr_min_db: float) -> list[FairnessRow]:
    """Per point (in order) and method (in table order): mean eta_t, mean least SNR, layouts at the edge."""
    out = []
    for x in np.unique(table[x_column]).astype(float):
        for method in table.methods():
            sel = (table["method"] == method) & (table[x_column] == x)
            if not sel.any():
                continue
            least = table["min_snr_db"][sel]
            edge = table["feasible"][sel] & (least <= snr_min_db + EDGE_DB)
            out.append(
                FairnessRow(
                    x,
                    method,
                    int(sel.sum()),
                    _finite_mean(table["eta_total_db"][sel]),
                    _finite_mean(least),
                    int(edge.sum()),
                )
            )
    return out


@dataclass(frozen=True)
class Sacrifice:
    """A layout where the sum optimum leaves a victim at the edge and another method serves it better."""

    x: float
    seed: int
    method: str
    optimum_min_db: float
    method_min_db: float
    optimum_eta_db: float
    method_eta_db: float


def _by_layout(table: Table, x_column: str, method: str) -> dict[tuple[float, int], int]:
    rows = np.flatnonzero(table["method"] == method)
    return {(float(table[x_column][i]), int(table["seed"][i])): int(i) for i in rows}


def sacrifices(table: Table, x_column: str, snr_min_db: float) -> list[Sacrifice]:
    """Layouts where the optimum's least victim is at the edge and a feasible method serves it
    :data:`SACRIFICE_DB` better (the method with the best least SNR is named), by point and seed."""
    optimum = _by_layout(table, x_column, OPTIMAL)
    others = {m: _by_layout(table, x_column, m) for m in table.methods() if m != OPTIMAL}
    least, eta, feasible = table["min_snr_db"], table["eta_total_db"], table["feasible"]
    found = []
    for (x, seed), i in sorted(optimum.items()):
        if not (feasible[i] and least[i] <= snr_min_db + EDGE_DB):
            continue
        rivals = [(least[j], m, j) for m, rows in others.items() if (j := rows.get((x, seed))) is not None]
        rivals = [r for r in rivals if feasible[r[2]] and np.isfinite(r[0])]
        if not rivals:
            continue
        best, method, j = max(rivals)
        if best >= least[i] + SACRIFICE_DB:
            found.append(Sacrifice(x, seed, method, float(least[i]), float(best), float(eta[i]), float(eta[j])))
    return found


def _cell(mean_half: tuple[float, float]) -> str:
    mean, half = mean_half
    if not np.isfinite(mean):
        return "–"
    return f"{mean:.2f}" if not np.isfinite(half) else f"{mean:.2f} ± {half:.2f}"


def fairness_section(table: Table, x_column: str, x_head: str, figure: str, snr_min_db: float) -> str:
    """The report's fairness section for one sweep (Markdown)."""
    lines = [
        "## Fairness: the least-served victim",
        "",
        f"![fairness]({figure})",
        "",
        "η_t sums the victims' radar SNRs, so an answer can raise it by serving one victim very well and leaving "
        f"another at the edge of its radar range (η_m = η_min = {snr_min_db:g} dB, C1 binding). The column "
        "`min_snr_db` of the CSVs is the least per-victim radar SNR 10·log10(min_m η_m) of every answer. Below: "
        f"means over all layouts (± 95 % interval), and the layouts that end feasible with a victim within "
        f"{EDGE_DB:g} dB of η_min (*at the edge*).",
        "",
        f"| {x_head} | method | layouts | η_t [dB] | least victim SNR [dB] | feasible with a victim at the edge |",
        "|---|---|---|---|---|---|",
    ]
    for r in fairness_rows(table, x_column, snr_min_db):
        lines.append(
            f"| {r.x:g} | {method_label(r.method)} | {r.layouts} | {_cell(r.eta_db)} | {_cell(r.min_snr_db)} "
            f"| {r.at_edge} |"
        )
    if OPTIMAL in table.methods():
        lines += ["", *_sacrifice_lines(table, x_column, x_head, snr_min_db)]
    return "\n".join(lines)


def _sacrifice_lines(table: Table, x_column: str, x_head: str, snr_min_db: float) -> list[str]:
    found = sacrifices(table, x_column, snr_min_db)
    if not found:
        return [
            "**Where the sum optimum sacrifices a victim:** nowhere in this run (no layout where the optimum "
            f"leaves a victim at the edge and a feasible method serves the least victim {SACRIFICE_DB:g} dB better)."
        ]
    lines = [
        f"**Where the sum optimum sacrifices a victim:** on {len(found)} layouts the optimum leaves a victim within "
        f"{EDGE_DB:g} dB of η_min while another method's feasible answer serves the least victim at least "
        f"{SACRIFICE_DB:g} dB better; the optimum's η_t is higher there (it maximises the sum). Per point:",
        "",
        f"| {x_head} | layouts | optimum: least victim [dB] (median) | better method: least victim [dB] (median) "
        "| η_t the optimum gains [dB] (median, range) |",
        "|---|---|---|---|---|",
    ]
    for x in sorted({s.x for s in found}):
        at = [s for s in found if s.x == x]
        gain = np.array([s.optimum_eta_db - s.method_eta_db for s in at])
        lines.append(
            f"| {x:g} | {len(at)} | {np.median([s.optimum_min_db for s in at]):.2f} "
            f"| {np.median([s.method_min_db for s in at]):.2f} | {np.median(gain):.2f} "
            f"({gain.min():.2f} to {gain.max():.2f}) |"
        )
    return lines


def fairness_figure(table: Table, x_column: str, x_label: str, methods: Sequence[str], title: str = "") -> Figure:
    """(a) Mean least per-victim radar SNR [dB] along the sweep (all layouts, 95 % band; dashed: feasible
    layouts); (b) per layout where the optimum and :data:`FAIR_REFERENCE` are feasible, the optimum's
    advantage in eta_t against its advantage in the least SNR (points left of 0 sacrifice a victim)."""
    fig = Figure(figsize=(11.0, 4.4), layout="constrained")
    ax_min, ax_pair = fig.subplots(1, 2)
    for i, method in enumerate(methods):
        style = method_style(method, i)
        for feasible_only in (False, True):
            xs, means, halves = [], [], []
            for x in np.unique(table[x_column]).astype(float):
                sel = (table["method"] == method) & (table[x_column] == x)
                if feasible_only:
                    sel &= table["feasible"]
                mean, half = _finite_mean(table["min_snr_db"][sel])
                if np.isfinite(mean):
                    xs.append(x), means.append(mean), halves.append(half)
            xs_a, mean_a, half_a = np.array(xs), np.array(means), np.array(halves)
            if feasible_only:
                ax_min.plot(xs_a, mean_a, color=style["color"], linestyle=(0, (4, 2)), linewidth=1.0)
                continue
            ax_min.plot(xs_a, mean_a, color=style["color"], marker=style["marker"], label=style["label"], ms=5)
            ok = np.isfinite(half_a)
            ax_min.fill_between(
                xs_a[ok], (mean_a - half_a)[ok], (mean_a + half_a)[ok], color=style["color"], alpha=0.18, lw=0
            )
    grid = np.unique(table[x_column]).astype(float)
    ax_min.set_xticks(grid)
    ax_min.set_xlabel(x_label)
    ax_min.set_ylabel("mean least per-victim radar SNR [dB]")
    ax_min.set_title("(a) the least-served victim (dashed: feasible layouts)", loc="left", fontsize="medium")
    ax_min.grid(True, alpha=0.3)
    ax_min.legend(fontsize="small", loc="best")
    _pair_panel(ax_pair, table, x_column, x_label, methods)
    if title:
        fig.suptitle(title)
    return fig


def _pair_panel(ax: object, table: Table, x_column: str, x_label: str, methods: Sequence[str]) -> None:
    other = FAIR_REFERENCE if FAIR_REFERENCE in methods else next((m for m in methods if m != OPTIMAL), None)
    optimum = _by_layout(table, x_column, OPTIMAL)
    mine = _by_layout(table, x_column, other) if other else {}
    pairs = [(i, mine[k]) for k, i in optimum.items() if k in mine]
    feasible, least, eta = table["feasible"], table["min_snr_db"], table["eta_total_db"]
    pairs = [(i, j) for i, j in pairs if feasible[i] and feasible[j] and np.isfinite(least[i] + least[j])]
    if not pairs:
        text = "no layout where the optimum and\na compared method are both feasible" if optimum else (
            "the optimum did not run\n(--no-optimal, or --quick without --optimal)")  # fmt: skip
        ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    i, j = (np.array(v) for v in zip(*pairs, strict=True))
    dots = ax.scatter(least[i] - least[j], eta[i] - eta[j], c=table[x_column][i], cmap="viridis", s=14, alpha=0.8)
    ax.axvline(0.0, color="0.5", lw=0.8)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel(f"least victim SNR: optimum − {method_label(other)} [dB]")
    ax.set_ylabel(f"$\\eta_t$: optimum − {method_label(other)} [dB]")
    ax.set_title("(b) per layout: left of 0, the optimum serves its weakest victim worse", loc="left",
                 fontsize="medium")  # fmt: skip
    ax.grid(True, alpha=0.3)
    bar = ax.figure.colorbar(dots, ax=ax, label=x_label)
    bar.set_ticks(np.unique(table[x_column][i]).astype(float))


__all__ = ["FairnessRow", "Sacrifice", "fairness_figure", "fairness_rows", "fairness_section", "sacrifices"]
