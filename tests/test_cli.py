"""The command line through its real entry points: ``uavjrc.cli.main``, ``.venv/bin/uavjrc``, ``python -m uavjrc``.

Every bad input must end with exit status 2, exactly one line on stderr that
names the file (or option), the field and the problem, no traceback, and no
output file.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uavjrc import Params, Scenario, load_scenario
from uavjrc.cli import main

BIN = Path(sys.executable).parent / "uavjrc"
EX = {
    "targets": [[100.0, 200.0, 0.0], [600.0, 300.0, 0.0]],
    "uavs": [[130.0, 240.0, 50.0], [600.0, 300.0, 40.0]],
    "gamma": [0.3, 0.5],
    "fbs": [400.0, 500.0, 80.0],
}
EX_SNR = [3010.337018, 20998.444601]  # docs/reference.md §2 worked example
EX_RATE = [11346.423117, 32775.370092]
T2 = "[[targets]]\nx = 100.0\ny = 200.0\n\n[[targets]]\nx = 600.0\ny = 300.0\n"
RESULT_KEYS = {
    "method",
    "status",
    "feasible",
    "iterations",
    "objective",
    "eta_total",
    "rate_total_bps",
    "params",
    "targets",
    "weights",
    "uavs",
    "gamma",
    "fbs",
    "radar_snr",
    "rate_bps",
    "violations",
    "history",
    "elapsed_s",
}


def run(capsys: pytest.CaptureFixture[str], *args: Any) -> tuple[int, str, str]:
    """Run the CLI in-process; return exit status, stdout and stderr."""
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def toml(params: str = "", targets: str = T2, head: str = 'name = "t"\n') -> str:
    return f"{head}[params]\n{params}\n{targets}"


DROP = object()


def example_json(**changes: Any) -> str:
    """The worked example as JSON, with keys changed (or removed with ``DROP``)."""
    data = {**EX, **changes}
    return json.dumps({k: v for k, v in data.items() if v is not DROP})


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A scratch folder as the current directory, holding a valid scenario ``good.toml``."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "good.toml").write_text(toml(), encoding="utf-8")
    return tmp_path


# --- the happy path -------------------------------------------------------------------


def test_pipeline_in_process(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "scenario", "random", "--targets", 3, "--seed", 0, "--out", "s.toml")
    assert (code, err) == (0, "")
    assert "s.toml" in out
    np.testing.assert_array_equal(load_scenario("s.toml").targets, Scenario.random(3, 0).targets)

    code, out, err = run(capsys, "scenario", "check", "s.toml")
    assert (code, err) == (0, "")
    assert "3 targets" in out and "636.96" in out and "parameters changed from the defaults: none" in out

    code, out, err = run(capsys, "solve", "s.toml", "--method", "djrc", "--out", "R.json")
    assert (code, err) == (0, "")
    assert "method      djrc" in out
    res = json.loads(Path("R.json").read_text())
    assert set(res) >= RESULT_KEYS
    assert res["method"] == "djrc" and res["status"] in ("converged", "infeasible", "max_iter")
    assert res["feasible"] == (not res["violations"])
    assert res["params"] == Params().model_dump()
    # The radar SNR in R.json from eq. (1) directly.
    p = Params()
    lam, noise = 0.06, 1.38e-23 * 290 * 10**0.5 * 0.8
    for (tx, ty, _), (x, y, h), g, snr in zip(res["targets"], res["uavs"], res["gamma"], res["radar_snr"], strict=True):
        d = math.sqrt((x - tx) ** 2 + (y - ty) ** 2 + h**2)
        expected = (1 - g) * p.p_total_w * 400 * lam**2 / ((4 * math.pi) ** 3 * noise * 20e6 * d**4)
        assert snr == pytest.approx(expected, rel=1e-12)

    code, out, err = run(capsys, "evaluate", "R.json", "--out", "E.json")
    assert (code, err) == (0, "")
    ev = json.loads(Path("E.json").read_text())
    assert set(ev) == set(res)  # the same result schema
    for key in ("radar_snr", "rate_bps", "sinr", "radar_range_m"):
        np.testing.assert_allclose(ev[key], res[key], rtol=1e-12)
    assert ev["violations"] == res["violations"] and ev["feasible"] == res["feasible"]
    assert ev["method"] == "djrc" and ev["iterations"] == res["iterations"]


def test_evaluate_accepts_any_json_with_the_four_keys(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No params (defaults), stale figures and unknown keys ignored: everything is recomputed."""
    data = {**EX, "radar_snr": [0, 0], "rate_bps": [9e9, 9e9], "feasible": True, "violations": [], "comment": "x"}
    Path("w.json").write_text(json.dumps(data))
    code, out, err = run(capsys, "evaluate", "w.json", "--out", "E.json")
    assert (code, err) == (0, "")
    assert "violates C2 (UAV 0)" in out and "violates C2 (UAV 1)" in out
    ev = json.loads(Path("E.json").read_text())
    assert ev["radar_snr"] == pytest.approx(EX_SNR, rel=1e-9)
    assert ev["rate_bps"] == pytest.approx(EX_RATE, rel=1e-9)
    assert [(v["constraint"], v["uav"]) for v in ev["violations"]] == [("C2", 0), ("C2", 1)]
    assert ev["feasible"] is False and ev["status"] == "infeasible"
    assert ev["params"] == Params().model_dump()
    assert "comment" not in ev


def test_evaluate_uses_the_params_in_the_json(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """With R_min = 10 kbit/s both rates of the worked example (11.3 and 32.8 kbit/s) pass C2."""
    Path("p.json").write_text(example_json(params={"rate_min_bps": 1e4}, weights=[3, 1]))
    code, _, err = run(capsys, "evaluate", "p.json", "--out", "E.json")
    assert (code, err) == (0, "")
    ev = json.loads(Path("E.json").read_text())
    assert ev["feasible"] is True and ev["violations"] == [] and ev["status"] == "converged"
    assert ev["params"]["rate_min_bps"] == 1e4
    assert ev["objective"] == pytest.approx(0.75 * EX_SNR[0] + 0.25 * EX_SNR[1], rel=1e-9)


def test_evaluate_with_the_elevation_channel(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One UAV, straight up-and-across: h = 1/(K0 d^2 [xi mu_LoS + (1 - xi) mu_NLoS]), xi the S-curve."""
    Path("one.json").write_text(
        json.dumps({"targets": [[100, 100]], "uavs": [[100, 130, 40]], "gamma": [0.5], "fbs": [100, 530, 90]})
    )
    code, _, err = run(capsys, "evaluate", "one.json", "--channel", "elevation", "--out", "E.json")
    assert (code, err) == (0, "")
    theta = math.degrees(math.atan2(50, 400))
    xi = 1 / (1 + 9.61 * math.exp(-0.16 * (theta - 9.61)))
    h = 1 / ((4 * math.pi / 0.06) ** 2 * (400**2 + 50**2) * (xi * 0.5 + (1 - xi) * 2))
    psi = 0.5 * 30 * 400 * h / (40e6 * 0.5e-10)
    ev = json.loads(Path("E.json").read_text())
    assert ev["sinr"] == pytest.approx([psi], rel=1e-12)
    assert ev["rate_bps"] == pytest.approx([40e6 * math.log2(1 + psi)], rel=1e-12)


def test_evaluate_all_comms_power_writes_null_db(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """gamma = 1 everywhere: eta_t = 0, so eta_t in dB is -inf, written as null (JSON has no infinity)."""
    Path("g.json").write_text(example_json(gamma=[1, 1]))
    code, out, err = run(capsys, "evaluate", "g.json", "--out", "E.json")
    assert (code, err) == (0, "")
    ev = json.loads(Path("E.json").read_text())
    assert ev["eta_total"] == 0.0 and ev["eta_total_db"] is None
    assert [v["constraint"] for v in ev["violations"]] == ["C1", "C1", "C2", "C2"]  # no radar range at all
    assert "-inf dB" in out


def test_outputs_are_optional(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    Path("w.json").write_text(example_json())
    code, out, _ = run(capsys, "evaluate", "w.json")
    assert code == 0 and "eta_total 43.8" in out  # 10 log10(3010.34 + 20998.44) = 43.80 dB
    code, out, _ = run(capsys, "solve", "good.toml", "--set", "max_iter=3", "--set", "p_total_w=20")
    iterations = int(next(line for line in out.splitlines() if line.startswith("iterations")).split()[1])
    assert code == 0 and iterations <= 3  # T_m = 3 from --set
    assert sorted(p.name for p in work.iterdir()) == ["good.toml", "w.json"]


def test_set_overrides_reach_the_solver(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "scenario", "check", "good.toml", "--set", "p_total_w=12.5")
    assert code == 0 and "p_total_w=12.5" in out
    code, _, err = run(
        capsys, "solve", "good.toml", "--set", "p_total_w=12.5", "--set", "history=totals", "--out", "R.json"
    )
    assert (code, err) == (0, "")
    res = json.loads(Path("R.json").read_text())
    assert res["params"]["p_total_w"] == 12.5
    assert res["history"]["mode"] == "totals" and "uavs" not in res["history"]


def test_help_exits_zero(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "scenario" in out and "evaluate" in out


# --- real processes -------------------------------------------------------------------


def _proc(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=120, env=env, check=False)


def test_console_script_and_module(tmp_path: Path) -> None:
    made = _proc(str(BIN), "scenario", "random", "--targets", "2", "--seed", "5", "--out", "s.toml", cwd=tmp_path)
    assert (made.returncode, made.stderr) == (0, "")
    np.testing.assert_array_equal(load_scenario(tmp_path / "s.toml").targets, Scenario.random(2, 5).targets)
    solved = _proc(sys.executable, "-m", "uavjrc", "solve", "s.toml", "--out", "R.json", cwd=tmp_path)
    assert (solved.returncode, solved.stderr) == (0, "")
    assert json.loads((tmp_path / "R.json").read_text())["method"] == "djrc"


@pytest.mark.parametrize("launcher", ["script", "module"])
def test_bad_input_in_a_real_process(tmp_path: Path, launcher: str) -> None:
    (tmp_path / "nan.json").write_text('{"targets": [[1, 2]], "uavs": [[1, 2, NaN]], "gamma": [0], "fbs": [1, 2, 3]}')
    head = [str(BIN)] if launcher == "script" else [sys.executable, "-m", "uavjrc"]
    proc = _proc(*head, "evaluate", "nan.json", "--out", "E.json", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.splitlines() == [
        "uavjrc: error: nan.json: uavs[0][2]: NaN is not a valid JSON number (use finite numbers)"
    ]
    assert not (tmp_path / "E.json").exists()


# --- every bad input ------------------------------------------------------------------


@dataclass
class Bad:
    """One bad invocation: files to create, the command, and what the error line must say."""

    id: str
    argv: list[str]
    source: str
    field: str | None
    problem: str
    files: dict[str, str | bytes | None] = dc_field(default_factory=dict)  # None: a directory
    out: str = "out.json"


def solve_bad(id: str, text: str | bytes, field_: str | None, problem: str) -> Bad:
    return Bad(
        id,
        ["solve", "bad.toml", "--method", "djrc", "--out", "out.json"],
        "bad.toml",
        field_,
        problem,
        {"bad.toml": text},
    )


def set_bad(id: str, settings: list[str], field_: str | None, problem: str, command: str = "solve") -> Bad:
    argv = ["solve", "good.toml", "--out", "out.json"] if command == "solve" else ["scenario", "check", "good.toml"]
    for s in settings:
        argv += ["--set", s]
    return Bad(id, argv, "--set", field_, problem)


def eval_bad(id: str, text: str | bytes, field_: str | None, problem: str) -> Bad:
    return Bad(id, ["evaluate", "bad.json", "--out", "out.json"], "bad.json", field_, problem, {"bad.json": text})


BAD: list[Bad] = [
    # --- scenario files
    Bad("toml-missing", ["solve", "nope.toml", "--out", "out.json"], "nope.toml", None, "cannot read file"),
    Bad("toml-directory", ["solve", "adir", "--out", "out.json"], "adir", None, "cannot read file", {"adir": None}),
    solve_bad("toml-not-utf8", b'name = "\xff\xfe"\n', None, "is not UTF-8 text"),
    solve_bad("toml-invalid", "name = = 3\n", None, "invalid TOML"),
    solve_bad("toml-unknown-param", toml("p_total_wat = 3.0"), "params.p_total_wat", "unknown parameter name"),
    solve_bad("toml-string-param", toml('p_total_w = "30"'), "params.p_total_w", "must be a number, got '30'"),
    solve_bad("toml-bool-param", toml("p_total_w = true"), "params.p_total_w", "must be a number, got True"),
    solve_bad("toml-nan-param", toml("p_total_w = nan"), "params.p_total_w", "must be a finite number"),
    solve_bad("toml-inf-param", toml("bandwidth_comm_hz = inf"), "params.bandwidth_comm_hz", "must be a finite"),
    solve_bad("toml-negative-power", toml("p_total_w = -1.0"), "params.p_total_w", "must be greater than 0"),
    solve_bad(
        "toml-negative-bandwidth", toml("bandwidth_comm_hz = -4e7"), "params.bandwidth_comm_hz", "greater than 0"
    ),
    solve_bad(
        "toml-zero-radar-bandwidth", toml("bandwidth_radar_hz = 0"), "params.bandwidth_radar_hz", "greater than 0"
    ),
    solve_bad("toml-probability", toml("los_prob = 1.5"), "params.los_prob", "less than or equal to 1"),
    solve_bad("toml-box-x", toml("x_min_m = 1000.0"), "params.x_min_m", "x_min_m (1000) must be below x_max_m (1000)"),
    solve_bad("toml-box-y", toml("y_min_m = 10.0\ny_max_m = 5.0"), "params.y_max_m", "must be below y_max_m (5)"),
    solve_bad("toml-params-not-table", "params = 3\n" + T2, "params", "must be a table"),
    solve_bad(
        "toml-target-outside", toml(targets="[[targets]]\nx = 1500.0\ny = 2.0\n"), "targets[0]", "outside the area"
    ),
    solve_bad("toml-target-outside-y", toml(targets=T2 + "[[targets]]\nx = 5.0\ny = -1.0\n"), "targets[2]", "outside"),
    solve_bad("toml-no-targets", toml(targets=""), "targets", "need at least one [[targets]]"),
    solve_bad("toml-empty-targets", "targets = []\n", "targets", "need at least one [[targets]]"),
    solve_bad("toml-target-string", toml(targets='[[targets]]\nx = "a"\ny = 2.0\n'), "targets[0].x", "be a number"),
    solve_bad("toml-target-bool", toml(targets="[[targets]]\nx = 1.0\ny = true\n"), "targets[0].y", "must be a number"),
    solve_bad("toml-target-nan", toml(targets="[[targets]]\nx = nan\ny = 2.0\n"), "targets[0].x", "finite number"),
    solve_bad("toml-target-no-y", toml(targets="[[targets]]\nx = 1.0\n"), "targets[0].y", "missing"),
    solve_bad(
        "toml-target-unknown-key", toml(targets="[[targets]]\nx = 1.0\ny = 1.0\nz = 0\n"), "targets[0].z", "unknown key"
    ),
    solve_bad(
        "toml-weight-negative", toml(targets=T2 + "weight = -1.0\n"), "targets[1].weight", "must not be negative"
    ),
    solve_bad(
        "toml-weights-zero",
        toml(targets="[[targets]]\nx = 1.0\ny = 1.0\nweight = 0\n[[targets]]\nx = 50.0\ny = 1.0\nweight = 0.0\n"),
        "targets[*].weight",
        "must not all be zero",
    ),
    solve_bad("toml-rcs-negative", toml(targets=T2 + "rcs_m2 = -1.0\n"), "targets[1].rcs_m2", "must be positive"),
    solve_bad("toml-unknown-key", toml(head="foo = 1\n"), "foo", "unknown key"),
    solve_bad("toml-name-not-string", toml(head="name = 3\n"), "name", "must be a string"),
    # --- command-line settings and options
    set_bad("set-no-equals", ["p_total_w"], None, "expected name=value, got 'p_total_w'"),
    set_bad("set-unknown-name", ["p_totl_w=3"], "p_totl_w", "neither a parameter name nor an option of method"),
    set_bad("set-unknown-param-check", ["foo=1"], "foo", "unknown parameter name", command="check"),
    set_bad("set-string", ["p_total_w=abc"], "p_total_w", "must be a number, got 'abc'"),
    set_bad("set-bool", ["p_total_w=true"], "p_total_w", "must be a number, got 'true'"),
    set_bad("set-nan", ["p_total_w=nan"], "p_total_w", "must be a finite number"),
    set_bad("set-inf", ["d_g_m=inf"], "d_g_m", "must be a finite number"),
    set_bad("set-negative-bandwidth", ["bandwidth_comm_hz=-1"], "bandwidth_comm_hz", "must be greater than 0"),
    set_bad("set-box", ["x_min_m=5000"], "x_min_m", "must be below x_max_m"),
    set_bad("set-unknown-option", ["max_iters=3"], "max_iters", "neither a parameter name nor an option"),
    set_bad("set-option-range", ["max_iter=-1"], "max_iter", "greater than or equal to 0"),
    set_bad("set-option-choice", ["history=sometimes"], "history", "'full'"),
    set_bad("set-option-type", ["step_gamma=abc"], "step_gamma", "valid number"),
    set_bad("set-option-bool", ["max_iter=true"], "max_iter", "must be a valid integer, got True"),
    Bad(
        "unknown-method",
        ["solve", "good.toml", "--method", "foo", "--out", "out.json"],
        "--method",
        None,
        "unknown method 'foo'",
    ),
    Bad(
        "unknown-channel",
        ["solve", "good.toml", "--channel", "foo", "--out", "out.json"],
        "--channel",
        None,
        "unknown channel 'foo'; choose one of fixed, elevation",
    ),
    Bad(
        "random-zero-targets",
        ["scenario", "random", "--targets", "0", "--out", "new.toml"],
        "--targets",
        None,
        "must be between 1 and 1000000, got 0",
        out="new.toml",
    ),
    Bad(
        "random-huge-targets",
        ["scenario", "random", "--targets", "100000000000", "--out", "new.toml"],
        "--targets",
        None,
        "must be between 1 and 1000000, got 100000000000",
        out="new.toml",
    ),
    Bad(
        "power-overflow",
        ["solve", "good.toml", "--set", "p_total_w=1e308", "--out", "out.json"],
        "--set",
        "p_total_w",
        "these parameters give full_power_range_m = inf",
        out="out.json",
    ),
    Bad(
        "random-negative-targets",
        ["scenario", "random", "--targets", "-4", "--out", "new.toml"],
        "--targets",
        None,
        "must be between 1 and 1000000, got -4",
        out="new.toml",
    ),
    Bad(
        "random-negative-seed",
        ["scenario", "random", "--targets", "2", "--seed", "-1", "--out", "new.toml"],
        "--seed",
        None,
        "non-negative integer",
        out="new.toml",
    ),
    Bad(
        "random-not-a-number",
        ["scenario", "random", "--targets", "two", "--out", "new.toml"],
        "'--targets'",
        None,
        "'two' is not a valid integer",
        out="new.toml",
    ),
    Bad(
        "random-bad-set",
        ["scenario", "random", "--targets", "2", "--set", "p_total_w=-3", "--out", "new.toml"],
        "--set",
        "p_total_w",
        "must be greater than 0",
        out="new.toml",
    ),
    Bad(
        "random-unknown-set",
        ["scenario", "random", "--targets", "2", "--set", "max_iter=3", "--out", "new.toml"],
        "--set",
        "max_iter",
        "unknown parameter name",
        out="new.toml",
    ),
    # --- result JSON for evaluate
    Bad("json-missing", ["evaluate", "nope.json", "--out", "out.json"], "nope.json", None, "cannot read file"),
    eval_bad("json-not-utf8", b'{"targets": "\xff"}', None, "is not UTF-8 text"),
    eval_bad("json-invalid", '{"targets": [', None, "invalid JSON"),
    eval_bad("json-nan", example_json().replace("50.0", "NaN"), "uavs[0][2]", "NaN is not a valid JSON number"),
    eval_bad("json-infinity", example_json().replace("80.0", "Infinity"), "fbs[2]", "Infinity is not a valid JSON"),
    eval_bad(
        "json-minus-infinity",
        example_json(params={"p_total_w": 1}).replace(": 1}", ": -Infinity}"),
        "params.p_total_w",
        "-Infinity is not a valid JSON number",
    ),
    eval_bad("json-overflow", example_json().replace("0.5]", "1e999]"), "gamma[1]", "must be a finite number"),
    eval_bad("json-not-object", "[1, 2]", None, "must hold a JSON object"),
    eval_bad("json-missing-key", example_json(uavs=DROP), "uavs", "missing"),
    eval_bad("json-uav-rows", example_json(uavs=[[130, 240, 50]]), "uavs", "must be 2 rows of [x, y, h]"),
    eval_bad("json-uav-columns", example_json(uavs=[[130, 240], [600, 300]]), "uavs", "got shape (2, 2)"),
    eval_bad("json-fbs-length", example_json(fbs=[400, 500]), "fbs", "must be [x, y, h], got shape (2,)"),
    eval_bad("json-gamma-length", example_json(gamma=[0.3, 0.5, 0.1]), "gamma", "must hold 2 numbers"),
    eval_bad("json-string-number", example_json(uavs=[["130", 240, 50], [600, 300, 40]]), "uavs[0][0]", "got '130'"),
    eval_bad("json-bool-number", example_json(gamma=[True, 0.5]), "gamma[0]", "must be a number, got True"),
    eval_bad("json-ragged", example_json(uavs=[[130, 240, 50], [600, 300]]), "uavs", "nested lists"),
    eval_bad("json-unknown-param", example_json(params={"p_totl_w": 3}), "params.p_totl_w", "unknown parameter"),
    eval_bad("json-string-param", example_json(params={"p_total_w": "30"}), "params.p_total_w", "must be a number"),
    eval_bad("json-bool-param", example_json(params={"d_g_m": False}), "params.d_g_m", "must be a number"),
    eval_bad("json-negative-power", example_json(params={"p_total_w": -30}), "params.p_total_w", "greater than 0"),
    eval_bad("json-box", example_json(params={"y_min_m": 2000}), "params.y_min_m", "must be below y_max_m"),
    eval_bad("json-params-not-object", example_json(params=[1]), "params", "must be an object"),
    eval_bad("json-weights-negative", example_json(weights=[1, -1]), "weights[1]", "must not be negative"),
    eval_bad("json-weights-zero", example_json(weights=[0, 0]), "weights", "must not all be zero"),
    eval_bad("json-weights-length", example_json(weights=[1]), "weights", "must hold 2 numbers"),
    eval_bad("json-rcs-negative", example_json(rcs_m2=[1, -2]), "rcs_m2", "positive"),
    eval_bad("json-target-outside", example_json(targets=[[-100, 200, 0], [600, 300, 0]]), "targets[0]", "outside"),
    eval_bad("json-no-targets", example_json(targets=[]), "targets", "non-empty"),
    eval_bad("json-target-height", example_json(targets=[[100, 200, 0], [600, 300, 5]]), "targets[1]", "z = 0"),
    eval_bad("json-uav-on-target", example_json(uavs=[[130, 240, 50], [600, 300, 0]]), "uavs[1]", "sits on its target"),
    eval_bad("json-uav-at-fbs", example_json(uavs=[[400, 500, 80], [600, 300, 40]]), "uavs[0]", "sits on the FBS"),
    Bad(
        "json-unknown-channel",
        ["evaluate", "bad.json", "--channel", "x", "--out", "out.json"],
        "--channel",
        None,
        "unknown channel 'x'",
        {"bad.json": example_json()},
    ),
]


def _make(files: dict[str, str | bytes | None]) -> None:
    for name, content in files.items():
        if content is None:
            Path(name).mkdir()
        elif isinstance(content, bytes):
            Path(name).write_bytes(content)
        else:
            Path(name).write_text(content, encoding="utf-8")


@pytest.mark.parametrize("case", BAD, ids=[b.id for b in BAD])
def test_bad_input(work: Path, capsys: pytest.CaptureFixture[str], case: Bad) -> None:
    _make(case.files)
    before = sorted(p.name for p in work.iterdir())
    code, out, err = run(capsys, *case.argv)
    assert code == 2, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("uavjrc: error: ")
    assert "Traceback" not in err
    where = f"{case.source}: {case.field}: " if case.field else f"{case.source}"
    assert where in line, line
    assert case.problem in line, line
    assert out == ""
    assert not Path(case.out).exists()
    assert sorted(p.name for p in work.iterdir()) == before  # nor any temporary file


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root reads files without permission")
def test_unreadable_file(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    Path("locked.toml").write_text(toml())
    Path("locked.toml").chmod(0)
    code, _, err = run(capsys, "solve", "locked.toml", "--out", "out.json")
    assert code == 2 and err.splitlines() == ["uavjrc: error: locked.toml: cannot read file (Permission denied)"]
    assert not Path("out.json").exists()


def test_unwritable_output(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    Path("blocker").write_text("a file, not a folder")
    code, _, err = run(capsys, "scenario", "random", "--targets", "2", "--out", "blocker/s.toml")
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("uavjrc: error: blocker/s.toml: --out: cannot write file")


def test_evaluate_uses_the_channel_named_in_the_result(tmp_path, capsys):
    from uavjrc import Scenario

    sc_path, r_path, e_path = tmp_path / "s.toml", tmp_path / "r.json", tmp_path / "e.json"
    Scenario.demo().save(sc_path)
    assert main(["solve", str(sc_path), "--channel", "elevation", "--set", "max_iter=5", "--out", str(r_path)]) == 0
    assert main(["evaluate", str(r_path), "--out", str(e_path)]) == 0
    solved, evaluated = json.loads(r_path.read_text()), json.loads(e_path.read_text())
    assert solved["channel"] == evaluated["channel"] == {"name": "elevation", "a": 9.61, "b": 0.16}
    assert evaluated["rate_bps"] == pytest.approx(solved["rate_bps"], rel=1e-12)
    # the paper's fixed channel gives other rates for the same positions
    assert main(["evaluate", str(r_path), "--channel", "fixed", "--out", str(e_path)]) == 0
    assert json.loads(e_path.read_text())["rate_bps"] != pytest.approx(solved["rate_bps"], rel=1e-6)
    capsys.readouterr()
