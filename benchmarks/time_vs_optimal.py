"""Median solve time of a method against the centralised optimum, interleaved layout by layout.

Both run in this process one after the other on each layout, so machine load
hits them alike. Usage::

    .venv/bin/python benchmarks/time_vs_optimal.py --n 10 --seeds 20 [--method djrc+]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from uavjrc import Scenario
from uavjrc.solvers import solve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--method", default="djrc+")
    args = parser.parse_args()
    mine, optimum = [], []
    for seed in range(args.seeds):
        scenario = Scenario.random(args.n, seed)
        for name, store in ((args.method, mine), ("optimal", optimum)):
            start = time.perf_counter()
            solve(scenario, name)
            store.append(time.perf_counter() - start)
    a, b = np.median(mine), np.median(optimum)
    print(f"N = {args.n}, {args.seeds} layouts, load {os.getloadavg()[0]:.2f}")
    print(f"  median {args.method}: {a:.4f} s, optimum: {b:.3f} s, ratio 1/{b / a:.1f}")


if __name__ == "__main__":
    main()
