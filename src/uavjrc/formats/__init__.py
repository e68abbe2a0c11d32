"""Every file uavjrc writes: GeoJSON, KML, QGC plans, WPL, the manifest, the HTML views and figures.

Importing the package imports each of its modules, so that each writer registers itself: the
export formats (:mod:`uavjrc.formats.registry`, read by ``uavjrc export --format``) and the
outputs of a result (``SolveResult.plot`` and the like, :data:`uavjrc.scenario.result.OUTPUTS`).
A new format is one module here with one ``@register_format``; nothing else lists it.
"""

import importlib
import pkgutil

from .registry import FORMATS, ExportFormat, export_format, format_names, register_format

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["FORMATS", "ExportFormat", "export_format", "format_names", "register_format"]
