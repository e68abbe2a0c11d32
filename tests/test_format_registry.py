"""The export formats' registry: one module and one ``@register_format`` add a format everywhere.

The command line's ``--format`` choices, its option checks and the plan writers read the
registry, so a format registered after uavjrc.cli was imported is offered, written and refused
like a built-in one.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from clients.hand_mission import hand_mission
from uavjrc.cli import main
from uavjrc.formats import FORMATS, format_names, register_format
from uavjrc.formats.georef import GeoMission, GeoVehicle, geo_mission
from uavjrc.formats.plans import mission_plans

BUILT_IN = {"geojson", "kml", "manifest", "qgc", "wpl"}


@pytest.fixture
def mission_file(tmp_path: Path) -> Path:
    path = tmp_path / "m.json"
    path.write_text(json.dumps(hand_mission()))
    return path


@pytest.fixture
def registered() -> Iterator[None]:
    """Two formats of a third party, removed again after the test."""

    @register_format("stations", suffix=".csv", help="vehicle, lat, lon of each station")
    def stations_csv(mission: Mapping[str, Any], source: str | None = None) -> str:
        g = geo_mission(mission, source)
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        for v in g.vehicles:
            writer.writerow([v.name, *v.station_deg.tolist()])
        return out.getvalue()

    @register_format("names", suffix=".txt", kind="plans", options=("firmware",), help="one line per vehicle")
    def name_plan(g: GeoMission, v: GeoVehicle, firmware: str = "px4") -> str:
        return f"{v.name} {firmware}\n"

    yield
    del FORMATS["stations"], FORMATS["names"]


def test_the_built_in_formats_are_registered_once_each() -> None:
    assert set(format_names()) == BUILT_IN
    assert set(format_names("plans")) == {"qgc", "wpl"}
    assert {FORMATS[n].suffix for n in format_names("plans")} == {".plan", ".waypoints"}


def test_a_registered_file_format_is_offered_and_written_by_export(
    registered: None, mission_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["export", "--help"]) == 0
    assert "stations" in capsys.readouterr().out
    out = tmp_path / "s.csv"
    assert main(["export", str(mission_file), "--format", "stations", "--out", str(out)]) == 0
    rows = list(csv.reader(out.read_text().splitlines()))
    g = geo_mission(hand_mission())
    assert [r[0] for r in rows] == [v.name for v in g.vehicles]
    assert [float(r[1]) for r in rows] == [float(v.station_deg[0]) for v in g.vehicles]


def test_a_registered_plan_format_goes_through_the_plan_set(
    registered: None, mission_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = mission_plans(hand_mission(), "names", "ardupilot")
    assert files == {f"{v.name}.txt": f"{v.name} ardupilot\n" for v in geo_mission(hand_mission()).vehicles}
    folder = tmp_path / "plans"
    code = main(["export", str(mission_file), "--format", "names", "--firmware", "px4", "--out", str(folder)])
    assert code == 0
    assert sorted(p.name for p in folder.iterdir()) == sorted(files)


def test_options_are_refused_by_what_each_format_declares(
    registered: None, mission_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "x")
    assert main(["export", str(mission_file), "--format", "stations", "--firmware", "px4", "--out", out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "applies to the qgc, wpl and names formats only" in err
    assert main(["export", str(mission_file), "--format", "names", "--start", "2026-01-01T00:00Z", "--out", out]) == 2
    assert "--start: applies to the kml format only" in capsys.readouterr().err


def test_an_unregistered_format_is_a_usage_error_and_a_name_is_registered_once(
    mission_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["export", str(mission_file), "--format", "stations", "--out", str(tmp_path / "s.csv")]) == 2
    assert "'stations' is not one of" in capsys.readouterr().err
    with pytest.raises(ValueError, match="registered twice"):
        register_format("kml", suffix=".kml")(lambda mission, source=None: "")
    assert FORMATS["kml"].suffix == ".kml" and FORMATS["kml"].options == ("start",)
