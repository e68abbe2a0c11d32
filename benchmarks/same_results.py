"""Check that two reproduction folders hold the same results: every CSV row alike, only the timings may differ.

For each ``*.csv`` of BEFORE (``fig2.csv`` ... ``fig6.csv``), the CSV of the
same name in AFTER must have the same header and the same number of rows, in
the same order. Per cell: a column of ``--ignore`` (default ``elapsed_s``) is
skipped; a cell that both sides write as an integer, or that is not a number
(``status``, ``feasible``, ``method``), must be equal as text; any other
number must agree to ``--rtol`` relative (default 1e-9; NaN equals NaN, empty
equals empty). Prints one line per CSV and every differing cell (at most
``--show`` of each); exit status 0 when everything agrees, 1 otherwise.

Usage::

    .venv/bin/python benchmarks/same_results.py BEFORE_DIR AFTER_DIR [--rtol 1e-9] [--ignore elapsed_s]
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path


def _number(text: str) -> float | None:
    """``text`` as a float, or None for text that is not a number (an integer is compared as text)."""
    try:
        int(text)
        return None
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return None


def cell_differs(before: str, after: str, rtol: float) -> bool:
    """Whether two cells differ: numbers beyond ``rtol`` relative, anything else as text."""
    a, b = _number(before), _number(after)
    if a is None or b is None:
        return before != after
    if math.isnan(a) or math.isnan(b):
        return not (math.isnan(a) and math.isnan(b))
    return not math.isclose(a, b, rel_tol=rtol, abs_tol=0.0)


def compare_csv(before: Path, after: Path, rtol: float, ignore: set[str]) -> list[str]:
    """Every difference between two CSVs as a line of text (empty when they agree)."""
    if not after.exists():
        return [f"{after} is missing"]
    with before.open(newline="") as f:
        old = list(csv.reader(f))
    with after.open(newline="") as f:
        new = list(csv.reader(f))
    if not old or not new or old[0] != new[0]:
        return [f"header differs: {old[:1]} != {new[:1]}"]
    if len(old) != len(new):
        return [f"{len(old) - 1} rows before, {len(new) - 1} after"]
    header = old[0]
    out = []
    for row, (o, n) in enumerate(zip(old[1:], new[1:], strict=True), start=1):
        for column, a, b in zip(header, o, n, strict=True):
            if column not in ignore and cell_differs(a, b, rtol):
                out.append(f"row {row} ({', '.join(o[:4])}) {column}: {a} != {b}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--rtol", type=float, default=1e-9)
    parser.add_argument("--ignore", nargs="*", default=["elapsed_s"])
    parser.add_argument("--show", type=int, default=10)
    args = parser.parse_args(argv)
    csvs = sorted(args.before.glob("*.csv"))
    if not csvs:
        print(f"no CSV in {args.before}", file=sys.stderr)
        return 2
    same = True
    for path in csvs:
        diffs = compare_csv(path, args.after / path.name, args.rtol, set(args.ignore))
        rows = sum(1 for _ in path.open()) - 1
        print(f"{path.name}: {rows} rows, {'identical' if not diffs else f'{len(diffs)} differences'}")
        for line in diffs[: args.show]:
            print(f"  {line}")
        same &= not diffs
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
