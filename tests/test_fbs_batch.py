"""The FBS ascent of many layouts at once: row l is bit-for-bit layout l's ascent alone."""

from __future__ import annotations

import numpy as np
import pytest

from uavjrc import Params
from uavjrc.core.channel import ElevationAngleChannel, FixedProbabilityChannel
from uavjrc.solvers.fbs import BacktrackingStep, FbsBounds, FixedStep, optimise_fbs
from uavjrc.solvers.fbs_objectives import FbsView, make_objective

OBJECTIVES = ["sum_rate", "max_min_rate", "least_power", "sensing"]


def _layouts(n_layouts: int, m: int, seed: int, params: Params) -> dict[str, np.ndarray]:
    """Random UAV states; some FBS starts far off (long ascents), some on the optimum's side of a bound."""
    rng = np.random.default_rng(seed)
    hi = np.array([params.x_max_m, params.y_max_m])
    targets = rng.uniform(0.0, 1.0, size=(n_layouts, m, 2)) * hi
    uavs = np.concatenate(
        [targets + rng.normal(0.0, 20.0, size=targets.shape), rng.uniform(10, 60, (n_layouts, m, 1))], -1
    )
    uavs[..., :2] = np.clip(uavs[..., :2], 0.0, hi)
    gamma = rng.uniform(0.0, 1.0, size=(n_layouts, m))
    fbs = np.concatenate([rng.uniform(0.0, 1.0, (n_layouts, 2)) * hi, rng.uniform(0, 200, (n_layouts, 1))], -1)
    trial = rng.choice([np.inf, 0.0, 0.005, 0.5, 3.0, 40.0], size=n_layouts)
    return {
        "targets": targets,
        "uavs": uavs,
        "gamma": gamma,
        "fbs": fbs,
        "trial": trial,
        "rcs": rng.uniform(0.5, 2.0, (n_layouts, m)),
        "weights": np.full((n_layouts, m), 1.0 / m),
    }


def _view(d: dict[str, np.ndarray], rows) -> FbsView:
    return FbsView(
        d["uavs"][rows], d["gamma"][rows], d["fbs"][rows], d["targets"][rows], d["rcs"][rows], d["weights"][rows]
    )


@pytest.mark.parametrize("objective", OBJECTIVES)
@pytest.mark.parametrize("rule", [BacktrackingStep(), BacktrackingStep(max_step_m=2.0), FixedStep(alpha=1e-4)])
@pytest.mark.parametrize(
    ("m", "channel"), [(2, FixedProbabilityChannel()), (20, ElevationAngleChannel()), (7, FixedProbabilityChannel())]
)
def test_batch_ascent_is_the_one_layout_ascent(objective: str, rule, m: int, channel) -> None:
    params = Params(p_total_w=12.0)
    d = _layouts(30, m, m * 7 + len(objective), params)
    everyone = slice(None)
    batch_f, tol = make_objective(objective, _view(d, everyone), params, channel, 1.0)
    out = optimise_fbs(
        d["fbs"],
        d["uavs"],
        d["gamma"],
        params,
        channel,
        max_steps=15,
        tol=tol,
        rule=rule,
        trial_m=d["trial"],
        objective=batch_f,
    )
    steps_differ = set()
    for k in range(len(d["fbs"])):
        one_f, _ = make_objective(objective, _view(d, k), params, channel, 1.0)
        one = optimise_fbs(
            d["fbs"][k],
            d["uavs"][k],
            d["gamma"][k],
            params,
            channel,
            max_steps=15,
            tol=tol,
            rule=rule,
            trial_m=float(d["trial"][k]),
            objective=one_f,
        )
        assert one.fbs.tobytes() == out.fbs[k].tobytes()
        assert one.value == out.value[k] and one.trial_m == out.trial_m[k]
        steps_differ.add(float(np.linalg.norm(one.fbs - d["fbs"][k])))
    assert len(steps_differ) > 10  # the layouts really went different ways


def test_batch_default_objective_is_sum_rate() -> None:
    params, channel = Params(), FixedProbabilityChannel()
    d = _layouts(12, 5, 3, params)
    out = optimise_fbs(d["fbs"], d["uavs"], d["gamma"], params, channel, trial_m=d["trial"])
    for k in range(12):
        one = optimise_fbs(d["fbs"][k], d["uavs"][k], d["gamma"][k], params, channel, trial_m=float(d["trial"][k]))
        assert one.fbs.tobytes() == out.fbs[k].tobytes() and one.value == out.value[k]


def test_batch_bounds_are_per_layout() -> None:
    params = Params()
    uavs = np.zeros((2, 3, 3))
    uavs[0, :, 2], uavs[1, :, 2] = [10, 20, 30], [5, 5, 5]
    bounds = FbsBounds.for_uavs(uavs, params)
    assert bounds.lo[:, 2].tolist() == [30 + params.d_h_m, 5 + params.d_h_m]
    assert bounds.take(np.array([1])).lo.tolist() == [[params.x_min_m, params.y_min_m, 5 + params.d_h_m]]
