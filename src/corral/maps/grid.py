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
    "min_rectangles",
    "coarsen_factor",
    "coarsen_grid",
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


def coarsen_factor(shape: tuple[int, int], max_cells: int) -> int:
    """The smallest integer ``k >= 1`` such that a ``(rows, cols)`` grid coarsened by ``k``
    (``ceil(rows / k) × ceil(cols / k)`` cells) has at most ``max_cells`` cells."""
    rows, cols = int(shape[0]), int(shape[1])
    if max_cells < 1:
        raise ValueError(f"max_cells must be >= 1, got {max_cells!r}")
    k = max(1, math.isqrt(max(rows * cols // max_cells, 1)))
    while k > 1 and (-(-rows // (k - 1))) * (-(-cols // (k - 1))) <= max_cells:
        k -= 1
    while (-(-rows // k)) * (-(-cols // k)) > max_cells:
        k += 1
    return k


def coarsen_grid(grid: OccupancyGrid, factor: int) -> OccupancyGrid:
    """Conservative coarsening: ``factor × factor`` blocks of cells become one cell.

    A coarse cell is blocked when *any* of its fine cells is blocked (occupied or unknown).
    When the map's size is not a multiple of ``factor`` the last coarse row (top) and column
    (right) reach beyond the map; their cells outside the map count as blocked. So the coarse
    free space is a subset of the fine free space: obstacles only grow, and a plan on the
    coarse grid is collision-free on the fine one. The origin (lower-left corner) stays; the
    resolution becomes ``factor × resolution``.

    Parameters
    ----------
    grid : OccupancyGrid
    factor : int
        Cells per coarse cell side, ``>= 1`` (1 returns ``grid``).

    Returns
    -------
    OccupancyGrid
    """
    k = int(factor)
    if k < 1:
        raise ValueError(f"factor must be >= 1, got {factor!r}")
    if k == 1:
        return grid
    rows, cols = grid.shape
    R, C = -(-rows // k), -(-cols // k)
    P = np.ones((R * k, C * k), bool)
    P[:rows, :cols] = grid.blocked
    # np.asarray: ndarray.any(axis=...) is typed as "np.bool_ or array"; here it is the array
    coarse = np.asarray(P.reshape(R, k, C * k).any(axis=1).reshape(R, C, k).any(axis=2))
    del P
    coarse.setflags(write=False)
    return OccupancyGrid(blocked=coarse, resolution=grid.resolution * k, origin=grid.origin,
                         source=grid.source)


def _row_first(B: NDArray[np.bool_]) -> IntArray:
    """Rectangles ``(c0, r0, c1, r1)`` (half-open cell ranges) of ``B``: maximal runs of each
    row, merged vertically with identical runs of the rows above; sorted by ``(r0, r1, c0)``.

    Vectorised: a run continues the rectangle of the row below when the row below has the
    same run ``(c0, c1)`` (found by sorting all runs by ``(c0, c1, row)``). Two rectangles of
    this partition never have equal row spans and touch side by side (in their first row
    both would be runs, but runs are maximal), so no side-by-side merging is left to do.
    """
    rows, cols = B.shape
    if rows == 0 or cols == 0 or not B.any():
        return np.zeros((0, 4), np.intp)
    pad = np.zeros((rows, cols + 2), np.int8)
    pad[:, 1:-1] = B
    d = np.diff(pad, axis=1)  # +1 at run start, -1 one past run end
    ri, rs = np.nonzero(d == 1)
    _, re = np.nonzero(d == -1)  # same row-major order: starts and ends pair up
    del pad, d
    order = np.lexsort((ri, re, rs))
    s_r, s_c0, s_c1 = ri[order], rs[order], re[order]
    cont = np.zeros(len(order), bool)
    cont[1:] = (s_c0[1:] == s_c0[:-1]) & (s_c1[1:] == s_c1[:-1]) & (s_r[1:] == s_r[:-1] + 1)
    first = np.flatnonzero(~cont)
    last = np.append(first[1:], len(order)) - 1
    R = np.column_stack([s_c0[first], s_r[first], s_c1[first], s_r[last] + 1]).astype(np.intp)
    return R[np.lexsort((R[:, 0], R[:, 3], R[:, 1]))]


def _paint(R: IntArray, shape: tuple[int, int], weights: NDArray[np.int64]) -> NDArray[np.int64]:
    """Sum over the rectangles ``R`` of ``weights[k]`` on each cell of rectangle ``k``
    (2-D difference array and prefix sums: linear in cells plus rectangles)."""
    D = np.zeros((shape[0] + 1, shape[1] + 1), np.int64)
    np.add.at(D, (R[:, 1], R[:, 0]), weights)
    np.add.at(D, (R[:, 1], R[:, 2]), -weights)
    np.add.at(D, (R[:, 3], R[:, 0]), -weights)
    np.add.at(D, (R[:, 3], R[:, 2]), weights)
    np.cumsum(D, axis=0, out=D)
    np.cumsum(D, axis=1, out=D)
    return D[: shape[0], : shape[1]]


def _label(R: IntArray, shape: tuple[int, int]) -> tuple[IntArray, IntArray]:
    """Per cell: index of the rectangle of the partition ``R`` holding it (-1: free) and that
    rectangle's area in cells."""
    idx = _paint(R, shape, np.arange(1, len(R) + 1, dtype=np.int64))
    idx -= 1
    area = ((R[:, 2] - R[:, 0]) * (R[:, 3] - R[:, 1])).astype(np.int64)
    return idx, _paint(R, shape, area)


def _cover(B: NDArray[np.bool_], A: IntArray, T: IntArray) -> IntArray:
    """An exact cover of ``B`` (rectangles may overlap) from two partitions: every cell takes
    the larger of its two rectangles, then rectangles covered by the others are dropped
    (smallest first).

    A rectangle with a cell covered once can never be dropped (counts only decrease), so only
    the rectangles covered at least twice everywhere (found with a prefix sum) are visited in
    the greedy order; the result is that of visiting them all."""
    ia, aa = _label(A, B.shape)
    it, at = _label(T, B.shape)
    take_t = B & (at > aa)
    del aa, at
    chosen = np.vstack([A[np.unique(ia[B & ~take_t])], T[np.unique(it[take_t])]])
    del ia, it, take_t
    area = (chosen[:, 2] - chosen[:, 0]) * (chosen[:, 3] - chosen[:, 1])
    chosen = chosen[np.lexsort((chosen[:, 0], chosen[:, 1], area))]
    count = _paint(chosen, B.shape, np.ones(len(chosen), np.int64))
    S = np.zeros((B.shape[0] + 1, B.shape[1] + 1), np.int64)
    S[1:, 1:] = np.cumsum(np.cumsum(count == 1, axis=0), axis=1)
    c0, r0, c1, r1 = chosen.T
    ones = S[r1, c1] - S[r0, c1] - S[r1, c0] + S[r0, c0]
    del S
    keep = np.ones(len(chosen), bool)
    for k in np.flatnonzero(ones == 0).tolist():
        a0, b0, a1, b1 = chosen[k].tolist()
        if count[b0:b1, a0:a1].min() >= 2:
            keep[k] = False
            count[b0:b1, a0:a1] -= 1
    return chosen[keep]


def min_rectangles(blocked: ArrayLike) -> int:
    """A lower bound on the number of rectangles of *any* exact cover of the blocked cells.

    Every convex corner of the blocked region (a grid vertex with exactly one blocked cell of
    its four, or two diagonally opposite ones, which count twice) is a corner of a covering
    rectangle, and a rectangle has four corners: at least ``ceil(convex corners / 4)``.
    Linear in the cells, so a map whose cover would explode (random noise) is refused before
    the cover is made.
    """
    B = np.asarray(blocked, dtype=bool)
    P = np.zeros((B.shape[0] + 2, B.shape[1] + 2), np.uint8)
    P[1:-1, 1:-1] = B
    a, b, c, d = P[:-1, :-1], P[:-1, 1:], P[1:, :-1], P[1:, 1:]
    s = a + b + c + d
    convex = int(np.count_nonzero(s == 1)) + 2 * int(np.count_nonzero((s == 2) & (a == d)))
    return -(-convex // 4)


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
