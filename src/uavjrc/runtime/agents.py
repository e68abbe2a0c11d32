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

from ..core import model
from ..core.numeric import Array
from ..core.params import Params
from ..scenario.result import History
from ..solvers.djrc import HOLD, MOVE, Broadcast, KdTreeSensor, SwarmState, UavState, totals, undo_close_moves
from ..solvers.djrc_plus_response import ProximitySensor, UnionSensor
from .messages import Message
from .methods import MethodAdapter, RoundOutcome
from .transport import FBS, SKY, Endpoint, uav_index, uav_name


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
                if msg.type == reply and all(msg.fields.get(k) == fields.get(k) for k in ("round", "phase")):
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
    weight: float,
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
        own = UavState(
            start[None, :].copy(),
            np.zeros(1),
            target[None, :].copy(),
            np.array([rcs]),
            np.array([uav]),
            np.array([weight]),
        )
        first = own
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
                own = _back_to(own, first, log, msg["keep"])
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
                act = _act_staged if adapter.retry_rounds > 0 else _act
                own, acted, stuck = await act(inbox, own, msg, adapter, timing)
                last_round = r
                report = {"round": r, "boot": boot, "acted": acted, "stuck": stuck}
                _report(ep, own, report)
                log.append((r, own.position[0].tolist(), float(own.gamma[0])))
        state = {"position": own.position[0].tolist(), "gamma": float(own.gamma[0]), "round": last_round}
        return {"uav": uav, "boot": boot, "state": state, "log": log, "stats": ep.stats.as_dict()}
    finally:
        ep.close()


def _back_to(own: UavState, first: UavState, log: list[tuple[int, list[float], float]], keep: int) -> UavState:
    """The UAV's own state after round ``keep`` (its start before its first logged round); ``own`` if keep < 0."""
    if keep < 0:
        return own
    before = [entry for entry in log if entry[0] <= keep]
    if not before:
        return first
    _, position, gamma = before[-1]
    return replace(own, position=np.array([position]), gamma=np.array([gamma]))


def _report(ep: Endpoint, own: UavState, fields: dict[str, Any]) -> None:
    ep.send(
        FBS,
        "report",
        position=own.position[0],
        gamma=own.gamma[0],
        target=own.target[0],
        rcs_m2=own.rcs[0],
        weight=own.weights()[0],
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


class _Recorder:
    """Wraps a local sensor and records every ball (centre [m], radius [m]) a decision asks about."""

    def __init__(self, sensor: ProximitySensor | UnionSensor):
        self.sensor = sensor
        self.balls: list[tuple[Array, float]] = []

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array:
        return self.nearest(points, owners, radius)[0]

    def nearest(self, points: Array, owners: NDArray[np.intp], radius: float) -> tuple[Array, Array]:
        self.balls += [(p.copy(), float(radius)) for p in points]
        return self.sensor.nearest(points, owners, radius)


class _LocalSky:
    """What a UAV has sensed of its neighbours in one phase: the balls it asked about and the UAVs in them."""

    def __init__(self, phase: int):
        self.phase = phase
        self.balls: list[tuple[Array, float]] = []
        self.base: dict[int, list[float]] = {}
        self.movers: dict[int, list[float]] = {}

    def covers(self, centre: Array, radius: float) -> bool:
        return any(float(np.linalg.norm(centre - c)) + radius <= r for c, r in self.balls)

    def add(self, centre: Array, radius: float, reply: Message) -> None:
        self.balls.append((centre, radius))
        self.base.update({int(row[0]): row[1:] for row in reply["base"]})
        self.movers.update({int(row[0]): row[1:] for row in reply["movers"]})

    def sensor(self) -> ProximitySensor | UnionSensor:
        def group(points: dict[int, list[float]]) -> ProximitySensor:
            ids = np.array(sorted(points), dtype=np.intp)
            where = np.array([points[i] for i in ids], dtype=float).reshape(len(ids), 3)
            return ProximitySensor(where, ids)

        base = group(self.base)
        return base if self.phase == 0 else UnionSensor(base, group(self.movers))


#: A UAV asks for neighbours this many times the radius a decision needs, so later queries nearby are covered.
SENSE_REACH = 2.0
#: Most sensing exchanges of one phase (each covers every ball the last run of the decision asked about).
SENSE_EXCHANGES = 16


async def _sensed(inbox: _Inbox, own: UavState, r: int, phase: int, run: Callable[[Any], Any], timing: Timing) -> Any:
    """Run the decision ``run(sensor)`` until every neighbour query it makes is answered from sensed UAVs.

    The decision first runs on what the UAV has sensed (nothing); every ball it
    asks about that is not inside a sensed one is sensed (``sense`` ->
    ``nearby``: the UAVs within ``SENSE_REACH`` times its radius), and the
    decision runs again. When every query falls inside sensed balls, its
    readings equal those of the whole swarm's k-d tree, so the decision is
    the one the array program takes. Without an answer, or if the questions
    are still not covered after ``SENSE_EXCHANGES`` exchanges, it returns
    None and the UAV holds (the safe side of C3).
    """
    local = _LocalSky(phase)
    for _ in range(SENSE_EXCHANGES):
        recorder = _Recorder(local.sensor())
        out = run(recorder)
        missing = [(c, rad) for c, rad in recorder.balls if not local.covers(c, rad)]
        if not missing:
            return out
        for centre, radius in missing:
            if local.covers(centre, radius):
                continue
            reach = SENSE_REACH * radius
            reply = await inbox.ask(SKY, "sense", "nearby", timing, round=r, phase=phase, centre=centre, radius=reach)
            if reply is None:
                return None
            local.add(centre, reach, reply)
    return None


async def _act_staged(
    inbox: _Inbox, own: UavState, msg: Message, adapter: MethodAdapter, timing: Timing
) -> tuple[UavState, bool, bool]:
    """DJRC+'s round at one UAV: best response, then up to ``retry_rounds`` retries of an undone move.

    Phase 0: sense, best-respond (:meth:`respond`), tell the sensing service
    the move (``intent``). If it must yield, phase k = 1, 2, ...: sense the
    swarm where the round began plus the movers that keep their move,
    retry (:meth:`retry`), tell it (``reintent``, a move even when it stays).
    Undone after the last phase (or without an answer): it stays and takes
    the least gamma there (:meth:`hold`).
    """
    r = msg["round"]
    broadcast = Broadcast(np.array(msg["fbs"]), float(msg["total_received_w"]))
    ad: Any = adapter
    reply = await _sensed(inbox, own, r, 0, lambda s: ad.respond(own, broadcast, s), timing)
    if reply is None:  # no sensing: hold (the safe side of C3) and say so
        inbox.ep.send(SKY, "intent", round=r, move=False, destination=own.position[0])
        return own, False, False
    position, gamma, short = reply.position, reply.gamma, reply.short
    undone = False
    if reply.moved[0]:
        verdict = await inbox.ask(SKY, "intent", "verdict", timing, round=r, move=True, destination=position[0])
        undone = verdict is None or verdict["yield"] or verdict["late"]
        late = verdict is None or verdict["late"]
        phase = 0
        while undone and not late and phase < adapter.retry_rounds:
            phase += 1
            k = phase
            retry = await _sensed(inbox, own, r, k, lambda s: ad.retry(own, reply, broadcast, s), timing)
            if retry is None:  # no sensing: stay (the phase settles without it after the barrier)
                break
            position, gamma, short = retry
            verdict = await inbox.ask(SKY, "reintent", "reverdict", timing, round=r, phase=k, destination=position[0])
            undone = verdict is None or verdict["yield"] or verdict["late"]
            late = verdict is None or verdict["late"]
    else:
        inbox.ep.send(SKY, "intent", round=r, move=False, destination=own.position[0])
    if undone:
        position = own.position
        gamma, short = ad.hold(own, reply, broadcast)
    new = replace(own, position=position.copy(), gamma=gamma.copy())
    acted = bool(np.any(position != own.position)) or bool(np.any(gamma != own.gamma))
    return new, acted, bool(short[0])


# --- sensing service -----------------------------------------------------------------------


async def run_sky(
    ep: Endpoint, positions: Array, params: Params, timing: Timing, retry_rounds: int = 0
) -> dict[str, Any]:
    """The sensing service: the UAVs' true positions, clearance queries and the C3 repair of moves.

    A round's moves are settled once every UAV it expects has said what it
    does (or ``barrier_s`` after the round's first message): for each pair of
    destinations closer than d_g the mover with the larger id yields, as in
    :func:`~uavjrc.solvers.djrc.undo_close_moves`. An intent that comes after
    its round was settled is answered ``late`` (the UAV holds). A UAV that
    said nothing for ``dead_after`` rounds is no longer waited for.

    With ``retry_rounds`` > 0 (DJRC+) a round has up to that many retry
    phases after the first settlement: the UAVs that had to yield sense the
    swarm where the round began plus the movers that keep their move
    (``sense`` -> ``nearby``), say where they retry (``reintent``), and the
    retries are settled among themselves by the same rule (``reverdict``);
    the moves are committed when the last phase is settled.
    """
    await ep.open()
    sky = _Sky(ep, positions.copy(), params.d_g_m, timing, retry_rounds)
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
        return {"positions": sky.positions.tolist(), "retry_phases": sky.retry_phases, "stats": ep.stats.as_dict()}
    finally:
        ep.close()


class _Sky:
    def __init__(self, ep: Endpoint, positions: Array, d_g: float, timing: Timing, retry_rounds: int = 0):
        self.ep, self.positions, self.d_g, self.timing = ep, positions, d_g, timing
        self.retry_rounds = retry_rounds
        self.phase = 0  # the open round's phase: 0 the first moves, k >= 1 the k-th retry
        self.work = positions.copy()  # the open round's positions so far (committed when it closes)
        self.movers0 = np.zeros(len(positions), dtype=bool)  # who moved in phase 0
        self.undo = np.zeros(len(positions), dtype=bool)  # who was undone in the last settled phase
        self.retrying = np.zeros(len(positions), dtype=bool)  # who is expected in the open retry phase
        self.retries: dict[int, Array] = {}
        self.reverdicts: dict[tuple[int, int], bool] = {}
        self.retry_phases = 0  # retry phases opened over the run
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
        if uav is None:
            return
        if msg.type == "locate":
            self.ep.send(msg.src, "position", position=self.positions[uav])
            return
        r = msg.fields.get("round")
        if r is None:
            return
        if r > self.round + self.timing.dead_after + 2:
            # A round can run ahead of the sensing service's only while every UAV misses its broadcast,
            # and the FBS gives up on UAVs after dead_after silent rounds: beyond that, refuse it.
            self.ep.reject("round")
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
            self.phase, self.work = 0, self.positions.copy()
            self.movers0[:], self.undo[:], self.retrying[:] = False, False, False
            self.retries, self.reverdicts = {}, {}
        self.heard[uav] = max(self.heard[uav], r)
        if msg.type == "sense":
            self._sense(uav, msg)
        elif msg.type == "reintent":
            self._reintent(uav, msg)
        elif msg.type == "query":
            distance = self.sensor.clearance(np.array([msg["point"]]), np.array([uav]), msg["radius"])[0]
            self.ep.send(msg.src, "clearance", round=r, distance=float(distance))
        elif msg.type == "intent":
            self._intent(uav, msg)

    def _intent(self, uav: int, msg: Message) -> None:
        r, move = msg["round"], msg["move"]
        if r < self.round or not self.open or self.phase > 0:
            if move:  # a retry gets the verdict it missed; anything else is too late for its round
                known = r == self.round and uav in self.verdicts
                self.ep.send(msg.src, "verdict", round=r, **{"yield": self.verdicts.get(uav, True), "late": not known})
            return
        self.intents[uav] = np.array(msg["destination"]) if move else None
        self.said[uav] = True
        expected = self.heard >= self.round - self.timing.dead_after
        if self.said[expected].all():
            self.settle()

    def _sense(self, uav: int, msg: Message) -> None:
        """Every UAV within the ball: where the round began, and the movers that keep their move so far."""
        r, phase = msg["round"], msg["phase"]
        centre, radius = np.array(msg["centre"]), msg["radius"]
        movers = self.movers0 & ~self.undo if (r == self.round and phase > 0) else np.zeros_like(self.movers0)

        def inside(points: Array, mask: NDArray[np.bool_]) -> list[list[float]]:
            near = mask & (model.row_norm(points - centre) <= radius * (1 + 1e-9) + 1e-9)
            return [[int(i), *points[i].tolist()] for i in np.flatnonzero(near)]

        every = np.ones(len(self.positions), dtype=bool)
        self.ep.send(
            msg.src,
            "nearby",
            round=r,
            phase=phase,
            base=inside(self.positions, every),
            movers=inside(self.work, movers),
        )

    def _reintent(self, uav: int, msg: Message) -> None:
        r, phase = msg["round"], msg["phase"]
        if r != self.round or not self.open or phase != self.phase or not self.retrying[uav]:
            known = r == self.round and (phase, uav) in self.reverdicts  # a retry re-sent: the verdict it missed
            verdict = {"yield": self.reverdicts.get((phase, uav), True), "late": not known}
            self.ep.send(msg.src, "reverdict", round=r, phase=phase, **verdict)
            return
        self.retries[uav] = np.array(msg["destination"])
        if self.retrying[list(self.retries)].sum() == self.retrying.sum():
            self.settle()

    def settle(self) -> None:
        """Settle the open round's phase; close the round when no retry phase follows."""
        if self.phase == 0:
            self._settle_first()
        else:
            self._settle_retry()

    def _next_phase(self, undone: NDArray[np.bool_]) -> None:
        """Open the next retry phase for the UAVs ``undone``, or commit the round's moves and close it."""
        self.undo = undone
        if undone.any() and self.phase < self.retry_rounds:
            self.phase += 1
            self.retry_phases += 1
            self.retrying = undone.copy()
            self.retries = {}
            self.opened_at = time.monotonic()
            return
        self.positions = self.work.copy()
        self.sensor = KdTreeSensor(self.positions)
        self.open = False
        waiting, self.deferred = self.deferred, deque()
        for msg in waiting:
            self.handle(msg)

    def _settle_retry(self) -> None:
        """DJRC+'s retry settlement: the retries are movers among themselves; undone ones go back."""
        rows = np.flatnonzero(self.retrying)
        new = self.work.copy()
        for uav, destination in self.retries.items():
            new[uav] = destination
        undo = np.zeros(len(self.positions), dtype=bool)
        undo[rows] = undo_close_moves(new, self.retrying, self.d_g)[rows]
        silent = self.retrying.copy()
        silent[list(self.retries)] = False
        undo |= silent  # a retry that never came stays where the round began
        self.work[rows] = np.where(undo[rows, None], self.positions[rows], new[rows])
        for uav in self.retries:
            self.reverdicts[(self.phase, uav)] = bool(undo[uav])
            self.ep.send(
                uav_name(uav),
                "reverdict",
                round=self.round,
                phase=self.phase,
                **{"yield": bool(undo[uav]), "late": False},
            )
        self._next_phase(undo & ~silent)

    def _settle_first(self) -> None:
        """Close the first phase: apply DJRC's undo rule to its moves and tell each mover."""
        movers = np.zeros(len(self.positions), dtype=bool)
        new = self.positions.copy()
        for uav, destination in self.intents.items():
            if destination is not None:
                movers[uav] = True
                new[uav] = destination
        undo = undo_close_moves(new, movers, self.d_g)
        accepted = movers & ~undo
        self.work[accepted] = new[accepted]
        self.movers0 = movers
        for uav in np.flatnonzero(movers):
            self.verdicts[int(uav)] = bool(undo[uav])
            self.ep.send(uav_name(int(uav)), "verdict", round=self.round, **{"yield": bool(undo[uav]), "late": False})
        self._next_phase(undo)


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
