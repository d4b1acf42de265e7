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
from ..geometry.hpoly import chebyshev_ball, readonly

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


def _lateral_edges(cs: CSpace, k: int, ids: list[int]) -> list[tuple[int, int, ExitRegion]]:
    tol = cs.tol
    cells = cs.cells
    sl = cs.slices[k]
    feats, owner, rowi = [], [], []
    L = tol.length
    for i in ids:
        c = cells[i]
        feats.append(np.column_stack([c.A, c.b / L]))
        owner.append(np.full(len(c.b), i))
        rowi.append(np.arange(len(c.b)))
    if not feats:
        return []
    F = np.vstack(feats)
    own = np.concatenate(owner)
    row = np.concatenate(rowi)
    tree = cKDTree(F)
    pairs = tree.query_ball_point(-F, r=1e-7)
    found: dict[tuple[int, int], tuple[int, int]] = {}
    for p, qs in enumerate(pairs):
        for q in qs:
            a, b = own[p], own[q]
            if a < b and (a, b) not in found:
                found[(a, b)] = (row[p], row[q])
    out = []
    for (a, b), (ra, rb) in sorted(found.items()):
        P, Q = cells[a], cells[b]
        if np.any(P.bbox[1] < Q.bbox[0] - tol.feas) or np.any(Q.bbox[1] < P.bbox[0] - tol.feas):
            continue
        keepP = np.arange(len(P.b)) != ra
        keepQ = np.arange(len(Q.b)) != rb
        A = np.vstack([P.A[keepP], Q.A[keepQ]])
        bb = np.concatenate([P.b[keepP], Q.b[keepQ]])
        n, off = P.A[ra], P.b[ra]
        c, r = chebyshev_ball(A, bb, A_eq=n[None, :], b_eq=[off])
        if c is None or r <= tol.min_radius:
            continue
        center = np.array([c[0], c[1], sl.mid, c[2], c[3]])
        out.append((a, b, ExitRegion("lateral", readonly(A), readonly(bb), readonly(n),
                                     float(off), (sl.lo, sl.hi), readonly(center), float(r))))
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
    out = []
    for i, j in zip(*np.nonzero(overlap), strict=True):
        P, Q = cells[ids_k[i]], cells[ids_n[j]]
        A = np.vstack([P.A, Q.A])
        b = np.concatenate([P.b, Q.b])
        c, r = chebyshev_ball(A, b)
        if c is None or r <= tol.min_radius:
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
