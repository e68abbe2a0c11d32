"""Solve speed of this checkout against a git revision, side by side and interleaved in one run.

The revision is checked out into a temporary ``git worktree`` (removed afterwards). Each timing is
one fresh subprocess of this ``.venv``'s python with ``PYTHONPATH=<tree>/src``, so each side runs
its own code on the same interpreter and dependencies; the subprocesses alternate (old, new, old,
new, ...) so that a change in the machine's load falls on both sides alike. A subprocess imports
the package, warms the method up on a small layout (imports, caches), then reports the CPU time
(``time.process_time``) of the timed call alone.

Cases (``--cases`` picks some):

* ``djrc@1000``, ``djrc+@1000``: one ``solve`` of M = 1,000 targets on a jittered grid (spacing
  80 m, jitter +-10 m, area just large enough, as ``bench_djrc.py --layout grid``);
* ``djrc+@10``, ``orfc@10``: one ``solve`` of ``Scenario.random(10, 0)`` (Table I's parameters);
* ``batch:<method>``: ``solve_batch`` of ``--layouts`` layouts ``Scenario.random(10, seed)``,
  seeds 0 .. layouts-1, for every method that offers a batched path (``run_batch``) in both trees.

The table gives the median CPU time of ``--repeats`` runs per side, the ratio new/old and the
verdict: a single solve passes within ``--single-tol`` (15 %), a batch when it is no slower
(``--batch-tol`` 0 %). The load average before and after is printed with it. On a loaded machine
CPU time grows too (shared caches and cores), so the ranges and the ratio of the fastest runs
(``ratio_of_min``, the least disturbed) are printed beside the medians; comparing a revision with
itself (``REV --new REV``) shows how far the ratios wander on that machine at that load.

Usage::

    .venv/bin/python benchmarks/compare_revision.py 13ac0eb [--repeats 5] [--new REV]
        [--cases djrc@1000 batch:djrc] [--layouts 50] [--csv out.csv] [--markdown out.md]
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: Run in each subprocess: ``python -c WORKER KIND METHOD M LAYOUTS``; prints the CPU seconds of the
#: timed call. Written against the public API that every revision since 13ac0eb offers.
WORKER = r"""
import math, sys, time
import numpy as np
from uavjrc import Params, Scenario, solve, solve_batch

kind, method, m, layouts = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])

def grid(m):
    side = math.ceil(math.sqrt(m))
    ij = np.stack(np.unravel_index(np.arange(m), (side, side)), axis=1).astype(float)
    xy = (ij + 0.5) * 80.0 + np.random.default_rng(0).uniform(-10.0, 10.0, size=(m, 2))
    return Scenario(xy, Params().replace(x_max_m=side * 80.0, y_max_m=side * 80.0), name=f"grid-{m}")

if kind == "probe":
    from uavjrc import solvers
    solvers.methods()
    print(" ".join(n for n, c in solvers._REGISTRY.items() if hasattr(c, "run_batch")))
    raise SystemExit
solve(Scenario.random(3, 0), method)  # imports and caches outside the timing
if kind == "single":
    scenario = grid(m) if m > 100 else Scenario.random(m, 0)
    start = time.process_time()
    solve(scenario, method)
else:
    batch = [Scenario.random(m, seed) for seed in range(layouts)]
    solve_batch(batch[:2], method)
    start = time.process_time()
    solve_batch(batch, method)
print(repr(time.process_time() - start))
"""

SINGLE_CASES = ("djrc@1000", "djrc+@1000", "djrc+@10", "orfc@10")


@dataclass(frozen=True)
class Case:
    """One timed call: a single ``solve`` (``kind='single'``) or a ``solve_batch``."""

    name: str
    kind: str
    method: str
    m: int

    @classmethod
    def parse(cls, name: str) -> Case:
        """``'djrc@1000'`` (single solve) or ``'batch:djrc'`` (M = 10)."""
        if name.startswith("batch:"):
            return cls(name, "batch", name.removeprefix("batch:"), 10)
        method, _, m = name.partition("@")
        if not m.isdigit():
            raise SystemExit(f"compare_revision: bad case {name!r}; use METHOD@M or batch:METHOD")
        return cls(name, "single", method, int(m))


@contextmanager
def checkout(rev: str | None) -> Iterator[Path]:
    """The tree of ``rev`` in a temporary git worktree (this checkout itself for ``None``)."""
    if rev is None:
        yield REPO
        return
    tmp = Path(tempfile.mkdtemp(prefix="uavjrc-rev-"))
    tree = tmp / "tree"
    subprocess.run(
        ["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), rev], check=True, capture_output=True
    )
    try:
        yield tree
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], check=False)
        tmp.rmdir()


def run_worker(tree: Path, args: list[str]) -> str:
    """Output of :data:`WORKER` run on ``tree``'s code (raises with its stderr on failure)."""
    env = {**os.environ, "PYTHONPATH": str(tree / "src")}
    proc = subprocess.run([sys.executable, "-c", WORKER, *args], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"compare_revision: worker failed on {tree} {args}:\n{proc.stderr.strip()}")
    return proc.stdout.strip()


def load() -> str:
    """The 1, 5 and 15 minute load averages."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def measure(cases: list[Case], trees: tuple[Path, Path], repeats: int, layouts: int) -> dict[str, list[list[float]]]:
    """CPU seconds per case, ``[old runs, new runs]``, interleaved old, new, old, new, ..."""
    times: dict[str, list[list[float]]] = {c.name: [[], []] for c in cases}
    for r in range(repeats):
        for case in cases:
            for side, tree in enumerate(trees):
                out = run_worker(tree, [case.kind, case.method, str(case.m), str(layouts)])
                times[case.name][side].append(float(out))
        print(f"  round {r + 1}/{repeats} done (load {load()})", file=sys.stderr, flush=True)
    return times


def table(cases: list[Case], times: dict[str, list[list[float]]], single_tol: float, batch_tol: float) -> list[dict]:
    """One row per case: medians [ms], spreads, ratio new/old and the verdict."""
    rows = []
    for case in cases:
        old, new = times[case.name]
        mo, mn = statistics.median(old), statistics.median(new)
        tol, goal = (single_tol, "within 15 %") if case.kind == "single" else (batch_tol, "no slower")
        if case.kind == "single" and single_tol != 0.15:
            goal = f"within {single_tol:.0%}"
        rows.append(
            {
                "case": case.name,
                "old_ms": round(mo * 1e3, 2),
                "old_range_ms": f"{min(old) * 1e3:.1f}-{max(old) * 1e3:.1f}",
                "new_ms": round(mn * 1e3, 2),
                "new_range_ms": f"{min(new) * 1e3:.1f}-{max(new) * 1e3:.1f}",
                "ratio": round(mn / mo, 3),
                "ratio_of_min": round(min(new) / min(old), 3),
                "goal": goal,
                "verdict": "pass" if mn <= mo * (1.0 + tol) else "FAIL",
            }
        )
    return rows


def markdown(rows: list[dict], header: str) -> str:
    """The rows as a Markdown table under ``header``."""
    keys = list(rows[0])
    lines = [header, "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(row[k]) for k in keys) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the old revision (any git revision: commit, tag, branch)")
    ap.add_argument("--new", default=None, help="the new revision (default: this checkout's working tree)")
    ap.add_argument("--repeats", type=int, default=5, help="runs per case and side (median reported)")
    ap.add_argument("--layouts", type=int, default=50, help="layouts per solve_batch case (M = 10)")
    ap.add_argument("--cases", nargs="+", default=None, help="METHOD@M or batch:METHOD (default: all)")
    ap.add_argument("--single-tol", type=float, default=0.15)
    ap.add_argument("--batch-tol", type=float, default=0.0)
    ap.add_argument("--csv", type=Path, default=None)
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()
    if args.repeats < 1 or args.layouts < 1:
        raise SystemExit("compare_revision: --repeats and --layouts must be at least 1")
    with checkout(args.rev) as old_tree, checkout(args.new) as new_tree:
        trees = (old_tree, new_tree)
        if args.cases is None:
            batched = [set(run_worker(t, ["probe", "-", "0", "0"]).split()) for t in trees]
            args.cases = [*SINGLE_CASES, *(f"batch:{m}" for m in sorted(batched[0] & batched[1]))]
        cases = [Case.parse(name) for name in args.cases]
        before = load()
        times = measure(cases, trees, args.repeats, args.layouts)
    header = (
        f"CPU time, median of {args.repeats}, old = {args.rev}, new = {args.new or 'working tree'}; "
        f"batch = {args.layouts} layouts at M = 10; load average before {before}, after {load()}"
    )
    rows = table(cases, times, args.single_tol, args.batch_tol)
    text = markdown(rows, header)
    print(text, end="")
    if args.markdown is not None:
        args.markdown.write_text(text, encoding="utf-8")
    if args.csv is not None:
        with args.csv.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
