"""Automatic districts: a convex tiling of the boundary with few obstacles per district.

The boundary is first split into convex pieces; each piece is then bisected recursively
(k-d-tree fashion, along its longer side) while more than ``max_obstacles`` obstacle pieces lie
within ``reach`` of it and it is still larger than ``2 * reach`` (below that, splitting cannot
reduce the count: those obstacles stay within the rectangle's reach). The bound is therefore:
every district has at most ``max_obstacles`` relevant obstacles, or is no wider than
``2 * reach`` along either axis.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.strtree import STRtree

from ..geometry.polygon import clean_ring, convex_pieces
from ..tolerance import DEFAULT_TOL, Tolerance

__all__ = ["auto_districts", "relevant_obstacles"]

FloatArray = NDArray[np.float64]


def relevant_obstacles(district: Polygon, tree: STRtree, reach: float) -> NDArray[np.intp]:
    """Indices (sorted) of the obstacles within ``reach`` of ``district``."""
    idx = tree.query(district, predicate="dwithin", distance=reach)
    return np.sort(np.asarray(idx, dtype=np.intp))


def auto_districts(
    boundary: Polygon,
    obstacles: Sequence[FloatArray],
    reach: float,
    max_obstacles: int = 8,
    *,
    tol: Tolerance = DEFAULT_TOL,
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

    Returns
    -------
    list of (k, 2) ndarray
        Counter-clockwise convex districts, in a deterministic (depth-first) order.
    """
    polys = [Polygon(o) for o in obstacles]
    tree = STRtree(polys)
    out: list[FloatArray] = []

    def split(P: Polygon) -> None:
        minx, miny, maxx, maxy = P.bounds
        n = len(relevant_obstacles(P, tree, reach))
        wide = max(maxx - minx, maxy - miny)
        if n <= max_obstacles or wide <= 2.0 * reach:
            out.append(clean_ring(np.asarray(P.exterior.coords), tol=tol))
            return
        if maxx - minx >= maxy - miny:
            m = 0.5 * (minx + maxx)
            halves = [shapely.box(minx - 1, miny - 1, m, maxy + 1),
                      shapely.box(m, miny - 1, maxx + 1, maxy + 1)]
        else:
            m = 0.5 * (miny + maxy)
            halves = [shapely.box(minx - 1, miny - 1, maxx + 1, m),
                      shapely.box(minx - 1, m, maxx + 1, maxy + 1)]
        for H in halves:
            part = P.intersection(H)
            for piece in shapely.get_parts(part):
                if isinstance(piece, Polygon) and piece.area > tol.feas * max(1.0, piece.length):
                    split(piece)

    for piece in convex_pieces(boundary, tol=tol):
        split(Polygon(piece))
    return out
