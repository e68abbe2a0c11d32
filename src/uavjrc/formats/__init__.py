"""Every file uavjrc writes: GeoJSON, KML, QGC plans, WPL, the manifest, the HTML views and figures."""
