"""The runtime under attack: authenticated messages, range checks, honest results, contradicting flags.

A local attacker without the key (``swarm_attacker.Attacker``, a process of its
own) sends garbage, forged messages of every type, oversized datagrams and
replays of captured ones during a run; the result must equal a clean run's,
every datagram it sent must show in ``network.rejected`` by its reason, and
the run must take at most 1.5 times a clean one.
"""

from __future__ import annotations

import json
import os
import statistics
import threading
import time

import numpy as np
import psutil
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_attacker import Attacker, expected_rejections, listening_addresses
from uavjrc import Scenario
from uavjrc.cli import main
from uavjrc.runtime import run_swarm
from uavjrc.runtime.messages import SCHEMA, Bounds, Verifier, tag

KEY = bytes(range(32))
BOUNDS = Bounds.for_area((0.0, 1000.0), (0.0, 1000.0), 100.0, 8, 200, 1.0)


def _pids() -> list[int]:
    """This process and every process below it (agent processes, and the fork server's children)."""
    return [os.getpid(), *(p.pid for p in psutil.Process().children(recursive=True))]


def _same(a, b) -> None:
    assert (a.status, a.iterations, a.network["rounds"]) == (b.status, b.iterations, b.network["rounds"])
    np.testing.assert_array_equal(a.deployment.uavs, b.deployment.uavs)
    np.testing.assert_array_equal(a.deployment.gamma, b.deployment.gamma)
    np.testing.assert_array_equal(a.deployment.fbs, b.deployment.fbs)


def _accounted(attacked, clean, attacker: Attacker, transport: str) -> None:
    """The attack changed nothing, and every datagram it sent is in ``network.rejected`` by its reason.

    A clean run rejects nothing, so the attacked run's rejections, reason by reason, must be exactly
    what the attacker's datagrams give (:func:`expected_rejections`): ``tag`` = garbage + forged,
    ``oversized``, ``replay`` = replays to their own receiver (UDP: with the sender's address forged),
    ``source`` = UDP replays from the attacker's socket, ``receiver`` = Zenoh replays to other agents.
    """
    assert attacker.error is None, attacker.error
    assert len(attacker.bursts) == 3 and attacker.settled is not None, (attacker.bursts, attacker.settled)
    assert set(attacker.agents) == {"fbs", "sky", *(f"uav/{m}" for m in range(8))}
    kinds = {
        "garbage",
        "forged",
        "oversized",
        "replay",
        "foreign_replay" if transport == "udp" else "misdirected_replay",
    }
    assert {k for k, v in attacker.sent.items() if v} == kinds
    _same(attacked, clean)
    assert attacked.network["rejected"] == expected_rejections(attacker.sent)
    assert attacked.network["messages_received"] == pytest.approx(clean.network["messages_received"], rel=0.5)


def _runs(transport: str, processes: bool, capfd, runs: int) -> tuple[float, float]:
    """Clean and attacked runs, interleaved; each attacked run checked; the median wall times [s]."""
    sc = Scenario.random(8, 0)
    clean_s, attacked_s = [], []
    for _ in range(runs):
        t0 = time.monotonic()
        clean = run_swarm(sc, "djrc", transport=transport, processes=processes)
        clean_s.append(time.monotonic() - t0)
        assert clean.network["messages_rejected"] == 0
        with Attacker(transport) as attacker:  # started and sniffing before the run; the report after it
            t0 = time.monotonic()
            attacked = run_swarm(sc, "djrc", transport=transport, processes=processes)
            attacked_s.append(time.monotonic() - t0)
        _accounted(attacked, clean, attacker, transport)
        assert "Traceback" not in capfd.readouterr().err
    return statistics.median(clean_s), statistics.median(attacked_s)


@pytest.mark.parametrize("transport", ["udp", "zenoh"])
def test_attack_in_one_process_changes_nothing_and_is_counted(transport, capfd):
    _runs(transport, False, capfd, runs=1)


# Wall time, as docs/runtime.md reports it: the median of five (with processes: three) clean and as many
# attacked runs, interleaved (a shared machine's load changes from one run to the next).
@pytest.mark.slow
@pytest.mark.parametrize("processes", [False, True], ids=["one_process", "processes"])
@pytest.mark.parametrize("transport", ["udp", "zenoh"])
def test_attacked_run_takes_at_most_one_and_a_half_times_a_clean_one(transport, processes, capfd):
    clean_s, attacked_s = _runs(transport, processes, capfd, runs=3 if processes else 5)
    with capfd.disabled():
        print(
            f"\n{transport} processes={processes}: clean {clean_s:.2f} s, attacked {attacked_s:.2f} s, "
            f"ratio {attacked_s / clean_s:.2f}, load {os.getloadavg()[0]:.1f}"
        )
    assert attacked_s <= 1.5 * clean_s, (attacked_s, clean_s)


# --- each finding of the hostile round on its own (main accepted every one of these) ------------


@pytest.fixture(scope="module")
def clean_run():
    return run_swarm(Scenario.random(8, 0), "djrc")


@pytest.mark.slow
@pytest.mark.parametrize(
    "family", ["stop", "report", "broadcast", "intent_locate", "replies", "ranges", "bigint", "garbage", "replay"]
)
def test_each_attack_alone_changes_nothing(family, clean_run, capfd):
    # main: a forged stop ended the run at round 9 "every UAV lost", a report of boot 10^9 moved a UAV for
    # good, a broadcast of round 10^6 made the real ones stale, intents/locates and replies changed the run,
    # 1e300 / gamma -5 / negative RCS were taken, a 400-digit integer printed a traceback per datagram
    with Attacker("udp", families={family}) as attacker:
        attacked = run_swarm(Scenario.random(8, 0), "djrc")
    assert attacker.error is None and attacker.settled is not None
    assert sum(attacker.sent.values()) > 0
    _same(attacked, clean_run)
    assert attacked.network["rejected"] == expected_rejections(attacker.sent)
    assert "Traceback" not in capfd.readouterr().err


# --- the checks themselves, with the real key (what a buggy or future agent might send) ----------


def _sealed(body: dict, key: bytes = KEY) -> bytes:
    text = json.dumps(body).encode()
    return text + tag(key, text)


def _report(**change) -> dict:
    body = {
        "v": 2,
        "type": "report",
        "src": "uav/3",
        "inc": 0,
        "seq": 5,
        "dst": "fbs",
        "dst_inc": 0,
        "round": 4,
        "boot": 0,
        "position": [100.0, 200.0, 40.0],
        "gamma": 0.5,
        "target": [100.0, 200.0],
        "rcs_m2": 1.0,
        "weight": 0.125,
        "acted": True,
        "stuck": False,
    }
    body.update(change)
    return body


def test_an_unauthenticated_message_never_moves_a_counter():
    fbs = Verifier(KEY, "fbs", 0, BOUNDS)
    # pymavlink's flaw: a forged frame with a huge counter stored before the check locks the sender out
    assert fbs.accept(_sealed(_report(seq=10**12, inc=10**5, boot=10**5), key=b"x" * 32)) is None
    assert fbs.rejected == {"tag": 1} and fbs.last == {}
    assert fbs.accept(_sealed(_report())) is not None  # the real sender is still heard
    assert fbs.accept(_sealed(_report())) is None and fbs.rejected["replay"] == 1  # and a replay is not
    assert fbs.accept(_sealed(_report(seq=4))) is None and fbs.rejected["replay"] == 2
    assert fbs.accept(_sealed(_report(seq=0, inc=1, boot=1))) is not None  # a new incarnation starts over


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"position": [1e300, 0.0, 40.0]}, "range"),
        ({"position": [-2.0, 0.0, 40.0]}, "range"),  # outside the area's 1 m margin
        ({"gamma": -5.0}, "range"),
        ({"gamma": 1.5}, "range"),
        ({"rcs_m2": -1.0}, "range"),
        ({"rcs_m2": 0.0}, "range"),
        ({"round": 10**6}, "range"),
        ({"boot": 10**9, "inc": 10**9}, "range"),
        ({"src": "uav/8"}, "range"),  # no such UAV
        ({"src": "uav/03x"}, "range"),
        ({"boot": 1}, "malformed"),  # a report's boot is its incarnation
        ({"dst": "sky"}, "receiver"),
        ({"dst_inc": 1}, "receiver"),
        ({"type": "broadcast", "src": "uav/3"}, "malformed"),
        ({"src": "sky"}, "role"),  # the sensing service sends no reports
        ({"extra": 1}, "malformed"),
        ({"acted": 1}, "range"),
    ],
)
def test_fields_out_of_range_are_refused(change, reason):
    fbs = Verifier(KEY, "fbs", 0, BOUNDS)
    assert fbs.accept(_sealed(_report(**change))) is None
    assert fbs.rejected == {reason: 1} and fbs.last == {}


def test_huge_integers_and_non_numbers_are_refused_without_a_traceback():
    fbs = Verifier(KEY, "fbs", 0, BOUNDS)
    text = json.dumps(_report()).replace('"round": 4', '"round": ' + "9" * 400).encode()
    assert fbs.accept(text + tag(KEY, text)) is None
    text = json.dumps(_report()).replace('"gamma": 0.5', '"gamma": NaN').encode()
    assert fbs.accept(text + tag(KEY, text)) is None
    assert fbs.accept(b"[" * 100_000) is None  # oversized, never parsed
    assert fbs.rejected == {"malformed": 2, "oversized": 1}


# --- the wire fuzzer ----------------------------------------------------------------------------

_FIELD = {
    "round": st.integers(-3, 300) | st.integers(),
    "phase": st.integers(-1, 5),
    "keep": st.integers(-3, 300),
    "boot": st.integers(-1, 3),
    "bool": st.booleans() | st.integers(0, 1),
    "pos": st.lists(st.floats(-50, 1100) | st.floats(allow_nan=False), min_size=2, max_size=4),
    "xy": st.lists(st.floats(-50, 1100), min_size=1, max_size=3),
    "gamma": st.floats(-1, 2) | st.integers(-1, 2),
    "weight": st.floats(-1, 2),
    "rcs": st.floats(-1, 10),
    "power": st.floats(-1, 1) | st.floats(allow_nan=False),
    "length": st.floats(-10, 5000) | st.none(),
    "length?": st.floats(-10, 5000) | st.none(),
    "points": st.lists(st.lists(st.integers(-1, 9) | st.floats(-50, 1100), min_size=3, max_size=5), max_size=10),
}
_NAMES = st.sampled_from(["fbs", "sky", "uav/0", "uav/7", "uav/8", "uav/-1", "x"])


@st.composite
def _wire_message(draw) -> tuple[dict, str]:
    kind = draw(st.sampled_from(sorted(SCHEMA)))
    body = {"v": draw(st.sampled_from([2, 2, 2, 1])), "type": kind}
    body.update(src=draw(_NAMES), inc=draw(st.integers(0, 2)), seq=draw(st.integers(-1, 50)))
    body.update(dst=draw(_NAMES), dst_inc=draw(st.integers(0, 1)))
    for name, field_kind in SCHEMA[kind].items():
        if draw(st.integers(0, 30)) > 0:  # sometimes a field is missing
            body[name] = draw(_FIELD[field_kind])
    how = draw(st.sampled_from(["sealed", "sealed", "sealed", "forged", "truncated", "garbage"]))
    return body, how


def _valid_reference(body: dict, verifier: Verifier) -> bool:
    """An independent statement of what may pass: every field in its range, sent to us, in order."""
    spec = SCHEMA.get(body["type"])
    b = verifier.bounds
    if body.get("v") != 2 or set(body) != {"v", "type", "src", "inc", "seq", "dst", "dst_inc", *spec}:
        return False
    if body["seq"] < 0 or body["dst"] != verifier.name or body["dst_inc"] != verifier.inc or not b.knows(body["src"]):
        return False
    if body["type"] == "report" and body["boot"] != body["inc"]:
        return False
    return all(b.check(kind, body[name]) for name, kind in spec.items())


def _fuzz_one(case: tuple[dict, str], receivers: dict[str, Verifier]) -> None:
    body, how = case
    receiver = receivers.get(body["dst"]) or receivers["fbs"]
    text = json.dumps(body).encode()
    data = {
        "sealed": text + tag(KEY, text),
        "forged": text + tag(b"not the key".ljust(32), text),
        "truncated": (text + tag(KEY, text))[: len(text) // 2],
        "garbage": text[::-1] + tag(KEY, text[::-1]),
    }[how]
    last = dict(receiver.last)
    message = receiver.accept(data)
    if message is None:  # refused: nothing moved
        assert receiver.last == last
        return
    assert how == "sealed" and _valid_reference(body, receiver), body
    assert (message.inc, message.seq) > last.get(message.src, (-1, -1))
    assert receiver.last[message.src] == (message.inc, message.seq)


def _receivers() -> dict[str, Verifier]:
    return {name: Verifier(KEY, name, 0, BOUNDS) for name in ("fbs", "sky", "uav/0", "uav/7")}


_DEFAULT_RECEIVERS = _receivers()


@settings(max_examples=400, deadline=None, database=None)
@given(_wire_message())
def test_wire_fuzzer(case):
    _fuzz_one(case, _DEFAULT_RECEIVERS)


_SLOW_RECEIVERS = _receivers()


@pytest.mark.slow
@settings(max_examples=10_000, deadline=None, database=None)
@given(_wire_message())
def test_wire_fuzzer_ten_thousand(case):
    _fuzz_one(case, _SLOW_RECEIVERS)


# --- flags that contradict each other, and honest results ----------------------------------------


@pytest.mark.parametrize(
    ("flags", "problem"),
    [
        (["--rejoin", "2@5"], "never killed"),
        (["--kill-uav", "2@8", "--rejoin", "2@5"], "before it is killed"),
        (["--kill-uav", "9@3"], "no UAV 9"),
        (["--kill-uav", "2@3", "--kill-uav", "2@6"], "killed again"),
    ],
)
def test_contradicting_swarm_flags_are_refused(tmp_path, capsys, flags, problem):
    sc = tmp_path / "s.toml"
    Scenario.random(4, 0).save(sc)
    assert main(["swarm", str(sc), *flags, "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uavjrc: error: ") and problem in err[0]
    assert not (tmp_path / "r.json").exists()


def test_a_killed_uav_is_not_listed_as_flying():
    # killed at round 2 of a run that ends before the FBS could count it lost (dead_after = 50)
    sc = Scenario.random(4, 0)
    result = run_swarm(sc, "djrc", kill=((1, 2),), dead_after=50, max_iter=6, round_timeout_s=0.2)
    assert 1 not in result.network["uavs_flying"] and 1 not in result.info["uav_ids"]
    assert result.deployment.uavs.shape[0] == 3  # the totals count the three UAVs that fly


@pytest.mark.parametrize("processes", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_no_socket_listens_beyond_loopback_with_zenoh(processes):
    seen: list[tuple[str, str]] = []
    halt = threading.Event()

    def watch() -> None:
        while not halt.is_set():
            seen.extend(listening_addresses(_pids()))
            time.sleep(0.05)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        run_swarm(Scenario.random(4, 0), "djrc", transport="zenoh", processes=processes, max_iter=20)
    finally:
        halt.set()
        watcher.join(30)
    tcp = {addr for proto, addr in seen if proto.startswith("tcp")}
    assert tcp, "no zenoh listener was seen"
    loopback = {"0100007F", "00000000000000000000000001000000"}  # 127.0.0.1 and ::1 in /proc's hex
    assert {addr for _, addr in seen} <= loopback, seen
