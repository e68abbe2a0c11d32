"""Strict JSON and strict settings: what is refused, and that the refusal is one line naming file and field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import Field

from uavjrc.cli import main
from uavjrc.core.errors import InputError
from uavjrc.core.options import StrictOptions
from uavjrc.core.params import Params
from uavjrc.core.strictjson import loads
from uavjrc.scenario.vehicle import VehicleParams
from uavjrc.solvers.djrc import DjrcOptions

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "victims.geojson"
RESULT = {
    "targets": [[100.0, 200.0, 0.0], [600.0, 300.0, 0.0]],
    "uavs": [[130.0, 240.0, 50.0], [600.0, 300.0, 40.0]],
    "gamma": [0.3, 0.5],
    "fbs": [400.0, 500.0, 80.0],
}


@pytest.mark.parametrize(
    ("text", "field", "problem"),
    [
        ('{"a": [1, NaN]}', "a[1]", "NaN is not a valid JSON number"),
        ('{"a": {"b": Infinity}}', "a.b", "Infinity is not a valid JSON number"),
        ("[0, -Infinity]", "[1]", "-Infinity is not a valid JSON number"),
        ('{"n": ' + "7" * 401 + "}", "n", "a 401-digit integer is too large for a 64-bit float"),
        ('{"a": [{"k": 1, "k": 2}]}', "a[0].k", "key given twice in one object"),
        ('{"k": 1, "k": 1}', "k", "key given twice in one object"),
    ],
)
def test_refusals_name_the_field(text: str, field: str, problem: str) -> None:
    with pytest.raises(InputError) as info:
        loads(text, "f.json")
    assert (info.value.source, info.value.field) == ("f.json", field)
    assert info.value.problem.startswith(problem)


def test_the_first_refusal_in_document_order_is_named() -> None:
    with pytest.raises(InputError, match=r"^f\.json: a\[1\]\.b: NaN"):
        loads('{"a": [1, {"b": NaN}], "c": Infinity}', "f.json")


def test_syntax_errors_and_depth_are_one_line() -> None:
    with pytest.raises(InputError, match=r"^f\.json: invalid JSON \(Expecting value at line 2 column 11\)$"):
        loads('{"a":\n  1, "b": }', "f.json")
    with pytest.raises(InputError, match=r"^f\.json: invalid JSON \(nested too deeply\)$"):
        loads("[" * 200_000, "f.json")


def test_valid_json_reads_as_python_reads_it() -> None:
    text = EXAMPLE.read_text(encoding="utf-8")
    assert loads(text) == json.loads(text)
    assert loads('{"x": -Infinity, "n": 12}', allow=("-Infinity",)) == {"x": float("-inf"), "n": 12}
    assert loads(b'{"n": ' + b"9" * 15 + b"}", max_digits=15) == {"n": 10**15 - 1}
    with pytest.raises(InputError, match="16-digit integer"):
        loads(b'{"n": ' + b"9" * 16 + b"}", max_digits=15)


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err.strip()


def test_cli_refuses_a_result_with_a_key_given_twice(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, out = tmp_path / "r.json", tmp_path / "e.json"
    text = json.dumps(RESULT)
    path.write_text(text.replace('"gamma": [0.3, 0.5]', '"gamma": [0.3, 0.5], "gamma": [0.9, 0.9]'))
    err = _one_line_error(capsys, ["evaluate", str(path), "--out", str(out)])
    assert err == f"uavjrc: error: {path}: gamma: key given twice in one object"
    assert not out.exists()


def test_cli_import_refuses_nan_and_duplicates_in_geojson(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = EXAMPLE.read_text(encoding="utf-8")
    out = tmp_path / "s.toml"
    bad = tmp_path / "nan.geojson"
    bad.write_text(text.replace('"weight": 2}', '"weight": NaN}', 1))
    err = _one_line_error(capsys, ["scenario", "import", str(bad), "--out", str(out)])
    where = "features[2].properties.weight"
    assert err == f"uavjrc: error: {bad}: {where}: NaN is not a valid JSON number (use finite numbers)"
    twice = tmp_path / "twice.geojson"
    twice.write_text(text.replace('"name": "bridge", ', '"name": "bridge", "name": "ford", '))
    err = _one_line_error(capsys, ["scenario", "import", str(twice), "--out", str(out)])
    assert err.endswith(f"{twice}: features[4].properties.name: key given twice in one object")
    assert not out.exists()


def test_operation_events_are_read_strictly(tmp_path: Path) -> None:
    from uavjrc import Scenario
    from uavjrc.operations import load_events

    path = tmp_path / "events.geojson"
    point = {"type": "Point", "coordinates": [100.0, 200.0]}
    feature = {"type": "Feature", "properties": {"time_s": 10.0, "kind": "victim", "name": "v"}, "geometry": point}
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}).replace("10.0", "NaN"))
    with pytest.raises(InputError, match=r"events\.geojson: features\[0\]\.properties\.time_s: NaN is not"):
        load_events(path, Scenario.random(3, 0), 600.0)


class _Knob(StrictOptions):
    error_prefix, error_field = "knob.", "knob"
    level: float = Field(1.0, gt=0)
    steps: int = 3


@pytest.mark.parametrize(
    ("values", "field", "problem"),
    [
        ({"level": -1.0}, "knob.level", "must be greater than 0, got -1.0"),
        ({"level": float("nan")}, "knob.level", "must be a finite number"),
        ({"level": "2"}, "knob.level", "must be a valid number, got '2'"),
        ({"steps": True}, "knob.steps", "must be a valid integer, got True"),
        ({"extra": 1}, "knob.extra", "Extra inputs are not permitted"),
    ],
)
def test_strict_options_refuse_with_the_field_path(values: dict, field: str, problem: str) -> None:
    with pytest.raises(InputError) as info:
        _Knob.parse(values, "k.toml")
    assert (info.value.source, info.value.field) == ("k.toml", field)
    assert info.value.problem.startswith(problem)


def test_every_settings_model_is_strict_options() -> None:
    from uavjrc.runtime.swarm import NetworkOptions, parse_network

    for model in (Params, VehicleParams, DjrcOptions, NetworkOptions):
        assert issubclass(model, StrictOptions)
    with pytest.raises(InputError, match=r"^params\.p_total_w: must be greater than 0"):
        Params(p_total_w=-1.0)
    with pytest.raises(InputError, match=r"^battery_wh: must be a valid number, got 'x'"):
        VehicleParams(battery_wh="x")
    with pytest.raises(InputError, match=r"^--set: max_itr: unknown option for this method \(known: .*max_iter"):
        DjrcOptions.parse({"max_itr": 3}, "--set")
    with pytest.raises(InputError, match=r"^network: loss: "):
        parse_network({"loss": float("inf")})


def test_cli_settings_refusals_name_the_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from uavjrc import Scenario

    path = tmp_path / "s.toml"
    Scenario.random(3, 0).save(path)
    err = _one_line_error(capsys, ["solve", str(path), "--set", "max_iter=true"])
    assert err == "uavjrc: error: --set: max_iter: must be a valid integer, got True"
