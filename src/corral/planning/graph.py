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
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..cspace.build import CSpace
from ..geometry.hpoly import chebyshev_balls, readonly

__all__ = ["ExitRegion", "Edge", "CellGraph", "build_graph"]

log = logging.getLogger(__name__)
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


def _tight_tol(cs: CSpace, P) -> float:
    """Distance (m) within which a vertex of cell P counts as on one of its facets."""
    return max(cs.tol.feas, 1e-9 * max(1.0, float(np.abs(P.b).max())))


def _padded(cs: CSpace, ids: list[int]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rows and vertices of cells ``ids`` as padded arrays, (n, r, 4), (n, r), (n, v, 4).

    Padding repeats a cell's first row and first vertex, which changes no minimum over
    vertices and no "some row" test.
    """
    cells = cs.cells
    r = max(len(cells[i].b) for i in ids)
    v = max(len(cells[i].vertices) for i in ids)
    A = np.empty((len(ids), r, 4))
    b = np.empty((len(ids), r))
    V = np.empty((len(ids), v, 4))
    for t, i in enumerate(ids):
        c = cells[i]
        A[t] = c.A[np.minimum(np.arange(r), len(c.b) - 1)]
        b[t] = c.b[np.minimum(np.arange(r), len(c.b) - 1)]
        V[t] = c.vertices[np.minimum(np.arange(v), len(c.vertices) - 1)]
    return A, b, V


def _pairs_separated(rows: tuple[FloatArray, FloatArray, FloatArray], verts: FloatArray,
                     pi: NDArray[np.intp], pj: NDArray[np.intp], eps: float,
                     budget: int = 500_000) -> NDArray[np.bool_]:
    """For pairs ``(pi[t], pj[t])``: some row of cell pi (``rows``, from :func:`_padded`) has
    every vertex of cell pj (``verts``) on or beyond it within ``eps``, i.e. the two cells'
    intersection has no interior. Vectorised over the pairs (in chunks), no loop per pair.
    """
    A, b, _ = rows
    out = np.zeros(len(pi), bool)
    per = max(1, budget // max(1, A.shape[1] * verts.shape[1]))
    for lo in range(0, len(pi), per):
        i, j = pi[lo:lo + per], pj[lo:lo + per]
        S = np.einsum("pvd,prd->pvr", verts[j], A[i]) - b[i][:, None, :]
        out[lo:lo + per] = np.any(S.min(axis=1) >= -eps, axis=1)
    return out


def _lateral_candidates(cs: CSpace, ids: list[int]) -> list[tuple[int, int, int, int]]:
    """Pairs of cells ``a < b`` of one slice with a facet row of a opposite a facet row of b
    (same hyperplane, opposite normals), first matching rows ``(ra, rb)`` of each pair."""
    cells = cs.cells
    if not ids:
        return []
    L = cs.tol.length
    F = np.vstack([np.column_stack([cells[i].A, cells[i].b / L]) for i in ids])
    own = np.concatenate([np.full(len(cells[i].b), i) for i in ids])
    row = np.concatenate([np.arange(len(cells[i].b)) for i in ids])
    # rows (n, o) of a and (-n, -o) of b: pairs of F and -F closer than 1e-7 (a kd-tree
    # query for all rows at once)
    D = cKDTree(F).sparse_distance_matrix(cKDTree(-F), 1e-7, output_type="ndarray")
    p, q = D["i"].astype(np.intp), D["j"].astype(np.intp)
    keep = own[p] < own[q]
    p, q = p[keep], q[keep]
    if len(p) == 0:
        return []
    order = np.lexsort((q, p))
    p, q = p[order], q[order]
    pairs = np.column_stack([own[p], own[q]])
    _, first = np.unique(pairs, axis=0, return_index=True)
    first = np.sort(first)
    return [(int(own[p[t]]), int(own[q[t]]), int(row[p[t]]), int(row[q[t]]))
            for t in first]


def _facets_separated(P: tuple[FloatArray, FloatArray, FloatArray], nrows: NDArray[np.intp],
                      tight: FloatArray, ia: NDArray[np.intp], ib: NDArray[np.intp],
                      ra: NDArray[np.intp], rb: NDArray[np.intp], eps: float,
                      budget: int = 500_000) -> NDArray[np.bool_]:
    """For lateral candidates ``t`` (cell ``ia[t]``'s row ``ra[t]`` opposite cell ``ib[t]``'s
    row ``rb[t]``): some row of ib other than rb has all the vertices of ia on the shared
    hyperplane on or beyond it, distances measured inside the hyperplane (within ``eps``).
    Then the facets' intersection is lower-dimensional. Also True when no vertex of ia lies on
    the hyperplane. Vectorised over the candidates (in chunks).

    ``P`` is :func:`_padded` of the slice's cells, ``nrows`` their row counts, ``tight`` the
    per-cell distance within which a vertex is on a facet.
    """
    A, b, V = P
    R = A.shape[1]
    out = np.zeros(len(ia), bool)
    per = max(1, budget // max(1, R * V.shape[1]))
    r_idx = np.arange(R)
    for lo in range(0, len(ia), per):
        i, j = ia[lo:lo + per], ib[lo:lo + per]
        n = A[i, ra[lo:lo + per]]  # (m, 4) unit normals of the shared hyperplanes
        off = b[i, ra[lo:lo + per]]
        on = np.abs(np.einsum("mvd,md->mv", V[i], n) - off[:, None]) <= tight[i][:, None]
        pn = np.sqrt(np.clip(1.0 - np.einsum("mrd,md->mr", A[j], n) ** 2, 0.0, None))
        r_b = rb[lo:lo + per][:, None]
        # rows that cannot separate inside the hyperplane: the shared row itself (and the
        # padding copies of row 0), rows (nearly) parallel to the hyperplane
        skip = ((r_idx[None, :] == r_b) | ((r_idx[None, :] >= nrows[j][:, None]) & (r_b == 0))
                | (pn <= 1e-6))
        S = (np.einsum("mvd,mrd->mvr", V[i], A[j]) - b[j][:, None, :]) / np.maximum(pn, 1e-6)[
            :, None, :]
        S = np.where(skip[:, None, :], -np.inf, S)
        S = np.where(on[:, :, None], S, np.inf)
        out[lo:lo + per] = np.any(S.min(axis=1) >= -eps, axis=1)
    return out


def _lateral_edges(cs: CSpace, k: int, ids: list[int], *,
                   only_with: set[int] | None = None) -> list[tuple[int, int, ExitRegion]]:
    """Lateral edges among cells ``ids`` of slice k; with ``only_with``, only the pairs with at
    least one cell in that set (the pairs among the others are known already: a lazy build)."""
    tol = cs.tol
    cells = cs.cells
    sl = cs.slices[k]
    cand = sorted(_lateral_candidates(cs, ids))
    if only_with is not None:
        cand = [c for c in cand if c[0] in only_with or c[1] in only_with]
    if not cand:
        return []
    C4 = np.array(cand, dtype=np.intp)
    pos = {c: t for t, c in enumerate(ids)}
    ia = np.array([pos[a] for a in C4[:, 0]], np.intp)
    ib = np.array([pos[b] for b in C4[:, 1]], np.intp)
    ra, rb = C4[:, 2], C4[:, 3]
    lo = np.array([cells[i].bbox[0] for i in ids])
    hi = np.array([cells[i].bbox[1] for i in ids])
    keep = ~(np.any(hi[ia] < lo[ib] - tol.feas, axis=1)
             | np.any(hi[ib] < lo[ia] - tol.feas, axis=1))
    # vertex test before any LP: the facet's vertices of P against Q's other rows and vice
    # versa; a separating row leaves a lower-dimensional intersection
    P = _padded(cs, ids)
    nrows = np.array([len(cells[i].b) for i in ids], np.intp)
    tight = np.array([_tight_tol(cs, cells[i]) for i in ids])
    t = np.flatnonzero(keep)
    sep = (_facets_separated(P, nrows, tight, ia[t], ib[t], ra[t], rb[t], tol.feas)
           | _facets_separated(P, nrows, tight, ib[t], ia[t], rb[t], ra[t], tol.feas))
    todo = []
    for a, b, r_a, r_b in C4[t[~sep]]:
        Pc, Qc = cells[a], cells[b]
        A = np.vstack([np.delete(Pc.A, r_a, axis=0), np.delete(Qc.A, r_b, axis=0)])
        bb = np.concatenate([np.delete(Pc.b, r_a), np.delete(Qc.b, r_b)])
        todo.append((int(a), int(b), A, bb, Pc.A[r_a], float(Pc.b[r_a])))
    if not todo:
        return []
    C, R = chebyshev_balls([(A, bb, n[None, :], [off]) for _, _, A, bb, n, off in todo])
    out = []
    for (a, b, A, bb, n, off), c, r in zip(todo, C, R, strict=True):
        if not r > tol.min_radius:
            continue
        center = np.array([c[0], c[1], sl.mid, c[2], c[3]])
        out.append((a, b, ExitRegion("lateral", readonly(A), readonly(bb), readonly(n),
                                     off, (sl.lo, sl.hi), readonly(center), float(r))))
    return out


def _rotational_edges(cs: CSpace, k: int, ids_k: list[int],
                      ids_n: list[int]) -> list[tuple[int, int, ExitRegion]]:
    tol = cs.tol
    cells = cs.cells
    if not ids_k or not ids_n:
        return []
    theta = cs.slices[k].hi
    lo_k = np.array([cells[i].bbox[0] for i in ids_k])
    hi_k = np.array([cells[i].bbox[1] for i in ids_k])
    lo_n = np.array([cells[i].bbox[0] for i in ids_n])
    hi_n = np.array([cells[i].bbox[1] for i in ids_n])
    overlap = np.all((lo_k[:, None, :] < hi_n[None, :, :] - tol.min_radius)
                     & (lo_n[None, :, :] < hi_k[:, None, :] - tol.min_radius), axis=2)
    # vertex test before any LP, for all candidate pairs at once: a row of one cell with all
    # the other's vertices beyond it
    pi, pj = np.nonzero(overlap)
    if len(pi):
        Pk, Pn = _padded(cs, ids_k), _padded(cs, ids_n)
        sep = (_pairs_separated(Pk, Pn[2], pi, pj, tol.feas)
               | _pairs_separated(Pn, Pk[2], pj, pi, tol.feas))
        pi, pj = pi[~sep], pj[~sep]
    todo = []
    for i, j in zip(pi, pj, strict=True):
        P, Q = cells[ids_k[i]], cells[ids_n[j]]
        todo.append((P, Q, np.vstack([P.A, Q.A]), np.concatenate([P.b, Q.b])))
    if not todo:
        return []
    C, R = chebyshev_balls([(A, b) for _, _, A, b in todo])
    out = []
    for (P, Q, A, b), c, r in zip(todo, C, R, strict=True):
        if not r > tol.min_radius:
            continue
        center = np.array([c[0], c[1], theta, c[2], c[3]])
        region = ExitRegion("rotational", readonly(A), readonly(b), None, 0.0, (theta, theta),
                            readonly(center), float(r))
        a, bq = P.index, Q.index
        out.append((min(a, bq), max(a, bq), region))
    return out


def build_graph(cspace: CSpace) -> CellGraph:
    """All lateral and rotational edges of ``cspace``, in a stable order.

    Parameters
    ----------
    cspace : CSpace

    Returns
    -------
    CellGraph
        Edges sorted by ``(u, v)``.
    """
    t0 = time.perf_counter()
    by_slice: list[list[int]] = [[] for _ in cspace.slices]
    for c in cspace.cells:
        by_slice[c.slice].append(c.index)
    raw: list[tuple[int, int, ExitRegion]] = []
    q = len(cspace.slices)
    for k in range(q):
        raw.extend(_lateral_edges(cspace, k, by_slice[k]))
        raw.extend(_rotational_edges(cspace, k, by_slice[k], by_slice[(k + 1) % q]))
    raw.sort(key=lambda t: (t[0], t[1]))
    edges = tuple(Edge(i, u, v, reg.kind, reg) for i, (u, v, reg) in enumerate(raw))
    dt = time.perf_counter() - t0
    log.info("graph: %d edges in %.2f s", len(edges), dt)
    return CellGraph(cspace=cspace, edges=edges, build_seconds=dt)
