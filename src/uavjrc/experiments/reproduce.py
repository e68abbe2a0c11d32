"""``uavjrc reproduce``: run the paper's evaluation into a folder, resumably, on any engine.

The layers meet here and nowhere else: :mod:`.definitions` says what to
compute, :mod:`.engine` runs :func:`.tasks.execute` over it, :mod:`.storage`
keeps each answer as it arrives, :mod:`.assemble` builds the tables,
:mod:`.report` and :mod:`.markdown` judge the claims, and
:mod:`uavjrc.formats.plotting` draws the figures.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.params import Params
from ..core.util import atomic_write_bytes, atomic_write_text
from ..formats import plotting
from ..formats.view import view_html
from ..scenario.result import SolveResult
from ..solvers import methods as available_methods
from .assemble import (
    CONVERGENCE_COLUMNS,
    TRAJECTORY_COLUMNS,
    convergence_result,
    convergence_rows,
    noise_rows,
    sweep_rows,
    trajectory_rows,
)
from .definitions import POWER_SWEEP_TARGETS, Batch, ConvergenceTask, Job, RunConfig, Task, batched, make_config
from .engine import Engine, open_engine, progress_bar
from .fairness import fairness_figure
from .figures import sweep_figure
from .markdown import FIGURES, render_report
from .report import Claim, SweepData, evaluate_claims, verdict_table
from .storage import PART_FORMAT, RunStore, dumps, part_problem
from .table import NOISE_COLUMNS, SWEEP_COLUMNS, Table, to_csv_text
from .tasks import code_fingerprint, execute

#: The convergence run of Fig. 2 as an interactive page (uavjrc.formats.view).
TRAJECTORIES_HTML = "fig2_trajectories.html"


def reproduce(
    out_dir: Path,
    quick: bool = False,
    seeds: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    include_optimal: bool | None = None,
    *,
    methods: Sequence[str] | None = None,
    targets: Sequence[int] | None = None,
    powers_w: Sequence[float] | None = None,
    power_n_targets: int = POWER_SWEEP_TARGETS,
    progress: bool | None = None,
    fresh: bool = False,
    only: Sequence[str] | None = None,
    layouts: str = "uniform",
) -> str:
    """Run (or resume) the evaluation of docs/reference.md §6 and write figures, tables and report.

    Parameters
    ----------
    out_dir : Path
        Output folder; a run killed at any point resumes from the parts stored here.
    quick : bool
        10 layouts per point instead of 100, and no optimum unless ``include_optimal`` is true.
    seeds : int, optional
        Layouts per point (overrides ``quick``'s choice).
    workers : int, optional
        Local worker processes (default: all cores; 1 runs in this process).
    scheduler : str, optional
        Address of a running Dask scheduler; the same jobs then run on its workers.
    include_optimal : bool, optional
        Run the centralised optimum where N <= 20 (default: yes, except for ``quick``).
    methods : sequence of str, optional
        Compared methods (default djrc, froc, orfc).
    targets, powers_w : sequence, optional
        Smaller or other grids for Fig. 4 (N) and Fig. 5 (p_t [W]), e.g. for tests.
    power_n_targets : int
        N held fixed along Fig. 5 (the paper's 10).
    progress : bool, optional
        Force the progress bar on or off (default: on when stderr is a terminal).
    fresh : bool
        Discard the parts already in ``out_dir`` (e.g. of another configuration or older code) and start again.
    only : sequence of str, optional
        Compute and write only these parts: ``fig2``, ``fig3``, ``fig4``, ``fig5``, ``noise`` (default: all).
    layouts : str
        ``uniform`` (the paper's layouts, the default) or ``clustered`` (:mod:`uavjrc.scenario.layouts`).

    Returns
    -------
    str
        A short summary: what was written, how long it took, and the claims' verdicts.

    Raises
    ------
    InputError
        Bad options, a method that is not installed, or a folder holding
        another configuration's parts.
    """
    config = make_config(
        quick=quick,
        seeds=seeds,
        include_optimal=include_optimal,
        methods=methods,
        targets=targets,
        powers_w=powers_w,
        power_n_targets=power_n_targets,
        only=only,
        layouts=layouts,
    )
    _check_methods(config)
    code = code_fingerprint()
    store = RunStore(Path(out_dir), output_names(config))
    # The engine first: an unreachable scheduler must fail before anything is written.
    with open_engine(workers, scheduler) as engine, store.session(_record(config, code), fresh):
        jobs = config.jobs()
        done, discarded = store.load(jobs, code)
        resumed = len(done)
        start = time.perf_counter()
        _compute(engine, store, jobs, done, code, scheduler=scheduler, progress=progress)
        compute_s = time.perf_counter() - start
        claims = write_outputs(store.root, config, done)
        session = {
            "jobs": len(jobs),
            "resumed": resumed,
            "computed": len(jobs) - resumed,
            "discarded_invalid_parts": discarded,
            "compute_s": compute_s,
            "engine": engine.description,
        }
        _write_run_log(store.root, config, session)
    return _summary(store.root, config, session, claims)


def _check_methods(config: RunConfig) -> None:
    installed = set(available_methods())
    missing = [m for m in config.all_methods if m not in installed]
    if missing:
        raise InputError(
            f"method {', '.join(missing)} is not available (installed: {', '.join(sorted(installed))})", "--methods"
        )


def _record(config: RunConfig, code: str) -> dict[str, Any]:
    """What ``config.json`` holds: the configuration and the code that computes the numbers."""
    return {"format": PART_FORMAT, "run": config.to_dict(), "code": code}


def _compute(
    engine: Engine,
    store: RunStore,
    jobs: Sequence[Job],
    done: dict[str, dict[str, Any]],
    code: str,
    *,
    scheduler: str | None,
    progress: bool | None,
) -> None:
    """Run every job without a valid part, in batches of one point, longest first, storing each answer as it arrives."""
    pending = [j for j in jobs if j.key not in done]
    work: list[Job | Batch] = [j for j in pending if isinstance(j, ConvergenceTask)]
    work += batched([j for j in pending if isinstance(j, Task)])
    work.sort(key=lambda j: -j.cost)  # stable: ties keep grid order
    bar = progress_bar(len(jobs), len(done), "reproduce", progress)

    def store_part(job: Job, payload: Any) -> None:
        problem = part_problem(payload, job, code) if isinstance(payload, dict) else "is not a JSON object"
        if problem is not None:
            raise InputError(
                f"a worker's answer to {job.key} {problem}; install the same uavjrc, numpy and scipy on every worker",
                scheduler or "worker",
            )
        store.save(job, payload)
        done[job.key] = payload
        bar.update()

    def on_result(job: Job | Batch, payload: Any) -> None:
        if not isinstance(job, Batch):
            store_part(job, payload)
            return
        parts = payload.get("parts") if isinstance(payload, dict) else None
        if not isinstance(parts, list) or len(parts) != len(job.tasks):
            raise InputError(f"a worker's answer to {job.key} does not hold one part per layout", scheduler or "worker")
        for task, part in zip(job.tasks, parts, strict=True):
            store_part(task, part)

    with bar:
        engine.run(execute, work, on_result, key=lambda j: j.key)


def output_names(config: RunConfig) -> list[str]:
    """Every file :func:`write_outputs` and the run log write into the folder."""
    csvs = [f"{sweep.figure}.csv" for sweep in config.sweeps()] + ["fig3.csv", "fig2.csv", "fig6.csv"]
    texts = ["report.md", "timing.md", "verdicts.md", "run.json", TRAJECTORIES_HTML]
    return [*dict.fromkeys([*csvs, *FIGURES.values(), *texts])]


def write_outputs(root: Path, config: RunConfig, done: dict[str, dict[str, Any]]) -> list[Claim]:
    """Write the CSVs, figures and ``report.md`` of the chosen parts from the stored answers; return the claims.

    The report and figures are computed from the CSV text itself, so they
    follow from the files a reader can check.
    """
    sweeps: dict[str, SweepData] = {}
    for sweep in config.chosen_sweeps():
        text = to_csv_text(sweep_rows(config, sweep, done), SWEEP_COLUMNS)
        atomic_write_text(root / f"{sweep.figure}.csv", text)
        sweeps[sweep.name] = SweepData(sweep, Table.from_csv_text(text))
    noise = None
    if "noise" in config.parts:
        text = to_csv_text(noise_rows(config, done), NOISE_COLUMNS)
        atomic_write_text(root / "fig6.csv", text)
        noise = SweepData(config.noise_sweep(), Table.from_csv_text(text, NOISE_COLUMNS))
    conv, conv_rows, info = None, None, None
    if {"fig2", "fig3"} & set(config.parts):
        result_dict = convergence_result(done)
        conv = SolveResult.from_dict(result_dict)
        conv_rows = convergence_rows(result_dict)
        if "fig3" in config.parts:
            atomic_write_text(root / "fig3.csv", to_csv_text(conv_rows, CONVERGENCE_COLUMNS))
        if "fig2" in config.parts:
            atomic_write_text(root / "fig2.csv", to_csv_text(trajectory_rows(result_dict), TRAJECTORY_COLUMNS))
        info = {k: result_dict[k] for k in ("method", "status", "iterations", "feasible", "message")}
        info["n_uavs"] = len(result_dict["uavs"])
    _write_figures(root, config, conv, [*sweeps.values(), *([noise] if noise else [])])
    targets, power = sweeps.get("targets"), sweeps.get("power")
    claims = evaluate_claims(targets, power) if targets and power else []
    report = render_report(config, targets, power, claims, conv_rows, info, noise)
    atomic_write_text(root / "report.md", report)
    atomic_write_text(root / "timing.md", timing_report([*sweeps.values(), *([noise] if noise else [])]))
    if claims:
        atomic_write_text(root / "verdicts.md", verdict_table(claims) + "\n")
    return claims


def _write_figures(root: Path, config: RunConfig, conv: SolveResult | None, sweeps: Sequence[SweepData]) -> None:
    figures = {}
    if conv is not None and "fig2" in config.parts:
        figures[FIGURES["trajectories"]] = plotting.trajectories_figure(conv)
    if conv is not None and "fig3" in config.parts:
        figures[FIGURES["convergence"]] = plotting.convergence_figure(conv)
    titles = {
        "targets": f"$p_t$ = {config.default_power_w:g} W",
        "power": f"N = {config.power_n_targets}",
        "noise": f"N = {config.noise_n_targets}, $p_t$ = {config.default_power_w:g} W",
    }
    for data in sweeps:
        full_title = f"{data.sweep.figure_name}: {titles[data.sweep.name]}, {config.seeds} layouts per point"
        figures[FIGURES[data.sweep.name]] = sweep_figure(
            data.table,
            data.sweep.x_column,
            data.sweep.x_label,
            config.all_methods,
            full_title,
            Params().rate_min_bps,
            log_x=data.sweep.name == "noise",
        )
        if data.sweep.name == "targets":
            figures[FIGURES["fairness"]] = fairness_figure(
                data.table, data.sweep.x_column, data.sweep.x_label, config.all_methods, full_title
            )
    for name, fig in figures.items():
        atomic_write_bytes(root / name, plotting.save_png(fig))
    if conv is not None and "fig2" in config.parts:  # the same run, to explore in a browser
        atomic_write_text(root / TRAJECTORIES_HTML, view_html(conv))


def timing_report(sweeps: Sequence[SweepData]) -> str:
    """Solve times per method and point (these vary from run to run, unlike ``report.md``)."""
    lines = [
        "# Solve times",
        "",
        "Wall time per layout [s] on the worker that ran it (varies between runs and machines). A method solved "
        "in batches (`solve_batch`: every built-in one but the optimum) shares its batch's time equally among "
        "the batch's layouts, so its per-layout median and maximum are batch averages; the totals are exact.",
        "",
        "| sweep | point | method | mean [s] | median [s] | max [s] | total [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    totals: dict[str, float] = {}
    for data in sweeps:
        table, col = data.table, data.sweep.x_column
        for x in np.unique(table[col]).astype(float):
            for m in table.methods():
                t = table["elapsed_s"][(table["method"] == m) & (table[col] == x)]
                if t.size:
                    totals[m] = totals.get(m, 0.0) + float(t.sum())
                    lines.append(
                        f"| {data.sweep.figure_name} | {x:g} | {m} | {t.mean():.4f} | {np.median(t):.4f} "
                        f"| {t.max():.4f} | {t.sum():.2f} |"
                    )
    lines += ["", "Total solve time per method over both sweeps (the shared point counted twice):", ""]
    lines += [f"- {m}: {total:.1f} s" for m, total in sorted(totals.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines) + "\n"


def _write_run_log(root: Path, config: RunConfig, session: dict[str, Any]) -> None:
    log = {"config": config.to_dict(), "session": session, "python": platform.python_version()}
    atomic_write_text(root / "run.json", dumps(log) + "\n")


def _summary(root: Path, config: RunConfig, session: dict[str, Any], claims: Sequence[Claim]) -> str:
    lines = [
        f"wrote {root}/: report.md and the figures and CSVs of {', '.join(config.parts)}",
        f"{session['jobs']} jobs ({session['computed']} computed in {session['compute_s']:.1f} s on "
        f"{session['engine']}, {session['resumed']} resumed), {config.seeds} layouts per point",
    ]
    lines += [f"  {c.verdict:>14}: {c.statement}" for c in claims]
    return "\n".join(lines)
