"""The System object (one owner of the equations and checks) and the channel's round trip through files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uavjrc import Params, Scenario, load_scenario, solve
from uavjrc.cli import main
from uavjrc.core.channel import ElevationAngleChannel, FixedProbabilityChannel
from uavjrc.core.system import FEASIBILITY_RTOL, System

P = Params()


def test_checks_accept_figures_on_their_limit_within_the_tolerance():
    s = System(P)
    r_min, d_g = P.rate_min_bps, P.d_g_m
    just = 1 - FEASIBILITY_RTOL / 2
    assert s.meets_rate([r_min, r_min * just, np.nan]).tolist() == [True, True, False]
    assert not s.meets_rate([r_min * (1 - 2 * FEASIBILITY_RTOL)])[0]
    assert s.in_radar_range([100.0, 100.0 / just, 101.0], [100.0, 100.0, 100.0]).tolist() == [True, True, False]
    assert s.separated([d_g, d_g * just, d_g * 0.99]).tolist() == [True, True, False]
    # The FBS floor is max H + d_h, but never above H_max.
    assert s.fbs_floor([40.0, 55.0]) == 65.0 and s.fbs_floor([95.0]) == P.h_max_m
    # C7 is strict at the bottom; the other bounds allow the tolerance of the box's extent.
    points = np.array([[0.0, 500.0, 1e-12], [-1e-7, 500.0, 50.0], [-1e-5, 500.0, 50.0], [500.0, 500.0, 0.0]])
    assert s.inside_box(points).tolist() == [True, True, False, False]


def test_scenario_channel_table_round_trips_to_the_result_and_evaluate(tmp_path):
    """`[channel]` in the TOML reaches the solve, the result JSON and `uavjrc evaluate`."""
    sc = Scenario.random(4, 3)
    text = sc.to_toml().replace('[channel]\nname = "fixed"', '[channel]\nname = "elevation"\na = 2.0\nb = 0.5')
    path = tmp_path / "s.toml"
    path.write_text(text)
    loaded = load_scenario(path)
    assert loaded.channel == ElevationAngleChannel(a=2.0, b=0.5)
    assert load_scenario_text(tmp_path, loaded.to_toml()).channel == loaded.channel  # written back as read
    r_path, e_path = tmp_path / "r.json", tmp_path / "e.json"
    assert main(["solve", str(path), "--out", str(r_path)]) == 0
    solved = json.loads(r_path.read_text())
    assert solved["channel"] == {"name": "elevation", "a": 2.0, "b": 0.5}
    assert solved["feasible"] is True
    assert main(["evaluate", str(r_path), "--out", str(e_path)]) == 0
    evaluated = json.loads(e_path.read_text())
    for key in ("feasible", "rate_bps", "radar_snr", "objective", "violations", "channel"):
        assert evaluated[key] == solved[key], key
    # --channel still overrides the file
    assert main(["solve", str(path), "--channel", "fixed", "--set", "max_iter=2", "--out", str(r_path)]) == 0
    assert json.loads(r_path.read_text())["channel"] == {"name": "fixed"}


def load_scenario_text(folder, text):
    path = folder / "again.toml"
    path.write_text(text)
    return load_scenario(path)


def test_environment_preset_in_the_scenario(tmp_path):
    text = Scenario.random(3, 0).to_toml().replace('name = "fixed"', 'name = "elevation"\nenvironment = "suburban"')
    sc = load_scenario_text(tmp_path, text)
    assert sc.channel == ElevationAngleChannel(a=4.88, b=0.43)
    assert solve(sc, "froc").channel == sc.channel
    assert solve(sc, "froc", channel="fixed").channel == FixedProbabilityChannel()


@pytest.mark.parametrize(
    ("table", "problem"),
    [
        ('name = "rayleigh"', "unknown channel 'rayleigh'"),
        ('name = "elevation"\nc = 1.0', "unknown parameter 'c'"),
        ('name = "elevation"\na = "big"', "must be a finite number"),
        ('name = "elevation"\nenvironment = "moon"', "unknown environment 'moon'"),
        ('name = "elevation"\nenvironment = "urban"\na = 3.0', "either environment or the parameters"),
        ('name = "fixed"\nenvironment = "urban"', "has no environments"),
    ],
)
def test_bad_channel_table_is_one_line_exit_2(tmp_path, capsys, table, problem):
    path = tmp_path / "s.toml"
    path.write_text(Scenario.random(2, 0).to_toml().replace('name = "fixed"', table))
    out = tmp_path / "r.json"
    assert main(["solve", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    # the field is the table, or the parameter in it (channel.a)
    assert len(err) == 1 and err[0].startswith(f"uavjrc: error: {path}: channel") and problem in err[0]
    assert not out.exists()


def test_a_registered_channel_model_works_by_name_in_files(tmp_path):
    """A toy free-space model (h = 1 / (K0 d^2 loss)) registered once is usable from TOML and JSON."""
    from dataclasses import dataclass

    from uavjrc.core.channel import CHANNELS, register_channel

    @register_channel
    @dataclass(frozen=True)
    class FreeSpace:
        loss: float = 1.0
        name: str = "free_space"

        def gain(self, delta, params):
            return 1.0 / (params.k0 * self.loss * np.einsum("ij,ij->i", delta, delta))

        def gain_grad(self, delta, params):
            h = self.gain(delta, params)
            return h, (-2.0 * h / np.einsum("ij,ij->i", delta, delta))[:, None] * delta

    try:
        text = Scenario.random(3, 0).to_toml().replace('name = "fixed"', 'name = "free_space"\nloss = 2.0')
        sc = load_scenario_text(tmp_path, text)
        assert sc.channel == FreeSpace(loss=2.0)
        r = solve(sc, "froc")
        back = json.loads(r.to_json())
        assert back["channel"] == {"name": "free_space", "loss": 2.0}
        # loss 2 is the fixed model's attenuation sum with xi_LoS mu_LoS + xi_NLoS mu_NLoS = 2
        fixed = FixedProbabilityChannel()
        p = P.replace(los_prob=1.0, mu_los=1.0, nlos_prob=0.5, mu_nlos=2.0)
        delta = np.array([[30.0, 40.0, 0.0]])
        assert FreeSpace(loss=2.0).gain(delta, p)[0] == pytest.approx(fixed.gain(delta, p)[0], rel=1e-15)
    finally:
        del CHANNELS["free_space"]
