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
run by any executor of :mod:`corral.cspace.parallel`. In a task, candidate pairs are found
and tested vectorised (vertex tests reject most pairs without an LP), and the remaining ones'
Chebyshev LPs are solved in batches (:func:`~corral.geometry.hpoly.chebyshev_balls`); the
batches depend only on the task, so every executor gives bit-identical regions.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..cspace.build import Cell, CSpace
from ..cspace.parallel import Executor, make_executor
from ..cspace.slices import Slice
from ..geometry.hpoly import chebyshev_balls, readonly
from ..tolerance import REL_FEAS, Tolerance

__all__ = ["ExitRegion", "Edge", "CellGraph", "CellSource", "build_graph", "lateral_edges",
           "rotational_edges"]

log = logging.getLogger(__name__)

#: Distance (dimensionless) between a row ``(a, b / tol.length)`` of one cell and the negated
#: row of another within which the kd-tree pairs them as one hyperplane with opposite normals
#: (a candidate search; the facet test decides). Numerical: rows are unit normals and offsets
#: are in units of the scene length, so it does not scale with the scene.
OPPOSITE_ROWS = 1e-7

#: Sine (dimensionless) of the angle below which a row counts as parallel to a shared
#: hyperplane and cannot separate inside it; also the floor of the divisor in that test.
PARALLEL_SINE = 1e-6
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


@dataclass(frozen=True, eq=False)
class CellGraph:
    """Cells (from a :class:`CSpace`) and their edges."""

    cspace: CSpace
    edges: tuple[Edge, ...]
    build_seconds: float = 0.0

    @property
    def num_cells(self) -> int:
        return len(self.cspace.cells)

    @cached_property
    def _edge_index(self) -> dict[tuple[int, int], int]:
        return {(e.u, e.v): e.index for e in self.edges}

    @cached_property
    def neighbors(self) -> tuple[tuple[int, ...], ...]:
        nb: list[list[int]] = [[] for _ in range(self.num_cells)]
        for e in self.edges:
            nb[e.u].append(e.v)
            nb[e.v].append(e.u)
        return tuple(tuple(sorted(x)) for x in nb)

    def edge(self, a: int, b: int) -> Edge:
        """The edge between cells ``a`` and ``b`` (either order); KeyError when none."""
        return self.edges[self._edge_index[(min(a, b), max(a, b))]]

    def has_edge(self, a: int, b: int) -> bool:
        return (min(a, b), max(a, b)) in self._edge_index

    @cached_property
    def components(self) -> NDArray[np.intp]:
        """Connected-component label of every cell (labels in order of first cell)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = self.num_cells
        u = np.array([e.u for e in self.edges], np.intp)
        v = np.array([e.v for e in self.edges], np.intp)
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


def _tight_tol(cs: CellSource, P) -> float:
    """Distance (m) within which a vertex of cell P counts as on one of its facets."""
    return max(cs.tol.feas, REL_FEAS * max(1.0, float(np.abs(P.b).max())))


@dataclass(frozen=True, eq=False)
class _Stack:
    """Rows and vertices of some cells stacked into flat arrays (one slice's worth).

    ``A[off[t]:off[t] + nrows[t]]`` are the rows of the t-th cell of the ids it was made of,
    likewise ``b``, and ``V[voff[t]:voff[t] + nverts[t]]`` its vertices. Gathering from these
    flat arrays with integer indices replaces per-cell and per-pair Python loops (the values
    are copied, never recomputed, so every result is bit-identical to a loop over the cells).
    """

    A: FloatArray
    b: FloatArray
    V: FloatArray
    off: NDArray[np.intp]
    nrows: NDArray[np.intp]
    voff: NDArray[np.intp]
    nverts: NDArray[np.intp]


def _stack(cs: CellSource, ids: list[int]) -> _Stack:
    """The :class:`_Stack` of cells ``ids`` (not empty)."""
    cells = [cs.cells[i] for i in ids]
    nrows = np.array([len(c.b) for c in cells], np.intp)
    nverts = np.array([len(c.vertices) for c in cells], np.intp)
    return _Stack(np.concatenate([c.A for c in cells]), np.concatenate([c.b for c in cells]),
                  np.concatenate([c.vertices for c in cells]),
                  np.cumsum(nrows) - nrows, nrows, np.cumsum(nverts) - nverts, nverts)


def _padded_from(st: _Stack) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`_padded` of the stacked cells."""
    r, v = int(st.nrows.max()), int(st.nverts.max())
    ri = st.off[:, None] + np.minimum(np.arange(r)[None, :], st.nrows[:, None] - 1)
    vi = st.voff[:, None] + np.minimum(np.arange(v)[None, :], st.nverts[:, None] - 1)
    return st.A[ri], st.b[ri], st.V[vi]


def _padded(cs: CSpace, ids: list[int]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rows and vertices of cells ``ids`` as padded arrays, (n, r, 4), (n, r), (n, v, 4).

    Padding repeats a cell's last row and last vertex, which changes no minimum over
    vertices and no "some row" test.
    """
    return _padded_from(_stack(cs, ids))


def _pieces(x: NDArray, lengths: NDArray[np.intp]) -> list[NDArray]:
    """Consecutive views of ``x`` along axis 0 with the given lengths (as ``np.split``, which
    costs a ``swapaxes`` per piece: several times slower for thousands of pieces)."""
    end = np.cumsum(lengths).tolist()
    return [x[a:e] for a, e in zip([0, *end[:-1]], end, strict=True)]


def _ragged(starts: NDArray[np.intp], lengths: NDArray[np.intp]) -> NDArray[np.intp]:
    """``concatenate([arange(s, s + n) for s, n in zip(starts, lengths)])``, without a loop."""
    total = int(lengths.sum())
    first = np.cumsum(lengths) - lengths
    return np.repeat(starts - first, lengths) + np.arange(total)


def _size_chunks(nv: NDArray[np.intp], nr: NDArray[np.intp], budget: int,
                 width: int = 4) -> Iterator[tuple[NDArray[np.intp], int, int]]:
    """Chunks ``(t, v, r)`` of the pairs for a vectorised (pairs, v, r) test: pairs grouped by
    their vertex count ``nv`` (rounded up to a multiple of ``width``), cropped to the group's
    largest ``nv`` and ``nr``, at most ``budget`` elements per chunk.

    The padded arrays of a slice are as wide as its largest cell (36 vertices, 13 rows on the
    cluttered benchmark, against 15 and 8 on average); cropping per group skips most padding.
    Each element of the products is the same number whatever the crop.
    """
    if len(nv) == 0:
        return
    key = (nv + width - 1) // width
    order = np.argsort(key, kind="stable")
    cut = (np.flatnonzero(np.diff(key[order])) + 1).tolist()
    for g0, g1 in zip([0, *cut], [*cut, len(order)], strict=True):
        g = order[g0:g1]
        v, r = int(nv[g].max()), int(nr[g].max())
        per = max(1, budget // (v * r))
        for lo in range(0, len(g), per):
            yield g[lo:lo + per], v, r


def _pairs_separated(rows: tuple[FloatArray, FloatArray, FloatArray], verts: FloatArray,
                     pi: NDArray[np.intp], pj: NDArray[np.intp], eps: float,
                     budget: int = 500_000, *, nrows: NDArray[np.intp] | None = None,
                     nverts: NDArray[np.intp] | None = None) -> NDArray[np.bool_]:
    """For pairs ``(pi[t], pj[t])``: some row of cell pi (``rows``, from :func:`_padded`) has
    every vertex of cell pj (``verts``) on or beyond it within ``eps``, i.e. the two cells'
    intersection has no interior. Vectorised over the pairs (in chunks), no loop per pair.

    ``nrows`` (of the row cells) and ``nverts`` (of the vertex cells), when given, let the
    chunks skip the padding (:func:`_size_chunks`); the answers are the same.
    """
    A, b, _ = rows
    nr = np.full(len(pi), A.shape[1]) if nrows is None else nrows[pi]
    nv = np.full(len(pi), verts.shape[1]) if nverts is None else nverts[pj]
    out = np.zeros(len(pi), bool)
    for t, v, r in _size_chunks(nv, nr, budget):
        i, j = pi[t], pj[t]
        # min over vertices of a.v, then - b: subtracting b is monotone in floating point, so
        # this is the same number as the minimum of a.v - b (one pass less over the products)
        S = np.einsum("pvd,prd->pvr", verts[j, :v], A[i, :r]).min(axis=1) - b[i, :r]
        out[t] = np.any(S >= -eps, axis=1)
    return out


def _separated_both(si: _Stack, sj: _Stack, pi: NDArray[np.intp], pj: NDArray[np.intp],
                    eps: float) -> NDArray[np.bool_]:
    """``_pairs_separated`` both ways for pairs of cells of two stacks (rows of ``si[pi]``
    against the vertices of ``sj[pj]``, and vice versa); the second test only for the pairs
    the first leaves open."""
    Pi, Pj = _padded_from(si), _padded_from(sj)
    sep = _pairs_separated(Pi, Pj[2], pi, pj, eps, nrows=si.nrows, nverts=sj.nverts)
    open_ = ~sep
    sep[open_] = _pairs_separated(Pj, Pi[2], pj[open_], pi[open_], eps, nrows=sj.nrows,
                                  nverts=si.nverts)
    return sep


def _lateral_candidates(cs: CellSource, ids: list[int],
                        st: _Stack | None = None) -> NDArray[np.intp]:
    """Pairs of cells ``a < b`` of one slice with a facet row of a opposite a facet row of b
    (same hyperplane, opposite normals), and the first matching rows ``(ra, rb)`` of each pair:
    an (n, 4) array of ``(a, b, ra, rb)`` sorted by ``(a, b)``. ``st``: ``_stack(cs, ids)``."""
    if not ids:
        return np.zeros((0, 4), np.intp)
    st = _stack(cs, ids) if st is None else st
    L = cs.tol.length
    F = np.column_stack([st.A, st.b / L])
    own = np.repeat(np.asarray(ids, np.intp), st.nrows)
    row = np.arange(len(st.b)) - np.repeat(st.off, st.nrows)
    # rows (n, o) of a and (-n, -o) of b: pairs of F and -F closer than OPPOSITE_ROWS (a
    # kd-tree query for all rows at once)
    D = cKDTree(F).sparse_distance_matrix(cKDTree(-F), OPPOSITE_ROWS, output_type="ndarray")
    p, q = D["i"].astype(np.intp), D["j"].astype(np.intp)
    keep = own[p] < own[q]
    p, q = p[keep], q[keep]
    if len(p) == 0:
        return np.zeros((0, 4), np.intp)
    order = np.lexsort((q, p))
    p, q = p[order], q[order]
    pairs = np.column_stack([own[p], own[q]])
    # np.unique sorts the pairs and gives the first occurrence of each: the first matching
    # rows in (p, q) order, the pairs sorted by (a, b)
    _, first = np.unique(pairs, axis=0, return_index=True)
    return np.column_stack([own[p[first]], own[q[first]], row[p[first]], row[q[first]]])


def _facets_separated(P: tuple[FloatArray, FloatArray, FloatArray], nrows: NDArray[np.intp],
                      tight: FloatArray, ia: NDArray[np.intp], ib: NDArray[np.intp],
                      ra: NDArray[np.intp], rb: NDArray[np.intp], eps: float,
                      budget: int = 500_000, *,
                      nverts: NDArray[np.intp] | None = None) -> NDArray[np.bool_]:
    """For lateral candidates ``t`` (cell ``ia[t]``'s row ``ra[t]`` opposite cell ``ib[t]``'s
    row ``rb[t]``): some row of ib other than rb has all the vertices of ia on the shared
    hyperplane on or beyond it, distances measured inside the hyperplane (within ``eps``).
    Then the facets' intersection is lower-dimensional. Also True when no vertex of ia lies on
    the hyperplane. Vectorised over the candidates (in chunks).

    ``P`` is :func:`_padded` of the slice's cells, ``nrows`` their row counts, ``tight`` the
    per-cell distance within which a vertex is on a facet; ``nverts`` (their vertex counts),
    when given, lets the chunks skip the padding (:func:`_size_chunks`), same answers.
    """
    A, b, V = P
    nv = np.full(len(ia), V.shape[1]) if nverts is None else nverts[ia]
    out = np.zeros(len(ia), bool)
    for t, v, R in _size_chunks(nv, nrows[ib], budget):
        i, j = ia[t], ib[t]
        Vi, Aj = V[i, :v], A[j, :R]
        n = A[i, ra[t]]  # (m, 4) unit normals of the shared hyperplanes
        off = b[i, ra[t]]
        on = np.abs(np.einsum("mvd,md->mv", Vi, n) - off[:, None]) <= tight[i][:, None]
        pn = np.sqrt(np.clip(1.0 - np.einsum("mrd,md->mr", Aj, n) ** 2, 0.0, None))
        r_b = rb[t][:, None]
        r_idx = np.arange(R)[None, :]
        # rows that cannot separate inside the hyperplane: the shared row itself, rows
        # (nearly) parallel to the hyperplane (the shared row is one), and padding copies
        # when the shared row is row 0 (they copy the last row, tested at its own index)
        skip = (r_idx == r_b) | ((r_idx >= nrows[j][:, None]) & (r_b == 0)) | (pn <= PARALLEL_SINE)
        # the minimum over the on-hyperplane vertices of a.v first, then (. - b) / pn: both
        # maps are monotone in floating point (pn > 0), so this is the same number as the
        # minimum of (a.v - b) / pn, with two passes less over the (m, v, r) products
        E = np.einsum("mvd,mrd->mvr", Vi, Aj)
        E[~on] = np.inf
        S = (E.min(axis=1) - b[j, :R]) / np.maximum(pn, PARALLEL_SINE)
        S[skip] = -np.inf
        # no vertex on the hyperplane: True (every row's minimum is +inf)
        out[t] = np.any(S >= -eps, axis=1) | ~on.any(axis=1)
    return out


@dataclass(frozen=True, eq=False)
class _Found:
    """The edges one task found, as flat arrays (cheap to send between processes).

    Edge t joins ``u[t] < v[t]`` (lateral: ``u`` is the cell ``normal[t]`` points out of);
    its region's rows are the ``rlen[t]`` rows of ``A`` (and ``b``) after those of the edges
    before it; ``normal`` and ``offset`` are None for rotational edges.
    """

    kind: Literal["lateral", "rotational"]
    u: NDArray[np.intp]
    v: NDArray[np.intp]
    A: FloatArray
    b: FloatArray
    rlen: NDArray[np.intp]
    normal: FloatArray | None
    offset: FloatArray | None
    theta: tuple[float, float]
    center: FloatArray
    radius: FloatArray

    def regions(self) -> list[tuple[int, int, ExitRegion]]:
        """``(u, v, ExitRegion)`` per edge; the regions' arrays are read-only views of this
        task's read-only arrays (the values are those of the per-edge arrays of a loop)."""
        if len(self.u) == 0:
            return []
        A, b, center = readonly(self.A), readonly(self.b), readonly(self.center)
        As, bs = _pieces(A, self.rlen), _pieces(b, self.rlen)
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
                  np.zeros((0, 5)), np.zeros(0))


def _lateral_found(cs: CellSource, k: int, ids: list[int], *,
                   only_with: set[int] | None = None) -> _Found:
    """:func:`lateral_edges` as a :class:`_Found`."""
    tol = cs.tol
    cells = cs.cells
    sl = cs.slices[k]
    theta = (sl.lo, sl.hi)
    if not ids:
        return _empty_found("lateral", theta)
    st = _stack(cs, ids)
    C4 = _lateral_candidates(cs, ids, st)
    if only_with is not None and len(C4):
        w = np.fromiter(only_with, np.intp, len(only_with))
        C4 = C4[np.isin(C4[:, 0], w) | np.isin(C4[:, 1], w)]
    if not len(C4):
        return _empty_found("lateral", theta)
    ids_arr = np.asarray(ids, np.intp)
    order = np.argsort(ids_arr, kind="stable")
    ia = order[np.searchsorted(ids_arr, C4[:, 0], sorter=order)]
    ib = order[np.searchsorted(ids_arr, C4[:, 1], sorter=order)]
    ra, rb = C4[:, 2], C4[:, 3]
    lo = np.array([cells[i].bbox[0] for i in ids])
    hi = np.array([cells[i].bbox[1] for i in ids])
    keep = ~(np.any(hi[ia] < lo[ib] - tol.feas, axis=1)
             | np.any(hi[ib] < lo[ia] - tol.feas, axis=1))
    # vertex test before any LP: the facet's vertices of P against Q's other rows and vice
    # versa; a separating row leaves a lower-dimensional intersection
    P = _padded_from(st)
    tight = np.array([_tight_tol(cs, cells[i]) for i in ids])
    t = np.flatnonzero(keep)
    sep = _facets_separated(P, st.nrows, tight, ia[t], ib[t], ra[t], rb[t], tol.feas,
                            nverts=st.nverts)
    open_ = ~sep
    sep[open_] = _facets_separated(P, st.nrows, tight, ib[t[open_]], ia[t[open_]],
                                   rb[t[open_]], ra[t[open_]], tol.feas, nverts=st.nverts)
    t = t[~sep]
    if not len(t):
        return _empty_found("lateral", theta)
    ia, ib, ra, rb = ia[t], ib[t], ra[t], rb[t]
    # rows of P but r_a, then rows of Q but r_b, for every pair at once (one gather)
    na, nb = st.nrows[ia], st.nrows[ib]
    m = len(t)
    pos = _ragged(np.zeros(m, np.intp), na + nb)
    na_r = np.repeat(na, na + nb)
    src = np.where(pos < na_r, np.repeat(st.off[ia], na + nb) + pos,
                   np.repeat(st.off[ib], na + nb) + pos - na_r)
    src = src[(pos != np.repeat(ra, na + nb)) & (pos != na_r + np.repeat(rb, na + nb))]
    A, bb = st.A[src], st.b[src]
    rlen = na + nb - 2
    N = st.A[st.off[ia] + ra]
    off = st.b[st.off[ia] + ra]
    As, bs = _pieces(A, rlen), _pieces(bb, rlen)
    C, R = chebyshev_balls([(As[s], bs[s], N[s][None, :], [float(off[s])]) for s in range(m)])
    ok = R > tol.min_radius
    if not ok.all():
        rows_ok = np.repeat(ok, rlen)
        A, bb = A[rows_ok], bb[rows_ok]
    C, R = C[ok], R[ok]
    center = np.column_stack([C[:, 0], C[:, 1], np.full(len(C), sl.mid), C[:, 2], C[:, 3]])
    return _Found("lateral", ids_arr[ia[ok]], ids_arr[ib[ok]], A, bb, rlen[ok], N[ok],
                  off[ok], theta, center, R)


def lateral_edges(cs: CellSource, k: int, ids: list[int], *,
                   only_with: set[int] | None = None) -> list[tuple[int, int, ExitRegion]]:
    """Lateral edges among cells ``ids`` of slice k; with ``only_with``, only the pairs with at
    least one cell in that set (the pairs among the others are known already: a lazy build)."""
    return _lateral_found(cs, k, ids, only_with=only_with).regions()


def _rotational_found(cs: CellSource, k: int, ids_k: list[int], ids_n: list[int]) -> _Found:
    """:func:`rotational_edges` as a :class:`_Found`."""
    tol = cs.tol
    cells = cs.cells
    theta = cs.slices[k].hi
    if not ids_k or not ids_n:
        return _empty_found("rotational", (theta, theta))
    lo_k = np.array([cells[i].bbox[0] for i in ids_k])
    hi_k = np.array([cells[i].bbox[1] for i in ids_k])
    lo_n = np.array([cells[i].bbox[0] for i in ids_n])
    hi_n = np.array([cells[i].bbox[1] for i in ids_n])
    overlap = np.all((lo_k[:, None, :] < hi_n[None, :, :] - tol.min_radius)
                     & (lo_n[None, :, :] < hi_k[:, None, :] - tol.min_radius), axis=2)
    # vertex test before any LP, for all candidate pairs at once: a row of one cell with all
    # the other's vertices beyond it
    pi, pj = np.nonzero(overlap)
    if not len(pi):
        return _empty_found("rotational", (theta, theta))
    sk, sn = _stack(cs, ids_k), _stack(cs, ids_n)
    sep = _separated_both(sk, sn, pi, pj, tol.feas)
    pi, pj = pi[~sep], pj[~sep]
    if not len(pi):
        return _empty_found("rotational", (theta, theta))
    # rows of P then rows of Q, every pair at once: one gather from both slices' rows
    AA, BB = np.concatenate([sk.A, sn.A]), np.concatenate([sk.b, sn.b])
    nk, nn = sk.nrows[pi], sn.nrows[pj]
    src = np.concatenate([sk.off[pi, None], sn.off[pj, None] + len(sk.b)], axis=1).ravel()
    src = _ragged(src, np.column_stack([nk, nn]).ravel())
    A, b = AA[src], BB[src]
    rlen = nk + nn
    As, bs = _pieces(A, rlen), _pieces(b, rlen)
    C, R = chebyshev_balls(list(zip(As, bs, strict=True)))
    ok = R > tol.min_radius
    if not ok.all():
        rows_ok = np.repeat(ok, rlen)
        A, b = A[rows_ok], b[rows_ok]
    C, R = C[ok], R[ok]
    center = np.column_stack([C[:, 0], C[:, 1], np.full(len(C), theta), C[:, 2], C[:, 3]])
    ik = np.array([cells[i].index for i in ids_k], np.intp)[pi[ok]]
    jn = np.array([cells[i].index for i in ids_n], np.intp)[pj[ok]]
    return _Found("rotational", np.minimum(ik, jn), np.maximum(ik, jn), A, b, rlen[ok], None,
                  None, (theta, theta), center, R)


def rotational_edges(cs: CellSource, k: int, ids_k: list[int],
                      ids_n: list[int]) -> list[tuple[int, int, ExitRegion]]:
    """Rotational edges between cells ``ids_k`` of slice k and ``ids_n`` of slice k + 1."""
    return _rotational_found(cs, k, ids_k, ids_n).regions()


def _slice_task(cs: CSpace, item: tuple) -> _Found:
    """One task of :func:`build_graph`: ``("lateral", k, ids)`` or ``("rotational", k, ids_k,
    ids_next)`` (module level: an executor pickles it by reference)."""
    if item[0] == "lateral":
        return _lateral_found(cs, item[1], item[2])
    return _rotational_found(cs, item[1], item[2], item[3])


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
        1 (default): serial; n > 1: a process pool of n; ``"auto"``: serial unless the first
        tasks show that a pool pays (:class:`~corral.cspace.parallel.AutoExecutor`; a graph of
        a few hundred cells stays serial). Ignored when ``executor`` is given.
    executor : Executor, optional
        Any executor of :mod:`corral.cspace.parallel` (e.g. a ``DaskExecutor``).

    Returns
    -------
    CellGraph
        Edges sorted by ``(u, v)``.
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
    found = executor.map(_slice_task, cspace, items)
    raw = [r for f in found for r in f.regions()]
    # by (u, v), stable (the order of a sort of raw by (u, v))
    order = np.lexsort((np.concatenate([f.v for f in found]),
                        np.concatenate([f.u for f in found]))).tolist() if raw else []
    edges = tuple(Edge(i, raw[t][0], raw[t][1], raw[t][2].kind, raw[t][2])
                  for i, t in enumerate(order))
    dt = time.perf_counter() - t0
    log.info("graph: %d edges in %.2f s (%s)", len(edges), dt, executor.description)
    return CellGraph(cspace=cspace, edges=edges, build_seconds=dt)
