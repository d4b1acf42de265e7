"""The graph's former NumPy path (graph.py at bc238a1), the reference oracle of the compiled
exit-region kernels (``smalllp.lateral_regions``, ``rotational_regions``), which every build
now runs: ``_lateral_found`` and ``_rotational_found`` find the same candidates, region rows,
balls and edges as vectorised NumPy (touching bounding boxes, an R-tree on big sets, opposite
facet rows matched by sorting their projections; overlapping boxes for rotational pairs), and
``_exit_balls_checked`` is the balls' set-up and decision around ``smalllp.exit_balls``.

Kept here, as tests/dijkstra_oracle.py keeps the Dijkstra tests' reference, so that
tests/test_graph_kernel.py and tests/test_graph_build.py can compare the kernels with an
independent implementation bit for bit. The decision constants are read from
:mod:`corral.planning.graph` at call time (a test that patches them there patches both paths).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray

from corral.geometry import smalllp
from corral.geometry.hpoly import readonly
from corral.planning import graph as G
from corral.planning.graph import (
    CellSource,
    ExitRegion,
    _centre_violation,
    _centres5,
    _exit_room,
    _has_room,
    _highs_ball,
    _is_edge,
)
from corral.table import ranges, split
from corral.tolerance import opposite_rows

FloatArray = NDArray[np.float64]


#: A unit vector of generic direction in the rows' space ``(a, b / L)``: the candidate test of
#: :func:`_lateral_pairs` compares the rows' projections on it first (any unit vector keeps
#: every opposite pair; one with no zero or repeated component also separates axis-aligned
#: rows, which share most single coordinates on a grid map).
_PROJECTION = np.sqrt([2.0, 3.0, 5.0, 7.0, 11.0]) / np.sqrt(28.0)


#: Row pairs compared per chunk by :func:`_lateral_pairs` (memory, not geometry).
OPPOSITE_CHUNK = 1 << 18


#: Largest number of box pairs :func:`_box_pairs` compares all at once (above it, an R-tree
#: proposes the pairs first; the same pairs either way). Work, not geometry.
ALL_PAIRS_MAX = 1 << 16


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


def _exit_balls(A: FloatArray, b: FloatArray, rlen: NDArray[np.intp],
                N: FloatArray | None = None, off: FloatArray | None = None, *,
                decide_at: float = 0.0, feas: float) -> tuple[FloatArray, FloatArray]:
    """:func:`_exit_balls_checked` without the centres' violations."""
    C, R, _ = _exit_balls_checked(A, b, rlen, N, off, decide_at=decide_at, feas=feas)
    return C, R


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
                       rows, N, off, (feas, 1.0, 0.0, decide_at, G.LP_DECISION_GUARD_REL,
                                      G.DECISION_BAND * decide_at,
                                      G.CENTER_FEAS_SHARE * feas, G.EXIT_ROOM * feas),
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


def _lateral_pairs(cs: CellSource, ids: list[int], st: _Stack | None = None,
                   rank: NDArray[np.intp] | None = None,
                   only_with: set[int] | None = None) -> NDArray[np.intp]:
    """Pairs of cells ``a, b`` of one slice whose bounding boxes touch (within ``tol.feas``)
    and with a facet row of a opposite a facet row of b (same hyperplane, opposite normals:
    ``(n, o / L)`` and ``(-n, -o / L)`` within :func:`~corral.tolerance.opposite_rows` of
    ``cs.tol``), with the first such rows ``(ra, rb)`` of each pair (lowest ``ra``, then
    ``rb``): an (n, 4) array of ``(a, b, ra, rb)``, ``a`` and ``b`` positions in ``ids``,
    ``ids[a] < ids[b]``, sorted by ``(ids[a], ids[b])``. ``st``: ``_stack(cs, ids)``.

    ``rank`` (one per id, distinct), when given, orders the two cells of a pair instead of
    their ids: ``a`` is the one of lower rank. With ``only_with``, only the pairs with a cell
    in that set.

    The boxes come first (an R-tree on big slices): on a grid map one hyperplane carries the
    facets of dozens of cells along a wall, and pairing rows first would pair all of them.
    """
    if not ids:
        return np.zeros((0, 4), np.intp)
    if st is None:
        st = _stack(cs, ids)
    tol = cs.tol
    lo, hi = _bboxes(cs, ids)
    ia, ib = _box_pairs(lo, hi, lo, hi, tol.feas, touching=True)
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


def _box_pairs(lo_a: FloatArray, hi_a: FloatArray, lo_b: FloatArray, hi_b: FloatArray,
               margin: float, *, touching: bool = False
               ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Pairs ``(i, j)``, sorted, of boxes ``a[i]`` and ``b[j]`` that overlap by more than
    ``margin`` in every coordinate (``lo_a < hi_b - margin`` and ``lo_b < hi_a - margin``),
    or with ``touching``, that are nowhere apart by more than ``margin`` (neither
    ``hi_a < lo_b - margin`` nor ``hi_b < lo_a - margin`` in any coordinate).

    Small sets compare all pairs; larger ones ask an R-tree of the (x, y) extents (grown by
    ``2 margin`` when ``touching``) for a superset first, then apply the same test to those:
    the same pairs either way, without the all-pairs arrays (a city map's slice holds
    thousands of cells).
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
    ga = shapely.box(lo_a[:, 0] - pad, lo_a[:, 1] - pad, hi_a[:, 0] + pad, hi_a[:, 1] + pad)
    gb = shapely.box(lo_b[:, 0], lo_b[:, 1], hi_b[:, 0], hi_b[:, 1])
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
                   rank: NDArray[np.intp] | None = None) -> _Found:
    """``graph.lateral_edges`` as a :class:`_Found`."""
    tol = cs.tol
    sl = cs.slices[k]
    theta = (sl.lo, sl.hi)
    if not ids:
        return _empty_found("lateral", theta)
    st = _stack(cs, ids)
    C4 = _lateral_pairs(cs, ids, st, rank, only_with)
    if not len(C4):
        return _empty_found("lateral", theta)
    ids_arr = np.asarray(ids, np.intp)
    ia, ib, ra, rb = C4[:, 0], C4[:, 1], C4[:, 2], C4[:, 3]
    # the region: rows of P but r_a, then rows of Q but r_b, inside P's row r_a as equality;
    # an edge when its ball (the kernel's LP, which decides every pair) is thicker than
    # min_radius and its centre has room along the normal on both sides
    A, bb, rlen = _pair_rows(st, ia, ib, ra, rb)
    N = st.A[st.off[ia] + ra]
    off = st.b[st.off[ia] + ra]
    C, R, worst = _exit_balls_checked(A, bb, rlen, N, off, decide_at=tol.min_radius,
                                      feas=tol.feas)
    ok = _is_edge(R, worst, tol) & _has_room(_exit_room(A, bb, rlen, st.nrows[ia] - 1, N, C),
                                             tol)
    if not ok.all():
        rows_ok = np.repeat(ok, rlen)
        A, bb = A[rows_ok], bb[rows_ok]
    C, R = C[ok], R[ok]
    center = _centres5(C, sl.mid)
    u, v = ids_arr[ia[ok]], ids_arr[ib[ok]]
    return _Found("lateral", u, v, A, bb, rlen[ok], N[ok], off[ok], theta, center, R, u, v,
                  np.column_stack([ra[ok], rb[ok]]))


def _rotational_found(cs: CellSource, k: int, ids_k: list[int], ids_n: list[int]) -> _Found:
    """``graph.rotational_edges`` as a :class:`_Found`."""
    tol = cs.tol
    cells = cs.cells
    theta = cs.slices[k].hi
    if not ids_k or not ids_n:
        return _empty_found("rotational", (theta, theta))
    pi, pj = _box_pairs(*_bboxes(cs, ids_k), *_bboxes(cs, ids_n), tol.min_radius)
    if not len(pi):
        return _empty_found("rotational", (theta, theta))
    # the region: rows of P then rows of P', every pair at once (one gather from both
    # slices' rows); the kernel's LP decides every pair
    st = _stack(cs, ids_k + ids_n)
    A, b, rlen = _pair_rows(st, pi, pj + len(ids_k))
    C, R, worst = _exit_balls_checked(A, b, rlen, decide_at=tol.min_radius, feas=tol.feas)
    ok = _is_edge(R, worst, tol)
    if not ok.all():
        rows_ok = np.repeat(ok, rlen)
        A, b = A[rows_ok], b[rows_ok]
    C, R = C[ok], R[ok]
    center = _centres5(C, theta)
    ik = np.array([cells[i].index for i in ids_k], np.intp)[pi[ok]]
    jn = np.array([cells[i].index for i in ids_n], np.intp)[pj[ok]]
    return _Found("rotational", np.minimum(ik, jn), np.maximum(ik, jn), A, b, rlen[ok], None,
                  None, (theta, theta), center, R, ik, jn, np.full((len(ik), 2), -1, np.intp))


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
