"""Mission and map exports, checked with real loaders: pymavlink for WPL, MAVSDK for QGroundControl plans."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavwp

from uavjrc import Scenario, solve
from uavjrc.cli import main
from uavjrc.geo import import_targets

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "victims.geojson"
MAVSDK_IMPORT = Path(__file__).parent / "clients" / "mavsdk_import.py"
LAUNCH = (42.6250, 13.2860)
# MAVLink numbers from common.xml, spelled out here so the test does not lean on the exporter's constants
TAKEOFF, WAYPOINT, LOITER_UNLIM, FENCE_VERTEX_INCLUSION = 22, 16, 17, 5001
FRAME_RELATIVE_ALT = 3
ARDUPILOT, GENERIC = 2, 3  # mavsdk.Autopilot values


def run(capsys: pytest.CaptureFixture[str], *args: Any) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def solved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """The README path on the shipped example: import, solve, and the result JSON."""
    folder = tmp_path_factory.mktemp("export")
    assert main(["scenario", "import", str(EXAMPLE), "--out", str(folder / "s.toml")]) == 0
    assert main(["solve", str(folder / "s.toml"), "--out", str(folder / "r.json")]) == 0
    from uavjrc.result import SolveResult

    return folder, SolveResult.from_dict(json.loads((folder / "r.json").read_text()))


def hover_points(result: Any) -> tuple[np.ndarray, np.ndarray]:
    """Expected (lat, lon) [deg] and heights [m] of every UAV, then the FBS."""
    points = np.vstack([result.uavs, result.fbs[None, :]])
    return result.geo.to_geodetic(points[:, :2]), points[:, 2]


def test_wpl_files_load_in_pymavlink_with_the_hover_points(solved, capsys) -> None:
    folder, result = solved
    out = folder / "wpl"
    code, _, _ = run(capsys, "export", folder / "r.json", "--format", "wpl", "--out", out, "--launch", "42.625,13.286")
    assert code == 0
    latlon, heights = hover_points(result)
    names = [f"uav-{m}" for m in range(len(result.uavs))] + ["fbs"]
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{n}.waypoints" for n in names)
    for k, name in enumerate(names):
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(out / f"{name}.waypoints")) == 4  # home, takeoff, waypoint, loiter
        items = [loader.wp(i) for i in range(loader.count())]
        assert [w.command for w in items] == [WAYPOINT, TAKEOFF, WAYPOINT, LOITER_UNLIM]
        home, takeoff, hover, loiter = items
        assert abs(home.x - LAUNCH[0]) < 1e-7 and abs(home.y - LAUNCH[1]) < 1e-7 and home.current == 1
        for w in (hover, loiter):
            assert abs(w.x - latlon[k, 0]) < 1e-7 and abs(w.y - latlon[k, 1]) < 1e-7
            assert w.frame == FRAME_RELATIVE_ALT and abs(w.z - heights[k]) < 1e-3
        assert abs(takeoff.z - heights[k]) < 1e-3


def test_qgc_plans_load_in_mavsdk_with_items_fence_and_home(solved, capsys) -> None:
    folder, result = solved
    out = folder / "plans"
    assert run(capsys, "export", folder / "r.json", "--format", "qgc", "--out", out)[0] == 0
    plans = sorted(out.glob("*.plan"))
    assert len(plans) == len(result.uavs) + 1
    proc = subprocess.run(
        [sys.executable, str(MAVSDK_IMPORT), *map(str, plans)], capture_output=True, text=True, timeout=60, check=True
    )
    found = json.loads(proc.stdout)
    assert set(found["autopilots"]) == {GENERIC, ARDUPILOT}
    latlon, heights = hover_points(result)
    by_name = {p.stem: k for k, p in enumerate(plans)}
    order = [by_name[f"uav-{m}"] for m in range(len(result.uavs))] + [by_name["fbs"]]
    fence = np.round(result.geo.geofence_deg * 1e7)
    origin = np.round(np.array([result.geo.lat_deg, result.geo.lon_deg]) * 1e7)
    for k, plan in enumerate(order):
        generic, ardupilot = found[str(GENERIC)][plan], found[str(ARDUPILOT)][plan]
        for imported in (generic, ardupilot):
            vertices = [(v["x"], v["y"]) for v in imported["fence"]]
            assert [v["command"] for v in imported["fence"]] == [FENCE_VERTEX_INCLUSION] * len(fence)
            np.testing.assert_array_equal(vertices, fence)
        # ArduPilot's importer puts the planned home first; the generic one keeps only the flight items
        home, *flight = ardupilot["mission"]
        assert [it["command"] for it in generic["mission"]] == [TAKEOFF, WAYPOINT, LOITER_UNLIM]
        assert [it["command"] for it in flight] == [TAKEOFF, WAYPOINT, LOITER_UNLIM]
        np.testing.assert_array_equal([home["x"], home["y"]], origin)
        for item in flight[1:]:
            assert abs(item["x"] - latlon[k, 0] * 1e7) <= 0.5 and abs(item["y"] - latlon[k, 1] * 1e7) <= 0.5
            assert item["frame"] == FRAME_RELATIVE_ALT and abs(item["z"] - heights[k]) < 1e-3


def test_plan_follows_the_documented_qgc_structure(solved) -> None:
    """The keys QGroundControl's plan reader requires (docs: 'Plan File Format')."""
    _, result = solved
    files = result.to_mission(format="qgc", launch=LAUNCH)
    plan = json.loads(files["fbs.plan"])
    assert (plan["fileType"], plan["version"]) == ("Plan", 1)
    assert plan["mission"]["version"] == 2 and plan["mission"]["plannedHomePosition"] == [*LAUNCH, 0]
    for item in plan["mission"]["items"]:
        assert item["type"] == "SimpleItem" and len(item["params"]) == 7
    assert plan["geoFence"]["polygons"][0]["inclusion"] is True
    assert plan["rallyPoints"] == {"version": 2, "points": []}


def test_kml_holds_every_vehicle_relative_to_ground(solved) -> None:
    _, result = solved
    root = ET.fromstring(result.to_kml())
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    marks = root.findall(".//k:Placemark", ns)
    names = [m.findtext("k:name", namespaces=ns) for m in marks]
    m = len(result.uavs)
    assert names.count("fbs") == 1 and sum(n.startswith("uav-") and " " not in n for n in names) == m
    for target in result.target_names:
        assert target in names
    points = root.findall(".//k:Point", ns)
    assert all(p.findtext("k:altitudeMode", namespaces=ns) == "relativeToGround" for p in points)
    latlon, heights = hover_points(result)
    uav0 = next(mk for mk in marks if mk.findtext("k:name", namespaces=ns) == "uav-0")
    lon, lat, h = map(float, uav0.findtext(".//k:coordinates", namespaces=ns).split(","))
    assert (lat, lon) == pytest.approx(tuple(latlon[0]), abs=1e-12) and h == pytest.approx(heights[0])


def test_geojson_links_and_area(solved) -> None:
    _, result = solved
    data = result.to_geojson()
    kinds = [f["properties"]["kind"] for f in data["features"]]
    m = len(result.uavs)
    assert kinds.count("uav") == m and kinds.count("radar_link") == m and kinds.count("comm_link") == m
    assert kinds.count("fbs") == 1 and kinds.count("area") == 1
    uav = next(f for f in data["features"] if f["properties"]["kind"] == "uav")
    row = result.table()[0]
    for key in ("gamma", "rate_bps", "radar_snr_db", "radar_range_m"):
        assert uav["properties"][key] == pytest.approx(row[key], rel=1e-12)
    ring = next(f for f in data["features"] if f["properties"]["kind"] == "area")["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) == len(result.geo.geofence_deg) + 1


def test_box_area_becomes_the_fence_without_a_polygon(tmp_path: Path) -> None:
    path = tmp_path / "v.csv"
    path.write_text("lat,lon\n47.3769,8.5417\n47.3790,8.5450\n")
    result = solve(import_targets(path, margin_m=100.0), "djrc")
    plan = json.loads(result.to_mission("qgc")["uav-0.plan"])
    fence = np.array(plan["geoFence"]["polygons"][0]["polygon"])
    local = result.geo.to_enu(fence[:, 0], fence[:, 1])
    p = result.params
    np.testing.assert_allclose(
        local,
        [[p.x_min_m, p.y_min_m], [p.x_max_m, p.y_min_m], [p.x_max_m, p.y_max_m], [p.x_min_m, p.y_max_m]],
        atol=1e-6,
    )


def test_export_without_origin_exits_2_with_one_line(tmp_path: Path, capsys) -> None:
    solve(Scenario.demo(), "djrc").to_json(tmp_path / "r.json")
    for fmt in ("geojson", "kml", "qgc", "wpl"):
        out = tmp_path / f"out-{fmt}"
        code, _, err = run(capsys, "export", tmp_path / "r.json", "--format", fmt, "--out", out)
        assert code == 2 and err.count("\n") == 1
        assert err.startswith(f"uavjrc: error: {tmp_path / 'r.json'}: origin: has no origin")
        assert not out.exists()
    with pytest.raises(ValueError, match="has no origin"):
        solve(Scenario.demo(), "djrc").to_geojson()


@pytest.mark.parametrize(
    ("content", "expected"),
    [("", "invalid JSON"), ("[1]", "must hold a JSON object"), ('{"origin": {"lat_deg": 1}}', "missing")],
)
def test_export_bad_result_file(content: str, expected: str, tmp_path: Path, capsys) -> None:
    path = tmp_path / "r.json"
    path.write_text(content)
    code, _, err = run(capsys, "export", path, "--format", "kml", "--out", tmp_path / "r.kml")
    assert code == 2 and err.count("\n") == 1 and expected in err
    assert not (tmp_path / "r.kml").exists()


def test_launch_point_far_from_the_origin_is_refused(solved, capsys) -> None:
    import pymap3d

    folder, result = solved
    out = folder / "far-plans"
    code, _, err = run(capsys, "export", folder / "r.json", "--format", "qgc", "--out", out, "--launch", "45.0,13.29")
    east, north, _ = pymap3d.geodetic2enu(45.0, 13.29, 0.0, result.geo.lat_deg, result.geo.lon_deg, 0.0)
    expected = f"--launch: launch point: lies {np.hypot(east, north) / 1e3:.1f} km from the origin"
    assert code == 2 and err.count("\n") == 1 and expected in err
    assert not out.exists()


def test_evaluated_result_keeps_the_frame_and_still_exports(solved, capsys) -> None:
    folder, _ = solved
    assert run(capsys, "evaluate", folder / "r.json", "--out", folder / "e.json")[0] == 0
    evaluated = json.loads((folder / "e.json").read_text())
    original = json.loads((folder / "r.json").read_text())
    for key in ("origin", "geofence", "target_names"):
        assert evaluated[key] == original[key]
    assert run(capsys, "export", folder / "e.json", "--format", "geojson", "--out", folder / "e.geojson")[0] == 0


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ((0, 2, -5.0), "uavs[0]: is outside the flight area (C7"),
        ((0, 0, 1e5), "uavs[0]: is outside the flight area (C5"),
    ],
)
def test_no_plan_for_a_vehicle_outside_the_flight_area(solved, change, field, tmp_path: Path, capsys) -> None:
    folder, _ = solved
    data = json.loads((folder / "r.json").read_text())
    row, axis, value = change
    data["uavs"][row][axis] = value
    (tmp_path / "bad.json").write_text(json.dumps(data))
    for fmt in ("qgc", "wpl"):
        code, _, err = run(capsys, "export", tmp_path / "bad.json", "--format", fmt, "--out", tmp_path / fmt)
        assert code == 2 and field in err and len(err.splitlines()) == 1
        assert not (tmp_path / fmt).exists()


@pytest.mark.parametrize("command", [["export", "--format", "geojson"], ["export", "--format", "kml"], ["view"]])
def test_out_may_not_replace_the_input(solved, command, tmp_path: Path, capsys) -> None:
    folder, _ = solved
    target = tmp_path / "r.json"
    target.write_text((folder / "r.json").read_text())
    before = target.read_bytes()
    code, _, err = run(capsys, command[0], target, *command[1:], "--out", target)
    assert code == 2 and "--out: is the input file" in err
    assert target.read_bytes() == before
