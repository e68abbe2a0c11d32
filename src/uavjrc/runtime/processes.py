"""Each agent of a swarm in its own OS process: start, kill and restart them, collect their records."""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import queue
import signal
import time
from dataclasses import dataclass
from typing import Any

from .messages import FBS, SKY, uav_name

# --- one OS process per agent ------------------------------------------------------------


@dataclass
class _Agent:
    """A picklable agent factory: which agent of ``run`` to start (for processes made by a fork server)."""

    run: Any
    kind: str  # "fbs", "sky" or "uav"
    uav: int = 0
    boot: int = 0
    on_round: Any = None

    def __call__(self) -> Any:
        if self.kind == FBS:
            return self.run.fbs_coroutine(self.on_round)
        if self.kind == SKY:
            return self.run.sky_coroutine()
        return self.run.uav_coroutine(self.uav, self.boot)


def _child(coroutine_factory: Any, name: str, results: Any) -> None:
    """Body of an agent process: run the agent, send its record home."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the launcher ends its children itself
    out = asyncio.run(coroutine_factory())
    results.put((name, out))


class Processes:
    """Each agent in its own OS process (fork: the sockets bound by the launcher are inherited)."""

    def __init__(self, run: Any):
        self.run_ = run
        # Zenoh's runtime does not survive a fork once it has run in this process: its agents start
        # from a fork server (a fresh interpreter); UDP's inherit the launcher's sockets by fork.
        self.ctx = multiprocessing.get_context("forkserver" if run.net.transport == "zenoh" else "fork")
        if run.net.transport == "zenoh":  # the server imports the runtime once; each agent forks from it
            self.ctx.set_forkserver_preload(["uavjrc.runtime.swarm", "uavjrc.runtime.zenoh_transport"])
        self.results = self.ctx.Queue()
        self.control = self.ctx.Queue()
        self.procs: dict[str, Any] = {}
        self.retired: list[Any] = []

    def _spawn(self, name: str, factory: Any) -> None:
        proc = self.ctx.Process(target=_child, args=(factory, name, self.results), name=f"uavjrc-{name}", daemon=True)
        proc.start()
        self.procs[name] = proc

    def run(self) -> dict[str, Any]:
        r = self.run_
        control = self.control
        self._spawn(SKY, _Agent(r, SKY))
        for m in range(r.m):
            self._spawn(uav_name(m), _Agent(r, "uav", m, 0))
        self._spawn(FBS, _Agent(r, FBS, on_round=control.put))
        records: dict[str, Any] = {}
        deadline = time.monotonic() + r.limit_s()
        try:
            while FBS not in records and time.monotonic() < deadline:
                self._drain(records)
                self._events()
                if not self.procs[FBS].is_alive() and FBS not in records:
                    self._drain(records, wait=1.0)
                    if FBS not in records:
                        raise RuntimeError("the FBS agent process ended without a result")
            if FBS not in records:
                raise RuntimeError(f"the swarm did not finish within {r.limit_s():.0f} s")
            end = time.monotonic() + r.timing.idle_timeout_s + 5
            while time.monotonic() < end and any(p.is_alive() for p in self.procs.values()):
                self._drain(records, wait=0.05)
            self._drain(records)
        finally:
            self._stop_all()
        uavs = {m: records.get(uav_name(m)) for m in range(r.m)}
        return {"fbs": records[FBS], "sky": records.get(SKY), "uavs": uavs}

    def _drain(self, records: dict[str, Any], wait: float = 0.02) -> None:
        try:
            name, out = self.results.get(timeout=wait)
        except queue.Empty:
            return
        records[name] = out
        while True:
            try:
                name, out = self.results.get_nowait()
            except queue.Empty:
                return
            records[name] = out

    def _events(self) -> None:
        r = self.run_
        while True:
            try:
                round_ = self.control.get_nowait()
            except queue.Empty:
                return
            kills, rejoins = r.events_at(round_)
            for u in kills:
                proc = self.procs[uav_name(u)]
                if proc.is_alive():
                    os.kill(proc.pid, signal.SIGKILL)  # really stop it: no goodbye, no record
                    proc.join(5)
                    r.killed.append({"uav": u, "round": round_, "pid": proc.pid})
            for u in rejoins:
                name = uav_name(u)
                if not self.procs[name].is_alive():
                    self.retired.append(self.procs[name])
                    r.boots[u] += 1
                    boot = r.boots[u]
                    self._spawn(name, _Agent(r, "uav", u, boot))
                    r.restarted.append({"uav": u, "round": round_, "pid": self.procs[name].pid})

    def _stop_all(self) -> None:
        for proc in [*self.procs.values(), *self.retired]:
            if proc.is_alive():
                proc.kill()
            proc.join(5)
            proc.close()
        for q in (self.results, self.control):
            q.close()
            q.join_thread()
