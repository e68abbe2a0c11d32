"""Flyable missions (uavjrc.flight): power model, continuous separation check, planner, JSON, scenario tables.

Numbers are pinned from the equations written out here (Zeng-Xu-Zhang 2019 eq. 12, the
leg times of docs/mission.md) or from an independent sampled distance check, never
from the planner's own output.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from uavjrc import Scenario, SolveResult, load_scenario, solve
from uavjrc.core.errors import InputError
from uavjrc.flight import (
    LaunchSite,
    Mission,
    VehicleParams,
    check_separation,
    load_mission,
    make_vehicle,
    makespan_lower_bound,
    plan_mission,
)
from uavjrc.flight.mission import speed_excess
from uavjrc.flight.planner import pad_assignment


def zeng_power(v: float, p0=79.86, pi=88.63, utip=120.0, v0=4.03, d0=0.6, rho=1.225, s=0.05, a=0.503) -> float:
    """Eq. (12) of Zeng, Xu, Zhang 2019, written out term by term."""
    blade = p0 * (1 + 3 * v**2 / utip**2)
    induced = pi * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
    parasite = 0.5 * d0 * rho * s * a * v**3
    return blade + induced + parasite


def sampled_min_distance(paths: list[np.ndarray], dt: float = 0.05) -> tuple[float, int]:
    """Least distance over every pair sampled every ``dt`` seconds while both are airborne, and how many
    pairs ever come closer than... (independent of uavjrc: plain interpolation of the waypoints)."""
    best = math.inf
    for i in range(len(paths)):
        for j in range(i + 1, len(paths)):
            a, b = paths[i], paths[j]
            lo, hi = max(a[0, 0], b[0, 0]), min(a[-1, 0], b[-1, 0])
            if hi < lo:
                continue
            t = np.append(np.arange(lo, hi, dt), hi)
            pa = np.column_stack([np.interp(t, a[:, 0], a[:, c]) for c in (1, 2, 3)])
            pb = np.column_stack([np.interp(t, b[:, 0], b[:, c]) for c in (1, 2, 3)])
            best = min(best, float(np.sqrt(((pa - pb) ** 2).sum(axis=1)).min()))
    return best, 0


# --- power model ----------------------------------------------------------------------


def test_level_power_is_zeng_eq12_with_table_i_defaults() -> None:
    vp = VehicleParams()
    assert vp.hover_power_w == pytest.approx(79.86 + 88.63, rel=1e-15)
    for v in (0.0, 3.0, 10.0, 18.0, 30.0):
        assert float(vp.level_power_w(v)) == pytest.approx(zeng_power(v), rel=1e-12)
    # climbing adds m g w; descending adds nothing
    assert float(vp.flight_power_w(10.0, 2.0)) == pytest.approx(zeng_power(10.0) + 2.0 * 9.81 * 2.0, rel=1e-12)
    assert float(vp.flight_power_w(10.0, -2.0)) == pytest.approx(zeng_power(10.0), rel=1e-12)
    assert vp.usable_wh == pytest.approx(80.0) and vp.reserve_wh == pytest.approx(20.0)


def test_vehicle_table_errors_name_the_field() -> None:
    with pytest.raises(InputError, match=r"s\.toml: vehicle\.cruise_speed_m_per_s: must be greater than 0"):
        make_vehicle({"cruise_speed_m_per_s": 0}, "s.toml")
    with pytest.raises(InputError, match=r"vehicle\.cruise_sped_m_per_s: unknown key; did you mean"):
        make_vehicle({"cruise_sped_m_per_s": 3}, "s.toml")
    with pytest.raises(InputError, match=r"fbs_vehicle\.reserve_fraction"):
        make_vehicle({"reserve_fraction": 1.0}, "s.toml", "fbs_vehicle")
    with pytest.raises(InputError, match=r"vehicle\.battery_wh: must be a number"):
        make_vehicle({"battery_wh": "100"}, "s.toml")


# --- the continuous check ---------------------------------------------------------------


def test_crossing_paths_closest_approach_is_exact_between_samples() -> None:
    # A flies +x at 10 m/s, B flies +y at 10 m/s 3 m higher; they cross the same point at t = 5.05 s
    a = np.array([[0.0, -50.5, 0.0, 20.0], [10.0, 49.5, 0.0, 20.0]])
    b = np.array([[0.0, 0.0, -50.5, 23.0], [10.0, 0.0, 49.5, 23.0]])
    report = check_separation([a, b], 10.0)
    assert report.min_distance_m == pytest.approx(3.0, abs=1e-9)
    assert report.time_s == pytest.approx(5.05, abs=1e-9)
    assert [(c.first, c.second) for c in report.conflicts] == [(0, 1)]
    # sampled once a second the pair never looks closer than sqrt(2) * 0.5 m ... from 3 m: the samples miss it
    t = np.arange(0.0, 10.1, 1.0)
    d = np.hypot(np.hypot(10 * t - 50.5, 10 * t - 50.5), 3.0)
    assert d.min() > report.min_distance_m + 0.05


def test_only_airborne_vehicles_count() -> None:
    # one lands on a point at t = 10, the other takes off from it at t = 11
    a = np.array([[0.0, 0.0, 0.0, 0.0], [5.0, 0.0, 0.0, 10.0], [10.0, 0.0, 0.0, 0.0]])
    b = np.array([[11.0, 0.0, 0.0, 0.0], [16.0, 0.0, 0.0, 10.0]])
    report = check_separation([a, b], 10.0)
    assert report.ok and math.isinf(report.min_distance_m) and report.pair is None
    # overlapping by one instant at the pad counts: distance 0 there
    c = np.array([[10.0, 0.0, 0.0, 0.0], [15.0, 0.0, 0.0, 10.0]])
    assert check_separation([a, c], 10.0).min_distance_m == pytest.approx(0.0, abs=1e-12)


def test_continuous_check_matches_dense_sampling_on_random_paths() -> None:
    rng = np.random.default_rng(7)
    for _ in range(40):
        paths = []
        for _ in range(4):
            k = int(rng.integers(2, 7))
            t = np.cumsum(rng.uniform(0.1, 3.0, k)) + rng.uniform(-2, 2)
            paths.append(np.column_stack([t, rng.uniform(0, 20, (k, 3))]))
        exact = check_separation(paths, 0.0).min_distance_m
        sampled, _ = sampled_min_distance(paths, dt=1e-3)
        if math.isinf(sampled):
            assert math.isinf(exact)
            continue
        assert exact <= sampled + 1e-9  # never above any sample
        assert sampled - exact < 0.03  # and speeds below 20 m/s move at most 0.02 m between samples


def test_planner_leg_pair_search_agrees_with_the_sampled_distance_below_the_separation() -> None:
    """The planner's sparse search (only legs that overlap in time and lie close) finds every pair closer than
    the separation, with the distance a dense independent sampling gives, and calls the rest inf or farther."""
    from uavjrc.flight.planner import _leg_pair_minima
    from uavjrc.flight.separation import stack_paths

    rng = np.random.default_rng(11)
    sep, below = 6.0, 0
    for _ in range(60):
        k = int(rng.integers(2, 7))
        pair = []
        for _ in range(2):
            t = np.cumsum(rng.uniform(0.1, 3.0, k)) + rng.uniform(-2, 2)
            pair.append(np.column_stack([t, rng.uniform(0, 20, (k, 3))]))
        ta, pa = stack_paths(pair[:1])
        tb, pb = stack_paths(pair[1:])
        dist, _ = _leg_pair_minima(ta, pa, tb, pb, sep)
        sampled, _ = sampled_min_distance(pair, dt=1e-3)
        if sampled < sep - 0.03:
            below += 1
            assert dist[0] == pytest.approx(sampled, abs=0.03)
        else:
            assert dist[0] >= sep - 0.03 or np.isinf(dist[0])
    assert below >= 10  # the case that matters was exercised


# --- hand-computed mission ---------------------------------------------------------------


def _result(uavs: list[list[float]], fbs: list[float], extra: dict | None = None) -> SolveResult:
    data = {
        "targets": [[u[0], u[1], 0.0] for u in uavs],
        "uavs": uavs,
        "gamma": [0.5] * len(uavs),
        "fbs": fbs,
        **(extra or {}),
    }
    return SolveResult.from_dict(data)


def test_parameters_change_paths_and_energies_as_computed_by_hand() -> None:
    vp = make_vehicle(
        {
            "cruise_speed_m_per_s": 12.0,
            "climb_speed_m_per_s": 4.0,
            "descent_speed_m_per_s": 3.0,
            "takeoff_height_m": 15.0,
            "separation_m": 20.0,
            "battery_wh": 150.0,
            "mass_kg": 3.0,
            "payload_power_w": 40.0,
        }
    )
    uav, fbs = [800.0, 100.0, 40.0], [600.0, 800.0, 70.0]
    fvp = make_vehicle({"battery_wh": 300.0}, base=vp)  # lands long after the UAV: no landing slot to share
    mission = plan_mission(_result([uav], fbs), vehicle=vp, fbs_vehicle=fvp)
    u, f = mission.by_name("uav-0"), mission.by_name("fbs")
    g = 9.81
    # longest first: the FBS (1000 m) before the UAV (806.2 m), both vertical to 15 m at 4 m/s first
    d_f, d_u = 1000.0, math.hypot(800.0, 100.0)
    assert f.takeoff_s == 0.0
    np.testing.assert_allclose(f.waypoints[1], [15.0 / 4.0, 0.0, 0.0, 15.0], atol=1e-12)
    assert f.on_station_s == pytest.approx(15.0 / 4.0 + d_f / 12.0, rel=1e-12)  # horizontal limit: 83.3 s > 55/4
    # the UAV takes off when the FBS, leaving the column at 12 m/s with climb rate b, is 20 m away at every instant:
    # both climb at 4 m/s 4*dt apart, then the gap closes at c = 4 - b: dt = 20 sqrt(1 + (c/12)^2) / 4
    b = 55.0 / (d_f / 12.0)
    dt = 20.0 * math.sqrt(1.0 + ((4.0 - b) / 12.0) ** 2) / 4.0
    assert u.takeoff_s == pytest.approx(dt, rel=1e-12)
    assert u.on_station_s == pytest.approx(dt + 15.0 / 4.0 + d_u / 12.0, rel=1e-12)
    assert mission.summary["time_to_full_service_s"] == pytest.approx(f.on_station_s, rel=1e-12)
    # lower bound: releases 0 and 20/4 s, longest first
    bound = max(15 / 4 + d_f / 12, 5.0 + 15 / 4 + d_u / 12)
    assert mission.summary["makespan_lower_bound_s"] == pytest.approx(bound, rel=1e-12)
    # energy of the UAV: climb, climbing transit, station, descending return, landing
    vz = 25.0 / (d_u / 12.0)
    e_out = (15 / 4) * (zeng_power(0) + 3 * g * 4) + (d_u / 12) * (zeng_power(12) + 3 * g * vz)
    e_back = (d_u / 12) * zeng_power(12) + (15 / 3) * zeng_power(0)
    station = zeng_power(0) + 40.0
    serve = (120.0 * 3600.0 - e_out - e_back) / station  # usable 150 * 0.8 Wh
    # it serves until what is left is its return plus its reserve
    assert u.leave_station_s - u.on_station_s == pytest.approx(serve, rel=1e-9)
    assert u.energy_wh == pytest.approx(120.0, rel=1e-9) and u.reserve_wh == pytest.approx(30.0, rel=1e-9)
    assert u.landed_s == pytest.approx(u.leave_station_s + d_u / 12 + 5.0, rel=1e-12)
    for v in mission.vehicles:
        assert speed_excess(v.waypoints, vp) is None
        assert v.waypoints[0, 3] == 0.0 and v.waypoints[-1, 3] == 0.0
    assert mission.summary["min_separation_m"] >= 20.0 * (1 - 1e-9)
    # slower and safer: the same layout with defaults spaces the takeoffs by 10 m / 3 m/s, not 5.19 s
    default = plan_mission(_result([uav], fbs))
    b0 = 60.0 / (d_f / 10.0)
    assert default.by_name("uav-0").takeoff_s == pytest.approx(10.0 * math.sqrt(1 + ((3 - b0) / 10) ** 2) / 3.0)


def test_lower_bound_pairs_earliest_release_with_longest_flight() -> None:
    # 3 vehicles, 1 pad, spacing 4: releases 0, 4, 8 -> longest first: max(10+0, 7+4, 1+8) = 11
    assert makespan_lower_bound(np.array([7.0, 1.0, 10.0]), 1, 4.0) == 11.0
    # two pads release two at a time
    assert makespan_lower_bound(np.array([7.0, 1.0, 10.0]), 2, 4.0) == 10.0
    # brute force over every order agrees
    import itertools

    p = np.array([5.0, 9.0, 2.0, 6.0])
    brute = min(max(k * 3.0 + p[o[k]] for k in range(4)) for o in itertools.permutations(range(4)))
    assert makespan_lower_bound(p, 1, 3.0) == brute
    # pads that differ (two sites): brute force over every split, each pad longest first
    rng = np.random.default_rng(3)
    for _ in range(20):
        flights = rng.uniform(1.0, 20.0, (6, 2))
        best = math.inf
        for split in itertools.product((0, 1), repeat=6):
            worst = 0.0
            for q in (0, 1):
                on = sorted((flights[j, q] for j in range(6) if split[j] == q), reverse=True)
                worst = max([worst, *(k * 2.5 + f for k, f in enumerate(on))])
            best = min(best, worst)
        bound, pad, slot = pad_assignment(flights, 2, 2.5)
        assert bound == pytest.approx(best, rel=1e-12)
        assert max(slot[j] * 2.5 + flights[j, pad[j]] for j in range(6)) == pytest.approx(bound, rel=1e-12)


def test_refusals_name_the_site_or_the_vehicle_and_the_shortfall() -> None:
    r = _result([[800.0, 100.0, 40.0]], [600.0, 800.0, 70.0])
    with pytest.raises(
        InputError, match=r"r\.json: launch\[0\]: the site 'far' at \(-5\.00, 0\.00\) m lies 5\.0 m outside the area"
    ):
        plan_mission(r, [LaunchSite("far", -5.0, 0.0)], source="r.json")
    with pytest.raises(InputError, match=r"launch\[0\]: pad 1 of the site 'edge'"):
        plan_mission(r, [LaunchSite("edge", 1000.0, 0.0, pads=2)])
    small = make_vehicle({"battery_wh": 5.0})
    # defaults: up 10 m at 3 m/s, 806.2 m at 10 m/s climbing 30 m, back at 10 m/s, down 10 m at 2 m/s
    d = math.hypot(800.0, 100.0)
    need = (10 / 3) * (zeng_power(0) + 2 * 9.81 * 3) + (d / 10) * (zeng_power(10) + 2 * 9.81 * 30 / (d / 10))
    need = (need + (d / 10) * zeng_power(10) + 5.0 * zeng_power(0)) / 3600.0
    message = rf"r\.json: uav-0: cannot reach its station .* needs {need:.2f} Wh .* \(short by {need - 4.0:.2f} Wh\)"
    with pytest.raises(InputError, match=message):
        plan_mission(r, vehicle=small, fbs_vehicle=VehicleParams(), source="r.json")


def test_stations_closer_than_the_separation_are_refused() -> None:
    r = _result([[500.0, 500.0, 40.0], [505.0, 500.0, 40.0]], [600.0, 600.0, 60.0])
    with pytest.raises(InputError, match=r"stations of uav-0 and uav-1 are 5\.000 m apart"):
        plan_mission(r)


# --- a small version of the study: random layouts, one and three sites -------------------


def _study_case(n: int, seed: int, sites: list[LaunchSite] | None) -> tuple[Mission, float]:
    result = solve(Scenario.random(n, seed), "djrc+")
    mission = plan_mission(result, sites)
    sampled, _ = sampled_min_distance([v.waypoints for v in mission.vehicles], dt=0.05)
    return mission, sampled


THREE_SITES = [
    LaunchSite("south-west", 0.0, 0.0),
    LaunchSite("east", 1000.0, 500.0),
    LaunchSite("north", 300.0, 1000.0),
]


@pytest.mark.parametrize(("n", "seed", "sites", "ratio"), [(10, 0, None, 1.15), (10, 1, THREE_SITES, 1.3)])
def test_random_layouts_are_separated_near_the_bound_and_use_their_energy(n, seed, sites, ratio) -> None:
    mission, sampled = _study_case(n, seed, sites)
    s = mission.summary
    assert s["min_separation_m"] >= 10.0 * (1 - 1e-9)
    assert sampled >= 10.0 * (1 - 1e-9)
    assert s["time_to_full_service_s"] <= ratio * s["makespan_lower_bound_s"]
    used = [v.energy_wh / mission.vehicle.usable_wh for v in mission.vehicles]
    assert float(np.median(used)) >= 0.9
    assert all(v.reserve_wh >= mission.vehicle.reserve_wh * (1 - 1e-9) for v in mission.vehicles)


@pytest.mark.slow
@pytest.mark.parametrize("sites", ["one", "three"])
def test_study_20_layouts_of_10_20_50(sites: str) -> None:
    """The done-when study: 20 seeds x {10, 20, 50} UAVs; prints the table docs/mission.md quotes."""
    limit = 1.15 if sites == "one" else 1.3
    rows = []
    for n in (10, 20, 50):
        ratios, used, seps, sampled_seps = [], [], [], []
        for seed in range(20):
            mission, sampled = _study_case(n, seed, None if sites == "one" else THREE_SITES)
            s = mission.summary
            ratios.append(s["time_to_full_service_s"] / s["makespan_lower_bound_s"])
            used.append(s["energy_used_fraction_median"])
            seps.append(s["min_separation_m"])
            sampled_seps.append(sampled)
        rows.append((n, np.mean(ratios), np.max(ratios), np.mean(used), np.min(used), min(seps), min(sampled_seps)))
        assert min(seps) >= 10.0 * (1 - 1e-9) and min(sampled_seps) >= 10.0 * (1 - 1e-9)
        assert np.max(ratios) <= limit and np.min(used) >= 0.9
    print(f"\n{sites} site(s): n, ratio mean, ratio worst, median energy mean, worst, min sep exact, min sep sampled")
    for row in rows:
        print(" ".join(f"{v:.4f}" if isinstance(v, float) else str(v) for v in row))


# --- JSON ------------------------------------------------------------------------------


def test_mission_json_round_trip_and_strict_loading(tmp_path: Path) -> None:
    mission = plan_mission(solve(Scenario.random(4, 2), "djrc+"))
    path = tmp_path / "m.json"
    mission.to_json(path)
    again = load_mission(path)
    assert json.dumps(again.to_dict()) == json.dumps(mission.to_dict())
    data = json.loads(path.read_text())
    assert data["schema"] == "uavjrc.mission/1"
    assert [v["name"] for v in data["vehicles"]] == ["uav-0", "uav-1", "uav-2", "uav-3", "fbs"]
    for key in ("time_to_full_service_s", "makespan_lower_bound_s", "min_separation_m", "service_until_s", "fleet"):
        assert key in data["summary"]
    # a hand edit that brings two vehicles together is refused on loading
    bad = json.loads(path.read_text())
    bad["vehicles"][1]["waypoints"] = bad["vehicles"][0]["waypoints"]
    bad["vehicles"][1]["on_station_s"] = bad["vehicles"][0]["on_station_s"]
    bad["vehicles"][1]["leave_station_s"] = bad["vehicles"][0]["leave_station_s"]
    with pytest.raises(InputError, match=r"vehicles: uav-0 and uav-1 come 0\.000 m apart"):
        Mission.from_dict(bad, "m.json")
    fast = json.loads(path.read_text())
    fast["vehicles"][0]["waypoints"][2][0] = fast["vehicles"][0]["waypoints"][1][0] + 1.0
    with pytest.raises(InputError, match=r"vehicles\[0\]\.waypoints: leg 1: horizontal speed .* exceeds 10 m/s"):
        Mission.from_dict(fast, "m.json")
    with pytest.raises(InputError, match=r"schema: must be 'uavjrc.mission/1'"):
        Mission.from_dict({**data, "schema": "x"}, "m.json")
    (tmp_path / "nan.json").write_text(path.read_text().replace('"fleet": 5', '"fleet": NaN'))
    with pytest.raises(InputError, match=r"nan\.json: invalid JSON \(NaN is not a valid JSON number\)"):
        load_mission(tmp_path / "nan.json")


# --- scenario tables, result echo, --set ---------------------------------------------------------

TOML = """
[vehicle]
cruise_speed_m_per_s = 12
battery_wh = 150.0
[fbs_vehicle]
battery_wh = 200.0
[[launch]]
name = "pad-a"
x_m = 100.0
y_m = 50.0
pads = 2
[[targets]]
x = 300.0
y = 400.0
[[targets]]
x = 700.0
y = 600.0
"""


def test_scenario_tables_resolve_round_trip_and_reach_the_result(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(TOML)
    sc = load_scenario(path)
    assert sc.vehicle.cruise_speed_m_per_s == 12.0 and sc.vehicle.battery_wh == 150.0
    assert sc.fbs_vehicle.battery_wh == 200.0 and sc.fbs_vehicle.cruise_speed_m_per_s == 12.0  # unset: the UAVs'
    assert sc.launch == (LaunchSite("pad-a", 100.0, 50.0, pads=2),)
    again = tmp_path / "again.toml"
    sc.save(again)
    back = load_scenario(again)
    assert (back.vehicle, back.fbs_vehicle, back.launch) == (sc.vehicle, sc.fbs_vehicle, sc.launch)
    result = solve(sc, "djrc+")
    data = result.to_dict()
    assert data["vehicle"]["cruise_speed_m_per_s"] == 12.0 and data["fbs_vehicle"]["battery_wh"] == 200.0
    assert data["launch"] == [{"name": "pad-a", "x_m": 100.0, "y_m": 50.0, "pads": 2, "alt_amsl_m": 0.0}]
    reread = SolveResult.from_dict(json.loads(result.to_json()))
    mission = plan_mission(reread)
    assert {v.launch for v in mission.vehicles} == {"pad-a"} and {v.pad for v in mission.vehicles} == {0, 1}
    assert mission.fbs_vehicle.battery_wh == 200.0
    over = load_scenario(path, {"vehicle.cruise_speed_m_per_s": 8, "fbs_vehicle.separation_m": 12})
    assert over.vehicle.cruise_speed_m_per_s == 8.0 and over.fbs_vehicle.separation_m == 12.0
    assert over.fbs_vehicle.cruise_speed_m_per_s == 8.0


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("[vehicle]\nspeed = 3\n", r"s\.toml: vehicle\.speed: unknown key"),
        ("[[launch]]\nx_m = 2000.0\ny_m = 0.0\n", r"s\.toml: launch\[0\]: the site 'launch-0' .* outside the area"),
        ("[[launch]]\nlat_deg = 1.0\nlon_deg = 2.0\n", r"s\.toml: launch\[0\]: lat_deg/lon_deg need an \[origin\]"),
        ("[[launch]]\nx_m = 1.0\ny_m = 0.0\npads = 0\n", r"s\.toml: launch\[0\]\.pads: must be a whole number"),
        ("[[launch]]\nx_m = 1.0\n", r"s\.toml: launch\[0\]\.y_m: missing"),
    ],
)
def test_bad_tables_are_refused_by_field(tmp_path: Path, table: str, message: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(table + "[[targets]]\nx = 300.0\ny = 400.0\n")
    with pytest.raises(InputError, match=message):
        load_scenario(path)


# --- the command line ----------------------------------------------------------------------


def _run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    from uavjrc.cli import main

    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_mission_command_plans_refuses_and_takes_overrides(tmp_path: Path, capsys) -> None:
    examples = Path(__file__).resolve().parents[1] / "examples" / "victims.geojson"
    s, r, m = tmp_path / "s.toml", tmp_path / "r.json", tmp_path / "m.json"
    assert _run(capsys, "scenario", "import", examples, "--out", s)[0] == 0
    assert "[vehicle]" in s.read_text() and "[[launch]]" in s.read_text()  # written back, ready to edit
    code, _, err = _run(capsys, "solve", s, "--method", "djrc+", "--set", "vehicle.cruise_speed_m_per_s=12", "--out", r)
    assert code == 0, err
    assert json.loads(r.read_text())["vehicle"]["cruise_speed_m_per_s"] == 12.0
    code, out, err = _run(capsys, "mission", r, "--out", m)
    assert code == 0, err
    mission = load_mission(m)
    assert out.startswith(f"wrote {m}: 6 vehicles, full service at ")
    assert mission.vehicle.cruise_speed_m_per_s == 12.0 and mission.origin is not None
    assert mission.geofence["polygon_deg"] is not None and len(mission.target_names) == 5
    # two sites, one with two pads, and a bigger battery
    lat, lon = mission.origin["lat_deg"], mission.origin["lon_deg"]
    code, out, err = _run(
        capsys, "mission", r, "--out", m, "--launch", f"{lat},{lon}x2", "--launch", f"{lat + 0.002},{lon}",
        "--set", "vehicle.battery_wh=150",
    )  # fmt: skip
    assert code == 0, err
    two = load_mission(m)
    assert [(s.name, s.pads) for s in two.launch] == [("launch-0", 2), ("launch-1", 1)]
    assert two.vehicle.battery_wh == 150.0 and two.fbs_vehicle.battery_wh == 150.0
    # refusals: one line, exit 2, nothing written
    bad = tmp_path / "bad.json"
    cases = [
        (
            ("--launch", f"{lat + 0.1},{lon}"),
            rf"--launch: {lat + 0.1},{lon}: the site 'launch-0' .* lies [0-9.]+ m outside the geofence",
        ),
        (("--set", "vehicle.battery_wh=1"), r"r\.json: (uav-\d|fbs): cannot reach its station .* by \d+\.\d\d Wh"),
        (("--set", "max_iter=3"), r"--set: max_iter: mission takes only vehicle\.KEY and fbs_vehicle\.KEY"),
        (("--set", "vehicle.speed=3"), r"--set: vehicle\.speed: unknown key"),
        (("--launch", "north"), r"--launch: expected LAT,LON in degrees"),
    ]
    for extra, message in cases:
        code, _, err = _run(capsys, "mission", r, "--out", bad, *extra)
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert __import__("re").search(message, err), err
        assert not bad.exists()
