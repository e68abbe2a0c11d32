"""Operations over time: 10 random two-hour operations (6 victims at start, 8 found, 2 rescued, one UAV failing).

For each: wall time, served fraction, longest wait, the longest first link of a
new victim, recovery after the fault, false "served" samples by the tests'
independent recomputation, separation conflicts over all sorties (the
missions' continuous check), sorties beyond their usable energy, airframes
flying within their turnaround or after they were lost, and (``--fleet-auto``)
the fleet found beside its lower bound (without the fault: which airframe
flies when depends on the fleet). ``--found 9`` makes 15 victims (the
performance case).

    .venv/bin/python benchmarks/bench_operations.py [--runs 10] [--found 8] [--fleet-auto]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

from uavjrc import Scenario
from uavjrc.flight import check_separation
from uavjrc.operations import Event, operate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_operations import independent_served

DURATION_S = 7200.0


def random_operation(seed: int, found: int = 8) -> tuple[Scenario, list[Event]]:
    rng = np.random.default_rng(seed)
    base = Scenario.random(6, seed)
    sc = Scenario(base.targets, params=base.params, target_names=tuple(f"v{k}" for k in range(6)))
    times = np.sort(rng.uniform(200, 6000, found))
    events = [Event(float(t), "victim", f"n{k}", tuple(rng.uniform(50, 950, 2))) for k, t in enumerate(times)]
    gone = rng.choice(6, 2, replace=False)
    events += [Event(float(rng.uniform(1000, 6500)), "rescued", f"v{k}") for k in gone]
    return sc, events


def new_first_link(op) -> float:
    """Longest time from a victim found (t > 0) to its first served sample [s]."""
    doc = op.to_dict()
    waits = [
        next((x["t_s"] for x in doc["samples"] if name in x["served"] and x["t_s"] >= v["known_s"]), np.inf)
        - v["known_s"]
        for name, v in doc["victims"].items()
        if v["known_s"] > 0
    ]
    return max(waits, default=0.0)


def audit(op) -> str:
    """The independent checks of the done-when, as one text."""
    doc = op.to_dict()
    false = sum(len(set(x["served"]) - independent_served(doc, x["t_s"])) for x in doc["samples"])
    sep = max(doc["vehicle"]["separation_m"], doc["fbs_vehicle"]["separation_m"])
    conflicts = len(check_separation([np.array(x["waypoints"]) for x in doc["sorties"]], sep - 1e-6).conflicts)
    usable = doc["vehicle"]["battery_wh"] * (1 - doc["vehicle"]["reserve_fraction"])
    over = sum(x["energy_wh"] > usable + 1e-9 for x in doc["sorties"])
    bad_turn = 0
    flights: dict[str, list] = {}
    for x in doc["sorties"]:
        flights.setdefault(x["vehicle"], []).append(x)
    for group in flights.values():
        group.sort(key=lambda x: x["waypoints"][0][0])
        for a, b in itertools.pairwise(group):
            bad_turn += (
                a["lost"] or b["waypoints"][0][0] < a["waypoints"][-1][0] + doc["vehicle"]["turnaround_s"] - 1e-6
            )
    return f"false served {false}, conflicts {conflicts}, over energy {over}, turnaround/lost breaches {bad_turn}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--found", type=int, default=8, help="victims found during the operation")
    ap.add_argument("--fleet-auto", action="store_true")
    args = ap.parse_args()
    ratios = []
    for seed in range(args.runs):
        sc, events = random_operation(seed, args.found)
        if not args.fleet_auto:  # the airframe on station at the fault time (the same run, deterministic)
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
            f"new victim first link max {new_first_link(op):.0f} s, recovery {s['recovery_s']}, "
            f"{audit(op)}, sorties {s['sorties']}, fleet {s['fleet_uav']} UAV + {s['fleet_fbs']} FBS"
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
