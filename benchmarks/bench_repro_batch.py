"""Methods' solve time over the layouts of the full reproduction, one by one or one ``solve_batch`` per point.

The layouts are those of ``uavjrc reproduce --no-optimal`` (``make_config(...).tasks()``: Fig. 4,
Fig. 5 and the noise sweep, each (point, seed) once); only the method's solves are timed, in wall
and CPU time (CPU time is less disturbed by other load).

Usage::

    .venv/bin/python benchmarks/bench_repro_batch.py [--methods djrc+,froc,orfc] [--mode batch|loop] [--seeds 100]
"""

from __future__ import annotations

import argparse
import itertools
import time

from uavjrc import Scenario, solve, solve_batch
from uavjrc.experiments.definitions import make_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="djrc+", help="comma-separated, e.g. froc,orfc")
    ap.add_argument("--mode", choices=("batch", "loop"), default="batch")
    ap.add_argument("--seeds", type=int, default=100)
    args = ap.parse_args()
    tasks = make_config(seeds=args.seeds, include_optimal=False).tasks()
    point = lambda t: (t.n_targets, t.p_total_w, t.noise_psd_w_per_hz or 0.0)  # noqa: E731
    groups = [list(g) for _, g in itertools.groupby(sorted(tasks, key=point), key=point)]
    for method in args.methods.split(","):
        solve(Scenario.random(3, 0), method)  # imports and first calls out of the timing
        wall = cpu = 0.0
        for group in groups:
            layouts = [Scenario.random(t.n_targets, t.seed).with_params(**t.scenario_params) for t in group]
            w, c = time.perf_counter(), time.process_time()
            if args.mode == "batch":
                solve_batch(layouts, method)
            else:
                [solve(s, method) for s in layouts]
            wall, cpu = wall + time.perf_counter() - w, cpu + time.process_time() - c
        print(f"{method} {args.mode}: {wall:.1f} s wall, {cpu:.1f} s CPU, {len(tasks)} layouts in {len(groups)} points")


if __name__ == "__main__":
    main()
