"""Compare one method across two reproduction folders (before / after a change), per point, against the optimum.

For each point of a sweep CSV (``fig4.csv`` by default) and each folder: the
layouts where the optimum is feasible, the share of those where the method is
feasible too, and the method's mean and largest gap to the optimum
(``gap_db``, over the layouts where both are feasible). Reads the CSVs with
the csv module only, so folders written before or after a column was added
compare alike. Prints Markdown.

Usage::

    .venv/bin/python benchmarks/compare_runs.py BEFORE_DIR AFTER_DIR [MORE_AFTER_DIRS] [--method djrc+] [--csv fig4.csv]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path


def part_rows(folder: Path, p_total_w: float = 30.0) -> list[dict[str, str]]:
    """Fig. 4's rows (p_t = ``p_total_w`` [W], Table I's noise) from the part files of a run still under way.

    Gaps as the CSV has them: 10 log10(objective_optimal / objective) where both are feasible.
    """
    rows = []
    for path in sorted((folder / "parts").glob("n*.json")):
        part = json.loads(path.read_text())
        task = part["task"]
        if task.get("noise_psd_w_per_hz") is not None or task["p_total_w"] != p_total_w:
            continue
        opt = next((r for r in part["rows"] if r["method"] == "optimal"), None)
        for r in part["rows"]:
            gap = ""
            if opt and opt["feasible"] and r["feasible"] and opt["objective"] > 0 and r["objective"] > 0:
                gap = repr(10 * math.log10(opt["objective"] / r["objective"]))
            rows.append(
                {"method": r["method"], "n_targets": str(task["n_targets"]), "seed": str(task["seed"]),
                 "feasible": str(r["feasible"]), "gap_db": gap}
            )  # fmt: skip
    return rows


def point_figures(path: Path, method: str, column: str) -> dict[float, dict[str, float]]:
    """Per value of ``column``: optimum-feasible layouts, method feasible among them, mean and largest gap [dB].

    Reads the CSV ``path``, or, where a run has not written it yet, Fig. 4's rows from its ``parts/``.
    """
    if path.exists():
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    else:
        rows = part_rows(path.parent)
    optimum = {(r[column], r["seed"]): r["feasible"] == "True" for r in rows if r["method"] == "optimal"}
    out: dict[float, dict[str, float]] = {}
    for r in rows:
        if r["method"] != method:
            continue
        point = out.setdefault(float(r[column]), {"opt": 0, "both": 0, "gaps": []})
        if optimum.get((r[column], r["seed"])):
            point["opt"] += 1
            point["both"] += r["feasible"] == "True"
            if r["gap_db"]:
                point["gaps"].append(float(r["gap_db"]))
    return out


def cells(figures: dict[str, float] | None) -> str:
    if not figures or not figures["opt"]:
        return "– | – | –"
    gaps = figures["gaps"]
    share = f"{figures['both']}/{figures['opt']} ({100 * figures['both'] / figures['opt']:.0f} %)"
    mean = f"{sum(gaps) / len(gaps):.3f}" if gaps else "–"
    top = f"{max(gaps):.3f}" if gaps else "–"
    return f"{share} | {mean} | {top}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path, nargs="+", help="one folder, or several covering different points")
    parser.add_argument("--method", default="djrc+")
    parser.add_argument("--csv", default="fig4.csv", help="sweep table in both folders")
    parser.add_argument("--column", default="n_targets", help="the swept column")
    args = parser.parse_args()
    before = point_figures(args.before / args.csv, args.method, args.column)
    after: dict[float, dict[str, float]] = {}
    for folder in args.after:  # later folders fill the points the earlier ones lack
        for x, figures in point_figures(folder / args.csv, args.method, args.column).items():
            after.setdefault(x, figures)
    print(f"{args.method} in {args.csv}: before = {args.before}, after = {', '.join(map(str, args.after))}\n")
    print(
        f"| {args.column} | before: feasible where the optimum is | before: mean gap dB | before: largest gap dB "
        "| after: feasible where the optimum is | after: mean gap dB | after: largest gap dB | mean gap change dB |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for x in sorted(set(before) | set(after)):
        b, a = before.get(x), after.get(x)
        change = "–"
        if b and a and b["gaps"] and a["gaps"]:
            change = f"{sum(a['gaps']) / len(a['gaps']) - sum(b['gaps']) / len(b['gaps']):+.3f}"
        print(f"| {x:g} | {cells(b)} | {cells(a)} | {change} |")
    for label, figures in (("before", before), ("after", after)):
        opt = sum(f["opt"] for f in figures.values())
        both = sum(f["both"] for f in figures.values())
        worst = min((f["both"] / f["opt"] for f in figures.values() if f["opt"]), default=math.nan)
        print(f"\n{label}: feasible on {both}/{opt} optimum-feasible layouts in all; worst point {100 * worst:.1f} %")


if __name__ == "__main__":
    main()
