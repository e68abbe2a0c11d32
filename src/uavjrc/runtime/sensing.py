"""The sensing service: the UAVs' collision-avoidance sensing as one agent.

Think of Remote-ID/ADS-B-like position and intent beacons heard within d_g:
it answers a UAV's clearance query around a point (or the UAVs within a
ball, for DJRC+), and, once every UAV has said what it will do in a round,
tells each mover whether it must yield (DJRC's rule for simultaneous moves,
:func:`~uavjrc.solvers.djrc.undo_close_moves`), in DJRC+'s retry phases too.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import model
from ..core.numeric import Array
from ..core.params import Params
from ..solvers.djrc_swarm import KdTreeSensor, undo_close_moves
from .agents import Timing
from .link import Endpoint
from .messages import Message, uav_index, uav_name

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
