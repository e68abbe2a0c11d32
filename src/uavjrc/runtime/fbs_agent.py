"""The FBS agent: it broadcasts, waits for the UAVs' reports, moves and judges the stopping rules.

The FBS knows only what the UAVs' reports told it (the last report of each
UAV). It broadcasts, waits for the reports up to a time-out (re-sending the
broadcast to the UAVs it has not heard from), updates its position and
checks the method's stopping rules on what it knows; it counts UAVs lost
and back, and for DJRC+ keeps the best feasible iterate.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.numeric import Array
from ..scenario.result import History
from ..solvers.djrc_swarm import SwarmState, UavState, totals
from .agents import Timing
from .link import Endpoint
from .messages import SKY, Message, uav_index, uav_name
from .methods import MethodAdapter, RoundOutcome

# --- FBS --------------------------------------------------------------------------------------


@dataclass
class _Known:
    """The FBS's knowledge: the last report of each UAV, and when it came."""

    position: Array
    gamma: Array
    target: Array
    rcs: Array
    weight: Array  # each target's objective weight, as its UAV reports it
    heard: NDArray[np.bool_]
    key: NDArray[np.int64]  # (M, 2): (boot, round) of the last report used
    last_heard: NDArray[np.int64]  # FBS round in which the last report arrived
    reach_h: Array  # highest FBS height broadcast since each UAV's last report [m]

    @classmethod
    def empty(cls, m: int) -> _Known:
        return cls(
            np.zeros((m, 3)),
            np.zeros(m),
            np.zeros((m, 2)),
            np.ones(m),
            np.full(m, 1.0 / m),
            np.zeros(m, dtype=bool),
            np.full((m, 2), -1, dtype=np.int64),
            np.full(m, -(10**9), dtype=np.int64),
            np.full(m, -np.inf),
        )

    def take(self, msg: Message, now_round: int) -> int | None:
        """Use a report if it is newer than what is known; the UAV's index."""
        uav = uav_index(msg.src)
        if uav is None:
            return None
        self.last_heard[uav] = now_round
        key = (msg["boot"], msg["round"])
        if key <= tuple(self.key[uav]):
            return uav
        self.key[uav] = key
        self.position[uav] = msg["position"]
        self.gamma[uav] = msg["gamma"]
        self.target[uav] = msg["target"]
        self.rcs[uav] = msg["rcs_m2"]
        self.weight[uav] = msg["weight"]
        self.heard[uav] = True
        self.reach_h[uav] = -np.inf
        return uav

    @staticmethod
    def copy_view(k: _Known) -> _Known:
        """A copy of the position and gamma knowledge (what :meth:`view` reads)."""
        return replace(k, position=k.position.copy(), gamma=k.gamma.copy())

    def view(self, alive: NDArray[np.bool_]) -> UavState:
        ids = np.flatnonzero(alive)
        return UavState(self.position[ids], self.gamma[ids], self.target[ids], self.rcs[ids], ids, self.weight[ids])


async def run_fbs(
    ep: Endpoint,
    n_uavs: int,
    adapter: MethodAdapter,
    max_iter: int,
    history_mode: str,
    timing: Timing,
    on_round: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """The FBS agent: round 0 collects every UAV's hello, then rounds until a stopping rule holds.

    The stopping rules are DJRC's (docs/reference.md §3.7), judged on what the FBS knows,
    with one addition for a lossy link: ``converged`` and ``infeasible`` are
    only concluded in a round in which every live UAV's report arrived (so
    the FBS's view is the swarm's true state). Returns the status, the FBS's
    view, its history, the UAVs it lost and those that came back.
    """
    await ep.open()
    fbs_agent = _Fbs(ep, n_uavs, adapter, timing, History.for_swarm(history_mode, n_uavs))
    try:
        out = await fbs_agent.run(max_iter, on_round or (lambda r: None))
        for _ in range(10):  # the radio may drop a stop; an agent that hears nothing ends itself anyway
            for m in range(n_uavs):
                ep.send(uav_name(m), "stop", keep=out["keep"])
        ep.send(SKY, "stop", keep=out["keep"])
        await asyncio.sleep(ep.longest_delay_s())  # let delayed stops leave before the socket closes
        out["stats"] = ep.stats.as_dict()
        return out
    finally:
        ep.close()


class _Fbs:
    def __init__(self, ep: Endpoint, m: int, adapter: MethodAdapter, timing: Timing, history: History):
        self.ep, self.m, self.adapter, self.timing, self.history = ep, m, adapter, timing, history
        self.known = _Known.empty(m)
        self.round = 0  # the round being run (its broadcast's number)
        self.done = 0  # rounds completed
        self.fbs = np.zeros(3)
        self.trial_m = float("inf")
        self.lost: dict[int, int] = {}
        self.rejoined: list[dict[str, int]] = []
        self.lost_log: list[dict[str, int]] = []
        self.fbs_log: list[list[float]] = []
        self.timeouts = 0
        self.latency_s = 0.0  # 10 % quantile of the time from broadcast to report last round [s]

    def alive(self) -> NDArray[np.bool_]:
        k = self.known
        return k.heard & (self.done - k.last_heard < self.timing.dead_after)

    async def run(self, max_iter: int, on_round: Callable[[int], None]) -> dict[str, Any]:
        started = time.monotonic()
        await self._collect(set(range(self.m)), self.timing.start_timeout_s, resend=False)
        k, alive = self.known, self.alive()
        if not alive.any():
            raise RuntimeError("no UAV reported within start_timeout_s")
        self.fbs = self.adapter.initial_fbs(k.view(alive))
        rules = self.adapter.rules(max_iter)
        fresh = True
        last = self._record()
        while True:
            verdict = rules.before_round(self.round, last, fresh, int(self.alive().sum()))
            if verdict is not None:
                break
            before = _Known.copy_view(k)
            fbs_before = self.fbs.copy()
            fresh, acted, stuck = await self._round(on_round)
            if not self.alive().any():
                verdict = "infeasible", f"every UAV lost: none reported for {self.timing.dead_after} rounds"
                break
            last = self._record()
            alive = self.alive()
            outcome = RoundOutcome(
                self.round,
                last,
                fresh,
                acted,
                stuck,
                before.view(alive),
                k.view(alive),
                float(np.linalg.norm(self.fbs - fbs_before)),
                int(alive.sum()),
            )
            verdict = rules.after_round(outcome, self._snapshot())
            if verdict is not None:
                break
        status, message = verdict
        if self.lost:
            names = ", ".join(f"{u} (round {r})" for u, r in sorted(self.lost.items()))
            message += f"; lost UAVs {names}: no report for {self.timing.dead_after} rounds, left out"
        alive = self.alive()
        kept = rules.kept() or self._snapshot()
        return {
            "status": status,
            "message": message,
            "iterations": kept["round"],
            "keep": kept["round"] if rules.kept() else -1,
            "rounds": self.round,
            "fbs": kept["fbs"],
            "alive": alive.tolist(),
            "view": {"position": kept["position"], "gamma": kept["gamma"]},
            "lost": sorted(self.lost),
            "lost_log": self.lost_log,
            "rejoined": self.rejoined,
            "fbs_log": self.fbs_log,
            "history": self.history.to_dict(),
            "timeouts": self.timeouts,
            "wall_s": time.monotonic() - started,
            "stats": self.ep.stats.as_dict(),
        }

    def _snapshot(self) -> dict[str, Any]:
        """The FBS's view now: round, its position [m], every UAV's last known position [m] and gamma."""
        k = self.known
        return {
            "round": self.round,
            "fbs": self.fbs.tolist(),
            "position": k.position.tolist(),
            "gamma": k.gamma.tolist(),
        }

    def _unsatisfied(self, last: Any) -> int:
        return int(self.alive().sum()) - last.n_satisfied

    def _record(self) -> Any:
        alive = self.alive()
        view = self.known.view(alive)
        last = totals(SwarmState(view, self.fbs, self.round), self.adapter.params, self.adapter.channel)
        k = self.known
        self.history.record(last.eta_total, last.rate_total_bps, last.n_satisfied, k.position, k.gamma, self.fbs)
        self.fbs_log.append(self.fbs.tolist())
        return last

    async def _round(self, on_round: Callable[[int], None]) -> tuple[bool, int, list[int]]:
        """Broadcast, collect reports, update liveness and the FBS position."""
        self.round += 1
        on_round(self.round)
        expected_mask = self.alive()
        if self.adapter.fbs_first:  # DJRC+: the FBS moves first, from what it knows, then broadcasts
            self._move_fbs(expected_mask)
        broadcast = self.adapter.broadcast(self.known.view(expected_mask), self.fbs)
        self.known.reach_h = np.maximum(self.known.reach_h, broadcast.fbs[2])
        self.bc = broadcast
        for m in range(self.m):
            self._send_broadcast(m)
        expected = {int(i) for i in np.flatnonzero(expected_mask)}
        reports = await self._collect(expected, self.timing.round_timeout_s, resend=True)
        fresh = expected <= set(reports)
        self.done = self.round
        acted = sum(1 for msg in reports.values() if msg["acted"])
        stuck = sorted(u for u, msg in reports.items() if msg["stuck"])
        self._liveness(expected_mask)
        alive = self.alive()
        if alive.any() and not self.adapter.fbs_first:
            self._move_fbs(alive)
        return fresh, acted, stuck

    def _move_fbs(self, alive: NDArray[np.bool_]) -> None:
        """The adapter's FBS update over the live UAVs, kept above every UAV that may have climbed."""
        iteration = self.round - 1 if self.adapter.fbs_first else self.round
        fbs, self.trial_m = self.adapter.update_fbs(self.fbs, self.known.view(alive), self.trial_m, iteration)
        # A UAV whose report is missing may have climbed to (a broadcast FBS height - d_h):
        # never sink below that (with every report in, this bound is the usual one of P2).
        k, p = self.known, self.adapter.params
        floor = min(
            float(np.max(np.maximum(k.position[k.heard, 2], k.reach_h[k.heard] - p.d_h_m))) + p.d_h_m, p.h_max_m
        )
        if fbs[2] < floor:
            fbs = np.array([fbs[0], fbs[1], floor])
        self.fbs = fbs

    def _send_broadcast(self, m: int) -> None:
        self.ep.send(
            uav_name(m), "broadcast", round=self.round, fbs=self.bc.fbs, total_received_w=self.bc.total_received_w
        )

    async def _collect(self, expected: set[int], timeout: float, resend: bool) -> dict[int, Message]:
        """Reports of this round from ``expected`` until all came or ``timeout``; late ones are used too."""
        got: dict[int, Message] = {}
        started = time.monotonic()
        deadline = started + timeout
        # Re-send only after twice the time the fast reports took last round: a large swarm in one
        # event loop answers slowly, and re-sending before it could answer only adds work. Each
        # report is timed from the last send to its UAV, and the 10 % quantile is used, because a
        # mover's report also waits for the slowest UAV's intent, which loss delays.
        cap = max(self.timing.resend_s, self.timing.round_timeout_s / 10)
        interval = min(max(self.timing.resend_s, 2 * self.latency_s), cap)
        next_resend = started + interval
        arrivals: list[float] = []
        sent_at = np.full(self.m, started)
        while not expected <= set(got):
            now = time.monotonic()
            if now >= deadline:
                self.timeouts += 1
                break
            if resend and now >= next_resend:
                for m in expected - set(got):
                    self._send_broadcast(m)
                    sent_at[m] = now
                next_resend = now + interval
            msg = await self.ep.receive(min(deadline, next_resend if resend else deadline) - now)
            if msg is None or msg.type != "report":
                continue
            if msg["round"] > self.round:  # authentic but from a round not yet broadcast: refuse it
                self.ep.reject("round")
                continue
            next_resend = max(next_resend, time.monotonic() + self.timing.resend_s)  # still coming in: be patient
            if msg["round"] < self.round and msg["round"] > 0:
                self.ep.stats.late += 1
            uav = self.known.take(msg, self.round)
            if uav is None:
                continue
            if uav in self.lost:
                self.rejoined.append({"uav": uav, "round": self.round})
                del self.lost[uav]
            if msg["round"] == self.round and uav not in got:
                got[uav] = msg
                arrivals.append(time.monotonic() - sent_at[uav])
        if arrivals:
            self.latency_s = float(np.quantile(arrivals, 0.1))
        return got

    def _liveness(self, was_alive: NDArray[np.bool_]) -> None:
        gone = was_alive & ~self.alive()
        for uav in np.flatnonzero(gone):
            self.lost[int(uav)] = self.round
            self.lost_log.append({"uav": int(uav), "round": self.round})
