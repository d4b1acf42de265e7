"""Linear rows of the 4-D slice C-space z = (x, y, w, h) (METHOD.md section 3).

All functions return ``(A, b)`` with unit-normal rows, A of shape (m, 4).
"""

from __future__ import annotations

import functools
import weakref
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry.hpoly import normalize_rows, readonly
from ..geometry.polygon import halfplanes, support
from ..scenario import Abstraction
from ..tolerance import Tolerance
from .slices import Slice

__all__ = ["clear_row_cache", "cobstacle_rows", "cobstacle_rows_many", "on_clear",
           "SliceRows",
           "workspace_rows", "shape_rows4", "district_rows", "dedupe_rows"]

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


def cobstacle_rows_many(
    obstacles: Sequence[FloatArray], sl: Slice, clearance: float, *, tol: Tolerance
) -> list[tuple[FloatArray, FloatArray]]:
    """:func:`cobstacle_rows` of every obstacle, bit for bit, computed in a few NumPy calls.

    The obstacles are grouped by vertex count and each group's rows are built as stacked
    arrays: the same elementwise operations, the same 2-D products per obstacle (``matmul``
    on a stack runs one product per obstacle, as the single call does) and reductions along
    the same contiguous last axis, so every number equals :func:`cobstacle_rows`' (the tests
    compare them bit for bit). One obstacle at a time costs ~0.2 ms of NumPy overhead; a map
    has thousands of (obstacle, slice) pairs. An obstacle whose rows would need a zero-normal
    row dropped (none: a C-obstacle row has a unit ``u`` part) goes through
    :func:`cobstacle_rows`.

    Returns
    -------
    list of (A, b)
        Read-only, in the order of ``obstacles``.
    """
    out: list[tuple[FloatArray, FloatArray] | None] = [None] * len(obstacles)
    Vs = [np.asarray(o, float) for o in obstacles]
    groups: dict[int, list[int]] = {}
    for i, V in enumerate(Vs):
        groups.setdefault(len(V), []).append(i)
    axes = sl.axes
    for k, ids in groups.items():
        V = np.stack([Vs[i] for i in ids])  # (n, k, 2), C-contiguous like each V
        n = len(ids)
        # halfplanes(V), stacked, written into U's rows after the box axes: the same values
        # as np.roll(V, -1, axis=1) - V (the vertices shifted by one, as np.roll shifts them),
        # np.stack([E[..., 1], -E[..., 0]], axis=-1) and np.linalg.norm(N, axis=-1) (the
        # square root of the two squares' sum, which is what its reduction over two numbers
        # adds), in fewer NumPy calls
        E = np.concatenate([V[:, 1:], V[:, :1]], axis=1) - V
        U = np.empty((n, k + 4, 2))  # (n, k + 4, 2): r1, r2, -r1, -r2, edge normals
        U[:, :2] = axes
        U[:, 2:4] = -axes
        N = U[:, 4:]
        N[..., 0] = E[..., 1]
        N[..., 1] = -E[..., 0]
        N /= np.sqrt(N[..., 0] * N[..., 0] + N[..., 1] * N[..., 1])[..., None]
        hB = np.max(U @ V.transpose(0, 2, 1), axis=2)  # support(V, U)
        q = np.abs(U @ axes.T) @ sl.M  # sl.box_support(U)
        A = np.concatenate([U, -q], axis=2)
        b = hB + clearance
        # normalize_rows. np.linalg.norm(A, axis=2) is sqrt(add.reduce(A * A, axis=2)), which
        # sums the 4 squares left to right: written out, the same sum without the reduction's
        # per-row set-up (a third of this function on a map)
        S = A * A
        nr = np.sqrt(((S[..., 0] + S[..., 1]) + S[..., 2]) + S[..., 3])
        zero = (nr <= tol.match).any(axis=1).tolist()
        A = A / nr[..., None]
        b = b / nr
        # dedupe_rows per obstacle: the first row with the same key, kept with the least b
        # (the class minimum; min is exact in any order). The key equality of all row pairs
        # component by component: the same booleans as np.all over a 4-D comparison
        key = np.round(A / tol.match).astype(np.int64)
        m = A.shape[1]
        eq = key[:, :, None, 0] == key[:, None, :, 0]
        for c in range(1, 4):
            eq &= key[:, :, None, c] == key[:, None, :, c]
        first = np.argmax(eq, axis=2) == np.arange(m)
        bb = np.where(eq, b[:, None, :], np.inf).min(axis=2)
        Ak = A[first]
        bk = bb[first]
        Ak.setflags(write=False)
        bk.setflags(write=False)
        ends = np.cumsum(first.sum(axis=1)).tolist()
        lo = 0
        for j, i in enumerate(ids):
            hi = ends[j]
            if zero[j]:
                Aj, bj = cobstacle_rows(Vs[i], sl, clearance, tol=tol)
                out[i] = (readonly(Aj), readonly(bj))
            else:
                out[i] = (Ak[lo:hi], bk[lo:hi])
            lo = hi
    return out  # type: ignore[return-value]  # every slot is filled above


def clear_row_cache() -> None:
    """Forget the memoised district rows of :func:`district_rows`, the C-obstacle and
    workspace rows held by every live :class:`SliceRows`, and every memo registered with
    :func:`on_clear` (the build inputs of :func:`corral.cspace.build.build_inputs`)
    (benchmarks call it so that a timed build does not profit from an earlier one in the
    same process)."""
    _DISTRICT_CACHE.clear()
    for store in list(_STORES):
        store.clear()
    for clear in _CLEARERS:
        clear()


_CLEARERS: list[Callable[[], None]] = []


def on_clear(clear: Callable[[], None]) -> None:
    """Have :func:`clear_row_cache` call ``clear`` too (a memo of a higher module: this one
    cannot import it)."""
    if clear not in _CLEARERS:
        _CLEARERS.append(clear)



class SliceRows:
    """One build's C-obstacle and workspace rows per slice, memoised in this process.

    Every district of a slice needs the rows of the obstacles near it at that slice; a
    store computes them with :func:`cobstacle_rows_many` (a batch per slice, or per task)
    and hands the same read-only arrays to each later task. It belongs to one build's inputs
    (fixed obstacles, clearance and tolerance), so it is keyed on the slice and obstacle
    indices alone. Pickling it (to send it to worker processes) drops the rows: each worker
    fills its own.

    Parameters
    ----------
    obstacles : sequence of (k, 2) ndarray
        The build's convex obstacle pieces.
    clearance : float
        m.
    tol : Tolerance
    prefetch : (n,) int ndarray, optional
        Obstacle indices whose rows the first task of a slice computes together (a full
        build: every obstacle relevant to some district). ``None``: only the task's own
        missing ones (a lazy build needs few tasks).
    """

    def __init__(self, obstacles: Sequence[FloatArray], clearance: float, *, tol: Tolerance,
                 prefetch: NDArray[np.intp] | None = None) -> None:
        self.obstacles = obstacles
        self.clearance = float(clearance)
        self.tol = tol
        self.prefetch = None if prefetch is None else [int(i) for i in prefetch]
        self._co: dict[int, dict[int, tuple[FloatArray, FloatArray]]] = {}
        self._ws: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._box: dict[int, tuple[FloatArray, FloatArray]] = {}
        #: the build's base pieces keyed on their rows' bytes (filled by the build: tasks of
        #: mirror-image slices can have bit-identical base rows, hence the same piece)
        self.bases: dict[bytes, Any] = {}
        _STORES.add(self)

    def clear(self) -> None:
        """Forget every memoised row."""
        self._co = {}
        self._ws = {}
        self._box = {}
        self.bases = {}

    def __getstate__(self) -> dict:
        return {"obstacles": self.obstacles, "clearance": self.clearance, "tol": self.tol,
                "prefetch": self.prefetch, "_co": {}, "_ws": {}, "_box": {}, "bases": {}}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        _STORES.add(self)

    def cobstacles(self, sl: Slice, ids: Sequence[int] | NDArray[np.intp]
                   ) -> list[tuple[FloatArray, FloatArray]]:
        """:func:`cobstacle_rows` of the obstacles ``ids`` at slice ``sl``, in that order."""
        have = self._co.setdefault(sl.index, {})
        want = [int(i) for i in ids]
        missing = [i for i in want if i not in have]
        if missing:
            if self.prefetch is not None and not have:
                extra = set(missing)
                missing += [i for i in self.prefetch if i not in extra]
            rows = cobstacle_rows_many([self.obstacles[i] for i in missing], sl,
                                       self.clearance, tol=self.tol)
            have.update(zip(missing, rows, strict=True))
        return [have[i] for i in want]

    def workspace(self, sl: Slice, G: FloatArray, e: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:func:`workspace_rows` of the hull ``{G p <= e}`` at slice ``sl`` (one hull per
        build), read-only."""
        hit = self._ws.get(sl.index)
        if hit is None:
            A, b = workspace_rows(G, e, sl, self.clearance, tol=self.tol)
            hit = (readonly(A), readonly(b))
            self._ws[sl.index] = hit
        return hit

    def box(self, sl: Slice, abstraction: Abstraction, G: FloatArray, e: FloatArray
            ) -> tuple[FloatArray, FloatArray]:
        """The rows every task of slice ``sl`` shares: :func:`shape_rows4` of the build's
        abstraction, then :meth:`workspace` of its hull ``{G p <= e}``, stacked, read-only."""
        hit = self._box.get(sl.index)
        if hit is None:
            As, bs = shape_rows4(abstraction)
            Aw, bw = self.workspace(sl, G, e)
            hit = (readonly(np.vstack([As, Aw])), readonly(np.concatenate([bs, bw])))
            self._box[sl.index] = hit
        return hit


_STORES: weakref.WeakSet[SliceRows] = weakref.WeakSet()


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
_DISTRICT_CACHE_MAX = 4096


def district_rows(polygon: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The convex district ``D`` (ccw vertices) as rows on the centre: ``c in D``.

    Memoised in this process on the polygon's values (every slice's task of a district needs
    the same rows); returned read-only.
    """
    V = np.ascontiguousarray(polygon, dtype=float)
    key = (V.shape, V.tobytes())
    hit = _DISTRICT_CACHE.get(key)
    if hit is None:
        if len(_DISTRICT_CACHE) >= _DISTRICT_CACHE_MAX:
            _DISTRICT_CACHE.clear()
        G, e = halfplanes(V)  # new arrays, frozen in place
        A = np.zeros((len(G), 4))  # the rows [G, 0, 0]
        A[:, :2] = G
        A.setflags(write=False)
        e.setflags(write=False)
        hit = (A, e)
        _DISTRICT_CACHE[key] = hit
    return hit
