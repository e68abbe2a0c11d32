"""What a method contributes to the runtime: a small strategy object per method name.

The runtime (agents, transport, faults, rounds) is the same for every
distributed method. A method only says

* what a UAV computes from its local view (:meth:`MethodAdapter.decide`),
* what the FBS does with the reports (:meth:`MethodAdapter.broadcast` and
  :meth:`MethodAdapter.update_fbs`), and
* where the swarm starts (:meth:`MethodAdapter.start`).

``djrc`` is registered here on the functions of :mod:`uavjrc.solvers.djrc`;
another method (e.g. ``djrc+``) plugs in by writing one adapter and
decorating it with :func:`register_adapter`.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..channel import ChannelModel
from ..errors import InputError
from ..params import Params
from ..scenario import Scenario
from ..solvers.common import SolverOptions, initial_fbs, start_positions
from ..solvers.djrc import (
    Broadcast,
    Decision,
    DjrcOptions,
    StepConfig,
    SwarmState,
    UavState,
    measure,
    uav_step,
)
from ..solvers.fbs import optimise_fbs

Array = NDArray[np.float64]


class Sensor(Protocol):
    """What :func:`uavjrc.solvers.djrc.uav_step` asks of neighbour sensing (C3)."""

    def clearance(self, points: Array, owners: NDArray[np.intp], radius: float) -> Array: ...


class MethodAdapter(Protocol):
    """The per-method part of the runtime.

    Built as ``Adapter(options, params, channel)``; ``Options`` is the
    method's validated option model (the same as for :func:`uavjrc.solve`).
    """

    name: str
    Options: type[SolverOptions]
    options: Any
    params: Params
    channel: ChannelModel

    def __init__(self, options: Any, params: Params, channel: ChannelModel) -> None: ...

    def start(self, scenario: Scenario) -> tuple[Array, list[int]]:
        """Start positions (M, 3) [m] and the UAVs that cannot start apart."""
        ...

    def initial_fbs(self, targets: Array, heights: Array) -> Array:
        """The FBS's first position [m] from the targets and heights the UAVs reported."""
        ...

    def decide(self, own: UavState, broadcast: Broadcast, sensor: Sensor) -> Decision:
        """One UAV's decision from its own state, the broadcast and its neighbour sensing."""
        ...

    def broadcast(self, uavs: UavState, fbs: Array) -> Broadcast:
        """What the FBS measures and broadcasts, given the UAVs it hears."""
        ...

    def update_fbs(self, fbs: Array, uavs: UavState, trial_m: float) -> tuple[Array, float]:
        """The FBS's new position [m] (and its step-rule state) from the UAVs it knows."""
        ...


_ADAPTERS: dict[str, type[MethodAdapter]] = {}


def register_adapter(cls: type[MethodAdapter]) -> type[MethodAdapter]:
    """Class decorator: make ``cls`` the runtime adapter of method ``cls.name``."""
    _ADAPTERS[cls.name] = cls
    return cls


def adapter_class(method: str) -> type[MethodAdapter]:
    """The adapter registered for ``method`` (InputError naming the known ones if none)."""
    try:
        return _ADAPTERS[method]
    except KeyError:
        known = ", ".join(sorted(_ADAPTERS))
        raise InputError(f"no distributed runtime for method {method!r}; choose {known}", "--method") from None


def runtime_methods() -> list[str]:
    """Names of the methods the runtime can run."""
    return sorted(_ADAPTERS)


@register_adapter
class DjrcAdapter:
    """The paper's DJRC: :func:`~uavjrc.solvers.djrc.uav_step` at the UAV, P2 at the FBS."""

    name = "djrc"
    Options = DjrcOptions

    def __init__(self, options: DjrcOptions, params: Params, channel: ChannelModel):
        self.options = options
        self.params = params
        self.channel = channel
        self.config = StepConfig(options.step_gamma, options.step_move_m, options.move)

    def start(self, scenario: Scenario) -> tuple[Array, list[int]]:
        return start_positions(scenario.targets, self.params)

    def initial_fbs(self, targets: Array, heights: Array) -> Array:
        return initial_fbs(targets, heights, self.params)

    def decide(self, own: UavState, broadcast: Broadcast, sensor: Sensor) -> Decision:
        return uav_step(own, broadcast, sensor, self.params, self.channel, self.config)  # type: ignore[arg-type]

    def broadcast(self, uavs: UavState, fbs: Array) -> Broadcast:
        return measure(SwarmState(uavs, fbs, 0), self.params, self.channel)

    def update_fbs(self, fbs: Array, uavs: UavState, trial_m: float) -> tuple[Array, float]:
        o = self.options
        out = optimise_fbs(
            fbs,
            uavs.position,
            uavs.gamma,
            self.params,
            self.channel,
            max_steps=o.fbs_steps,
            tol=o.fbs_tol,
            rule=o.step_rule(),
            trial_m=trial_m,
        )
        return out.fbs, out.trial_m
