"""Operations over time: 10 random two-hour operations (6 victims at start, 8 found, 2 rescued, one UAV failing).

For each: wall time, served fraction, longest wait, first-link waits of new
victims, recovery after the fault, separation conflicts over all sorties,
and (``--fleet-auto``) the fleet found beside its lower bound.

    .venv/bin/python benchmarks/bench_operations.py [--runs 10] [--fleet-auto]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from uavjrc import Scenario
from uavjrc.operations import Event, operate

DURATION_S = 7200.0


def random_operation(seed: int) -> tuple[Scenario, list[Event]]:
    rng = np.random.default_rng(seed)
    base = Scenario.random(6, seed)
    sc = Scenario(base.targets, params=base.params, target_names=tuple(f"v{k}" for k in range(6)))
    times = np.sort(rng.uniform(200, 6000, 8))
    events = [Event(float(t), "victim", f"n{k}", tuple(rng.uniform(50, 950, 2))) for k, t in enumerate(times)]
    gone = rng.choice(6, 2, replace=False)
    events += [Event(float(rng.uniform(1000, 6500)), "rescued", f"v{k}") for k in gone]
    return sc, events


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--fleet-auto", action="store_true")
    args = ap.parse_args()
    ratios = []
    for seed in range(args.runs):
        sc, events = random_operation(seed)
        first = operate(sc, events, DURATION_S)
        at = 3000.0 + 100 * seed
        on = [s for s in first.sorties if s.role == "uav" and s.on_station_s <= at < s.leave_station_s]
        events = [*events, Event(at, "vehicle_fault", on[0].vehicle)] if on else events
        start = time.perf_counter()
        op = operate(sc, events, DURATION_S, fleet="auto" if args.fleet_auto else None)
        wall = time.perf_counter() - start
        s = op.summary
        line = (
            f"seed {seed}: {wall:5.1f} s, served {s['served_fraction']:.3f}, max wait {s['max_wait_s']:.0f} s, "
            f"first link max {s['max_first_link_s']:.0f} s, recovery {s['recovery_s']}, "
            f"conflicts {s['separation_conflicts']}, sorties {s['sorties']}, fleet {s['fleet_uav']} UAV"
        )
        if args.fleet_auto:
            f = s["fleet_search"]
            ratios.append(f["ratio"])
            line += f", lower bound {f['lower_bound']:.1f}, ratio {f['ratio']:.2f}"
        print(line, flush=True)
    if ratios:
        print(f"mean fleet / lower bound: {np.mean(ratios):.2f}")


if __name__ == "__main__":
    main()
