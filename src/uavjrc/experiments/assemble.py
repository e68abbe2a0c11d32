"""Turn stored job payloads into the output tables, in an order fixed by the configuration alone.

Rows are sorted by (method in configuration order, point in sweep order,
seed), never by completion order, so the tables are the same for any number
of workers, either engine, and any interruption and resumption.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .definitions import OPTIMAL, ConvergenceTask, RunConfig, Sweep, Task

#: Columns of ``fig3.csv`` (per-iteration totals of the convergence run).
CONVERGENCE_COLUMNS = ("iteration", "eta_total", "eta_total_db", "rate_total_bps", "n_satisfied")
#: Columns of ``fig2.csv`` (one row per iteration and agent: UAV m or the FBS).
TRAJECTORY_COLUMNS = ("iteration", "agent", "x_m", "y_m", "h_m", "gamma")


def gap_db(reference: dict[str, Any] | None, row: dict[str, Any]) -> float | None:
    """10 log10(objective_optimal / objective_method) [dB], when both ends are feasible and positive."""
    if reference is None or not (reference["feasible"] and row["feasible"]):
        return None
    if not (reference["objective"] > 0 and row["objective"] > 0):
        return None
    return float(10.0 * math.log10(reference["objective"] / row["objective"]))


def task_rows(task: Task, payload: dict[str, Any]) -> list[dict[str, Any]]:
    """The table rows of one task: its point, seed and each method's figures, with the gap."""
    rows = payload["rows"]
    reference = next((r for r in rows if r["method"] == OPTIMAL), None)
    point = {"n_targets": task.n_targets, "p_total_w": task.p_total_w, "seed": task.seed}
    return [{**point, **row, "gap_db": gap_db(reference, row)} for row in rows]


def sweep_rows(config: RunConfig, sweep: Sweep, done: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every row of ``sweep``, sorted by (method, point, seed); raises ``KeyError`` if a task is missing."""
    rows = []
    for n, p in sweep.points:
        for seed in range(config.seeds):
            task = config.task(n, p, seed)
            rows += task_rows(task, done[task.key])
    order = {m: i for i, m in enumerate(config.all_methods)}
    point_index = {pt: i for i, pt in enumerate(sweep.points)}
    return sorted(rows, key=lambda r: (order[r["method"]], point_index[(r["n_targets"], r["p_total_w"])], r["seed"]))


def noise_rows(config: RunConfig, done: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every row of the noise sweep (Fig. 6), with its delta_0 [W/Hz], sorted by (method, level, seed)."""
    rows = []
    for level in config.noise_levels:
        for seed in range(config.seeds):
            task = config.noise_task(level, seed)
            rows += [{**row, "noise_psd_w_per_hz": level} for row in task_rows(task, done[task.key])]
    order = {m: i for i, m in enumerate(config.all_methods)}
    level_index = {level: i for i, level in enumerate(config.noise_levels)}
    return sorted(rows, key=lambda r: (order[r["method"]], level_index[r["noise_psd_w_per_hz"]], r["seed"]))


def convergence_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Per-iteration eta_t (linear and dB), R_t [bit/s] and satisfied UAVs of the convergence run."""
    hist = result["history"]
    eta = np.asarray(hist["eta_total"], dtype=float)
    with np.errstate(divide="ignore"):
        eta_db = 10.0 * np.log10(eta)
    return [
        {"iteration": k, "eta_total": eta[k], "eta_total_db": eta_db[k], "rate_total_bps": r, "n_satisfied": s}
        for k, (r, s) in enumerate(zip(hist["rate_total_bps"], hist["n_satisfied"], strict=True))
    ]


def trajectory_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Positions [m] (and gamma for UAVs) of every agent at every iteration; empty without a full history."""
    hist = result["history"]
    rows: list[dict[str, Any]] = []
    states = zip(hist.get("uavs", []), hist.get("gamma", []), hist.get("fbs", []), strict=True)
    for k, (uavs, gamma, fbs) in enumerate(states):
        for m, ((x, y, h), g) in enumerate(zip(uavs, gamma, strict=True)):
            rows.append({"iteration": k, "agent": f"uav{m}", "x_m": x, "y_m": y, "h_m": h, "gamma": g})
        rows.append({"iteration": k, "agent": "fbs", "x_m": fbs[0], "y_m": fbs[1], "h_m": fbs[2], "gamma": None})
    return rows


def convergence_result(done: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The stored result dictionary of the convergence run."""
    return done[ConvergenceTask().key]["result"]
