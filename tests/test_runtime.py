"""The distributed runtime: agents over loopback UDP, faults, the swarm command, no leftovers."""

from __future__ import annotations

import json
import multiprocessing
import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from uavjrc import Params, Scenario, evaluate, solve
from uavjrc.cli import main
from uavjrc.runtime import json_schema, run_swarm, true_rounds
from uavjrc.runtime import udp as udp_module
from uavjrc.runtime.messages import SCHEMA, Bounds, Signer, Verifier, tag

WIDE = Params(x_max_m=3000.0, y_max_m=3000.0)  # room for 100 UAVs to take off apart
SAFETY = {"C1", "C3", "C5", "C6", "C7", "C8", "FBS_MARGIN"}  # every constraint but the goal C2


def _udp_inodes_of_this_process() -> set[str]:
    """Socket inodes held by this process that are UDP sockets (from /proc)."""
    held = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            held.add(target[8:-1])
    udp = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        with open(table) as fh:
            next(fh)
            udp |= {line.split()[9] for line in fh}
    return held & udp


def _children() -> list[int]:
    """PIDs of this process's live child processes (from /proc)."""
    me, out = os.getpid(), []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == me and fields[0] != "Z":
                out.append(int(entry))
    return out


@pytest.fixture(autouse=True)
def nothing_left_behind():
    """Every runtime test must end with no new child process and no new UDP socket left.

    Helpers that other tests of the suite started (e.g. multiprocessing's resource tracker)
    may already be there; only what appeared during the test counts.
    """
    sockets, children = _udp_inodes_of_this_process(), set(_children())
    yield
    deadline = time.monotonic() + 5
    while set(_children()) - children and time.monotonic() < deadline:
        time.sleep(0.05)
    assert set(_children()) - children == set()
    assert multiprocessing.active_children() == []
    assert _udp_inodes_of_this_process() <= sockets


def _same_deployment(a, b) -> None:
    np.testing.assert_allclose(a.uavs, b.uavs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.gamma, b.gamma, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.fbs, b.fbs, rtol=0, atol=1e-9)
    assert (a.status, a.iterations, a.feasible) == (b.status, b.iterations, b.feasible)


def _safety_breaks(result) -> list[tuple[int, str]]:
    """(round, constraint) of every safety constraint broken at the end of any round."""
    return [
        (r, v.constraint)
        for r, dep in enumerate(true_rounds(result))
        for v in evaluate(dep, result.params).violations
        if v.constraint in SAFETY
    ]


# --- messages ---------------------------------------------------------------------------


def test_messages_round_trip_bit_for_bit_and_reject_bad_ones():
    key = b"k" * 32
    bounds = Bounds.for_area((0.0, 1000.0), (0.0, 1000.0), 100.0, 4, 50, 1.0)
    x = 0.1 + 0.2  # not representable in a short decimal
    fbs = Signer(key, "fbs")
    data = fbs.seal("uav/2", 0, "broadcast", {"round": 3, "fbs": [x, 1 / 3, 95.0], "total_received_w": 2e-13})
    uav = Verifier(key, "uav/2", 0, bounds)
    msg = uav.accept(data)
    assert (msg.type, msg.src, msg.seq, msg.inc, msg["round"]) == ("broadcast", "fbs", 0, 0, 3)
    assert msg["fbs"] == [x, 1 / 3, 95.0] and msg["total_received_w"] == 2e-13
    body = json.loads(data[:-32])

    def sealed(**change) -> bytes:
        text = json.dumps({**body, "seq": body["seq"] + 1 + len(uav.rejected), **change}).encode()
        return text + tag(key, text)

    assert uav.accept(sealed(v=1)) is None  # another version
    assert uav.accept(sealed(round="3")) is None  # wrong kind
    assert uav.accept(sealed(extra=1)) is None  # unknown field
    assert uav.accept(b"\xff not json" + bytes(32)) is None  # no tag
    assert uav.rejected == {"malformed": 2, "range": 1, "tag": 1}
    sky = Signer(key, "sky")
    inf = Verifier(key, "uav/1", 0, bounds).accept(sky.seal("uav/1", 0, "clearance", {"round": 1, "distance": np.inf}))
    assert inf["distance"] == float("inf")
    schema = json_schema()
    assert {v["properties"]["type"]["const"] for v in schema["oneOf"]} == set(SCHEMA)


# --- no faults: the same deployment as solve ----------------------------------------------------


@pytest.mark.parametrize(("method", "seed"), [("djrc", 1), ("djrc", 4), ("djrc+", 0), ("djrc+", 10)])
def test_no_faults_in_process_same_as_solve(method, seed):
    sc = Scenario.random(8, seed)
    _same_deployment(run_swarm(sc, method, round_timeout_s=10.0), solve(sc, method))


def test_djrc_plus_retries_and_keeps_the_best_iterate_as_solve():
    # Seed 0: moves are undone and retried; DJRC+ stops at round 6 but keeps round 3.
    sc = Scenario.random(8, 0)
    swarm, clean = run_swarm(sc, "djrc+", round_timeout_s=10.0), solve(sc, "djrc+")
    _same_deployment(swarm, clean)
    assert swarm.network["retry_phases"] > 0
    assert (swarm.network["rounds"], swarm.network["kept_round"], swarm.iterations) == (6, 3, 3)
    assert swarm.network["stale_at_end"] == []  # every UAV went back to its state of the kept round
    rounds = true_rounds(swarm)
    np.testing.assert_array_equal(rounds[3].uavs, swarm.deployment.uavs)
    assert not np.array_equal(rounds[6].uavs, swarm.deployment.uavs)


@pytest.mark.parametrize("method", ["djrc", "djrc+"])
def test_no_faults_hundred_agents_same_as_solve(method):
    sc = Scenario.random(100, 0, WIDE)
    swarm = run_swarm(sc, method, max_iter=25, round_timeout_s=10.0)
    assert swarm.network["agents"] == 102 and swarm.network["messages_lost"] == 0
    _same_deployment(swarm, solve(sc, method, max_iter=25))


@pytest.mark.parametrize(("method", "seed"), [("djrc", 1), ("djrc+", 0)])
def test_no_faults_processes_same_as_solve(method, seed):
    sc = Scenario.random(8, seed)
    swarm = run_swarm(sc, method, processes=True, round_timeout_s=10.0)
    assert (swarm.network["transport"], swarm.network["mode"]) == ("udp", "processes")
    _same_deployment(swarm, solve(sc, method))


@pytest.mark.slow
@pytest.mark.parametrize("method", ["djrc", "djrc+"])
@pytest.mark.parametrize("seed", range(20))
def test_no_faults_sweep_hundred_agents(seed, method):
    sc = Scenario.random(100, seed, WIDE)
    _same_deployment(run_swarm(sc, method, round_timeout_s=10.0), solve(sc, method))


@pytest.mark.slow
@pytest.mark.parametrize("method", ["djrc", "djrc+"])
@pytest.mark.parametrize("seed", range(20))
def test_no_faults_sweep_processes(seed, method):
    sc = Scenario.random(8, seed)
    _same_deployment(run_swarm(sc, method, processes=True, round_timeout_s=10.0), solve(sc, method))


# --- message loss ----------------------------------------------------------------------------


def _loss_case(
    seed: int, loss: float, max_iter: int = 1000, area: float = 1000.0, method: str = "djrc", **network
) -> None:
    sc = Scenario.random(8, seed, Params(x_max_m=area, y_max_m=area))
    clean = solve(sc, method, max_iter=max_iter)
    lossy = run_swarm(sc, method, loss=loss, seed=seed, max_iter=max_iter, **network)
    if clean.iterations == 0:  # too crowded to take off apart: as DJRC, no agent starts
        assert (lossy.status, lossy.iterations, lossy.network["messages_sent"]) == ("infeasible", 0, 0)
        return
    assert lossy.network["messages_lost"] > 0
    if clean.feasible and network.get("resend", True):
        assert lossy.feasible and lossy.status == "converged"
    assert _safety_breaks(lossy) == []


@pytest.mark.parametrize(("method", "seed", "loss"), [("djrc", 1, 0.1), ("djrc", 1, 0.3), ("djrc+", 0, 0.3)])
def test_loss_ends_feasible_and_breaks_nothing(method, seed, loss):
    _loss_case(seed, loss, method=method)


def test_one_shot_rounds_under_loss_break_nothing():
    # No re-sending: UAVs that miss a broadcast hold, the FBS keeps stale reports.
    _loss_case(1, 0.3, max_iter=40, resend=False, round_timeout_s=0.05, dead_after=10)


@pytest.mark.slow
@pytest.mark.parametrize("loss", [0.1, 0.3])
@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("area", [1000.0, 500.0])  # 500 m: DJRC ends feasible on 11 of the 20 layouts
def test_loss_sweep(seed, loss, area):
    _loss_case(seed, loss, area=area)


@pytest.mark.slow
@pytest.mark.parametrize("loss", [0.1, 0.3])
@pytest.mark.parametrize("seed", range(20))
def test_loss_sweep_djrc_plus(seed, loss):
    _loss_case(seed, loss, method="djrc+")


def test_delay_with_jitter_reorders_but_ends_as_without():
    sc = Scenario.random(6, 0)
    delayed = run_swarm(sc, "djrc", delay_ms=4.0, jitter_ms=3.0, max_iter=15)
    assert delayed.network["faults"]["jitter_ms"] == 3.0
    _same_deployment(delayed, solve(sc, "djrc", max_iter=15))


# --- failures --------------------------------------------------------------------------------


def test_killed_uav_process_really_stops_and_the_rest_finish():
    sc = Scenario.random(8, 1)
    result = run_swarm(sc, "djrc", processes=True, kill=((3, 10),), round_timeout_s=0.3)
    (killed,) = result.network["uavs_killed"]
    assert killed["uav"] == 3
    with pytest.raises(ProcessLookupError):
        os.kill(killed["pid"], 0)  # the process is gone
    assert [e["uav"] for e in result.network["uavs_lost"]] == [3]
    assert result.info["uav_ids"] == [0, 1, 2, 4, 5, 6, 7] and "lost UAVs 3" in result.message
    assert result.status == "converged" and result.violations == []
    survivors = sc.targets[result.info["uav_ids"]]
    np.testing.assert_array_equal(result.deployment.targets, survivors)


def test_rejoined_uav_is_counted_again():
    sc = Scenario.random(8, 1)
    result = run_swarm(sc, "djrc", kill=((3, 5),), rejoin=((3, 12),), round_timeout_s=0.3)
    assert [e["uav"] for e in result.network["uavs_rejoined"]] == [3]
    assert result.info["uav_ids"] == list(range(8)) and result.feasible
    assert _safety_breaks(result) == []


def test_djrc_plus_killed_uav_process_really_stops_and_the_rest_finish():
    sc = Scenario.random(8, 2)
    result = run_swarm(sc, "djrc+", processes=True, kill=((3, 10),), round_timeout_s=0.3)
    (killed,) = result.network["uavs_killed"]
    with pytest.raises(ProcessLookupError):
        os.kill(killed["pid"], 0)
    assert [e["uav"] for e in result.network["uavs_lost"]] == [3]
    assert result.info["uav_ids"] == [0, 1, 2, 4, 5, 6, 7] and "lost UAVs 3" in result.message
    assert result.status == "converged" and result.violations == []
    assert result.network["kept_round"] > 12 and result.network["stale_at_end"] == []  # kept after the loss


def test_djrc_plus_rejoin_forgets_the_old_swarms_best_iterate():
    # The best iterate before UAV 3 was lost (round 4) is not one of the swarm it rejoined: the
    # FBS keeps one from after the rejoin, so every UAV can go back to it.
    sc = Scenario.random(8, 2)
    result = run_swarm(sc, "djrc+", kill=((3, 5),), rejoin=((3, 12),), round_timeout_s=0.3)
    assert [e["uav"] for e in result.network["uavs_rejoined"]] == [3]
    assert result.info["uav_ids"] == list(range(8)) and result.feasible
    assert result.network["kept_round"] > 12 and result.network["stale_at_end"] == []
    assert _safety_breaks(result) == []


def test_every_uav_lost_ends_by_itself():
    sc = Scenario.random(3, 2)
    started = time.monotonic()
    result = run_swarm(sc, "djrc", kill=((0, 2), (1, 2), (2, 2)), round_timeout_s=0.1)
    assert time.monotonic() - started < 15
    assert result.status == "infeasible" and "every UAV lost" in result.message


def test_sockets_are_bound_to_loopback_only(monkeypatch):
    bound: list[tuple[str, int]] = []
    real = udp_module.bind_loopback

    def spy() -> socket.socket:
        sock = real()
        bound.append(sock.getsockname())
        return sock

    monkeypatch.setattr("uavjrc.runtime.udp.bind_loopback", spy)
    run_swarm(Scenario.random(3, 0), "djrc", max_iter=5)
    assert len(bound) == 5 and {host for host, _ in bound} == {"127.0.0.1"}


# --- command line ----------------------------------------------------------------------------


def test_swarm_command_writes_result_with_network(tmp_path: Path, capsys):
    sc = tmp_path / "s.toml"
    Scenario.random(6, 0).save(sc)
    out = tmp_path / "r.json"
    assert (
        main(["swarm", str(sc), "--loss", "0.1", "--kill-uav", "2@4", "--set", "max_iter=30", "--out", str(out)]) == 0
    )
    data = json.loads(out.read_text())
    net = data["network"]
    assert net["messages_sent"] > net["messages_lost"] > 0 and net["rounds"] == data["iterations"]
    assert [e["uav"] for e in net["uavs_lost"]] == [2] and net["wall_s"] > 0
    assert main(["evaluate", str(out)]) == 0
    assert "feasible" in capsys.readouterr().out


def test_swarm_takes_the_scenario_channel_and_frame_and_exports(tmp_path: Path, capsys):
    """The scenario's [channel] and [origin] reach the swarm result as they reach solve's."""
    example = Path(__file__).resolve().parents[1] / "examples" / "victims.geojson"
    sc_path, out = tmp_path / "s.toml", tmp_path / "r.json"
    assert main(["scenario", "import", str(example), "--out", str(sc_path)]) == 0
    text = sc_path.read_text().replace(
        '[channel]\nname = "fixed"', '[channel]\nname = "elevation"\nenvironment = "suburban"'
    )
    sc_path.write_text(text)
    assert main(["swarm", str(sc_path), "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["channel"] == {"name": "elevation", "a": 4.88, "b": 0.43}
    assert data["origin"] and len(data["target_names"]) == len(data["uavs"])
    from uavjrc import load_scenario

    _same_deployment(run_swarm(load_scenario(sc_path), "djrc", round_timeout_s=10.0), solve(load_scenario(sc_path)))
    assert main(["export", str(out), "--format", "wpl", "--out", str(tmp_path / "plans")]) == 0
    assert len(list((tmp_path / "plans").iterdir())) == len(data["uavs"]) + 1
    capsys.readouterr()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--loss", "1.5"], "--loss: must be less than 1"),
        (["--kill-uav", "3"], "--kill-uav: expected ID@ROUND"),
        (["--rejoin", "9@2"], "--rejoin: no UAV 9"),
        (["--method", "froc"], "--method: no distributed runtime"),
        (["--set", "max_iter=x"], "--set: max_iter"),
        (["--set", "max_iterr=3"], "did you mean 'max_iter'?"),
    ],
)
def test_swarm_bad_input_is_one_line(tmp_path: Path, capsys, args, expected):
    sc = tmp_path / "s.toml"
    Scenario.random(3, 0).save(sc)
    out = tmp_path / "r.json"
    assert main(["swarm", str(sc), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("uavjrc: error: ") and expected in err
    assert not out.exists()


def test_swarm_beyond_the_open_file_limit_is_refused_up_front(tmp_path: Path):
    import resource
    import subprocess
    import sys

    sc = tmp_path / "s.toml"
    Scenario.random(100, 0, Params(x_max_m=3000.0, y_max_m=3000.0)).save(sc)

    def low_limit() -> None:
        resource.setrlimit(resource.RLIMIT_NOFILE, (64, resource.getrlimit(resource.RLIMIT_NOFILE)[1]))

    proc = subprocess.run(
        [sys.executable, "-m", "uavjrc", "swarm", str(sc), "--out", str(tmp_path / "r.json")],
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=low_limit,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.splitlines() == [proc.stderr.strip()] and "(ulimit -n)" in proc.stderr
    assert not (tmp_path / "r.json").exists()
