"""FROC and ORFC solve time, one layout at a time (``solve``) and a point at a time (``solve_batch``).

``sizes`` mode: 100 random layouts of each size N, CPU time per layout of a
``solve`` loop and of one ``solve_batch`` (best of ``--repeat``).
``--full`` mode: every FROC and ORFC solve of ``uavjrc reproduce --no-optimal``
(2,200 layouts in 22 points, 100 layouts per point), total CPU time, either
solved one by one (``--full loop``, what the engine does) or one
``solve_batch`` per point (``--full batch``).

CPU time (``time.process_time``) because the machine is shared; run it with
another checkout's interpreter for a side-by-side comparison (methods without
``run_batch`` there are timed as a loop only).

Usage::

    .venv/bin/python benchmarks/bench_paths.py [--sizes 2 10 20] [--layouts 100] [--repeat 3]
    .venv/bin/python benchmarks/bench_paths.py --full loop|batch
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

from uavjrc import Scenario, solve
from uavjrc.experiments.definitions import RunConfig
from uavjrc.solvers import solver_class

METHODS = ("froc", "orfc")


def _batch(scenarios: list[Scenario], method: str) -> None:
    from uavjrc import solve_batch  # absent from checkouts before it

    solve_batch(scenarios, method)


def per_size(sizes: list[int], layouts: int, repeat: int) -> None:
    """Print the CPU time per layout [ms] of a solve loop and of solve_batch, per size and method."""
    for n in sizes:
        scenarios = [Scenario.random(n, 7000 + seed) for seed in range(layouts)]
        for method in METHODS:
            solve(scenarios[0], method)  # imports and caches
            batched = hasattr(solver_class(method), "run_batch")
            loop, batch = [], []
            for _ in range(repeat):
                start = time.process_time()
                for scenario in scenarios:
                    solve(scenario, method)
                loop.append((time.process_time() - start) / layouts * 1e3)
                if batched:
                    start = time.process_time()
                    _batch(scenarios, method)
                    batch.append((time.process_time() - start) / layouts * 1e3)
            line = f"N={n:2d} {method}: solve loop {min(loop):6.2f} ms/layout"
            if batch:
                line += f"   solve_batch {min(batch):6.2f} ms/layout"
            print(line, flush=True)


def full_run(mode: str) -> None:
    """Print the total CPU time [s] of every FROC and ORFC solve of the full reproduction."""
    points: dict[tuple, list[Scenario]] = defaultdict(list)
    for task in RunConfig(seeds=100, quick=False, include_optimal=False).tasks():
        key = (task.n_targets, task.p_total_w, task.noise_psd_w_per_hz)
        points[key].append(Scenario.random(task.n_targets, task.seed).with_params(**task.scenario_params))
    count = sum(len(group) for group in points.values())
    for method in METHODS:
        start = time.process_time()
        for group in points.values():
            if mode == "batch":
                _batch(group, method)
            else:
                for scenario in group:
                    solve(scenario, method)
        print(f"{mode} {method}: {count} layouts in {len(points)} points, {time.process_time() - start:.1f} s CPU")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 10, 20])
    parser.add_argument("--layouts", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--full", choices=["loop", "batch"], help="time the full reproduction's solves instead")
    args = parser.parse_args()
    if args.full:
        full_run(args.full)
    else:
        per_size(args.sizes, args.layouts, args.repeat)


if __name__ == "__main__":
    main()
