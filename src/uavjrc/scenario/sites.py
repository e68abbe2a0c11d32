"""Launch sites (the ``[[launch]]`` tables): where the fleet takes off and lands.

A site is a point on the flat ground with ``pads`` landing pads. The pads stand
in a row from west to east, centred on the site, ``separation_m`` apart (plus
the planner's margin), so that vehicles on neighbouring pads may climb at the
same time. Heights are above the site's ground; ``alt_amsl_m`` only tells the
exporters where that ground is above mean sea level.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.numeric import Array, check_coordinate, finite_float
from ..core.params import Params
from .fence import distance_to_ring, inside_ring
from .geo import GeoFrame, check_latlon

#: Pads of a site stand this much more than separation_m apart (relative), so neighbours may climb together.
PLAN_MARGIN = 1e-6
#: Most pads one site may have (a row of 1000 pads is over 10 km long).
MAX_PADS = 1000
_KEYS = {"name", "lat_deg", "lon_deg", "x_m", "y_m", "pads", "alt_amsl_m"}


@dataclass(frozen=True)
class LaunchSite:
    """One launch site.

    Attributes
    ----------
    name : str
        Label, unique in a mission (``launch-<k>`` by default).
    x_m, y_m : float
        Centre of the site in the local ENU frame [m].
    pads : int
        Vehicles that can take off at once (pads in a row, ``spacing`` apart).
    alt_amsl_m : float
        Ground altitude of the site above mean sea level [m] (exports' home altitude).
    lat_deg, lon_deg : float, optional
        The site on the Earth, for geographic scenarios [deg].
    """

    name: str
    x_m: float
    y_m: float
    pads: int = 1
    alt_amsl_m: float = 0.0
    lat_deg: float | None = None
    lon_deg: float | None = None

    def pad_positions(self, spacing_m: float) -> Array:
        """Local (x, y) of each pad [m], shape (pads, 2): a west-east row centred on the site."""
        offsets = (np.arange(self.pads) - (self.pads - 1) / 2.0) * spacing_m
        return np.column_stack([self.x_m + offsets, np.full(self.pads, self.y_m)])

    def to_dict(self) -> dict[str, Any]:
        """The resolved ``launch`` entry of a result or mission JSON."""
        out: dict[str, Any] = {"name": self.name, "x_m": self.x_m, "y_m": self.y_m}
        if self.lat_deg is not None:
            out |= {"lat_deg": self.lat_deg, "lon_deg": self.lon_deg}
        return out | {"pads": self.pads, "alt_amsl_m": self.alt_amsl_m}

    def toml_lines(self) -> list[str]:
        """The site as a ``[[launch]]`` table (lat/lon when geographic, else x/y)."""
        where = (
            [f"lat_deg = {self.lat_deg!r}", f"lon_deg = {self.lon_deg!r}"]
            if self.lat_deg is not None
            else [f"x_m = {self.x_m!r}", f"y_m = {self.y_m!r}"]
        )
        name = self.name.replace("\\", "\\\\").replace('"', '\\"')
        return ["[[launch]]", f'name = "{name}"', *where, f"pads = {self.pads}", f"alt_amsl_m = {self.alt_amsl_m!r}"]


def default_sites(geo: GeoFrame | None) -> tuple[LaunchSite, ...]:
    """One site with one pad at the origin of the local frame."""
    if geo is None:
        return (LaunchSite("launch-0", 0.0, 0.0),)
    return (LaunchSite("launch-0", 0.0, 0.0, lat_deg=geo.lat_deg, lon_deg=geo.lon_deg),)


def parse_sites(
    entries: Any, geo: GeoFrame | None, source: str | None, table: str = "launch"
) -> tuple[LaunchSite, ...]:
    """``[[launch]]`` tables (or a JSON ``launch`` list) as sites; ``None`` gives :func:`default_sites`.

    A geographic scenario places a site by ``lat_deg``/``lon_deg`` (``x_m``/``y_m``
    are then derived); otherwise by ``x_m``/``y_m``.
    """
    if entries is None:
        return default_sites(geo)
    if not isinstance(entries, Sequence) or isinstance(entries, str) or not entries:
        raise InputError("must be a list of one or more [[launch]] tables", source, table)
    sites = tuple(_site(entry, k, geo, source, f"{table}[{k}]") for k, entry in enumerate(entries))
    names = [s.name for s in sites]
    for k, name in enumerate(names):
        if name in names[:k]:
            raise InputError(f"the name {name!r} is used twice; give each site its own", source, f"{table}[{k}].name")
    return sites


def _site(entry: Any, k: int, geo: GeoFrame | None, source: str | None, where: str) -> LaunchSite:
    if not isinstance(entry, Mapping):
        raise InputError("must be a table with name, lat_deg/lon_deg or x_m/y_m, pads, alt_amsl_m", source, where)
    extra = set(entry) - _KEYS
    if extra:
        raise InputError(f"unknown key (expected {', '.join(sorted(_KEYS))})", source, f"{where}.{sorted(extra)[0]}")
    name = entry.get("name", f"launch-{k}")
    if not isinstance(name, str) or not name.strip():
        raise InputError(f"must be a non-empty string, got {name!r}", source, f"{where}.name")
    pads = entry.get("pads", 1)
    if isinstance(pads, bool) or not isinstance(pads, int) or not 1 <= pads <= MAX_PADS:
        raise InputError(f"must be a whole number from 1 to {MAX_PADS}, got {pads!r}", source, f"{where}.pads")
    alt = finite_float(entry.get("alt_amsl_m", 0.0), source, f"{where}.alt_amsl_m")
    geographic = "lat_deg" in entry or "lon_deg" in entry
    if geographic:
        if geo is None:
            raise InputError("lat_deg/lon_deg need an [origin] (or give x_m, y_m)", source, where)
        lat, lon = (_need(entry, key, source, where) for key in ("lat_deg", "lon_deg"))
        check_latlon(np.array([lat]), np.array([lon]), source, where)
        x, y = (float(v) for v in geo.to_enu(lat, lon))
        geo.check_range(np.array([[x, y]]), source, [where])
        return LaunchSite(name, x, y, pads, alt, lat, lon)
    x, y = (_need(entry, key, source, where) for key in ("x_m", "y_m"))
    for key, value in (("x_m", x), ("y_m", y)):
        check_coordinate(value, source, f"{where}.{key}")
    if geo is not None:
        lat, lon = (float(v) for v in geo.to_geodetic([x, y]))
        return LaunchSite(name, x, y, pads, alt, lat, lon)
    return LaunchSite(name, x, y, pads, alt)


def _need(entry: Mapping[str, Any], key: str, source: str | None, where: str) -> float:
    if key not in entry:
        raise InputError("missing (a site needs lat_deg and lon_deg, or x_m and y_m)", source, f"{where}.{key}")
    return finite_float(entry[key], source, f"{where}.{key}")


def check_sites(
    sites: Sequence[LaunchSite],
    params: Params,
    fence_m: Array | None,
    spacing_m: float,
    source: str | None,
    table: str = "launch",
) -> None:
    """Refuse a site with a pad outside the geofence polygon, or outside the box without one (local metres).

    The message says how far out the pad lies, since every vehicle would start in breach of its
    inclusion fence (a site on an edge, within the fences' touch tolerance, is inside).
    """
    box_ring = np.array(
        [
            [params.x_min_m, params.y_min_m],
            [params.x_max_m, params.y_min_m],
            [params.x_max_m, params.y_max_m],
            [params.x_min_m, params.y_max_m],
        ]
    )
    box = f"area [{params.x_min_m:g}, {params.x_max_m:g}] x [{params.y_min_m:g}, {params.y_max_m:g}] m"
    # a geofence lies within the box (checked where it is read), so inside it is inside both
    rings = [(np.asarray(fence_m, dtype=float), "geofence")] if fence_m is not None else [(box_ring, box)]
    for k, site in enumerate(sites):
        pads = site.pad_positions(spacing_m)
        for ring, kind in rings:
            outside = np.flatnonzero(~inside_ring(pads, ring))
            if outside.size:
                i = int(outside[0])
                what = "the site" if site.pads == 1 else f"pad {i} of the site"
                gap = float(distance_to_ring(pads[i], ring))
                raise InputError(
                    f"{what} {site.name!r} at ({pads[i, 0]:.2f}, {pads[i, 1]:.2f}) m lies {gap:.1f} m outside the "
                    f"{kind}; every vehicle would start in breach of its inclusion fence: launch inside the area",
                    source,
                    f"{table}[{k}]",
                )


__all__ = ["MAX_PADS", "PLAN_MARGIN", "LaunchSite", "check_sites", "default_sites", "parse_sites"]
