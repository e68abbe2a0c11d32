"""DJRC (or DJRC+) cost per iteration and per UAV-iteration as the swarm grows.

Targets sit on a jittered grid (spacing 80 m, jitter +-10 m, so neighbours
are at least 60 m apart) in a square area sized to fit them. Each size runs
``--iterations`` DJRC iterations after the start; the best of ``--repeat``
timings is reported, and a power law t ~ M^k is fitted to the per-iteration
times.

Usage::

    .venv/bin/python benchmarks/bench_djrc.py [--sizes 100 1000 10000 100000] [--iterations 40] [--method djrc+]

DJRC+'s one-off FBS start (a fixed handful of candidates, O(M) each) is part of
``setup()`` and not timed, like DJRC's start layout.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

import numpy as np

from uavjrc import Params, Scenario
from uavjrc.channel import FixedProbabilityChannel
from uavjrc.solvers.djrc import DJRC, DjrcOptions
from uavjrc.solvers.djrc_plus import DjrcPlus, DjrcPlusOptions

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


def time_iterations(m: int, iterations: int, repeat: int, method: str = "djrc") -> float:
    """Best wall time of ``iterations`` iterations of ``method`` at M = m [s per iteration]."""
    best = math.inf
    cls, options = SOLVERS[method]
    for _ in range(repeat):
        solver = cls(grid_scenario(m), options(max_iter=iterations + 1, history="totals"), FixedProbabilityChannel())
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
    parser.add_argument("--method", choices=sorted(SOLVERS), default="djrc")
    args = parser.parse_args()
    rows = []
    for m in args.sizes:
        t = time_iterations(m, args.iterations, args.repeat, args.method)
        rows.append((m, t))
        print(f"M = {m:>7}: {t * 1e3:9.3f} ms per iteration, {t / m * 1e6:7.3f} us per UAV-iteration", flush=True)
    sizes = np.array([r[0] for r in rows], dtype=float)
    times = np.array([r[1] for r in rows])
    if len(rows) > 1:
        slope = np.polyfit(np.log(sizes), np.log(times), 1)[0]
        print(f"fitted scaling exponent t ~ M^k: k = {slope:.3f}")
        for (m0, t0), (m1, t1) in itertools.pairwise(rows):
            print(f"  {m0} -> {m1}: x{t1 / t0:.2f} per iteration")


if __name__ == "__main__":
    main()
