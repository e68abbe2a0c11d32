"""Scenario files (TOML), random scenarios, result JSON and ``--set`` overrides (docs/reference.md §5)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from uavjrc import PARAM_NAMES, Deployment, InputError, Params, Scenario, SolveResult, load_scenario, make_params, solve
from uavjrc.cli.common import parse_value, split_settings
from uavjrc.scenario.result import History
from uavjrc.scenario.scenario import scenario_from_mapping

# --- TOML round trip ------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def scenarios(draw: st.DrawFn) -> Scenario:
    """A scenario with an odd box, non-default parameters, weights, RCS and an awkward name."""
    x0 = draw(st.floats(-1e6, 1e6))
    y0 = draw(st.floats(-1e6, 1e6))
    width = draw(st.floats(1.0, 1e5))
    height = draw(st.floats(1.0, 1e5))
    params = make_params(
        {
            "x_min_m": x0,
            "x_max_m": x0 + width,
            "y_min_m": y0,
            "y_max_m": y0 + height,
            "p_total_w": draw(st.floats(1e-3, 1e3)),
            "noise_psd_w_per_hz": draw(st.floats(1e-25, 1e-5)),
            "snr_min_db": draw(st.floats(-50, 50)),
            "los_prob": draw(st.floats(0, 1)),
        }
    )
    n = draw(st.integers(1, 12))
    unit = draw(hnp.arrays(float, (n, 2), elements=st.floats(0, 1)))
    targets = np.array([params.x_min_m, params.y_min_m]) + unit * np.array([width, height])
    targets = np.minimum(targets, [params.x_max_m, params.y_max_m])  # rounding must not leave the box
    weights = draw(hnp.arrays(float, n, elements=st.floats(0, 1e3)).filter(lambda w: w.sum() > 0))
    rcs = draw(hnp.arrays(float, n, elements=st.floats(1e-3, 1e3)))
    name = draw(st.text(max_size=30))
    return Scenario(targets, params, weights, rcs, name)


def assert_same_scenario(a: Scenario, b: Scenario) -> None:
    np.testing.assert_array_equal(a.targets, b.targets)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.rcs, b.rcs)
    assert a.params == b.params
    assert a.name == b.name


@settings(max_examples=60, deadline=None)
@given(sc=scenarios())
def test_toml_round_trip_is_exact(sc: Scenario) -> None:
    text = sc.to_toml()
    assert_same_scenario(scenario_from_mapping(tomllib.loads(text)), sc)
    assert math.fsum(sc.weights) == pytest.approx(1.0, abs=1e-12)


def test_toml_file_round_trip(tmp_path: Path) -> None:
    sc = Scenario(
        np.array([[10.5, 20.25], [900.0, 0.0], [1000.0, 1000.0]]),
        Params().replace(p_total_w=12.5, d_h_m=3.0),
        np.array([1.0, 2.0, 5.0]),
        np.array([0.5, 1.0, 2.0]),
        'name with "quotes", \\ and\nnewline',
    )
    path = tmp_path / "sc.toml"
    sc.save(path)
    loaded = load_scenario(path)
    assert_same_scenario(loaded, sc)
    np.testing.assert_array_equal(loaded.weights, [0.125, 0.25, 0.625])
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert set(data["params"]) == set(PARAM_NAMES)  # every parameter written, resolved
    assert data["params"]["p_total_w"] == 12.5
    assert [t["x"] for t in data["targets"]] == [10.5, 900.0, 1000.0]


def test_minimal_toml_takes_defaults_and_normalises_weights(tmp_path: Path) -> None:
    path = tmp_path / "min.toml"
    path.write_text(
        'name = "m"\n[params]\np_total_w = 20\n[[targets]]\nx = 1\ny = 2\nweight = 3\n[[targets]]\nx = 3\ny = 4\n'
    )
    sc = load_scenario(path)
    assert sc.params == Params(p_total_w=20.0)
    np.testing.assert_array_equal(sc.targets, [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(sc.weights, [0.75, 0.25])
    np.testing.assert_array_equal(sc.rcs, [1.0, 1.0])


# --- random scenarios ----------------------------------------------------------------


def test_random_is_reproducible_and_pinned() -> None:
    a = Scenario.random(3, 0)
    b = Scenario.random(3, 0)
    assert_same_scenario(a, b)
    # numpy PCG64, default_rng(0).uniform(size=(3, 2)) scaled to the 1000 m x 1000 m box.
    assert a.targets[0].tolist() == [636.9616873214543, 269.7867137638703]
    assert a.targets[2].tolist() == [813.2702392002724, 912.7555772777217]
    assert a.name == "random-3-seed0"
    np.testing.assert_array_equal(a.weights, [1 / 3] * 3)
    assert not np.array_equal(Scenario.random(3, 1).targets, a.targets)


def test_random_respects_the_area() -> None:
    p = Params().replace(x_min_m=-200.0, x_max_m=-100.0, y_min_m=5000.0, y_max_m=5010.0)
    sc = Scenario.random(500, 3, p)
    assert sc.params is p
    assert np.all((sc.targets[:, 0] >= -200) & (sc.targets[:, 0] < -100))
    assert np.all((sc.targets[:, 1] >= 5000) & (sc.targets[:, 1] < 5010))
    # The same unit draws as the default box, affinely mapped.
    unit = Scenario.random(500, 3).targets / 1000.0
    np.testing.assert_allclose(sc.targets, [-200.0, 5000.0] + unit * [100.0, 10.0], rtol=1e-12)


@pytest.mark.parametrize(("n", "seed", "field"), [(0, 0, "n_targets"), (-3, 0, "n_targets"), (2, -1, "seed")])
def test_random_rejects_bad_arguments(n: int, seed: int, field: str) -> None:
    with pytest.raises(InputError) as info:
        Scenario.random(n, seed)
    assert info.value.field == field


# --- result JSON round trip ----------------------------------------------------------

EXAMPLE = {
    "targets": [[100.0, 200.0], [600.0, 300.0]],
    "uavs": [[130.0, 240.0, 50.0], [600.0, 300.0, 40.0]],
    "gamma": [0.3, 0.5],
    "fbs": [400.0, 500.0, 80.0],
}


def assert_same_result(a: SolveResult, b: SolveResult) -> None:
    assert (a.method, a.status, a.message, a.iterations, a.elapsed_s) == (
        b.method,
        b.status,
        b.message,
        b.iterations,
        b.elapsed_s,
    )
    assert a.params == b.params
    for name in ("targets", "uavs", "gamma", "fbs", "weights", "rcs"):
        np.testing.assert_array_equal(getattr(a.deployment, name), getattr(b.deployment, name))
    for name in ("radar_snr", "radar_range_m", "target_distance_m", "channel_gain", "sinr", "rate_bps"):
        np.testing.assert_array_equal(getattr(a.evaluation, name), getattr(b.evaluation, name))
    assert (a.objective, a.eta_total, a.rate_total_bps, a.feasible) == (
        b.objective,
        b.eta_total,
        b.rate_total_bps,
        b.feasible,
    )
    assert [v.to_dict() for v in a.violations] == [v.to_dict() for v in b.violations]
    assert a.history.to_dict() == b.history.to_dict()
    assert a.options == b.options and a.info == b.info


def test_result_json_round_trip_worked_example(tmp_path: Path) -> None:
    p = Params()
    dep = Deployment.build(EXAMPLE["targets"], EXAMPLE["uavs"], EXAMPLE["gamma"], EXAMPLE["fbs"], p, [1.0, 3.0])
    history = History(mode="full")
    history.record(1.0, 2.0, 0, dep.uavs, dep.gamma, dep.fbs)
    res = SolveResult.build("djrc", "converged", "demo", 7, dep, p, history=history, elapsed_s=0.25, info={"k": [1]})
    assert res.status == "infeasible"  # a converged claim with violations is demoted
    path = tmp_path / "r.json"
    text = res.to_json(path)
    data = json.loads(path.read_text())
    assert json.loads(text) == data
    back = SolveResult.from_dict(data)
    assert_same_result(back, res)
    # docs/reference.md §5 keys, with the worked example's figures.
    spec_keys = {"method", "status", "feasible", "iterations", "objective", "eta_total", "rate_total_bps", "params"}
    spec_keys |= {"targets", "weights", "uavs", "gamma", "fbs", "radar_snr", "rate_bps", "violations", "history"}
    assert spec_keys | {"elapsed_s"} <= set(data)
    assert data["targets"] == [[100.0, 200.0, 0.0], [600.0, 300.0, 0.0]]
    assert data["weights"] == [0.25, 0.75]
    assert data["radar_snr"] == pytest.approx([3010.337018, 20998.444601], rel=1e-9)
    assert data["rate_bps"] == pytest.approx([11346.423117, 32775.370092], rel=1e-9)
    assert data["objective"] == pytest.approx(0.25 * 3010.337018 + 0.75 * 20998.444601, rel=1e-9)
    assert [(v["constraint"], v["uav"], v["limit"]) for v in data["violations"]] == [("C2", 0, 1e5), ("C2", 1, 1e5)]
    assert data["params"] == Params().model_dump()


def test_result_json_round_trip_of_a_djrc_run() -> None:
    res = solve(Scenario.demo(), "djrc")
    assert len(res.history) == res.iterations + 1
    back = SolveResult.from_dict(json.loads(res.to_json()))
    assert_same_result(back, res)
    assert np.array_equal(back.history.uavs[-1], res.uavs)


# --- --set overrides -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "value"),
    [("30", 30), ("1e-3", 1e-3), ("-2.5", -2.5), ("true", True), ("False", False), ("full", "full"), ("1_000", 1000)],
)
def test_parse_value(text: str, value: Any) -> None:
    got = parse_value(text)
    assert got == value and type(got) is type(value)


def test_split_settings_separates_parameters_and_options() -> None:
    params, options = split_settings(["p_total_w=12", "max_iter=5", "history=totals", "rate_min_bps = 2e5"])
    assert params == {"p_total_w": 12, "rate_min_bps": 2e5}
    assert options == {"max_iter": 5, "history": "totals"}


@pytest.mark.parametrize(
    ("setting", "field", "problem"),
    [
        ("p_total_w", None, "expected name=value"),
        ("=3", None, "expected name=value"),
        ("p_total_w=abc", "p_total_w", "must be a number"),
        ("p_total_w=true", "p_total_w", "must be a number"),
    ],
)
def test_split_settings_rejects(setting: str, field: str | None, problem: str) -> None:
    with pytest.raises(InputError) as info:
        split_settings([setting])
    assert info.value.source == "--set" and info.value.field == field and problem in info.value.problem


def test_overrides_beat_the_file(tmp_path: Path) -> None:
    path = tmp_path / "o.toml"
    path.write_text("[params]\np_total_w = 20.0\nd_g_m = 30.0\n[[targets]]\nx = 1\ny = 2\n")
    sc = load_scenario(path, {"p_total_w": 5, "rate_min_bps": 1e4})
    assert (sc.params.p_total_w, sc.params.d_g_m, sc.params.rate_min_bps) == (5.0, 30.0, 1e4)
    assert sc.params == Params(p_total_w=5.0, d_g_m=30.0, rate_min_bps=1e4)
    assert load_scenario(path).params.p_total_w == 20.0


@pytest.mark.parametrize(
    ("overrides", "source", "field"),
    [
        ({"p_total_w": -1.0}, "--set", "p_total_w"),
        ({"x_min_m": 2000.0}, "--set", "x_min_m"),
        ({"x_max_m": 0.5}, "o.toml", "targets[0]"),  # valid box, but the file's target is now outside
        ({"p_total_w": float("nan")}, "--set", "p_total_w"),
        ({"p_total_wat": 3.0}, "--set", "p_total_wat"),
    ],
)
def test_bad_overrides_are_blamed_on_set(tmp_path: Path, overrides: dict[str, Any], source: str, field: str) -> None:
    path = tmp_path / "o.toml"
    path.write_text("[params]\nx_max_m = 1000.0\n[[targets]]\nx = 1\ny = 2\n")
    with pytest.raises(InputError) as info:
        load_scenario(path, overrides)
    assert Path(info.value.source).name == source
    assert info.value.field == field


# --- the documented parameter table --------------------------------------------------


def test_parameter_table_lists_every_name_with_its_default() -> None:
    """docs/parameters.md has one row per docs/reference.md §1 name, with the default that Params uses."""
    doc = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"
    rows = {}
    for line in doc.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[0].startswith("`") and cells[0].strip("`") in PARAM_NAMES:
            rows[cells[0].strip("`")] = cells
    assert set(rows) == set(PARAM_NAMES)
    defaults = Params()
    for name, cells in rows.items():
        assert float(cells[3]) == getattr(defaults, name), name
        assert cells[4].split()[0] in ("T", "A"), name
