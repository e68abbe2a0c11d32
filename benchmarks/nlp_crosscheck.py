"""IPOPT against SLSQP for the centralised optimum, side by side on the same layouts in one run.

For each seed, ``Scenario.random(targets, seed)`` is solved by DJRC, ORFC and
FROC once; then the optimum runs with ``nlp_solver=ipopt`` (the default) and
with ``nlp_solver=slsqp``, both warm-started from those answers, interleaved
so that both see the same machine load. Printed as markdown: per layout the
objective 10 log10(sum w eta) [dB] of each and the wall time of each [s]; then the
largest shortfall of IPOPT below SLSQP [dB], the median times and their ratio.
``--no-slsqp`` times IPOPT alone (for M = 50, 100, where SLSQP takes minutes),
and then also times the three seed methods, since the whole optimum includes them.

``--reproduction`` instead times the optimum on a sample of the full reproduction's layouts,
exactly as ``experiments/tasks.py`` runs it (default options, the four heuristics' answers as
ready warm starts, whose time does not count): Fig. 4's N = 2, 4, ..., 20 at Table I's power,
Fig. 5's N = 10 at 5, 25 and 50 W and the noise sweep's N = 10 at its lowest noise level, ``--seeds``
layouts each. Printed per point: mean and median wall time and CPU time
(``time.process_time``) per layout [s], and an estimate of the optimum's total CPU time over the
full run (100 layouts per point; Fig. 5's ten powers and the noise sweep's three extra levels
taken at the mean of the sampled ones).

Usage::

    .venv/bin/python benchmarks/nlp_crosscheck.py --targets 20 --seeds 10 [--no-slsqp] [--area-scale]
    .venv/bin/python benchmarks/nlp_crosscheck.py --reproduction --seeds 20
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from gap_study import density_params
from uavjrc import Scenario, solve
from uavjrc.core.channel import make_channel
from uavjrc.experiments.definitions import NOISE_LEVELS, PAPER_POWERS_W, PAPER_TARGETS
from uavjrc.solvers.optimal import Optimal, OptimalOptions, seed_method_names


def db(value: float) -> float:
    return 10.0 * math.log10(value) if value > 0 else -math.inf


def reproduction_sample(seeds: int) -> None:
    """Time the optimum as ``experiments/tasks.py`` runs it on a sample of the reproduction's layouts."""
    points = [(f"fig4 N={n}", n, {}) for n in PAPER_TARGETS]
    points += [(f"fig5 N=10 p={p:g} W", 10, {"p_total_w": p}) for p in (5.0, 25.0, 50.0)]
    points.append((f"noise N=10 d0={NOISE_LEVELS[-1]:g}", 10, {"noise_psd_w_per_hz": NOISE_LEVELS[-1]}))
    head = (
        "| point | mean wall s | median wall s | mean CPU s | median CPU s | max CPU s | starts polished | feasible |"
    )
    print(head + " beaten by a heuristic |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    cpu_mean = {}
    for label, n, changes in points:
        wall, cpu, polished, feasible, beaten = [], [], [], 0, 0
        for seed in range(seeds):
            sc = Scenario.random(n, seed).with_params(**changes) if changes else Scenario.random(n, seed)
            warm = {m: solve(sc, m) for m in seed_method_names()}
            t0, c0 = time.perf_counter(), time.process_time()
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # as solve() does
                res = Optimal(sc, OptimalOptions.parse({}), make_channel(None), warm_starts=warm).run()
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            polished.append(res.info["starts_polished"])
            feasible += bool(res.feasible)
            # the heuristics' answers are starts, audited as they are: none may beat the optimum
            best_heuristic = max((r.objective for r in warm.values() if r.feasible), default=-math.inf)
            beaten += best_heuristic > (res.objective if res.feasible else -math.inf)
        cpu_mean[label] = statistics.mean(cpu)
        print(
            f"| {label} | {statistics.mean(wall):.3f} | {statistics.median(wall):.3f} | {cpu_mean[label]:.3f} | "
            f"{statistics.median(cpu):.3f} | {max(cpu):.2f} | {statistics.mean(polished):.1f} | {feasible}/{seeds} | "
            f"{beaten} |",
            flush=True,
        )
    fig4 = sum(v for k, v in cpu_mean.items() if k.startswith("fig4"))
    fig5 = statistics.mean(v for k, v in cpu_mean.items() if k.startswith("fig5"))
    noise = cpu_mean[next(k for k in cpu_mean if k.startswith("noise"))]
    total = 100 * (fig4 + (len(PAPER_POWERS_W) - 1) * fig5 + (len(NOISE_LEVELS) - 1) * noise)
    print(f"\n- estimated optimum CPU time over the full reproduction (100 layouts per point): {total:.0f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--no-slsqp", action="store_true", help="time IPOPT only")
    parser.add_argument("--area-scale", action="store_true", help="grow the area so target density is N=10 per km^2")
    parser.add_argument("--reproduction", action="store_true", help="time a sample of the full reproduction's layouts")
    args = parser.parse_args()
    if args.reproduction:
        reproduction_sample(args.seeds)
        return
    solvers = ("ipopt",) if args.no_slsqp else ("ipopt", "slsqp")
    params = density_params(args.targets) if args.area_scale else None
    times: dict[str, list[float]] = {s: [] for s in solvers}
    cpu: dict[str, list[float]] = {s: [] for s in solvers}  # time.process_time: robust to a shared machine
    seed_times: list[float] = []
    shortfall, rows = [], []
    feasible = dict.fromkeys(solvers, 0)
    for seed in range(args.seeds):
        sc = Scenario.random(args.targets, seed, params)
        t0 = time.perf_counter()
        warm = {m: solve(sc, m) for m in seed_method_names()}
        seed_times.append(time.perf_counter() - t0)
        out = {}
        for nlp in solvers:
            t0, c0 = time.perf_counter(), time.process_time()
            res = Optimal(sc, OptimalOptions.parse({"nlp_solver": nlp}), make_channel(None), warm).run()
            times[nlp].append(time.perf_counter() - t0)
            cpu[nlp].append(time.process_time() - c0)
            out[nlp] = res
        obj = {k: db(r.objective) if r.feasible else None for k, r in out.items()}
        for k in solvers:
            feasible[k] += obj[k] is not None
        if "slsqp" in obj and obj["slsqp"] is not None:
            shortfall.append(obj["slsqp"] - (obj["ipopt"] if obj["ipopt"] is not None else -math.inf))
        cells = " | ".join(f"{'' if obj[k] is None else f'{obj[k]:.4f}'} | {times[k][-1]:.2f}" for k in solvers)
        rows.append(f"| {seed} | {cells} | {seed_times[-1]:.2f} |")
        print(rows[-1], flush=True)
    head = " | ".join(f"{k} Σwη dB | {k} s" for k in solvers)
    print(f"\n## Optimum, {args.seeds} layouts of {args.targets} targets\n\n| seed | {head} | seed methods s |")
    print("|---:|" + "---:|---:|" * len(solvers) + "---:|")
    print("\n".join(rows))
    print()
    for k in solvers:
        whole = [t + s for t, s in zip(times[k], seed_times, strict=True)]
        print(
            f"- {k}: median {statistics.median(times[k]):.2f} s per layout warm-started, "
            f"{statistics.median(whole):.2f} s with the seed methods; max {max(times[k]):.2f} s; "
            f"CPU median {statistics.median(cpu[k]):.2f} s, max {max(cpu[k]):.2f} s; "
            f"feasible {feasible[k]}/{args.seeds}"
        )
    if not args.no_slsqp:
        ratio = statistics.median(times["slsqp"]) / statistics.median(times["ipopt"])
        print(f"- median SLSQP / IPOPT time: {ratio:.1f}x")
        worst = max(shortfall, default=0.0)
        print(f"- largest IPOPT shortfall below SLSQP: {worst:.2e} dB over {len(shortfall)} layouts")


if __name__ == "__main__":
    main()
