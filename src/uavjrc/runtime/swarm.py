"""Launch a swarm of agents, inject faults, and assemble the result.

:func:`run_swarm` is the Python entry point behind ``uavjrc swarm``. It binds
one UDP socket per agent on 127.0.0.1, starts the FBS, the sensing service
and one agent per UAV, either as asyncio tasks in this process or as one OS
process each (``processes=True``), kills and restarts UAV agents at the
rounds asked for, waits for the FBS to finish (every wait is bounded), stops
everything it started, and returns a :class:`SwarmResult`: the usual result
of the UAVs that are still flying, plus a ``network`` section.
"""

from __future__ import annotations

import asyncio
import secrets
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.channel import ChannelModel, make_channel
from ..core.errors import InputError
from ..core.evaluation import Deployment
from ..scenario.result import History, SolveResult
from ..scenario.scenario import Scenario
from ..solvers.djrc_swarm import UavState
from .fbs_agent import run_fbs
from .link import Endpoint
from .messages import FBS, REASONS, SKY, Bounds, uav_name
from .methods import MethodAdapter, adapter_class
from .network import NetworkOptions, check_events, check_os_limits, check_split, parse_network
from .processes import Processes
from .sensing import run_sky
from .transports import transport_plan
from .uav_agent import run_uav

#: Field ranges are the area widened by this many metres (a UAV never leaves the area itself).
AREA_MARGIN_M = 1.0


def make_key() -> bytes | None:
    """A fresh 256-bit key for one run (kept in memory only; forked agents inherit it)."""
    return secrets.token_bytes(32)


@dataclass
class SwarmResult(SolveResult):
    """A :class:`~uavjrc.scenario.result.SolveResult` of the UAVs still flying, plus what the network did.

    ``network`` holds message counts (sent, lost, late, invalid), rounds, wall
    time, and the UAVs lost and rejoined; ``trace`` (not written to JSON) the
    FBS's positions per round and every UAV agent's own log, for audits.
    """

    network: dict[str, Any] = field(default_factory=dict)
    trace: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        out["network"] = self.network
        return out


def run_swarm(
    scenario: Scenario,
    method: str = "djrc",
    *,
    channel: str | ChannelModel | None = None,
    network: NetworkOptions | dict[str, Any] | None = None,
    key: bytes | None = None,
    **options: Any,
) -> SwarmResult:
    """Run ``method`` as a distributed system: one agent per UAV, the FBS and a sensing service.

    Parameters
    ----------
    scenario : Scenario
    method : str
        A method with a runtime adapter (``djrc``; see :func:`runtime_methods`).
    channel : str or ChannelModel, optional
    network : NetworkOptions or dict, optional
        Transport, faults and time-outs; its field names may also be passed
        as keyword arguments (``loss=0.1, processes=True``).
    key : bytes, optional
        The run's 32-byte key. Default: a fresh one made here. Launchers on
        two machines (``agents`` ``fbs`` here and ``uavs`` there, see
        :func:`run_uav_agents`) must share one.
    **options
        The method's options, as for :func:`uavjrc.solve` (e.g. ``max_iter``).

    Returns
    -------
    SwarmResult
        With no faults, the same deployment as ``solve(scenario, method)``.
    """
    net_fields = set(NetworkOptions.model_fields)
    net_values = dict(network.model_dump() if isinstance(network, NetworkOptions) else network or {})
    net_values.update({k: options.pop(k) for k in list(options) if k in net_fields})
    for name in ("kill", "rejoin"):  # (uav, round) pairs may come as lists, e.g. from JSON
        if isinstance(net_values.get(name), list | tuple):
            net_values[name] = tuple(tuple(e) if isinstance(e, list | tuple) else e for e in net_values[name])
    net = parse_network(net_values)
    check_os_limits(scenario.n_targets, net.processes)
    cls = adapter_class(method)
    opts = cls.Options.parse(options)
    model = scenario.channel if channel is None else make_channel(channel)
    adapter = cls(opts, scenario.params, model)
    check_events(net, scenario.n_targets)
    check_split(net, key)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return _Run(scenario, adapter, net, model, key).go()


def run_uav_agents(
    scenario: Scenario,
    method: str,
    *,
    key: bytes,
    network: NetworkOptions | dict[str, Any],
    channel: str | ChannelModel | None = None,
    **options: Any,
) -> dict[int, Any]:
    """Run only the UAV agents of a swarm whose FBS runs elsewhere (``agents="uavs"``, Zenoh).

    Returns each UAV agent's record: its final state (position [m], gamma,
    last round), its log and its link counters (``rejected`` among them).
    """
    net = parse_network({**dict(network.model_dump() if isinstance(network, NetworkOptions) else network)})
    net = net.model_copy(update={"agents": "uavs"})
    check_split(net, key)
    cls = adapter_class(method)
    model = scenario.channel if channel is None else make_channel(channel)
    run = _Run(scenario, cls(cls.Options.parse(options), scenario.params, model), net, model, key)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return run.go_uavs()


class _Run:
    """One run: the plan, the sockets, the agents, the outcome."""

    def __init__(
        self, scenario: Scenario, adapter: MethodAdapter, net: NetworkOptions, channel: ChannelModel, key: bytes | None
    ):
        self.scenario, self.adapter, self.net, self.channel = scenario, adapter, net, channel
        self.timing = net.timing()
        self.faults = net.faults()
        self.m = scenario.n_targets
        self.killed: list[dict[str, int]] = []
        self.restarted: list[dict[str, int]] = []
        self.boots = [0] * self.m
        self.key = make_key() if key is None else key
        p = scenario.params
        self.bounds = Bounds.for_area(
            (p.x_min_m, p.x_max_m),
            (p.y_min_m, p.y_max_m),
            p.h_max_m,
            self.m,
            adapter.options.max_iter + 1,
            AREA_MARGIN_M,
        )

    def limit_s(self) -> float:
        """A bound on the whole run [s]: start, every round at its time-out, and the shutdown."""
        t = self.timing
        return t.start_timeout_s + (self.adapter.options.max_iter + 2) * (t.round_timeout_s + t.resend_s) + 30.0

    def go_uavs(self) -> dict[int, Any]:
        """Only the UAV agents (the FBS runs on another machine): their records."""
        self.start, unresolved = self.adapter.start(self.scenario)
        if unresolved:
            raise InputError(f"targets too crowded to start apart (UAVs {unresolved[:10]})", "swarm")
        names = [FBS, SKY, *(uav_name(m) for m in range(self.m))]
        self.plan = transport_plan(self.net.transport)(names, self.net, self.key)
        try:
            return asyncio.run(self._in_process())["uavs"]
        finally:
            self.plan.close()

    def go(self) -> SwarmResult:
        started = time.perf_counter()
        self.start, unresolved = self.adapter.start(self.scenario)
        if unresolved:  # as DJRC: the swarm cannot take off apart, so no agent starts
            return self._grounded(unresolved, time.perf_counter() - started)
        names = [FBS, SKY, *(uav_name(m) for m in range(self.m))]
        self.plan = transport_plan(self.net.transport)(names, self.net, self.key)
        try:
            outcome = Processes(self).run() if self.net.processes else asyncio.run(self._in_process())
        finally:
            self.plan.close()
        return self._result(outcome, time.perf_counter() - started)

    def _grounded(self, unresolved: list[int], wall_s: float) -> SwarmResult:
        sc, p = self.scenario, self.scenario.params
        hello = UavState(self.start, np.zeros(self.m), sc.targets, sc.rcs, np.arange(self.m))
        fbs = self.adapter.initial_fbs(hello)
        dep = Deployment(sc.targets, self.start, np.zeros(self.m), fbs, sc.weights, sc.rcs)
        message = (
            f"targets too crowded to start apart: UAVs {', '.join(str(u) for u in unresolved[:10])} cannot be "
            f"separated by d_g = {p.d_g_m:g} m below H_max - d_h = {p.h_max_m - p.d_h_m:g} m; no agent was started"
        )
        result = SwarmResult.build(
            self.adapter.name,
            "infeasible",
            message,
            0,
            dep,
            p,
            elapsed_s=wall_s,
            options=self.adapter.options.model_dump(),
            channel=self.channel,
        )
        result.network = {
            "transport": self.net.transport,
            "rejected": {},
            "messages_rejected": 0,
            "rounds": 0,
            "messages_sent": 0,
            "messages_lost": 0,
            "messages_late": 0,
            "round_timeouts": 0,
            "wall_s": wall_s,
            "uavs_lost": [],
            "uavs_rejoined": [],
        }
        result.trace = self._trace([fbs.tolist()], {})
        return result

    def _trace(self, fbs_log: list, uav_logs: dict) -> dict[str, Any]:
        sc = self.scenario
        return {
            "fbs": fbs_log,
            "uav_logs": uav_logs,
            "start": self.start.tolist(),
            "targets": sc.targets.tolist(),
            "rcs": sc.rcs.tolist(),
        }

    # --- agents ------------------------------------------------------------------------
    def endpoint(self, name: str, stream: int, inc: int = 0) -> Endpoint:
        return Endpoint(name, self.plan.transport(name), self.faults, stream, self.key, self.bounds, inc)

    def uav_coroutine(self, uav: int, boot: int) -> Any:
        start = self.start[uav] if boot == 0 else None
        ep = self.endpoint(uav_name(uav), 2 + uav + boot * self.m, boot)
        sc = self.scenario
        weight = float(sc.weights[uav])
        return run_uav(ep, uav, sc.targets[uav], float(sc.rcs[uav]), weight, start, self.adapter, self.timing, boot)

    def sky_coroutine(self) -> Any:
        return run_sky(self.endpoint(SKY, 1), self.start, self.scenario.params, self.timing, self.adapter.retry_rounds)

    def fbs_coroutine(self, on_round: Any) -> Any:
        o = self.adapter.options
        return run_fbs(self.endpoint(FBS, 0), self.m, self.adapter, o.max_iter, o.history, self.timing, on_round)

    def events_at(self, round_: int) -> tuple[list[int], list[int]]:
        kills = [u for u, r in self.net.kill if r == round_]
        rejoins = [u for u, r in self.net.rejoin if r == round_]
        return kills, rejoins

    async def _in_process(self) -> dict[str, Any]:
        uavs: dict[int, asyncio.Task] = {}
        finished: list[Any] = []

        def on_round(r: int) -> None:
            kills, rejoins = self.events_at(r)
            for u in kills:
                if not uavs[u].done():
                    uavs[u].cancel()  # the agent really stops: its task ends, its socket closes
                    self.killed.append({"uav": u, "round": r})
            for u in rejoins:
                if uavs[u].done():
                    finished.append(uavs[u])
                    self.boots[u] += 1
                    uavs[u] = asyncio.create_task(self.uav_coroutine(u, self.boots[u]))
                    self.restarted.append({"uav": u, "round": r})

        here = self.net.agents
        if here == "uavs":  # the FBS and the sensing service run on another machine
            fbs = sky = asyncio.create_task(asyncio.sleep(0))
        else:
            sky = asyncio.create_task(self.sky_coroutine())
            fbs = asyncio.create_task(self.fbs_coroutine(on_round))
        if here != "fbs":
            for m in range(self.m):
                uavs[m] = asyncio.create_task(self.uav_coroutine(m, 0))
        try:
            if here == "uavs":
                await asyncio.wait(list(uavs.values()), timeout=self.limit_s())
                fbs_out = None
            else:
                fbs_out = await asyncio.wait_for(fbs, self.limit_s())
            rest = [sky, *uavs.values()]
            await asyncio.wait(rest, timeout=self.timing.idle_timeout_s + 5)
        finally:
            for task in [fbs, sky, *uavs.values()]:
                task.cancel()
            await asyncio.gather(fbs, sky, *uavs.values(), *finished, return_exceptions=True)
        records = {m: _task_result(t) for m, t in uavs.items()}
        return {"fbs": fbs_out, "sky": _task_result(sky) if here != "uavs" else None, "uavs": records}

    def _result(self, outcome: dict[str, Any], wall_s: float) -> SwarmResult:
        f, sc = outcome["fbs"], self.scenario
        # Flying at the end: counted alive by the FBS and with an agent that ended by itself (a killed
        # agent left no record; one that never got its position fix has no state).
        alive = np.array(f["alive"], dtype=bool)
        if self.net.agents == "all":  # (UAVs on another machine leave no record here)
            alive &= np.array([bool((outcome["uavs"].get(m) or {}).get("state")) for m in range(self.m)])
        position = np.array(f["view"]["position"])
        gamma = np.array(f["view"]["gamma"])
        stale = []
        for m, record in outcome["uavs"].items():
            state = (record or {}).get("state")
            if state is None or not alive[m]:
                continue
            own_p, own_g = np.array(state["position"]), float(state["gamma"])
            if not (np.array_equal(own_p, position[m]) and own_g == gamma[m]):
                stale.append(m)
            position[m], gamma[m] = own_p, own_g  # the UAV's own state is the truth
        ids = np.flatnonzero(alive)
        message = f["message"]
        if not alive.any():  # a deployment needs a UAV: the last known swarm, said to be no longer flying
            ids = np.arange(self.m)
            message += "; no UAV is flying at the end: the deployment is every UAV's last known state"
        dep = Deployment.build(
            sc.targets[ids], position[ids], gamma[ids], np.array(f["fbs"]), sc.params, sc.weights[ids], sc.rcs[ids]
        )
        network = self._network(outcome, wall_s, np.flatnonzero(alive), stale)
        info = {"uav_ids": ids.tolist(), "lost_uavs": f["lost"]}
        result = SwarmResult.build(
            self.adapter.name,
            f["status"] if alive.any() else "infeasible",
            message,
            f["iterations"],
            dep,
            sc.params,
            history=History.from_dict(f["history"]),
            elapsed_s=wall_s,
            options=self.adapter.options.model_dump(),
            info=info,
            channel=self.channel,
        )
        result.network = network
        result.geo = sc.geo  # so that a swarm result exports like a solved one (uavjrc.formats.georef)
        result.target_names = None if sc.target_names is None else tuple(sc.target_names[k] for k in ids)
        result.trace = self._trace(f["fbs_log"], {m: (r or {}).get("log", []) for m, r in outcome["uavs"].items()})
        return result

    def _network(self, outcome: dict[str, Any], wall_s: float, ids: Any, stale: list[int]) -> dict[str, Any]:
        stats = [outcome["fbs"]["stats"], (outcome["sky"] or {}).get("stats", {})]
        stats += [(r or {}).get("stats", {}) for r in outcome["uavs"].values()]
        stats += outcome.get("extra_stats", [])
        total = {k: sum(s.get(k, 0) for s in stats) for k in ("sent", "lost", "received", "late")}
        rejected = {reason: sum(s.get("rejected", {}).get(reason, 0) for s in stats) for reason in REASONS}
        f = outcome["fbs"]
        n = self.net
        return {
            "transport": n.transport,
            "mode": "processes" if n.processes else "asyncio",
            **self.plan.describe(),
            "agents": self.m + 2,
            "messages_sent": total["sent"],
            "messages_lost": total["lost"],
            "messages_late": total["late"],
            "messages_received": total["received"],
            "messages_rejected": sum(rejected.values()),
            "rejected": {reason: k for reason, k in rejected.items() if k},
            "signed": self.key is not None,
            "rounds": f["rounds"],
            "kept_round": f["keep"] if f["keep"] >= 0 else None,
            "retry_phases": (outcome["sky"] or {}).get("retry_phases", 0),
            "round_timeouts": f["timeouts"],
            "wall_s": wall_s,
            "uavs_lost": f["lost_log"],
            "uavs_rejoined": f["rejoined"],
            "uavs_killed": self.killed,
            "uavs_restarted": self.restarted,
            "uavs_flying": ids.tolist(),
            "stale_at_end": stale,
            "faults": {
                "loss": n.loss,
                "delay_ms": n.delay_ms,
                "jitter_ms": self.faults.jitter_ms,
                "seed": n.seed,
                "kill": [list(k) for k in n.kill],
                "rejoin": [list(r) for r in n.rejoin],
            },
            "timing": {
                "round_timeout_s": self.timing.round_timeout_s,
                "resend_s": self.timing.resend_s,
                "dead_after": self.timing.dead_after,
            },
        }


def true_rounds(result: SwarmResult) -> list[Deployment]:
    """The swarm's true state at the end of every round, from the agents' own logs.

    Entry r holds every UAV's own position and gamma after round r (its start
    before it first acted) and the FBS's position after its update of round
    r; entry 0 is the start. Built for audits of what happened in flight,
    where the result itself only holds the end. A killed agent's log dies
    with it: for a UAV that was killed and rejoined, only the new agent's
    rounds are known (before them it reads as at its start).
    """
    t = result.trace
    start = np.array(t["start"])
    fbs_log = np.array(t["fbs"])
    m = len(start)
    position = np.repeat(start[None], len(fbs_log), axis=0)
    gamma = np.zeros((len(fbs_log), m))
    for uav, log in t["uav_logs"].items():
        for r, pos, g in log:
            if r < len(fbs_log):
                position[r:, int(uav)] = pos
                gamma[r:, int(uav)] = g
    targets, rcs, weights = np.asarray(t["targets"]), np.asarray(t["rcs"]), np.full(m, 1.0 / m)
    return [Deployment(targets, position[r], gamma[r], fbs_log[r], weights, rcs) for r in range(len(fbs_log))]


def _task_result(task: asyncio.Task) -> Any:
    if task.cancelled() or not task.done() or task.exception() is not None:
        return None
    return task.result()


__all__ = ["NetworkOptions", "SwarmResult", "parse_network", "run_swarm", "run_uav_agents", "true_rounds"]
