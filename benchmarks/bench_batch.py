"""Per-layout time of ``solve`` one by one against ``solve_batch``, side by side in one process.

Both solve the same random layouts (``Scenario.random(n, seed)``, seeds 0 .. layouts-1, Table I's
parameters); the order alternates between rounds and the best of ``--repeat`` rounds is reported,
in CPU time (less disturbed by other load than wall time) and wall time. ``--check`` also asserts
that the answers are identical (bar ``elapsed_s``).

Usage::

    .venv/bin/python benchmarks/bench_batch.py [--method djrc] [--sizes 2 10 20] [--layouts 100]
        [--repeat 2] [--check]
"""

from __future__ import annotations

import argparse
import time

from uavjrc import Scenario, solve, solve_batch


def _time(run) -> tuple[float, float, list]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = run()
    return time.process_time() - cpu, time.perf_counter() - wall, out


def _strip(result) -> dict:
    data = result.to_dict()
    data.pop("elapsed_s")
    return data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default="djrc")
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 10, 20])
    ap.add_argument("--layouts", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--check", action="store_true", help="assert batch answers == one-by-one answers")
    args = ap.parse_args()
    solve(Scenario.random(3, 0), args.method)  # imports and caches outside the timings
    for n in args.sizes:
        layouts = [Scenario.random(n, seed) for seed in range(args.layouts)]
        runs = {
            "one by one": lambda lay=layouts: [solve(s, args.method) for s in lay],
            "solve_batch": lambda lay=layouts: solve_batch(lay, args.method),
        }
        best = {name: (float("inf"), float("inf")) for name in runs}
        answers = {}
        for r in range(args.repeat):
            for name in list(runs)[:: 1 if r % 2 == 0 else -1]:
                cpu, wall, answers[name] = _time(runs[name])
                best[name] = (min(best[name][0], cpu), min(best[name][1], wall))
        if args.check:
            assert [_strip(a) for a in answers["one by one"]] == [_strip(a) for a in answers["solve_batch"]]
        k = len(layouts)
        (c1, w1), (c2, w2) = best["one by one"], best["solve_batch"]
        print(
            f"{args.method} N = {n:3d}: one by one {c1 / k * 1e3:7.2f} ms CPU ({w1 / k * 1e3:7.2f} wall) per layout, "
            f"solve_batch {c2 / k * 1e3:6.2f} ms CPU ({w2 / k * 1e3:6.2f} wall): x{c1 / c2:.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
