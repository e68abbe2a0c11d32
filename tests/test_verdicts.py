"""The trend judge, the verdict table (README's), and the noise sweep of ``reproduce``."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from uavjrc.experiments.definitions import Sweep, make_config
from uavjrc.experiments.report import (
    DOWN,
    FAILS,
    FLAT,
    HOLDS,
    INCONCLUSIVE,
    UP,
    SweepData,
    trend_check,
    trend_statistic,
)
from uavjrc.experiments.reproduce import reproduce
from uavjrc.experiments.table import NOISE_COLUMNS, Table

ROOT = Path(__file__).resolve().parent.parent
TARGETS = tuple(range(2, 21, 2))


def _sweep_table(slope_db: float, noise_db: float = 1.0, seeds: int = 30, rng_seed: int = 0) -> SweepData:
    """A Fig. 4-like table for DJRC, FROC and ORFC with eta_t = 40 + slope N + Gaussian noise [dB]."""
    rng = np.random.default_rng(rng_seed)
    rows = []
    for method in ("djrc", "froc", "orfc"):
        for n in TARGETS:
            for seed in range(seeds):
                eta = 40.0 + slope_db * n + rng.normal(0.0, noise_db)
                rows.append(
                    {
                        "method": method,
                        "n_targets": n,
                        "p_total_w": 30.0,
                        "seed": seed,
                        "status": "converged",
                        "feasible": True,
                        "iterations": 1,
                        "eta_total_db": eta,
                        "rate_total_bps": 1e6,
                        "objective": 10 ** (eta / 10) / n,
                        "n_rate_satisfied": n,
                        "gap_db": None,
                        "elapsed_s": 0.0,
                    }
                )
    sweep = Sweep("targets", "fig4", "n_targets", "N", tuple((n, 30.0) for n in TARGETS))
    return SweepData(sweep, Table.from_rows(rows))


def test_trend_statistic_by_hand():
    # Two points, two samples each: change 3 dB, Welch interval from the sample variances.
    trend = trend_statistic(np.array([2, 2, 4, 4]), np.array([1.0, 3.0, 4.0, 6.0]))
    assert trend.change_db == pytest.approx(3.0)
    # var = 2 at both ends: se = sqrt(2/2 + 2/2) = sqrt 2, dof = 2, t_0.975(2) = 4.302653
    assert trend.high_db - trend.change_db == pytest.approx(4.302653 * np.sqrt(2), rel=1e-6)
    assert trend.rho == pytest.approx(0.8944272, rel=1e-6)


@pytest.mark.parametrize(
    ("slope", "direction", "falls_verdict"),
    [(-0.5, DOWN, HOLDS), (0.5, UP, FAILS), (0.0, FLAT, INCONCLUSIVE)],
)
def test_judge_on_falling_rising_and_flat_sweeps(slope, direction, falls_verdict):
    data = _sweep_table(slope)
    x, eta = data.table["n_targets"], data.table["eta_total_db"]
    mine = data.table["method"] == "djrc"
    assert trend_statistic(x[mine], eta[mine]).direction == direction
    check = trend_check(data, "djrc", falling=True)
    assert check.verdict == falls_verdict
    # The bullet is a finding with the measured change, not the claim restated.
    word = {DOWN: "falls by", UP: "rises by", FLAT: "stays flat within noise"}[direction]
    assert check.text.startswith(f"DJRC: mean η_t {word}")


def test_rising_eta_is_reported_as_rising():
    # The bug of the old report: a rise of about 9 dB was filed under "η_t falls ... partly holds".
    check = trend_check(_sweep_table(0.5, noise_db=3.0), "djrc", falling=True)
    change = float(re.search(r"rises by ([0-9.]+) dB", check.text).group(1))
    assert change == pytest.approx(9.0, abs=1.0)
    assert check.verdict == FAILS


def _table_rows(markdown: str) -> dict[str, str]:
    """Claim -> verdict of a verdict table (``| claim | **verdict** | ... |``)."""
    return dict(re.findall(r"^\| ([^|]+?) \| \*\*([a-z ]+)\*\* \|", markdown, flags=re.M))


def test_readme_verdicts_are_the_reports():
    # README's verdict table is the one `reproduce` writes (verdicts.md of the full run, docs/djrc_plus.md);
    # they cannot drift: the README block must be that file's table, verdict for verdict.
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- verdicts:start -->\n(.*?)<!-- verdicts:end -->", readme, flags=re.S)
    assert block, "README has no generated verdict block"
    recorded = (ROOT / "docs" / "verdicts-full-run.md").read_text()
    assert block.group(1).strip() == recorded.strip()
    assert set(_table_rows(recorded).values()) <= {HOLDS, FAILS, INCONCLUSIVE, "partly holds"}


def test_noise_sweep_alone(tmp_path):
    out = tmp_path / "noise"
    summary = reproduce(
        out, seeds=2, workers=1, include_optimal=False, methods=["djrc+", "orfc"], only=["noise"], progress=False
    )
    assert "noise" in summary
    table = Table.from_csv_text((out / "fig6.csv").read_text(), NOISE_COLUMNS)
    config = make_config(seeds=2, include_optimal=False, methods=["djrc+", "orfc"], only=["noise"])
    assert len(table) == 2 * 2 * len(config.noise_levels)
    assert sorted(set(table["noise_psd_w_per_hz"].tolist())) == sorted(config.noise_levels)
    assert (out / "fig6_noise.png").stat().st_size > 0
    assert not (out / "fig4.csv").exists()
    report = (out / "report.md").read_text()
    assert "## Fig. 6: noise sensitivity" in report
    # At lower noise ORFC (always on R_min) is feasible at least as often as at Table I's.
    orfc = table.where(table["method"] == "orfc")
    share = {lvl: orfc["feasible"][orfc["noise_psd_w_per_hz"] == lvl].mean() for lvl in config.noise_levels}
    assert share[min(share)] >= share[max(share)]


def test_only_rejects_unknown_parts():
    from uavjrc.core.errors import InputError

    with pytest.raises(InputError, match="--only"):
        make_config(only=["fig7"])
