"""compare(): option routing, the table and its gap column, CSV export, and the ``uavjrc compare`` command."""

from __future__ import annotations

import csv
import io
import math

import pytest

from test_audit import independent_verdict
from uavjrc import InputError, Scenario
from uavjrc.cli import main
from uavjrc.experiments.compare import CSV_FIELDS, compare, route_options

ALL = ["djrc", "froc", "orfc", "optimal"]
FAST = {"starts": 1, "hub_starts": 2}


@pytest.fixture(scope="module")
def table():
    return compare(Scenario.random(4, 2), ALL, FAST)  # DJRC infeasible, FROC and ORFC feasible here


def test_rows_follow_the_methods_and_audit_independently(table):
    assert [r.method for r in table.rows] == ALL
    for r in table.rows:
        res = table.results[r.method]
        assert r.feasible == res.feasible == independent_verdict(res)
        assert r.eta_total_db == pytest.approx(res.eta_total_db)
        assert r.rate_total_mbps == pytest.approx(res.rate_total_bps / 1e6)
        assert r.status == res.status and r.iterations == res.iterations


def test_gap_column(table):
    opt = table.row("optimal")
    assert opt.feasible and opt.gap_db == 0.0
    for r in table.rows:
        if r.feasible:
            assert r.gap_db == pytest.approx(10 * math.log10(opt.objective / r.objective))
            assert r.gap_db >= -1e-9  # the optimum is warm-started from every answer: never beaten
        else:
            assert r.gap_db is None
    assert any(r.gap_db is not None and r.gap_db > 0.1 for r in table.rows)  # some method is measurably worse


def test_text_and_csv(table, tmp_path):
    text = table.to_text()
    header = text.splitlines()[1]
    for column in ("method", "η_t dB", "R_t Mbit/s", "feasible", "status", "iterations", "time s", "gap to optimum dB"):
        assert column in header
    assert len(text.splitlines()) == 2 + len(ALL)
    out = tmp_path / "t.csv"
    written = table.to_csv(out)
    assert out.read_text() == written
    rows = list(csv.DictReader(io.StringIO(written)))
    assert list(rows[0]) == list(CSV_FIELDS)
    assert [r["method"] for r in rows] == ALL
    for row, r in zip(rows, table.rows, strict=True):
        assert (row["gap_db"] == "") == (r.gap_db is None)
        assert float(row["eta_total_db"]) == pytest.approx(r.eta_total_db)


def test_without_the_optimum_the_gap_is_blank():
    t = compare(Scenario.random(3, 1), ["froc", "orfc"], {"gamma_fixed": 0.4})
    assert all(r.gap_db is None for r in t.rows)
    assert all(t.results[m].options["gamma_fixed"] == 0.4 for m in ("froc", "orfc"))


def test_options_go_only_to_methods_that_know_them():
    routed = route_options(["djrc", "froc"], {"gamma_fixed": 0.3, "step_gamma": 0.1, "max_iter": 7})
    assert routed["djrc"] == {"step_gamma": 0.1, "max_iter": 7}
    assert routed["froc"] == {"gamma_fixed": 0.3, "max_iter": 7}


def test_unknown_option_names_set_and_the_option():
    with pytest.raises(InputError) as err:
        compare(Scenario.random(2, 0), ["djrc"], {"gamma_fixed": 0.3})
    assert err.value.source == "--set" and err.value.field == "gamma_fixed"
    with pytest.raises(InputError, match="--set: gamma_fixed"):
        compare(Scenario.random(2, 0), ["froc"], {"gamma_fixed": 2.0})
    with pytest.raises(InputError, match="unknown method"):
        compare(Scenario.random(2, 0), ["froc", "nope"], {})


def test_cli_compare_writes_the_table(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    Scenario.random(3, 2).save(scenario)
    out = tmp_path / "t.csv"
    args = ["--methods", "froc,orfc,optimal", "--set", "starts=0", "--set", "hub_starts=1", "--out", str(out)]
    code = main(["compare", str(scenario), *args])
    assert code == 0
    printed = capsys.readouterr().out
    assert "gap to optimum dB" in printed and "optimal" in printed
    rows = list(csv.DictReader(out.open()))
    assert [r["method"] for r in rows] == ["froc", "orfc", "optimal"]
    assert rows[2]["gap_db"] in ("0.0", "")


def test_cli_compare_bad_option_exits_2_without_output(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    Scenario.random(2, 0).save(scenario)
    out = tmp_path / "t.csv"
    code = main(["compare", str(scenario), "--methods", "djrc", "--set", "gamma_fixed=0.2", "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--set" in err[0] and "gamma_fixed" in err[0]
    assert not out.exists()


def test_route_options_method_qualified_names_win():
    routed = route_options(["djrc", "froc"], {"froc.max_iter": 3, "max_iter": 7})
    assert routed["djrc"] == {"max_iter": 7}
    assert routed["froc"] == {"max_iter": 3}


def test_route_options_rejects_qualified_name_of_unchosen_method():
    with pytest.raises(InputError, match="not a chosen method"):
        route_options(["djrc"], {"froc.max_iter": 3})
