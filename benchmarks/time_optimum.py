"""CPU time of the optimum alone on the reproduction's layouts, as ``experiments/tasks.py`` runs it.

For the layouts of ``uavjrc reproduce`` with the optimum (N <= 20; seeds ``--first-seed`` ..
``--first-seed + --seeds - 1`` of every point), the heuristics' answers are computed first (batched,
not timed), then the optimum runs warm-started from them and only it is timed, in CPU time
(``time.process_time``, less disturbed by other load than wall time). Run it with another
checkout's interpreter (e.g. ``../other-checkout/.venv/bin/python``) to time that code on the same layouts.

Usage::

    .venv/bin/python benchmarks/time_optimum.py [--seeds 3] [--first-seed 0]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from uavjrc import Scenario, solve_batch
from uavjrc.core.channel import make_channel
from uavjrc.experiments.definitions import make_config
from uavjrc.solvers.optimal import Optimal


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args()
    groups: dict[tuple[Any, ...], list[int]] = {}
    for t in make_config(seeds=100, include_optimal=True).tasks():
        if "optimal" in t.methods and args.first_seed <= t.seed < args.first_seed + args.seeds:
            groups.setdefault((t.n_targets, t.p_total_w, t.noise_psd_w_per_hz), []).append(t.seed)
    total, layouts, feasible, polished = 0.0, 0, 0, 0
    for (n, p, noise), seeds in groups.items():
        params = {"p_total_w": p, **({} if noise is None else {"noise_psd_w_per_hz": noise})}
        scenarios = [Scenario.random(n, s).with_params(**params) for s in seeds]
        opts = Optimal.Options.parse({})
        warm: list[dict[str, Any]] = [{} for _ in scenarios]
        for method in opts.seed_methods:
            for done, res in zip(warm, solve_batch(scenarios, method), strict=True):
                done[method] = res
        cpu = 0.0
        for sc, done in zip(scenarios, warm, strict=True):
            start = time.process_time()
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                res = Optimal(sc, opts, make_channel(None), warm_starts=done).run()
            cpu += time.process_time() - start
            feasible += bool(res.feasible)
            polished += int(res.info["starts_polished"])
        total, layouts = total + cpu, layouts + len(scenarios)
        print(f"N={n} p={p:g} W d0={noise}: {cpu:.2f} s CPU over {len(scenarios)} layouts", flush=True)
    print(f"total {total:.1f} s CPU, {layouts} layouts, {feasible} feasible, {polished / layouts:.2f} starts polished")


if __name__ == "__main__":
    main()
