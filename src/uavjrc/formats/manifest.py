"""The manifest: one CSV row per vehicle of a mission (the ``manifest`` export format)."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from typing import Any

from ..core.escape import csv_text
from .georef import geo_mission
from .registry import register_format

MANIFEST_COLUMNS = (
    "vehicle",
    "role",
    "target_name",
    "launch",
    "pad",
    "takeoff_s",
    "on_station_s",
    "leave_station_s",
    "landed_s",
    "station_lat_deg",
    "station_lon_deg",
    "station_height_m",
    "energy_wh",
    "reserve_wh",
)


@register_format("manifest", suffix=".csv", help="one CSV row per vehicle")
def manifest_csv(mission: Mapping[str, Any], source: str | None = None) -> str:
    """The manifest: one CSV row per vehicle with :data:`MANIFEST_COLUMNS` (text cells through ``csv_text``)."""
    g = geo_mission(mission, source)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(MANIFEST_COLUMNS)
    for v in g.vehicles:
        lat, lon = v.station_deg.tolist()
        text = [csv_text(str(x)) if x is not None else "" for x in (v.name, v.role, v.target_name, v.launch)]
        numbers = (v.times_s[0], v.on_station_s, v.leave_station_s, v.times_s[-1], lat, lon, v.station_height_m)
        writer.writerow([*text, v.pad, *(repr(float(x)) for x in numbers), repr(v.energy_wh), repr(v.reserve_wh)])
    return out.getvalue()


__all__ = ["MANIFEST_COLUMNS", "manifest_csv"]
