"""``QGC WPL 110`` waypoint files: the ``wpl`` export format (one per vehicle; no fence, no rally points)."""

from __future__ import annotations

from .georef import GeoMission, GeoVehicle
from .plans import MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, Item, _site, _victim, mission_items
from .registry import register_format


@register_format(
    "wpl", suffix=".waypoints", kind="plans", options=("firmware",), help="QGC WPL 110 files, one per vehicle"
)
def wpl_text(g: GeoMission, v: GeoVehicle, firmware: str = "px4") -> str:
    """The ``QGC WPL 110`` file: home (item 0, absolute altitude AMSL), then the plan's items.

    Columns: seq, current, frame, command, param1-4, latitude, longitude, altitude, autocontinue.
    The file is the same for every ``firmware`` (the format has no field for it).
    """
    lat, lon = v.track_deg[0].tolist()
    home = Item(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, (0.0, 0.0, 0.0, 0.0), lat, lon, _site(g, v)["alt_amsl_m"])
    lines = ["QGC WPL 110"]
    for seq, it in enumerate([home, *mission_items(v, _victim(g, v))]):
        params = "\t".join(f"{p:.6f}" for p in it.params)
        row = (
            f"{seq}\t{int(seq == 0)}\t{it.frame}\t{it.command}\t{params}\t{it.lat:.10f}\t{it.lon:.10f}\t{it.alt:.4f}\t1"
        )
        lines.append(row)
    return "\n".join(lines) + "\n"


__all__ = ["wpl_text"]
