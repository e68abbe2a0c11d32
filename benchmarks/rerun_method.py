"""Re-solve one method on a reproduction's Fig. 4 layouts, against that run's stored optimum.

The optimum is slow (minutes per point) and, being seeded by DJRC, ORFC and
FROC only (``Optimal``'s ``seed_methods``), does not depend on DJRC+. To
measure a change of DJRC+ along Fig. 4 without re-solving the optimum, this
solves the method on the run's layouts (``uavjrc.scenario.layouts.layout_scenario``
of the run's layout kind, every N and seed of its ``fig4.csv``, p_t of the
row; one ``solve_batch`` per N) and writes ``OUT/fig4.csv``: the run's
optimum rows, unchanged, and the method's new rows with ``gap_db`` against
them (blank unless both are feasible). Then compare with
``benchmarks/compare_runs.py RUN OUT``.

Usage::

    .venv/bin/python benchmarks/rerun_method.py RUN_DIR OUT_DIR [--method djrc+] [--targets 4 20]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from pathlib import Path

from uavjrc import Scenario
from uavjrc.solvers import solve_batch


def layout(kind: str, n: int, seed: int) -> Scenario:
    """The run's layout (uniform ones without :mod:`uavjrc.scenario.layouts`, so older code can re-run them too)."""
    if kind == "uniform":
        return Scenario.random(n, seed)
    from uavjrc.scenario.layouts import layout_scenario

    return layout_scenario(kind, n, seed)


COLUMNS = ("method", "n_targets", "p_total_w", "seed", "status", "feasible", "iterations", "objective", "gap_db")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a reproduction folder with fig4.csv (with the optimum's rows)")
    parser.add_argument("out", type=Path, help="folder for the new fig4.csv")
    parser.add_argument("--method", default="djrc+")
    parser.add_argument("--targets", type=int, nargs="*", help="only these N (default: every N of the run)")
    args = parser.parse_args()
    config = json.loads((args.run / "config.json").read_text())["run"]
    kind = config.get("layouts", "uniform")
    with (args.run / "fig4.csv").open(newline="") as fh:
        optimum = [r for r in csv.DictReader(fh) if r["method"] == "optimal"]
    points = sorted({int(r["n_targets"]) for r in optimum if not args.targets or int(r["n_targets"]) in args.targets})
    rows = []
    for n in points:
        ref = [r for r in optimum if int(r["n_targets"]) == n]
        scenarios = [layout(kind, n, int(r["seed"])).with_params(p_total_w=float(r["p_total_w"])) for r in ref]
        start = time.process_time()
        answers = solve_batch(scenarios, args.method)
        print(f"N = {n}: {len(ref)} layouts, {time.process_time() - start:.1f} s CPU", flush=True)
        for r, a in zip(ref, answers, strict=True):
            gap = ""
            if r["feasible"] == "True" and a.feasible:
                gap = repr(10 * math.log10(float(r["objective"]) / a.objective))
            rows.append({**{k: r[k] for k in COLUMNS}})
            rows.append(
                {"method": args.method, "n_targets": r["n_targets"], "p_total_w": r["p_total_w"], "seed": r["seed"],
                 "status": a.status, "feasible": str(bool(a.feasible)), "iterations": str(a.iterations),
                 "objective": repr(float(a.objective)), "gap_db": gap}
            )  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "fig4.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


if __name__ == "__main__":
    main()
