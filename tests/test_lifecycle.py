"""One lifecycle for every solver, callback=, warm_start, pluggable FBS objectives and DJRC's three phases."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from uavjrc import InputError, Params, Scenario, solve
from uavjrc.cli.progress import ProgressBar
from uavjrc.core.channel import FixedProbabilityChannel
from uavjrc.core.system import System
from uavjrc.solvers import djrc_swarm, solver_class
from uavjrc.solvers.common import initial_fbs, start_positions
from uavjrc.solvers.fbs import BacktrackingStep, FbsBounds, FbsObjective, FixedStep, SumRate, optimise_fbs

P = Params()
CHANNEL = FixedProbabilityChannel()
FAST_OPTIMAL = {"starts": 1, "hub_starts": 1}


@pytest.mark.parametrize("method", ["djrc", "froc", "orfc", "optimal"])  # djrc+ returns its best iterate
def test_callback_sees_the_state_after_every_iteration(method):
    sc = Scenario.random(4, 2)
    options = FAST_OPTIMAL if method == "optimal" else {}
    seen = []
    r = solve(sc, method, callback=seen.append, **options)
    assert [it.iteration for it in seen] == list(range(1, len(seen) + 1))
    assert all(it.method == method and it.uavs.shape == (4, 3) for it in seen)
    if method == "optimal":  # one iteration per start: as is, polished (and perhaps polished again)
        solver = f"+{r.options['nlp_solver']}"  # a polished candidate's label is its start's plus the solver
        assert len(seen) == len({c["start"].removesuffix(solver) for c in r.info["candidates"]})
        assert seen[-1].state[-1].objective == r.info["candidates"][-1]["objective"]
    else:
        assert len(seen) == r.iterations
        np.testing.assert_array_equal(seen[-1].uavs, r.uavs)
        assert seen[-1].rate_total_bps == pytest.approx(r.rate_total_bps, rel=1e-12)
        assert [it.eta_total for it in seen] == r.history.eta_total[1:]


@pytest.mark.parametrize("method", ["djrc", "djrc+", "froc", "orfc", "optimal"])
def test_stepping_by_hand_gives_the_same_answer_as_run(method):
    sc = Scenario.random(3, 5)
    cls = solver_class(method)
    opts = cls.Options.parse(FAST_OPTIMAL if method == "optimal" else {})
    solver = cls(sc, opts, CHANNEL)
    solver.setup()
    while solver.has_next():
        solver.next()
    by_hand = solver.result()
    run = cls(sc, opts, CHANNEL).run()
    assert by_hand.to_dict() | {"elapsed_s": 0} == run.to_dict() | {"elapsed_s": 0}


def test_progress_bar_is_driven_by_the_callback():
    with ProgressBar("djrc", enabled=True) as bar:
        r = solve(Scenario.random(3, 0), "djrc", callback=bar)
        assert bar.bar is not None and bar.bar.n == r.iterations and bar.bar.total == djrc_swarm.DjrcOptions().max_iter
    assert bar.bar is None


def test_warm_start_from_a_converged_answer():
    sc = Scenario.random(5, 6)
    first = solve(sc, "djrc")
    assert first.status == "converged" and first.iterations > 0
    again = solve(sc, "djrc", warm_start=first)
    assert again.status == "converged" and again.iterations == 0
    np.testing.assert_array_equal(again.uavs, first.uavs)
    froc = solve(sc, "froc")
    warm = solve(sc, "froc", warm_start=froc)
    assert warm.iterations < froc.iterations and warm.status == "converged"
    np.testing.assert_allclose(warm.fbs, froc.fbs, atol=2 * froc.options["fbs_move_tol_m"])
    opt = solve(sc, "optimal", warm_start=first, seed_methods="", starts=0, hub_starts=0)
    assert [c["start"] for c in opt.info["candidates"]][:2] == ["warm", f"warm+{opt.options['nlp_solver']}"]
    assert opt.objective >= first.objective


def test_warm_start_must_fit_the_scenario():
    first = solve(Scenario.random(3, 1), "froc")
    bare = SimpleNamespace(uavs=first.uavs, gamma=first.gamma, fbs=first.fbs)  # says nothing of its targets
    with pytest.raises(InputError, match="warm_start: uavs: must be 4 rows"):
        solve(Scenario.random(4, 1), "djrc", warm_start=bare)
    # A result for other targets is adapted (docs/operations.md): its shared targets keep their stations.
    more = Scenario(np.vstack([first.deployment.targets, [[900.0, 900.0]]]))
    assert solve(more, "djrc", warm_start=first).deployment.targets.shape == (4, 2)
    with pytest.raises(InputError, match="warm_start"):
        solve(Scenario.random(3, 1), "djrc", warm_start="nothing")


class ClosestTo:
    """A toy FBS objective: -|fbs - point|^2, maximised at the point's projection onto the bounds."""

    def __init__(self, point):
        self.point = np.asarray(point, dtype=float)

    def value(self, fbs):
        return -float(np.sum((fbs - self.point) ** 2))

    def value_and_grad(self, fbs):
        return self.value(fbs), -2.0 * (fbs - self.point)


@pytest.mark.parametrize("rule", [BacktrackingStep(max_step_m=50.0), FixedStep(alpha=0.25)], ids=["backtrack", "fixed"])
def test_any_objective_drops_into_the_fbs_update(rule):
    uavs = np.array([[100.0, 100.0, 40.0], [300.0, 200.0, 60.0]])
    gamma = np.full(2, 0.5)
    goal = np.array([900.0, -50.0, 20.0])  # outside the bounds: y below 0, height below the floor 70 m
    out = optimise_fbs(
        np.array([200.0, 150.0, 80.0]), uavs, gamma, P, CHANNEL, max_steps=500, tol=1e-6, rule=rule,
        objective=ClosestTo(goal),
    )  # fmt: skip
    np.testing.assert_allclose(out.fbs, [900.0, 0.0, 70.0], atol=0.02)  # backtracking stops below 0.01 m steps
    assert out.value == pytest.approx(-(50.0**2 + 50.0**2), rel=1e-3)
    assert isinstance(ClosestTo(goal), FbsObjective) and isinstance(SumRate(uavs, gamma, P, CHANNEL), FbsObjective)
    assert FbsBounds.for_uavs(uavs, P).lo[2] == 70.0


def _crowded_swarm():
    params = P.replace(x_max_m=600.0, y_max_m=600.0, rate_min_bps=1e6)
    sc = Scenario.random(30, 3, params)
    positions, _ = start_positions(sc.targets, params)
    state = djrc_swarm.SwarmState(
        djrc_swarm.UavState(positions, np.full(30, 0.3), sc.targets, np.ones(30), np.arange(30)),
        initial_fbs(sc.targets, positions[:, 2], params),
        0,
    )
    return state, System(params, CHANNEL)


class BlindSensor:
    """A neighbour sensor that reports every other UAV right on top of each point: nobody may move."""

    def clearance(self, points, owners, radius):
        return np.zeros(len(points))


def test_the_three_phases_compose_to_swarm_step_and_take_any_sensor():
    state, system = _crowded_swarm()
    options = djrc_swarm.DjrcOptions(step_move_m=15.0)
    config = djrc_swarm.StepConfig.from_options(options)
    observation = djrc_swarm.observe(state, system)
    assert isinstance(observation.sensor, djrc_swarm.KdTreeSensor) and isinstance(
        BlindSensor(), djrc_swarm.NeighbourSensor
    )
    decision = djrc_swarm.decide(state, observation, system, config)
    assert np.count_nonzero(decision.action == djrc_swarm.MOVE) > 0
    stepped = djrc_swarm.swarm_step(state, system.params, system.channel, options)
    applied = djrc_swarm.apply(state, decision, system, options)
    np.testing.assert_array_equal(applied.uavs.position, stepped.uavs.position)
    np.testing.assert_array_equal(applied.fbs, stepped.fbs)
    # The same broadcast with a sensor that sees a neighbour everywhere: a2 is never available.
    blind = djrc_swarm.decide(state, type(observation)(observation.broadcast, BlindSensor()), system, config)
    assert not np.any(blind.action == djrc_swarm.MOVE)
    movers = decision.action == djrc_swarm.MOVE  # these now raise gamma or, where a1 breaks C1, are stuck
    assert np.all((blind.action[movers] == djrc_swarm.RAISE_GAMMA) | blind.stuck[movers])
