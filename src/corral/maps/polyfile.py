"""Obstacle polygons from GeoJSON or WKT files.

Coordinates are read as planar world coordinates (x right, y up, m); no map projection is
applied (a GeoJSON ``crs`` member is ignored). Accepted geometries are ``Polygon`` and
``MultiPolygon`` (holes allowed), given as a GeoJSON ``FeatureCollection``, ``Feature``, bare
geometry or ``GeometryCollection``; or as WKT (one geometry, a ``GEOMETRYCOLLECTION``, or one
geometry per line; lines starting with ``#`` are comments). Non-convex polygons are fine: the
workspace splits them into convex pieces later. Invalid geometry is a :class:`MapError` naming
the file and the feature index.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.errors import GEOSException
from shapely.geometry import MultiPolygon, Polygon, shape
from shapely.validation import explain_validity

from ..errors import MapError
from ..geometry.hpoly import readonly
from ..geometry.polygon import clean_ring
from ..tolerance import DEFAULT_TOL, Tolerance
from .files import read_text

__all__ = ["read_polygon_file", "POLYGON_SUFFIXES"]

FloatArray = NDArray[np.float64]
POLYGON_SUFFIXES = (".geojson", ".json", ".wkt")


def _geojson_geometries(text: str, src: str, key: str | None) -> list[tuple[str, Any]]:
    """(label, geometry mapping) pairs, label naming the feature for errors."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MapError(f"not valid JSON: {exc}", key=key, source=src) from None
    if not isinstance(doc, dict) or "type" not in doc:
        raise MapError("not a GeoJSON object (no `type`)", key=key, source=src)
    t = doc["type"]
    if t == "FeatureCollection":
        feats = doc.get("features")
        if not isinstance(feats, list):
            raise MapError("FeatureCollection without a `features` list", key=key, source=src)
        out = []
        for i, f in enumerate(feats):
            if not isinstance(f, dict) or f.get("type") != "Feature":
                raise MapError(f"feature {i}: not a GeoJSON Feature", key=key, source=src)
            out.append((f"feature {i}", f.get("geometry")))
        return out
    if t == "Feature":
        return [("feature 0", doc.get("geometry"))]
    if t == "GeometryCollection":
        geoms = doc.get("geometries")
        if not isinstance(geoms, list):
            raise MapError("GeometryCollection without a `geometries` list", key=key, source=src)
        return [(f"geometry {i}", g) for i, g in enumerate(geoms)]
    return [("geometry 0", doc)]


def _from_geojson(label: str, g: Any, src: str, key: str | None):
    if g is None:
        raise MapError(f"{label}: has no geometry (null)", key=key, source=src)
    if not isinstance(g, dict) or g.get("type") not in ("Polygon", "MultiPolygon"):
        t = g.get("type") if isinstance(g, dict) else type(g).__name__
        raise MapError(f"{label}: expected a Polygon or MultiPolygon, got {t!r}",
                       key=key, source=src)
    try:
        return shape(g)
    except (ValueError, TypeError, KeyError, IndexError, AttributeError,
            GEOSException) as exc:
        raise MapError(f"{label}: malformed {g.get('type')} coordinates: {exc}",
                       key=key, source=src) from None


def _wkt_geometries(text: str, src: str, key: str | None) -> list[tuple[str, Any]]:
    body = "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("#"))
    if not body.strip():
        raise MapError("the WKT file holds no geometry", key=key, source=src)
    try:
        geom = shapely.from_wkt(body)
    except GEOSException:
        geom = None
    if geom is not None:
        if isinstance(geom, shapely.GeometryCollection) and not isinstance(geom, MultiPolygon):
            return [(f"geometry {i}", g) for i, g in enumerate(geom.geoms)]
        return [("geometry 0", geom)]
    out = []
    lines = text.splitlines()
    for n, ln in enumerate(lines, start=1):
        s = ln.strip()
        if not s or s.startswith("#"):
            continue
        try:
            out.append((f"geometry {len(out)} (line {n})", shapely.from_wkt(s)))
        except GEOSException as exc:
            raise MapError(f"geometry {len(out)} (line {n}): not valid WKT: {exc}",
                           key=key, source=src) from None
    return out


def read_polygon_file(path: Path, *, key: str | None = None,
                      tol: Tolerance = DEFAULT_TOL
                      ) -> tuple[list[FloatArray], list[tuple[FloatArray, ...]]]:
    """Read obstacle polygons (with holes) from a GeoJSON or WKT file.

    Parameters
    ----------
    path : Path
        ``.geojson`` / ``.json`` or ``.wkt``.
    key : str, optional
        Scenario key named in errors.
    tol : Tolerance
        Vertex cleaning and the zero-area test.

    Returns
    -------
    exteriors : list of (k, 2) ndarray
        Counter-clockwise outer rings, world frame, m; one per polygon (a MultiPolygon gives
        one per part).
    holes : list of tuple of (k, 2) ndarray
        The holes of each polygon (counter-clockwise vertex arrays).

    Raises
    ------
    MapError
        Unknown extension, unreadable file, parse errors, non-polygon or invalid geometry.
    """
    src = str(path)
    suffix = path.suffix.lower()
    if suffix not in POLYGON_SUFFIXES:
        raise MapError(f"unknown polygon file type {suffix or '(none)'!r}; expected one of "
                       f"{', '.join(POLYGON_SUFFIXES)}", key=key, source=src)
    text = read_text(path, "polygon file", key=key)
    if suffix == ".wkt":
        items = _wkt_geometries(text, src, key)
    else:
        items = [(lab, _from_geojson(lab, g, src, key))
                 for lab, g in _geojson_geometries(text, src, key)]
    exteriors: list[FloatArray] = []
    holes: list[tuple[FloatArray, ...]] = []
    for label, geom in items:
        if not isinstance(geom, Polygon | MultiPolygon):
            raise MapError(f"{label}: expected a Polygon or MultiPolygon, got "
                           f"{geom.geom_type}", key=key, source=src)
        if geom.is_empty:
            raise MapError(f"{label}: empty geometry", key=key, source=src)
        geom = shapely.force_2d(geom)
        coords = shapely.get_coordinates(geom)
        if not np.all(np.isfinite(coords)):
            raise MapError(f"{label}: coordinates must be finite", key=key, source=src)
        if not geom.is_valid:
            raise MapError(f"{label}: invalid geometry: {explain_validity(geom)}",
                           key=key, source=src)
        parts = list(geom.geoms) if isinstance(geom, MultiPolygon) else [geom]
        for pi, p in enumerate(parts):
            where = label if len(parts) == 1 else f"{label} part {pi}"
            if p.area <= tol.feas**2 or not math.isfinite(p.area):
                raise MapError(f"{where}: polygon has zero area", key=key, source=src)
            ext = clean_ring(np.asarray(p.exterior.coords), tol=tol)
            hs = tuple(readonly(clean_ring(np.asarray(r.coords), tol=tol)) for r in p.interiors)
            if len(ext) < 3 or any(len(h) < 3 for h in hs):
                raise MapError(f"{where}: a ring has fewer than 3 distinct vertices",
                               key=key, source=src)
            exteriors.append(readonly(ext))
            holes.append(hs)
    return exteriors, holes
