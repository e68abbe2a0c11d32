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

Every agent is a coroutine over an :class:`~uavjrc.runtime.link.Endpoint`
(:func:`~uavjrc.runtime.uav_agent.run_uav`, :func:`~uavjrc.runtime.sensing.run_sky`,
:func:`~uavjrc.runtime.fbs_agent.run_fbs`); the launcher runs them as asyncio
tasks or one OS process each. This module holds what they share: their time-outs.
"""

from __future__ import annotations

from dataclasses import dataclass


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
