"""DJRC as a real distributed system: one agent per UAV and the FBS, talking by authenticated messages.

``run_swarm(scenario, "djrc", loss=0.1, processes=True)`` runs the FBS, a
sensing service and one agent per UAV over loopback UDP or Zenoh (asyncio tasks, or
one OS process each), with seeded message loss, delay and jitter, UAV
failures and rejoins, and returns the usual result plus a ``network``
section. See docs/runtime.md.
"""

from .messages import SCHEMA, VERSION, json_schema
from .methods import DjrcAdapter, MethodAdapter, adapter_class, register_adapter, runtime_methods
from .swarm import NetworkOptions, SwarmResult, parse_network, run_swarm, run_uav_agents, true_rounds

__all__ = [
    "SCHEMA",
    "VERSION",
    "DjrcAdapter",
    "MethodAdapter",
    "NetworkOptions",
    "SwarmResult",
    "adapter_class",
    "json_schema",
    "parse_network",
    "register_adapter",
    "run_swarm",
    "run_uav_agents",
    "runtime_methods",
    "true_rounds",
]
