"""Measure djrc+ (or any method) against cached optimum results: feasible share, gap, time.

The optimum is slow (about 2 s per layout at N = 10), so its answers are read
from JSON-lines files ``opt_n{N}.jsonl`` in ``--cache`` (one object per seed
with ``seed``, ``feasible`` and ``objective``), written by
``--fill-cache`` or any earlier run; missing seeds are solved and appended.

Usage::

    .venv/bin/python benchmarks/djrc_plus_study.py --n 10 --seeds 100 --cache /tmp/opt \\
        [--method djrc+] [--set fbs_objective=sum_rate ...]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from uavjrc import Scenario
from uavjrc.solvers import solve


def optimum(cache: Path, n: int, seed: int, extra: dict[str, Any]) -> dict[str, Any]:
    """The optimum's answer for layout ``seed`` at N = ``n``, from the cache or freshly solved."""
    stem = f"opt_n{n}" + "".join(f"_{k}{v}" for k, v in sorted(extra.items()))
    path = cache / f"{stem}.jsonl"
    if path.exists():
        for line in path.read_text().splitlines():
            rec = json.loads(line)
            if rec["seed"] == seed:
                return rec
    start = time.perf_counter()
    r = solve(Scenario.random(n, seed).with_params(**extra), "optimal")
    rec = {
        "n": n,
        "seed": seed,
        "feasible": bool(r.feasible),
        "objective": float(r.objective),
        "elapsed_s": time.perf_counter() - start,
    }
    cache.mkdir(parents=True, exist_ok=True)
    with path.open("a") as fh:
        fh.write(json.dumps(rec) + "\n")
    return rec


def parse_set(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        name, _, text = item.partition("=")
        for kind in (int, float):
            try:
                out[name] = kind(text)
                break
            except ValueError:
                continue
        else:
            out[name] = {"true": True, "false": False}.get(text.lower(), text)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--method", default="djrc+")
    parser.add_argument("--cache", type=Path, required=True)
    parser.add_argument("--set", nargs="*", default=[], help="solver options name=value")
    parser.add_argument("--param", nargs="*", default=[], help="scenario parameters name=value")
    parser.add_argument("--verbose", action="store_true")
    args = parser.parse_args()
    options, extra = parse_set(args.set), parse_set(args.param)
    n_opt = n_both = n_mine = 0
    gaps, times, opt_times, misses = [], [], [], []
    for seed in range(args.first, args.first + args.seeds):
        ref = optimum(args.cache, args.n, seed, extra)
        start = time.perf_counter()
        r = solve(Scenario.random(args.n, seed).with_params(**extra), args.method, **options)
        times.append(time.perf_counter() - start)
        opt_times.append(ref.get("elapsed_s", math.nan))
        n_opt += ref["feasible"]
        n_mine += r.feasible
        if ref["feasible"] and not r.feasible:
            misses.append(seed)
        gap = math.nan
        if ref["feasible"] and r.feasible:
            n_both += 1
            gap = 10 * math.log10(ref["objective"] / r.objective)
            gaps.append(gap)
        if args.verbose:
            print(
                f"seed {seed}: {r.status} feasible={r.feasible} it={r.iterations} gap={gap:.3f} "
                f"t={times[-1]:.3f}s opt={ref['feasible']}",
                flush=True,
            )
    g = np.array(gaps)
    print(f"{args.method} {options} N={args.n} seeds {args.first}..{args.first + args.seeds - 1}")
    print(
        f"  optimum feasible {n_opt}, method feasible {n_mine}, both {n_both}; "
        f"share of optimum-feasible layouts: {100 * n_both / max(n_opt, 1):.1f} %"
    )
    if g.size:
        print(f"  gap [dB]: mean {g.mean():.3f}, median {np.median(g):.3f}, max {g.max():.3f}, min {g.min():.3f}")
    print(f"  median time {np.median(times):.4f} s (optimum {np.nanmedian(opt_times):.3f} s); misses {misses}")


if __name__ == "__main__":
    main()
