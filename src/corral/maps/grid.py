"""Occupancy grids and their exact cover by few axis-aligned rectangles.

Frames
------
A grid is stored *bottom-up*: ``blocked[i, j]`` is the cell in row ``i`` counted from the
**bottom** of the map and column ``j`` counted from the left. In the *map frame* (m) that cell is
the square ``[j·res, (j+1)·res] × [i·res, (i+1)·res]``; the map frame is placed in corral's world
frame (x right, y up, m) by the pose ``origin = (x0, y0, yaw)`` of the map's lower-left corner:

    p_world = (x0, y0) + R(yaw) · p_map.

File formats store rows top-down (image row 0 and Moving AI row 0 are the *top* of the map); the
readers flip them (:func:`OccupancyGrid.from_top_down`).

Rectangles
----------
:func:`grid_rectangles` partitions the blocked cells into axis-aligned rectangles (disjoint,
union exactly the blocked cells: nothing is shrunk or grown). Maximal horizontal runs of each row
are merged vertically with identical runs of the rows above; then rectangles with identical row
spans that touch side by side are merged; the same is done on the transposed grid, and the
result with fewer rectangles is kept (ties: row-first): a *partition*. By default an exact *cover*
may be used instead when it has fewer rectangles: each cell keeps the larger of its two
partition rectangles and rectangles covered by the others are dropped, so long walls that cross
stay whole (rectangles then overlap; their union is still exactly the blocked cells).
Everything is deterministic.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry.hpoly import readonly

__all__ = [
    "OccupancyGrid",
    "grid_rectangles",
    "rectangle_polygons",
    "cell_rectangles",
]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A binary occupancy grid placed in the world frame.

    Attributes
    ----------
    blocked : (rows, cols) bool ndarray, read-only
        ``True`` for cells the rectangle may not touch (occupied or unknown); row 0 is the
        **bottom** row (smallest y in the map frame).
    resolution : float
        Cell side, m.
    origin : (3,) ndarray, read-only
        Pose ``(x, y, yaw)`` of the lower-left corner of the grid in the world frame (m, m, rad).
    source : str
        The file the grid came from (for messages).
    """

    blocked: NDArray[np.bool_]
    resolution: float
    origin: FloatArray
    source: str = ""

    @classmethod
    def from_top_down(cls, rows_top_down: ArrayLike, resolution: float,
                      origin: ArrayLike = (0.0, 0.0, 0.0), source: str = "") -> OccupancyGrid:
        """Build a grid from rows listed top row first (image / text order)."""
        B = np.flipud(np.asarray(rows_top_down, dtype=bool))
        o = np.zeros(3)
        og = np.asarray(origin, float).ravel()
        o[: len(og)] = og
        return cls(blocked=readonly(B, dtype=bool), resolution=float(resolution),
                   origin=readonly(o), source=source)

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return (int(self.blocked.shape[0]), int(self.blocked.shape[1]))

    @property
    def rotation(self) -> FloatArray:
        """(2, 2) rotation R(yaw) from the map frame to the world frame."""
        c, s = math.cos(self.origin[2]), math.sin(self.origin[2])
        return np.array([[c, -s], [s, c]])

    def to_world(self, P_map: ArrayLike) -> FloatArray:
        """Map-frame points (n, 2), m → world-frame points (n, 2), m."""
        P = np.asarray(P_map, float).reshape(-1, 2)
        return P @ self.rotation.T + self.origin[:2]

    def boundary(self) -> FloatArray:
        """(4, 2) counter-clockwise corners of the map's outer rectangle, world frame, m."""
        rows, cols = self.shape
        W, H = cols * self.resolution, rows * self.resolution
        return self.to_world(np.array([[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]]))

    def cell_center(self, i: ArrayLike, j: ArrayLike) -> FloatArray:
        """World centres (n, 2), m, of cells (bottom-up row ``i``, column ``j``)."""
        ij = np.column_stack([np.atleast_1d(j), np.atleast_1d(i)]).astype(float)
        return self.to_world((ij + 0.5) * self.resolution)

    def blocked_area(self) -> float:
        """Total area of the blocked cells, m²."""
        return float(self.blocked.sum()) * self.resolution**2


def _row_first(B: NDArray[np.bool_]) -> IntArray:
    """Rectangles ``(c0, r0, c1, r1)`` (half-open cell ranges) of ``B``: row runs merged
    vertically, then side-by-side merges of equal row spans."""
    rows, cols = B.shape
    if rows == 0 or cols == 0 or not B.any():
        return np.zeros((0, 4), np.intp)
    pad = np.zeros((rows, cols + 2), np.int8)
    pad[:, 1:-1] = B
    d = np.diff(pad, axis=1)  # +1 at run start, -1 one past run end
    ri, rs = np.nonzero(d == 1)
    _, re = np.nonzero(d == -1)  # same row-major order: starts and ends pair up
    out: list[tuple[int, int, int, int]] = []
    open_: dict[tuple[int, int], int] = {}  # (c0, c1) -> first row
    bounds = np.searchsorted(ri, np.arange(rows + 1))
    for i in range(rows + 1):
        if i < rows:
            a, b = bounds[i], bounds[i + 1]
            runs = set(zip(rs[a:b].tolist(), re[a:b].tolist(), strict=True))
        else:
            runs = set()
        for key in sorted(k for k in open_ if k not in runs):
            out.append((key[0], open_.pop(key), key[1], i))
        for key in sorted(runs):
            open_.setdefault(key, i)
    R = np.array(out, np.intp).reshape(-1, 4)
    # side-by-side merge: equal (r0, r1), touching columns
    order = np.lexsort((R[:, 0], R[:, 3], R[:, 1]))
    R = R[order]
    merged: list[list[int]] = []
    for c0, r0, c1, r1 in R.tolist():
        if merged and merged[-1][1] == r0 and merged[-1][3] == r1 and merged[-1][2] == c0:
            merged[-1][2] = c1
        else:
            merged.append([c0, r0, c1, r1])
    return np.array(merged, np.intp).reshape(-1, 4)


def _label(R: IntArray, shape: tuple[int, int]) -> tuple[IntArray, IntArray]:
    """Per cell: index of the rectangle of the partition ``R`` holding it (-1: free) and that
    rectangle's area in cells."""
    idx = np.full(shape, -1, np.intp)
    for k, (c0, r0, c1, r1) in enumerate(R.tolist()):
        idx[r0:r1, c0:c1] = k
    area = (R[:, 2] - R[:, 0]) * (R[:, 3] - R[:, 1])
    return idx, np.where(idx >= 0, area[idx], 0)


def _cover(B: NDArray[np.bool_], A: IntArray, T: IntArray) -> IntArray:
    """An exact cover of ``B`` (rectangles may overlap) from two partitions: every cell takes
    the larger of its two rectangles, then rectangles covered by the others are dropped
    (smallest first)."""
    ia, aa = _label(A, B.shape)
    it, at = _label(T, B.shape)
    take_t = B & (at > aa)
    chosen = np.vstack([A[np.unique(ia[B & ~take_t])], T[np.unique(it[take_t])]])
    area = (chosen[:, 2] - chosen[:, 0]) * (chosen[:, 3] - chosen[:, 1])
    chosen = chosen[np.lexsort((chosen[:, 0], chosen[:, 1], area))]
    count = np.zeros(B.shape, np.intp)
    for c0, r0, c1, r1 in chosen.tolist():
        count[r0:r1, c0:c1] += 1
    keep = np.ones(len(chosen), bool)
    for k, (c0, r0, c1, r1) in enumerate(chosen.tolist()):
        if count[r0:r1, c0:c1].min() >= 2:
            keep[k] = False
            count[r0:r1, c0:c1] -= 1
    return chosen[keep]


def grid_rectangles(blocked: ArrayLike, *, overlap: bool = True) -> IntArray:
    """Cover the blocked cells exactly with few axis-aligned rectangles.

    Parameters
    ----------
    blocked : (rows, cols) bool array_like
        Bottom-up grid (row 0 = bottom).
    overlap : bool
        ``False``: a partition (disjoint rectangles), the smaller of the row-first and the
        column-first run merging. ``True`` (default): rectangles may overlap, which lets long
        walls that cross stay whole (each cell keeps the larger of its two partition rectangles,
        redundant ones are dropped); used when it gives fewer rectangles than the partition.

    Returns
    -------
    (n, 4) int ndarray
        Rows ``(c0, r0, c1, r1)``: columns ``c0 <= j < c1`` and rows ``r0 <= i < r1``.
        Their union is exactly the blocked cells (nothing shrunk, nothing added); disjoint when
        ``overlap`` is false. Sorted by ``(r0, c0, r1, c1)``; deterministic.
    """
    B = np.asarray(blocked, dtype=bool)
    if B.ndim != 2:
        raise ValueError(f"expected a 2-D grid, got shape {B.shape}")
    A = _row_first(B)
    T = _row_first(np.ascontiguousarray(B.T))[:, [1, 0, 3, 2]]
    R = A if len(A) <= len(T) else T
    if overlap and len(R):
        C = _cover(B, A, T)
        if len(C) < len(R):
            R = C
    return R[np.lexsort((R[:, 2], R[:, 3], R[:, 0], R[:, 1]))]


def cell_rectangles(blocked: ArrayLike) -> IntArray:
    """One rectangle per blocked cell (the naive cover), same layout as :func:`grid_rectangles`."""
    i, j = np.nonzero(np.asarray(blocked, dtype=bool))
    return np.column_stack([j, i, j + 1, i + 1]).astype(np.intp)


def rectangle_polygons(grid: OccupancyGrid, rects: ArrayLike | None = None) -> list[FloatArray]:
    """World-frame polygons of cell rectangles.

    Parameters
    ----------
    grid : OccupancyGrid
    rects : (n, 4) int array_like, optional
        ``(c0, r0, c1, r1)`` cell ranges; default :func:`grid_rectangles` of ``grid.blocked``.

    Returns
    -------
    list of (4, 2) ndarray
        Counter-clockwise corners, world frame, m (read-only).
    """
    R = grid_rectangles(grid.blocked) if rects is None else np.asarray(rects, np.intp)
    if len(R) == 0:
        return []
    x0, y0, x1, y1 = (R[:, k].astype(float) * grid.resolution for k in range(4))
    C = np.stack([np.column_stack([x0, y0]), np.column_stack([x1, y0]),
                  np.column_stack([x1, y1]), np.column_stack([x0, y1])], axis=1)  # (n, 4, 2)
    W = grid.to_world(C.reshape(-1, 2)).reshape(-1, 4, 2)
    return [readonly(np.ascontiguousarray(w)) for w in W]
