"""Warm start across a changed target set: 20 targets solved, one more found, 21 solved warm and cold.

For each seed: feasibility of both, the warm answer's eta_t minus the cold one's [dB],
how many of the 20 earlier stations stay put, and the times. Also the adapted
start alone (no cold fallback), to show what the fallback adds.

    .venv/bin/python benchmarks/bench_warm_start.py [--seeds 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from uavjrc import Scenario, solve
from uavjrc.solvers import solver_class
from uavjrc.solvers.warm import adapt_warm_start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    gaps, alone_gaps, kept, worse_feasible = [], [], [], 0
    for seed in range(args.seeds):
        big = Scenario.random(21, seed)
        names = tuple(f"t{k}" for k in range(21))
        s20 = Scenario(big.targets[:20], params=big.params, target_names=names[:20])
        s21 = Scenario(big.targets, params=big.params, target_names=names)
        r20 = solve(s20, "djrc+")
        t0 = time.perf_counter()
        cold = solve(s21, "djrc+")
        t1 = time.perf_counter()
        warm = solve(s21, "djrc+", warm_start=r20)
        t2 = time.perf_counter()
        cls = solver_class("djrc+")
        alone = cls(s21, cls.Options.parse({}), s21.channel, warm_start=adapt_warm_start(s21, r20)).run()
        if cold.feasible and not warm.feasible:
            worse_feasible += 1
        gap = warm.evaluation.eta_total_db - cold.evaluation.eta_total_db if warm.feasible and cold.feasible else None
        alone_gap = (
            alone.evaluation.eta_total_db - cold.evaluation.eta_total_db if alone.feasible and cold.feasible else None
        )
        stay = int(np.sum(np.linalg.norm(warm.uavs[:20] - r20.uavs, axis=1) <= 1e-6))
        kept.append(stay)
        if gap is not None:
            gaps.append(gap)
        if alone_gap is not None:
            alone_gaps.append(alone_gap)
        print(
            f"seed {seed:2d}: cold {'feasible' if cold.feasible else 'infeasible':10s} "
            f"warm {'feasible' if warm.feasible else 'infeasible':10s} "
            f"warm - cold {'' if gap is None else f'{gap:+.3f} dB':>11s} "
            f"(start alone {'' if alone_gap is None else f'{alone_gap:+.3f} dB'}), "
            f"{stay}/20 stations kept, cold {t1 - t0:.2f} s, warm {t2 - t1:.2f} s {warm.info.get('warm_start', '')}",
            flush=True,
        )
    print(
        f"feasible where cold is: {args.seeds - worse_feasible}/{args.seeds} ; worst warm - cold {min(gaps):+.3f} dB ; "
        f"start alone: worst {min(alone_gaps):+.3f} dB, {sum(g < -0.3 for g in alone_gaps)} beyond -0.3 dB ; "
        f"mean stations kept {np.mean(kept):.1f}/20"
    )


if __name__ == "__main__":
    main()
