"""Compare the optimum's rows of two full reproductions, layout by layout.

Joins the ``optimal`` rows of ``fig4.csv``, ``fig5.csv`` and ``fig6.csv`` of two ``uavjrc reproduce``
folders by (figure, point, seed) and reports: the layouts compared, on how many of those where the
base is feasible the new run is feasible too, the smallest relative objective difference
(new - base) / base over those layouts, and on how many the new objective is higher (by more than
``--tol`` relative), and by how much. Exit status 1 when the new optimum is infeasible where the
base is feasible, or lower than the base by more than ``--tol`` relative on any layout.

``--parts`` reads the per-layout parts instead (each layout once, also while a run is in progress).

Usage::

    .venv/bin/python benchmarks/compare_optimum.py BASE_DIR NEW_DIR [--tol 1e-6] [--parts]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from uavjrc.experiments.table import NOISE_COLUMNS, SWEEP_COLUMNS, Table

#: Each sweep CSV with its schema and the columns that name a point.
SWEEPS = {
    "fig4": (SWEEP_COLUMNS, ("n_targets", "p_total_w")),
    "fig5": (SWEEP_COLUMNS, ("n_targets", "p_total_w")),
    "fig6": (NOISE_COLUMNS, ("n_targets", "p_total_w", "noise_psd_w_per_hz")),
}


def optimum_rows(folder: Path) -> dict[tuple, tuple[bool, float]]:
    """(figure, point..., seed) -> (feasible, objective) of every ``optimal`` row in ``folder``'s CSVs."""
    rows = {}
    for figure, (schema, point) in SWEEPS.items():
        path = folder / f"{figure}.csv"
        if not path.exists():
            continue
        # only the columns compared: a run of older code may lack later columns (e.g. min_snr_db)
        needed = {c: schema[c] for c in ("method", *point, "seed", "feasible", "objective")}
        table = Table.from_csv_text(path.read_text(), needed)
        table = table.where(table["method"] == "optimal")
        keys = zip(*(table[c].tolist() for c in (*point, "seed")), strict=True)
        for key, feasible, objective in zip(keys, table["feasible"], table["objective"], strict=True):
            rows[(figure, *key)] = (bool(feasible), float(objective))
    return rows


def optimum_parts(folder: Path) -> dict[tuple, tuple[bool, float]]:
    """(task key,) -> (feasible, objective) of the ``optimal`` row of every part stored in ``folder/parts``.

    A run still in progress has parts but no CSVs yet; each layout appears once (a shared point is
    one part).
    """
    rows = {}
    for path in sorted((folder / "parts").glob("*.json")):
        part = json.loads(path.read_text())
        for row in part.get("rows", []):
            if row["method"] == "optimal":
                rows[(path.stem,)] = (bool(row["feasible"]), float(row["objective"]))
    return rows


def compare(base: dict[tuple, tuple[bool, float]], new: dict[tuple, tuple[bool, float]], tol: float) -> int:
    """Print the comparison; return the number of layouts where ``new`` falls short of ``base``."""
    keys = sorted(set(base) & set(new))
    only = len(set(base) ^ set(new))
    b_feas = np.array([base[k][0] for k in keys], dtype=bool)
    n_feas = np.array([new[k][0] for k in keys], dtype=bool)
    b_obj = np.array([base[k][1] for k in keys])
    n_obj = np.array([new[k][1] for k in keys])
    both = b_feas & n_feas
    rel = (n_obj[both] - b_obj[both]) / np.abs(b_obj[both])
    lost = b_feas & ~n_feas
    print(f"layouts compared: {len(keys)} (in one folder only: {only})")
    print(f"base feasible: {int(b_feas.sum())}; new feasible there too: {int(both.sum())}; lost: {int(lost.sum())}")
    print(f"new feasible where base is not: {int((n_feas & ~b_feas).sum())}")
    if rel.size:
        worst = int(np.argmin(rel))
        where = [k for k, m in zip(keys, both, strict=True) if m][worst]
        print(f"min relative objective difference (new - base) / base: {rel[worst]:.3e} at {where}")
        higher = rel > tol
        print(f"new higher by more than {tol:g} relative: {int(higher.sum())} layouts", end="")
        if higher.any():
            print(
                f" (median {np.median(rel[higher]):.3e}, max {rel[higher].max():.3e}, "
                f"max {10 * np.log10(1 + rel[higher].max()):.4f} dB)"
            )
        else:
            print()
        short = int((rel < -tol).sum())
    else:
        short = 0
    print(f"new lower by more than {tol:g} relative: {short} layouts")
    for k in [k for k, bad in zip(keys, lost, strict=True) if bad]:
        print(f"  infeasible where the base is feasible: {k}")
    return short + int(lost.sum())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--tol", type=float, default=1e-6, help="relative objective tolerance")
    ap.add_argument("--parts", action="store_true", help="read the stored parts (one per layout), not the CSVs")
    args = ap.parse_args()
    read = optimum_parts if args.parts else optimum_rows
    base, new = read(args.base), read(args.new)
    if not base or not new:
        print(f"no optimum rows in {args.base if not base else args.new}", file=sys.stderr)
        return 2
    return 1 if compare(base, new, args.tol) else 0


if __name__ == "__main__":
    sys.exit(main())
