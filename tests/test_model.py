"""The system model of docs/reference.md §2 against the worked example and an independent implementation.

The reference implementation below is written from the equations of docs/reference.md §2 with
plain :mod:`math` and scalar loops; it shares nothing with :mod:`uavjrc.core.model`
except the parameter values it reads and the documented constraint tolerance
:data:`uavjrc.core.evaluation.FEASIBILITY_RTOL`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from uavjrc import Deployment, ElevationAngleChannel, FixedProbabilityChannel, Params, evaluate, make_params
from uavjrc.core import model
from uavjrc.core.evaluation import FEASIBILITY_RTOL

ORDER = ("C1", "C2", "C3", "C5", "C6", "C7", "C8", "FBS_MARGIN")
ELEVATION_A, ELEVATION_B = 9.61, 0.16  # documented defaults of ElevationAngleChannel

# --- the independent reference ---------------------------------------------------------


def ref_constants(p: dict[str, float]) -> tuple[float, float, float, float]:
    """Lambda, Gamma, K0 and the fixed-probability attenuation sum, straight from docs/reference.md §2."""
    lam = p["light_speed_m_per_s"] / p["carrier_hz"]
    noise = p["boltzmann_j_per_k"] * p["noise_temp_k"] * 10.0 ** (p["noise_figure_db"] / 10.0) * p["probing_loss"]
    k0 = (4.0 * math.pi * p["carrier_hz"] / p["light_speed_m_per_s"]) ** 2
    atten = p["los_prob"] * p["mu_los"] + p["nlos_prob"] * p["mu_nlos"]
    return lam, noise, k0, atten


def ref_gain(uav: Sequence[float], fbs: Sequence[float], p: dict[str, float], channel: str) -> float:
    """Eq. (5), or the elevation-angle S-curve variant, for one UAV."""
    dx, dy, dz = (uav[i] - fbs[i] for i in range(3))
    d2 = dx * dx + dy * dy + dz * dz
    _, _, k0, atten = ref_constants(p)
    if channel == "elevation":
        theta = math.degrees(math.atan2(abs(dz), math.hypot(dx, dy)))
        xi = 1.0 / (1.0 + ELEVATION_A * math.exp(-ELEVATION_B * (theta - ELEVATION_A)))
        atten = xi * p["mu_los"] + (1.0 - xi) * p["mu_nlos"]
    return 1.0 / (k0 * d2 * atten)


def reference(
    targets: Sequence[Sequence[float]],
    uavs: Sequence[Sequence[float]],
    gamma: Sequence[float],
    fbs: Sequence[float],
    p: dict[str, float],
    weights: Sequence[float] | None = None,
    rcs: Sequence[float] | None = None,
    channel: str = "fixed",
) -> dict[str, Any]:
    """Every figure and constraint verdict of a deployment, one scalar at a time.

    Returns
    -------
    dict
        Per-UAV lists ``d_mn``, ``eta``, ``R``, ``d_mh``, ``h``, ``psi``, ``r``;
        totals ``eta_t``, ``rate_t``, ``objective``; and ``violations``, a dict
        ``(constraint, uav, other) -> (value, limit)``.
    """
    n = len(targets)
    rcs = list(rcs) if rcs is not None else [p["rcs_m2"]] * n
    weights = list(weights) if weights is not None else [1.0] * n
    w = [x / sum(weights) for x in weights]
    lam, noise_r, _, _ = ref_constants(p)
    eta_min = 10.0 ** (p["snr_min_db"] / 10.0)
    g = [min(max(x, 0.0), 1.0) for x in gamma]  # figures use gamma clipped to [0, 1] (documented)
    out: dict[str, Any] = {k: [] for k in ("d_mn", "eta", "R", "d_mh", "h", "psi", "r")}
    for m in range(n):
        d = math.sqrt((uavs[m][0] - targets[m][0]) ** 2 + (uavs[m][1] - targets[m][1]) ** 2 + uavs[m][2] ** 2)
        numerator = (1.0 - g[m]) * p["p_total_w"] * p["gain_uav_tx"] * p["gain_uav_rx"] * lam**2 * rcs[m]
        denominator = (4.0 * math.pi) ** 3 * noise_r * p["bandwidth_radar_hz"]
        out["d_mn"].append(d)
        out["eta"].append(numerator / (denominator * d**4))
        out["R"].append((numerator / (denominator * eta_min)) ** 0.25)
        out["d_mh"].append(math.dist(uavs[m], fbs))
        out["h"].append(ref_gain(uavs[m], fbs, p, channel))
    received = [g[m] * p["p_total_w"] * p["gain_uav_tx"] * p["gain_fbs_rx"] * out["h"][m] for m in range(n)]
    for m in range(n):
        interference = sum(received[u] for u in range(n) if u != m)
        psi = received[m] / (interference + p["bandwidth_comm_hz"] * p["noise_psd_w_per_hz"])
        out["psi"].append(psi)
        out["r"].append(p["bandwidth_comm_hz"] * math.log1p(psi) / math.log(2.0))
    out["eta_t"] = sum(out["eta"])
    out["rate_t"] = sum(out["r"])
    out["objective"] = sum(wm * e for wm, e in zip(w, out["eta"], strict=True))
    out["weights"] = w
    out["violations"] = ref_violations(uavs, gamma, fbs, p, out)
    return out


def ref_violations(
    uavs: Sequence[Sequence[float]], gamma: Sequence[float], fbs: Sequence[float], p: dict[str, float], fig: dict
) -> dict[tuple[str, int | None, int | None], tuple[float, float]]:
    """C1-C8 and the FBS margin with the documented tolerance, checked pair by pair."""
    tol = FEASIBILITY_RTOL
    n = len(uavs)
    bad: dict[tuple[str, int | None, int | None], tuple[float, float]] = {}
    for m in range(n):
        if fig["d_mn"][m] > fig["R"][m] * (1 + tol):
            bad["C1", m, None] = (fig["d_mn"][m], fig["R"][m])
        if fig["r"][m] < p["rate_min_bps"] * (1 - tol):
            bad["C2", m, None] = (fig["r"][m], p["rate_min_bps"])
        for j in range(m + 1, n):
            d = math.dist(uavs[m], uavs[j])
            if d < p["d_g_m"] * (1 - tol):
                bad["C3", m, j] = (d, p["d_g_m"])
        if gamma[m] < -tol or gamma[m] > 1 + tol:
            bad["C8", m, None] = (gamma[m], 0.0 if gamma[m] < 0 else 1.0)
        gap = fbs[2] - uavs[m][2]
        if gap < p["d_h_m"] - tol * p["h_max_m"]:
            bad["FBS_MARGIN", m, None] = (gap, p["d_h_m"])
    boxes = (
        ("C5", 0, p["x_min_m"], p["x_max_m"]),
        ("C6", 1, p["y_min_m"], p["y_max_m"]),
        ("C7", 2, 0.0, p["h_max_m"]),
    )
    for name, axis, lo, hi in boxes:
        slack = tol * (hi - lo)
        for who, point in [*enumerate(uavs), (None, fbs)]:
            c = point[axis]
            too_low = c <= lo if name == "C7" else c < lo - slack  # C7: 0 < H, strict
            if too_low or c > hi + slack:
                bad[name, who, None] = (c, lo if too_low else hi)
    return bad


# --- helpers -----------------------------------------------------------------------------


def sig(x: float, digits: int = 7) -> float:
    """``x`` rounded to ``digits`` significant digits."""
    return float(f"{x:.{digits - 1}e}")


def assert_sig(actual: Sequence[float] | float, expected: Sequence[float] | float, digits: int = 7) -> None:
    """Every value of ``actual`` rounds to ``expected`` at ``digits`` significant digits."""
    a = np.atleast_1d(np.asarray(actual, dtype=float))
    e = np.atleast_1d(np.asarray(expected, dtype=float))
    assert a.shape == e.shape
    assert [sig(x, digits) for x in a] == [sig(x, digits) for x in e], (a.tolist(), e.tolist())


def violation_map(ev: Any) -> dict[tuple[str, int | None, int | None], tuple[float, float]]:
    return {(v.constraint, v.uav, v.other): (v.value, v.limit) for v in ev.violations}


# --- the worked example of docs/reference.md §2 -----------------------------------------------

EX_TARGETS = [[100.0, 200.0, 0.0], [600.0, 300.0, 0.0]]
EX_UAVS = [[130.0, 240.0, 50.0], [600.0, 300.0, 40.0]]
EX_GAMMA = [0.3, 0.5]
EX_FBS = [400.0, 500.0, 80.0]


@pytest.fixture(scope="module")
def example() -> Any:
    p = Params()
    return evaluate(Deployment.build(EX_TARGETS, EX_UAVS, EX_GAMMA, EX_FBS, p), p)


def test_example_constants() -> None:
    p = Params()
    assert_sig(p.wavelength_m, 0.06)
    assert_sig(p.radar_noise_j, 1.012435e-20)
    assert_sig(p.k0, 43864.91)
    assert FixedProbabilityChannel.attenuation(p) == pytest.approx(1.475, rel=1e-15)
    # The same constants from the closed forms: Gamma = k T0 10^(F/10) l, K0 = (4 pi / lambda)^2.
    assert p.radar_noise_j == pytest.approx(1.38e-23 * 290 * 10**0.5 * 0.8, rel=1e-15)
    assert p.k0 == pytest.approx((4 * math.pi / 0.06) ** 2, rel=1e-15)


def test_example_distances(example: Any) -> None:
    assert_sig(example.target_distance_m, [70.71068, 40.0])  # sqrt(30^2 + 40^2 + 50^2) = sqrt(5000)
    assert example.target_distance_m[0] == pytest.approx(math.sqrt(5000.0), rel=1e-15)
    assert_sig(example.fbs_distance_m, [376.0319, 285.6571])  # sqrt(141400), sqrt(81600)
    assert example.fbs_distance_m == pytest.approx([math.sqrt(141400.0), math.sqrt(81600.0)], rel=1e-15)


def test_example_radar(example: Any) -> None:
    assert_sig(example.radar_snr, [3010.337, 20998.44])
    assert_sig(example.radar_range_m, [523.7678, 481.5116])
    # The reference's own figures at the precision it prints them.
    assert example.radar_snr == pytest.approx([3010.337, 20998.445], abs=6e-4)
    assert example.radar_range_m == pytest.approx([523.768, 481.512], abs=6e-4)
    assert example.eta_total == pytest.approx(3010.337018 + 20998.444601, rel=1e-9)
    assert example.objective == pytest.approx(example.eta_total / 2, rel=1e-12)  # equal weights 1/2


def test_example_comms(example: Any) -> None:
    assert_sig(example.channel_gain, [1.093053e-10, 1.894090e-10])
    assert_sig(example.sinr, [1.966379e-4, 5.681152e-4])
    assert_sig(example.rate_bps, [11346.42, 32775.37])
    assert example.rate_total_bps == pytest.approx(11346.42 + 32775.37, abs=0.01)


def test_example_violates_c2_only(example: Any) -> None:
    assert [(v.constraint, v.uav) for v in example.violations] == [("C2", 0), ("C2", 1)]
    assert [v.limit for v in example.violations] == [1e5, 1e5]
    assert not example.feasible
    assert example.n_rate_satisfied == 0


def test_example_matches_reference() -> None:
    ref = reference(EX_TARGETS, EX_UAVS, EX_GAMMA, EX_FBS, Params().model_dump())
    assert_sig(ref["eta"], [3010.337, 20998.44])
    assert_sig(ref["r"], [11346.42, 32775.37])
    assert set(ref["violations"]) == {("C2", 0, None), ("C2", 1, None)}


# --- random deployments: uavjrc.evaluate == the reference -------------------------------


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def random_case(seed: int) -> dict[str, Any]:
    """A random deployment (and, for odd seeds, random parameters) that breaks constraints now and then."""
    rng = np.random.default_rng(seed)
    p = Params().model_dump()
    if seed % 2:
        x0, y0 = rng.uniform(-500, 500, 2)
        p.update(
            x_min_m=x0,
            x_max_m=x0 + rng.uniform(200, 2000),
            y_min_m=y0,
            y_max_m=y0 + rng.uniform(200, 2000),
            h_max_m=rng.uniform(120, 300),
            d_g_m=rng.uniform(5, 80),
            d_h_m=rng.uniform(0.5, 30),
            p_total_w=_log_uniform(rng, 1, 100),
            bandwidth_comm_hz=_log_uniform(rng, 1e6, 1e8),
            bandwidth_radar_hz=_log_uniform(rng, 1e6, 1e8),
            carrier_hz=_log_uniform(rng, 1e9, 3e10),
            gain_uav_tx=rng.uniform(1, 50),
            gain_uav_rx=rng.uniform(1, 50),
            gain_fbs_rx=rng.uniform(1, 50),
            noise_psd_w_per_hz=_log_uniform(rng, 1e-19, 1e-9),  # down to interference-limited
            noise_figure_db=rng.uniform(0, 10),
            probing_loss=rng.uniform(0.3, 1),
            los_prob=rng.uniform(0, 1),
            nlos_prob=rng.uniform(0, 1),
            mu_los=rng.uniform(0.1, 3),
            mu_nlos=rng.uniform(0.1, 3),
            rate_min_bps=_log_uniform(rng, 1e3, 1e8),
            snr_min_db=rng.uniform(-10, 40),
            rcs_m2=rng.uniform(0.1, 10),
        )
        p = {k: float(v) for k, v in p.items()}
    n = int(rng.integers(1, 8))
    lo = np.array([p["x_min_m"], p["y_min_m"]])
    span = np.array([p["x_max_m"], p["y_max_m"]]) - lo
    targets = lo + rng.uniform(size=(n, 2)) * span
    uavs = np.column_stack(
        [targets + rng.normal(0, 100, (n, 2)), rng.uniform(-0.1, 1.1, n) * p["h_max_m"]],
    )
    if n > 1 and rng.uniform() < 0.5:  # a pair too close for C3
        i, j = rng.choice(n, 2, replace=False)
        step = rng.normal(size=3)
        uavs[j] = uavs[i] + step / np.linalg.norm(step) * rng.uniform(0.1, 1.5) * p["d_g_m"]
    gamma = rng.uniform(0, 1, n)
    if rng.uniform() < 0.3:
        gamma[rng.integers(n)] = rng.uniform(-0.3, 1.3)
    fbs = np.append(lo - 0.05 * span + rng.uniform(size=2) * 1.1 * span, rng.uniform(-0.1, 1.2) * p["h_max_m"])
    return {
        "targets": targets,
        "uavs": uavs,
        "gamma": gamma,
        "fbs": fbs,
        "p": p,
        "weights": rng.uniform(0.01, 3, n),
        "rcs": rng.uniform(0.1, 10, n),
        "channel": "elevation" if seed % 3 == 0 else "fixed",
    }


@pytest.mark.parametrize("seed", range(150))
def test_evaluate_matches_reference(seed: int) -> None:
    case = random_case(seed)
    params = make_params(case["p"])
    channel = ElevationAngleChannel() if case["channel"] == "elevation" else FixedProbabilityChannel()
    dep = Deployment.build(
        case["targets"], case["uavs"], case["gamma"], case["fbs"], params, case["weights"], case["rcs"]
    )
    ev = evaluate(dep, params, channel)
    ref = reference(
        case["targets"].tolist(),
        case["uavs"].tolist(),
        case["gamma"].tolist(),
        case["fbs"].tolist(),
        case["p"],
        case["weights"].tolist(),
        case["rcs"].tolist(),
        case["channel"],
    )
    rel = 1e-9
    np.testing.assert_allclose(ev.target_distance_m, ref["d_mn"], rtol=rel)
    np.testing.assert_allclose(ev.radar_snr, ref["eta"], rtol=rel)
    np.testing.assert_allclose(ev.radar_range_m, ref["R"], rtol=rel)
    np.testing.assert_allclose(ev.fbs_distance_m, ref["d_mh"], rtol=rel)
    np.testing.assert_allclose(ev.channel_gain, ref["h"], rtol=rel)
    np.testing.assert_allclose(ev.sinr, ref["psi"], rtol=rel)
    np.testing.assert_allclose(ev.rate_bps, ref["r"], rtol=rel)
    np.testing.assert_allclose(dep.weights, ref["weights"], rtol=rel)
    assert ev.eta_total == pytest.approx(ref["eta_t"], rel=rel)
    assert ev.rate_total_bps == pytest.approx(ref["rate_t"], rel=rel)
    assert ev.objective == pytest.approx(ref["objective"], rel=rel)
    got = violation_map(ev)
    assert set(got) == set(ref["violations"])
    for key, (value, limit) in ref["violations"].items():
        assert got[key][0] == pytest.approx(value, rel=rel, abs=1e-9)
        assert got[key][1] == pytest.approx(limit, rel=rel)
    assert ev.feasible == (not ref["violations"])
    ranks = [ORDER.index(v.constraint) for v in ev.violations]
    assert ranks == sorted(ranks)


def test_random_cases_exercise_every_constraint() -> None:
    """The random cases above reach every verdict, so the comparison is not vacuous."""
    seen: set[str] = set()
    feasible = 0
    for seed in range(150):
        c = random_case(seed)
        ref = reference(
            c["targets"].tolist(), c["uavs"].tolist(), c["gamma"].tolist(), c["fbs"].tolist(), c["p"], channel="fixed"
        )
        seen |= {k[0] for k in ref["violations"]}
        feasible += not ref["violations"]
    assert seen == set(ORDER)


def test_interference_matters_in_comparison() -> None:
    """At least one random case is interference-limited (interference above noise), so Sigma_{u!=m} is tested."""
    limited = 0
    for seed in range(1, 150, 2):
        c = random_case(seed)
        p = c["p"]
        h = [ref_gain(u, c["fbs"], p, "fixed") for u in c["uavs"].tolist()]
        rx = [
            min(max(g, 0), 1) * p["p_total_w"] * p["gain_uav_tx"] * p["gain_fbs_rx"] * x
            for g, x in zip(c["gamma"], h, strict=True)
        ]
        noise = p["bandwidth_comm_hz"] * p["noise_psd_w_per_hz"]
        limited += any(sum(rx) - r > noise for r in rx)
    assert limited >= 5


# --- constraint boundaries (the documented tolerance decisions) ---------------------------


def _one_uav(uav: Sequence[float], gamma: float, fbs: Sequence[float], params: Params | None = None) -> Any:
    p = params or Params()
    return evaluate(Deployment.build([[500.0, 500.0]], [uav], [gamma], fbs, p), p)


def test_c1_holds_exactly_at_the_radar_range() -> None:
    p = Params()
    rng = float(model.radar_range([0.5], [1.0], p)[0])
    on_range = _one_uav([500.0, 500.0 + math.sqrt(rng**2 - 50.0**2), 50.0], 0.5, [500.0, 500.0, 90.0], p)
    assert on_range.target_distance_m[0] == pytest.approx(rng, rel=1e-12)
    assert "C1" not in {v.constraint for v in on_range.violations}
    beyond = _one_uav([500.0, 500.0 + math.sqrt((rng * 1.001) ** 2 - 50.0**2), 50.0], 0.5, [500.0, 500.0, 90.0], p)
    assert [v.constraint for v in beyond.violations if v.constraint == "C1"] == ["C1"]


def test_c7_is_strict_at_zero_and_inclusive_at_h_max() -> None:
    zero = _one_uav([520.0, 500.0, 0.0], 0.5, [500.0, 520.0, 50.0])
    assert {(v.constraint, v.uav, v.value, v.limit) for v in zero.violations if v.constraint == "C7"} == {
        ("C7", 0, 0.0, 0.0)
    }
    top = _one_uav([500.0, 500.0, 50.0], 0.5, [500.0, 520.0, 100.0])  # FBS exactly at H_max
    assert "C7" not in {v.constraint for v in top.violations}
    over = _one_uav([500.0, 500.0, 50.0], 0.5, [500.0, 520.0, 100.001])
    assert [(v.constraint, v.uav, v.limit) for v in over.violations if v.constraint == "C7"] == [("C7", None, 100.0)]


def test_fbs_margin_and_c8_boundaries() -> None:
    exact = _one_uav([500.0, 500.0, 50.0], 1.0, [500.0, 520.0, 60.0])  # gap = d_h = 10 exactly, gamma = 1
    names = {v.constraint for v in exact.violations}
    assert "FBS_MARGIN" not in names and "C8" not in names
    short = _one_uav([500.0, 500.0, 50.0], 1.0 + 1e-6, [500.0, 520.0, 59.99])
    got = {v.constraint: (v.value, v.limit) for v in short.violations}
    assert got["FBS_MARGIN"] == pytest.approx((9.99, 10.0))
    assert got["C8"] == (1.0 + 1e-6, 1.0)
    # gamma = 1 leaves no radar power: eta = 0, range 0, and eta_t = 0 is -inf dB without a warning.
    assert exact.radar_snr[0] == 0.0 and exact.radar_range_m[0] == 0.0
    assert exact.eta_total_db == -math.inf


def test_c3_holds_exactly_at_d_g() -> None:
    p = Params()
    targets = [[100.0, 100.0], [140.0, 100.0], [100.0, 139.0]]
    uavs = [[100.0, 100.0, 40.0], [140.0, 100.0, 40.0], [100.0, 139.0, 40.0]]  # 40 m apart, and 39 m
    ev = evaluate(Deployment.build(targets, uavs, [0.5] * 3, [110.0, 110.0, 60.0], p), p)
    assert [(v.constraint, v.uav, v.other, v.value) for v in ev.violations if v.constraint == "C3"] == [
        ("C3", 0, 2, 39.0)
    ]


# --- analytic gradients -------------------------------------------------------------------


def _fd(fun: Any, x: np.ndarray, step: float) -> np.ndarray:
    grad = np.empty_like(x)
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = step
        grad[i] = (fun(x + e) - fun(x - e)) / (2 * step)
    return grad


@pytest.mark.parametrize("channel", [FixedProbabilityChannel(), ElevationAngleChannel()], ids=["fixed", "elevation"])
@pytest.mark.parametrize("noise_psd", [0.5e-10, 1e-18], ids=["noise-limited", "interference-limited"])
@pytest.mark.parametrize("seed", range(4))
def test_sum_rate_gradient_matches_finite_differences(channel: Any, noise_psd: float, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    p = Params().replace(noise_psd_w_per_hz=noise_psd)
    n = int(rng.integers(1, 7))
    uavs = np.column_stack([rng.uniform(0, 1000, (n, 2)), rng.uniform(20, 60, n)])
    gamma = rng.uniform(0.05, 1, n)
    fbs = np.array([*rng.uniform(200, 800, 2), 80.0])
    unit = gamma * p.p_total_w * p.gain_uav_tx * p.gain_fbs_rx
    value, grad = model.sum_rate_and_grad(unit, uavs - fbs, p, channel)
    name = channel.name
    ref_rates = reference(
        uavs[:, :2].tolist(), uavs.tolist(), gamma.tolist(), fbs.tolist(), p.model_dump(), channel=name
    )
    assert value == pytest.approx(sum(ref_rates["r"]), rel=1e-10)
    numeric = _fd(lambda f: model.sum_rate_and_grad(unit, uavs - f, p, channel)[0], fbs, 1e-3)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-7 * np.abs(numeric).max())
    assert np.abs(grad).max() > 0


@pytest.mark.parametrize("channel", [FixedProbabilityChannel(), ElevationAngleChannel()], ids=["fixed", "elevation"])
def test_gain_grad_matches_finite_differences(channel: Any) -> None:
    rng = np.random.default_rng(7)
    p = Params()
    n = 40
    horizontal = rng.normal(size=(n, 2))
    horizontal *= (rng.uniform(1, 800, n) / np.linalg.norm(horizontal, axis=1))[:, None]
    dz = rng.choice([-1.0, 1.0], n) * rng.uniform(1, 100, n)
    delta = np.column_stack([horizontal, dz])
    h, grad = channel.gain_grad(delta, p)
    np.testing.assert_allclose(h, channel.gain(delta, p), rtol=1e-14)
    np.testing.assert_allclose(
        h, [ref_gain(d, (0.0, 0.0, 0.0), p.model_dump(), channel.name) for d in delta], rtol=1e-12
    )
    step = 1e-4
    numeric = np.empty_like(delta)
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        numeric[:, k] = (channel.gain(delta + e, p) - channel.gain(delta - e, p)) / (2 * step)
    scale = np.abs(numeric).max(axis=1, keepdims=True)  # per UAV: components near 0 get an absolute bound
    assert np.all(np.abs(grad - numeric) <= 1e-6 * scale)


def test_fixed_gain_gradient_closed_form() -> None:
    """d h / d delta = -2 h delta / d^2 for h proportional to d^-2 (eq. 5)."""
    p = Params()
    delta = np.array([[30.0, 40.0, 0.0], [-270.0, -260.0, -30.0]])
    h, grad = FixedProbabilityChannel().gain_grad(delta, p)
    expected = -2 * h[:, None] * delta / np.array([2500.0, 141400.0])[:, None]
    np.testing.assert_allclose(grad, expected, rtol=1e-14)
    assert h[1] == pytest.approx(1.093053e-10, rel=5e-7)  # UAV 0 of the worked example
