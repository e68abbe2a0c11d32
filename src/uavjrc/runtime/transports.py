"""The runtime's transports by name (``--transport NAME``).

Adding a transport is one module with a plan class (a
:class:`~uavjrc.runtime.transport.Plan`, built with ``(names, net, key)``)
and one entry here. A module is imported when a run first asks for it
(Zenoh's is heavy), so nothing here imports a transport at import time.
"""

from __future__ import annotations

import importlib
from typing import Any

#: ``--transport`` name -> "module:class" of its per-run plan
TRANSPORTS: dict[str, str] = {
    "udp": "uavjrc.runtime.udp:UdpPlan",
    "zenoh": "uavjrc.runtime.zenoh_transport:ZenohPlan",
}


def transport_plan(name: str) -> Any:
    """The plan class of transport ``name``."""
    module, cls = TRANSPORTS[name].split(":")
    return getattr(importlib.import_module(module), cls)
