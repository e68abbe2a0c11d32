"""A property-based fuzzer of every input path: scenario TOML, ``--set``, result JSON, the Python API.

Inputs are built from the grammar of valid ones (a scenario's names, params
and targets; a result's keys) and then mutated: wrong types, huge and tiny
numbers, missing and extra keys, unicode, and byte-level garbage. The CLI
runs in-process (``uavjrc.cli.main`` with captured streams) in a fresh
folder per example. The promise checked for every example:

* exit 0 with an audited result (the written JSON re-evaluates to the same
  verdict, and nothing on stderr), or exit 2 with exactly one stderr line
  ``uavjrc: error: SOURCE: [FIELD: ]PROBLEM``;
* no traceback (any exception escaping ``main`` fails the example);
* no file left behind on failure (no output, no temporary file).

The API functions must return or raise :class:`~uavjrc.core.errors.InputError`
or ``TypeError`` with a one-line message. The default run does a few hundred
examples; ``pytest -m slow tests/test_fuzz.py`` does 10,000. Examples that
once failed are kept in ``tests/.hypothesis-db`` (committed) and replayed
first.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.database import DirectoryBasedExampleDatabase, ReadOnlyDatabase

from uavjrc import Deployment, InputError, Params, Scenario, SolveResult, evaluate, make_params, solve
from uavjrc.cli import main
from uavjrc.core.params import PARAM_NAMES
from uavjrc.solvers import solver_class

DB = DirectoryBasedExampleDatabase(str(Path(__file__).parent / ".hypothesis-db"))
FAST_METHODS = ("djrc", "froc", "orfc")
OPTION_NAMES = sorted({n for m in FAST_METHODS for n in solver_class(m).Options.model_fields} - {"progress"})
#: "uavjrc: error: SOURCE: PROBLEM" or "... SOURCE: FIELD: PROBLEM", one line.
ERROR_LINE = re.compile(r"uavjrc: error: \S[^\n]*: \S[^\n]*")
#: (command, exit status) -> examples, to see that both outcomes are exercised.
OUTCOMES: dict[tuple[str, int], int] = {}
DEFAULT_EXAMPLES = 50  # per test; seven tests, so 350 in the default suite
SLOW_EXAMPLES = 1429  # per test: 10,000 in all


def fuzz_settings(examples: int, database: Any = DB) -> settings:
    return settings(
        max_examples=examples,
        deadline=None,
        database=database,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


# --- values: the grammar's numbers, then mutations ---------------------------------------------

HUGE_INTS = st.sampled_from([10**20, 2**63, 2**64 + 1, 10**308, 10**309, 10**400, -(10**401), 10**4000])
SPECIAL_FLOATS = st.sampled_from(
    [0.0, -0.0, 1e-320, 5e-324, 1e-300, 1e300, 1.7976931348623157e308, -1e308, math.nan, math.inf, -math.inf]
)
#: Every decade from below the smallest subnormal to beyond the largest float, either sign.
MAGNITUDES = st.sampled_from([sign * float(f"1e{k}") for k in range(-330, 311, 3) for sign in (1.0, 1.0, -1.0)])
NUMBERS = st.one_of(
    MAGNITUDES,
    MAGNITUDES,
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-2000, 2000),
    st.integers(-(10**6), 10**6),
    HUGE_INTS,
    SPECIAL_FLOATS,
)
TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
SCALARS = st.one_of(NUMBERS, st.booleans(), TEXT)
ANY_VALUE = st.recursive(
    SCALARS, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(TEXT, inner, max_size=3), max_leaves=8
)


def near(default: float) -> st.SearchStrategy[float]:
    """A plausible value of a parameter: its default scaled by 0.5 to 2 (or a small number for a zero default)."""
    return st.floats(0.5, 2.0).map(lambda f: default * f if default else f * 5.0)


PARAM_DEFAULTS = Params().model_dump()
#: Parameters that can move without breaking the box or d_g + d_h <= h_max_m.
SAFE_PARAMS = [n for n in PARAM_NAMES if not n.endswith(("_min_m", "_max_m")) and n not in ("d_g_m", "d_h_m")]
VALID_PARAMS = st.lists(st.sampled_from(SAFE_PARAMS), max_size=3, unique=True).flatmap(
    lambda keys: st.fixed_dictionaries({k: near(PARAM_DEFAULTS[k]) for k in keys})
)
PARAMS = st.one_of(
    VALID_PARAMS, VALID_PARAMS, st.dictionaries(st.sampled_from(PARAM_NAMES) | TEXT, ANY_VALUE, max_size=3)
)
VALID_TARGET = st.fixed_dictionaries(
    {"x": st.floats(0, 1000), "y": st.floats(0, 1000)},
    optional={"weight": st.floats(0.01, 5), "rcs_m2": st.floats(0.1, 5)},
)
VALID_SCENARIO = st.fixed_dictionaries(
    {"targets": st.lists(VALID_TARGET, min_size=1, max_size=5)}, optional={"name": TEXT, "params": VALID_PARAMS}
)


@st.composite
def scenario_data(draw: st.DrawFn) -> dict[str, Any]:
    """A valid scenario with none (often), one or two mutations from the grammar's weak points."""
    data = draw(VALID_SCENARIO)
    for _ in range(draw(st.sampled_from([0, 0, 1, 1, 2]))):
        how = draw(st.sampled_from(["param", "param", "coordinate", "target-key", "drop", "top", "targets", "name"]))
        targets = data["targets"]
        editable = isinstance(targets, list) and targets and all(isinstance(t, dict) and t for t in targets)
        if how in ("coordinate", "target-key", "drop") and not editable:
            continue
        k = draw(st.integers(0, len(targets) - 1)) if editable else 0
        if how == "param":
            params = data.setdefault("params", {})
            params[draw(st.sampled_from(PARAM_NAMES) | TEXT)] = draw(st.one_of(NUMBERS, ANY_VALUE))
        elif how == "coordinate":
            targets[k][draw(st.sampled_from(["x", "y", "weight", "rcs_m2"]))] = draw(NUMBERS | ANY_VALUE)
        elif how == "target-key":
            targets[k][draw(TEXT)] = draw(ANY_VALUE)
        elif how == "drop":
            targets[k].pop(draw(st.sampled_from(sorted(targets[k]))))
        elif how == "top":
            data[draw(TEXT)] = draw(ANY_VALUE)
        elif how == "targets":
            data["targets"] = draw(ANY_VALUE)
        else:
            data["name"] = draw(ANY_VALUE)
    return data


SCENARIO = scenario_data()


# --- serialisation and byte garbage ------------------------------------------------------------


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(value), repr(value))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def scenario_toml(data: dict[str, Any]) -> str:
    """TOML text of a (possibly broken) scenario: top-level keys, a [params] table, [[targets]]."""
    lines = [f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in data.items() if k not in ("params", "targets")]
    params = data.get("params")
    if isinstance(params, dict):
        lines += ["[params]", *(f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in params.items())]
    elif "params" in data:
        lines.insert(0, f"params = {toml_value(params)}")
    targets = data["targets"]
    if isinstance(targets, list) and all(isinstance(t, dict) for t in targets):
        for t in targets:
            lines += ["[[targets]]", *(f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in t.items())]
    else:
        lines.insert(0, f"targets = {toml_value(targets)}")
    return "\n".join(lines) + "\n"


@st.composite
def garbled(draw: st.DrawFn, text: str) -> bytes:
    """``text`` as UTF-8, mostly intact, sometimes with a BOM, bytes inserted, replaced or cut."""
    data = text.encode("utf-8")
    kind = draw(st.sampled_from(["intact"] * 10 + ["bom", "insert", "replace", "truncate", "latin1"]))
    at = draw(st.integers(0, len(data)))
    if kind == "bom":
        return b"\xef\xbb\xbf" + data
    if kind == "insert":
        return data[:at] + draw(st.binary(min_size=1, max_size=6)) + data[at:]
    if kind == "replace":
        return data[:at] + draw(st.binary(min_size=1, max_size=3)) + data[at + 3 :]
    if kind == "truncate":
        return data[:at]
    if kind == "latin1":
        return text.encode("latin-1", "replace")
    return data


SET_VALUES = st.one_of(
    MAGNITUDES.map(repr),
    MAGNITUDES.map(repr),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**6), 10**6).map(str),
    HUGE_INTS.map(str),
    st.sampled_from(["", " ", "true", "no", "1e309", "-1e-330", "0x10", "1_000", "١٢", "nan", "+inf", "9" * 5000]),
    TEXT,
)
#: One parameter at an extreme magnitude: where the model's floats overflow or underflow.
EXTREME_PARAM = st.tuples(st.sampled_from(PARAM_NAMES), MAGNITUDES.map(repr)).map(lambda nv: f"{nv[0]}={nv[1]}")
ANY_SETTING = st.tuples(st.one_of(st.sampled_from([*PARAM_NAMES, *OPTION_NAMES]), TEXT), SET_VALUES).map(
    lambda nv: f"{nv[0]}={nv[1]}"
)
SET_ITEMS = st.one_of(
    st.just([]), st.lists(st.one_of(EXTREME_PARAM, EXTREME_PARAM, ANY_SETTING, TEXT), min_size=1, max_size=2)
)


# --- running the CLI in-process ----------------------------------------------------------------


@contextlib.contextmanager
def scratch() -> Iterator[Path]:
    """A fresh folder as the current directory for one example."""
    old = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="uavjrc-fuzz-") as tmp:
        os.chdir(tmp)
        try:
            yield Path(tmp)
        finally:
            os.chdir(old)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def check_outcome(folder: Path, inputs: set[str], argv: list[str], out_file: str | None) -> None:
    """Exit 0 with an audited result, or exit 2 with one error line; nothing else left behind."""
    code, _, err = run_cli(argv)
    OUTCOMES[argv[0], code] = OUTCOMES.get((argv[0], code), 0) + 1
    left = {p.name for p in folder.iterdir()}
    assert "Traceback" not in err
    if code == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and ERROR_LINE.fullmatch(lines[0]), (argv, err)
        assert left == inputs, f"left behind: {left - inputs}"
        return
    assert code == 0, (argv, code, err)
    assert err == "", (argv, err)
    assert not any(name.endswith(".tmp") for name in left), left
    if out_file is not None:
        audit(folder / out_file)


def audit(path: Path) -> None:
    """The written result re-evaluates (independently) to the verdict it states."""
    data = json.loads(path.read_text(encoding="utf-8"))
    for key in ("objective", "eta_total", "rate_total_bps"):  # a result that "works" has finite totals
        assert isinstance(data[key], float | int) and math.isfinite(data[key]), (key, data[key])
    again = SolveResult.from_dict(data)
    assert data["feasible"] == again.feasible == (not data["violations"])
    assert len(data["violations"]) == len(again.violations)
    np.testing.assert_allclose(
        data["radar_snr"],
        np.where(np.isfinite(again.evaluation.radar_snr), again.evaluation.radar_snr, np.nan),
        rtol=1e-9,
    )
    if data["success"]:
        assert data["status"] == "converged" and data["feasible"]


# --- the properties -----------------------------------------------------------------------------


def solve_property(scenario: dict[str, Any], data: st.DataObject) -> None:
    raw = data.draw(garbled(scenario_toml(scenario)))
    method = data.draw(st.sampled_from([*FAST_METHODS, *FAST_METHODS, "bogus"]))
    extras = data.draw(SET_ITEMS)
    out = data.draw(st.sampled_from(["R.json"] * 6 + ["s.toml", "sub/R.json", "dir/"]))
    with scratch() as folder:
        Path("s.toml").write_bytes(raw)
        argv = ["solve", "s.toml", "--method", method, "--out", out, "--set", "max_iter=60"]
        for item in extras:
            argv += ["--set", item]
        check_outcome(folder, {"s.toml"}, argv, out if out == "R.json" else None)


def compare_property(scenario: dict[str, Any], data: st.DataObject) -> None:
    raw = data.draw(garbled(scenario_toml(scenario)))
    methods = data.draw(st.lists(st.sampled_from([*FAST_METHODS, "bogus", ""]), min_size=1, max_size=3))
    extras = data.draw(SET_ITEMS)
    with scratch() as folder:
        Path("s.toml").write_bytes(raw)
        argv = ["compare", "s.toml", "--methods", ",".join(methods), "--out", "t.csv", "--set", "max_iter=60"]
        for item in extras:
            argv += ["--set", item]
        check_outcome(folder, {"s.toml"}, argv, None)
        if Path("t.csv").exists():  # one row per distinct method asked
            rows = Path("t.csv").read_text().splitlines()[1:]
            assert len(rows) == len(dict.fromkeys(m for m in methods if m)), rows


def check_property(scenario: dict[str, Any], data: st.DataObject) -> None:
    raw = data.draw(garbled(scenario_toml(scenario)))
    with scratch() as folder:
        Path("s.toml").write_bytes(raw)
        check_outcome(folder, {"s.toml"}, ["scenario", "check", "s.toml"], None)


EXAMPLE_RESULT = {
    "targets": [[100.0, 200.0, 0.0], [600.0, 300.0, 0.0]],
    "uavs": [[130.0, 240.0, 50.0], [600.0, 300.0, 40.0]],
    "gamma": [0.3, 0.5],
    "fbs": [400.0, 500.0, 80.0],
}


@st.composite
def result_json(draw: st.DrawFn) -> bytes:
    """A result JSON: the worked example's keys, each kept, mutated, dropped, or joined by others."""
    data: dict[str, Any] = {}
    for key, value in EXAMPLE_RESULT.items():
        how = draw(st.sampled_from(["keep"] * 12 + ["number", "any", "drop"]))
        if how == "keep":
            data[key] = value
        elif how == "number":
            flat = np.array(value, dtype=float).ravel().tolist()
            flat[draw(st.integers(0, len(flat) - 1))] = draw(NUMBERS)
            data[key] = np.array(flat, dtype=object).reshape(np.shape(value)).tolist()
        elif how == "any":
            data[key] = draw(ANY_VALUE)
    optional = {
        "params": st.one_of(PARAMS, ANY_VALUE),
        "weights": st.one_of(st.lists(NUMBERS, min_size=2, max_size=2), ANY_VALUE),
        "rcs_m2": st.one_of(st.lists(NUMBERS, min_size=2, max_size=2), ANY_VALUE),
        # st.text() here includes lone surrogates, which JSON can carry ("\ud800") and TOML cannot
        "channel": st.one_of(st.sampled_from(["fixed", "elevation"]), ANY_VALUE, st.text(max_size=3)),
        "method": st.one_of(ANY_VALUE, st.text(max_size=3)),
        "status": st.one_of(st.sampled_from(["converged", "infeasible", "max_iter"]), ANY_VALUE),
        "iterations": ANY_VALUE,
    }
    for key, strategy in optional.items():
        if draw(st.integers(0, 3)) == 0:
            data[key] = draw(strategy)
    text = json.dumps(data, allow_nan=True, default=str)
    if draw(st.integers(0, 4)) == 0:  # integers too long for any float, as literal digits
        text = text.replace("600.0", draw(st.sampled_from(["600", "9" * 400, "9" * 5000, "-" + "9" * 401])), 1)
    return draw(garbled(text))


def evaluate_property(raw: bytes, data: st.DataObject) -> None:
    channel = data.draw(st.sampled_from([[], [], ["--channel", "elevation"], ["--channel", "bogus"]]))
    with scratch() as folder:
        Path("R.json").write_bytes(raw)
        check_outcome(folder, {"R.json"}, ["evaluate", "R.json", "--out", "E.json", *channel], "E.json")


def random_property(n: Any, seed: Any, extras: list[str]) -> None:
    argv = ["scenario", "random", "--targets", str(n), "--seed", str(seed), "--out", "n.toml"]
    for item in extras:
        argv += ["--set", item]
    with scratch() as folder:
        check_outcome(folder, set(), argv, None)


API_ARGS = st.one_of(ANY_VALUE, st.builds(Scenario.demo), st.builds(Params), st.none())


def api_property(targets: Any, weights: Any, params: Any, options: dict[str, Any], method: Any) -> None:
    """The Python API returns an audited result or raises InputError / TypeError on one line."""
    calls: list[Callable[[], Any]] = [
        lambda: make_params(params),
        lambda: Scenario(targets, weights=weights),
        lambda: solve(Scenario(targets, weights=weights), method, **options),
        lambda: evaluate(Deployment.build(targets, targets, weights, [1.0, 2.0, 3.0], Params()), Params()),
        lambda: solve(targets, method),
    ]
    for call in calls:
        try:
            value = call()
        except (InputError, TypeError) as exc:
            assert "\n" not in str(exc) and str(exc), repr(exc)
            continue
        if isinstance(value, SolveResult):
            assert value.feasible == (not value.violations)
            assert SolveResult.from_dict(json.loads(value.to_json())).feasible == value.feasible


def extreme_property(name: str, value: float, method: str) -> None:
    """One parameter at any magnitude: refused with a reason, or a result with finite totals."""
    try:
        params = make_params({name: value})
    except InputError as exc:
        assert "\n" not in str(exc) and (exc.field or "").startswith("params")
        return
    lo = np.array([params.x_min_m, params.y_min_m])
    hi = np.array([params.x_max_m, params.y_max_m])
    scenario = Scenario(np.clip(lo + Scenario.demo().targets / 1000.0 * (hi - lo), lo, hi), params)
    result = solve(scenario, method, max_iter=60)
    for figure in (result.objective, result.eta_total, result.rate_total_bps):
        assert math.isfinite(figure), (name, value, method, figure)
    assert json.loads(result.to_json())["feasible"] == (not result.violations)


# --- the tests: a few hundred examples by default, 10,000 marked slow ----------------------------


def _tests(examples: int, database: Any) -> dict[str, Callable[..., None]]:
    cfg = fuzz_settings(examples, database)
    return {
        "solve": cfg(given(SCENARIO, st.data())(solve_property)),
        "check": cfg(given(SCENARIO, st.data())(check_property)),
        "compare": cfg(given(SCENARIO, st.data())(compare_property)),
        "evaluate": cfg(given(result_json(), st.data())(evaluate_property)),
        "random": cfg(
            given(st.one_of(st.integers(-5, 12), SET_VALUES), st.one_of(st.integers(-3, 2**70), SET_VALUES), SET_ITEMS)(
                random_property
            )
        ),
        "extreme": cfg(
            given(st.sampled_from(PARAM_NAMES), MAGNITUDES, st.sampled_from(FAST_METHODS))(extreme_property)
        ),
        "api": cfg(
            given(
                st.one_of(st.lists(st.lists(NUMBERS, min_size=2, max_size=3), min_size=1, max_size=4), API_ARGS),
                st.one_of(st.none(), st.lists(NUMBERS, min_size=1, max_size=4), API_ARGS),
                st.one_of(PARAMS, API_ARGS),
                st.dictionaries(st.sampled_from([*OPTION_NAMES, "bogus"]), ANY_VALUE, max_size=2),
                st.one_of(st.sampled_from(FAST_METHODS), ANY_VALUE),
            )(api_property)
        ),
    }


# The default suite replays the committed examples without adding to them (a clean checkout
# stays clean); the slow run records what it finds.
DEFAULT = _tests(DEFAULT_EXAMPLES, ReadOnlyDatabase(DB))
SLOW = _tests(SLOW_EXAMPLES, DB)


@pytest.mark.parametrize("name", sorted(DEFAULT))
def test_fuzz(name: str) -> None:
    DEFAULT[name]()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SLOW))
def test_fuzz_10000(name: str) -> None:
    SLOW[name]()
