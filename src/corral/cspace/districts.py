"""Automatic districts: a convex tiling of the boundary with few obstacles per district.

The boundary is first split into convex pieces; each piece is then cut recursively (k-d-tree
fashion, across its longer side) while more than ``max_obstacles`` obstacle pieces lie within
``reach`` of it and it is still larger than ``2 * reach`` (below that, splitting barely reduces
the count: those obstacles stay within the rectangle's reach). The bound is therefore: every
district has at most ``max_obstacles`` relevant obstacles, or is no wider than ``2 * reach``
along either axis, so that its relevant obstacles all meet a ``4 * reach`` square: a bound set
by the local obstacle density, not by the size of the map. The number of districts, and the
work per district, are then proportional to the area, and the total build work is about linear
in it.

Where to cut: an obstacle within ``reach`` of the cut line is relevant to both halves (its work
is done twice). The cut is placed, among ``CUT_CANDIDATES`` evenly spaced positions in the
middle half of the extent, where the fewest obstacles lie within ``reach`` of the line (ties:
nearest the middle), which keeps cuts in the gaps between obstacles. Deterministic.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.strtree import STRtree

from ..geometry.polygon import clean_ring, convex_pieces, to_shapely_many
from ..tolerance import Tolerance

__all__ = ["auto_districts", "relevant_obstacles", "relevant_obstacles_many", "CUT_CANDIDATES"]

FloatArray = NDArray[np.float64]

#: Number of cut positions tried in the middle half of a district's extent (odd: the middle
#: itself is one of them).
CUT_CANDIDATES = 17


def _candidates(start: float, stop: float, num: int) -> list[float]:
    """``np.linspace(start, stop, num).tolist()``, bit for bit: ``i * step + start`` with
    ``step = (stop - start) / (num - 1)`` (``i / (num - 1) * delta + start`` when the step
    is 0), the last one ``stop`` itself (NumPy's own steps, without its ~15 us of set-up)."""
    div = num - 1
    delta = stop - start
    step = delta / div
    if step == 0:
        t = [i / div * delta + start for i in range(num)]
    else:
        t = [i * step + start for i in range(num)]
    t[-1] = stop
    return t


#: Up to this many obstacle extents, :func:`_best_cut` counts the hits in plain Python (a
#: district's few); beyond it with one NumPy comparison (the first cuts of a large map).
_SMALL_COUNT = 64


def _best_cut(lo: float, hi: float, obs_lo: Sequence[float] | FloatArray,
              obs_hi: Sequence[float] | FloatArray, reach: float) -> float:
    """Cut position in ``[lo + q, hi - q]`` (``q`` = quarter of the extent, m) met by the fewest
    obstacle extents ``[obs_lo, obs_hi]`` grown by ``reach``; ties go to the middle, then to
    the first candidate."""
    mid = 0.5 * (lo + hi)
    q = 0.25 * (hi - lo)
    if len(obs_lo) == 0:
        return mid
    t = _candidates(mid - q, mid + q, CUT_CANDIDATES)
    hits: list[int] | None = None
    if len(obs_lo) <= _SMALL_COUNT:
        # a list of floats (auto_districts' few) as it is, else its float values
        lo_f = obs_lo if isinstance(obs_lo, list) else np.asarray(obs_lo, float).tolist()
        hi_f = obs_hi if isinstance(obs_hi, list) else np.asarray(obs_hi, float).tolist()
        los = [a - reach for a in lo_f]
        his = [b + reach for b in hi_f]
        if all(a <= b for a, b in zip(los, his, strict=True)):
            # the extents holding x: those starting at or before x less those ending before
            # it (each of which starts before it too), two bisections of the sorted ends
            los.sort()
            his.sort()
            hits = [bisect_right(los, x) - bisect_left(his, x) for x in t]
    if hits is None:
        T = np.array(t)
        lo_r = np.asarray(obs_lo, float)[None, :] - reach
        hi_r = np.asarray(obs_hi, float)[None, :] + reach
        hits = ((lo_r <= T[:, None]) & (T[:, None] <= hi_r)).sum(axis=1).tolist()
    # the fewest hits, then the least distance to the middle, then the first (a stable
    # lexsort's order; min's with a key, written out)
    best, bh, bd = 0, hits[0], abs(t[0] - mid)
    for i in range(1, len(t)):
        h = hits[i]
        if h <= bh:
            d = abs(t[i] - mid)
            if h < bh or d < bd:
                best, bh, bd = i, h, d
    return t[best]


def relevant_obstacles(district: Polygon, tree: STRtree, reach: float) -> NDArray[np.intp]:
    """Indices (sorted) of the obstacles within ``reach`` of ``district``."""
    idx = tree.query(district, predicate="dwithin", distance=reach)
    return np.sort(np.asarray(idx, dtype=np.intp))


def relevant_obstacles_many(districts: Sequence[Polygon] | NDArray[np.object_], tree: STRtree,
                            reach: float) -> list[NDArray[np.intp]]:
    """:func:`relevant_obstacles` of each district, from one query of the tree (a map has
    hundreds of districts: one call each was most of the build's set-up)."""
    if not len(districts):
        return []
    which, idx = tree.query(np.asarray(districts, dtype=object), predicate="dwithin",
                            distance=reach)
    order = np.lexsort((idx, which))  # by district, then obstacle index
    which = which[order]
    idx = np.asarray(idx[order], dtype=np.intp)
    cuts = np.searchsorted(which, np.arange(len(districts) + 1))
    return [idx[cuts[i]:cuts[i + 1]] for i in range(len(districts))]


def auto_districts(
    boundary: Polygon,
    obstacles: Sequence[FloatArray],
    reach: float,
    max_obstacles: int = 8,
    *,
    tol: Tolerance,
    tree: STRtree | None = None,
) -> list[FloatArray]:
    """Convex districts tiling ``boundary``.

    Parameters
    ----------
    boundary : Polygon
    obstacles : sequence of (k, 2) arrays
        Convex obstacle pieces.
    reach : float
        m, how far from its centre the over-approximated rectangle can reach (plus clearance).
    max_obstacles : int
        Target bound on obstacles within ``reach`` of a district.
    tree : STRtree, optional
        The obstacles' tree, when the caller has one (of ``obstacles`` as shapely polygons,
        in that order).

    Returns
    -------
    list of (k, 2) ndarray
        Counter-clockwise convex districts, in a deterministic (depth-first) order.
    """
    if tree is None:
        tree = STRtree(to_shapely_many(obstacles))
    bounds = shapely.bounds(tree.geometries).reshape(-1, 4)
    bounds_list = bounds.tolist()
    # The recursive split, run level by level so that each level's tree queries, cuts and
    # part filters are one shapely call over all its pieces (the same GEOS operations on the
    # same inputs as one piece at a time: the same pieces). A piece's path (root, then
    # (half, part) per cut) orders the districts as the depth-first recursion did.
    level: list[tuple[tuple[int, ...], Polygon]] = [
        ((i,), P) for i, P in enumerate(to_shapely_many(convex_pieces(boundary, tol=tol)))]
    leaves: list[tuple[tuple[int, ...], Polygon]] = []
    while level:
        geoms = np.empty(len(level), dtype=object)
        geoms[:] = [g for _, g in level]
        box_of = shapely.bounds(geoms).tolist()
        which, hit = tree.query(geoms, predicate="dwithin", distance=reach)
        wl = which.tolist()
        if all(a <= b for a, b in zip(wl, wl[1:], strict=False)):
            # already by piece (GEOS answers piece by piece): the stable sort below is the
            # identity, and its searchsorted the same bisections of the list
            cuts = [bisect_left(wl, i) for i in range(len(level) + 1)]
        else:
            order = np.argsort(which, kind="stable")
            hit = hit[order]
            cuts = np.searchsorted(which[order], np.arange(len(level) + 1)).tolist()
        owners: list[tuple[int, int]] = []
        halves: list[tuple[float, float, float, float]] = []  # the boxes' corners
        hits = hit.tolist()
        for i, (path, P) in enumerate(level):
            minx, miny, maxx, maxy = box_of[i]
            wide = max(maxx - minx, maxy - miny)
            if cuts[i + 1] - cuts[i] <= max_obstacles or wide <= 2.0 * reach:
                leaves.append((path, P))
                continue
            # the extents as Python lists for a district's few, as arrays for a map's many
            ext: Sequence[Sequence[float]] | FloatArray
            if cuts[i + 1] - cuts[i] <= _SMALL_COUNT:
                few = [bounds_list[j] for j in hits[cuts[i]:cuts[i + 1]]]
                ext = [[o[c] for o in few] for c in range(4)]
            else:
                ext = bounds[hit[cuts[i]:cuts[i + 1]]].T
            lo_x, lo_y, hi_x, hi_y = ext
            if maxx - minx >= maxy - miny:
                m = _best_cut(minx, maxx, lo_x, hi_x, reach)
                halves += [(minx - 1, miny - 1, m, maxy + 1), (m, miny - 1, maxx + 1, maxy + 1)]
            else:
                m = _best_cut(miny, maxy, lo_y, hi_y, reach)
                halves += [(minx - 1, miny - 1, maxx + 1, m), (minx - 1, m, maxx + 1, maxy + 1)]
            owners += [(i, 0), (i, 1)]
        if not owners:
            break
        cut_geoms = np.empty(len(owners), dtype=object)
        cut_geoms[:] = [level[i][1] for i, _ in owners]
        # every box of the level from one call (shapely.box of each corner set, as arrays)
        box_geoms = shapely.box(*np.array(halves).T)
        parts, of = shapely.get_parts(shapely.intersection(cut_geoms, box_geoms),
                                      return_index=True)
        areas = shapely.area(parts).tolist()
        lengths = shapely.length(parts).tolist()
        nxt = []
        start = 0
        ofl = of.tolist()
        for j, (piece, o) in enumerate(zip(parts.tolist(), ofl, strict=True)):
            if j == 0 or o != ofl[j - 1]:
                start = j
            if isinstance(piece, Polygon) and areas[j] > tol.feas * max(1.0, lengths[j]):
                i, h = owners[o]
                nxt.append((level[i][0] + (h, j - start), piece))
        level = nxt
    leaves.sort(key=lambda t: t[0])
    # every leaf's exterior coordinates from one call (the values of
    # np.asarray(P.exterior.coords), leaf by leaf), each ring cleaned
    geoms = np.empty(len(leaves), dtype=object)
    geoms[:] = [P for _, P in leaves]
    coords, of = shapely.get_coordinates(shapely.get_exterior_ring(geoms), return_index=True)
    cuts = np.searchsorted(of, np.arange(len(leaves) + 1)).tolist()
    return [clean_ring(coords[cuts[i]:cuts[i + 1]], tol=tol) for i in range(len(leaves))]
