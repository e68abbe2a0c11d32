"""Operations over time: victims appear, batteries run down, vehicles fail, the service goes on.

:func:`operate` simulates an operation (docs/operations.md); :func:`load_events`
reads its events; :mod:`uavjrc.formats.operation_report` writes its outputs.
"""

from .events import Event, check_events, load_events
from .operation import SCHEMA, Operation, operate

__all__ = ["SCHEMA", "Event", "Operation", "check_events", "load_events", "operate"]
