"""The three kinds of agent: FBS, UAV and the sensing service. Each holds only its own state.

* A **UAV** knows its id, target, RCS, its own position and gamma, the FBS
  broadcasts it received, and what its collision-avoidance sensing tells it.
  It acts only on a *fresh* broadcast (a round it has not acted in); a missed
  broadcast means it holds that round.
* The **FBS** knows only what the UAVs' reports told it (the last report of
  each UAV). It broadcasts, waits for the reports up to a timeout
  (re-sending the broadcast to the UAVs it has not heard from), updates its
  position and checks the stopping rules on what it knows.
* The **sensing service** stands for the UAVs' collision-avoidance sensing
  (think of Remote-ID/ADS-B-like position and intent beacons heard within
  d_g): it answers a UAV's clearance query around a point, and, once every
  UAV has said what it will do in a round, tells each mover whether it must
  yield (DJRC's rule for simultaneous moves, :func:`undo_close_moves`).

Every agent is a coroutine over an :class:`~uavjrc.runtime.transport.Endpoint`;
the launcher runs them as asyncio tasks or one OS process each.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..params import Params
from ..result import History
from ..solvers.djrc import HOLD, MOVE, Broadcast, KdTreeSensor, SwarmState, UavState, totals, undo_close_moves
from .messages import Message
from .methods import MethodAdapter
from .transport import FBS, SKY, Endpoint, uav_index, uav_name

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Timing:
    """Time-outs of the protocol [s] and the dead-UAV rule.

    Attributes
    ----------
    round_timeout_s : float
        Longest an FBS round waits for the reports.
    resend_s : float
        Interval of re-sending an unanswered broadcast, hello, query or intent.
    barrier_s : float
        Longest the sensing service waits, after a round's first message, for
        every UAV to say what it will do.
    start_timeout_s : float
        Longest the FBS waits for the first report (hello) of every UAV.
    idle_timeout_s : float
        A UAV or the sensing service that hears nothing this long ends itself.
    dead_after : int
        The FBS counts a UAV as lost after this many rounds without a report.
    """

    round_timeout_s: float = 1.0
    resend_s: float = 0.05
    barrier_s: float = 0.15
    start_timeout_s: float = 20.0
    idle_timeout_s: float = 5.0
    dead_after: int = 3


class _Inbox:
    """An endpoint's messages with a few set aside (a broadcast that came while waiting for a reply)."""

    def __init__(self, ep: Endpoint):
        self.ep = ep
        self.aside: deque[Message] = deque()

    async def next(self, timeout: float) -> Message | None:
        if self.aside:
            return self.aside.popleft()
        return await self.ep.receive(timeout)

    async def ask(self, dest: str, kind: str, reply: str, timing: Timing, **fields: Any) -> Message | None:
        """Send and re-send until the reply of type ``reply`` for the same round comes (None on time-out).

        The sensing service is reliable but may be busy with a whole swarm: its
        questions are re-sent at a quarter of the round time-out only.
        """
        deadline = time.monotonic() + timing.round_timeout_s
        resend = timing.resend_s if dest == FBS else max(timing.resend_s, timing.round_timeout_s / 4)
        while time.monotonic() < deadline:
            self.ep.send(dest, kind, **fields)
            until = min(deadline, time.monotonic() + resend)
            while (left := until - time.monotonic()) > 0:
                msg = await self.ep.receive(left)
                if msg is None:
                    break
                if msg.type == reply and msg.fields.get("round", None) == fields.get("round"):
                    return msg
                if msg.type in ("broadcast", "stop"):
                    self.aside.append(msg)
        return None


class _Probe:
    """A sensor that records the one clearance query a decision makes (and assumes a clear sky)."""

    def __init__(self) -> None:
        self.point: Array | None = None
        self.radius = 0.0

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        if len(points):
            self.point, self.radius = points[0].copy(), radius
        return np.full(len(points), np.inf)


class _Reading:
    """A sensor that returns what the sensing service measured."""

    def __init__(self, distance: float):
        self.distance = distance

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        return np.full(len(points), self.distance)


# --- UAV -----------------------------------------------------------------------------


async def run_uav(
    ep: Endpoint,
    uav: int,
    target: Array,
    rcs: float,
    start: Array | None,
    adapter: MethodAdapter,
    timing: Timing,
    boot: int = 0,
) -> dict[str, Any]:
    """One UAV agent until the FBS says stop (or it hears nothing for ``idle_timeout_s``).

    ``start`` is the start position [m]; ``None`` for a UAV that rejoins: it
    then asks its own position fix (the sensing service) and restarts with
    gamma = 0. Returns its own final state and its log of (round, position,
    gamma) after every round it acted in.
    """
    await ep.open()
    inbox = _Inbox(ep)
    try:
        if start is None:
            fix = await inbox.ask(SKY, "locate", "position", replace(timing, round_timeout_s=timing.start_timeout_s))
            if fix is None:
                return {"uav": uav, "boot": boot, "state": None, "log": [], "stats": ep.stats.as_dict()}
            start = np.array(fix["position"])
        own = UavState(start[None, :].copy(), np.zeros(1), target[None, :].copy(), np.array([rcs]), np.array([uav]))
        log: list[tuple[int, list[float], float]] = []
        report = {"round": 0, "boot": boot, "acted": False, "stuck": False}
        _report(ep, own, report)
        last_round, started = 0, False
        while True:
            hello_every = max(timing.resend_s, timing.round_timeout_s / 4)
            msg = await inbox.next(hello_every if not started else timing.idle_timeout_s)
            if msg is None:
                if started:
                    break
                _report(ep, own, report)  # hello again until the first broadcast comes
                continue
            if msg.type == "stop":
                break
            if msg.type != "broadcast":
                continue  # a stray reply of a round already over
            started = True
            r = msg["round"]
            if r < last_round:
                ep.stats.late += 1
            elif r == last_round:
                _report(ep, own, report)  # the FBS re-sent: our report was lost
            else:
                own, acted, stuck = await _act(inbox, own, msg, adapter, timing)
                last_round = r
                report = {"round": r, "boot": boot, "acted": acted, "stuck": stuck}
                _report(ep, own, report)
                log.append((r, own.position[0].tolist(), float(own.gamma[0])))
        state = {"position": own.position[0].tolist(), "gamma": float(own.gamma[0]), "round": last_round}
        return {"uav": uav, "boot": boot, "state": state, "log": log, "stats": ep.stats.as_dict()}
    finally:
        ep.close()


def _report(ep: Endpoint, own: UavState, fields: dict[str, Any]) -> None:
    ep.send(
        FBS,
        "report",
        position=own.position[0],
        gamma=own.gamma[0],
        target=own.target[0],
        rcs_m2=own.rcs[0],
        **fields,
    )


async def _act(
    inbox: _Inbox, own: UavState, msg: Message, adapter: MethodAdapter, timing: Timing
) -> tuple[UavState, bool, bool]:
    """Decide on broadcast ``msg``, sense, settle a move with the sensing service; the new own state."""
    r = msg["round"]
    broadcast = Broadcast(np.array(msg["fbs"]), float(msg["total_received_w"]))
    probe = _Probe()
    decision = adapter.decide(own, broadcast, probe)
    if probe.point is not None:
        reply = await inbox.ask(SKY, "query", "clearance", timing, round=r, point=probe.point, radius=probe.radius)
        # no reading: treat the destination as blocked (the safe side of C3)
        decision = adapter.decide(own, broadcast, _Reading(reply["distance"] if reply else 0.0))
    action = int(decision.action[0])
    moved = False
    if action == MOVE:
        verdict = await inbox.ask(
            SKY, "intent", "verdict", timing, round=r, move=True, destination=decision.position[0]
        )
        moved = verdict is not None and not verdict["yield"] and not verdict["late"]
    else:
        inbox.ep.send(SKY, "intent", round=r, move=False, destination=own.position[0])
    position = decision.position if moved else own.position
    new = replace(own, position=position.copy(), gamma=decision.gamma.copy())
    acted = action != HOLD and (action != MOVE or moved)
    return new, acted, bool(decision.stuck[0])


# --- sensing service -----------------------------------------------------------------------


async def run_sky(ep: Endpoint, positions: Array, params: Params, timing: Timing) -> dict[str, Any]:
    """The sensing service: the UAVs' true positions, clearance queries and the C3 repair of moves.

    A round's moves are settled once every UAV it expects has said what it
    does (or ``barrier_s`` after the round's first message): for each pair of
    destinations closer than d_g the mover with the larger id yields, as in
    :func:`~uavjrc.solvers.djrc.undo_close_moves`. An intent that comes after
    its round was settled is answered ``late`` (the UAV holds). A UAV that
    said nothing for ``dead_after`` rounds is no longer waited for.
    """
    await ep.open()
    sky = _Sky(ep, positions.copy(), params.d_g_m, timing)
    try:
        while True:
            wait = sky.barrier_left() if sky.open else timing.idle_timeout_s
            msg = await ep.receive(wait)
            if msg is None:
                if not sky.open:
                    break
                sky.settle()
                continue
            if msg.type == "stop":
                break
            sky.handle(msg)
        return {"positions": sky.positions.tolist(), "stats": ep.stats.as_dict()}
    finally:
        ep.close()


class _Sky:
    def __init__(self, ep: Endpoint, positions: Array, d_g: float, timing: Timing):
        self.ep, self.positions, self.d_g, self.timing = ep, positions, d_g, timing
        m = len(positions)
        self.heard = np.zeros(m, dtype=int)  # last round each UAV said something in
        self.round, self.open, self.opened_at = 0, False, 0.0
        self.intents: dict[int, Array | None] = {}
        self.said = np.zeros(m, dtype=bool)  # who said what it does in the open round
        self.verdicts: dict[int, bool] = {}
        self.sensor = KdTreeSensor(positions)
        self.deferred: deque[Message] = deque()

    def barrier_left(self) -> float:
        return self.opened_at + self.timing.barrier_s - time.monotonic()

    def handle(self, msg: Message) -> None:
        uav = uav_index(msg.src)
        if uav is None or not 0 <= uav < len(self.positions):
            return
        if msg.type == "locate":
            self.ep.send(msg.src, "position", position=self.positions[uav])
            return
        r = msg.fields.get("round")
        if r is None:
            return
        if r > self.round and self.open:
            # Datagrams from different senders may overtake each other; a later round waits
            # until this one is settled, so every move of a round is checked against the same sky.
            self.deferred.append(msg)
            return
        if r > self.round:
            self.round, self.open, self.opened_at = r, True, time.monotonic()
            self.intents, self.verdicts = {}, {}
            self.said[:] = False
        self.heard[uav] = max(self.heard[uav], r)
        if msg.type == "query":
            distance = self.sensor.clearance(np.array([msg["point"]]), np.array([uav]), msg["radius"])[0]
            self.ep.send(msg.src, "clearance", round=r, distance=float(distance))
        elif msg.type == "intent":
            self._intent(uav, msg)

    def _intent(self, uav: int, msg: Message) -> None:
        r, move = msg["round"], msg["move"]
        if r < self.round or not self.open:
            if move:  # a retry gets the verdict it missed; anything else is too late for its round
                known = r == self.round and uav in self.verdicts
                self.ep.send(msg.src, "verdict", round=r, **{"yield": self.verdicts.get(uav, True), "late": not known})
            return
        self.intents[uav] = np.array(msg["destination"]) if move else None
        self.said[uav] = True
        expected = self.heard >= self.round - self.timing.dead_after
        if self.said[expected].all():
            self.settle()

    def settle(self) -> None:
        """Close the open round: apply DJRC's undo rule to its moves and tell each mover."""
        movers = np.zeros(len(self.positions), dtype=bool)
        new = self.positions.copy()
        for uav, destination in self.intents.items():
            if destination is not None:
                movers[uav] = True
                new[uav] = destination
        undo = undo_close_moves(new, movers, self.d_g)
        accepted = movers & ~undo
        self.positions[accepted] = new[accepted]
        self.sensor = KdTreeSensor(self.positions)
        for uav in np.flatnonzero(movers):
            self.verdicts[int(uav)] = bool(undo[uav])
            self.ep.send(uav_name(int(uav)), "verdict", round=self.round, **{"yield": bool(undo[uav]), "late": False})
        self.open = False
        waiting, self.deferred = self.deferred, deque()
        for msg in waiting:
            self.handle(msg)


# --- FBS --------------------------------------------------------------------------------------


@dataclass
class _Known:
    """The FBS's knowledge: the last report of each UAV, and when it came."""

    position: Array
    gamma: Array
    target: Array
    rcs: Array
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
            np.zeros(m, dtype=bool),
            np.full((m, 2), -1, dtype=np.int64),
            np.full(m, -(10**9), dtype=np.int64),
            np.full(m, -np.inf),
        )

    def take(self, msg: Message, now_round: int) -> int | None:
        """Use a report if it is newer than what is known; the UAV's index."""
        uav = uav_index(msg.src)
        if uav is None or not 0 <= uav < len(self.gamma):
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
        self.heard[uav] = True
        self.reach_h[uav] = -np.inf
        return uav

    def view(self, alive: NDArray[np.bool_]) -> UavState:
        ids = np.flatnonzero(alive)
        return UavState(self.position[ids], self.gamma[ids], self.target[ids], self.rcs[ids], ids)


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

    The stopping rules are DJRC's (SPEC 3.7), judged on what the FBS knows,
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
                ep.send(uav_name(m), "stop")
        ep.send(SKY, "stop")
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
        self.fbs = self.adapter.initial_fbs(k.target[alive], k.position[alive, 2])
        fresh, acted = True, 0
        last = self._record()
        while True:
            if last.feasible and fresh:
                status, message = "converged", f"all constraints hold after {self.round} rounds"
                break
            if self.round >= max_iter:
                status = "max_iter"
                message = f"T_m = {max_iter} rounds reached with {self._unsatisfied(last)} live UAVs below R_min"
                break
            fresh, acted, stuck = await self._round(on_round)
            if not self.alive().any():
                status, message = "infeasible", f"every UAV lost: none reported for {self.timing.dead_after} rounds"
                break
            last = self._record()
            if fresh and acted == 0 and not last.feasible:
                status = "infeasible"
                message = f"no UAV can act: {self._unsatisfied(last)} live UAVs below R_min, {len(stuck)} stuck"
                if stuck:
                    message += f" (UAVs {', '.join(str(s) for s in stuck[:10])})"
                break
        if self.lost:
            names = ", ".join(f"{u} (round {r})" for u, r in sorted(self.lost.items()))
            message += f"; lost UAVs {names}: no report for {self.timing.dead_after} rounds, left out"
        alive = self.alive()
        return {
            "status": status,
            "message": message,
            "iterations": self.round,
            "fbs": self.fbs.tolist(),
            "alive": alive.tolist(),
            "view": {"position": k.position.tolist(), "gamma": k.gamma.tolist()},
            "lost": sorted(self.lost),
            "lost_log": self.lost_log,
            "rejoined": self.rejoined,
            "fbs_log": self.fbs_log,
            "history": self.history.to_dict(),
            "timeouts": self.timeouts,
            "wall_s": time.monotonic() - started,
            "stats": self.ep.stats.as_dict(),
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
        if not alive.any():
            return fresh, acted, stuck
        fbs, self.trial_m = self.adapter.update_fbs(self.fbs, self.known.view(alive), self.trial_m)
        # A UAV whose report is missing may have climbed to (a broadcast FBS height - d_h):
        # never sink below that (with every report in, this bound is the usual one of P2).
        k, p = self.known, self.adapter.params
        floor = min(
            float(np.max(np.maximum(k.position[k.heard, 2], k.reach_h[k.heard] - p.d_h_m))) + p.d_h_m, p.h_max_m
        )
        if fbs[2] < floor:
            fbs = np.array([fbs[0], fbs[1], floor])
        self.fbs = fbs
        return fresh, acted, stuck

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
