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
run by any executor of :mod:`corral.cspace.parallel` (serially, or by a pool's workers: the
same tasks, so the same bits). Every task, and every call of a lazy build
(:func:`lateral_edges`, :func:`rotational_edges`), is one call of a compiled kernel
(``smalllp.lateral_regions``, ``rotational_regions``): candidate pairs from a sweep over the
cells' bounding boxes sorted by lower x (touching boxes for lateral pairs, then the first
opposite facet rows per pair; overlapping boxes for rotational ones), each candidate's region
rows and Chebyshev LP (the small-LP kernel of :mod:`corral.geometry.smalllp`, ~2 µs, so it
decides every pair), and the edge test (a ball thicker than ``min_radius`` whose centre lies
in its region; lateral: a centre with room along the normal on both sides and inside every
other row of both cells, :data:`EXIT_ROOM`).
A lateral pair that two opposite row pairs prove thinner than ``min_radius / 4`` skips its LP
(no edge either way: most non-edges touch along a 2-D face). Each LP is its own block, so a
region's centre depends on that region alone: every executor, a lazy build and a full build
give it the same bits. A region the kernel
cannot certify, or whose radius lies in the decision band around ``min_radius``, is solved by
HiGHS alone (:func:`_redone`), so decisions are HiGHS's where the two solvers could differ.

Hand-written C because as NumPy a call was ~100 array operations (~0.5 ms whatever its size,
a tenth of a lazy plan) and, in the full build, the candidates, row gathers and the balls'
set-up were most of a city map's graph time (no library fuses box sweeps, row matching and
thousands of 5-variable LPs). The former NumPy path is the tests' reference oracle
(tests/graph_oracle.py; tests/test_graph_kernel.py compares the two bit for bit).
:func:`lateral_batch` and :func:`rotational_batch` give a call's edges as flat arrays
(:class:`EdgeBatch`), and :func:`batch_table` a lazy graph's :class:`EdgeTable` of them,
without a Python object per edge; a full build's tasks send their edges without the rows,
which :func:`_table` gathers from the cells in table order.
"""

from __future__ import annotations

import logging
import operator
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from operator import attrgetter
from typing import Literal, Protocol, overload

import numpy as np
from numpy.typing import NDArray

from ..cspace.build import Cell, CSpace
from ..cspace.parallel import Executor, make_executor
from ..cspace.slices import Slice
from ..geometry import smalllp  # the C kernels (called as smalllp.<name>)
from ..geometry.hpoly import LP_DECISION_GUARD_REL, chebyshev_ball, readonly
from ..table import ranges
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


#: A kernel centre of an exit region (an edge) must satisfy the region's rows, and lie on its
#: hyperplane, within this share of ``tol.feas``, or HiGHS computes it: the kernel certifies
#: ``M x <= b`` to ``smalllp.CERT_FEAS_REL × max(1, max |b|)``, which on scenes with large row
#: offsets exceeds ``tol.feas`` (scaled to the boundary), and the feedback plan requires the
#: centre inside its cell and region within ``tol.feas``.
CENTER_FEAS_SHARE = 0.1


#: A lateral pair makes an edge only if the ray from its exit centre along the normal stays in
#: the v cell, and the ray along minus the normal in the u cell, for more than this many
#: ``tol.feas`` (dimensionless): a cell that is a thin wedge at the exit (a facet at a tiny
#: angle to the exit hyperplane, e.g. 0.012° on examples/paper_voronoi.toml, where the centre
#: has 3.5 ``tol.feas`` of room) leaves the region's Chebyshev centre, a centre inside the
#: hyperplane, with no room on that side: a step across it that is beyond the rows' tolerance
#: (> ``tol.feas``) would leave the cell. Such a pair is dropped, as ``min_radius`` drops thin
#: regions. 2: the least room in which a step of more than ``tol.feas`` fits both ways. The
#: centre must also lie this far inside every other row of both cells: a near-parallel facet
#: through the centre (a triangle ~5e-10 m off an aligned one, tests/test_control.py) left the
#: field's ε no room, and ``build_feedback`` refused the plan ("exit centre lies on another
#: facet").
EXIT_ROOM = 2.0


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


def _is_edge(R: FloatArray, worst: FloatArray, tol: Tolerance) -> NDArray[np.bool_]:
    """Which exit balls make an edge: thicker than ``min_radius``, the centre inside its
    region within ``tol.feas`` (two facets 1e-9 apart pass the opposite-rows test, yet leave
    no common point)."""
    return (R > tol.min_radius) & (worst <= tol.feas)


def _exit_room(A: FloatArray, b: FloatArray, rlen: NDArray[np.intp], na: NDArray[np.intp],
               N: FloatArray, C: FloatArray) -> FloatArray:
    """(n,) room (m) of lateral region t's centre ``C[t]`` (4,): the least, over its
    ``rlen[t]`` rows (the first ``na[t]`` the u cell's, the others the v cell's), of the
    centre's slack and, where the ray ``C[t] - s N[t]`` (u's rows) or ``C[t] + s N[t]`` (v's)
    approaches the row (``rate > 0``), of how far the ray stays inside it (``slack / rate``);
    ``+inf`` for no rows, NaN for a NaN centre. The same operations as the kernel's
    (``smalllp.lateral_regions``)."""
    n = len(rlen)
    room = np.full(n, np.inf)
    if not len(b):
        return room
    at = np.concatenate([[0], np.cumsum(rlen)])
    place = np.arange(len(b)) - np.repeat(at[:-1], rlen)  # each row's place in its region
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.einsum("rd,rd->r", A, np.repeat(N, rlen, axis=0))
        rate = np.where(place < np.repeat(na, rlen), -rate, rate)
        slack = b - np.einsum("rd,rd->r", A, np.repeat(C, rlen, axis=0))
        reach = np.where(rate > 0.0, np.minimum(slack, slack / rate), slack)
    has = rlen > 0
    room[has] = np.minimum.reduceat(reach, at[:-1][has])
    return room


def _has_room(room: FloatArray, tol: Tolerance) -> NDArray[np.bool_]:
    """Which lateral exit centres have room (:func:`_exit_room`, m) on both sides: more than
    :data:`EXIT_ROOM` × ``tol.feas``."""
    return room > EXIT_ROOM * tol.feas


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


@dataclass(frozen=True, eq=False)
class _Found:
    """The edges one task of :func:`build_graph` found, as flat arrays without their rows
    (cheap to send between processes: ~100 bytes per edge instead of ~700, 58 MB on a city
    map).

    Edge t joins ``u[t] < v[t]`` (lateral: ``u`` is the cell its normal points out of); its
    region's rows are copies of cell rows, which :func:`_table` gathers from the cells: the
    rows of cell ``first[t]`` but its row ``skip[t, 0]``, then those of cell ``second[t]``
    but its row ``skip[t, 1]`` (lateral: ``first = u``, ``second = v`` and the hyperplane's
    rows left out, the normal and offset being ``first[t]``'s row ``skip[t, 0]``; rotational:
    the cell of slice k, then that of slice k + 1, ``skip`` -1, no row left out). ``theta``,
    ``center`` and ``radius`` as in :class:`EdgeBatch`.
    """

    kind: Literal["lateral", "rotational"]
    u: NDArray[np.int64]
    v: NDArray[np.int64]
    theta: tuple[float, float]
    center: FloatArray
    radius: FloatArray
    first: NDArray[np.int64]
    second: NDArray[np.int64]
    skip: NDArray[np.int64]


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

    One call of the compiled kernel (:func:`_lateral_call`), then HiGHS for the regions the
    kernel leaves to it (:func:`_redone`)."""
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
    u, v, _ra, _rb, rlen, A, b, N, off, center, R, worst, redo, nredo = _lateral_call(
        tol, sel, _columns(sel), key, sid, want, sl.mid)
    if nredo:
        ok, center, R = _redone(tol, redo, rlen, A, b, N, off, center, R, worst, sl.mid,
                                _rows_of_u(cells, u, redo))
        rows_ok = np.repeat(ok, rlen)
        u, v, rlen, A, b, N, off = u[ok], v[ok], rlen[ok], A[rows_ok], b[rows_ok], N[ok], off[ok]
        center, R = center[ok], R[ok]
    return EdgeBatch._of("lateral", u, v, rlen, A, b, N, off, theta, center, R)


_Columns = tuple[list[FloatArray], list[FloatArray], list[FloatArray]]


def _rows_of_u(cells: Sequence, u: NDArray[np.int64], redo: NDArray[np.bool_]
               ) -> NDArray[np.intp]:
    """(n,) how many of lateral region t's rows are its u cell's (``cells[u[t]]``'s rows but
    the hyperplane's), where ``redo`` (0 elsewhere): :func:`_redone`'s ``na``."""
    na = np.zeros(len(u), np.intp)
    at = np.flatnonzero(redo)
    na[at] = [len(cells[i].b) - 1 for i in u[at].tolist()]
    return na


def _columns(cells: Sequence) -> _Columns:
    """The cells' ``A``, ``b`` and ``vertices`` lists (the kernels' input)."""
    return ([c.A for c in cells], [c.b for c in cells], [c.vertices for c in cells])


def _lateral_call(tol: Tolerance, cells: Sequence, cols: _Columns, key: NDArray[np.int64],
                  sid: NDArray[np.int64], want: NDArray[np.bool_] | None, theta: float
                  ) -> tuple:
    """``smalllp.lateral_regions`` of ``cells`` (``cols``: their :func:`_columns`), the
    decision constants of ``tol`` (:func:`_kernel_params`) and the centres' θ ``theta``
    (rad): the candidates, their regions' rows and balls and the edge test in one call.

    Candidates are the pairs of cells whose bounding boxes touch within ``tol.feas`` (a sweep
    over the boxes sorted by their lower x, so a slice of thousands of cells does not compare
    every pair; on a grid map one wall's hyperplane carries dozens of facets, so the boxes
    come before the rows), ``key`` orienting each pair (the lower key is ``u``), only pairs
    with a cell in ``want`` when given; then the pair's first opposite facet rows (same
    hyperplane, opposite normals: ``(n, o / L)`` and ``(-n, -o / L)`` within
    :func:`~corral.tolerance.opposite_rows`, lowest row of ``u`` first, then of ``v``); the
    region is the rows of ``u`` but that row, then those of ``v`` but its row, inside the
    hyperplane; a pair whose region two opposite row pairs prove thinner than
    ``min_radius / 4`` skips its LP (no edge either way: most non-edges touch along a 2-D
    face). Returns ``(u, v, ra, rb, rlen, A, b, N, off, center, radius, worst, redo,
    nredo)`` sorted by ``(sid[u], sid[v])``: the edges and the regions ``redo`` that HiGHS
    must decide (:func:`_redone`), with the opposite rows ``ra``, ``rb``."""
    par = _kernel_params(tol)
    try:
        return smalllp.lateral_regions(*cols, key, sid, want, theta, par)
    except (TypeError, ValueError):  # cells whose arrays are not C-contiguous float64
        return smalllp.lateral_regions(*_dense(cells), key, sid, want, theta, par)


def _rotational_call(tol: Tolerance, cells_k: Sequence, cols_k: _Columns,
                     ik: NDArray[np.int64], cells_n: Sequence, cols_n: _Columns,
                     jn: NDArray[np.int64], theta: float) -> tuple:
    """``smalllp.rotational_regions`` of cells ``cells_k`` (indices ``ik``) of slice k and
    ``cells_n`` (``jn``) of slice k + 1 at the shared border ``theta`` (rad): candidates are
    the pairs whose boxes overlap by more than ``tol.min_radius`` in every coordinate (a
    sweep as in :func:`_lateral_call`), in row-major order; the region is the rows of the
    slice-k cell then those of the other. Returns ``(u, v, ik, jn, rlen, A, b, center,
    radius, worst, redo, nredo)``: ``u < v``, and ``ik``/``jn`` the pair's cells in slice
    order."""
    par = _kernel_params(tol)
    try:
        return smalllp.rotational_regions(*cols_k, ik, *cols_n, jn, tol.min_radius, theta,
                                          par)
    except (TypeError, ValueError):  # cells whose arrays are not C-contiguous float64
        return smalllp.rotational_regions(*_dense(cells_k), ik, *_dense(cells_n), jn,
                                          tol.min_radius, theta, par)


def _dense(cells: Sequence) -> _Columns:
    """The cells' ``A``, ``b`` and ``vertices`` as C-contiguous float64 arrays (the kernels'
    input; a :class:`~corral.cspace.build.Cell`'s are already, so only other cell sources
    pay for the copies)."""
    def d(x: NDArray) -> FloatArray:
        return np.ascontiguousarray(x, np.float64)

    return ([d(c.A) for c in cells], [d(c.b) for c in cells],
            [d(c.vertices) for c in cells])


def _kernel_params(tol: Tolerance
                   ) -> tuple[float, float, float, float, float, float, float, float]:
    """The decision constants of the graph's kernels (``smalllp.lateral_regions``,
    ``rotational_regions``, ``exit_balls``) for regions decided at ``tol.min_radius``: the
    boxes' margin ``tol.feas``, the opposite-rows test's length and squared margin, the
    decision radius, the decision band (:func:`_redone`), the centres' margin and the lateral
    centres' least room (:func:`_has_room`)."""
    d = tol.min_radius
    return (tol.feas, tol.length, opposite_rows(tol) ** 2, d, LP_DECISION_GUARD_REL,
            DECISION_BAND * d, CENTER_FEAS_SHARE * tol.feas, EXIT_ROOM * tol.feas)


def _redone(tol: Tolerance, redo: NDArray[np.bool_], rlen: NDArray[np.int64], A: FloatArray,
            b: FloatArray, N: FloatArray | None, off: FloatArray | None, center: FloatArray,
            R: FloatArray, worst: FloatArray, theta: float,
            na: NDArray[np.intp] | None = None
            ) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
    """The kernel's regions (:func:`_lateral_call`, :func:`_rotational_call`: edges, and the
    regions marked ``redo``; rows ``rlen``, ``A``, ``b``, hyperplanes ``N``/``off``, None for
    rotational ones) with the ``redo`` ones solved by HiGHS, alone
    (:func:`~corral.geometry.hpoly.chebyshev_ball`, a function of the region only): ``(ok,
    center, R)``, ``ok`` the regions that make edges (the kernel's, and the re-solved ones
    that pass :func:`_is_edge` and, lateral ones, :func:`_has_room` with ``na[t]`` rows of
    the u cell, given where ``redo``), ``center``/``R`` with the re-solved balls.

    The kernel leaves a region to HiGHS when it cannot certify its LP, when its radius lies
    within the smaller of :data:`~corral.geometry.hpoly.LP_DECISION_GUARD_REL` ×
    ``max(1, max |b|)`` and :data:`DECISION_BAND` × ``min_radius`` of ``min_radius`` (every
    decision ``r > min_radius`` is then HiGHS's wherever the two solvers could disagree; no
    band around 0: an empty region and a touching one are both no edge), or when a region
    thicker than ``min_radius`` has a centre that violates one of its rows, or leaves its
    hyperplane, by more than :data:`CENTER_FEAS_SHARE` × ``tol.feas``."""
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
    if N is not None:
        assert na is not None  # given for lateral regions
        room = _exit_room(A[src], b[src], rlen[at], na[at], N[at], C)
        ok[at] &= _has_room(room, tol)
    return ok, center, R


def _regions(kind: Literal["lateral", "rotational"], u: NDArray[np.int64],
             v: NDArray[np.int64], rlen: NDArray[np.int64], A: FloatArray, b: FloatArray,
             N: FloatArray | None, off: FloatArray | None, theta: tuple[float, float],
             center: FloatArray, R: FloatArray) -> list[tuple[int, int, ExitRegion]]:
    """``(u, v, ExitRegion)`` per edge, the regions' arrays read-only views of the given
    arrays (an :class:`EdgeBatch`'s fields). Each region is made as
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


def rotational_edges(cs: CellSource, k: int, ids_k: list[int],
                     ids_n: list[int]) -> list[tuple[int, int, ExitRegion]]:
    """Rotational edges between cells ``ids_k`` of slice k and ``ids_n`` of slice k + 1
    (``u < v``, the cells' ``index``): ``rotational_batch(...).regions()``."""
    return rotational_batch(cs, k, ids_k, ids_n).regions()


def rotational_batch(cs: CellSource, k: int, ids_k: list[int],
                     ids_n: list[int]) -> EdgeBatch:
    """:func:`rotational_edges` as an :class:`EdgeBatch`.

    One call of the compiled kernel (:func:`_rotational_call`), then HiGHS for the regions
    it leaves to it (:func:`_redone`)."""
    theta = cs.slices[k].hi
    if not ids_k or not ids_n:
        return _empty_batch("rotational", (theta, theta))
    tol = cs.tol
    cells = cs.cells
    sk, sn = [cells[i] for i in ids_k], [cells[i] for i in ids_n]
    ik = np.array([c.index for c in sk], np.int64)
    jn = np.array([c.index for c in sn], np.int64)
    u, v, _ik, _jn, rlen, A, b, center, R, worst, redo, nredo = _rotational_call(
        tol, sk, _columns(sk), ik, sn, _columns(sn), jn, theta)
    if nredo:
        ok, center, R = _redone(tol, redo, rlen, A, b, None, None, center, R, worst, theta)
        rows_ok = np.repeat(ok, rlen)
        u, v, rlen, A, b, center, R = (u[ok], v[ok], rlen[ok], A[rows_ok], b[rows_ok],
                                       center[ok], R[ok])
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


#: One slice's cells as the kernels read them: the cells, their :func:`_columns` and ids.
_SliceCells = tuple[list[Cell], _Columns, NDArray[np.int64]]


def _slice_task(shared: tuple[CSpace, list[_SliceCells]], item: tuple[str, int]) -> _Found:
    """One task of :func:`build_graph` on the shared ``(cspace, cells by slice)``:
    ``("lateral", k)``, the lateral edges of slice k, or ``("rotational", k)``, the
    rotational ones from slice k to k + 1 (module level: an executor pickles it by
    reference). The kernel call of :func:`lateral_batch` / :func:`rotational_batch` (ids as
    keys: ``u`` the lower id) and the same HiGHS re-solves, so the same edges and bits as a
    lazy build's; without the rows, which :func:`_table` gathers from the cells."""
    cs, by_slice = shared
    kind, k = item
    tol = cs.tol
    if kind == "lateral":
        sl = cs.slices[k]
        cells, cols, sid = by_slice[k]
        u, v, ra, rb, rlen, A, b, N, off, center, R, worst, redo, nredo = _lateral_call(
            tol, cells, cols, sid, sid, None, sl.mid)
        if nredo:
            ok, center, R = _redone(tol, redo, rlen, A, b, N, off, center, R, worst, sl.mid,
                                    _rows_of_u(cs.cells, u, redo))
            u, v, ra, rb, center, R = u[ok], v[ok], ra[ok], rb[ok], center[ok], R[ok]
        return _Found("lateral", u, v, (sl.lo, sl.hi), center, R, u, v,
                      np.column_stack([ra, rb]))
    theta = cs.slices[k].hi
    cells_k, cols_k, ik = by_slice[k]
    cells_n, cols_n, jn = by_slice[(k + 1) % len(by_slice)]
    if not cells_k or not cells_n:
        z = np.zeros(0, np.int64)
        return _Found("rotational", z, z, (theta, theta), np.zeros((0, 5)), np.zeros(0), z, z,
                      np.zeros((0, 2), np.int64))
    u, v, first, second, rlen, A, b, center, R, worst, redo, nredo = _rotational_call(
        tol, cells_k, cols_k, ik, cells_n, cols_n, jn, theta)
    if nredo:
        ok, center, R = _redone(tol, redo, rlen, A, b, None, None, center, R, worst, theta)
        u, v, first, second, center, R = u[ok], v[ok], first[ok], second[ok], center[ok], R[ok]
    return _Found("rotational", u, v, (theta, theta), center, R, first, second,
                  np.full((len(u), 2), -1, np.int64))


def _table(rows_of: tuple[list[FloatArray], list[FloatArray]], found: list[_Found]
           ) -> EdgeTable:
    """The tasks' edges in one :class:`EdgeTable`, sorted by ``(u, v)`` (stable: the order of
    a sort of the tasks' edges, in task order, by ``(u, v)``).

    The regions' rows (and the lateral edges' hyperplanes) are gathered, in table order, from
    the rows of all cells (``rows_of``: every cell's ``A`` and ``b``, cell ``t`` at ``t``) by
    one compiled call (``smalllp.region_rows``; ``first``, ``second`` and ``skip`` of the
    tasks, :class:`_Found`): copies of the same values the kernel gathered, so the same bits,
    without the tasks' copies (which a pool's workers would have to send)."""
    cat = np.concatenate
    u, v = cat([f.u for f in found]), cat([f.v for f in found])
    order = np.lexsort((v, u))
    lateral = cat([np.full(len(f.u), f.kind == "lateral") for f in found])[order]
    first, second = cat([f.first for f in found])[order], cat([f.second for f in found])[order]
    skip = cat([f.skip for f in found])[order]
    theta = cat([np.tile(np.asarray(f.theta, float), (len(f.u), 1)) for f in found])[order]
    center = cat([f.center for f in found])[order]
    radius = cat([f.radius for f in found])[order]
    found.clear()
    first, second = np.ascontiguousarray(first, np.int64), np.ascontiguousarray(second, np.int64)
    skip = np.ascontiguousarray(skip, np.int64)
    try:
        A, b, rows, normal, offset = smalllp.region_rows(*rows_of, first, second, skip, lateral)
    except (TypeError, ValueError):  # cells whose arrays are not C-contiguous float64
        As, bs = ([np.ascontiguousarray(x, np.float64) for x in xs] for xs in rows_of)
        A, b, rows, normal, offset = smalllp.region_rows(As, bs, first, second, skip, lateral)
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
    by_slice: list[list[Cell]] = [[] for _ in cspace.slices]
    for c in cspace.cells:
        by_slice[c.slice].append(c)
    cells: list[_SliceCells] = [
        (sel, _columns(sel), np.fromiter(map(attrgetter("index"), sel), np.int64, len(sel)))
        for sel in by_slice]
    items = [(kind, k) for k in range(len(cells)) for kind in ("lateral", "rotational")]
    found = executor.map(_slice_task, (cspace, cells), items)
    edges = _table((list(map(attrgetter("A"), cspace.cells)),
                    list(map(attrgetter("b"), cspace.cells))), list(found))
    dt = time.perf_counter() - t0
    log.info("graph: %d edges in %.2f s (%s)", len(edges), dt, executor.description)
    return CellGraph(cspace=cspace, edges=edges, build_seconds=dt)
