"""Optimality gap of DJRC, FROC and ORFC to the centralised optimum on seeded random layouts.

For each seed, ``Scenario.random(targets, seed)`` is solved by every method
through :func:`uavjrc.experiments.compare.compare` (the optimum warm-started
from the other answers). Printed as markdown: one row per layout, then a
summary -- feasible counts, the mean, smallest and largest gap
``10 log10(objective_optimal / objective_method)`` [dB] over the layouts
where both the method and the optimum are feasible, the mean eta_t [dB] and
R_t [Mbit/s] over all layouts (feasible or not), and mean run times.
With ``--check-starts K`` the optimum is solved again with K extra random
starts, to show how much more multi-starting would find.

Usage::

    .venv/bin/python benchmarks/gap_study.py [--targets 6] [--seeds 20] [--check-starts 0] [--fixed-area]

Beyond N = 10 the area grows (a square of side sqrt(N / 10) km) so that the
target density stays the paper's N = 10 per km^2, unless ``--fixed-area``.
"""

from __future__ import annotations

import os

# SLSQP's small dense solves are slower on several BLAS threads; the solver limits them itself when
# threadpoolctl is installed, this covers the case where it is not.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import statistics
import time

from uavjrc import Params, Scenario, solve
from uavjrc.experiments.compare import compare

BASELINES = ("djrc", "froc", "orfc")
#: The paper's density: N = 10 targets in the 1 km x 1 km area.
PAPER_DENSITY_PER_M2 = 10 / 1e6


def density_params(n_targets: int) -> Params:
    """Table I parameters with a square area grown so that ``n_targets`` have the paper's density.

    The side is sqrt(N / density) [m], never below the paper's 1 km.
    """
    base = Params()
    side = max(math.sqrt(n_targets / PAPER_DENSITY_PER_M2), base.x_max_m - base.x_min_m)
    return Params(**{**base.model_dump(), "x_max_m": base.x_min_m + side, "y_max_m": base.y_min_m + side})


def db(value: float) -> float:
    return 10.0 * math.log10(value)


def fmt(value: float | None, digits: int = 3) -> str:
    return "" if value is None else f"{value:.{digits}f}"


def study(n_targets: int, seeds: int, check_starts: int, params: Params | None = None) -> tuple[list[dict], list[str]]:
    """Run every layout; returns per-layout records and the markdown lines of the per-layout table."""
    records, lines = [], []
    gap_columns = " | ".join(f"{m} gap dB" for m in BASELINES)
    lines.append(f"| seed | optimum Σwη dB | optimum η_t dB | {gap_columns} | optimum s |")
    lines.append("|---:|---:|---:|" + "---:|" * len(BASELINES) + "---:|")
    for seed in range(seeds):
        sc = Scenario.random(n_targets, seed, params)
        t0 = time.perf_counter()
        table = compare(sc, [*BASELINES, "optimal"], {})
        total = time.perf_counter() - t0
        opt = table.results["optimal"]
        rec = {"seed": seed, "table": table, "total_s": total, "extra_db": None}
        if check_starts:
            more = solve(sc, "optimal", starts=check_starts, seed=1000 + seed)
            if more.feasible and opt.feasible:
                rec["extra_db"] = db(more.objective / opt.objective)
        records.append(rec)
        gaps = " | ".join(fmt(table.row(m).gap_db) for m in BASELINES)
        obj = fmt(db(opt.objective)) + ("" if opt.feasible else " (infeasible)")
        lines.append(f"| {seed} | {obj} | {fmt(opt.eta_total_db)} | {gaps} | {opt.elapsed_s:.2f} |")
    return records, lines


def summary(records: list[dict], check_starts: int) -> list[str]:
    """Markdown summary: feasible counts, gaps, times, and the yardstick check."""
    n = len(records)
    lines = [
        "| method | feasible | mean gap dB | min gap dB | max gap dB | layouts in gap | mean η_t dB | mean R_t Mbit/s"
        " | mean time s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    beaten = 0
    for m in (*BASELINES, "optimal"):
        rows = [r["table"].row(m) for r in records]
        gaps = [row.gap_db for row in rows if row.gap_db is not None]
        beaten += sum(g < -1e-9 for g in gaps)
        feasible = sum(row.feasible for row in rows)
        mean = statistics.fmean(gaps) if gaps else None
        times = statistics.fmean(row.elapsed_s for row in rows)
        eta = statistics.fmean(row.eta_total_db for row in rows)
        rate = statistics.fmean(row.rate_total_mbps for row in rows)
        lines.append(
            f"| {m} | {feasible}/{n} | {fmt(mean)} | {fmt(min(gaps, default=None))} | "
            f"{fmt(max(gaps, default=None))} | {len(gaps)} | {eta:.2f} | {rate:.3f} | {times:.3f} |"
        )
    opt_times = [r["table"].row("optimal").elapsed_s for r in records]
    lines += [
        "",
        f"- layouts where a feasible method beat the optimum: {beaten}",
        f"- optimum time per layout (warm-started, excluding the baselines): mean {statistics.fmean(opt_times):.2f} s, "
        f"max {max(opt_times):.2f} s",
        f"- all four methods per layout: mean {statistics.fmean(r['total_s'] for r in records):.2f} s",
    ]
    if check_starts:
        extra = [r["extra_db"] for r in records if r["extra_db"] is not None]
        lines.append(
            f"- {check_starts} extra random starts improved the optimum by at most {max(extra, default=0.0):.2e} dB"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=6, help="targets (= UAVs) per layout")
    parser.add_argument("--seeds", type=int, default=20, help="layouts: seeds 0 .. seeds-1")
    parser.add_argument("--check-starts", type=int, default=0, help="re-solve the optimum with this many random starts")
    parser.add_argument(
        "--fixed-area", action="store_true", help="keep the 1 km^2 area beyond N = 10 (default: grow it, same density)"
    )
    args = parser.parse_args()
    params = None if args.fixed_area else density_params(args.targets)
    records, lines = study(args.targets, args.seeds, args.check_starts, params)
    side = (params or Params()).x_max_m
    print(
        f"## Gap to the optimum: {args.seeds} layouts of {args.targets} targets "
        f"(Scenario.random, seeds 0.., area {side:.0f} m x {side:.0f} m)\n"
    )
    print("\n".join(lines))
    print()
    print("\n".join(summary(records, args.check_starts)))


if __name__ == "__main__":
    main()
