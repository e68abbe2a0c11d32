"""The UAV agent: it acts on each fresh FBS broadcast with its method's per-UAV step and reports its new state.

A UAV knows its id, target, RCS, its own position and gamma, the FBS
broadcasts it received, and what its collision-avoidance sensing tells it.
It acts only on a *fresh* broadcast (a round it has not acted in); a missed
broadcast means it holds that round. It asks the sensing service (see
:mod:`uavjrc.runtime.sensing`) only what its step needs: a clearance (DJRC)
or the UAVs within balls around the points its step asks about (DJRC+).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.numeric import Array
from ..solvers.djrc_plus_response import ProximitySensor, UnionSensor
from ..solvers.djrc_swarm import HOLD, MOVE, Broadcast, UavState
from .agents import Timing
from .link import Endpoint
from .messages import FBS, SKY, Message
from .methods import MethodAdapter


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
