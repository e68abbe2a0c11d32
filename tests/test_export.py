"""Mission and map exports, checked with real clients.

MAVSDK's mission-raw importer (PX4 and ArduPilot) for ``.plan``, pymavlink for WPL,
the OGC KML 2.2 schema (with Google's gx extension) and GDAL's ogrinfo for KML, and
an RFC 7946 check written here for GeoJSON. The numbers they are compared with come
from a mission built by hand (tests/clients/hand_mission.py) and pymap3d.
"""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest
from pymavlink import mavwp

from clients.formats import kml_schema_errors, ogr_features, rfc7946_problems
from clients.hand_mission import ALT_AMSL_M, ORIGIN, hand_mission
from uavjrc import Scenario, solve
from uavjrc.cli import main
from uavjrc.formats.geojson import mission_geojson
from uavjrc.formats.kml import mission_kml
from uavjrc.formats.plans import mission_plans

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "victims.geojson"
MAVSDK_IMPORT = Path(__file__).parent / "clients" / "mavsdk_import.py"
# MAVLink numbers from common.xml, spelled out so the test does not lean on the exporter's constants
WAYPOINT, LOITER_TIME, LAND, TAKEOFF, CHANGE_SPEED, ROI = 16, 19, 21, 22, 178, 195
FENCE_VERTEX_INCLUSION, RALLY_POINT = 5001, 5100
FRAME_RELATIVE_ALT = 3
PX4_GENERIC, ARDUPILOT = 3, 2  # mavsdk.Autopilot values
#: The hand mission's items, worked out by hand from its legs (command, param1, param2).
EXPECTED = {
    "uav-0": [
        (TAKEOFF, 0, 0),
        (CHANGE_SPEED, 1, 10.0),
        (WAYPOINT, 0, 0),
        (CHANGE_SPEED, 1, 6.0),
        (ROI, 0, 0),
        (LOITER_TIME, 600.0, 0),
        (WAYPOINT, 20.0, 0),  # holds 20 s on station with its payload off
        (CHANGE_SPEED, 1, 8.0),
        (WAYPOINT, 0, 0),
        (LAND, 0, 0),
    ],
    "fbs": [
        (TAKEOFF, 0, 0),
        (WAYPOINT, 5.0, 0),  # waits 5 s above its pad
        (CHANGE_SPEED, 1, 7.0),
        (LOITER_TIME, 500.0, 0),
        (CHANGE_SPEED, 1, 4.0),
        (WAYPOINT, 0, 0),
        (LAND, 0, 0),
    ],
}


def run(capsys: pytest.CaptureFixture[str], *args: Any) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def geodetic(xy: Any) -> np.ndarray:
    """(lat, lon) [deg] of local ENU ground points, by pymap3d on the ellipsoid (independent of uavjrc.scenario.geo)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    up = np.zeros(len(xy))
    for _ in range(4):  # move along the origin's vertical until the point is on the ellipsoid
        _, _, h = pymap3d.enu2geodetic(xy[:, 0], xy[:, 1], up, ORIGIN["lat_deg"], ORIGIN["lon_deg"], 0.0)
        up = up - h
    lat, lon, _ = pymap3d.enu2geodetic(xy[:, 0], xy[:, 1], up, ORIGIN["lat_deg"], ORIGIN["lon_deg"], 0.0)
    return np.column_stack([lat, lon])


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    folder = tmp_path_factory.mktemp("mission")
    data = hand_mission()
    (folder / "m.json").write_text(json.dumps(data))
    return folder, data


def test_items_follow_the_documented_order(mission) -> None:
    _, data = mission
    for name, text in mission_plans(data, "qgc").items():
        items = json.loads(text)["mission"]["items"]
        got = [(it["command"], it["params"][0], it["params"][1]) for it in items]
        np.testing.assert_allclose(got, EXPECTED[Path(name).stem], atol=1e-9)
        roi = [it for it in items if it["command"] == ROI]
        if roi:  # pointed at the victim, on the ground
            target = geodetic([data["targets"][0][:2]])[0]
            assert roi[0]["params"][4:] == pytest.approx([*target, 0.0], abs=1e-9)


@pytest.mark.parametrize("firmware", ["px4", "ardupilot"])
def test_plans_load_in_mavsdk_for_both_autopilots(mission, firmware: str, tmp_path: Path, capsys) -> None:
    folder, data = mission
    out = tmp_path / "plans"
    args = ("export", folder / "m.json", "--format", "qgc", "--firmware", firmware, "--out", out)
    assert run(capsys, *args)[0] == 0
    plans = sorted(out.glob("*.plan"))
    assert sorted(p.name for p in plans) == ["fbs.plan", "uav-0.plan"]
    for p in plans:
        assert json.loads(p.read_text())["mission"]["firmwareType"] == {"px4": 12, "ardupilot": 3}[firmware]
    proc = subprocess.run(
        [sys.executable, str(MAVSDK_IMPORT), *map(str, plans)], capture_output=True, text=True, timeout=90, check=True
    )
    found = json.loads(proc.stdout)
    assert set(found["autopilots"]) == {PX4_GENERIC, ARDUPILOT}
    fence = np.round(geodetic(data["geofence"]["polygon_m"]) * 1e7)
    site = np.round(geodetic([[0.0, 0.0]])[0] * 1e7)
    for k, plan in enumerate(plans):
        expected = EXPECTED[plan.stem]
        v = next(v for v in data["vehicles"] if v["name"] == plan.stem)
        pad = np.round(geodetic([v["waypoints"][0][1:3]])[0] * 1e7)
        generic, ardupilot = found[str(PX4_GENERIC)][k], found[str(ARDUPILOT)][k]
        home, *flight = ardupilot["mission"]  # ArduPilot's importer puts the planned home first
        for items in (generic["mission"], flight):
            assert len(items) == len(expected)
            np.testing.assert_allclose([(it["command"], it["param1"]) for it in items], [e[:2] for e in expected])
            land = items[-1]
            np.testing.assert_array_equal([land["x"], land["y"]], pad)
        assert [home["x"], home["y"]] == pad.tolist() and home["z"] == pytest.approx(ALT_AMSL_M)
        for imported in (generic, ardupilot):
            assert [f["command"] for f in imported["fence"]] == [FENCE_VERTEX_INCLUSION] * len(fence)
            np.testing.assert_array_equal([(f["x"], f["y"]) for f in imported["fence"]], fence)
            assert [(r["command"], r["x"], r["y"]) for r in imported["rally"]] == [(RALLY_POINT, *site.tolist())]


def test_wpl_files_load_in_pymavlink(mission, tmp_path: Path, capsys) -> None:
    folder, data = mission
    out = tmp_path / "wpl"
    assert run(capsys, "export", folder / "m.json", "--format", "wpl", "--out", out)[0] == 0
    for v in data["vehicles"]:
        loader = mavwp.MAVWPLoader()
        expected = EXPECTED[v["name"]]
        assert loader.load(str(out / f"{v['name']}.waypoints")) == 1 + len(expected)  # home first
        home, *items = [loader.wp(i) for i in range(loader.count())]
        np.testing.assert_allclose([(w.command, w.param1, w.param2) for w in items], expected, atol=1e-6)
        pad = geodetic([v["waypoints"][0][1:3]])[0]
        assert (home.x, home.y, home.z) == pytest.approx((*pad, ALT_AMSL_M), abs=1e-9)
        assert home.current == 1 and home.frame == 0
        loiter = next(w for w in items if w.command == LOITER_TIME)
        station = geodetic([v["station"][:2]])[0]
        assert (loiter.x, loiter.y, loiter.z) == pytest.approx((*station, v["station"][2]), abs=1e-9)
        assert loiter.frame == FRAME_RELATIVE_ALT


def test_kml_is_valid_kml_22_and_gdal_puts_every_placemark_where_the_mission_does(mission, capsys) -> None:
    folder, data = mission
    out = folder / "m.kml"
    assert run(capsys, "export", folder / "m.json", "--format", "kml", "--out", out)[0] == 0
    assert kml_schema_errors(out) == []
    features = ogr_features(out)
    by_name = {f["fields"]["Name"]: f for f in features}
    for v in data["vehicles"]:
        lat, lon = geodetic([v["station"][:2]])[0]
        station = by_name[v["name"]]
        assert station["kind"] == "POINT" and station["fields"]["altitudeMode"] == "absolute"
        np.testing.assert_allclose(station["coords"][0], [lon, lat, ALT_AMSL_M + v["station"][2]], atol=1e-9)
        path = by_name[f"{v['name']} path"]
        wp = np.asarray(v["waypoints"])
        track = np.asarray(path["coords"])
        assert path["kind"] == "LINESTRING" and len(track) == len(wp)
        np.testing.assert_allclose(track[:, [1, 0]], geodetic(wp[:, 1:3]), atol=1e-9)
        np.testing.assert_allclose(track[:, 2], ALT_AMSL_M + wp[:, 3], atol=1e-9)
    lat, lon = geodetic([data["targets"][0][:2]])[0]
    np.testing.assert_allclose(by_name["school yard"]["coords"][0][:2], [lon, lat], atol=1e-9)
    np.testing.assert_allclose(by_name["pad-a"]["coords"][0][:2], geodetic([[0.0, 0.0]])[0][::-1], atol=1e-9)


def test_kml_tracks_carry_one_time_per_waypoint(mission) -> None:
    _, data = mission
    root = ET.fromstring(mission_kml(data))
    ns = {"k": "http://www.opengis.net/kml/2.2", "gx": "http://www.google.com/kml/ext/2.2"}
    tracks = root.findall(".//gx:Track", ns)
    assert len(tracks) == len(data["vehicles"])
    for track, v in zip(tracks, data["vehicles"], strict=True):
        whens = [np.datetime64(w.text.rstrip("Z")) for w in track.findall("k:when", ns)]
        seconds = (np.array(whens) - np.datetime64("2000-01-01T00:00:00")) / np.timedelta64(1, "ms") / 1e3
        np.testing.assert_allclose(seconds, np.asarray(v["waypoints"])[:, 0], atol=1e-3)
        assert len(track.findall("gx:coord", ns)) == len(whens)


def test_geojson_passes_rfc_7946_with_a_clockwise_fence(mission) -> None:
    _, data = mission
    fence = np.asarray(data["geofence"]["polygon_m"])
    x, y = fence[:, 0], fence[:, 1]
    assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0  # the input winds clockwise
    doc = mission_geojson(data)
    assert rfc7946_problems(doc) == []
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert kinds.count("path") == kinds.count("station") == 2 and kinds.count("launch") == 1
    for f in doc["features"]:
        if f["properties"]["kind"] == "path":
            v = next(v for v in data["vehicles"] if v["name"] == f["properties"]["vehicle"])
            wp = np.asarray(v["waypoints"])
            np.testing.assert_allclose(np.asarray(f["geometry"]["coordinates"])[:, ::-1], geodetic(wp[:, 1:3]))
            assert f["properties"]["t_s"] == wp[:, 0].tolist() and f["properties"]["height_m"] == wp[:, 3].tolist()
            np.testing.assert_allclose(f["properties"]["alt_amsl_m"], ALT_AMSL_M + wp[:, 3])


def test_manifest_has_the_columns_and_one_row_per_vehicle(mission, capsys) -> None:
    folder, data = mission
    assert run(capsys, "export", folder / "m.json", "--format", "manifest", "--out", folder / "m.csv")[0] == 0
    rows = list(csv.DictReader(io.StringIO((folder / "m.csv").read_text())))
    assert list(rows[0]) == [
        "vehicle",
        "role",
        "target_name",
        "launch",
        "pad",
        "takeoff_s",
        "on_station_s",
        "leave_station_s",
        "landed_s",
        "station_lat_deg",
        "station_lon_deg",
        "station_height_m",
        "energy_wh",
        "reserve_wh",
    ]
    assert [r["vehicle"] for r in rows] == ["uav-0", "fbs"]
    for row, v in zip(rows, data["vehicles"], strict=True):
        wp = np.asarray(v["waypoints"])
        assert float(row["takeoff_s"]) == wp[0, 0] and float(row["landed_s"]) == wp[-1, 0]
        assert float(row["on_station_s"]) == v["on_station_s"] and float(row["leave_station_s"]) == v["leave_station_s"]
        lat, lon = geodetic([v["station"][:2]])[0]
        assert (float(row["station_lat_deg"]), float(row["station_lon_deg"])) == pytest.approx((lat, lon), abs=1e-12)
        assert float(row["station_height_m"]) == v["station"][2] and float(row["reserve_wh"]) == v["reserve_wh"]
        assert row["target_name"] == (v["target_name"] or "") and row["pad"] == str(v["pad"])


@pytest.mark.parametrize("name", ["../evil", ".hidden", "a/b", "", "uav 0"])
def test_a_vehicle_name_that_is_no_plain_file_name_is_refused(name: str) -> None:
    data = hand_mission()
    data["vehicles"][0]["name"] = name
    with pytest.raises(ValueError, match="cannot name a plan file"):
        mission_plans(data, "qgc")


# --- a deployment (a result), in Python --------------------------------------------------


@pytest.fixture(scope="module")
def solved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    folder = tmp_path_factory.mktemp("export")
    assert main(["scenario", "import", str(EXAMPLE), "--out", str(folder / "s.toml")]) == 0
    assert main(["solve", str(folder / "s.toml"), "--out", str(folder / "r.json")]) == 0
    from uavjrc.scenario.result import SolveResult

    return folder, SolveResult.from_dict(json.loads((folder / "r.json").read_text()))


def test_deployment_kml_is_valid_and_gdal_puts_the_fbs_and_every_uav_in_place(solved) -> None:
    folder, result = solved
    (folder / "r.kml").write_text(result.to_kml())
    assert kml_schema_errors(folder / "r.kml", "ogckml22.xsd") == []  # no gx element: plain OGC KML 2.2
    by_name = {f["fields"]["Name"]: f for f in ogr_features(folder / "r.kml")}
    points = np.vstack([result.uavs, result.fbs[None, :]])
    names = [f"uav-{m}" for m in range(len(result.uavs))] + ["fbs"]
    lonlat = geodetic(points[:, :2])[:, ::-1]
    for k, name in enumerate(names):
        np.testing.assert_allclose(by_name[name]["coords"][0], [*lonlat[k], points[k, 2]], atol=1e-9)
        if name != "fbs":  # both ends of the links too
            link = np.asarray(by_name[f"{name} to fbs"]["coords"])
            np.testing.assert_allclose(link, [[*lonlat[k], points[k, 2]], [*lonlat[-1], points[-1, 2]]], atol=1e-9)
    assert "np.float64" not in (folder / "r.kml").read_text()


def test_deployment_geojson_passes_rfc_7946_with_heights_as_properties(solved) -> None:
    _, result = solved
    doc = result.to_geojson()
    assert rfc7946_problems(doc) == []
    uav = next(f for f in doc["features"] if f["properties"]["kind"] == "uav")
    assert len(uav["geometry"]["coordinates"]) == 2 and uav["properties"]["height_m"] == result.uavs[0, 2]
    row = result.table()[0]
    for key in ("gamma", "rate_bps", "radar_snr_db", "radar_range_m"):
        assert uav["properties"][key] == pytest.approx(row[key], rel=1e-12)


def test_export_without_origin_exits_2_with_one_line(tmp_path: Path, capsys) -> None:
    solve(Scenario.demo(), "djrc").to_json(tmp_path / "r.json")
    for fmt in ("geojson", "kml", "qgc", "wpl", "manifest"):
        out = tmp_path / f"out-{fmt}"
        code, _, err = run(capsys, "export", tmp_path / "r.json", "--format", fmt, "--out", out)
        assert code == 2 and err.count("\n") == 1
        assert err.startswith(f"uavjrc: error: {tmp_path / 'r.json'}: origin: has no origin")
        assert not out.exists()


@pytest.mark.parametrize(
    ("content", "expected"),
    [("", "invalid JSON"), ("[1]", "must hold a JSON object"), ('{"origin": {"lat_deg": 1}}', "missing")],
)
def test_export_bad_input_file(content: str, expected: str, tmp_path: Path, capsys) -> None:
    path = tmp_path / "r.json"
    path.write_text(content)
    code, _, err = run(capsys, "export", path, "--format", "kml", "--out", tmp_path / "r.kml")
    assert code == 2 and err.count("\n") == 1 and expected in err
    assert not (tmp_path / "r.kml").exists()


def test_options_of_other_formats_are_refused(mission, tmp_path: Path, capsys) -> None:
    folder, _ = mission
    for args, field in (
        (("--format", "kml", "--firmware", "px4"), "--firmware"),
        (("--format", "qgc", "--start", "2026-01-01T00:00:00Z"), "--start"),
        (("--format", "kml", "--start", "yesterday"), "--start"),
        (("--format", "qgc", "--launch", "42.6,13.29"), "--launch"),
    ):
        code, _, err = run(capsys, "export", folder / "m.json", *args, "--out", tmp_path / "x")
        assert code == 2 and err.count("\n") == 1 and f"error: {field}" in err, err
        assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("command", [["export", "--format", "geojson"], ["export", "--format", "kml"], ["view"]])
def test_out_may_not_replace_the_input(mission, command, tmp_path: Path, capsys) -> None:
    folder, _ = mission
    target = tmp_path / "m.json"
    target.write_text((folder / "m.json").read_text())
    before = target.read_bytes()
    code, _, err = run(capsys, command[0], target, *command[1:], "--out", target)
    assert code == 2 and "--out: is the input file" in err
    assert target.read_bytes() == before


# --- a planned mission (the planner's, not the hand-built one) -----------------------------


def _check_plan_against_mission(items: list[dict], v: dict, victim: np.ndarray) -> None:
    """The items of one plan against its vehicle's waypoints, by the documented rules (module docstring)."""
    wp = np.asarray(v["waypoints"])
    latlon = geodetic(wp[:, 1:3])
    commands = [it["command"] for it in items]
    assert commands[0] == TAKEOFF and commands[-1] == LAND and commands.count(LOITER_TIME) == 1
    takeoff, land = items[0]["params"], items[-1]["params"]
    assert takeoff[4:6] == pytest.approx(latlon[0], abs=1e-9) and takeoff[6] == pytest.approx(wp[1, 3])
    assert land[4:6] == pytest.approx(latlon[-1], abs=1e-9) and land[6] == 0
    loiter = items[commands.index(LOITER_TIME)]["params"]
    assert loiter[0] == pytest.approx(v["leave_station_s"] - v["on_station_s"])
    station = geodetic([v["station"][:2]])[0]
    assert loiter[4:7] == pytest.approx([*station, v["station"][2]], abs=1e-9)
    if v["role"] == "uav":
        roi = items[commands.index(LOITER_TIME) - 1]["params"]
        assert items[commands.index(LOITER_TIME) - 1]["command"] == ROI
        assert roi[4:7] == pytest.approx([*victim, 0.0], abs=1e-9)
    # every positioned item is a waypoint of the path, in the path's order
    rows = [k for k, it in enumerate(items) if it["command"] in (WAYPOINT, LOITER_TIME)]
    cursor = 0
    for k in rows:
        p = items[k]["params"]
        near = np.flatnonzero(
            (np.abs(latlon[:, 0] - p[4]) < 1e-9)
            & (np.abs(latlon[:, 1] - p[5]) < 1e-9)
            & (np.abs(wp[:, 3] - p[6]) < 1e-6)
        )
        later = near[near >= cursor]
        assert later.size, f"item {k} is not a later waypoint of {v['name']}"
        cursor = int(later[0])
    # every speed set is the horizontal speed of one of the path's legs
    dt = np.diff(wp[:, 0])
    legs = np.hypot(*np.diff(wp[:, 1:3], axis=0).T) / dt
    for it in items:
        if it["command"] == CHANGE_SPEED:
            assert np.min(np.abs(legs - it["params"][1])) < 1e-6


def test_a_result_is_planned_first_and_its_plans_load_in_mavsdk(solved, capsys) -> None:
    folder, result = solved
    assert run(capsys, "mission", folder / "r.json", "--out", folder / "m.json")[0] == 0
    mission = json.loads((folder / "m.json").read_text())
    from_result, from_mission = folder / "plans-r", folder / "plans-m"
    assert run(capsys, "export", folder / "r.json", "--format", "qgc", "--out", from_result)[0] == 0
    assert run(capsys, "export", folder / "m.json", "--format", "qgc", "--out", from_mission)[0] == 0
    plans = sorted(from_mission.glob("*.plan"))
    assert [p.name for p in sorted(from_result.glob("*.plan"))] == [p.name for p in plans]
    for p in plans:
        assert (from_result / p.name).read_text() == p.read_text()
    targets = geodetic(np.asarray(mission["targets"])[:, :2])
    counts = {}
    for p in plans:
        v = next(v for v in mission["vehicles"] if v["name"] == p.stem)
        items = json.loads(p.read_text())["mission"]["items"]
        _check_plan_against_mission(items, v, targets[v["target"]] if v["target"] is not None else None)
        counts[p.stem] = len(items)
    proc = subprocess.run(
        [sys.executable, str(MAVSDK_IMPORT), *map(str, plans)], capture_output=True, text=True, timeout=90, check=True
    )
    found = json.loads(proc.stdout)
    for k, p in enumerate(plans):
        assert len(found[str(PX4_GENERIC)][k]["mission"]) == counts[p.stem]
        assert len(found[str(ARDUPILOT)][k]["mission"]) == counts[p.stem] + 1  # with home
    assert len(result.uavs) + 1 == len(plans)


def test_three_sites_give_three_rally_points_and_homes_at_each_vehicles_pad(solved, tmp_path: Path, capsys) -> None:
    folder, result = solved
    lo, hi = result.geo.geofence_deg.min(axis=0), result.geo.geofence_deg.max(axis=0)
    mid = (lo + hi) / 2
    sites = [
        f"{mid[0] + d[0] * (hi[0] - lo[0]) * 0.3},{mid[1] + d[1] * (hi[1] - lo[1]) * 0.3}x2"
        for d in ((-1, 0), (1, 0.5), (0.2, -0.8))
    ]
    args = ["export", folder / "r.json", "--format", "qgc", "--out", tmp_path / "p"]
    for s in sites:
        args += ["--launch", s]
    code, _, err = run(capsys, *args)
    assert code == 0, err
    for p in (tmp_path / "p").glob("*.plan"):
        plan = json.loads(p.read_text())
        rally = np.asarray(plan["rallyPoints"]["points"])[:, :2]
        assert len(rally) == 3
        home = plan["mission"]["plannedHomePosition"]
        takeoff = plan["mission"]["items"][0]["params"]
        assert home[:2] == pytest.approx(takeoff[4:6], abs=1e-12) and home[2] == 0.0
        assert np.min(np.hypot(*(rally - np.array(home[:2])).T)) < 1e-3  # its pad is at one of the sites


def test_planned_mission_maps_are_valid_and_gdal_finds_every_station(solved, tmp_path: Path, capsys) -> None:
    folder, _ = solved
    args = ["mission", folder / "r.json", "--out", tmp_path / "m.json", "--launch", "42.6262,13.2870x2"]
    assert run(capsys, *args, "--launch", "42.6318,13.2965x2")[0] == 0
    mission = json.loads((tmp_path / "m.json").read_text())
    assert run(capsys, "export", tmp_path / "m.json", "--format", "kml", "--out", tmp_path / "m.kml")[0] == 0
    assert run(capsys, "export", tmp_path / "m.json", "--format", "geojson", "--out", tmp_path / "m.geojson")[0] == 0
    assert kml_schema_errors(tmp_path / "m.kml") == []
    assert rfc7946_problems(json.loads((tmp_path / "m.geojson").read_text())) == []
    by_name = {f["fields"]["Name"]: f for f in ogr_features(tmp_path / "m.kml")}
    alt = {s["name"]: s["alt_amsl_m"] for s in mission["launch"]}
    for v in mission["vehicles"]:
        lat, lon = geodetic([v["station"][:2]])[0]
        expected = [lon, lat, alt[v["launch"]] + v["station"][2]]
        np.testing.assert_allclose(by_name[v["name"]]["coords"][0], expected, atol=1e-9)
        assert len(by_name[f"{v['name']} path"]["coords"]) == len(v["waypoints"])
    for s in mission["launch"]:
        np.testing.assert_allclose(by_name[s["name"]]["coords"][0][:2], [s["lon_deg"], s["lat_deg"]], atol=1e-9)


def test_a_first_leg_that_is_not_straight_up_keeps_its_waypoint() -> None:
    data = hand_mission()
    wp = data["vehicles"][0]["waypoints"]
    wp[1][1] += 3.0  # the climb ends 3 m east of the pad (0.75 m/s over its 4 s)
    items = json.loads(mission_plans(data, "qgc")["uav-0.plan"])["mission"]["items"]
    assert [it["command"] for it in items[:3]] == [TAKEOFF, CHANGE_SPEED, WAYPOINT]
    assert items[1]["params"][1] == pytest.approx(0.75)
    assert items[2]["params"][4:6] == pytest.approx(geodetic([wp[1][1:3]])[0], abs=1e-12)


def test_a_launch_site_outside_the_fence_writes_no_plan(solved, tmp_path: Path, capsys) -> None:
    folder, _ = solved
    out = tmp_path / "plans"
    code, _, err = run(capsys, "export", folder / "r.json", "--format", "qgc", "--out", out, "--launch", "42.70,13.29")
    assert code == 2 and err.count("\n") == 1 and err.startswith("uavjrc: error: --launch: 42.70,13.29: ")
    assert not out.exists()
