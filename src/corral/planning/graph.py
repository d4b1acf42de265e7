"""The cell adjacency graph with exact exit regions (METHOD.md section 5).

Edges:

- lateral: cells P, Q of one slice whose intersection is 3-dimensional. Such an intersection
  lies in a hyperplane that is a facet hyperplane of both (two convex sets with disjoint
  interiors meet only inside a separating hyperplane), so candidates are the pairs of facet
  rows with opposite normals and offsets; a linear programme inside the hyperplane confirms
  the intersection is 3-D. Exit region ``E = (P ∩ Q) × Θ^k``.
- rotational: P in slice k, P' in slice k+1 (wrapping) with a 4-D intersection. Exit region
  ``E = (P ∩ P') × {θ_shared}``.

Facets of neighbours need not match: every edge carries its own exit region.

The build is one task per slice and kind (lateral edges of slice k, rotational edges k → k+1),
run by any executor of :mod:`corral.cspace.parallel` (a serial build runs them all in one
go, :func:`_all_slices`: two kernel calls in all). In a task, candidate pairs are found
vectorised (touching bounding boxes, then opposite facet rows, matched by sorting the rows'
projections, for lateral pairs; overlapping boxes for rotational ones; an R-tree proposes the
box pairs on big slices), their regions' rows are gathered with one index array, and every
candidate's Chebyshev LP is solved by the compiled kernel of :mod:`corral.geometry.smalllp`
(~2 µs each, so it decides every pair: the vertex tests that used to spare HiGHS LPs now cost
more than the LPs, and a test of the two cells' boxes against each other's rows, exact but
rejecting under a third of the non-edges, cost more than the LPs it spared). Each LP is its
own block, so a region's centre depends on that region alone: every executor, a lazy build
and a full build give it the same bits.

A lazy build's calls (:func:`lateral_edges`, :func:`rotational_edges`, a few dozen cells
each) run one compiled kernel call each instead (``smalllp.lateral_regions``,
``rotational_regions``: the same candidates, rows, balls and edge test, operation for
operation, so the same bits as the NumPy path; tests/test_graph_kernel.py compares them):
as NumPy, each call was ~100 array operations on a few rows, ~0.5 ms whatever its size. There
a lateral pair that two opposite row pairs prove thinner than ``min_radius / 4`` skips its LP
(no edge either way: most non-edges of a lazy task touch along a 2-D face). Every region's
ball, in both builds, is set up, solved and judged by one kernel (``smalllp.exit_balls``'s
arithmetic), so the two share every bit on any machine. :func:`lateral_batch` and
:func:`rotational_batch` give a call's edges as flat arrays (:class:`EdgeBatch`), and
:func:`batch_table` a lazy graph's :class:`EdgeTable` of them, without a Python object per
edge.
"""

from __future__ import annotations

import dataclasses
import logging
import operator
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property, partial
from operator import attrgetter
from typing import Literal, Protocol, overload

import numpy as np
import shapely
from numpy.typing import NDArray

from ..cspace.build import Cell, CSpace
from ..cspace.parallel import AutoExecutor, Executor, SerialExecutor, make_executor
from ..cspace.slices import Slice
from ..geometry import smalllp  # the C kernels (called as smalllp.<name>)
from ..geometry.hpoly import LP_DECISION_GUARD_REL, chebyshev_ball, readonly
from ..table import ranges, split
from ..tolerance import Tolerance, opposite_rows

__all__ = ["ExitRegion", "Edge", "EdgeTable", "EdgeBatch", "CellGraph", "CellSource",
           "build_graph", "edge_arrays", "lateral_edges", "rotational_edges", "lateral_batch",
           "rotational_batch", "batch_table"]

log = logging.getLogger(__name__)


#: Half-width (× ``tol.min_radius``, dimensionless) of the band around ``tol.min_radius`` in
#: which an exit region's radius is HiGHS's and not the small-LP kernel's (capped by
#: ``hpoly.LP_DECISION_GUARD_REL``); below 1 so that the band leaves out the touching pairs
#: (radius 0), thousands per slice, which both solvers put far below ``min_radius``. Wider
#: than the kernel's certificate (1e-10 relative) and HiGHS' accuracy on these LPs.
DECISION_BAND = 0.5

#: A unit vector of generic direction in the rows' space ``(a, b / L)``: the candidate test of
#: :func:`_lateral_pairs` compares the rows' projections on it first (any unit vector keeps
#: every opposite pair; one with no zero or repeated component also separates axis-aligned
#: rows, which share most single coordinates on a grid map).
_PROJECTION = np.sqrt([2.0, 3.0, 5.0, 7.0, 11.0]) / np.sqrt(28.0)

#: Row pairs compared per chunk by :func:`_lateral_pairs` (memory, not geometry).
OPPOSITE_CHUNK = 1 << 18

#: A kernel centre of an exit region (an edge) must satisfy the region's rows, and lie on its
#: hyperplane, within this share of ``tol.feas``, or HiGHS computes it: the kernel certifies
#: ``M x <= b`` to ``smalllp.CERT_FEAS_REL × max(1, max |b|)``, which on scenes with large row
#: offsets exceeds ``tol.feas`` (scaled to the boundary), and the feedback plan requires the
#: centre inside its cell and region within ``tol.feas``.
CENTER_FEAS_SHARE = 0.1

#: Largest number of box pairs :func:`_box_pairs` compares all at once (above it, an R-tree
#: proposes the pairs first; the same pairs either way). Work, not geometry.
ALL_PAIRS_MAX = 1 << 16
#: Cells per group of slices whose tasks a serial :func:`build_graph` runs in one go
#: (:func:`_all_slices`; a slice with more is a group of its own). Memory, not geometry: the
#: paper's 422 cells, a cluttered room's 2 868 are one group (two kernel calls in all); a
#: city map's 18 596 are six, ~60 MiB less at once than in one group.
GROUP_CELLS = 4096

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ExitRegion:
    """The exact region through which one cell is left for a neighbour.

    Attributes
    ----------
    kind : {"lateral", "rotational"}
    A, b : ndarray
        Rows in z = (x, y, w, h) of ``P ∩ Q`` (for lateral edges without the two rows of the
        shared hyperplane, which ``normal``/``offset`` give).
    normal : (4,) ndarray or None
        Lateral: unit normal of the shared hyperplane, pointing out of the edge's ``u`` cell.
    offset : float
        Lateral: ``normal . z = offset`` on the hyperplane.
    theta : tuple of float
        Lateral: the slice ``(lo, hi)``; rotational: ``(θ, θ)``, the shared slice border
        (rad, as the upper border of the lower slice, in ``[offset, offset + 2π]``).
    center : (5,) ndarray
        ``(x, y, θ, w, h)``: Chebyshev centre of the region in (x, y, w, h) (inside the
        hyperplane for lateral edges) and the middle of its θ range.
    radius : float
        Chebyshev radius of the 4-D part inside its affine hull, m.
    """

    kind: Literal["lateral", "rotational"]
    A: FloatArray
    b: FloatArray
    normal: FloatArray | None
    offset: float
    theta: tuple[float, float]
    center: FloatArray
    radius: float

    def contains(self, z5: FloatArray, *, tol) -> bool:
        """Whether ``(x, y, θ, w, h)`` lies in the region (θ compared without wrapping)."""
        z = np.asarray(z5, float)
        z4 = z[[0, 1, 3, 4]]
        ok = bool(np.all(self.A @ z4 <= self.b + tol.feas))
        if self.normal is not None:
            ok &= abs(float(self.normal @ z4) - self.offset) <= tol.feas
        ok &= self.theta[0] - tol.angle <= z[2] <= self.theta[1] + tol.angle
        return ok


@dataclass(frozen=True, eq=False)
class Edge:
    """An undirected edge between cells ``u < v`` with its exit region."""

    index: int
    u: int
    v: int
    kind: Literal["lateral", "rotational"]
    region: ExitRegion


def _kept(x: NDArray, dtype: type = np.float64) -> NDArray:
    """``x`` itself when nothing can write to it (a read-only, C-contiguous array of ``dtype``
    owning its data, as :func:`_table` makes them), else a read-only copy
    (:func:`~corral.geometry.hpoly.readonly`): copying a city map's 40 MiB of region rows
    again was a tenth of its graph build."""
    if (isinstance(x, np.ndarray) and x.dtype == dtype and x.base is None
            and x.flags.c_contiguous and not x.flags.writeable):
        return x
    return readonly(x, dtype=dtype)


class EdgeTable(Sequence[Edge]):
    """The edges of a graph as flat arrays; an :class:`Edge` (with its :class:`ExitRegion`,
    read-only views of these arrays) is made on first access and then kept.

    A full build's graph holds tens of thousands of edges (104 204 on a 65 × 81 city map);
    as Python objects they cost ~0.7 kB and ~10 µs each, while Dijkstra, the components and
    the edge look-ups need only ``u``, ``v`` and ``lateral``, and the feedback plan the
    regions of one successor edge per cell.

    Attributes (all read-only arrays)
    ----------
    u, v : (m,) int ndarray
        The cells, ``u < v``.
    lateral : (m,) bool ndarray
        Lateral (else rotational).
    rows : (m + 1,) int ndarray
        Edge t's region has rows ``A[rows[t]:rows[t + 1]]`` (and ``b``).
    A, b : ndarray
        The regions' rows, (R, 4) and (R,).
    normal, offset : (m, 4), (m,) ndarray
        Lateral: the hyperplane; NaN rows (normal) and 0 (offset) for rotational edges.
    theta : (m, 2) ndarray
    center : (m, 5) ndarray
    radius : (m,) ndarray
    """

    def __init__(self, u: NDArray[np.intp], v: NDArray[np.intp], lateral: NDArray[np.bool_],
                 rows: NDArray[np.intp], A: FloatArray, b: FloatArray, normal: FloatArray,
                 offset: FloatArray, theta: FloatArray, center: FloatArray,
                 radius: FloatArray) -> None:
        self.u, self.v = _kept(u, np.intp), _kept(v, np.intp)
        self.lateral = _kept(lateral, np.bool_)
        self.rows = _kept(rows, np.intp)
        self.A, self.b = _kept(A), _kept(b)
        self.normal, self.offset = _kept(normal), _kept(offset)
        self.theta, self.center, self.radius = _kept(theta), _kept(center), _kept(radius)
        self._made: list[Edge | None] = [None] * len(self.u)

    def __len__(self) -> int:
        return len(self._made)

    def _make(self, i: int) -> Edge:
        lo, hi = int(self.rows[i]), int(self.rows[i + 1])
        th = (float(self.theta[i, 0]), float(self.theta[i, 1]))
        if self.lateral[i]:
            reg = ExitRegion("lateral", self.A[lo:hi], self.b[lo:hi], self.normal[i],
                             float(self.offset[i]), th, self.center[i], float(self.radius[i]))
        else:
            reg = ExitRegion("rotational", self.A[lo:hi], self.b[lo:hi], None, 0.0, th,
                             self.center[i], float(self.radius[i]))
        e = Edge(i, int(self.u[i]), int(self.v[i]), reg.kind, reg)
        self._made[i] = e
        return e

    @overload
    def __getitem__(self, i: int) -> Edge: ...

    @overload
    def __getitem__(self, i: slice) -> tuple[Edge, ...]: ...

    def __getitem__(self, i: int | slice) -> Edge | tuple[Edge, ...]:
        if isinstance(i, slice):
            return tuple(self[j] for j in range(*i.indices(len(self))))
        i = operator.index(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError("edge index out of range")
        e = self._made[i]
        return e if e is not None else self._make(i)

    def __iter__(self) -> Iterator[Edge]:
        for i in range(len(self)):
            yield self[i]

    def __reduce__(self):
        return (EdgeTable, (self.u, self.v, self.lateral, self.rows, self.A, self.b,
                            self.normal, self.offset, self.theta, self.center, self.radius))


def edge_arrays(graph: CellGraph) -> tuple[NDArray[np.intp], NDArray[np.intp],
                                           NDArray[np.bool_]]:
    """``(u, v, lateral)`` of the graph's edges in ``graph.edges`` order: the table's arrays,
    or read off the :class:`Edge` objects of a tuple (a lazy or a loaded graph)."""
    E = graph.edges
    if isinstance(E, EdgeTable):
        return E.u, E.v, E.lateral
    m = len(E)
    u = np.fromiter((e.u for e in E), np.intp, m)
    v = np.fromiter((e.v for e in E), np.intp, m)
    lat = np.fromiter((e.kind == "lateral" for e in E), bool, m)
    return u, v, lat


@dataclass(frozen=True, eq=False)
class CellGraph:
    """Cells (from a :class:`CSpace`) and their edges (a tuple of :class:`Edge`, or an
    :class:`EdgeTable` from :func:`build_graph`; edge ``i`` is ``edges[i]``, index ``i``)."""

    cspace: CSpace
    edges: Sequence[Edge]
    build_seconds: float = 0.0

    @property
    def num_cells(self) -> int:
        return len(self.cspace.cells)

    @cached_property
    def _arrays(self) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.bool_]]:
        return edge_arrays(self)

    @cached_property
    def _pair_keys(self) -> tuple[NDArray[np.int64], NDArray[np.intp]]:
        """Sorted keys ``u * n + v`` of the edges and the edge of each key (the last of
        equal keys, as a dict made in edge order keeps)."""
        u, v, _ = self._arrays
        key = u.astype(np.int64) * max(self.num_cells, 1) + v
        order = np.argsort(key, kind="stable")
        k = key[order]
        last = np.ones(len(k), bool)
        last[:-1] = k[1:] != k[:-1]
        return k[last], order[last]

    def _find(self, a: int, b: int) -> int:
        """Index of the edge between ``a`` and ``b``, or -1."""
        lo, hi = min(a, b), max(a, b)
        keys, idx = self._pair_keys
        key = lo * max(self.num_cells, 1) + hi
        t = int(np.searchsorted(keys, key))
        return int(idx[t]) if t < len(keys) and keys[t] == key and 0 <= lo else -1

    @cached_property
    def neighbors(self) -> tuple[tuple[int, ...], ...]:
        u, v, _ = self._arrays
        src = np.concatenate([u, v])
        dst = np.concatenate([v, u])
        order = np.lexsort((dst, src))
        src, dst = src[order], dst[order]
        cut = np.searchsorted(src, np.arange(self.num_cells + 1))
        d = dst.tolist()
        return tuple(tuple(d[cut[i]:cut[i + 1]]) for i in range(self.num_cells))

    def edge(self, a: int, b: int) -> Edge:
        """The edge between cells ``a`` and ``b`` (either order); KeyError when none."""
        i = self._find(a, b)
        if i < 0:
            raise KeyError((min(a, b), max(a, b)))
        return self.edges[i]

    def has_edge(self, a: int, b: int) -> bool:
        return self._find(a, b) >= 0

    @cached_property
    def components(self) -> NDArray[np.intp]:
        """Connected-component label of every cell (labels in order of first cell)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = self.num_cells
        u, v, _ = self._arrays
        M = coo_matrix((np.ones(len(u)), (u, v)), shape=(n, n))
        _, lab = connected_components(M, directed=False)
        # relabel by first occurrence for determinism
        _, first = np.unique(lab, return_index=True)
        order = np.argsort(first)
        remap = np.empty_like(order)
        remap[order] = np.arange(len(order))
        return readonly(remap[lab], dtype=np.intp)


class CellSource(Protocol):
    """What the edge finders read of a C-space: a :class:`CSpace`, or the cells built so far
    of :mod:`corral.planning.lazy`."""

    @property
    def cells(self) -> Sequence[Cell]: ...

    @property
    def slices(self) -> Sequence[Slice]: ...

    @property
    def tol(self) -> Tolerance: ...


@dataclass(frozen=True, eq=False)
class _Stack:
    """Rows of some cells stacked into flat arrays (one slice's worth, or two).

    ``A[off[t]:off[t] + nrows[t]]`` are the rows of the t-th cell of the ids it was made of,
    likewise ``b``. Gathering from these
    flat arrays with integer indices replaces per-cell and per-pair Python loops (the values
    are copied, never recomputed, so every result is bit-identical to a loop over the cells).
    """

    A: FloatArray
    b: FloatArray
    off: NDArray[np.intp]
    nrows: NDArray[np.intp]


def _stack(cs: CellSource, ids: list[int]) -> _Stack:
    """The :class:`_Stack` of cells ``ids`` (not empty)."""
    cells = [cs.cells[i] for i in ids]
    nrows = np.array([len(c.b) for c in cells], np.intp)
    return _Stack(np.concatenate([c.A for c in cells]), np.concatenate([c.b for c in cells]),
                  np.cumsum(nrows) - nrows, nrows)


@dataclass(frozen=True, eq=False)
class _CellArrays:
    """Every cell's rows (a :class:`_Stack` of the ids ``0..n-1``), bounding box and index,
    made once per build: a task gathers its cells' from these arrays with index arrays
    instead of visiting its cells one by one (with a forked pool the workers inherit them)."""

    st: _Stack
    lo: FloatArray
    hi: FloatArray
    index: NDArray[np.intp]

    def stack(self, ids: list[int]) -> _Stack:
        """``_stack(cs, ids)``: the same values (copied, never recomputed)."""
        at = np.asarray(ids, np.intp)
        nrows = self.st.nrows[at]
        src = ranges(self.st.off[at], nrows)
        return _Stack(self.st.A[src], self.st.b[src], np.cumsum(nrows) - nrows, nrows)

    def bboxes(self, ids: list[int]) -> tuple[FloatArray, FloatArray]:
        """``_bboxes(cs, ids)``."""
        at = np.asarray(ids, np.intp)
        return self.lo[at], self.hi[at]

    def geoms(self, ids: list[int], pad: float = 0.0) -> NDArray[np.object_]:
        """The (x, y) extents of cells ``ids`` grown by ``pad`` as shapely boxes (the boxes
        :func:`_box_pairs` gives its R-tree), made for all cells on first use per ``pad``
        and kept: a city map's tasks made the same boxes up to three times each."""
        made = self.__dict__.setdefault("_geoms", {})  # a cache beside the frozen fields
        if pad not in made:
            lo, hi = self.lo, self.hi
            made[pad] = shapely.box(lo[:, 0] - pad, lo[:, 1] - pad, hi[:, 0] + pad,
                                    hi[:, 1] + pad)
        return made[pad][np.asarray(ids, np.intp)]


def _geoms_of(pre: _CellArrays, ids_a: list[int], ids_b: list[int], pad_a: float = 0.0
              ) -> tuple[NDArray[np.object_], NDArray[np.object_]]:
    """The boxes of cells ``ids_a`` grown by ``pad_a`` and those of ``ids_b``
    (:meth:`_CellArrays.geoms`; ``geoms`` of :func:`_box_pairs`)."""
    return pre.geoms(ids_a, pad_a), pre.geoms(ids_b)


def _cell_arrays(cs: CellSource) -> _CellArrays:
    """The :class:`_CellArrays` of all cells of ``cs``: ``_stack`` and ``_bboxes`` of all ids
    (the same concatenations and reductions), the cells' fields read with ``map`` (a city
    map's 18 596 cells: a fifth faster than the two functions' generator loops)."""
    cells = cs.cells
    n = len(cells)
    if n == 0:
        z = np.zeros(0, np.intp)
        return _CellArrays(_Stack(np.zeros((0, 4)), np.zeros(0), z, z), np.zeros((0, 4)),
                           np.zeros((0, 4)), z)
    bs = list(map(attrgetter("b"), cells))
    nrows = np.fromiter(map(len, bs), np.intp, n)
    st = _Stack(np.concatenate(list(map(attrgetter("A"), cells))), np.concatenate(bs),
                np.cumsum(nrows) - nrows, nrows)
    lo, hi = _vertex_boxes(list(map(attrgetter("vertices"), cells)))
    return _CellArrays(st, lo, hi, np.fromiter(map(attrgetter("index"), cells), np.intp, n))


def _exit_balls(A: FloatArray, b: FloatArray, rlen: NDArray[np.intp],
                N: FloatArray | None = None, off: FloatArray | None = None, *,
                decide_at: float = 0.0, feas: float) -> tuple[FloatArray, FloatArray]:
    """:func:`_exit_balls_checked` without the centres' violations."""
    C, R, _ = _exit_balls_checked(A, b, rlen, N, off, decide_at=decide_at, feas=feas)
    return C, R


def _highs_ball(A: FloatArray, b: FloatArray, rows: NDArray[np.intp], N: FloatArray | None,
               off: FloatArray | None, t: int) -> tuple[FloatArray | float, float]:
    """Region t's Chebyshev ball by HiGHS (rows ``rows[t]:rows[t + 1]`` of ``A``, ``b``; in
    the hyperplane ``N[t] z = off[t]`` when ``N`` is given): ``(centre, radius)``, or
    ``(nan, -inf)`` when it has none (the compiled kernels leave these regions to it)."""
    mine = slice(int(rows[t]), int(rows[t + 1]))
    if N is None:
        c, r = chebyshev_ball(A[mine], b[mine])
    else:
        assert off is not None  # given with N
        c, r = chebyshev_ball(A[mine], b[mine], A_eq=N[t][None, :], b_eq=[float(off[t])])
    return (c, r) if c is not None else (np.nan, -np.inf)


def _exit_balls_checked(A: FloatArray, b: FloatArray, rlen: NDArray[np.intp],
                        N: FloatArray | None = None, off: FloatArray | None = None, *,
                        decide_at: float = 0.0, feas: float
                        ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Chebyshev balls of many exit regions at once: region t is the ``rlen[t]`` rows of
    ``A``, ``b`` after those of the regions before it, inside the hyperplane
    ``N[t] . z = off[t]`` when ``N`` is given (lateral), else in R^4 (rotational).

    One call of the compiled kernel ``smalllp.exit_balls`` for all regions (the small-LP
    kernel of :func:`corral.geometry.smalllp.solve_max_last` on each region's rows, built and
    judged there: hand-written because as NumPy the set-up and the tests were a third of a
    city map's graph build; the same operations as the NumPy code it replaced, in NumPy's
    order, tests/test_graph_kernel.py keeps that code as its reference), each an independent
    block: a region's ball depends on that region's rows only, not on which or how many
    regions are solved with it, so a lazy build, a full build and any executor give it the
    same bits. A block goes to HiGHS, alone
    (:func:`~corral.geometry.hpoly.chebyshev_ball`, again a function of the region only), when
    the kernel cannot certify it or when its radius lies within the smaller of
    :data:`~corral.geometry.hpoly.LP_DECISION_GUARD_REL` × ``max(1, max |b|)`` and
    :data:`DECISION_BAND` × ``decide_at`` of ``decide_at`` (m, the radius the caller compares
    with): every decision ``r > decide_at`` is then HiGHS's wherever the two solvers could
    disagree. (No band around 0: the graph decides nothing there, an empty region and a
    touching one are both no edge.) A region thicker than ``decide_at`` whose kernel centre
    violates one of its rows, or leaves its hyperplane, by more than
    :data:`CENTER_FEAS_SHARE` × ``feas`` (m, ``tol.feas``) goes to HiGHS too. Inside a hyperplane
    the radius is measured in it: the rows' normals projected onto it, and the hyperplane as
    the two rows ``N . z <= off``, ``-N . z <= -off``.

    Returns
    -------
    centers : (n, 4) ndarray
        NaN rows for empty regions.
    radii : (n,) ndarray
        Negative (or ``-inf``) for empty regions, about 0 for lower-dimensional ones.
    violations : (n,) ndarray
        :func:`_centre_violation` of the returned centres (m), so that the caller's test of an
        edge's centre does not compute it again.
    """
    n = len(rlen)
    if n == 0:
        return np.zeros((0, 4)), np.zeros(0), np.zeros(0)
    rows = np.zeros(n + 1, np.int64)
    np.cumsum(rlen, out=rows[1:])
    X, ok, worst = np.empty((n, 5)), np.empty(n, np.bool_), np.empty(n)
    if N is not None:
        assert off is not None  # given with N
        N, off = np.ascontiguousarray(N, np.float64), np.ascontiguousarray(off, np.float64)
    smalllp.exit_balls(np.ascontiguousarray(A, np.float64), np.ascontiguousarray(b, np.float64),
                       rows, N, off, (feas, 1.0, 0.0, decide_at, LP_DECISION_GUARD_REL,
                                      DECISION_BAND * decide_at, CENTER_FEAS_SHARE * feas),
                       X, ok, worst)
    C, R = X[:, :4], X[:, 4]
    redo = np.flatnonzero(~ok)
    for t in redo.tolist():
        C[t], R[t] = _highs_ball(A, b, rows, N, off, t)
    if len(redo):  # the new centres' violations (a region's value depends on it alone)
        src = ranges(rows[redo], rlen[redo])
        worst[redo] = _centre_violation(A[src], b[src], rlen[redo], C[redo],
                                        None if N is None else N[redo],
                                        None if off is None else off[redo])
    return C, R, worst


def _is_edge(R: FloatArray, worst: FloatArray, tol: Tolerance) -> NDArray[np.bool_]:
    """Which exit balls make an edge: thicker than ``min_radius``, the centre inside its
    region within ``tol.feas`` (two facets 1e-9 apart pass the opposite-rows test, yet leave
    no common point)."""
    return (R > tol.min_radius) & (worst <= tol.feas)


def _centres5(C: FloatArray, theta: float) -> FloatArray:
    """Exit-region centres (k, 5) from the kernel's (k, 4) centres in z = (x, y, w, h) and
    the region's θ (rad)."""
    return np.column_stack([C[:, 0], C[:, 1], np.full(len(C), theta), C[:, 2], C[:, 3]])


def _centre_violation(A: FloatArray, b: FloatArray, rlen: NDArray[np.intp], C: FloatArray,
                      N: FloatArray | None = None, off: FloatArray | None = None
                      ) -> FloatArray:
    """(n,) largest violation (m) by centre ``C[t]`` of region t's rows (the ``rlen[t]`` rows of
    ``A``, ``b`` after those before it) and, with ``N``, of its hyperplane
    ``N[t] . z = off[t]``; ``-inf`` for a region without rows, NaN for a NaN centre."""
    n = len(rlen)
    worst = np.full(n, -np.inf)
    if len(b):
        with np.errstate(invalid="ignore"):  # NaN centres of empty regions stay NaN
            # each row's centre by np.repeat (C[owner]'s values, ~5x faster than that gather)
            viol = np.einsum("rd,rd->r", A, np.repeat(C, rlen, axis=0)) - b
            # each region's rows are consecutive: one reduceat per region with rows (the
            # maximum, exact and NaN-propagating as maximum.at, which is ~10x slower)
            has = rlen > 0
            start = (np.cumsum(rlen) - rlen)[has]
            worst[has] = np.maximum.reduceat(viol, start)
    if N is not None:
        assert off is not None  # given with N
        worst = np.maximum(worst, np.abs(np.einsum("td,td->t", N, C) - off))
    return worst


def _lateral_pairs(cs: CellSource, ids: list[int], st: _Stack | None = None,
                   rank: NDArray[np.intp] | None = None,
                   only_with: set[int] | None = None,
                   pre: _CellArrays | None = None) -> NDArray[np.intp]:
    """Pairs of cells ``a, b`` of one slice whose bounding boxes touch (within ``tol.feas``)
    and with a facet row of a opposite a facet row of b (same hyperplane, opposite normals:
    ``(n, o / L)`` and ``(-n, -o / L)`` within :func:`~corral.tolerance.opposite_rows` of
    ``cs.tol``), with the first such rows ``(ra, rb)`` of each pair (lowest ``ra``, then
    ``rb``): an (n, 4) array of ``(a, b, ra, rb)``, ``a`` and ``b`` positions in ``ids``,
    ``ids[a] < ids[b]``, sorted by ``(ids[a], ids[b])``. ``st``: ``_stack(cs, ids)``.

    ``rank`` (one per id, distinct), when given, orders the two cells of a pair instead of
    their ids: ``a`` is the one of lower rank. With ``only_with``, only the pairs with a cell
    in that set. ``pre``: the build's :class:`_CellArrays` (else read from the cells).

    The boxes come first (an R-tree on big slices): on a grid map one hyperplane carries the
    facets of dozens of cells along a wall, and pairing rows first would pair all of them.
    """
    if not ids:
        return np.zeros((0, 4), np.intp)
    if st is None:
        st = _stack(cs, ids) if pre is None else pre.stack(ids)
    tol = cs.tol
    lo, hi = _bboxes(cs, ids) if pre is None else pre.bboxes(ids)
    ia, ib = _box_pairs(lo, hi, lo, hi, tol.feas, touching=True, geoms=None if pre is None else
                        partial(_geoms_of, pre, ids, ids, 2.0 * abs(tol.feas)))
    ids_arr = np.asarray(ids, np.intp)
    key = ids_arr if rank is None else np.asarray(rank, np.intp)
    keep = key[ia] < key[ib]
    if only_with is not None:
        w = np.fromiter(only_with, np.intp, len(only_with))
        keep &= np.isin(ids_arr[ia], w) | np.isin(ids_arr[ib], w)
    ia, ib = ia[keep], ib[keep]
    if not len(ia):
        return np.zeros((0, 4), np.intp)
    # A necessary condition first, on one number per row: ``|s_a + s_b| <= |d|`` for the
    # projections ``s = (a, b / L) . PROJECTION`` (a unit vector; Cauchy-Schwarz), tested
    # against twice the margin (the rounding of s, ~1e-15, is far inside it).
    # Generic directions make it selective where a single coordinate is not (on a grid map
    # the normals and the offsets of touching cells coincide). Only the (pair, ra, rb) it
    # keeps take the full test, the same sum of squares as before.
    F5 = np.column_stack([st.A, st.b / tol.length])
    S = F5 @ _PROJECTION
    width = int(st.nrows.max())
    # The rows that pass it, found by sorting the slice's s (a hand-written sort-and-search
    # join: no library joins float keys within a margin): 20-40x fewer than all (pair, ra,
    # rb) of the touching pairs on the four benchmark scenes. Where a slice has more (many
    # cells' facets on one hyperplane), every pair's rows are compared instead; the full test
    # and the first hit make the two ways give the same rows.
    margin = opposite_rows(tol)
    order = np.argsort(S, kind="stable")
    lo = np.searchsorted(S[order], -S - 2.0 * margin, "left")
    cnt = np.searchsorted(S[order], -S + 2.0 * margin, "right") - lo
    if int(cnt.sum()) > len(ia) * width * width:
        out = _opposite_by_pairs(st, F5, S, ia, ib, width, margin)
    else:
        out = [_opposite_by_rows(st, F5, order, lo, cnt, ia, ib, margin)]
    if not out:
        return np.zeros((0, 4), np.intp)
    C = np.concatenate(out)
    return C[np.lexsort((ids_arr[C[:, 1]], ids_arr[C[:, 0]]))]


def _opposite_by_rows(st: _Stack, F5: FloatArray, order: NDArray[np.intp],
                      lo: NDArray[np.intp], cnt: NDArray[np.intp], ia: NDArray[np.intp],
                      ib: NDArray[np.intp], margin: float) -> NDArray[np.intp]:
    """:func:`_lateral_pairs`' opposite rows from the rows' matches: row r's candidates are the
    rows ``order[lo[r]:lo[r] + cnt[r]]`` (those with ``s`` near ``-s_r``); kept where the two
    cells are a pair ``(ia, ib)`` (sorted, positions in the stack ``st``), then the full
    test (distance at most ``margin``, :func:`~corral.tolerance.opposite_rows`); ``(a, b, ra,
    rb)`` per pair with a hit, the first (lowest ``ra``, then ``rb``), in pair order."""
    n = len(st.nrows)
    cell = np.repeat(np.arange(n), st.nrows)  # the cell (position) of every row
    pos = np.arange(len(cell)) - st.off[cell]  # the row's number in its cell
    r = np.repeat(np.arange(len(cell)), cnt)
    q = order[ranges(lo, cnt)]
    key = cell[r].astype(np.int64) * n + cell[q]
    pk = ia.astype(np.int64) * n + ib  # sorted: _box_pairs' order
    t = np.minimum(np.searchsorted(pk, key), len(pk) - 1)
    mine = pk[t] == key
    t, r, q = t[mine], r[mine], q[mine]
    d = (F5[r] + F5[q])[:, None, None, :]
    hit = np.einsum("pijd,pijd->pij", d, d)[:, 0, 0] <= margin ** 2
    t, i, j = t[hit], pos[r[hit]], pos[q[hit]]
    first = np.lexsort((j, i, t))
    t, i, j = t[first], i[first], j[first]
    one = np.ones(len(t), bool)
    one[1:] = t[1:] != t[:-1]  # the first hit of each pair: lowest ra, then rb
    t, i, j = t[one], i[one], j[one]
    return np.column_stack([ia[t], ib[t], i, j])


def _opposite_by_pairs(st: _Stack, F5: FloatArray, S: FloatArray, ia: NDArray[np.intp],
                       ib: NDArray[np.intp], width: int, margin: float
                       ) -> list[NDArray[np.intp]]:
    """:func:`_opposite_by_rows` by comparing every row of ``ia[t]`` with every row of
    ``ib[t]`` (chunks of pairs; rows padded with NaN, which match nothing, to ``width``)."""
    n = len(st.nrows)
    F = np.full((n, width, 5), np.nan)
    P = np.full((n, width), np.nan)
    at = np.repeat(np.arange(n), st.nrows)
    F[at, np.arange(len(st.b)) - st.off[at]] = F5
    P[at, np.arange(len(st.b)) - st.off[at]] = S
    out = []
    step = max(1, OPPOSITE_CHUNK // (width * width))
    for c0 in range(0, len(ia), step):
        a, b = ia[c0:c0 + step], ib[c0:c0 + step]
        near = np.abs(P[a][:, :, None] + P[b][:, None, :]) <= 2.0 * margin
        p, i, j = np.nonzero(near)  # row-major: per pair by ra, then rb
        d = (F[a[p], i] + F[b[p], j])[:, None, None, :]
        hit = np.einsum("pijd,pijd->pij", d, d)[:, 0, 0] <= margin ** 2
        p, i, j = p[hit], i[hit], j[hit]
        t, first = np.unique(p, return_index=True)  # the first hit: lowest ra, then rb
        out.append(np.column_stack([a[t], b[t], i[first], j[first]]))
    return out


def _lateral_candidates(cs: CellSource, ids: list[int], st: _Stack | None = None,
                        rank: NDArray[np.intp] | None = None,
                        only_with: set[int] | None = None) -> NDArray[np.intp]:
    """:func:`_lateral_pairs` with cell ids ``(a, b, ra, rb)`` instead of positions in
    ``ids``."""
    C = _lateral_pairs(cs, ids, st, rank, only_with)
    ids_arr = np.asarray(ids, np.intp)
    return np.column_stack([ids_arr[C[:, 0]], ids_arr[C[:, 1]], C[:, 2], C[:, 3]])


@dataclass(frozen=True, eq=False)
class _Found:
    """The edges one task found, as flat arrays (cheap to send between processes).

    Edge t joins ``u[t]`` and ``v[t]``, ``u < v`` (lateral: ``u`` is the cell ``normal[t]``
    points out of; with a ``rank`` given to :func:`lateral_edges`, the one of lower rank,
    which may be the larger id);
    its region's rows are the ``rlen[t]`` rows of ``A`` (and ``b``) after those of the edges
    before it; ``normal`` and ``offset`` are None for rotational edges.

    Those rows are copies of cell rows: the rows of cell ``first[t]`` but its row
    ``skip[t, 0]``, then those of cell ``second[t]`` but its row ``skip[t, 1]`` (lateral: the
    hyperplane's rows, ``normal``/``offset`` being ``first[t]``'s row ``skip[t, 0]``;
    rotational: ``skip`` is -1, no row left out). :meth:`compact` drops ``A``, ``b``,
    ``normal`` and ``offset``, which :func:`_table` gathers again from the cells: a pool's
    worker then sends ~100 bytes per edge instead of ~700 (58 MB on a city map).
    """

    kind: Literal["lateral", "rotational"]
    u: NDArray[np.intp]
    v: NDArray[np.intp]
    A: FloatArray | None
    b: FloatArray | None
    rlen: NDArray[np.intp]
    normal: FloatArray | None
    offset: FloatArray | None
    theta: tuple[float, float]
    center: FloatArray
    radius: FloatArray
    first: NDArray[np.intp]
    second: NDArray[np.intp]
    skip: NDArray[np.intp]

    def compact(self) -> _Found:
        """This task's edges without the rows that :func:`_table` gathers from the cells."""
        return dataclasses.replace(self, A=None, b=None, normal=None, offset=None)

    def regions(self) -> list[tuple[int, int, ExitRegion]]:
        """``(u, v, ExitRegion)`` per edge; the regions' arrays are read-only views of this
        task's read-only arrays (the values are those of the per-edge arrays of a loop)."""
        if len(self.u) == 0:
            return []
        assert self.A is not None and self.b is not None  # not compact()
        A, b, center = readonly(self.A), readonly(self.b), readonly(self.center)
        starts = np.concatenate([[0], np.cumsum(self.rlen)])
        As, bs = split(A, starts), split(b, starts)
        u, v, rad = self.u.tolist(), self.v.tolist(), self.radius.tolist()
        if self.kind == "lateral":
            assert self.normal is not None and self.offset is not None  # set for lateral
            normal = readonly(self.normal)
            off = self.offset.tolist()
            return [(u[t], v[t], ExitRegion("lateral", As[t], bs[t], normal[t], off[t],
                                            self.theta, center[t], rad[t]))
                    for t in range(len(u))]
        return [(u[t], v[t], ExitRegion("rotational", As[t], bs[t], None, 0.0, self.theta,
                                        center[t], rad[t]))
                for t in range(len(u))]


def _empty_found(kind: Literal["lateral", "rotational"],
                 theta: tuple[float, float]) -> _Found:
    z = np.zeros(0, np.intp)
    return _Found(kind, z, z, np.zeros((0, 4)), np.zeros(0), z, None, None, theta,
                  np.zeros((0, 5)), np.zeros(0), z, z, np.zeros((0, 2), np.intp))


def _pair_rows(st: _Stack, ia: NDArray[np.intp], ib: NDArray[np.intp],
               ra: NDArray[np.intp] | None = None, rb: NDArray[np.intp] | None = None
               ) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """The rows of cell ``ia[t]`` then those of cell ``ib[t]`` (cells of the stack ``st``),
    for every pair t at once (one gather), without rows ``ra[t]`` / ``rb[t]`` when given;
    ``(A, b, rlen)`` with pair t's ``rlen[t]`` rows after those of the pairs before it."""
    na, nb = st.nrows[ia], st.nrows[ib]
    if ra is None or rb is None:
        src = _pair_src(st, ia, ib)
        return st.A[src], st.b[src], na + nb
    src = _rows_but(st.off[ia], na, st.off[ib], nb, ra, rb)
    return st.A[src], st.b[src], na + nb - 2


def _pair_src(st: _Stack, ia: NDArray[np.intp], ib: NDArray[np.intp]) -> NDArray[np.intp]:
    """Indices into ``st``'s rows of cell ``ia[t]``'s rows then cell ``ib[t]``'s, pair after
    pair (:func:`_pair_rows` without rows left out)."""
    return ranges(np.column_stack([st.off[ia], st.off[ib]]).ravel(),
                  np.column_stack([st.nrows[ia], st.nrows[ib]]).ravel())


def _rows_but(off_a: NDArray[np.intp], na: NDArray[np.intp], off_b: NDArray[np.intp],
              nb: NDArray[np.intp], sa: NDArray[np.intp], sb: NDArray[np.intp]
              ) -> NDArray[np.intp]:
    """Row indices, pair after pair, of rows ``off_a[t] .. off_a[t] + na[t]`` but the
    ``sa[t]``-th, then ``off_b[t] .. off_b[t] + nb[t]`` but the ``sb[t]``-th (``-1``: none
    left out): four runs per pair for one :func:`~corral.table.ranges`, instead of masks
    over every row."""
    ca, cb = np.where(sa < 0, na, sa), np.where(sb < 0, nb, sb)  # rows before the left-out
    starts = np.column_stack([off_a, off_a + ca + 1, off_b, off_b + cb + 1]).ravel()
    lens = np.column_stack([ca, np.maximum(na - ca - 1, 0), cb,
                            np.maximum(nb - cb - 1, 0)]).ravel()
    return ranges(starts, lens)


def _box_pairs(lo_a: FloatArray, hi_a: FloatArray, lo_b: FloatArray, hi_b: FloatArray,
               margin: float, *, touching: bool = False,
               geoms: Callable[[], tuple[NDArray[np.object_], NDArray[np.object_]]] | None = None
               ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Pairs ``(i, j)``, sorted, of boxes ``a[i]`` and ``b[j]`` that overlap by more than
    ``margin`` in every coordinate (``lo_a < hi_b - margin`` and ``lo_b < hi_a - margin``),
    or with ``touching``, that are nowhere apart by more than ``margin`` (neither
    ``hi_a < lo_b - margin`` nor ``hi_b < lo_a - margin`` in any coordinate).

    Small sets compare all pairs; larger ones ask an R-tree of the (x, y) extents (grown by
    ``2 margin`` when ``touching``) for a superset first, then apply the same test to those:
    the same pairs either way, without the all-pairs arrays (a city map's slice holds
    thousands of cells). ``geoms``, when given, returns those boxes as shapely geometries
    ``(a's grown, b's)`` (:meth:`_CellArrays.geoms`), else they are made here.
    """
    def test(la, ha, lb, hb):
        if touching:
            return ~(np.any(ha < lb - margin, axis=-1) | np.any(hb < la - margin, axis=-1))
        return np.all((la < hb - margin) & (lb < ha - margin), axis=-1)

    if len(lo_a) * len(lo_b) <= ALL_PAIRS_MAX:
        # x first, on the (na, nb) matrix of one coordinate (few boxes pass it), then the
        # full test on the pairs left: the same pairs, in the same row-major order, without
        # the (na, nb, 4) arrays of every pair
        x = test(lo_a[:, None, :1], hi_a[:, None, :1], lo_b[None, :, :1], hi_b[None, :, :1])
        i, j = np.nonzero(x)
        i, j = i.astype(np.intp), j.astype(np.intp)
        keep = test(lo_a[i], hi_a[i], lo_b[j], hi_b[j])
        return i[keep], j[keep]
    pad = 2.0 * abs(margin) if touching else 0.0
    if geoms is None:
        ga = shapely.box(lo_a[:, 0] - pad, lo_a[:, 1] - pad, hi_a[:, 0] + pad, hi_a[:, 1] + pad)
        gb = shapely.box(lo_b[:, 0], lo_b[:, 1], hi_b[:, 0], hi_b[:, 1])
    else:
        ga, gb = geoms()
    tree = shapely.STRtree(gb)
    i, j = tree.query(ga)
    i, j = i.astype(np.intp), j.astype(np.intp)
    keep = test(lo_a[i], hi_a[i], lo_b[j], hi_b[j])
    i, j = i[keep], j[keep]
    order = np.lexsort((j, i))
    return i[order], j[order]


def _bboxes(cs: CellSource, ids: list[int]) -> tuple[FloatArray, FloatArray]:
    """Lower and upper corners (n, 4) of the cells' bounding boxes (the values of
    ``Cell.bbox``: the vertices' minimum and maximum, here for all cells in one reduction
    instead of one cached property per cell, which a pool's worker computes afresh)."""
    if not ids:
        return np.zeros((0, 4)), np.zeros((0, 4))
    cells = cs.cells
    return _vertex_boxes([cells[i].vertices for i in ids])


def _vertex_boxes(V: list[FloatArray]) -> tuple[FloatArray, FloatArray]:
    """The minimum and maximum (n, 4) of each of the n vertex arrays ``V`` (not empty), in
    one reduction over their concatenation."""
    n = np.fromiter(map(len, V), np.intp, len(V))
    flat = np.concatenate(V)
    start = np.cumsum(n) - n
    return np.minimum.reduceat(flat, start, axis=0), np.maximum.reduceat(flat, start, axis=0)


def _lateral_found(cs: CellSource, k: int, ids: list[int], *,
                   only_with: set[int] | None = None,
                   rank: NDArray[np.intp] | None = None,
                   pre: _CellArrays | None = None) -> _Found:
    """:func:`lateral_edges` as a :class:`_Found` (``pre``: the build's :class:`_CellArrays`,
    else the cells are read one by one)."""
    tol = cs.tol
    sl = cs.slices[k]
    theta = (sl.lo, sl.hi)
    if not ids:
        return _empty_found("lateral", theta)
    st = _stack(cs, ids) if pre is None else pre.stack(ids)
    C4 = _lateral_pairs(cs, ids, st, rank, only_with, pre)
    if not len(C4):
        return _empty_found("lateral", theta)
    ids_arr = np.asarray(ids, np.intp)
    ia, ib, ra, rb = C4[:, 0], C4[:, 1], C4[:, 2], C4[:, 3]
    # the region: rows of P but r_a, then rows of Q but r_b, inside P's row r_a as equality;
    # an edge when its ball (the kernel's LP, which decides every pair) is thicker than
    # min_radius
    A, bb, rlen = _pair_rows(st, ia, ib, ra, rb)
    N = st.A[st.off[ia] + ra]
    off = st.b[st.off[ia] + ra]
    C, R, worst = _exit_balls_checked(A, bb, rlen, N, off, decide_at=tol.min_radius,
                                      feas=tol.feas)
    ok = _is_edge(R, worst, tol)
    if not ok.all():
        rows_ok = np.repeat(ok, rlen)
        A, bb = A[rows_ok], bb[rows_ok]
    C, R = C[ok], R[ok]
    center = _centres5(C, sl.mid)
    u, v = ids_arr[ia[ok]], ids_arr[ib[ok]]
    return _Found("lateral", u, v, A, bb, rlen[ok], N[ok], off[ok], theta, center, R, u, v,
                  np.column_stack([ra[ok], rb[ok]]))


def lateral_edges(cs: CellSource, k: int, ids: list[int], *,
                  only_with: set[int] | None = None,
                  rank: NDArray[np.intp] | None = None) -> list[tuple[int, int, ExitRegion]]:
    """Lateral edges ``(u, v, region)`` among cells ``ids`` of slice k, ``u`` the cell the
    region's normal points out of: the one of the lower id, or of the lower ``rank`` (one per
    id) when given. With ``only_with``, only the pairs with at least one cell in that set (the
    pairs among the others are known already: a lazy build).

    The region of a pair is a function of the two cells in that order, so a lazy build that
    passes as ``rank`` the full build's order of its cells gets the full build's regions, bit
    for bit. ``lateral_batch(...).regions()``."""
    return lateral_batch(cs, k, ids, only_with=only_with, rank=rank).regions()


def lateral_batch(cs: CellSource, k: int, ids: list[int], *,
                  only_with: set[int] | None = None,
                  rank: NDArray[np.intp] | Sequence[int] | None = None) -> EdgeBatch:
    """:func:`lateral_edges` as an :class:`EdgeBatch` (flat arrays, no Python object per
    edge; :func:`batch_table` makes a graph's table of them). ``rank`` only orients the
    pairs (the lower rank is ``u``), so any integers in the same order give the same edges
    (e.g. ``district * n + id`` for the order of ``(district, id)``).

    One call of the compiled kernel (:func:`corral.geometry.smalllp.lateral_regions`: the
    candidates, their regions' rows and balls and the edge test, the same values as
    :func:`_lateral_found`'s NumPy path, which the full build runs), then HiGHS for the
    regions the kernel leaves to it (:func:`_exit_balls_checked`'s rule)."""
    tol = cs.tol
    sl = cs.slices[k]
    theta = (sl.lo, sl.hi)
    if not ids:
        return _empty_batch("lateral", theta)
    cells = cs.cells
    sel = [cells[i] for i in ids]
    sid = np.array(ids, np.int64)
    key = sid if rank is None else np.ascontiguousarray(rank, np.int64)
    want = None if only_with is None else np.array([i in only_with for i in ids], np.bool_)
    par = _kernel_params(tol)
    try:
        out = smalllp.lateral_regions([c.A for c in sel], [c.b for c in sel],
                                      [c.vertices for c in sel], key, sid, want, sl.mid, par)
    except (TypeError, ValueError):  # cells whose arrays are not C-contiguous float64
        out = smalllp.lateral_regions(*_dense(sel), key, sid, want, sl.mid, par)
    u, v, _ra, _rb, rlen, A, b, N, off, center, R, worst, redo, nredo = out
    if nredo:
        u, v, rlen, A, b, N, off, center, R = _redone(tol, redo, u, v, rlen, A, b, N, off,
                                                      center, R, worst, sl.mid)
    return EdgeBatch._of("lateral", u, v, rlen, A, b, N, off, theta, center, R)


def _dense(cells: list) -> tuple[list[FloatArray], list[FloatArray], list[FloatArray]]:
    """The cells' ``A``, ``b`` and ``vertices`` as C-contiguous float64 arrays (the kernels'
    input; a :class:`~corral.cspace.build.Cell`'s are already, so only other cell sources
    pay for the copies)."""
    def d(x: NDArray) -> FloatArray:
        return np.ascontiguousarray(x, np.float64)

    return ([d(c.A) for c in cells], [d(c.b) for c in cells],
            [d(c.vertices) for c in cells])


def _kernel_params(tol: Tolerance) -> tuple[float, float, float, float, float, float, float]:
    """The decision constants of the graph's kernels (``smalllp.lateral_regions``,
    ``rotational_regions``, ``exit_balls``) for regions decided at ``tol.min_radius``: the
    values :func:`_exit_balls_checked`, :func:`_lateral_pairs` and :func:`_is_edge` use."""
    d = tol.min_radius
    return (tol.feas, tol.length, opposite_rows(tol) ** 2, d, LP_DECISION_GUARD_REL,
            DECISION_BAND * d, CENTER_FEAS_SHARE * tol.feas)


def _redone(tol: Tolerance, redo: NDArray[np.bool_], u: NDArray[np.int64],
            v: NDArray[np.int64], rlen: NDArray[np.int64], A: FloatArray, b: FloatArray,
            N: FloatArray | None, off: FloatArray | None, center: FloatArray, R: FloatArray,
            worst: FloatArray, theta: float) -> tuple:
    """The kernel's regions (:func:`smalllp.lateral_regions`, ``rotational_regions``: edges,
    and the regions marked ``redo``) with the ``redo`` ones solved by HiGHS as
    :func:`_exit_balls_checked` does, and kept when they make an edge (:func:`_is_edge`):
    ``(u, v, rlen, A, b, N, off, center, R)`` of the edges, ``N``/``off`` None for
    rotational ones."""
    center, R, worst = center.copy(), R.copy(), worst.copy()
    rows = np.concatenate([[0], np.cumsum(rlen)])
    at = np.flatnonzero(redo)
    C = np.full((len(at), 4), np.nan)
    for s, t in enumerate(at.tolist()):
        C[s], R[t] = _highs_ball(A, b, rows, N, off, t)
    src = ranges(rows[at], rlen[at])
    worst[at] = _centre_violation(A[src], b[src], rlen[at], C, None if N is None else N[at],
                                  None if off is None else off[at])
    center[at] = _centres5(C, theta)
    ok = ~redo | _is_edge(R, worst, tol)
    rows_ok = np.repeat(ok, rlen)
    return (u[ok], v[ok], rlen[ok], A[rows_ok], b[rows_ok], None if N is None else N[ok],
            None if off is None else off[ok], center[ok], R[ok])


def _regions(kind: Literal["lateral", "rotational"], u: NDArray[np.int64],
             v: NDArray[np.int64], rlen: NDArray[np.int64], A: FloatArray, b: FloatArray,
             N: FloatArray | None, off: FloatArray | None, theta: tuple[float, float],
             center: FloatArray, R: FloatArray) -> list[tuple[int, int, ExitRegion]]:
    """``(u, v, ExitRegion)`` per edge, the regions' arrays read-only views of the given
    arrays (:meth:`_Found.regions`' values). Each region is made as
    :meth:`~corral.cspace.build.Cell.from_piece` makes a cell: its fields written to the
    instance dict at once (the frozen dataclass' ``__init__`` sets them one by one through
    ``object.__setattr__``, ~1 µs of a lazy task's ~100 edges each)."""
    if not len(u):
        return []
    A, b, center = readonly(A), readonly(b), readonly(center)
    cut = np.cumsum(rlen).tolist()
    lo = [0, *cut[:-1]]
    new = object.__new__
    out = []
    if kind == "lateral":
        assert N is not None and off is not None  # given for lateral edges
        normal = readonly(N)
        for t, (p, q, a, z, o, r) in enumerate(zip(u.tolist(), v.tolist(), lo, cut,
                                                   off.tolist(), R.tolist(), strict=True)):
            reg = new(ExitRegion)
            reg.__dict__.update(kind=kind, A=A[a:z], b=b[a:z], normal=normal[t], offset=o,
                                theta=theta, center=center[t], radius=r)
            out.append((p, q, reg))
        return out
    for t, (p, q, a, z, r) in enumerate(zip(u.tolist(), v.tolist(), lo, cut, R.tolist(),
                                            strict=True)):
        reg = new(ExitRegion)
        reg.__dict__.update(kind=kind, A=A[a:z], b=b[a:z], normal=None, offset=0.0,
                            theta=theta, center=center[t], radius=r)
        out.append((p, q, reg))
    return out


def _rotational_found(cs: CellSource, k: int, ids_k: list[int], ids_n: list[int], *,
                      pre: _CellArrays | None = None) -> _Found:
    """:func:`rotational_edges` as a :class:`_Found` (``pre`` as for :func:`_lateral_found`)."""
    tol = cs.tol
    cells = cs.cells
    theta = cs.slices[k].hi
    if not ids_k or not ids_n:
        return _empty_found("rotational", (theta, theta))
    boxes = _bboxes if pre is None else (lambda _cs, ids: pre.bboxes(ids))
    pi, pj = _box_pairs(*boxes(cs, ids_k), *boxes(cs, ids_n), tol.min_radius,
                        geoms=None if pre is None else partial(_geoms_of, pre, ids_k, ids_n))
    if not len(pi):
        return _empty_found("rotational", (theta, theta))
    # the region: rows of P then rows of P', every pair at once (one gather from both
    # slices' rows); the kernel's LP decides every pair
    if pre is None:
        st = _stack(cs, ids_k + ids_n)
        A, b, rlen = _pair_rows(st, pi, pj + len(ids_k))
    else:  # gathered from the build's rows
        gk, gn = np.asarray(ids_k, np.intp)[pi], np.asarray(ids_n, np.intp)[pj]
        src = _pair_src(pre.st, gk, gn)
        A, b, rlen = pre.st.A[src], pre.st.b[src], pre.st.nrows[gk] + pre.st.nrows[gn]
    C, R, worst = _exit_balls_checked(A, b, rlen, decide_at=tol.min_radius, feas=tol.feas)
    ok = _is_edge(R, worst, tol)
    if not ok.all():
        rows_ok = np.repeat(ok, rlen)
        A, b = A[rows_ok], b[rows_ok]
    C, R = C[ok], R[ok]
    center = _centres5(C, theta)
    if pre is None:
        ik = np.array([cells[i].index for i in ids_k], np.intp)[pi[ok]]
        jn = np.array([cells[i].index for i in ids_n], np.intp)[pj[ok]]
    else:
        ik = pre.index[np.asarray(ids_k, np.intp)[pi[ok]]]
        jn = pre.index[np.asarray(ids_n, np.intp)[pj[ok]]]
    return _Found("rotational", np.minimum(ik, jn), np.maximum(ik, jn), A, b, rlen[ok], None,
                  None, (theta, theta), center, R, ik, jn, np.full((len(ik), 2), -1, np.intp))


def rotational_edges(cs: CellSource, k: int, ids_k: list[int],
                     ids_n: list[int]) -> list[tuple[int, int, ExitRegion]]:
    """Rotational edges between cells ``ids_k`` of slice k and ``ids_n`` of slice k + 1
    (``u < v``, the cells' ``index``): ``rotational_batch(...).regions()``."""
    return rotational_batch(cs, k, ids_k, ids_n).regions()


def rotational_batch(cs: CellSource, k: int, ids_k: list[int],
                     ids_n: list[int]) -> EdgeBatch:
    """:func:`rotational_edges` as an :class:`EdgeBatch`.

    One call of the compiled kernel (:func:`corral.geometry.smalllp.rotational_regions`, the
    values of :func:`_rotational_found`'s NumPy path), then HiGHS for the regions it leaves
    to it."""
    theta = cs.slices[k].hi
    if not ids_k or not ids_n:
        return _empty_batch("rotational", (theta, theta))
    tol = cs.tol
    cells = cs.cells
    sk, sn = [cells[i] for i in ids_k], [cells[i] for i in ids_n]
    ik = np.array([c.index for c in sk], np.int64)
    jn = np.array([c.index for c in sn], np.int64)
    par = _kernel_params(tol)
    try:
        out = smalllp.rotational_regions(
            [c.A for c in sk], [c.b for c in sk], [c.vertices for c in sk], ik,
            [c.A for c in sn], [c.b for c in sn], [c.vertices for c in sn], jn,
            tol.min_radius, theta, par)
    except (TypeError, ValueError):  # cells whose arrays are not C-contiguous float64
        out = smalllp.rotational_regions(*_dense(sk), ik, *_dense(sn), jn, tol.min_radius,
                                         theta, par)
    u, v, rlen, A, b, center, R, worst, redo, nredo = out
    if nredo:
        u, v, rlen, A, b, _, _, center, R = _redone(tol, redo, u, v, rlen, A, b, None, None,
                                                    center, R, worst, theta)
    return EdgeBatch._of("rotational", u, v, rlen, A, b, None, None, (theta, theta), center,
                         R)


@dataclass(frozen=True, eq=False)
class EdgeBatch:
    """The edges of one :func:`lateral_batch` or :func:`rotational_batch` call, as flat
    arrays: edge t joins cells ``u[t]`` and ``v[t]`` (lateral: ``u`` the cell ``normal[t]``
    points out of; rotational: ``u < v``); its region's rows are the ``rlen[t]`` rows of
    ``A``, ``b`` after those of the edges before it; ``normal``/``offset`` None for
    rotational edges; ``theta`` the slice's ``(lo, hi)`` (lateral) or ``(θ, θ)``; ``center``
    (m, 5), ``radius`` (m,). :meth:`regions` gives the ``(u, v, ExitRegion)`` of
    :func:`lateral_edges`/:func:`rotational_edges`; :func:`batch_table` a graph's
    :class:`EdgeTable` of many batches, which makes an :class:`Edge` only when asked."""

    kind: Literal["lateral", "rotational"]
    u: NDArray[np.int64]
    v: NDArray[np.int64]
    rlen: NDArray[np.int64]
    A: FloatArray
    b: FloatArray
    normal: FloatArray | None
    offset: FloatArray | None
    theta: tuple[float, float]
    center: FloatArray
    radius: FloatArray

    @classmethod
    def _of(cls, kind: Literal["lateral", "rotational"], u: NDArray[np.int64],
            v: NDArray[np.int64], rlen: NDArray[np.int64], A: FloatArray, b: FloatArray,
            normal: FloatArray | None, offset: FloatArray | None, theta: tuple[float, float],
            center: FloatArray, radius: FloatArray) -> EdgeBatch:
        """``EdgeBatch(...)``, the fields written to the instance dict at once (as
        :meth:`~corral.cspace.build.Cell.from_piece` makes a cell; a lazy plan makes one per
        call)."""
        bt = object.__new__(cls)
        bt.__dict__.update(kind=kind, u=u, v=v, rlen=rlen, A=A, b=b, normal=normal,
                           offset=offset, theta=theta, center=center, radius=radius)
        return bt

    def __len__(self) -> int:
        return len(self.u)

    def regions(self) -> list[tuple[int, int, ExitRegion]]:
        """``(u, v, ExitRegion)`` per edge (read-only views of this batch's arrays)."""
        return _regions(self.kind, self.u, self.v, self.rlen, self.A, self.b, self.normal,
                        self.offset, self.theta, self.center, self.radius)


def _empty_batch(kind: Literal["lateral", "rotational"],
                 theta: tuple[float, float]) -> EdgeBatch:
    z = np.zeros(0, np.int64)
    lat = kind == "lateral"
    return EdgeBatch(kind, z, z, z, np.zeros((0, 4)), np.zeros(0),
                     np.zeros((0, 4)) if lat else None, np.zeros(0) if lat else None, theta,
                     np.zeros((0, 5)), np.zeros(0))


def batch_table(batches: Sequence[EdgeBatch], remap: NDArray[np.intp]) -> EdgeTable:
    """The edges of ``batches`` (in order) with their cells renumbered by ``remap`` (cell
    ``c`` becomes ``remap[c]``), as a graph's :class:`EdgeTable`: ``u < v`` (a swapped
    lateral edge's region seen from the other cell: normal and offset negated), sorted by
    ``(u, v)``, stable (ties in batch order).

    The same edges, bits and order as a tuple of :class:`Edge` made from the batches'
    :meth:`~EdgeBatch.regions` so (a lazy build's assembly), without a Python object per
    edge: the table makes an :class:`Edge` on first access (a plan reads a few)."""
    # one compiled call (smalllp.edge_table): the renumbering, orientation, stable sort and
    # gathers were ~50 NumPy calls on a few hundred values
    return EdgeTable(*smalllp.edge_table(
        [(bt.kind == "lateral", bt.u, bt.v, bt.rlen, bt.A, bt.b, bt.normal, bt.offset,
          bt.theta[0], bt.theta[1], bt.center, bt.radius) for bt in batches],
        np.ascontiguousarray(remap, np.int64)))


def _slice_task(shared: tuple[CSpace, _CellArrays], item: tuple) -> _Found:
    """One task of :func:`build_graph` on the shared ``(cspace, cell arrays)``:
    ``("lateral", k, ids)`` or ``("rotational", k, ids_k, ids_next)`` (module level: an
    executor pickles it by reference); :meth:`_Found.compact`, since :func:`_table` gathers
    the rows from the cells."""
    cs, pre = shared
    if item[0] == "lateral":
        return _lateral_found(cs, item[1], item[2], pre=pre).compact()
    return _rotational_found(cs, item[1], item[2], item[3], pre=pre).compact()


def _all_slices(cs: CSpace, pre: _CellArrays, by_slice: list[list[int]],
                ks: Sequence[int]) -> list[_Found]:
    """The tasks of :func:`build_graph` of slices ``ks`` (lateral k, rotational k, for k in
    ``ks``) in one go, as compact :class:`_Found` in task order: the candidates slice by slice
    as the tasks find them, then one kernel call for all their lateral regions and one for
    all their rotational ones, the rows gathered from the build's rows with one index array
    per kind.

    The same edges, regions and bits as the tasks one by one (a region's ball is a function
    of its rows alone, :func:`_exit_balls_checked`; the rows are copies of the same cell
    rows), without their fixed costs per slice and kind (two kernel calls and some thirty
    NumPy calls each), which are most of a small scene's graph build. Serial builds only
    (in groups of slices of at most :data:`GROUP_CELLS` cells, which bound the regions'
    rows held at once); a pool's workers share the tasks out one by one."""
    tol = cs.tol
    q = len(cs.slices)
    cat = np.concatenate
    z = np.zeros(0, np.intp)
    # lateral candidates: global cell ids and the opposite rows, per slice
    la, lb, lra, lrb, lcount = [], [], [], [], []
    ra_, rb_ = [], []
    for k in ks:
        ids = by_slice[k]
        C4 = _lateral_pairs(cs, ids, pre=pre)
        ids_arr = np.asarray(ids, np.intp)
        la.append(ids_arr[C4[:, 0]])
        lb.append(ids_arr[C4[:, 1]])
        lra.append(C4[:, 2])
        lrb.append(C4[:, 3])
        lcount.append(len(C4))
    # rotational candidates: overlapping boxes of slice k and slice k + 1
    for k in ks:
        ids_k, ids_n = by_slice[k], by_slice[(k + 1) % q]
        if ids_k and ids_n:
            pi, pj = _box_pairs(*pre.bboxes(ids_k), *pre.bboxes(ids_n), tol.min_radius,
                                geoms=partial(_geoms_of, pre, ids_k, ids_n))
            ra_.append(np.asarray(ids_k, np.intp)[pi])
            rb_.append(np.asarray(ids_n, np.intp)[pj])
        else:
            ra_.append(z)
            rb_.append(z)
    st = pre.st
    ga, gb, ra, rb = cat(la), cat(lb), cat(lra), cat(lrb)
    A, bb, rlen = _pair_rows(st, ga, gb, ra, rb)
    N, off = st.A[st.off[ga] + ra], st.b[st.off[ga] + ra]
    C, R, worst = _exit_balls_checked(A, bb, rlen, N, off, decide_at=tol.min_radius,
                                      feas=tol.feas)
    lat_C, lat_R, lat_ok = C, R, _is_edge(R, worst, tol)
    gk, gn = cat(ra_), cat(rb_)
    src = _pair_src(st, gk, gn)
    C, R, worst = _exit_balls_checked(st.A[src], st.b[src], st.nrows[gk] + st.nrows[gn],
                                      decide_at=tol.min_radius, feas=tol.feas)
    rot_ok = _is_edge(R, worst, tol)
    del src
    out: list[_Found] = []
    l0 = r0 = 0
    for g, k in enumerate(ks):
        sl = cs.slices[k]
        l1 = l0 + lcount[g]
        Ck, Rk, okk = lat_C[l0:l1], lat_R[l0:l1], lat_ok[l0:l1]
        u, v = ga[l0:l1][okk], gb[l0:l1][okk]
        Ck, Rk = Ck[okk], Rk[okk]
        center = _centres5(Ck, sl.mid)
        out.append(_Found("lateral", u, v, None, None, z, None, None, (sl.lo, sl.hi), center,
                          Rk, u, v, np.column_stack([ra[l0:l1][okk], rb[l0:l1][okk]])))
        r1 = r0 + len(ra_[g])
        Ck, Rk, okk = C[r0:r1], R[r0:r1], rot_ok[r0:r1]
        Ck, Rk = Ck[okk], Rk[okk]
        theta = sl.hi
        center = _centres5(Ck, theta)
        ik, jn = pre.index[gk[r0:r1][okk]], pre.index[gn[r0:r1][okk]]
        out.append(_Found("rotational", np.minimum(ik, jn), np.maximum(ik, jn), None, None, z,
                          None, None, (theta, theta), center, Rk, ik, jn,
                          np.full((len(ik), 2), -1, np.intp)))
        l0, r0 = l1, r1
    return out


def _group_task(shared: tuple[CSpace, _CellArrays, list[list[int]]],
                ks: list[int]) -> list[_Found]:
    """One task of a serial (or ``"auto"``) :func:`build_graph`: :func:`_all_slices` of the
    slices ``ks`` on the shared ``(cspace, cell arrays, cell ids by slice)`` (module level:
    an executor pickles it by reference)."""
    cs, pre, by_slice = shared
    return _all_slices(cs, pre, by_slice, ks)


def _table(pre: _CellArrays, found: list[_Found]) -> EdgeTable:
    """The tasks' edges in one :class:`EdgeTable`, sorted by ``(u, v)`` (stable: the order of
    a sort of the tasks' edges, in task order, by ``(u, v)``).

    The regions' rows (and the lateral edges' hyperplanes) are gathered, in table order,
    from the rows of all cells with one index array (``first``, ``second`` and
    ``skip`` of the tasks, :class:`_Found`): copies of the same values the tasks gathered, so
    the same bits, without the tasks' copies (which a pool's workers would have to send).
    ``pre``: the build's :class:`_CellArrays`."""
    cat = np.concatenate
    u, v = cat([f.u for f in found]), cat([f.v for f in found])
    order = np.lexsort((v, u))
    m = len(u)
    lateral = cat([np.full(len(f.u), f.kind == "lateral") for f in found])[order]
    first, second = cat([f.first for f in found])[order], cat([f.second for f in found])[order]
    skip = cat([f.skip for f in found])[order]
    theta = cat([np.tile(np.asarray(f.theta, float), (len(f.u), 1)) for f in found])[order]
    center = cat([f.center for f in found])[order]
    radius = cat([f.radius for f in found])[order]
    found.clear()
    st = pre.st if m else None
    if st is None:
        A, b, rows = np.zeros((0, 4)), np.zeros(0), np.zeros(1, np.intp)
    else:
        # rows of `first` but skip[:, 0], then rows of `second` but skip[:, 1] (-1: none)
        na, nb = st.nrows[first], st.nrows[second]
        src = _rows_but(st.off[first], na, st.off[second], nb, skip[:, 0], skip[:, 1])
        A, b = st.A[src], st.b[src]
        rows = np.concatenate([[0], np.cumsum(na + nb - 2 * lateral)]).astype(np.intp)
    normal, offset = np.full((m, 4), np.nan), np.zeros(m)
    if st is not None and lateral.any():
        hyper = st.off[first[lateral]] + skip[lateral, 0]
        normal[lateral], offset[lateral] = st.A[hyper], st.b[hyper]
    table = (u[order], v[order], lateral, rows, A, b, normal, offset, theta, center, radius)
    for a in table:  # the table's own arrays, frozen here so that EdgeTable keeps them
        a.setflags(write=False)
    return EdgeTable(*table)


def build_graph(cspace: CSpace, *, workers: int | str = 1,
                executor: Executor | None = None) -> CellGraph:
    """All lateral and rotational edges of ``cspace``, in a stable order.

    The work is one task per slice and kind (lateral edges of slice k, rotational edges from
    slice k to k + 1), run by an executor of :mod:`corral.cspace.parallel`; every executor
    gives the same edges with bit-identical regions in the same order.

    Parameters
    ----------
    cspace : CSpace
    workers : int or "auto"
        1 (default): serial; n > 1: n processes (this one and a pool of n - 1, see
        :class:`~corral.cspace.parallel.ProcessExecutor`); ``"auto"``: serial unless the first
        tasks show that a pool pays (:class:`~corral.cspace.parallel.AutoExecutor`; a graph of
        a few hundred cells stays serial). Ignored when ``executor`` is given.
    executor : Executor, optional
        Any executor of :mod:`corral.cspace.parallel` (e.g. a ``DaskExecutor``).

    Returns
    -------
    CellGraph
        Edges sorted by ``(u, v)``, in an :class:`EdgeTable`.
    """
    t0 = time.perf_counter()
    executor = executor if executor is not None else make_executor(workers)
    by_slice: list[list[int]] = [[] for _ in cspace.slices]
    for c in cspace.cells:
        by_slice[c.slice].append(c.index)
    q = len(cspace.slices)
    items: list[tuple] = []
    for k in range(q):
        items.append(("lateral", k, by_slice[k]))
        items.append(("rotational", k, by_slice[k], by_slice[(k + 1) % q]))
    pre = _cell_arrays(cspace)
    if isinstance(executor, (SerialExecutor, AutoExecutor)):
        # the same tasks, a group of slices' LPs in two kernel calls (auto: serial groups
        # until they show that a pool pays, as for single tasks)
        groups: list[list[int]] = [[]]
        for k in range(q):
            if groups[-1] and sum(len(by_slice[j]) for j in groups[-1] + [k]) > GROUP_CELLS:
                groups.append([])
            groups[-1].append(k)
        found = [f for fs in executor.map(_group_task, (cspace, pre, by_slice), groups)
                 for f in fs]
    else:
        found = executor.map(_slice_task, (cspace, pre), items)
    edges = _table(pre, list(found))
    dt = time.perf_counter() - t0
    log.info("graph: %d edges in %.2f s (%s)", len(edges), dt, executor.description)
    return CellGraph(cspace=cspace, edges=edges, build_seconds=dt)
