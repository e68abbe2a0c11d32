"""Regression tests of issue 13: every class of bad input that broke gets one clear line.

Each test here failed on 6a3f98d (the commit before the fix) and names the
class of the issue it pins ("What broke" 1-9, the rough edges, scale).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uavjrc import Deployment, InputError, Params, Scenario, SolveResult, evaluate, make_params, solve
from uavjrc.cli import main
from uavjrc.core.evaluation import MAX_LISTED_PAIRS, Violation, close_pairs, separation_violations
from uavjrc.core.resources import count_close_pairs, memory_limit
from uavjrc.experiments.reproduce import reproduce
from uavjrc.scenario.result import summarise_violations
from uavjrc.solvers.common import start_positions

T2 = "[[targets]]\nx = 100.0\ny = 200.0\n\n[[targets]]\nx = 600.0\ny = 300.0\n"
HUGE = "9" * 401
EX = {
    "targets": [[100.0, 200.0, 0.0], [600.0, 300.0, 0.0]],
    "uavs": [[130.0, 240.0, 50.0], [600.0, 300.0, 40.0]],
    "gamma": [0.3, 0.5],
    "fbs": [400.0, 500.0, 80.0],
}
TINY = {"seeds": 1, "methods": ["djrc"], "targets": [2], "powers_w": [30.0], "power_n_targets": 2}


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "good.toml").write_text(f'name = "t"\n{T2}', encoding="utf-8")
    return tmp_path


def run(capsys: pytest.CaptureFixture[str], *args: Any) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def refused(capsys: pytest.CaptureFixture[str], *args: Any) -> str:
    """Run the CLI and return its one error line (asserting exit 2 and nothing else on stderr)."""
    code, _, err = run(capsys, *args)
    lines = err.splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("uavjrc: error: "), (code, err)
    assert "Traceback" not in err
    return lines[0]


def files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# --- 1. integers too large for a float --------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "where"),
    [
        (f'name = "t"\n[[targets]]\nx = {HUGE}\ny = 1.0\n', "targets[0].x"),
        (f'name = "t"\n[params]\np_total_w = {HUGE}\n{T2}', "params.p_total_w"),
    ],
)
def test_huge_integer_in_toml(work: Path, capsys: pytest.CaptureFixture[str], text: str, where: str) -> None:
    Path("bad.toml").write_text(text)
    line = refused(capsys, "solve", "bad.toml", "--out", "R.json")
    assert f"bad.toml: {where}: a 401-digit integer is too large" in line
    assert not Path("R.json").exists()


@pytest.mark.parametrize("digits", [401, 5000])
def test_huge_integer_in_set_and_json(work: Path, capsys: pytest.CaptureFixture[str], digits: int) -> None:
    line = refused(capsys, "solve", "good.toml", "--set", f"p_total_w={'9' * digits}")
    assert f"--set: p_total_w: a {digits}-digit integer is too large" in line
    Path("R.json").write_text(json.dumps(EX)[:-1] + f', "params": {{"p_total_w": {"9" * digits}}}}}')
    line = refused(capsys, "evaluate", "R.json")
    assert "R.json: params.p_total_w:" in line and "too large" in line


def test_huge_integer_through_the_api() -> None:
    with pytest.raises(InputError, match=r"params.p_total_w: a 401-digit integer is too large"):
        make_params({"p_total_w": int(HUGE)})
    with pytest.raises(InputError, match=r"uavs\[0\]\[1\]: a 401-digit integer"):
        Deployment.build([[1.0, 2.0]], [[1.0, int(HUGE), 3.0]], [0.5], [1.0, 2.0, 3.0], Params())


# --- 2. overflow to infinity ------------------------------------------------------------------------


def test_area_of_1e308_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = [
        "scenario",
        "random",
        "--targets",
        3,
        "--out",
        "s.toml",
        "--set",
        "x_min_m=-1e308",
        "--set",
        "x_max_m=1e308",
    ]
    line = refused(capsys, *args)
    assert "--set: x_min_m: must lie within" in line
    assert not Path("s.toml").exists()


def test_a_target_rcs_of_1e300_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Found by the fuzzer: a per-target RCS escaped the magnitude check params.rcs_m2 gets."""
    Path("r.toml").write_text("[[targets]]\nx = 1.0\ny = 1.0\nrcs_m2 = 1e300\n")
    for command in ("solve", "compare"):
        line = refused(capsys, command, "r.toml")
        assert "r.toml: targets[0].rcs_m2: 1e+300 m^2 gives an infinite radar SNR" in line


def test_weights_of_1e308_normalise(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    Path("w.toml").write_text(
        T2.replace("y = 200.0", "y = 200.0\nweight = 1e308").replace("y = 300.0", "y = 300.0\nweight = 1e308")
    )
    code, out, err = run(capsys, "solve", "w.toml", "--out", "R.json")
    assert (code, err) == (0, "")
    res = json.loads(Path("R.json").read_text())
    assert res["weights"] == [0.5, 0.5] and res["objective"] > 0
    data = {**EX, "weights": [1e308, 1e308]}
    Path("E.json").write_text(json.dumps(data))
    code, out, err = run(capsys, "evaluate", "E.json")
    assert (code, err) == (0, "")
    assert "objective 0," not in out


# --- 3. memory ------------------------------------------------------------------------------------


def test_the_optimum_refuses_2000_targets_up_front(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenario", "random", "--targets", "2000", "--out", "big.toml"]) == 0
    capsys.readouterr()
    start = time.perf_counter()
    line = refused(capsys, "solve", "big.toml", "--method", "optimal", "--out", "R.json")
    assert time.perf_counter() - start < 30
    assert "--method: optimal: would need about" in line and "GiB" in line and "limit of 2.0 GiB" in line
    assert "use djrc" in line and not Path("R.json").exists()
    line = refused(capsys, "compare", "big.toml", "--out", "table.csv")  # every method is checked before any runs
    assert "--methods: optimal: would need about" in line and not Path("table.csv").exists()


def test_froc_refuses_a_crowded_path_end_and_runs_without_repair() -> None:
    sc = Scenario.random(10_000, 0)
    with pytest.raises(InputError, match=r"method: froc: would need about .* GiB .*separate=false") as info:
        solve(sc, "froc")
    assert "\n" not in str(info.value)
    r = solve(sc, "froc", separate=False)  # O(M log M) without the repair rounds
    assert any(v.constraint == "C3" for v in r.violations) and not r.feasible


def test_orfc_refuses_a_repair_round_that_cannot_fit() -> None:
    """ORFC's crowding is known only while its sweeps run: the repair round counts its pairs first."""
    with pytest.raises(InputError, match=r"method: orfc: its C3 repair would list \d+ UAV pairs .* GiB") as info:
        solve(Scenario.random(10_000, 0), "orfc")
    assert "\n" not in str(info.value)


def test_memory_limit_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UAVJRC_MEMORY_LIMIT", "64GiB")
    assert memory_limit() == 64 * 2**30
    solve(Scenario.random(40, 0), "froc")  # fits either way
    monkeypatch.setenv("UAVJRC_MEMORY_LIMIT", "lots")
    with pytest.raises(InputError, match="UAVJRC_MEMORY_LIMIT: must be a size"):
        memory_limit()


# --- 4. reproduce output folders --------------------------------------------------------------------


@pytest.mark.parametrize("where", ["file/below", "/proc/uavjrc-test"])
def test_reproduce_into_an_impossible_folder(work: Path, capsys: pytest.CaptureFixture[str], where: str) -> None:
    Path("file").write_text("a regular file")
    line = refused(
        capsys, "reproduce", "--out", where, "--seeds", 1, "--methods", "djrc", "--targets", 2, "--powers", 30
    )
    assert "--out: cannot write the output folder" in line


def test_a_folder_where_a_part_belongs_deletes_nothing(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["reproduce", "--out", "out", "--seeds", 2, "--methods", "djrc", "--targets", 2, "--powers", 30]
    assert main([str(a) for a in [*args, "--workers", 1]]) == 0
    parts = sorted((work / "out" / "parts").glob("*.json"))
    victim, kept = parts[0], parts[1:]
    victim.unlink()
    victim.mkdir()
    line = refused(capsys, *args, "--workers", 1)
    assert "is not a regular file where a part file belongs" in line
    assert all(p.is_file() for p in kept)


# --- 5. --set errors name --set -------------------------------------------------------------------


def test_set_errors_name_the_override(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = refused(capsys, "solve", "good.toml", "--set", "h_max_m=30")
    assert "uavjrc: error: --set: h_max_m: d_g_m + d_h_m (50) must not exceed h_max_m" in line
    line = refused(capsys, "scenario", "random", "--targets", 2, "--out", "s.toml", "--set", "h_max_m=30")
    assert "--set: h_max_m:" in line


# --- 6. output paths -----------------------------------------------------------------------------------


def test_a_255_character_name_is_written(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    name = "r" * 250 + ".json"
    code, _, err = run(capsys, "solve", "good.toml", "--out", name)
    assert (code, err) == (0, "")
    assert json.loads(Path(name).read_text())["method"] == "djrc"
    assert files(work) == {"good.toml", name}


def test_out_naming_a_folder_or_the_input_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "is a folder" in refused(capsys, "solve", "good.toml", "--out", "newdir/")
    assert not Path("newdir").exists()
    before = Path("good.toml").read_text()
    assert "--out: is the input file good.toml" in refused(capsys, "solve", "good.toml", "--out", "./good.toml")
    assert Path("good.toml").read_text() == before


# --- 7. non-UTF-8 file names -------------------------------------------------------------------------


@pytest.mark.skipif(sys.platform != "linux", reason="byte file names")
def test_non_utf8_file_name_on_a_strict_stdout(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONIOENCODING": "utf-8:strict"}
    name = b"\xff-s.toml"
    cmd = [sys.executable.encode(), b"-m", b"uavjrc", b"scenario", b"random", b"--targets", b"2", b"--out", name]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert b"\\xff-s.toml" in proc.stdout and proc.stderr == b""
    assert os.path.exists(tmp_path / os.fsdecode(name))


# --- 8. reproduction state -------------------------------------------------------------------------------


def test_a_part_holding_nan_is_recomputed(tmp_path: Path) -> None:
    reproduce(tmp_path, workers=1, include_optimal=False, **TINY)
    part = next((tmp_path / "parts").glob("n*.json"))
    text = part.read_text()
    data = json.loads(text)
    old = repr(data["rows"][0]["objective"])
    part.write_text(text.replace(f'"objective": {old}', '"objective": NaN'))
    reproduce(tmp_path, workers=1, include_optimal=False, **TINY)
    fig4 = (tmp_path / "fig4.csv").read_text()
    assert "nan" not in fig4.lower() and old in fig4


def test_a_fresh_run_killed_early_leaves_no_stale_outputs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    reproduce(tmp_path, workers=1, include_optimal=False, **TINY)
    assert (tmp_path / "fig4.csv").exists()
    from uavjrc.experiments import reproduce as module

    def killed(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(module, "_compute", killed)
    with pytest.raises(KeyboardInterrupt):
        reproduce(tmp_path, workers=1, include_optimal=False, fresh=True, **{**TINY, "seeds": 2})
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["run"]["seeds"] == 2
    for name in ("fig4.csv", "fig5.csv", "report.md", "timing.md", "run.json", "fig4_targets.png"):
        assert not (tmp_path / name).exists(), name


@pytest.mark.skipif(sys.platform != "linux", reason="/proc")
def test_pool_workers_exit_when_their_parent_is_killed(tmp_path: Path) -> None:
    script = textwrap.dedent(
        """
        import time
        from uavjrc.experiments.engine import PoolEngine
        PoolEngine(2).run(time.sleep, [60.0, 60.0], lambda job, value: None, key=str)
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path)
    try:
        workers: list[int] = []
        deadline = time.monotonic() + 60
        while len(workers) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
            workers = [pid for pid in _children(parent.pid) if _cmdline(pid).find("multiprocessing") >= 0]
        assert len(workers) >= 2, "workers did not start"
        time.sleep(1.0)  # let the initializer run
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in workers)
    finally:
        if parent.poll() is None:
            parent.kill()


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _cmdline(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


# --- 9. the Python API ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call",
    [
        lambda: solve([[1, 2]]),
        lambda: solve(None),
        lambda: solve(Scenario.demo(), channel=object()),
        lambda: evaluate([[1, 2]], Params()),
    ],
)
def test_api_type_errors_say_what_is_expected(call: Any) -> None:
    with pytest.raises(TypeError, match="must be a"):
        call()


def test_scenario_refuses_a_z_coordinate() -> None:
    with pytest.raises(InputError, match=r"targets\[0\]: ground targets have z = 0, got 5.0"):
        Scenario([[1, 2, 5]])


def test_numpy_integer_options_are_integers() -> None:
    assert solve(Scenario.demo(), max_iter=np.int64(3)).options["max_iter"] == 3


def test_params_errors_are_one_line() -> None:
    with pytest.raises(InputError) as info:
        Params(p_total_w=-1)
    assert str(info.value) == "params.p_total_w: must be greater than 0, got -1"


def test_random_scenario_errors_name_api_arguments() -> None:
    with pytest.raises(InputError) as info:
        Scenario.random(0, 0)
    assert info.value.field == "n_targets" and "--" not in str(info.value)


# --- rough edges -----------------------------------------------------------------------------------------------


@pytest.mark.skipif(sys.platform != "linux", reason="signals")
def test_sigterm_during_a_write_leaves_no_temp_file(tmp_path: Path) -> None:
    script = textwrap.dedent(
        """
        import os, signal, sys
        import uavjrc.core.util as util
        real = util.os.fsync
        def fsync_then_term(fd):
            real(fd)
            os.kill(os.getpid(), signal.SIGTERM)
        util.os.fsync = fsync_then_term
        from uavjrc.cli import main
        sys.exit(main(["scenario", "random", "--targets", "5", "--out", "s.toml"]))
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 143, proc.stderr
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_sigterm_inside_ipopt_stops_the_optimum(tmp_path: Path) -> None:
    """casadi swallows the exception a SIGTERM handler raises inside IPOPT; the run must still stop."""
    script = textwrap.dedent(
        """
        import os, signal, sys
        import uavjrc.solvers.nlp_ipopt as nlp
        real = nlp.IpoptNlp.solve
        def solve_then_term(self, *args):
            signal.setitimer(signal.ITIMER_REAL, 0.002)  # SIGALRM, then SIGTERM from inside IPOPT
            return real(self, *args)
        signal.signal(signal.SIGALRM, lambda *_: os.kill(os.getpid(), signal.SIGTERM))
        nlp.IpoptNlp.solve = solve_then_term
        from uavjrc.cli import main
        sys.exit(main(["solve", "s.toml", "--method", "optimal", "--out", "r.json"]))
        """
    )
    assert main(["scenario", "random", "--targets", "60", "--seed", "1", "--out", str(tmp_path / "s.toml")]) == 0
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 143, proc.stderr
    assert "uavjrc: terminated" in proc.stderr and "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]  # no result, no temporary file
    assert time.perf_counter() - started < 60


def test_no_arguments_prints_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys)
    assert (code, err) == (0, "")
    assert out.startswith("Usage: uavjrc") and len(out.splitlines()) > 5


SMALL_MESSAGES = [
    ("typo", {}, ["solve", "good.toml", "--set", "max_iterr=3"], "did you mean 'max_iter'?"),
    ("methods", {}, ["compare", "good.toml", "--methods", "djrc,bogus"], "uavjrc: error: --methods: unknown method"),
    ("bom", {"bom.toml": "\ufeff" + T2}, ["solve", "bom.toml"], "byte-order mark"),
    (
        "edge",
        {"e.toml": "[[targets]]\nx = 1000.0000000001\ny = 5.0\n"},
        ["solve", "e.toml"],
        "(1000.0000000001, 5.0) lies",
    ),
    (
        "channel",
        {"c.json": json.dumps({**EX, "channel": 5})},
        ["evaluate", "c.json"],
        "c.json: channel: must be a channel",
    ),
]


@pytest.mark.parametrize(
    ("files_", "argv", "expected"), [c[1:] for c in SMALL_MESSAGES], ids=[c[0] for c in SMALL_MESSAGES]
)
def test_small_messages(
    work: Path, capsys: pytest.CaptureFixture[str], files_: dict[str, str], argv: list[str], expected: str
) -> None:
    for name, text in files_.items():
        Path(name).write_text(text, encoding="utf-8")
    assert expected in refused(capsys, *argv)


def test_c3_summary_names_each_uav_once() -> None:
    violations = [Violation("C3", 14, 1.0, 40.0, "", j) for j in range(15, 30)]
    assert summarise_violations(violations) == "C3 fails for UAV 14"


def test_to_json_failure_names_the_target(tmp_path: Path) -> None:
    result = solve(Scenario.demo(), max_iter=2)
    target = tmp_path / "missing" / "R.json"
    with pytest.raises(OSError) as info:
        result.to_json(target)
    assert info.value.filename == str(target)
    assert isinstance(SolveResult.from_dict(json.loads(result.to_json())), SolveResult)


# --- scale -----------------------------------------------------------------------------------------------------


def reference_start_positions(targets: np.ndarray, params: Params) -> tuple[np.ndarray, list[int]]:
    """The start-layer rule as written before (pairs listed per layer), for the equality check."""
    m = len(targets)
    positions = np.column_stack([targets, np.full(m, params.d_g_m)])
    ceiling = params.h_max_m - params.d_h_m
    layer = 0
    while True:
        height = params.d_g_m * (layer + 1)
        in_layer = np.flatnonzero(np.isclose(positions[:, 2], height))
        pairs, _ = close_pairs(positions[in_layer], params.d_g_m)
        if len(pairs) == 0:
            return positions, []
        movers = np.unique(in_layer[pairs.max(axis=1)])
        if height + params.d_g_m > ceiling:
            return positions, sorted(int(k) for k in movers)
        positions[movers, 2] = height + params.d_g_m
        layer += 1


@pytest.mark.parametrize("seed", range(6))
def test_start_layers_are_unchanged(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(20):
        side = float(rng.choice([60.0, 300.0, 1000.0]))
        p = Params(
            x_max_m=side, y_max_m=side, h_max_m=float(rng.choice([100.0, 400.0])), d_g_m=float(rng.choice([5.0, 40.0]))
        )
        xy = rng.uniform(0, side, (int(rng.integers(1, 200)), 2))
        if rng.uniform() < 0.5:
            xy = np.round(xy / 5) * 5  # duplicates and pairs exactly d_g apart
        got, unresolved = start_positions(xy, p)
        want, want_unresolved = reference_start_positions(xy, p)
        np.testing.assert_array_equal(got, want)
        assert unresolved == want_unresolved


def test_c3_audit_is_bounded_where_uavs_crowd() -> None:
    rng = np.random.default_rng(0)
    uavs = np.column_stack([rng.uniform(0, 100, (3000, 2)), np.full(3000, 40.0)])  # ~10^6 close pairs
    uavs[:500] = [50.0, 50.0, 40.0]  # 500 on one point
    assert count_close_pairs(uavs, 40.0) > MAX_LISTED_PAIRS
    found = separation_violations(uavs, 40.0)
    assert len(found) <= len(uavs)
    in_breach = {int(k) for k in close_pairs(uavs[500:1500], 40.0)[0].ravel()}
    listed = {v.uav for v in found}
    assert {k + 500 for k in in_breach} <= listed and set(range(500)) <= listed
    for v in found:
        assert v.other != v.uav and np.linalg.norm(uavs[v.uav] - uavs[v.other]) == pytest.approx(v.value)


def test_djrc_on_dense_random_targets_stops_at_the_start_with_the_reason() -> None:
    start = time.perf_counter()
    r = solve(Scenario.random(20_000, 0), "djrc", max_iter=20)
    assert time.perf_counter() - start < 60  # was ~12 s on 6a3f98d, ~0.5 s now (idle machine)
    assert (r.status, r.iterations) == ("infeasible", 0)
    assert "targets too crowded to start apart" in r.message
    assert len(r.violations) <= 2 * 20_000
