"""Geographic scenarios: the ENU frame, `scenario import`, and GeoJSON round trips to 1 cm."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest
from pymap3d.vincenty import vdist, vreckon

from uavjrc import load_scenario, solve
from uavjrc.cli import main
from uavjrc.scenario.geo import MAX_RANGE_M, GeoFrame
from uavjrc.scenario.imports import import_targets

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "victims.geojson"


def ground_error_m(lat_a: np.ndarray, lon_a: np.ndarray, lat_b: np.ndarray, lon_b: np.ndarray) -> np.ndarray:
    """Straight-line distance [m] between ground points, through pymap3d's ECEF (independent of GeoFrame)."""
    a = np.array(pymap3d.geodetic2ecef(lat_a, lon_a, 0.0))
    b = np.array(pymap3d.geodetic2ecef(lat_b, lon_b, 0.0))
    return np.linalg.norm(a - b, axis=0)


def run(capsys: pytest.CaptureFixture[str], *args: Any) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def random_points(rng: np.random.Generator, origin: tuple[float, float], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground points up to MAX_RANGE_M from ``origin``, placed with pymap3d's own inverse geodesy."""
    dist = MAX_RANGE_M * np.sqrt(rng.uniform(size=n))
    azimuth = rng.uniform(0.0, 360.0, size=n)
    lat, lon = vreckon(origin[0], origin[1], dist, azimuth)
    return np.asarray(lat), np.asarray(lon)


@pytest.mark.parametrize("origin", [(42.6289, 13.2918), (-33.9, 151.2), (0.0, 179.9), (78.2, 15.6)])
def test_round_trip_geodetic_enu_geodetic_within_a_micrometre(origin: tuple[float, float]) -> None:
    rng = np.random.default_rng(11)
    lat, lon = random_points(rng, origin, 1000)
    frame = GeoFrame(*origin)
    xy = frame.to_enu(lat, lon)
    back = frame.to_geodetic(xy)
    assert np.max(ground_error_m(lat, lon, back[:, 0], back[:, 1])) < 1e-6
    # and the frame is pymap3d's ENU: east/north of the same points agree
    e, n, _ = pymap3d.geodetic2enu(lat, lon, 0.0, *origin, 0.0)
    np.testing.assert_allclose(xy, np.column_stack([e, n]), atol=1e-9)


def test_local_distances_are_geodesic_distances_near_the_origin() -> None:
    """Within 1 km the flat frame's distances match the WGS84 geodesic to a few millimetres."""
    rng = np.random.default_rng(3)
    origin = (42.6289, 13.2918)
    lat, lon = random_points(rng, origin, 50)
    close = np.hypot(*GeoFrame(*origin).to_enu(lat, lon).T) < 1000
    xy = GeoFrame(*origin).to_enu(lat[close], lon[close])
    geodesic, _ = vdist(origin[0], origin[1], lat[close], lon[close])
    np.testing.assert_allclose(np.hypot(*xy.T), geodesic, atol=5e-3)


def test_example_import_keeps_names_weights_rcs_and_the_polygon(tmp_path: Path) -> None:
    sc = import_targets(EXAMPLE)
    src = json.loads(EXAMPLE.read_text())
    points = [f for f in src["features"] if f["geometry"]["type"] == "Point"]
    assert sc.target_names == tuple(f["properties"]["name"] for f in points)
    w = np.array([f["properties"]["weight"] for f in points], dtype=float)
    np.testing.assert_allclose(sc.weights, w / w.sum())
    np.testing.assert_allclose(sc.rcs, [f["properties"].get("rcs_m2", 1.0) for f in points])
    ring = np.array(src["features"][0]["geometry"]["coordinates"][0])[:-1]
    np.testing.assert_array_equal(sc.geo.geofence_deg, ring[:, ::-1])
    fence = sc.geo.fence_enu()
    p = sc.params
    bounds = [fence[:, 0].min(), fence[:, 0].max(), fence[:, 1].min(), fence[:, 1].max()]
    assert [p.x_min_m, p.x_max_m, p.y_min_m, p.y_max_m] == bounds
    # the default origin is the centroid: the targets' local mean is near (0, 0)
    assert np.hypot(*sc.targets.mean(axis=0)) < 1.0
    # TOML round trip keeps origin, geofence and names exactly
    sc.save(tmp_path / "s.toml")
    again = load_scenario(tmp_path / "s.toml")
    assert (again.geo.lat_deg, again.geo.lon_deg) == (sc.geo.lat_deg, sc.geo.lon_deg)
    np.testing.assert_array_equal(again.geo.geofence_deg, sc.geo.geofence_deg)
    assert again.target_names == sc.target_names
    np.testing.assert_array_equal(again.targets, sc.targets)


def test_geojson_import_solve_export_puts_every_target_within_a_centimetre(tmp_path: Path, capsys) -> None:
    assert run(capsys, "scenario", "import", EXAMPLE, "--out", tmp_path / "s.toml")[0] == 0
    assert run(capsys, "solve", tmp_path / "s.toml", "--out", tmp_path / "r.json")[0] == 0
    assert run(capsys, "export", tmp_path / "r.json", "--format", "geojson", "--out", tmp_path / "r.geojson")[0] == 0
    exported = json.loads((tmp_path / "r.geojson").read_text())
    targets = [f for f in exported["features"] if f["properties"]["kind"] == "target"]
    given = [f for f in json.loads(EXAMPLE.read_text())["features"] if f["geometry"]["type"] == "Point"]
    assert [t["properties"]["name"] for t in targets] == [g["properties"]["name"] for g in given]
    lon_a, lat_a = np.array([g["geometry"]["coordinates"] for g in given]).T
    lon_b, lat_b = np.array([t["geometry"]["coordinates"] for t in targets]).T
    assert np.max(ground_error_m(lat_a, lon_a, lat_b, lon_b)) < 0.01


def test_csv_import_with_origin_and_margin(tmp_path: Path) -> None:
    path = tmp_path / "v.csv"
    path.write_text("name,lat,lon,weight,notes\nA,47.3769,8.5417,2,x\nB,47.3790,8.5450,,y\n")
    sc = import_targets(path, origin=(47.3769, 8.5417), margin_m=150.0)
    np.testing.assert_allclose(sc.targets[0], [0.0, 0.0], atol=1e-9)
    e, n, _ = pymap3d.geodetic2enu(47.3790, 8.5450, 0.0, 47.3769, 8.5417, 0.0)
    np.testing.assert_allclose(sc.targets[1], [e, n], atol=1e-9)
    np.testing.assert_allclose(sc.weights, [2 / 3, 1 / 3])
    p = sc.params
    np.testing.assert_allclose([p.x_min_m, p.x_max_m, p.y_min_m, p.y_max_m], [-150, e + 150, -150, n + 150])
    assert sc.target_names == ("A", "B") and sc.geo.geofence_deg is None


def test_solved_result_carries_origin_and_names_through_json() -> None:
    from uavjrc.scenario.result import SolveResult

    sc = import_targets(EXAMPLE)
    result = solve(sc, "djrc")
    data = json.loads(result.to_json())
    assert data["origin"] == {"lat_deg": sc.geo.lat_deg, "lon_deg": sc.geo.lon_deg}
    assert data["target_names"] == list(sc.target_names)
    back = SolveResult.from_dict(data)
    assert back.geo.lat_deg == sc.geo.lat_deg and np.array_equal(back.geo.geofence_deg, sc.geo.geofence_deg)


# --- bad input: exit 2, one line, no output ----------------------------------------

POINT = {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [13.29, 42.63]}}


def _collection(*features: dict) -> str:
    return json.dumps({"type": "FeatureCollection", "features": list(features)})


def _far_point(distance_m: float = 60_000.0) -> dict:
    lat, lon = vreckon(42.63, 13.29, distance_m, 90.0)
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [float(lon), float(lat)]}}


BAD_IMPORTS = {
    "empty.geojson": ("", "is empty"),
    "blank.csv": ("\n\n", "is empty"),
    "feature.geojson": (json.dumps(POINT), "type: must be a GeoJSON FeatureCollection, got 'Feature'"),
    "line.geojson": (
        _collection(POINT, {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}),
        "features[1]: must be a Point (a target) or a Polygon (the area), got 'LineString'",
    ),
    "lat.geojson": (
        _collection({"type": "Feature", "geometry": {"type": "Point", "coordinates": [13.29, 95.0]}}),
        "features[0].geometry.coordinates: latitude 95.0 is outside [-90, 90] degrees",
    ),
    "lat.csv": ("lat,lon\n42.6,13.2\n-91,13.2\n", "row 3: latitude -91.0 is outside [-90, 90] degrees"),
    # the centroid origin is half-way: each target lies 60 km from it
    "far.geojson": (_collection(POINT, _far_point(120_000.0)), "features[0]: lies 60.0 km from the origin"),
    "nocol.csv": ("latitude,lon\n1,2\n", "lat: needs a 'lat' column"),
    "nopoints.geojson": (_collection(), "features: holds no Point feature"),
    "bad.json": ("{nope", "invalid JSON"),
}


@pytest.mark.parametrize("name", sorted(BAD_IMPORTS))
def test_bad_import_exits_2_with_one_line(name: str, tmp_path: Path, capsys) -> None:
    text, expected = BAD_IMPORTS[name]
    path = tmp_path / name
    path.write_text(text)
    out = tmp_path / "s.toml"
    code, _, err = run(capsys, "scenario", "import", path, "--out", out)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith(f"uavjrc: error: {path}: ")
    assert expected in err
    assert not out.exists()


def test_far_target_is_measured_from_the_given_origin(tmp_path: Path, capsys) -> None:
    path = tmp_path / "far.geojson"
    path.write_text(_collection(_far_point()))
    code, _, err = run(capsys, "scenario", "import", path, "--origin", "42.63,13.29", "--out", tmp_path / "s.toml")
    assert code == 2 and "features[0]: lies 60.0 km from the origin" in err


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--origin", "95,13"], "--origin: latitude 95.0 is outside [-90, 90] degrees"),
        (["--origin", "north"], "--origin: expected LAT,LON"),
        (["--margin-m", "-5"], "--margin-m: must be a positive number"),
    ],
)
def test_bad_import_options(args: list[str], expected: str, tmp_path: Path, capsys) -> None:
    code, _, err = run(capsys, "scenario", "import", EXAMPLE, *args, "--out", tmp_path / "s.toml")
    assert code == 2 and err.count("\n") == 1 and expected in err
    assert not (tmp_path / "s.toml").exists()


def test_toml_origin_errors_name_the_field(tmp_path: Path, capsys) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[origin]\nlat_deg = 100.0\nlon_deg = 3.0\n\n[[targets]]\nx = 1.0\ny = 2.0\n")
    code, _, err = run(capsys, "scenario", "check", path)
    assert code == 2 and "origin: latitude 100.0 is outside" in err
    path.write_text("[origin]\nlat_deg = 10.0\nlon_deg = 3.0\n\n[[targets]]\nname = 7\nx = 1.0\ny = 2.0\n")
    code, _, err = run(capsys, "scenario", "check", path)
    assert code == 2 and "targets[0].name: must be a string" in err


def test_import_may_not_replace_its_input(tmp_path: Path, capsys) -> None:
    source = tmp_path / "v.csv"
    source.write_text("lat,lon\n42.63,13.29\n42.64,13.30\n")
    code, _, err = run(capsys, "scenario", "import", source, "--out", source)
    assert code == 2 and "--out: is the input file" in err
    assert source.read_text().startswith("lat,lon")


@pytest.mark.parametrize("digits", [401, 5000])
def test_huge_integer_coordinate_is_refused(digits: int, tmp_path: Path, capsys) -> None:
    huge = "1" * digits
    text = (
        '{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, '
        f'"geometry": {{"type": "Point", "coordinates": [13.0, {huge}]}}}}]}}'
    )
    (tmp_path / "big.geojson").write_text(text)
    code, _, err = run(capsys, "scenario", "import", tmp_path / "big.geojson", "--out", tmp_path / "s.toml")
    assert code == 2 and f"a {digits}-digit integer is too large" in err and "Traceback" not in err
    assert not (tmp_path / "s.toml").exists()
