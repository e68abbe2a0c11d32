"""The swarm's network options (transport, faults, time-outs, where the agents run) and the checks of them."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator

from ..core.errors import InputError
from ..core.options import StrictOptions
from .agents import Timing
from .link import LinkFaults
from .transports import TRANSPORTS


class NetworkOptions(StrictOptions):
    """How the swarm runs: transport, faults and time-outs (validated; unknown names rejected)."""

    error_field = "network"

    processes: bool = Field(False, description="one OS process per agent instead of asyncio tasks")
    loss: float = Field(0.0, ge=0.0, lt=1.0, description="probability that a radio message is dropped")
    delay_ms: float = Field(0.0, ge=0.0, le=10_000.0, description="mean one-way radio delay [ms]")
    jitter_ms: float | None = Field(
        None, ge=0.0, description="delays are uniform in delay_ms +- jitter_ms [ms] (default delay_ms / 2)"
    )
    seed: int = Field(0, ge=0, description="seed of the loss and delay generators")
    kill: tuple[tuple[int, int], ...] = Field((), description="(uav, round): stop that UAV's agent at that round")
    rejoin: tuple[tuple[int, int], ...] = Field((), description="(uav, round): restart that UAV's agent")
    round_timeout_s: float = Field(2.0, gt=0.0, le=60.0, description="longest the FBS waits for a round's reports [s]")
    dead_after: int = Field(3, ge=1, description="rounds without a report after which the FBS counts a UAV lost")
    resend: bool = Field(
        True, description="re-send an unanswered broadcast within the round (False: one shot per round)"
    )
    transport: str = Field("udp", description="what carries the messages: a name of TRANSPORTS (udp, zenoh)")
    agents: Literal["all", "fbs", "uavs"] = Field(
        "all", description="which agents run here: all, or the FBS and sensing service / the UAVs (zenoh, 2 machines)"
    )
    listen: tuple[str, ...] = Field(
        (), description="zenoh endpoints to listen on (default: one tcp/127.0.0.1 port per process)"
    )
    connect: tuple[str, ...] = Field((), description="zenoh endpoints of other machines' agents to connect to")

    @field_validator("transport")
    @classmethod
    def _known_transport(cls, name: str) -> str:
        if name not in TRANSPORTS:
            raise ValueError(f"unknown transport: one of {', '.join(TRANSPORTS)}")
        return name

    def faults(self) -> LinkFaults:
        jitter = self.delay_ms / 2 if self.jitter_ms is None else min(self.jitter_ms, self.delay_ms)
        return LinkFaults(self.loss, self.delay_ms, jitter, self.seed)

    def timing(self) -> Timing:
        # re-send only after a reply had the time to come back through the delayed link
        resend = max(0.02, 3 * (self.delay_ms + (self.faults().jitter_ms)) / 1e3)
        round_timeout = max(self.round_timeout_s, 4 * resend) if self.resend else self.round_timeout_s
        return Timing(
            round_timeout_s=round_timeout,
            resend_s=resend if self.resend else round_timeout,
            barrier_s=round_timeout / 2,
            idle_timeout_s=max(5.0, 4 * round_timeout),
            dead_after=self.dead_after,
        )


#: Descriptors and processes a run needs beyond one socket (and, with processes, one process) per UAV.
_SPARE_FILES, _SPARE_PROCESSES = 64, 16


def check_os_limits(n_uavs: int, processes: bool) -> None:
    """Refuse, before any socket is bound, a swarm the OS limits cannot hold (``ulimit -n`` and ``-u``).

    Every agent binds one UDP socket (the UAVs, the FBS and the sensing service); with ``processes``
    each also runs in its own OS process.
    """
    import resource

    need = n_uavs + 2 + _SPARE_FILES
    files, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if files != resource.RLIM_INFINITY and need > files:
        raise InputError(
            f"{n_uavs} UAVs need about {need} open sockets, but the limit is {files} (ulimit -n); "
            "raise it or use fewer UAVs",
            "swarm",
        )
    if processes:
        procs, _ = resource.getrlimit(resource.RLIMIT_NPROC)
        if procs != resource.RLIM_INFINITY and n_uavs + 2 + _SPARE_PROCESSES > procs:
            raise InputError(
                f"{n_uavs} UAVs in their own processes exceed the process limit {procs} (ulimit -u); "
                "run them in-process (no --processes) or use fewer UAVs",
                "--processes",
            )


def check_split(net: NetworkOptions, key: bytes | None) -> None:
    """A run split over machines needs Zenoh, a shared key, and every agent of one kind in one process."""
    if net.agents == "all":
        return
    if net.transport != "zenoh":
        raise InputError("agents on two machines need --transport zenoh (udp is loopback only)", "--agents")
    if key is None or len(key) != 32:
        raise InputError(
            "agents on two machines need the run's shared 32-byte key: give it with --key-stdin", "--agents"
        )
    if net.processes or net.kill or net.rejoin:
        raise InputError("--processes, --kill-uav and --rejoin need every agent in this launcher", "--agents")


def check_events(net: NetworkOptions, n_uavs: int) -> None:
    """Refuse kills and rejoins that contradict each other or name no UAV of the scenario.

    Per UAV, its events in round order must alternate: a kill, then a rejoin
    at a later round, then perhaps a kill again, and so on.
    """
    for events, flag in ((net.kill, "--kill-uav"), (net.rejoin, "--rejoin")):
        for uav, _ in events:
            if not 0 <= uav < n_uavs:
                raise InputError(f"no UAV {uav} (the scenario has UAVs 0 to {n_uavs - 1})", flag)
    for uav in sorted({u for u, _ in (*net.kill, *net.rejoin)}):
        events = sorted(
            [(r, "kill") for u, r in net.kill if u == uav] + [(r, "rejoin") for u, r in net.rejoin if u == uav]
        )
        state, last = "flying", 0
        for round_, what in events:
            if round_ == last:
                raise InputError(f"UAV {uav} has two events at round {round_}", "--kill-uav/--rejoin")
            if what == "rejoin" and state != "killed":
                when = "before it is killed" if any(r > round_ for u, r in net.kill if u == uav) else "never killed"
                raise InputError(f"UAV {uav} rejoins at round {round_} but is {when}: add --kill-uav", "--rejoin")
            if what == "kill" and state == "killed":
                raise InputError(f"UAV {uav} is killed again at round {round_} without a rejoin between", "--kill-uav")
            state, last = ("killed" if what == "kill" else "flying"), round_


def parse_network(values: dict[str, Any], source: str = "network") -> NetworkOptions:
    """Validate network options, raising :class:`InputError` naming the bad one."""
    return NetworkOptions.parse(values, source)
