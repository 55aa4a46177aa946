"""Regions of interest: shapely polygons, GeoJSON and KML files, rasterised to cell masks.

GeoJSON coordinates are WGS84 longitude/latitude (RFC 7946) unless the file carries a
legacy ``crs`` member; KML coordinates are always WGS84. A shapely geometry passed in
directly is taken to be in the terrain's working CRS.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon, shape
from shapely.validation import explain_validity

from ..errors import InputError

__all__ = ["load_roi_file", "roi_in_crs", "rasterize_roi"]


def _polygonal(geom, source: str):
    if geom.is_empty:
        raise InputError(f"the region of interest in {source} is empty")
    if not geom.is_valid:
        raise InputError(f"the region of interest in {source} is not a valid polygon: {explain_validity(geom)}")
    if isinstance(geom, (Polygon, MultiPolygon)):
        if geom.area <= 0:
            raise InputError(f"the region of interest in {source} has zero area")
        return geom
    polys = [g for g in getattr(geom, "geoms", []) if isinstance(g, (Polygon, MultiPolygon))]
    if not polys:
        raise InputError(f"{source} holds no polygon (found {geom.geom_type})")
    return _polygonal(shapely.union_all(polys), source)


def load_roi_file(path) -> tuple[object, str]:
    """Read a GeoJSON (geometry, Feature or FeatureCollection) or KML polygon.

    Returns ``(geometry, crs)`` with the geometry in the file's CRS (``"EPSG:4326"``
    unless a GeoJSON legacy ``crs`` member says otherwise).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"region-of-interest file not found: {path}")
    suffix = p.suffix.lower()
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read region-of-interest file {path}: {exc}") from None
    if suffix == ".kml":
        return _polygonal(_parse_kml(text, path), str(path)), "EPSG:4326"
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path} is not valid GeoJSON: {exc}") from None
    crs = "EPSG:4326"
    if isinstance(data, dict) and isinstance(data.get("crs"), dict):
        name = data["crs"].get("properties", {}).get("name")
        if name:
            crs = _crs_from_urn(name)
    geoms = []
    try:
        if not isinstance(data, dict):
            raise InputError(f"{path} is not a GeoJSON object")
        kind = data.get("type")
        if kind == "FeatureCollection":
            geoms = [shape(f["geometry"]) for f in data.get("features", []) if f.get("geometry")]
        elif kind == "Feature":
            geoms = [shape(data["geometry"])] if data.get("geometry") else []
        else:
            geoms = [shape(data)]
    except InputError:
        raise
    except Exception as exc:  # shapely raises several kinds for malformed geometry
        raise InputError(f"{path} holds malformed GeoJSON geometry: {exc}") from None
    if not geoms:
        raise InputError(f"{path} holds no geometry")
    geom = shapely.union_all(geoms) if len(geoms) > 1 else geoms[0]
    return _polygonal(geom, str(path)), crs


def _crs_from_urn(name: str) -> str:
    # "urn:ogc:def:crs:EPSG::21781" or "EPSG:21781" or "urn:ogc:def:crs:OGC:1.3:CRS84"
    if "CRS84" in name:
        return "EPSG:4326"
    if "EPSG" in name:
        code = name.split(":")[-1]
        return f"EPSG:{code}"
    return name


def _parse_kml(text: str, path) -> object:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputError(f"{path} is not valid KML: {exc}") from None
    polys = []
    for el in root.iter():
        if el.tag.split("}")[-1] != "Polygon":
            continue
        outer, inner = None, []
        for ring_parent in el:
            tag = ring_parent.tag.split("}")[-1]
            coords = [c for c in ring_parent.iter() if c.tag.split("}")[-1] == "coordinates"]
            if not coords:
                continue
            ring = _kml_coords(coords[0].text or "", path)
            if tag == "outerBoundaryIs":
                outer = ring
            elif tag == "innerBoundaryIs":
                inner.append(ring)
        if outer is not None and len(outer) >= 3:
            polys.append(Polygon(outer, inner))
    if not polys:
        raise InputError(f"{path} holds no polygon")
    return shapely.union_all(polys) if len(polys) > 1 else polys[0]


def _kml_coords(text: str, path) -> list[tuple[float, float]]:
    pts = []
    for tok in text.split():
        parts = tok.split(",")
        try:
            pts.append((float(parts[0]), float(parts[1])))
        except (ValueError, IndexError):
            raise InputError(f"{path} has malformed KML coordinates near {tok!r}") from None
    return pts


def roi_in_crs(roi, working_crs: str | None):
    """The ROI geometry in the working CRS. ``roi`` is a shapely geometry (already in
    the working CRS), a path to a GeoJSON/KML file, or ``(geometry, crs)``."""
    if roi is None:
        return None
    if isinstance(roi, (str, Path)):
        geom, crs = load_roi_file(roi)
        source = str(roi)
    elif isinstance(roi, tuple) and len(roi) == 2:
        geom, crs = roi
        geom = _polygonal(geom, "the given polygon")
        source = "the given polygon"
    else:
        geom = _polygonal(roi, "the given polygon")
        return geom
    if working_crs is None:
        raise InputError(f"cannot place {source} ({crs}) on a terrain without a CRS")
    from pyproj import CRS, Transformer
    if CRS.from_user_input(crs) == CRS.from_user_input(working_crs):
        return geom
    tf = Transformer.from_crs(crs, working_crs, always_xy=True)
    out = shapely.transform(geom, lambda xy: np.column_stack(tf.transform(xy[:, 0], xy[:, 1])))
    if not out.is_valid:
        out = out.buffer(0)
    return _polygonal(out, source)


def rasterize_roi(geom, centers_x: np.ndarray, centers_y: np.ndarray) -> np.ndarray:
    """Boolean mask (ny, nx): cells whose centre lies inside or on the geometry."""
    X, Y = np.meshgrid(centers_x, centers_y)
    return shapely.intersects_xy(geom, X, Y)
