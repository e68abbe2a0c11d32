"""Measure djrc+ (or any method) against cached optimum results: feasible share, gap, time.

The optimum is slow (about 2 s per layout at N = 10), so its answers are read
from JSON-lines files ``opt_n{N}.jsonl`` in ``--cache`` (one object per seed
with ``seed``, ``feasible`` and ``objective``), written by any earlier run;
missing seeds are solved and appended. ``--layouts clustered`` uses the
clustered layouts of :mod:`uavjrc.scenario.layouts` (cache ``opt_clustered_n{N}.jsonl``).

``--save F`` writes the method's per-layout answers (JSON lines); ``--before F``
reads such a file from an earlier run (e.g. of the code before a change) and
prints a side-by-side table, before and after, on the same layouts and the
same cached optimum.

Usage::

    .venv/bin/python benchmarks/djrc_plus_study.py --n 10 --seeds 100 --cache /tmp/opt \\
        [--layouts clustered] [--method djrc+] [--set fbs_objective=sum_rate ...] [--save F] [--before F]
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
from uavjrc.scenario.layouts import LAYOUTS, layout_scenario
from uavjrc.solvers import solve


def layout(kind: str, n: int, seed: int, extra: dict[str, Any]) -> Scenario:
    """Layout ``seed`` of ``kind`` with N = ``n`` and the parameters ``extra``."""
    return layout_scenario(kind, n, seed).with_params(**extra)


def optimum(cache: Path, n: int, seed: int, extra: dict[str, Any], kind: str = "uniform") -> dict[str, Any]:
    """The optimum's answer for layout ``seed`` at N = ``n``, from the cache or freshly solved."""
    prefix = "opt" if kind == "uniform" else f"opt_{kind}"
    stem = f"{prefix}_n{n}" + "".join(f"_{k}{v}" for k, v in sorted(extra.items()))
    path = cache / f"{stem}.jsonl"
    if path.exists():
        for line in path.read_text().splitlines():
            rec = json.loads(line)
            if rec["seed"] == seed:
                return rec
    start = time.perf_counter()
    r = solve(layout(kind, n, seed, extra), "optimal")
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
    parser.add_argument("--layouts", choices=LAYOUTS, default="uniform", help="layout kind (uavjrc.scenario.layouts)")
    parser.add_argument("--save", type=Path, help="write the method's per-layout answers here (JSON lines)")
    parser.add_argument("--before", type=Path, help="a --save file of an earlier run: print before/after")
    parser.add_argument("--verbose", action="store_true")
    args = parser.parse_args()
    options, extra = parse_set(args.set), parse_set(args.param)
    n_opt = n_both = n_mine = 0
    gaps, times, opt_times, misses, saved = [], [], [], [], []
    for seed in range(args.first, args.first + args.seeds):
        ref = optimum(args.cache, args.n, seed, extra, args.layouts)
        start = time.perf_counter()
        r = solve(layout(args.layouts, args.n, seed, extra), args.method, **options)
        times.append(time.perf_counter() - start)
        saved.append({"seed": seed, "feasible": bool(r.feasible), "objective": float(r.objective), "opt": ref})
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
    if args.save:
        args.save.write_text("".join(json.dumps(rec) + "\n" for rec in saved))
    if args.before:
        print(before_after([json.loads(x) for x in args.before.read_text().splitlines()], saved))


def gap_of(rec: dict[str, Any]) -> float | None:
    """The gap [dB] of a saved answer to its optimum, when both are feasible."""
    if not (rec["feasible"] and rec["opt"]["feasible"]):
        return None
    return 10 * math.log10(rec["opt"]["objective"] / rec["objective"])


def best_optimum(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """The better of two optimum answers for one layout (feasible first, then the higher objective)."""
    return max(a, b, key=lambda rec: (rec["feasible"], rec["objective"]))


def before_after(before: list[dict[str, Any]], after: list[dict[str, Any]]) -> str:
    """Markdown: per side, feasible where the optimum is, mean and largest gap; then the layouts that changed.

    Both sides are measured against the same optimum: the better of the two runs' optimum answers (the
    optimum starts from the method's answer, so a changed method can change the optimum it gets).
    """
    old = {rec["seed"]: rec for rec in before}
    pairs = []
    for rec in after:
        if rec["seed"] in old:
            ref = best_optimum(old[rec["seed"]]["opt"], rec["opt"])
            pairs.append(({**old[rec["seed"]], "opt": ref}, {**rec, "opt": ref}))
    lines = ["| | feasible where the optimum is | mean gap dB | largest gap dB |", "|---|---|---|---|"]
    for label, side in (("before", 0), ("after", 1)):
        recs = [pair[side] for pair in pairs]
        n_opt = sum(rec["opt"]["feasible"] for rec in recs)
        gaps = [g for g in map(gap_of, recs) if g is not None]
        mean = f"{np.mean(gaps):.3f}" if gaps else ""
        top = f"{np.max(gaps):.3f}" if gaps else ""
        lines.append(f"| {label} | {len(gaps)}/{n_opt} | {mean} | {top} |")
    changed = [(a["seed"], gap_of(a), gap_of(b)) for a, b in pairs if gap_of(a) != gap_of(b)]
    lines.append("")
    lines += [
        f"seed {s}: {'inf' if g0 is None else f'{g0:.3f}'} -> {'inf' if g1 is None else f'{g1:.3f}'}"
        for s, g0, g1 in changed
        if g0 is None or g1 is None or abs(g0 - g1) > 0.005
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
