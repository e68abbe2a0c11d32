"""IPOPT against SLSQP for the centralised optimum, side by side on the same layouts in one run.

For each seed, ``Scenario.random(targets, seed)`` is solved by DJRC, ORFC and
FROC once; then the optimum runs with ``nlp_solver=ipopt`` (the default) and
with ``nlp_solver=slsqp``, both warm-started from those answers, interleaved
so that both see the same machine load. Printed as markdown: per layout the
objective 10 log10(sum w eta) [dB] of each and the time of each [s]; then the
largest shortfall of IPOPT below SLSQP [dB], the median times and their ratio.
``--no-slsqp`` times IPOPT alone (for M = 50, 100, where SLSQP takes minutes),
and then also times the three seed methods, since the whole optimum includes them.

Usage::

    .venv/bin/python benchmarks/nlp_crosscheck.py --targets 20 --seeds 10 [--no-slsqp] [--area-scale]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from gap_study import density_params
from uavjrc import Scenario, solve
from uavjrc.channel import make_channel
from uavjrc.solvers.optimal import Optimal, OptimalOptions, seed_method_names


def db(value: float) -> float:
    return 10.0 * math.log10(value) if value > 0 else -math.inf


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--no-slsqp", action="store_true", help="time IPOPT only")
    parser.add_argument("--area-scale", action="store_true", help="grow the area so target density is N=10 per km^2")
    args = parser.parse_args()
    solvers = ("ipopt",) if args.no_slsqp else ("ipopt", "slsqp")
    params = density_params(args.targets) if args.area_scale else None
    times: dict[str, list[float]] = {s: [] for s in solvers}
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
            t0 = time.perf_counter()
            res = Optimal(sc, OptimalOptions.parse({"nlp_solver": nlp}), make_channel(None), warm).run()
            times[nlp].append(time.perf_counter() - t0)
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
            f"feasible {feasible[k]}/{args.seeds}"
        )
    if not args.no_slsqp:
        ratio = statistics.median(times["slsqp"]) / statistics.median(times["ipopt"])
        print(f"- median SLSQP / IPOPT time: {ratio:.1f}x")
        worst = max(shortfall, default=0.0)
        print(f"- largest IPOPT shortfall below SLSQP: {worst:.2e} dB over {len(shortfall)} layouts")


if __name__ == "__main__":
    main()
