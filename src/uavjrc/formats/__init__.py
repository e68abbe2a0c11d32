"""Every file uavjrc writes: GeoJSON, KML, QGC plans, WPL, the manifest, the HTML views and figures.

Importing the package registers every export format (:mod:`uavjrc.formats.registry`, read by
``uavjrc export --format``) and the outputs of a result (``SolveResult.plot`` and the like,
:data:`uavjrc.scenario.result.OUTPUTS`). A new format is one module here, imported below.
"""

from . import geojson, kml, manifest, plotting, qgc, view, wpl
from .registry import FORMATS, export_format, format_names, register_format

__all__ = [
    "FORMATS",
    "export_format",
    "format_names",
    "geojson",
    "kml",
    "manifest",
    "plotting",
    "qgc",
    "register_format",
    "view",
    "wpl",
]
