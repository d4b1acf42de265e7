"""Linear rows of the 4-D slice C-space z = (x, y, w, h) (METHOD.md section 3).

All functions return ``(A, b)`` with unit-normal rows, A of shape (m, 4).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry.hpoly import normalize_rows, readonly
from ..geometry.polygon import halfplanes, support
from ..scenario import Abstraction
from ..tolerance import Tolerance
from .slices import Slice

__all__ = ["clear_row_cache", "cobstacle_rows", "cobstacle_rows_cached", "workspace_rows",
           "shape_rows4", "district_rows", "dedupe_rows"]

FloatArray = NDArray[np.float64]


def dedupe_rows(A: FloatArray, b: FloatArray, *, tol: Tolerance):
    """Merge rows with the same unit normal, keeping the tightest offset (intersection).

    Rows keep the order of their first occurrence.
    """
    if len(A) == 0:
        return A, b
    key = np.round(A / tol.match).astype(np.int64)
    # the first row with the same key, for every row (a few rows: an (r, r) comparison is
    # cheaper than np.unique(axis=0))
    first_of = np.argmax(np.all(key[:, None, :] == key[None, :, :], axis=2), axis=1)
    firsts = np.flatnonzero(first_of == np.arange(len(A)))
    bb = np.full(len(A), np.inf)
    np.minimum.at(bb, first_of, b)
    return A[firsts], bb[firsts]


def cobstacle_rows(
    obstacle: ArrayLike, sl: Slice, clearance: float, *, tol: Tolerance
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


_CO_CACHE: dict[tuple, tuple[FloatArray, FloatArray]] = {}
_CO_CACHE_MAX = 4096


def clear_row_cache() -> None:
    """Forget the memoised C-obstacle rows of :func:`cobstacle_rows_cached` and the district
    rows of :func:`district_rows` (benchmarks call it so that a timed build does not profit
    from an earlier one in the same process)."""
    _CO_CACHE.clear()
    _DISTRICT_CACHE.clear()


def cobstacle_rows_cached(
    obstacle: FloatArray, sl: Slice, clearance: float, *, tol: Tolerance
) -> tuple[FloatArray, FloatArray]:
    """:func:`cobstacle_rows`, memoised in this process on the values of its arguments.

    The same (obstacle, slice) pair is needed by every district near the obstacle; the rows
    are returned read-only, so sharing them is safe. The key holds the obstacle's and the
    slice's numbers themselves (not object identities), so a hit is always the same input.
    """
    V = np.ascontiguousarray(obstacle, dtype=float)
    key = (V.shape, V.tobytes(), sl.index, sl.lo, sl.hi, sl.axes.tobytes(), sl.M.tobytes(),
           float(clearance), tol)
    hit = _CO_CACHE.get(key)
    if hit is None:
        if len(_CO_CACHE) >= _CO_CACHE_MAX:
            _CO_CACHE.clear()
        A, b = cobstacle_rows(V, sl, clearance, tol=tol)
        hit = (readonly(A), readonly(b))
        _CO_CACHE[key] = hit
    return hit


def workspace_rows(
    G: ArrayLike, e: ArrayLike, sl: Slice, clearance: float, *, tol: Tolerance
) -> tuple[FloatArray, FloatArray]:
    """Rows keeping the box inside the convex region ``{G p <= e}`` by ``clearance``:
    ``g.c + h_box(g) <= e - m``."""
    G = np.asarray(G, float)
    q = sl.box_support(G)
    A = np.column_stack([G, q])
    b = np.asarray(e, float) - clearance
    return normalize_rows(A, b, tol=tol)


def shape_rows4(abstraction: Abstraction) -> tuple[FloatArray, FloatArray]:
    """The shape constraints ``H_s s <= K_s`` as rows in z = (x, y, w, h).

    Memoised on the abstraction's value (a frozen dataclass: equal abstractions, equal rows;
    every task of a build needs them); returned read-only.
    """
    return _shape_rows4(abstraction)


@functools.lru_cache(maxsize=64)
def _shape_rows4(abstraction: Abstraction) -> tuple[FloatArray, FloatArray]:
    H, K = abstraction.shape_rows()
    A = np.column_stack([np.zeros((len(H), 2)), H])
    A, b = normalize_rows(A, K)
    return readonly(A), readonly(b)


_DISTRICT_CACHE: dict[tuple, tuple[FloatArray, FloatArray]] = {}


def district_rows(polygon: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The convex district ``D`` (ccw vertices) as rows on the centre: ``c in D``.

    Memoised in this process on the polygon's values (every slice's task of a district needs
    the same rows); returned read-only.
    """
    V = np.ascontiguousarray(polygon, dtype=float)
    key = (V.shape, V.tobytes())
    hit = _DISTRICT_CACHE.get(key)
    if hit is None:
        if len(_DISTRICT_CACHE) >= _CO_CACHE_MAX:
            _DISTRICT_CACHE.clear()
        G, e = halfplanes(V)
        hit = (readonly(np.column_stack([G, np.zeros((len(G), 2))])), readonly(e))
        _DISTRICT_CACHE[key] = hit
    return hit
