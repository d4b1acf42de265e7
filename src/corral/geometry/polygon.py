"""2-D polygon helpers on vertex arrays: orientation, half-planes, support functions, and the
split of non-convex polygons into few convex pieces.

Polygons are ``(k, 2)`` float arrays of vertices without the closing vertex. Convex pieces are
returned counter-clockwise, with repeated and collinear vertices removed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import MultiPolygon, Polygon

from ..tolerance import DEFAULT_TOL, Tolerance

__all__ = [
    "clean_ring",
    "is_convex",
    "halfplanes",
    "support",
    "convex_pieces",
    "to_shapely",
    "to_shapely_many",
    "polygon_from_halfplanes",
]

FloatArray = NDArray[np.float64]


#: Relative margin around tol.feas inside which a vertex distance is retaken with
#: ``np.linalg.norm`` (a BLAS dot product whose rounding may differ from ``sqrt(dx² + dy²)``
#: in the last bits): outside it both agree on the comparison.
_NEAR = 1e-6


def clean_ring(coords: ArrayLike, *, tol: Tolerance = DEFAULT_TOL) -> FloatArray:
    """Counter-clockwise vertices with the closing, repeated and collinear vertices removed.

    Parameters
    ----------
    coords : (k, 2) array_like
        A simple polygon, either orientation, closed or not.

    Returns
    -------
    (k', 2) ndarray, counter-clockwise.
    """
    P = np.asarray(coords, dtype=float).reshape(-1, 2)
    if len(P) <= _SMALL_RING:
        pts = P.tolist()
        # finite and small enough that no square or product overflows (NumPy would warn)
        if all(abs(x) <= _SMALL_COORD and abs(y) <= _SMALL_COORD for x, y in pts):
            return np.array(_clean_small(pts, tol.feas), dtype=float).reshape(-1, 2)
    # closed ring: np.allclose(P[0], P[-1], atol=tol.feas, rtol=0), which for finite
    # numbers is |P[0] - P[-1]| <= tol.feas per coordinate (its rtol term is 0); written so,
    # without its ~40 us of set-up (districts clean hundreds of rings), np.allclose otherwise
    finite = bool(np.isfinite(P).all())
    if len(P) > 1 and (bool((np.abs(P[0] - P[-1]) <= tol.feas).all()) if finite
                       else np.allclose(P[0], P[-1], atol=tol.feas, rtol=0)):
        P = P[:-1]
    # repeated vertices: P[i] within tol.feas of P[i - 1] (i > 0). The distances are taken
    # for all vertices at once; the few within a hair of tol.feas are retaken one by one with
    # np.linalg.norm (a dot product, whose rounding may differ in the last bit), so every
    # decision is that of the per-vertex test
    keep = np.ones(len(P), bool)
    if len(P) > 1:
        D = P[1:] - P[:-1]
        dist = np.sqrt(D[:, 0] * D[:, 0] + D[:, 1] * D[:, 1])
        near = np.flatnonzero(np.abs(dist - tol.feas) <= _NEAR * tol.feas)
        for q in near:
            dist[q] = np.linalg.norm(D[q])
        keep[1:] = ~(dist <= tol.feas)
    P = P[keep]
    if len(P) > 1 and np.linalg.norm(P[0] - P[-1]) <= tol.feas:
        P = P[:-1]
    # collinear vertices: a vertex within tol.feas of the chord joining its neighbours, and
    # between them (not a spike), is dropped. The test is a distance, not an angle, so that
    # cleaning never moves the boundary by more than tol.feas whatever the edge lengths
    # (repeat: removing one can make its neighbour collinear).
    changed = True
    while changed and len(P) > 3:
        changed = False
        n = np.arange(len(P))
        prev = P[n - 1]  # np.roll(P, 1, axis=0): the same rows, fewer calls
        nxt = P[(n + 1) % len(P)]
        chord = nxt - prev
        rel = P - prev
        cross = rel[:, 0] * chord[:, 1] - rel[:, 1] * chord[:, 0]
        clen2 = np.einsum("ij,ij->i", chord, chord)
        along = np.einsum("ij,ij->i", rel, chord)
        # |cross| / |chord| where the chord is not 0 (elsewhere the test is False anyway):
        # the same quotients, without an errstate context per pass (kept for non-finite
        # input, whose warnings it silences)
        pos = clen2 > 0
        if finite:
            dist = np.divide(np.abs(cross), np.sqrt(clen2), out=np.full(len(P), np.inf),
                             where=pos)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                dist = np.abs(cross) / np.sqrt(clen2)
        coll = pos & (dist <= tol.feas) & (along > 0) & (along < clen2)
        if np.any(coll):
            i = int(np.flatnonzero(coll)[0])
            P = np.delete(P, i, axis=0)
            changed = True
    nxt = P[(np.arange(len(P)) + 1) % len(P)] if len(P) else P  # np.roll(P, -1, axis=0)
    area2 = (P[:, 0] * nxt[:, 1] - nxt[:, 0] * P[:, 1]).sum()
    if area2 < 0:
        P = P[::-1]
    return P


#: Rings of at most this many vertices are cleaned in plain Python (:func:`_clean_small`):
#: NumPy's per-call cost (~1 us a call, ~60 calls) exceeds the work on a few vertices; a
#: district or an obstacle piece has 3-10.
_SMALL_RING = 32
#: ... and coordinates of at most this magnitude (m): no product of differences overflows.
_SMALL_COORD = 1e150

def _norm_le(dx: float, dy: float, feas: float) -> bool:
    """``np.linalg.norm([dx, dy]) <= feas``, from ``sqrt(dx*dx + dy*dy)`` unless that lies
    within a hair of ``feas`` (then np.linalg.norm itself decides)."""
    d = math.sqrt(dx * dx + dy * dy)
    if abs(d - feas) <= _NEAR * feas:
        d = float(np.linalg.norm(np.array([dx, dy])))
    return d <= feas


def _pairwise_sum(v: list[float]) -> float:
    """``np.sum`` of a contiguous float64 array with the values ``v``, bit for bit: NumPy's
    pairwise summation (blocks of at most 128 summed in 8 interleaved partial sums, shorter
    than 8 summed left to right from -0.0; numpy/_core/src/umath/loops_utils.h.src), added to
    the reduction's start 0.0 (so an empty or all -0.0 sum is 0.0, as NumPy's)."""
    return 0.0 + _pairwise(v)


def _pairwise(v: list[float]) -> float:
    n = len(v)
    if n < 8:
        acc = -0.0
        for x in v:
            acc += x
        return acc
    if n <= 128:
        r = v[:8]
        i = 8
        stop = n - n % 8
        while i < stop:
            r = [r[j] + v[i + j] for j in range(8)]
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for x in v[i:]:
            res += x
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(v[:n2]) + _pairwise(v[n2:])


def _clean_small(pts: list[list[float]], feas: float) -> list[list[float]]:
    """:func:`clean_ring` of a short ring of finite vertices in plain Python floats.

    The same decisions as the NumPy steps, bit for bit: every quantity is the same IEEE
    expression evaluated in the same order (NumPy's elementwise ufuncs and the two-term
    einsum round each product and sum separately, as Python does; the area is
    :func:`_pairwise_sum`), and the distances NumPy takes with ``np.linalg.norm`` are
    :func:`_norm_le`'s. The output vertices are input vertices, never recomputed.
    Hand-written because no library cleans a ring with these exact rules; tests compare it
    with the NumPy path on hostile rings.
    """
    if len(pts) > 1:
        (x0, y0), (x1, y1) = pts[0], pts[-1]
        if abs(x0 - x1) <= feas and abs(y0 - y1) <= feas:
            pts = pts[:-1]
    if len(pts) > 1:
        keep = pts[:1]
        for q in range(1, len(pts)):
            (ax, ay), (bx, by) = pts[q - 1], pts[q]
            if not _norm_le(bx - ax, by - ay, feas):
                keep.append(pts[q])
        pts = keep
    if len(pts) > 1 and _norm_le(pts[0][0] - pts[-1][0], pts[0][1] - pts[-1][1], feas):
        pts = pts[:-1]
    changed = True
    while changed and len(pts) > 3:
        changed = False
        m = len(pts)
        for i in range(m):
            px, py = pts[i - 1]
            cx, cy = pts[i]
            nx, ny = pts[(i + 1) % m]
            chx, chy = nx - px, ny - py
            rx, ry = cx - px, cy - py
            clen2 = chx * chx + chy * chy
            if not clen2 > 0:
                continue
            along = rx * chx + ry * chy
            if (abs(rx * chy - ry * chx) / math.sqrt(clen2) <= feas and along > 0
                    and along < clen2):
                del pts[i]
                changed = True
                break
    m = len(pts)
    area2 = _pairwise_sum([pts[i][0] * pts[(i + 1) % m][1] - pts[(i + 1) % m][0] * pts[i][1]
                           for i in range(m)])
    if area2 < 0:
        pts = pts[::-1]
    return pts


def is_convex(V: ArrayLike, *, tol: Tolerance = DEFAULT_TOL) -> bool:
    """True when the counter-clockwise polygon ``V`` is convex (within ``tol.match``)."""
    V = np.asarray(V, float)
    e1 = V - np.roll(V, 1, axis=0)
    e2 = np.roll(V, -1, axis=0) - V
    cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    return bool(np.all(cross >= -tol.match * scale))


def halfplanes(V: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Half-planes ``G p <= e`` (unit outward normals) of the convex counter-clockwise ``V``.

    Row i belongs to the edge from ``V[i]`` to ``V[i+1]``.
    """
    V = np.asarray(V, float)
    if V.ndim == 2 and V.shape[1] == 2 and 0 < len(V) <= _SMALL_RING:
        small = _halfplanes_small(V.tolist())
        if small is not None:
            return small
    E = np.roll(V, -1, axis=0) - V
    G = np.column_stack([E[:, 1], -E[:, 0]])
    G /= np.linalg.norm(G, axis=1, keepdims=True)
    e = np.einsum("ij,ij->i", G, V)
    return G, e


def _halfplanes_small(pts: list[list[float]]) -> tuple[FloatArray, FloatArray] | None:
    """:func:`halfplanes` of a short polygon in plain Python floats, or ``None`` where the
    NumPy steps must run (an edge of zero length, whose 0/0 NumPy warns about, or
    coordinates so large that a square could overflow).

    The same values bit for bit: each edge vector is the same difference, its length the
    square root of the two squares' sum (``np.linalg.norm(axis=1)`` reduces two numbers:
    one addition), the offset the two-term sum ``einsum`` computes (each product rounded,
    then added to an accumulator that starts at 0.0, so a zero offset is +0.0).
    Hand-written for NumPy's per-call cost on a district's 4-8 vertices (~5 us instead of
    ~30; tests compare both paths).
    """
    k = len(pts)
    G: list[tuple[float, float]] = []
    e: list[float] = []
    for i in range(k):
        x0, y0 = pts[i]
        x1, y1 = pts[i + 1 - k]  # the next vertex, wrapping to the first
        if not (abs(x0) <= _SMALL_COORD and abs(y0) <= _SMALL_COORD):
            return None
        gx, gy = y1 - y0, -(x1 - x0)
        n = math.sqrt(gx * gx + gy * gy)
        if not n > 0:
            return None
        gx, gy = gx / n, gy / n
        G.append((gx, gy))
        e.append((0.0 + gx * x0) + gy * y0)  # einsum's sum starts at 0.0: 0.0, never -0.0
    return np.array(G, dtype=float), np.array(e, dtype=float)


def support(V: ArrayLike, U: ArrayLike) -> FloatArray:
    """Support function ``h_V(u) = max_v u . v`` for every row ``u`` of ``U``.

    Parameters
    ----------
    V : (k, 2) array_like
        Points (e.g. polygon vertices).
    U : (m, 2) array_like
        Directions.

    Returns
    -------
    (m,) ndarray
    """
    return np.max(np.asarray(U, float) @ np.asarray(V, float).T, axis=1)


def to_shapely(V: ArrayLike) -> Polygon:
    """A shapely polygon of the vertex array ``V``."""
    return Polygon(np.asarray(V, float))


def to_shapely_many(rings: Sequence[ArrayLike]) -> NDArray[np.object_]:
    """``[to_shapely(V) for V in rings]`` as an object array, from one shapely call: the same
    polygons, coordinate for coordinate (each ring closed as :class:`Polygon` closes it), at
    ~1 us a ring instead of ~7 (a build makes one per obstacle piece and district).

    Parameters
    ----------
    rings : sequence of (k, 2) array_like
        Vertex arrays without holes, k >= 3.
    """
    if len(rings) <= 2:  # below the bulk call's own set-up (~10 us)
        out = np.empty(len(rings), dtype=object)
        out[:] = [Polygon(np.asarray(V, float)) for V in rings]
        return out
    arrs = [np.asarray(V, float) for V in rings]
    idx = np.repeat(np.arange(len(arrs)), [len(V) for V in arrs])
    # an array in, an array out (the stubs type the scalar case too)
    return cast(NDArray[np.object_],
                shapely.polygons(shapely.linearrings(np.concatenate(arrs), indices=idx)))


def _thin(poly: Polygon, tol: Tolerance) -> bool:
    """Zero area for corral: mean thickness (area / half the perimeter) at most ``tol.feas``."""
    return bool(poly.area <= 0.5 * tol.feas * poly.length)


def _pieces_of(poly: Polygon, tol: Tolerance) -> list[FloatArray]:
    if poly.is_empty or _thin(poly, tol):
        return []
    hull = poly.convex_hull
    assert isinstance(hull, Polygon)  # the hull of a polygon that is not thin has an area
    if hull.area - poly.area <= tol.feas * max(1.0, hull.length):
        # convex up to a dent thinner than about tol.feas: its hull, which contains it, so an
        # obstacle piece never shrinks (the ring itself would give half-planes of a
        # non-convex polygon)
        ring = clean_ring(np.asarray(hull.exterior.coords), tol=tol)
        return [ring] if len(ring) >= 3 else []
    tris = [t for t in shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
            if t.area > 0]
    # Hertel-Mehlhorn: start from a constrained triangulation and remove diagonals while the
    # two pieces they separate merge into a convex polygon. At most 4x the optimum number of
    # pieces; no library offers a convex partition of polygons with holes, hence by hand.
    pieces: list[Polygon | None] = list(tris)
    merged = True
    while merged:
        merged = False
        # diagonals: shared edges between live pieces, longest first (fewer, rounder pieces)
        live = [i for i, p in enumerate(pieces) if p is not None]
        edges: dict[tuple, list[int]] = {}
        for i in live:
            # pieces[i] is not None: i is live
            ring = np.asarray(pieces[i].exterior.coords)[:-1]  # type: ignore[union-attr]
            for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True):
                key = tuple(sorted([tuple(np.round(a, 12)), tuple(np.round(b, 12))]))
                edges.setdefault(key, []).append(i)
        diags = [(k, v) for k, v in edges.items() if len(v) == 2 and v[0] != v[1]]
        diags.sort(key=lambda kv: -np.hypot(kv[0][0][0] - kv[0][1][0], kv[0][0][1] - kv[0][1][1]))
        for _, (i, j) in diags:
            pi, pj = pieces[i], pieces[j]
            if pi is None or pj is None:
                continue
            u = shapely.union(pi, pj)
            if not isinstance(u, Polygon) or len(u.interiors):
                continue
            if u.convex_hull.area - u.area <= tol.feas * max(1.0, u.length):
                pieces[i] = shapely.simplify(u, 0.0)
                pieces[j] = None
                merged = True
    out = []
    for p in pieces:
        if p is not None and not _thin(p, tol):
            ring = clean_ring(np.asarray(p.exterior.coords), tol=tol)
            if len(ring) >= 3:
                out.append(ring)
    return out


def convex_pieces(
    poly: Polygon | MultiPolygon, *, tol: Tolerance = DEFAULT_TOL
) -> list[FloatArray]:
    """Split a polygon (holes allowed) into convex pieces that cover it exactly.

    The pieces have disjoint interiors and their union is ``poly``. Convex polygons come back
    as one piece; so does a polygon whose convex hull exceeds it by at most
    ``tol.feas · perimeter`` in area (a dent thinner than about ``tol.feas``): that piece is
    the hull, so the pieces never leave part of ``poly`` uncovered. Pieces thinner than
    ``tol.feas`` (area at most ``tol.feas`` times half the perimeter; shapely leftovers such as
    the slivers of a difference) are dropped, and so every piece has at least 3 vertices.

    Parameters
    ----------
    poly : shapely Polygon or MultiPolygon
        Must be valid.

    Returns
    -------
    list of (k, 2) ndarray
        Counter-clockwise convex pieces, in a deterministic order.
    """
    parts = shapely.get_parts(poly) if isinstance(poly, MultiPolygon) else [poly]
    out: list[FloatArray] = []
    for p in parts:
        out.extend(_pieces_of(p, tol))
    return out


def polygon_from_halfplanes(G: ArrayLike, e: ArrayLike, *,
                            tol: Tolerance = DEFAULT_TOL) -> FloatArray | None:
    """Counter-clockwise vertices of the bounded polygon ``{p : G p <= e}``, or ``None`` when
    it is empty or thinner than ``tol.min_radius``."""
    from scipy.spatial import ConvexHull

    from .hpoly import chebyshev_ball, vertices

    G = np.asarray(G, float)
    e = np.asarray(e, float)
    c, r = chebyshev_ball(G, e)
    if c is None or r <= tol.min_radius:
        return None
    V = vertices(G, e, c)
    hull = ConvexHull(V)
    return V[hull.vertices]  # counter-clockwise for 2-D hulls
