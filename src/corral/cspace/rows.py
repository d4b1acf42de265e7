"""Linear rows of the 4-D slice C-space z = (x, y, w, h) (METHOD.md section 3).

All functions return ``(A, b)`` with unit-normal rows, A of shape (m, 4).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry.hpoly import normalize_rows
from ..geometry.polygon import halfplanes, support
from ..scenario import Abstraction
from ..tolerance import DEFAULT_TOL, Tolerance
from .slices import Slice

__all__ = ["cobstacle_rows", "workspace_rows", "shape_rows4", "district_rows", "dedupe_rows"]

FloatArray = NDArray[np.float64]


def dedupe_rows(A: FloatArray, b: FloatArray, *, tol: Tolerance = DEFAULT_TOL):
    """Merge rows with the same unit normal, keeping the tightest offset (intersection)."""
    if len(A) == 0:
        return A, b
    key = np.round(A / tol.match).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    n = inv.max() + 1
    bb = np.full(n, np.inf)
    np.minimum.at(bb, inv, b)
    first = np.full(n, -1)
    for i in range(len(A) - 1, -1, -1):
        first[inv[i]] = i
    order = np.sort(first)
    return A[order], bb[inv[order]]


def cobstacle_rows(
    obstacle: ArrayLike, sl: Slice, clearance: float, *, tol: Tolerance = DEFAULT_TOL
) -> tuple[FloatArray, FloatArray]:
    """Rows of the C-obstacle CO_k(B) of a convex obstacle for slice ``sl``.

    CO_k(B) = { z : u.c - h_box(u) <= h_B(u) + m  for u in {±r1, ±r2} ∪ {n_i} }.

    Parameters
    ----------
    obstacle : (k, 2) array_like
        Convex obstacle, counter-clockwise vertices, m.
    sl : Slice
    clearance : float
        m, the margin m >= 0.

    Returns
    -------
    A : (r, 4) ndarray, b : (r,) ndarray
        r <= k + 4 rows (parallel duplicates merged).
    """
    V = np.asarray(obstacle, float)
    N, _ = halfplanes(V)
    U = np.vstack([sl.axes, -sl.axes, N])
    hB = support(V, U)
    q = sl.box_support(U)
    A = np.column_stack([U, -q])
    b = hB + clearance
    A, b = normalize_rows(A, b, tol=tol)
    return dedupe_rows(A, b, tol=tol)


def workspace_rows(
    G: ArrayLike, e: ArrayLike, sl: Slice, clearance: float, *, tol: Tolerance = DEFAULT_TOL
) -> tuple[FloatArray, FloatArray]:
    """Rows keeping the box inside the convex region ``{G p <= e}`` by ``clearance``:
    ``g.c + h_box(g) <= e - m``."""
    G = np.asarray(G, float)
    q = sl.box_support(G)
    A = np.column_stack([G, q])
    b = np.asarray(e, float) - clearance
    return normalize_rows(A, b, tol=tol)


def shape_rows4(abstraction: Abstraction) -> tuple[FloatArray, FloatArray]:
    """The shape constraints ``H_s s <= K_s`` as rows in z = (x, y, w, h)."""
    H, K = abstraction.shape_rows()
    A = np.column_stack([np.zeros((len(H), 2)), H])
    return normalize_rows(A, K)


def district_rows(polygon: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The convex district ``D`` (ccw vertices) as rows on the centre: ``c in D``."""
    G, e = halfplanes(np.asarray(polygon, float))
    return np.column_stack([G, np.zeros((len(G), 2))]), e
