"""The revision benchmark's verdicts and its worker, on this checkout (no second revision built)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "compare_revision.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("compare_revision", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def test_verdicts_follow_the_goals(bench):
    cases = [bench.Case.parse("djrc@1000"), bench.Case.parse("batch:froc")]
    assert (cases[0].kind, cases[0].method, cases[0].m) == ("single", "djrc", 1000)
    assert (cases[1].kind, cases[1].method, cases[1].m) == ("batch", "froc", 10)
    # medians 1.00 s old; new 1.14 s (single: within 15 %) and 1.01 s (batch: slower than old)
    times = {"djrc@1000": [[1.0, 0.9, 1.2], [1.14, 1.1, 1.3]], "batch:froc": [[1.0, 1.0, 1.0], [1.01, 0.9, 1.2]]}
    rows = bench.table(cases, times, single_tol=0.15, batch_tol=0.0)
    assert [(r["ratio"], r["verdict"]) for r in rows] == [(1.14, "pass"), (1.01, "FAIL")]
    assert rows[0]["old_range_ms"] == "900.0-1200.0" and rows[0]["ratio_of_min"] == round(1.1 / 0.9, 3)
    text = bench.markdown(rows, "header")
    assert text.splitlines()[2].startswith("| case | old_ms |") and "| batch:froc | 1000.0 |" in text
    with pytest.raises(SystemExit, match="bad case"):
        bench.Case.parse("djrc")


def test_worker_times_a_solve_on_a_tree(bench):
    batched = bench.run_worker(bench.REPO, ["probe", "-", "0", "0"]).split()
    assert {"djrc", "djrc+", "froc", "orfc"} <= set(batched)
    cpu_s = float(bench.run_worker(bench.REPO, ["single", "orfc", "10", "0"]))
    assert 0.0 < cpu_s < 60.0
