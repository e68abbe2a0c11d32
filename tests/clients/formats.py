"""Independent checkers of the map formats: the OGC KML 2.2 schema (lxml), GDAL's ogrinfo, and RFC 7946.

Nothing here imports uavjrc: each check reads the files as a third-party client would.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import subprocess
from functools import cache
from pathlib import Path
from typing import Any

import pytest

SCHEMAS = Path(__file__).resolve().parents[1] / "schemas"


@cache
def kml_schema(name: str = "kml22gx.xsd") -> Any:
    """OGC KML 2.2 (``ogckml22.xsd``, which imports Atom and xAL), or with Google's gx extensions
    (``kml22gx.xsd``, which imports ogckml22.xsd)."""
    from lxml import etree

    return etree.XMLSchema(etree.parse(str(SCHEMAS / name)))


def kml_schema_errors(path: Path, schema_name: str = "kml22gx.xsd") -> list[str]:
    """Every schema error of the KML file (empty when it is valid); a file that is not XML fails to parse."""
    from lxml import etree

    doc = etree.parse(str(path), etree.XMLParser(resolve_entities=False, no_network=True))
    schema = kml_schema(schema_name)
    schema.validate(doc)
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def ogrinfo() -> str:
    """The path of GDAL's ogrinfo; a CI run without it fails, a developer machine skips."""
    found = shutil.which("ogrinfo")
    if found is None:
        if os.environ.get("CI"):
            pytest.fail("ogrinfo is not installed; .ci/run installs it (apt-get install -y gdal-bin)")
        pytest.skip("ogrinfo is not installed (apt-get install -y gdal-bin)")
    return found


_FEATURE = re.compile(r"^OGRFeature\((?P<layer>.*)\):\d+$")
_GEOMETRY = re.compile(r"^\s+(?P<kind>POINT|LINESTRING|POLYGON)(?: Z)? \((?P<body>.*)\)$")


def ogr_features(path: Path) -> list[dict[str, Any]]:
    """Every feature GDAL's LIBKML (or GeoJSON) driver reads: layer, Name, geometry kind and coordinates."""
    proc = subprocess.run(
        [ogrinfo(), "-ro", "-al", "-q", str(path)], capture_output=True, text=True, timeout=60, check=True
    )
    features: list[dict[str, Any]] = []
    for line in proc.stdout.splitlines():
        head = _FEATURE.match(line)
        if head:
            features.append({"layer": head["layer"], "fields": {}})
            continue
        if not features:
            continue
        geometry = _GEOMETRY.match(line)
        if geometry:
            body = geometry["body"].replace("(", "").replace(")", "")
            coords = [[float(c) for c in p.split()] for p in body.split(",")]
            features[-1] |= {"kind": geometry["kind"], "coords": coords}
        elif " = " in line and line.startswith("  "):
            key, _, value = line.strip().partition(" = ")
            features[-1]["fields"][key.split(" (")[0]] = value
    return features


def _positions(geometry: dict[str, Any]) -> list[list[float]]:
    kind, coords = geometry["type"], geometry["coordinates"]
    if kind == "Point":
        return [coords]
    if kind in ("LineString", "MultiPoint"):
        return coords
    if kind in ("Polygon", "MultiLineString"):
        return [p for ring in coords for p in ring]
    if kind == "MultiPolygon":
        return [p for poly in coords for ring in poly for p in ring]
    raise AssertionError(f"unknown geometry type {kind!r}")


def _signed_area(ring: list[list[float]]) -> float:
    return sum(a[0] * b[1] - b[0] * a[1] for a, b in itertools.pairwise(ring)) / 2.0


def rfc7946_problems(doc: dict[str, Any]) -> list[str]:
    """What breaks RFC 7946 in a GeoJSON document (empty when none): structure, ranges, winding.

    Checks: a FeatureCollection of Features with geometry and properties members;
    no ``crs`` member (section 4); positions of 2 or 3 finite numbers with
    longitude in [-180, 180] and latitude in [-90, 90] (sections 3.1.1, 4);
    LineStrings of at least 2 positions; Polygon rings closed, of at least 4
    positions, the exterior counter-clockwise and holes clockwise (3.1.6).
    """
    problems = []
    if doc.get("type") != "FeatureCollection" or not isinstance(doc.get("features"), list):
        return ["not a FeatureCollection with a features array"]
    if "crs" in doc:
        problems.append("has a crs member (RFC 7946 section 4 removed it)")
    for k, f in enumerate(doc["features"]):
        where = f"features[{k}]"
        if f.get("type") != "Feature" or "geometry" not in f or "properties" not in f:
            problems.append(f"{where}: not a Feature with geometry and properties")
            continue
        g = f["geometry"]
        for p in _positions(g):
            if len(p) not in (2, 3) or not all(isinstance(c, int | float) and abs(c) < float("inf") for c in p):
                problems.append(f"{where}: position {p!r} is not 2 or 3 finite numbers")
            elif not (-180 <= p[0] <= 180 and -90 <= p[1] <= 90):
                problems.append(f"{where}: position {p!r} is out of range")
        if g["type"] == "LineString" and len(g["coordinates"]) < 2:
            problems.append(f"{where}: a LineString needs 2 positions")
        if g["type"] == "Polygon":
            for r, ring in enumerate(g["coordinates"]):
                if len(ring) < 4 or ring[0] != ring[-1]:
                    problems.append(f"{where}: ring {r} is not closed with at least 4 positions")
                area = _signed_area(ring)
                if (r == 0 and area <= 0) or (r > 0 and area >= 0):
                    problems.append(f"{where}: ring {r} winds the wrong way ({'exterior' if r == 0 else 'hole'})")
    return problems
