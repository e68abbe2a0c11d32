"""The paper's evaluation pipeline: grid, engines, storage, resumption and the claim checks."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uavjrc import InputError, Scenario, methods, solve
from uavjrc.cli import main
from uavjrc.experiments import reproduce as reproduce_module
from uavjrc.experiments.definitions import Batch, ConvergenceTask, Sweep, Task, batched, make_config
from uavjrc.experiments.engine import JobError, run_jobs
from uavjrc.experiments.report import FAILS, HOLDS, PARTLY, UNTESTED, SweepData, evaluate_claims
from uavjrc.experiments.reproduce import reproduce
from uavjrc.experiments.stats import mean_ci, summarise, wilson_interval
from uavjrc.experiments.storage import part_problem
from uavjrc.experiments.table import SWEEP_COLUMNS, Table, to_csv_text
from uavjrc.experiments.tasks import code_fingerprint, execute, method_row

#: The compared methods that are installed (DJRC always; FROC/ORFC once they exist).
METHODS = [m for m in ("djrc", "froc", "orfc") if m in methods()]
#: A tiny grid: 2 + 2 points, 2 seeds, N = 4 on the power sweep to keep it fast.
SMALL = {
    "seeds": 2,
    "methods": METHODS,
    "targets": [2, 4],
    "powers_w": [20.0, 30.0],
    "power_n_targets": 4,
    "only": ["fig2", "fig3", "fig4", "fig5"],  # the noise sweep (N = 10) has its own test
}
OUTPUTS = (
    "fig2_trajectories.png",
    "fig2_trajectories.html",
    "fig3_convergence.png",
    "fig4_targets.png",
    "fig5_power.png",
    "fig2.csv",
    "fig3.csv",
    "fig4.csv",
    "fig5.csv",
    "report.md",
    "config.json",
)


def deterministic_files(root: Path) -> dict[str, str]:
    """Every reproducible output: CSVs without the timing column, and the report."""
    out = {}
    for name in ("fig4.csv", "fig5.csv"):
        rows = list(csv.DictReader(io.StringIO((root / name).read_text())))
        out[name] = json.dumps([{k: v for k, v in r.items() if k != "elapsed_s"} for r in rows])
    for name in ("fig2.csv", "fig3.csv", "report.md", "config.json"):
        out[name] = (root / name).read_text()
    return out


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    reproduce(out, workers=1, include_optimal=False, **SMALL)
    return out


# --- end to end -------------------------------------------------------------------------


def test_small_run_writes_every_output(serial_run: Path) -> None:
    for name in OUTPUTS:
        assert (serial_run / name).stat().st_size > 0, name
    assert (serial_run / "fig4_targets.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (serial_run / "report.md").read_text()
    for name in ("fig2_trajectories.png", "fig3_convergence.png", "fig4_targets.png", "fig5_power.png"):
        assert f"]({name})" in report
    assert "## The paper's claims" in report


def test_sweep_csv_has_one_row_per_method_point_seed_in_fixed_order(serial_run: Path) -> None:
    for name, column, points in (("fig4.csv", "n_targets", [2, 4]), ("fig5.csv", "p_total_w", [20.0, 30.0])):
        table = Table.from_csv_text((serial_run / name).read_text())
        assert len(table) == len(METHODS) * 2 * 2
        keys = [(METHODS.index(m), x, s) for m, x, s in zip(table["method"], table[column], table["seed"], strict=True)]
        assert keys == sorted(keys)
        assert sorted(set(table[column].tolist())) == points
        assert set(table["status"]) <= {"converged", "infeasible", "max_iter"}
        assert np.all(np.isnan(table["gap_db"]))  # no optimum in this run
    header = (serial_run / "fig4.csv").read_text().splitlines()[0].split(",")
    assert header == list(SWEEP_COLUMNS)


def test_csv_numbers_are_exactly_what_solve_returns(serial_run: Path) -> None:
    rows = list(csv.DictReader(io.StringIO((serial_run / "fig5.csv").read_text())))
    row = next(r for r in rows if r["method"] == METHODS[-1] and r["seed"] == "1" and r["p_total_w"] == "20.0")
    result = solve(Scenario.random(4, 1).with_params(p_total_w=20.0), METHODS[-1])
    assert row["eta_total_db"] == repr(result.eta_total_db)
    assert row["rate_total_bps"] == repr(result.rate_total_bps)
    assert row["objective"] == repr(result.objective)
    assert row["feasible"] == str(result.feasible)
    assert int(row["iterations"]) == result.iterations


def test_convergence_csv_follows_the_demo_history(serial_run: Path) -> None:
    result = solve(Scenario.demo(), "djrc")
    rows = list(csv.DictReader(io.StringIO((serial_run / "fig3.csv").read_text())))
    assert len(rows) == len(result.history)
    assert [float(r["rate_total_bps"]) for r in rows] == result.history.rate_total_bps
    traj = list(csv.DictReader(io.StringIO((serial_run / "fig2.csv").read_text())))
    assert len(traj) == len(result.history) * (len(result.uavs) + 1)
    last_fbs = [r for r in traj if r["agent"] == "fbs"][-1]
    assert [float(last_fbs[k]) for k in ("x_m", "y_m", "h_m")] == result.fbs.tolist()


def test_two_workers_give_identical_files(serial_run: Path, tmp_path: Path) -> None:
    reproduce(tmp_path, workers=2, include_optimal=False, **SMALL)
    assert deterministic_files(tmp_path) == deterministic_files(serial_run)
    # The figures are drawn from identical tables, so they are identical bytes too.
    assert (tmp_path / "fig4_targets.png").read_bytes() == (serial_run / "fig4_targets.png").read_bytes()


def test_dask_cluster_gives_identical_files(serial_run: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        summary = reproduce(tmp_path, scheduler=cluster.scheduler_address, include_optimal=False, **SMALL)
    assert "Dask cluster" in summary
    assert deterministic_files(tmp_path) == deterministic_files(serial_run)


def test_with_the_optimum_gaps_are_filled(tmp_path: Path) -> None:
    if "optimal" not in methods():
        pytest.skip("the optimal method is not installed")
    reproduce(
        tmp_path,
        workers=1,
        include_optimal=True,
        seeds=2,
        methods=METHODS,
        targets=[2],
        powers_w=[30.0],
        power_n_targets=2,
        only=["fig2", "fig3", "fig4", "fig5"],
    )
    table = Table.from_csv_text((tmp_path / "fig4.csv").read_text())
    assert "optimal" in table.methods()
    optimal = table.where(table["method"] == "optimal")
    both = (table["method"] != "optimal") & table["feasible"]
    for row_seed, gap in zip(table["seed"][both], table["gap_db"][both], strict=True):
        ok = bool(optimal["feasible"][optimal["seed"] == row_seed][0])
        assert math.isfinite(gap) == ok
    assert "## Optimality gap" in (tmp_path / "report.md").read_text()


# --- resumption and configuration -------------------------------------------------------


def test_resume_recomputes_only_missing_or_broken_parts(
    serial_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    shutil.copytree(serial_run, out)
    parts = sorted((out / "parts").glob("n*.json"))
    parts[0].unlink()  # never finished
    parts[1].write_text(parts[1].read_text()[:100])  # half-written by a non-atomic writer
    payload = json.loads(parts[2].read_text())
    payload["rows"][0]["eta_total_db"] = "high"  # tampered with
    parts[2].write_text(json.dumps(payload))
    (out / "parts" / f".{parts[3].name}.abc.tmp").write_text("{")  # a killed atomic write
    calls: list[str] = []

    def counting(job):
        calls.extend(t.key for t in getattr(job, "tasks", (job,)))  # a batch runs several layouts
        return execute(job)

    monkeypatch.setattr(reproduce_module, "execute", counting)
    summary = reproduce(out, workers=1, include_optimal=False, **SMALL)
    assert sorted(calls) == sorted(p.stem for p in parts[:3])
    assert f"{len(calls)} computed" in summary
    assert not list((out / "parts").glob(".*.tmp"))
    assert deterministic_files(out) == deterministic_files(serial_run)


def test_a_different_configuration_is_refused(serial_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    shutil.copytree(serial_run, out)
    with pytest.raises(InputError, match="seeds: 2 recorded, 3 asked"):
        reproduce(out, workers=1, include_optimal=False, **{**SMALL, "seeds": 3})
    with pytest.raises(InputError, match="include_optimal"):
        reproduce(out, workers=1, include_optimal=True, **SMALL)
    assert json.loads((out / "config.json").read_text())["run"]["seeds"] == 2  # a refusal changes nothing
    summary = reproduce(out, workers=1, include_optimal=False, fresh=True, **{**SMALL, "seeds": 1})
    assert "0 resumed" in summary and json.loads((out / "config.json").read_text())["run"]["seeds"] == 1
    assert len(list((out / "parts").glob("n*.json"))) == 3  # 3 distinct points (N=4, 30 W is shared), 1 seed


def test_cli_refuses_a_mixed_folder_with_exit_2(serial_run: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    shutil.copytree(serial_run, out)
    args = [
        "reproduce",
        "--out",
        str(out),
        "--seeds",
        "3",
        "--no-optimal",
        "--methods",
        ",".join(METHODS),
        "--targets",
        "2,4",
        "--powers",
        "20,30",
        "--workers",
        "1",
    ]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "config.json" in err and "seeds" in err


def test_cli_rejects_bad_grid_and_unknown_method(tmp_path: Path, capsys) -> None:
    assert main(["reproduce", "--out", str(tmp_path / "a"), "--targets", "2,x"]) == 2
    assert "--targets" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(tmp_path / "b"), "--methods", "djrc,nope"]) == 2
    assert "nope" in capsys.readouterr().err
    assert not (tmp_path / "b" / "parts").exists() or not list((tmp_path / "b" / "parts").iterdir())


def _cli(out: Path, workers: int) -> list[str]:
    return [
        sys.executable,
        "-m",
        "uavjrc",
        "reproduce",
        "--out",
        str(out),
        "--seeds",
        "25",
        "--no-optimal",
        "--methods",
        "djrc",
        "--targets",
        "2,4,6",
        "--powers",
        "30",
        "--workers",
        str(workers),
    ]


def test_kill_9_and_resume_ends_like_an_uninterrupted_run(tmp_path: Path) -> None:
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    proc = subprocess.Popen(_cli(killed, 2), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 60
    while len(list((killed / "parts").glob("n*.json"))) < 8 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its pool workers, mid-run
    proc.wait()
    proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    n_before = len(list((killed / "parts").glob("n*.json")))
    assert 8 <= n_before < 100, "the run must be killed part-way"
    assert not (killed / "report.md").exists()
    n_resumed = n_before + (killed / "parts" / "convergence.json").exists()  # before the rerun writes it
    rerun = subprocess.run(_cli(killed, 1), capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{n_resumed} resumed" in rerun.stdout, (n_before, rerun.stdout)
    subprocess.run(_cli(clean, 1), check=True, capture_output=True, timeout=120)
    assert deterministic_files(killed) == deterministic_files(clean)


# --- pieces -----------------------------------------------------------------------------


def test_config_defaults_and_grid() -> None:
    full, quick = make_config(), make_config(quick=True)
    assert (full.seeds, full.include_optimal) == (100, True)
    assert (quick.seeds, quick.include_optimal) == (10, False)
    assert make_config(quick=True, seeds=3, include_optimal=True).include_optimal
    assert full.targets == tuple(range(2, 21, 2)) and full.powers_w == tuple(float(p) for p in range(5, 51, 5))
    tasks = full.tasks()
    # 10 + 10 points sharing (N=10, p=30 W): 19 distinct points; the noise sweep adds 3 levels (Table I's is shared)
    assert len(tasks) == (19 + 3) * 100 and len({t.key for t in tasks}) == len(tasks)
    assert all(("optimal" in t.methods) == (t.n_targets <= 20) for t in tasks)  # every N of Fig. 4
    for bad in ({"seeds": 0}, {"targets": [0]}, {"powers_w": [-1.0]}, {"methods": []}, {"methods": ["optimal"]}):
        with pytest.raises(InputError):
            make_config(**bad)


def test_tasks_are_pure_apart_from_timing() -> None:
    task = Task(3, 25.0, 7, tuple(METHODS))
    a, b = execute(task), execute(task)
    strip = [{k: v for k, v in r.items() if k != "elapsed_s"} for r in a["rows"]]
    assert strip == [{k: v for k, v in r.items() if k != "elapsed_s"} for r in b["rows"]]
    assert part_problem(a, task, code_fingerprint()) is None


def _untimed(payload: dict) -> dict:
    return {**payload, "rows": [{k: v for k, v in r.items() if k != "elapsed_s"} for r in payload["rows"]]}


def test_a_batch_gives_each_layout_the_rows_of_plain_solves() -> None:
    methods_run = (*METHODS, "djrc+", "optimal")
    tasks = [Task(4, 25.0, seed, methods_run) for seed in range(3)]
    together = execute(Batch(tuple(tasks)))["parts"]
    for task, part in zip(tasks, together, strict=True):
        scenario = Scenario.random(4, task.seed).with_params(p_total_w=25.0)
        alone = [method_row(solve(scenario, m), 0.0) for m in methods_run]  # the optimum solves its seeds again
        assert _untimed(part)["rows"] == _untimed({"rows": alone})["rows"]
        assert part["task"] == task.to_dict()


def test_batches_hold_one_point_each_in_order() -> None:
    tasks = [Task(n, 30.0, s, ("djrc",)) for s in range(5) for n in (2, 4)]
    batches = batched(tasks, size=2)
    assert [[t.key for t in b.tasks] for b in batches] == [
        ["n02-p30-s0000", "n02-p30-s0001"],
        ["n02-p30-s0002", "n02-p30-s0003"],
        ["n02-p30-s0004"],
        ["n04-p30-s0000", "n04-p30-s0001"],
        ["n04-p30-s0002", "n04-p30-s0003"],
        ["n04-p30-s0004"],
    ]
    assert batches[0].key == "n02-p30-s0000..s0001"


def test_part_validation_rejects_wrong_or_damaged_parts() -> None:
    task = Task(2, 30.0, 0, ("djrc",))
    good = execute(task)
    code = code_fingerprint()
    assert part_problem(good, Task(2, 30.0, 1, ("djrc",)), code) == "answers another task"
    assert part_problem(good, task, "other") is not None
    for field, value in (("feasible", 1), ("iterations", 3.0), ("eta_total_db", None), ("method", "froc")):
        bad = json.loads(json.dumps(good))
        bad["rows"][0][field] = value
        assert part_problem(bad, task, code) is not None, field
    conv = execute(ConvergenceTask())
    assert part_problem(conv, ConvergenceTask(), code) is None
    assert part_problem({**conv, "result": {}}, ConvergenceTask(), code) is not None


def test_engines_report_the_failing_job() -> None:
    got: dict[float, float] = {}
    run_jobs(math.sqrt, [4.0, 9.0], lambda j, v: got.__setitem__(j, v), workers=2, key=repr)
    assert got == {4.0: 2.0, 9.0: 3.0}
    for workers in (1, 2):
        with pytest.raises(JobError, match=r"job -1\.0 failed"):
            run_jobs(math.sqrt, [4.0, -1.0], lambda j, v: None, workers=workers, key=repr)


def test_mean_ci_and_wilson_interval() -> None:
    mean, half = mean_ci(np.array([1.0, 2.0, 3.0, 4.0]))
    assert mean == 2.5 and half == pytest.approx(3.182446305 * np.std([1, 2, 3, 4], ddof=1) / 2, rel=1e-9)
    assert math.isnan(mean_ci(np.array([5.0]))[1])
    assert wilson_interval(5, 10) == pytest.approx((0.2365931, 0.7634069), abs=1e-6)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775328, abs=1e-6)


def test_table_round_trips_floats_exactly() -> None:
    row = {
        "method": "djrc",
        "n_targets": 3,
        "p_total_w": 30.0,
        "seed": 1,
        "status": "converged",
        "feasible": True,
        "iterations": 5,
        "eta_total_db": 0.1 + 0.2,
        "rate_total_bps": 1 / 3,
        "objective": 1e-300,
        "n_rate_satisfied": 3,
        "gap_db": None,
        "elapsed_s": 0.5,
    }
    table = Table.from_csv_text(to_csv_text([row], SWEEP_COLUMNS))
    assert table["eta_total_db"][0] == 0.1 + 0.2 and table["rate_total_bps"][0] == 1 / 3
    assert table["objective"][0] == 1e-300 and math.isnan(table["gap_db"][0]) and table["feasible"][0]


# --- claims on a synthetic table --------------------------------------------------------


def synthetic(
    x_column: str,
    xs: list[float],
    eta: dict[str, list[float]],
    rate: dict[str, list[float]],
    feasible: dict[str, list[bool]] | None = None,
    seeds: int = 3,
) -> SweepData:
    """A sweep table with given per-point values (plus a tiny seed-to-seed spread)."""
    rows = []
    for method in eta:
        for i, x in enumerate(xs):
            for seed in range(seeds):
                ok = True if feasible is None else feasible[method][i]
                n = int(x) if x_column == "n_targets" else 4
                rows.append(
                    {
                        "method": method,
                        "n_targets": n,
                        "p_total_w": x if x_column == "p_total_w" else 30.0,
                        "seed": seed,
                        "status": "converged" if ok else "infeasible",
                        "feasible": ok,
                        "iterations": 1,
                        "eta_total_db": eta[method][i] + 0.01 * seed,
                        "rate_total_bps": rate[method][i] + seed,
                        "objective": 1.0,
                        "n_rate_satisfied": n if ok else n - 1,
                        "gap_db": None,
                        "elapsed_s": 0.0,
                    }
                )
    points = tuple((int(x), 30.0) if x_column == "n_targets" else (4, x) for x in xs)
    sweep = Sweep("targets" if x_column == "n_targets" else "power", "fig4", x_column, x_column, points)
    return SweepData(sweep, Table.from_rows(rows))


PAPER_LIKE = {
    "targets": ([2.0, 4.0, 6.0], {"djrc": [30, 28, 26], "froc": [10, 9, 8], "orfc": [20, 18, 16]}),
    "power": ([10.0, 20.0, 30.0], {"djrc": [20, 24, 28], "froc": [5, 7, 9], "orfc": [12, 15, 18]}),
}
RATES = {"djrc": [1e6, 1e6, 1e6], "froc": [9e6, 9e6, 9e6], "orfc": [2e6, 2e6, 2e6]}


def paper_like(eta_changes: dict | None = None, feasible: dict | None = None) -> tuple[SweepData, SweepData]:
    out = []
    for name, column in (("targets", "n_targets"), ("power", "p_total_w")):
        xs, eta = PAPER_LIKE[name]
        eta = {m: [float(v) for v in vals] for m, vals in eta.items()}
        for (sweep, method, i), value in (eta_changes or {}).items():
            if sweep == name:
                eta[method][i] = value
        out.append(synthetic(column, xs, eta, RATES, feasible if name == "targets" else None))
    return out[0], out[1]


def test_every_claim_holds_on_a_table_built_to_satisfy_them() -> None:
    claims = evaluate_claims(*paper_like())
    assert [c.verdict for c in claims] == [HOLDS] * 5


def test_a_violated_claim_is_reported_with_its_numbers() -> None:
    # ORFC above DJRC at N = 4: claims 1 and 3 break there, and ORFC's trend breaks too.
    claims = evaluate_claims(*paper_like({("targets", "orfc", 1): 29.0}))
    verdicts = {c.statement: c.verdict for c in claims}
    assert verdicts["DJRC has the highest η_t while meeting R_min"] == PARTLY
    assert verdicts["ORFC sits between FROC and DJRC"] == PARTLY
    assert verdicts["FROC has the highest R_t and the lowest η_t"] == HOLDS
    assert verdicts["η_t falls as N grows"] == PARTLY
    first = claims[0].checks[0]
    assert (first.passed, first.total) == (2, 3)
    assert first.failures[0].startswith("N = 4:") and "ORFC 29.01 dB" in first.failures[0]


def test_trends_that_go_the_wrong_way_fail() -> None:
    claims = evaluate_claims(
        *paper_like(
            {("targets", m, i): 10.0 * (i + 1) + k for k, m in enumerate(("froc", "orfc", "djrc")) for i in range(3)}
        )
    )
    assert claims[3].verdict == FAILS
    assert all(c.verdict == FAILS for c in claims[3].checks)
    # DJRC: 12.01 dB at N = 2 and 32.01 dB at N = 6, i.e. 9.00 and 24.23 dB per UAV
    assert claims[3].checks[0].text.startswith("DJRC")
    assert "per UAV, η_t/N rises by 15.23 dB from N = 2 to N = 6" in claims[3].checks[0].note


def test_rate_min_and_common_feasibility_enter_the_verdicts() -> None:
    infeasible_djrc = {"djrc": [True, False, True], "froc": [True] * 3, "orfc": [True] * 3}
    claims = evaluate_claims(*paper_like(feasible=infeasible_djrc))
    rate_check = claims[0].checks[2]
    assert (rate_check.passed, rate_check.total) == (2, 3) and "N = 4: 0 %" in rate_check.failures[0]
    assert claims[0].verdict == PARTLY
    # At N = 4 no layout is commonly feasible: the comparison rests on all layouts alone and still holds.
    assert claims[0].checks[0].verdict == HOLDS
    assert claims[0].checks[0].note == "commonly feasible layouts at 2 of 3 points"


def test_claims_need_the_compared_methods() -> None:
    targets, power = paper_like()
    only_djrc = [SweepData(d.sweep, d.table.where(d.table["method"] == "djrc")) for d in (targets, power)]
    claims = evaluate_claims(*only_djrc)
    assert claims[1].verdict == UNTESTED and claims[2].verdict == UNTESTED
    assert claims[3].verdict == HOLDS  # DJRC's own trend can still be judged


def test_summary_statistics_follow_the_basis() -> None:
    data = synthetic("n_targets", [2.0], {"djrc": [10.0]}, {"djrc": [1e6]}, {"djrc": [False]}, seeds=4)
    everything = summarise(data.table, "n_targets", "djrc", "all")
    feasible = summarise(data.table, "n_targets", "djrc", "feasible")
    assert everything.n_layouts[0] == 4 and feasible.n_layouts[0] == 0
    assert everything.eta_db[0] == pytest.approx(10.015) and math.isnan(feasible.eta_db[0])
    assert everything.feasible_share[0] == 0.0 and everything.rate_ok_share[0] == 0.0


# --- slow -------------------------------------------------------------------------------


@pytest.mark.slow
def test_quick_cli_run_end_to_end(tmp_path: Path) -> None:
    compared = ("djrc", "froc", "orfc", "djrc+")  # the registry's compared_methods()
    if not set(compared) <= set(methods()):
        pytest.skip("needs djrc, froc, orfc and djrc+")
    run = subprocess.run(
        [sys.executable, "-m", "uavjrc", "reproduce", "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    for name in OUTPUTS:
        assert (tmp_path / name).exists(), name
    table = Table.from_csv_text((tmp_path / "fig4.csv").read_text())
    assert len(table) == len(compared) * 10 * 10 and "optimal" not in table.methods()


@pytest.mark.slow
def test_unreachable_scheduler_fails_before_writing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["reproduce", "--out", str(out), "--scheduler", "tcp://127.0.0.1:9", "--seeds", "1"]) == 2
    assert "--scheduler" in capsys.readouterr().err
    assert not out.exists()
