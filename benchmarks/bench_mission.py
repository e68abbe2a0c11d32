"""Mission planning time: plan and prove (continuous check) the mission of M UAVs plus the FBS from one site.

The stations come from ``solve(Scenario.random(M, seed), "djrc+")``; only
``plan_mission`` (which ends with the full pairwise check) and a second,
standalone ``check_separation`` of the finished mission are timed, in wall time
and in the process's CPU time (the better guide on a loaded machine). The best
of ``--repeat`` runs is reported per size, with the mission's figures.

Usage::

    .venv/bin/python benchmarks/bench_mission.py [--sizes 10 50 100] [--seeds 0 1 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

from uavjrc import Scenario, solve
from uavjrc.flight import check_separation, plan_mission


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(
        f"{'uavs':>5} {'seed':>5} {'plan_s':>8} {'plan_cpu_s':>10} {'check_s':>8} {'full_s':>8} {'bound_s':>8} "
        f"{'ratio':>6} {'sep_m':>7}"
    )
    for m in args.sizes:
        for seed in args.seeds:
            result = solve(Scenario.random(m, seed), "djrc+")
            plan_s = plan_cpu = check_s = float("inf")
            for _ in range(args.repeat):
                start, cpu = time.perf_counter(), time.process_time()
                mission = plan_mission(result)
                plan_s = min(plan_s, time.perf_counter() - start)
                plan_cpu = min(plan_cpu, time.process_time() - cpu)
                start = time.perf_counter()
                report = check_separation(mission)
                check_s = min(check_s, time.perf_counter() - start)
            s = mission.summary
            print(
                f"{m:>5} {seed:>5} {plan_s:>8.3f} {plan_cpu:>10.3f} {check_s:>8.4f} "
                f"{s['time_to_full_service_s']:>8.1f} {s['makespan_lower_bound_s']:>8.1f} "
                f"{s['bound_ratio']:>6.3f} {report.min_distance_m:>7.3f}"
            )


if __name__ == "__main__":
    main()
