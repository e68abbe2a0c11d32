"""Zenoh carries the same messages as UDP: the same result as solve, and agents on two machines."""

from __future__ import annotations

import json
import secrets
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavjrc import Scenario, load_scenario, solve
from uavjrc.cli import main
from uavjrc.runtime import run_swarm


def _same(swarm, ref) -> None:
    assert (swarm.status, swarm.iterations) == (ref.status, ref.iterations)
    np.testing.assert_allclose(swarm.uavs, ref.uavs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(swarm.gamma, ref.gamma, rtol=0, atol=1e-12)
    np.testing.assert_allclose(swarm.fbs, ref.fbs, rtol=0, atol=1e-9)


@pytest.mark.parametrize("method", ["djrc", pytest.param("djrc+", marks=pytest.mark.slow)])
def test_zenoh_gives_what_solve_gives(method):
    sc = Scenario.random(8, 1)
    swarm = run_swarm(sc, method, transport="zenoh")
    assert swarm.network["transport"] == "zenoh" and swarm.network["messages_rejected"] == 0
    _same(swarm, solve(sc, method))


@pytest.mark.slow
@pytest.mark.parametrize("method", ["djrc", "djrc+"])
def test_zenoh_with_processes_gives_what_solve_gives(method):
    sc = Scenario.random(8, 2)
    _same(run_swarm(sc, method, transport="zenoh", processes=True), solve(sc, method))


@pytest.mark.slow
def test_zenoh_under_loss_keeps_the_result():
    sc = Scenario.random(8, 1)
    _same(run_swarm(sc, "djrc", transport="zenoh", loss=0.3, seed=3), solve(sc, "djrc"))


def test_endpoints_are_for_zenoh_and_a_split_run_needs_the_key(tmp_path, capsys):
    sc = tmp_path / "s.toml"
    Scenario.random(4, 0).save(sc)
    for flags, problem in [
        (["--listen", "tcp/127.0.0.1:7447"], "for --transport zenoh"),
        (["--agents", "fbs"], "need --transport zenoh"),
        (["--transport", "zenoh", "--agents", "uavs"], "shared 32-byte key"),
    ]:
        assert main(["swarm", str(sc), *flags]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and problem in err[0], err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_agents_on_two_launchers_share_a_key_through_stdin(tmp_path: Path):
    """The FBS side and the UAV side as two commands, as on two machines (here both on 127.0.0.1)."""
    sc = tmp_path / "s.toml"
    Scenario.random(8, 1).save(sc)
    key, port = secrets.token_hex(32), _free_port()
    uavjrc = [str(Path(sys.executable).parent / "uavjrc")]
    common = ["swarm", str(sc), "--transport", "zenoh", "--key-stdin"]
    fbs = subprocess.Popen(
        [*uavjrc, *common, "--agents", "fbs", "--listen", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path / "r.json")],
        stdin=subprocess.PIPE,
        text=True,
    )
    fbs.stdin.write(key + "\n")
    fbs.stdin.close()
    uavs = subprocess.run(
        [*uavjrc, *common, "--agents", "uavs", "--connect", f"tcp/127.0.0.1:{port}"],
        input=key + "\n",
        text=True,
        capture_output=True,
        timeout=300,
    )
    assert fbs.wait(300) == 0 and uavs.returncode == 0, uavs.stderr
    assert "8 of 8 ended" in uavs.stdout
    data = json.loads((tmp_path / "r.json").read_text())
    ref = solve(load_scenario(sc))
    assert (data["status"], data["iterations"]) == (ref.status, ref.iterations)
    np.testing.assert_allclose(np.array(data["uavs"]), ref.uavs, atol=1e-9)
    assert data["network"]["uavs_flying"] == list(range(8))
