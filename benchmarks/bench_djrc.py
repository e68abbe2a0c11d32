"""DJRC (or DJRC+) cost per iteration and per UAV-iteration as the swarm grows, on grid and random layouts.

``grid``: targets on a jittered grid (spacing 80 m, jitter +-10 m, so
neighbours are at least 60 m apart) in a square area sized to fit them.
``random``: as many targets uniform in the same area, so that about half
have a neighbour closer than d_g = 40 m and start in higher layers (H_max
is raised to 400 m to leave room for them). Each size runs ``--iterations``
DJRC iterations after the start; the best of ``--repeat`` timings is
reported, and a power law t ~ M^k is fitted to the per-iteration times.
``--dense`` also times a whole ``solve()`` on 10^5 uniform random targets
in the default 1 km^2 area (a start too crowded to separate: DJRC stops at
its start with the reason).

Usage::

    .venv/bin/python benchmarks/bench_djrc.py [--sizes 100 1000 10000 100000] [--iterations 40]
        [--layout grid random] [--dense] [--method djrc+]

DJRC+'s one-off FBS start (a fixed handful of candidates, O(M) each) is part of
``setup()`` and not timed, like DJRC's start layout.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

import numpy as np

from uavjrc import Params, Scenario, solve
from uavjrc.core.channel import FixedProbabilityChannel
from uavjrc.solvers.djrc import DJRC
from uavjrc.solvers.djrc_plus import DjrcPlus
from uavjrc.solvers.djrc_plus_options import DjrcPlusOptions
from uavjrc.solvers.djrc_swarm import DjrcOptions

SOLVERS = {"djrc": (DJRC, DjrcOptions), "djrc+": (DjrcPlus, DjrcPlusOptions)}

SPACING_M = 80.0
JITTER_M = 10.0


def grid_scenario(m: int, seed: int = 0) -> Scenario:
    """M targets on a jittered square grid, in an area just large enough."""
    side = math.ceil(math.sqrt(m))
    extent = side * SPACING_M
    ij = np.stack(np.unravel_index(np.arange(m), (side, side)), axis=1).astype(float)
    rng = np.random.default_rng(seed)
    xy = (ij + 0.5) * SPACING_M + rng.uniform(-JITTER_M, JITTER_M, size=(m, 2))
    params = Params().replace(x_max_m=extent, y_max_m=extent)
    return Scenario(xy, params, name=f"grid-{m}")


def random_scenario(m: int, seed: int = 0) -> Scenario:
    """M targets uniform in the grid layout's area; H_max 400 m leaves start layers for the crowded ones."""
    extent = math.ceil(math.sqrt(m)) * SPACING_M
    params = Params().replace(x_max_m=extent, y_max_m=extent, h_max_m=400.0)
    return Scenario.random(m, seed, params, name=f"random-{m}")


LAYOUTS = {"grid": grid_scenario, "random": random_scenario}


def time_iterations(m: int, iterations: int, repeat: int, layout: str = "grid", method: str = "djrc") -> float:
    """Best wall time of ``iterations`` iterations of ``method`` at M = m [s per iteration]."""
    best = math.inf
    cls, options = SOLVERS[method]
    for _ in range(repeat):
        solver = cls(LAYOUTS[layout](m), options(max_iter=iterations + 1, history="totals"), FixedProbabilityChannel())
        solver.setup()
        start = time.perf_counter()
        for _ in range(iterations):
            solver.next()
        best = min(best, (time.perf_counter() - start) / iterations)
        assert solver.state is not None and solver.state.iteration == iterations, "run ended early"
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000, 100000])
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--layout", nargs="+", choices=sorted(LAYOUTS), default=["grid", "random"])
    parser.add_argument("--dense", action="store_true", help="also solve 10^5 random targets in the default area")
    parser.add_argument("--method", choices=sorted(SOLVERS), default="djrc")
    args = parser.parse_args()
    for layout in args.layout:
        rows = []
        for m in args.sizes:
            t = time_iterations(m, args.iterations, args.repeat, layout, args.method)
            rows.append((m, t))
            print(
                f"{args.method} {layout:>6} M = {m:>7}: {t * 1e3:9.3f} ms per iteration, "
                f"{t / m * 1e6:7.3f} us per UAV-iteration",
                flush=True,
            )
        report_scaling(rows)
    if args.dense:
        start = time.perf_counter()
        result = solve(Scenario.random(100_000, 0), args.method, max_iter=args.iterations)
        print(
            f" dense M =  100000 (default area): solve() {time.perf_counter() - start:.3f} s, "
            f"{result.status} after {result.iterations} iterations: {result.message[:60]}..."
        )


def report_scaling(rows: list[tuple[int, float]]) -> None:
    """Fit t ~ M^k and print the ratio between successive sizes."""
    sizes = np.array([r[0] for r in rows], dtype=float)
    times = np.array([r[1] for r in rows])
    if len(rows) > 1:
        slope = np.polyfit(np.log(sizes), np.log(times), 1)[0]
        print(f"fitted scaling exponent t ~ M^k: k = {slope:.3f}")
        for (m0, t0), (m1, t1) in itertools.pairwise(rows):
            print(f"  {m0} -> {m1}: x{t1 / t0:.2f} per iteration")


if __name__ == "__main__":
    main()
