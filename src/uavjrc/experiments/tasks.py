"""The work of one job, as a pure function of the job (what every engine runs).

:func:`execute` takes a :class:`~.definitions.Task` or
:class:`~.definitions.ConvergenceTask` and returns a JSON-ready payload. It
reads nothing but its argument and the installed code, so the payload (bar
the measured ``elapsed_s``) is the same on any worker, in any order. The
payload carries the worker's :func:`code_fingerprint`, so that a Dask worker
running other code or other numerics is caught instead of mixed in.
"""

from __future__ import annotations

import hashlib
import platform
import sys
import time
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ..core.channel import make_channel
from ..scenario.layouts import layout_scenario
from ..scenario.result import SolveResult, to_db
from ..scenario.scenario import Scenario
from ..solvers import solve, solve_batch
from ..solvers.optimal import Optimal
from .definitions import Batch, ConvergenceTask, Job, Task

#: Modules that only present or schedule results; editing them cannot change a number.
_PRESENTATION = {"__main__.py", "formats/plotting.py"}
#: Packages that only present results (the command line); editing them cannot change a number.
_PRESENTATION_PACKAGES = {"cli"}  # the command line and its progress bar
#: The one experiment module that shapes the numbers (how a task builds its scenario and calls
#: the solvers); the grid itself is recorded in the configuration, not fingerprinted.
_EXPERIMENT_CORE = {"tasks.py"}
_NUMERIC_PACKAGES = ("numpy", "scipy", "casadi")  # casadi ships the IPOPT the optimum runs on


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 over the model/solver sources and the numeric library versions.

    Two processes with the same fingerprint compute the same floats for the
    same task; parts from a different fingerprint are never mixed.
    """
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if rel.as_posix() in _PRESENTATION or rel.parts[0] in _PRESENTATION_PACKAGES:
            continue
        if rel.parts[0] == "experiments" and rel.name not in _EXPERIMENT_CORE:
            continue
        digest.update(str(rel.as_posix()).encode() + b"\0" + path.read_bytes() + b"\0")
    versions = [f"python={sys.version_info.major}.{sys.version_info.minor}", f"machine={platform.machine()}"]
    versions += [f"{name}={metadata.version(name)}" for name in _NUMERIC_PACKAGES]
    digest.update("\n".join(versions).encode())
    return digest.hexdigest()


def method_row(result: SolveResult, elapsed_s: float) -> dict[str, Any]:
    """The per-method figures a sweep keeps (SI units; eta in dB).

    Parameters
    ----------
    result : SolveResult
        A solver's answer.
    elapsed_s : float
        Wall time of the :func:`uavjrc.solve` call [s].
    """
    return {
        "method": result.method,
        "status": result.status,
        "feasible": bool(result.feasible),
        "iterations": int(result.iterations),
        "eta_total_db": float(result.eta_total_db),
        "min_snr_db": least_snr_db(result),
        "rate_total_bps": float(result.rate_total_bps),
        "objective": float(result.objective),
        "n_rate_satisfied": int(result.evaluation.n_rate_satisfied),
        "elapsed_s": float(elapsed_s),
    }


def least_snr_db(result: SolveResult) -> float:
    """The least per-victim radar SNR 10 log10(min_m eta_m) [dB] of an answer (the fairness view)."""
    return to_db(float(np.min(result.evaluation.radar_snr)))


def run_task(task: Task) -> dict[str, Any]:
    """Solve layout ``seed`` at the task's point with each of its methods (default options)."""
    return run_batch(Batch((task,)))["parts"][0]


def run_batch(batch: Batch) -> dict[str, Any]:
    """Solve every layout of ``batch`` with each method: the heuristics batched, the optimum layout by layout.

    Returns ``{"kind": "batch", "parts": [payload, ...]}``, one payload per
    task, each exactly what that task alone would give (apart from
    ``elapsed_s``, which for a batched method is the batch's time shared equally).
    """
    tasks = batch.tasks
    scenarios = [layout_scenario(t.layouts, t.n_targets, t.seed).with_params(**t.scenario_params) for t in tasks]
    results: list[dict[str, SolveResult]] = [{} for _ in tasks]
    for method in tasks[0].methods:
        if method == Optimal.name:
            answers = [_timed_optimum(s, done) for s, done in zip(scenarios, results, strict=True)]
        else:
            answers = solve_batch(scenarios, method)
        for done, answer in zip(results, answers, strict=True):
            done[method] = answer
    code = code_fingerprint()
    parts = [
        {"task": t.to_dict(), "code": code, "rows": [method_row(r, r.elapsed_s) for r in done.values()]}
        for t, done in zip(tasks, results, strict=True)
    ]
    return {"kind": "batch", "parts": parts}


def _timed_optimum(scenario: Scenario, done: dict[str, SolveResult]) -> SolveResult:
    """The optimum seeded with the answers ``done``; its ``elapsed_s`` is the wall time of this call.

    The seed methods are deterministic, so reusing their answers gives the
    optimum they would give if run again, without the repeated work (its
    ``elapsed_s`` then excludes them: they have rows of their own).
    """
    start = time.perf_counter()
    opts = Optimal.Options.parse({})
    warm = {m: done[m] for m in opts.seed_methods if m in done}
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # as solve() does
        result = Optimal(scenario, opts, make_channel(None), warm_starts=warm).run()
    result.elapsed_s = time.perf_counter() - start
    return result


def run_convergence(task: ConvergenceTask) -> dict[str, Any]:
    """The Figs. 2-3 run: the demo scenario with the full per-iteration history."""
    result = solve(Scenario.demo(), task.method)
    return {"task": task.to_dict(), "code": code_fingerprint(), "result": result.to_dict()}


def execute(job: Job | Batch) -> dict[str, Any]:
    """Run any job; the one function every engine maps over the jobs."""
    if isinstance(job, ConvergenceTask):
        return run_convergence(job)
    if isinstance(job, Batch):
        return run_batch(job)
    return run_task(job)
