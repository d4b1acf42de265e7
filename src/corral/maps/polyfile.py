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
from ..limits import DEFAULT_LIMITS, Limits
from ..tolerance import DEFAULT_TOL, Tolerance
from .files import read_text, short_repr

__all__ = ["read_polygon_file", "POLYGON_SUFFIXES"]

FloatArray = NDArray[np.float64]
POLYGON_SUFFIXES = (".geojson", ".json", ".wkt")

#: Bytes scanned at a time by the parenthesis-depth pre-check of WKT text.
_SCAN_CHUNK = 1 << 20


def _json_depth_exceeds(doc: Any, limit: int) -> bool:
    """Whether lists and objects nest deeper than ``limit`` in ``doc`` (iterative walk)."""
    stack = [(doc, 1)]
    while stack:
        v, d = stack.pop()
        if d > limit:
            return True
        items = v if isinstance(v, list) else v.values()
        stack.extend((x, d + 1) for x in items if isinstance(x, list | dict))
    return False


def _items_bound(text: str, opens: str) -> int:
    """An upper bound on the values of a JSON document (or coordinates of a WKT text): each
    value is the first in its container or follows a comma."""
    return text.count(",") + sum(text.count(c) for c in opens) + 1


def _check_items(text: str, opens: str, what: str, src: str, key: str | None,
                 limits: Limits) -> None:
    n = _items_bound(text, opens)
    if n > limits.max_document_items:
        raise MapError(f"the file holds up to {n:,} {what} (counted from its commas and "
                       f"brackets), more than Limits.max_document_items = "
                       f"{limits.max_document_items:,}", key=key, source=src)


def _max_paren_depth(text: str) -> int:
    """Deepest nesting of parentheses in ``text`` (WKT has no strings to skip)."""
    raw = text.encode("ascii", errors="replace")
    depth, deepest = 0, 0
    for lo in range(0, len(raw), _SCAN_CHUNK):
        b = np.frombuffer(raw, np.uint8, count=min(_SCAN_CHUNK, len(raw) - lo), offset=lo)
        step = (b == ord("(")).astype(np.int64) - (b == ord(")"))
        if not step.any():
            continue
        run = np.cumsum(step) + depth
        deepest = max(deepest, int(run.max()))
        depth = int(run[-1])
    return deepest


def _geojson_geometries(text: str, src: str, key: str | None,
                        limits: Limits) -> list[tuple[str, Any]]:
    """(label, geometry mapping) pairs, label naming the feature for errors."""
    _check_items(text, "[{", "JSON values", src, key, limits)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MapError(f"not valid JSON: {exc}", key=key, source=src) from None
    except RecursionError:
        raise MapError(f"JSON nested deeper than Limits.max_nesting = {limits.max_nesting}",
                       key=key, source=src) from None
    if isinstance(doc, list | dict) and _json_depth_exceeds(doc, limits.max_nesting):
        raise MapError(f"JSON nested deeper than Limits.max_nesting = {limits.max_nesting}",
                       key=key, source=src)
    if not isinstance(doc, dict) or "type" not in doc:
        raise MapError("not a GeoJSON object (no `type`)", key=key, source=src)
    t = doc["type"]
    if t == "FeatureCollection":
        feats = doc.get("features")
        if not isinstance(feats, list):
            raise MapError("FeatureCollection without a `features` list", key=key, source=src)
        _check_count(len(feats), "features", src, key, limits)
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
        _check_count(len(geoms), "geometries", src, key, limits)
        return [(f"geometry {i}", g) for i, g in enumerate(geoms)]
    return [("geometry 0", doc)]


def _check_count(n: int, what: str, src: str, key: str | None, limits: Limits) -> None:
    if n > limits.max_obstacles:
        raise MapError(f"{n:,} {what}, more than Limits.max_obstacles = "
                       f"{limits.max_obstacles:,}", key=key, source=src)


def _from_geojson(label: str, g: Any, src: str, key: str | None):
    if g is None:
        raise MapError(f"{label}: has no geometry (null)", key=key, source=src)
    t = g.get("type") if isinstance(g, dict) else type(g).__name__
    if not isinstance(g, dict) or t not in ("Polygon", "MultiPolygon"):
        raise MapError(f"{label}: expected a Polygon or MultiPolygon, got {short_repr(t)}",
                       key=key, source=src)
    try:
        return shape(g)
    except (ValueError, TypeError, KeyError, IndexError, AttributeError,
            GEOSException) as exc:
        raise MapError(f"{label}: malformed {t} coordinates: {str(exc)[:200]}",
                       key=key, source=src) from None


def _wkt_geometries(text: str, src: str, key: str | None,
                    limits: Limits) -> list[tuple[str, Any]]:
    body = "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("#"))
    if not body.strip():
        raise MapError("the WKT file holds no geometry", key=key, source=src)
    # GEOS parses nested collections recursively (a deep one crashes the process) and keeps
    # every coordinate: both are bounded before it sees the text
    _check_items(body, "(", "coordinates", src, key, limits)
    depth = _max_paren_depth(body)
    if depth > limits.max_nesting:
        raise MapError(f"WKT parentheses nested {depth} deep, more than Limits.max_nesting = "
                       f"{limits.max_nesting}", key=key, source=src)
    try:
        geom = shapely.from_wkt(body)
    except GEOSException:
        geom = None
    if geom is not None:
        if isinstance(geom, shapely.GeometryCollection) and not isinstance(geom, MultiPolygon):
            _check_count(int(shapely.get_num_geometries(geom)), "geometries", src, key, limits)
            return [(f"geometry {i}", g) for i, g in enumerate(geom.geoms)]
        return [("geometry 0", geom)]
    out: list[tuple[str, Any]] = []
    lines = text.splitlines()
    for n, ln in enumerate(lines, start=1):
        s = ln.strip()
        if not s or s.startswith("#"):
            continue
        _check_count(len(out) + 1, "geometries", src, key, limits)
        try:
            out.append((f"geometry {len(out)} (line {n})", shapely.from_wkt(s)))
        except GEOSException as exc:
            raise MapError(f"geometry {len(out)} (line {n}): not valid WKT: {str(exc)[:200]}",
                           key=key, source=src) from None
    return out


def read_polygon_file(path: Path, *, key: str | None = None,
                      tol: Tolerance = DEFAULT_TOL, limits: Limits = DEFAULT_LIMITS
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
    limits : Limits
        ``max_input_bytes`` (file size, checked before reading), ``max_document_items`` and
        ``max_nesting`` (checked before parsing), ``max_obstacles`` (features, geometries,
        polygons), ``max_polygon_vertices`` (one ring) and ``max_total_vertices`` (all
        rings), checked before any geometry is validated.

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
        Unknown extension, unreadable or too large file, parse errors, too deep or too many
        values, non-polygon or invalid geometry, too many polygons or vertices.
    """
    src = str(path)
    suffix = path.suffix.lower()
    if suffix not in POLYGON_SUFFIXES:
        raise MapError(f"unknown polygon file type {suffix or '(none)'!r}; expected one of "
                       f"{', '.join(POLYGON_SUFFIXES)}", key=key, source=src)
    text = read_text(path, "polygon file", key=key, limits=limits)
    if suffix == ".wkt":
        items = _wkt_geometries(text, src, key, limits)
    else:
        items = [(lab, _from_geojson(lab, g, src, key))
                 for lab, g in _geojson_geometries(text, src, key, limits)]
    del text
    exteriors: list[FloatArray] = []
    holes: list[tuple[FloatArray, ...]] = []
    n_polygons = n_vertices = 0
    for label, geom in items:
        if not isinstance(geom, Polygon | MultiPolygon):
            raise MapError(f"{label}: expected a Polygon or MultiPolygon, got "
                           f"{geom.geom_type}", key=key, source=src)
        if geom.is_empty:
            raise MapError(f"{label}: empty geometry", key=key, source=src)
        # sizes before validity (is_valid and the convex split cost more per vertex)
        n_polygons += int(shapely.get_num_geometries(geom)) if isinstance(geom, MultiPolygon) else 1
        _check_count(n_polygons, "polygons", src, key, limits)
        rings = shapely.get_rings(geom)
        ring_sizes = shapely.get_num_coordinates(rings) - 1  # GEOS rings repeat vertex 0
        if ring_sizes.size and int(ring_sizes.max()) > limits.max_polygon_vertices:
            raise MapError(f"{label}: a ring has {int(ring_sizes.max()):,} vertices, more "
                           f"than Limits.max_polygon_vertices = "
                           f"{limits.max_polygon_vertices:,}", key=key, source=src)
        n_vertices += int(ring_sizes.sum())
        if n_vertices > limits.max_total_vertices:
            raise MapError(f"up to {label}, the polygons have {n_vertices:,} vertices, more "
                           f"than Limits.max_total_vertices = {limits.max_total_vertices:,}",
                           key=key, source=src)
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
