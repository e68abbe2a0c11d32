"""Operations over time: the fixture operation, checked against independent recomputations."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from uavjrc import Scenario
from uavjrc.cli import main
from uavjrc.operations import Event, operate
from uavjrc.operations.events import load_events
from uavjrc.solvers import solve
from uavjrc.solvers.warm import adapt_warm_start

DURATION_S = 7200.0


def fixture_operation(
    n_start: int = 6, n_found: int = 8, every_s: float = 800.0, rescued: tuple[float, float] = (2500.0, 5000.0)
) -> tuple[Scenario, list[Event]]:
    """``n_start`` victims at the start, ``n_found`` found later, two rescued (the done-when fixture by default)."""
    rng = np.random.default_rng(7)
    base = Scenario.random(n_start, 11)
    sc = Scenario(base.targets, params=base.params, target_names=tuple(f"v{k}" for k in range(n_start)))
    events = [Event(400.0 + every_s * k, "victim", f"n{k}", tuple(rng.uniform(100, 900, 2))) for k in range(n_found)]
    events += [Event(rescued[0], "rescued", "v1"), Event(rescued[1], "rescued", "n2")]
    return sc, events


#: The two-hour operation of the done-when (slow), and a 40-minute one for every run.
CASES = {
    "two_hour": ({}, DURATION_S, 3000.0),
    "short": ({"n_start": 3, "n_found": 3, "every_s": 500.0, "rescued": (1000.0, 2000.0)}, 2400.0, 1500.0),
}


@pytest.fixture(scope="module", params=[pytest.param("two_hour", marks=pytest.mark.slow), "short"])
def operation(request):
    spec, duration, at = CASES[request.param]
    sc, events = fixture_operation(**spec)
    # The fault: the airframe on station for v0 at ``at`` (found by the same deterministic run).
    first = operate(sc, events, duration)
    on = [s for s in first.sorties if s.target_name == "v0" and s.on_station_s <= at < s.leave_station_s]
    victim_vehicle = on[0].vehicle
    op = operate(sc, [*events, Event(at, "vehicle_fault", victim_vehicle)], duration)
    return op, op.to_dict(), victim_vehicle, at


# --- an independent recomputation of "served" from the paper's equations (docs/model) ----------


def independent_served(doc: dict, t: float) -> set[str]:
    p = doc["params"]
    lam = p["light_speed_m_per_s"] / p["carrier_hz"]
    big_gamma = p["boltzmann_j_per_k"] * p["noise_temp_k"] * 10 ** (p["noise_figure_db"] / 10) * p["probing_loss"]
    k0 = (4 * math.pi * p["carrier_hz"] / p["light_speed_m_per_s"]) ** 2
    atten = p["los_prob"] * p["mu_los"] + p["nlos_prob"] * p["mu_nlos"]

    def where(s):
        w = np.array(s["waypoints"])
        return np.array([np.interp(t, w[:, 0], w[:, k]) for k in (1, 2, 3)])

    def gamma(s):
        g = s["gamma"]
        for when, value in s["gamma_changes"]:
            if when <= t:
                g = value
        return g

    up = [s for s in doc["sorties"] if s["role"] == "uav" and s["on_station_s"] <= t < s["leave_station_s"]]
    fbs = [s for s in doc["sorties"] if s["role"] == "fbs" and s["on_station_s"] <= t < s["leave_station_s"]]
    if not up or not fbs:
        return set()
    q = np.array([where(s) for s in up])
    g = np.array([gamma(s) for s in up])
    victims = doc["victims"]
    out = set()
    for f in fbs:
        h = 1 / (k0 * np.sum((q - where(f)) ** 2, axis=1) * atten)
        rx = g * p["p_total_w"] * p["gain_uav_tx"] * p["gain_fbs_rx"] * h
        sinr = rx / (rx.sum() - rx + p["bandwidth_comm_hz"] * p["noise_psd_w_per_hz"])
        rate = p["bandwidth_comm_hz"] * np.log2(1 + sinr)
        for k, s in enumerate(up):
            v = victims[s["target_name"]]
            known = v["known_s"] <= t and (v["rescued_s"] is None or t < v["rescued_s"])
            d = np.linalg.norm(q[k] - [v["x_m"], v["y_m"], 0.0])
            pr = (1 - g[k]) * p["p_total_w"]
            eta_min = 10 ** (p["snr_min_db"] / 10)
            reach = (
                pr
                * p["gain_uav_tx"]
                * p["gain_uav_rx"]
                * lam**2
                * p["rcs_m2"]
                / ((4 * math.pi) ** 3 * big_gamma * p["bandwidth_radar_hz"] * eta_min)
            ) ** 0.25
            if known and d <= reach * (1 + 1e-9) and rate[k] >= p["rate_min_bps"] * (1 - 1e-9):
                out.add(s["target_name"])
    return out


def test_no_false_served_sample(operation):
    _, doc, *_ = operation
    false = [(s["t_s"], n) for s in doc["samples"] for n in set(s["served"]) - independent_served(doc, s["t_s"])]
    missed = [(s["t_s"], n) for s in doc["samples"] for n in independent_served(doc, s["t_s"]) - set(s["served"])]
    assert false == [] and missed == []


def test_service_figures(operation):
    _, doc, *_ = operation
    # Two hours: the done-when's 0.95. Forty minutes: the first deployment (about 100 s from one
    # pad) and three new victims' first links weigh three times as much.
    least = 0.95 if doc["duration_s"] == DURATION_S else 0.90
    assert doc["summary"]["served_fraction"] >= least
    assert doc["summary"]["separation_conflicts"] == 0


def test_new_victims_served_within_300_s(operation):
    _, doc, *_ = operation
    for name, v in doc["victims"].items():
        if v["known_s"] > 0:
            first = next(s["t_s"] for s in doc["samples"] if name in s["served"] and s["t_s"] >= v["known_s"])
            assert first - v["known_s"] <= 300, name


def test_failed_vehicle_victim_served_again(operation):
    _, doc, vehicle, at = operation
    lost = [s for s in doc["sorties"] if s["lost"]]
    assert [s["vehicle"] for s in lost] == [vehicle]
    assert lost[0]["waypoints"][-1][0] == at  # its path stops at the fault
    again = next(s["t_s"] for s in doc["samples"] if s["t_s"] >= at and "v0" in s["served"])
    assert again - at <= 300
    assert doc["summary"]["recovery_s"] == again - at


def test_flights_are_safe_and_within_energy(operation):
    _, doc, *_ = operation
    from uavjrc.flight import check_separation

    sep = doc["vehicle"]["separation_m"]
    report = check_separation([np.array(s["waypoints"]) for s in doc["sorties"]], sep - 1e-6)
    assert report.conflicts == []
    usable = doc["vehicle"]["battery_wh"] * (1 - doc["vehicle"]["reserve_fraction"])
    assert max(s["energy_wh"] for s in doc["sorties"]) <= usable + 1e-9
    # no airframe flies within its turnaround, nor after it was lost
    by_vehicle: dict[str, list] = {}
    for s in doc["sorties"]:
        by_vehicle.setdefault(s["vehicle"], []).append(s)
    turnaround = doc["vehicle"]["turnaround_s"]
    for flights in by_vehicle.values():
        flights.sort(key=lambda s: s["waypoints"][0][0])
        for a, b in itertools.pairwise(flights):
            assert not a["lost"]
            assert b["waypoints"][0][0] >= a["waypoints"][-1][0] + turnaround - 1e-6


def test_warm_start_across_changed_targets_keeps_shared_stations():
    big = Scenario.random(21, 5)
    names = tuple(f"t{k}" for k in range(21))
    s20 = Scenario(big.targets[:20], params=big.params, target_names=names[:20])
    s21 = Scenario(big.targets, params=big.params, target_names=names)
    r20 = solve(s20, "djrc+")
    # Shuffled: matched by name, the shared targets start at their earlier stations, the new one cold.
    order = np.random.default_rng(0).permutation(21)
    shuffled = Scenario(big.targets[order], params=big.params, target_names=tuple(names[k] for k in order))
    start = adapt_warm_start(shuffled, r20)
    for row, k in enumerate(order):
        expect = r20.uavs[k] if k < 20 else [*big.targets[20], big.params.d_g_m]
        assert np.allclose(start.uavs[row], expect) or k == 20
    assert np.allclose(start.fbs, r20.fbs)
    warm = solve(s21, "djrc+", warm_start=r20)
    cold = solve(s21, "djrc+")
    assert warm.feasible or not cold.feasible
    if warm.feasible and cold.feasible:
        assert warm.evaluation.eta_total_db >= cold.evaluation.eta_total_db - 0.3


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("time_s,kind,name,x_m,y_m\n10,visitor,a,1,1\n", "row 2.kind"),
        ("time_s,kind,name,x_m,y_m\n99999,victim,a,1,1\n", "row 2.time_s"),
        ("time_s,kind,name,x_m,y_m\n10,vehicle_fault,drone-9,,\n", "row 2.name"),
        ("time_s,kind,name,x_m,y_m\n10,victim,a,5000,1\n", "row 2.position"),
        ("time_s,kind,name,x_m,y_m\n10,victim,a,1,1\n20,victim,a,2,2\n", "row 3.name"),
        ("time_s,kind,name,name,x_m,y_m\n10,victim,a,a,1,1\n", "name"),
    ],
)
def test_bad_events_refused_with_one_line(tmp_path, capsys, text, field):
    sc = tmp_path / "s.toml"
    Scenario.random(3, 0).save(sc)
    ev = tmp_path / "e.csv"
    ev.write_text(text)
    out = tmp_path / "out"
    assert main(["operate", str(sc), "--events", str(ev), "--duration-s", "600", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"uavjrc: error: {ev}: {field}:"), err
    assert not out.exists()


def test_operate_command_writes_outputs(tmp_path):
    sc = tmp_path / "s.toml"
    Scenario.random(3, 2).save(sc)
    ev = tmp_path / "e.geojson"
    ev.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    out = tmp_path / "out"
    assert main(["operate", str(sc), "--events", str(ev), "--duration-s", "900", "--out", str(out)]) == 0
    doc = json.loads((out / "operation.json").read_text())
    assert doc["schema"] == "uavjrc.operation/1"
    assert (out / "coverage.png").read_bytes()[:4] == b"\x89PNG"
    assert "plotly" in (out / "operation.html").read_text()
    assert load_events(ev, Scenario.random(3, 2), 900.0) == []


@pytest.mark.slow
def test_fleet_auto_is_the_fewest_that_serve_as_well_and_above_the_bound():
    sc = Scenario(Scenario.random(2, 3).targets, target_names=("a", "b"))
    events = [Event(300.0, "victim", "c", (700.0, 300.0))]
    auto = operate(sc, events, 2400.0, fleet="auto")
    found = auto.summary["fleet_search"]
    n = found["fleet_found"]
    assert auto.summary["fleet_uav"] == n >= math.ceil(found["lower_bound"] - 1e-9)
    open_fleet = operate(sc, events, 2400.0)
    assert n <= open_fleet.summary["fleet_uav"]
    assert auto.summary["served_fraction"] >= open_fleet.summary["served_fraction"] - 0.001
    if n > max(1, math.ceil(found["lower_bound"] - 1e-9)):
        fewer = operate(sc, events, 2400.0, fleet=n - 1).summary
        worse_fraction = fewer["served_fraction"] < open_fleet.summary["served_fraction"] - 0.001
        assert worse_fraction or fewer["max_wait_s"] > open_fleet.summary["max_wait_s"]


def test_every_sortie_of_a_geographic_operation_has_its_own_flight_plan(tmp_path):
    """plans/ holds one QGC plan per sortie, with that sortie's loiter time, takeoff first and landing last."""
    root = Path(__file__).resolve().parents[1]
    sc = tmp_path / "s.toml"
    assert main(["scenario", "import", str(root / "examples" / "victims.geojson"), "--out", str(sc)]) == 0
    ev = tmp_path / "e.geojson"
    ev.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    out = tmp_path / "out"
    assert main(["operate", str(sc), "--events", str(ev), "--duration-s", "900", "--out", str(out)]) == 0
    # plan K belongs to sorties[K] of operation.json; lost sorties have none
    sorties = {k: s for k, s in enumerate(json.loads((out / "operation.json").read_text())["sorties"]) if not s["lost"]}
    plans = sorted((out / "plans").glob("*.plan"))
    assert [p.name for p in plans] == sorted(f"sortie-{k:03d}-{s['vehicle']}.plan" for k, s in sorties.items())
    for k, s in sorties.items():
        items = json.loads((out / "plans" / f"sortie-{k:03d}-{s['vehicle']}.plan").read_text())["mission"]["items"]
        commands = [i["command"] for i in items]
        assert commands[0] == 22 and commands[-1] == 21
        loiter = [i for i in items if i["command"] == 19]
        assert len(loiter) == 1
        assert loiter[0]["params"][0] == pytest.approx(s["leave_station_s"] - s["on_station_s"], abs=1e-6)
        assert (195 in commands) == (s["role"] == "uav")


def test_check_operation_passes_the_fixture_and_names_each_kind_of_breach(operation):
    """The check run before every operation is written: clean on the fixture, and it catches a collision,
    an over-energy sortie and a flight within the turnaround when each is planted in the document."""
    import copy

    from uavjrc.operations.operation import check_operation

    _, doc, *_ = operation
    assert check_operation(doc) == []
    bad = copy.deepcopy(doc)
    bad["sorties"][0]["energy_wh"] = 1e6
    assert any("Wh usable" in p for p in check_operation(bad))
    bad = copy.deepcopy(doc)
    first, second = bad["sorties"][0], bad["sorties"][1]
    second["waypoints"] = [list(w) for w in first["waypoints"]]  # the same path at the same time
    assert any("m apart" in p for p in check_operation(bad))
    bad = copy.deepcopy(doc)
    flights = sorted(bad["sorties"], key=lambda s: s["waypoints"][0][0])
    later = next(s for s in flights[1:] if any(f["vehicle"] == s["vehicle"] for f in flights[: flights.index(s)]))
    shift = later["waypoints"][0][0] - 1.0  # take off 1 s after the operation starts: before the first landing
    later["waypoints"] = [[w[0] - shift, *w[1:]] for w in later["waypoints"]]
    assert any("turnaround" in p or "m apart" in p for p in check_operation(bad))
