"""The graph's compiled exit-region kernels (``smalllp.lateral_regions``,
``rotational_regions``) against the former NumPy path (tests/graph_oracle.py), bit for bit.

Every build runs the kernels: a lazy build's ``lateral_edges``/``rotational_edges`` and the
full build's tasks (``build_graph``) alike. They must give the oracle's edges with the same
bits: here on real cells (every slice of two scenes, random ranks and ``only_with`` sets, the
whole graph) and on hostile ones (rotated and axis-aligned grids of boxes whose facets match
within, at and just beyond the opposite-rows threshold, touching only at corners, or a gap
apart; offsets of mixed magnitudes; grids large enough for the kernels' sweep over the boxes,
ties in it, and a box with a NaN coordinate, which makes the kernel compare all pairs), and
with every region sent to HiGHS.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from corral import scenario_from_dict
from corral.cspace import build_cspace
from corral.planning import graph as G
from corral.tolerance import DEFAULT_TOL

from . import graph_oracle as O
from .conftest import small_dict


def _state(edges) -> list:
    """Everything of every ``(u, v, region)``, arrays as (dtype, shape, bytes, writeable)."""
    def arr(a):
        return None if a is None else (a.dtype.str, a.shape, a.tobytes(), a.flags.writeable)

    return [(u, v, r.kind, arr(r.A), arr(r.b), arr(r.normal), r.offset, r.theta,
             arr(r.center), r.radius) for u, v, r in edges]


def _lateral_both(cs, k, ids, only_with=None, rank=None):
    new = G.lateral_edges(cs, k, ids, only_with=only_with, rank=rank)
    ref = O._lateral_found(cs, k, ids, only_with=only_with, rank=rank).regions()
    return _state(new), _state(ref)


def _rotational_both(cs, k, ids_k, ids_n):
    new = G.rotational_edges(cs, k, ids_k, ids_n)
    ref = O._rotational_found(cs, k, ids_k, ids_n).regions()
    return _state(new), _state(ref)


@pytest.fixture(scope="module")
def small_cs():
    return build_cspace(scenario_from_dict(small_dict()), workers=1)


@pytest.fixture(scope="module", params=["small", "paper"])
def real_cs(request, small_cs, paper_planned):
    return small_cs if request.param == "small" else paper_planned.graph.cspace


def _by_slice(cs):
    by = [[] for _ in cs.slices]
    for c in cs.cells:
        by[c.slice].append(c.index)
    return by


def test_the_kernel_gives_the_numpy_paths_edges_on_every_slice(real_cs):
    cs = real_cs
    rng = np.random.default_rng(0)
    by = _by_slice(cs)
    q = len(by)
    n_lat = n_rot = 0
    for k in range(q):
        ids = by[k]
        new, ref = _lateral_both(cs, k, ids)
        assert new == ref
        n_lat += len(new)
        # a lazy build's calls: some cells new, the pairs oriented by a rank
        rank = rng.permutation(len(ids))
        some = set(rng.choice(ids, size=max(1, len(ids) // 4), replace=False).tolist()) \
            if ids else set()
        new, ref = _lateral_both(cs, k, ids, only_with=some, rank=rank)
        assert new == ref
        sub = sorted(rng.choice(ids, size=len(ids) // 2, replace=False).tolist()) if ids else []
        assert _lateral_both(cs, k, sub, only_with=set(sub[:3]))[0] == \
            _lateral_both(cs, k, sub, only_with=set(sub[:3]))[1]
        new, ref = _rotational_both(cs, k, ids, by[(k + 1) % q])
        assert new == ref
        n_rot += len(new)
    assert n_lat > 0 and n_rot > 0


def test_regions_left_to_highs_are_the_numpy_paths(small_cs, monkeypatch):
    """Every region outside a huge decision band goes to HiGHS, in both paths: the kernel's
    path re-solves the same regions alone and keeps the same edges."""
    monkeypatch.setattr(G, "LP_DECISION_GUARD_REL", 1e9)
    monkeypatch.setattr(G, "DECISION_BAND", 1e9)
    cs = small_cs
    by = _by_slice(cs)
    for k in (0, 1):
        new, ref = _lateral_both(cs, k, by[k])
        assert new == ref and new
        new, ref = _rotational_both(cs, k, by[k], by[(k + 1) % len(by)])
        assert new == ref and new


def _grid_cells(rng, n_side, jitter, scale, rotate=True):
    """Boxes of a 2 x n_side x n_side x 1 grid in (x, y, w, h), rotated by a random
    orthogonal map (or not: then many boxes share their lower x, ties in the kernels' sweep),
    with facet offsets jittered by ``jitter`` (relative to ``scale``): some facet pairs
    opposite within, at or beyond tolerance.opposite_rows, some cells only touching at a
    corner (no edge), some a gap apart."""
    Q = np.linalg.qr(rng.standard_normal((4, 4)))[0] if rotate else np.eye(4)
    cells = []
    corners = np.array(np.meshgrid(*[[0, 1]] * 4, indexing="ij")).reshape(4, -1).T
    for i in range(2):
        for j in range(n_side):
            for m in range(n_side):
                lo = np.array([i, j, m, 0.0]) * scale + 1e3 * scale * np.array([1, -2, 0.5, 3])
                hi = lo + scale
                lo = lo + jitter * scale * rng.choice([-1.0, 0.0, 1.0], 4)
                A = np.vstack([np.eye(4), -np.eye(4)]) @ Q.T
                c = 0.5 * (lo + hi)
                # offsets for the rotated frame: z = Q y, a row e.y <= hi -> (Q e).z <= hi
                b = np.concatenate([hi, -lo]) + 0.0 * c[0]
                V = (lo + (hi - lo) * corners) @ Q.T
                cells.append(SimpleNamespace(A=np.ascontiguousarray(A), b=b, vertices=V,
                                             index=len(cells)))
    return cells


#: cube sides (m) of the hostile grids: regions of radius just above and below
#: ``min_radius`` (half the side; some decided by HiGHS in the band), and large ones
SCALES = [1.9 * DEFAULT_TOL.min_radius, 2.05 * DEFAULT_TOL.min_radius,
          2.6 * DEFAULT_TOL.min_radius, 1e-3, 1.0, 37.0]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 1e-12, 5e-8, 1e-7, 2e-7, 1e-6]),
       st.sampled_from(SCALES))
def test_hostile_grids_give_the_numpy_paths_edges(seed, jitter, scale):
    """Also the kernel's thin-region test (``eg_thin``: pairs proven thinner than a quarter of
    ``min_radius`` skip their LP) keeps every edge: corner-touching cells are dropped by it,
    cells a hair thicker than ``2 min_radius`` still make their edges."""
    rng = np.random.default_rng(seed)
    tol = DEFAULT_TOL
    cells = _grid_cells(rng, 3, jitter, scale)
    sl = SimpleNamespace(lo=0.0, hi=0.5, mid=0.25)
    cs = SimpleNamespace(cells=cells, tol=tol, slices=[sl, sl])
    ids = list(range(len(cells)))
    new, ref = _lateral_both(cs, 0, ids)
    assert new == ref
    rank = rng.permutation(len(ids))
    new, ref = _lateral_both(cs, 0, ids, only_with={0, 5, 11}, rank=rank)
    assert new == ref
    half = len(ids) // 2
    new, ref = _rotational_both(cs, 0, ids[:half], ids[half - 3:])
    assert new == ref


def _oracle_graph(cs) -> list:
    """The whole graph of ``cs`` by the oracle: every slice's lateral edges and rotational
    edges to the next slice, sorted stably by ``(u, v)`` (``build_graph``'s order)."""
    by = _by_slice(cs)
    q = len(by)
    edges = []
    for k in range(q):
        edges += O._lateral_found(cs, k, by[k]).regions()
        edges += O._rotational_found(cs, k, by[k], by[(k + 1) % q]).regions()
    edges.sort(key=lambda e: (e[0], e[1]))
    return edges


def _full_build(cs, **kw) -> list:
    return [(e.u, e.v, e.region) for e in G.build_graph(cs, **kw).edges]


def test_the_full_build_is_the_oracles_graph(real_cs):
    """``build_graph`` (the kernel per slice and kind, the rows gathered from the cells
    again) against the oracle's slices assembled: the same edges, order and bits."""
    ref = _oracle_graph(real_cs)
    assert len(ref) > 100
    assert _state(_full_build(real_cs)) == _state(ref)


def test_the_full_build_with_every_region_left_to_highs_is_the_oracles(small_cs, monkeypatch):
    """Every region in the decision band: the full build's HiGHS re-solves (serial and
    through pickle, as a pool sends them) keep the oracle's edges."""
    from .test_graph_build import _PicklingExecutor

    monkeypatch.setattr(G, "LP_DECISION_GUARD_REL", 1e9)
    monkeypatch.setattr(G, "DECISION_BAND", 1e9)
    ref = _state(_oracle_graph(small_cs))
    assert ref
    assert _state(_full_build(small_cs)) == ref
    assert _state(_full_build(small_cs, executor=_PicklingExecutor())) == ref


def _hostile_cspace(rng, n_side, jitter, scale, rotate=True):
    cells = _grid_cells(rng, n_side, jitter, scale, rotate)
    for c in cells:
        c.slice = c.index % 2
    sl = SimpleNamespace(lo=0.0, hi=0.5, mid=0.25)
    return SimpleNamespace(cells=cells, tol=DEFAULT_TOL, slices=[sl, sl])


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 1e-7, 1e-6]),
       st.sampled_from(SCALES), st.booleans())
def test_large_hostile_grids_give_the_oracles_edges(seed, jitter, scale, rotate):
    """A 2 x 8 x 8 grid (128 cells, thousands of box pairs; axis-aligned ones with ties in
    the sweep's order): the lateral and rotational calls and the full build give the
    oracle's edges, also with one box's x NaN (the kernels then compare all pairs)."""
    rng = np.random.default_rng(seed)
    cs = _hostile_cspace(rng, 8, jitter, scale, rotate)
    ids = list(range(len(cs.cells)))
    half = len(ids) // 2
    for nan in (False, True):
        if nan:
            cs.cells[5].vertices[0, 0] = np.nan
        thick = scale > 3.0 * DEFAULT_TOL.min_radius  # regions thicker than min_radius
        new, ref = _lateral_both(cs, 0, ids)
        assert new == ref and (bool(new) or not thick)
        new, ref = _rotational_both(cs, 0, ids[:half], ids[half - 9:])
        assert new == ref and (bool(new) or not thick)
        assert _state(_full_build(cs)) == _state(_oracle_graph(cs))


def test_the_kernels_refuse_bad_input():
    import corral.geometry._smalllp as cs

    from .test_smalllp import _graph_bad_calls

    for exc, fn, args in _graph_bad_calls():
        with pytest.raises(exc):
            fn(*args)
    # good input, nothing to find
    A = np.vstack([np.eye(4), -np.eye(4)])
    out = cs.lateral_regions([A], [np.ones(8)], [np.zeros((1, 4))], np.zeros(1, np.int64),
                             np.zeros(1, np.int64), None, 0.0, G._kernel_params(DEFAULT_TOL))
    assert len(out) == 14 and all(len(a) == 0 for a in out[:13]) and out[13] == 0
    assert all(not a.flags.writeable for a in out[:13])


def _edge_state(edges) -> list:
    return [(e.index, *_state([(e.u, e.v, e.region)])[0]) for e in edges]


def test_a_table_of_batches_is_the_lazy_assemblys_tuple_of_edges(real_cs):
    """``batch_table(batches, remap)`` against what ``lazy._assemble`` makes of the same
    edges as ``(u, v, region)`` lists (renumbered, ``u < v`` with lateral regions flipped,
    sorted stably): the same edges, indices and bits, and the batches' ``regions()`` are
    ``lateral_edges``/``rotational_edges``."""
    from corral.geometry.hpoly import readonly
    from corral.planning.graph import Edge, batch_table, lateral_batch, rotational_batch

    def _flip(r):  # lazy._flip: the lateral region seen from the other cell
        return G.ExitRegion(r.kind, r.A, r.b, readonly(-r.normal), -r.offset, r.theta,
                            r.center, r.radius)

    cs = real_cs
    rng = np.random.default_rng(1)
    by = _by_slice(cs)
    q = len(by)
    batches = []
    for k in range(q):
        ids = by[k]
        rank = rng.permutation(len(ids))
        lat = lateral_batch(cs, k, ids, rank=rank)
        assert _state(lat.regions()) == _state(G.lateral_edges(cs, k, ids, rank=rank))
        rot = rotational_batch(cs, k, ids, by[(k + 1) % q])
        assert _state(rot.regions()) == _state(G.rotational_edges(cs, k, ids, by[(k + 1) % q]))
        batches += [lat, rot, lateral_batch(cs, k, [])]
    batches += batches[:4]  # repeated pairs: ties keep batch order
    remap = rng.permutation(len(cs.cells))
    edges = []
    for bt in batches:
        for a, b, reg in bt.regions():
            u, v = int(remap[a]), int(remap[b])
            if u > v:
                u, v = v, u
                if reg.kind == "lateral":
                    reg = _flip(reg)
            edges.append((u, v, reg))
    edges.sort(key=lambda e: (e[0], e[1]))
    ref = tuple(Edge(i, u, v, reg.kind, reg) for i, (u, v, reg) in enumerate(edges))
    table = batch_table(batches, remap)
    assert len(table) == len(ref) > 0
    assert _edge_state(table) == _edge_state(ref)
    assert {e.kind for e in table} == {"lateral", "rotational"}
    assert len(batch_table([], remap)) == 0 == len(batch_table(batches[2:3], remap))


# -- the balls' arithmetic: the kernel (smalllp.exit_balls) against the NumPy code it replaced

def _numpy_balls(A, b, rlen, N=None, off=None, *, decide_at, feas):
    """graph._exit_balls_checked's arithmetic as NumPy (6f1a6db), without its HiGHS
    re-solves: ``(C, R, worst, ok)``, ``ok`` False where HiGHS must re-solve."""
    from corral.geometry import smalllp
    from corral.geometry.hpoly import LP_DECISION_GUARD_REL

    n = len(rlen)
    if N is None:
        M = np.column_stack([A, np.sqrt(np.einsum("rd,rd->r", A, A))])
        rhs = b
        size = rlen
    else:
        Nr = np.repeat(N, rlen, axis=0)
        nn = np.repeat(np.einsum("td,td->t", N, N), rlen)
        proj = A - (np.einsum("rd,rd->r", A, Nr) / nn)[:, None] * Nr
        size = rlen + 2
        first = np.cumsum(size) - size
        M = np.zeros((int(size.sum()), 5))
        rhs = np.empty(len(M))
        dst = np.arange(len(b)) + np.repeat(2 * np.arange(n), rlen)
        M[dst, :4], M[dst, 4], rhs[dst] = A, np.sqrt(np.einsum("rd,rd->r", proj, proj)), b
        e = first + rlen
        M[e, :4], rhs[e] = N, off
        M[e + 1, :4], rhs[e + 1] = -N, -off
    starts = np.concatenate([[0], np.cumsum(size)])
    X, ok = smalllp.solve_max_last(M, rhs, starts)
    C, R = X[:, :4], X[:, 4]
    guard = np.minimum(LP_DECISION_GUARD_REL * np.maximum(1.0, np.maximum.reduceat(
        np.abs(rhs), starts[:-1])), G.DECISION_BAND * decide_at)
    ok &= np.abs(R - decide_at) > guard
    worst = G._centre_violation(A, b, rlen, C, N, off)
    ok &= ~((R > decide_at) & (worst > G.CENTER_FEAS_SHARE * feas))
    return C, R, worst, ok


def _kernel_balls(A, b, rlen, N=None, off=None, *, decide_at, feas):
    from corral.geometry import smalllp
    from corral.geometry.hpoly import LP_DECISION_GUARD_REL

    n = len(rlen)
    X, ok, worst = np.empty((n, 5)), np.empty(n, bool), np.empty(n)
    smalllp.exit_balls(np.ascontiguousarray(A), np.ascontiguousarray(b),
                       np.concatenate([[0], np.cumsum(rlen)]).astype(np.int64), N, off,
                       (feas, 1.0, 0.0, decide_at, LP_DECISION_GUARD_REL,
                        G.DECISION_BAND * decide_at, G.CENTER_FEAS_SHARE * feas), X, ok, worst)
    return X[:, :4], X[:, 4], worst, ok


def _blocks(cs):
    """Every lateral candidate's and rotational box pair's region of ``cs`` (rows, rhs, rlen,
    normals, offsets), as the full build gathers them."""
    out = []
    q = len(cs.slices)
    by = [[i for i, c in enumerate(cs.cells) if getattr(c, "slice", 0) == k] for k in range(q)]
    for k in range(q):
        ids, nxt = by[k], by[(k + 1) % q]
        if not ids:
            continue
        st = O._stack(cs, ids)
        C4 = O._lateral_pairs(cs, ids, st)
        ia, ib, ra, rb = C4.T
        A, b, rlen = O._pair_rows(st, ia, ib, ra, rb)
        out.append((A, b, rlen, st.A[st.off[ia] + ra], st.b[st.off[ia] + ra]))
        if nxt:
            pi, pj = O._box_pairs(*O._bboxes(cs, ids), *O._bboxes(cs, nxt), cs.tol.min_radius)
            A, b, rlen = O._pair_rows(O._stack(cs, ids + nxt), pi, pj + len(ids))
            out.append((A, b, rlen, None, None))
    return out


def _same_balls(blocks, tol, decide_ats):
    n = 0
    for A, b, rlen, N, off in blocks:
        if not len(rlen):
            continue
        for d in decide_ats:
            ref = _numpy_balls(A, b, rlen, N, off, decide_at=d, feas=tol.feas)
            new = _kernel_balls(A, b, rlen, N, off, decide_at=d, feas=tol.feas)
            for x, y in zip(ref, new, strict=True):
                assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True)
            # and the sign of zero (array_equal counts -0.0 == 0.0)
            assert ref[1].tobytes() == new[1].tobytes() and ref[0].tobytes() == new[0].tobytes()
            n += len(rlen)
    return n


def test_the_balls_kernel_is_the_numpy_arithmetic_on_real_regions(real_cs):
    tol = real_cs.tol
    assert _same_balls(_blocks(real_cs), tol, [0.0, tol.min_radius, 0.3]) > 100


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 1e-7, 1e-6]), st.sampled_from(SCALES))
def test_the_balls_kernel_is_the_numpy_arithmetic_on_hostile_regions(seed, jitter, scale):
    """Rotated grids (every product and sum of mixed signs and magnitudes), the decision band
    and the centre test exercised (``decide_at`` at the regions' radii)."""
    rng = np.random.default_rng(seed)
    cells = _grid_cells(rng, 3, jitter, scale)
    for c in cells:
        c.slice = c.index % 2
    sl = SimpleNamespace(lo=0.0, hi=0.5, mid=0.25)
    cs = SimpleNamespace(cells=cells, tol=DEFAULT_TOL, slices=[sl, sl])
    blocks = _blocks(cs)
    # a region with one row dropped: rlen < 5 (not certified), a row of zeros' norm
    A, b, rlen, N, off = blocks[0]
    if len(rlen):
        blocks.append((A[:3], b[:3], np.array([3]), N[:1], off[:1]))
        blocks.append((np.zeros((6, 4)), np.ones(6), np.array([6]), None, None))
    _same_balls(blocks, DEFAULT_TOL, [0.0, DEFAULT_TOL.min_radius, scale / 2])


def test_cells_of_any_layout_give_the_same_edges(small_cs):
    """A cell source whose arrays are Fortran-ordered, or strided (not
    the kernels' C-contiguous float64) gets the same edges (the wrapper copies them)."""
    by = _by_slice(small_cs)
    cells = [SimpleNamespace(A=np.asfortranarray(c.A), b=np.repeat(c.b, 2)[::2],
                             vertices=np.asfortranarray(c.vertices), index=c.index)
             for c in small_cs.cells]
    odd = SimpleNamespace(cells=cells, tol=small_cs.tol, slices=small_cs.slices)
    for k in (0, 1):
        assert _state(G.lateral_edges(odd, k, by[k])) == \
            _state(G.lateral_edges(small_cs, k, by[k]))
        nxt = by[(k + 1) % len(by)]
        assert _state(G.rotational_edges(odd, k, by[k], nxt)) == \
            _state(G.rotational_edges(small_cs, k, by[k], nxt))


def test_the_edge_table_kernel_refuses_bad_batches():
    import corral.geometry._smalllp as cs

    lat = G.lateral_batch(SimpleNamespace(cells=[], tol=DEFAULT_TOL,
                                          slices=[SimpleNamespace(lo=0.0, hi=0.5, mid=0.25)]),
                          0, [])
    z = np.zeros(0, np.int64)
    one = np.zeros(1, np.int64)
    good = (True, one, one, one + 1, np.zeros((1, 4)), np.zeros(1), np.zeros((1, 4)),
            np.zeros(1), 0.0, 0.5, np.zeros((1, 5)), np.zeros(1))
    assert len(cs.edge_table([good], one)[0]) == 1
    assert len(G.batch_table([lat], z)) == 0

    def bad(i, x):
        return [tuple(x if j == i else a for j, a in enumerate(good))]

    for exc, batches, remap in [
            (TypeError, (good,), one), (TypeError, [list(good)], one),
            (TypeError, [good], one.astype(np.int32)),
            (ValueError, bad(1, np.array([5], np.int64)), one),  # a cell outside remap
            (ValueError, bad(3, np.array([-1], np.int64)), one),
            (ValueError, bad(3, np.array([2], np.int64)), one),  # rows do not add up
            (TypeError, bad(6, None), one),  # a lateral batch without normals
            (ValueError, [(False, *good[1:])], one),  # a rotational batch with them
            (ValueError, bad(10, np.zeros((1, 4))), one),
            (TypeError, bad(8, "x"), one)]:
        with pytest.raises(exc):
            cs.edge_table(batches, remap)


def test_any_rank_in_the_same_order_gives_the_same_edges(small_cs):
    """``rank`` only orients pairs: a list of other integers in the same order (a lazy
    build's ``district * n + id``) gives the same edges as its argsort ranks."""
    by = _by_slice(small_cs)
    n = len(small_cs.cells)
    for k in (0, 1):
        ids = by[k]
        key = [small_cs.cells[i].district * n + i for i in ids]
        rank = np.argsort(np.lexsort((ids, [small_cs.cells[i].district for i in ids])))
        a = G.lateral_batch(small_cs, k, ids, rank=key).regions()
        assert _state(a) == _state(G.lateral_edges(small_cs, k, ids, rank=rank))


def _two_boxes(gap):
    """Two unit boxes side by side, ``gap`` (m) apart, in a rotated frame (so that their
    bounding boxes overlap and only the opposite-rows margin decides): in box coordinates
    ``y``, cell 0's facet ``y_0 <= 1`` and cell 1's ``-y_0 <= -(1 + gap)``; ``z = Q y``."""
    Q, _ = np.linalg.qr(np.random.default_rng(7).standard_normal((4, 4)))
    A = np.vstack([np.eye(4), -np.eye(4)]) @ Q.T
    corners = np.array(np.meshgrid(*[[0, 1]] * 4, indexing="ij")).reshape(4, -1).T
    cells = []
    for x0 in (0.0, 1.0 + gap):
        lo = np.array([x0, 0.0, 0.0, 0.0])
        cells.append(SimpleNamespace(A=np.ascontiguousarray(A), b=np.concatenate([lo + 1.0, -lo]),
                                     vertices=(lo + corners) @ Q.T, index=len(cells)))
    return cells


@pytest.mark.parametrize("feas", [1e-9, 1e-12, 1e-7])
@pytest.mark.parametrize("gap", [0.0, 3e-12, 3e-10, 9e-9, 3e-8, 3e-7])
def test_every_lateral_edge_is_a_facet_of_both_cells_as_the_controller_tests_it(feas, gap):
    """The candidate margin is derived from the tolerances (``tolerance.opposite_rows``): with
    any ``feas``, an edge is made only where the controller (``control.feedback``) accepts its
    hyperplane as a facet of both cells (normals within ``FACET_MATCH * match``, offsets within
    ``FACET_MATCH * feas``), and a gap within that margin still makes the edge. With the
    former constant 1e-8, ``feas = 1e-12`` and a gap of 3e-10 m made an edge the controller
    refused (as the near-degenerate scenes of tests/test_sim.py did at the defaults)."""
    from corral.tolerance import FACET_MATCH, Tolerance, opposite_rows

    tol = Tolerance(feas=feas)
    cells = _two_boxes(gap)
    sl = SimpleNamespace(lo=0.0, hi=0.5, mid=0.25)
    cs = SimpleNamespace(cells=cells, tol=tol, slices=[sl, sl])
    new, ref = _lateral_both(cs, 0, [0, 1])
    assert new == ref
    edges = G.lateral_edges(cs, 0, [0, 1])
    for u, v, reg in edges:
        for c, sg in ((cells[u], 1.0), (cells[v], -1.0)):
            dev = np.max(np.abs(c.A - sg * reg.normal), axis=1)
            assert np.any((dev <= FACET_MATCH * tol.match)
                          & (np.abs(c.b - sg * reg.offset) <= FACET_MATCH * tol.feas))
    # the margin decides: within it the pair is an edge (the boxes overlap in y, w, h)
    assert bool(edges) == (gap <= opposite_rows(tol) * tol.length)


def _numpy_region_rows(cs, first, second, skip, lateral):
    """The former ``graph._table``'s gather (6f1a6db..bc238a1): every cell's rows stacked,
    the runs of :func:`O._rows_but` as one index array, the hyperplanes' rows."""
    st = O._stack(cs, list(range(len(cs.cells))))
    na, nb = st.nrows[first], st.nrows[second]
    src = O._rows_but(st.off[first], na, st.off[second], nb, skip[:, 0], skip[:, 1])
    rows = np.concatenate([[0], np.cumsum(na + nb - (skip[:, 0] >= 0) - (skip[:, 1] >= 0))])
    normal, offset = np.full((len(first), 4), np.nan), np.zeros(len(first))
    hyper = st.off[first[lateral]] + skip[lateral, 0]
    normal[lateral], offset[lateral] = st.A[hyper], st.b[hyper]
    return st.A[src], st.b[src], rows.astype(np.int64), normal, offset


def test_region_rows_are_the_numpy_gather(real_cs):
    """``smalllp.region_rows`` (the full build's table rows) against the NumPy gather it
    replaced, on random regions of real cells: a row left out of either cell or none, the
    first and the last row of a cell included; the same arrays, dtypes and bytes, read-only."""
    from corral.geometry import smalllp

    cs = real_cs
    rng = np.random.default_rng(3)
    n, m = len(cs.cells), 500
    first, second = rng.integers(0, n, m), rng.integers(0, n, m)
    nr = np.array([len(c.b) for c in cs.cells])
    skip = np.column_stack([rng.integers(-1, nr[first]), rng.integers(-1, nr[second])])
    skip[:5, 0], skip[5:10, 1] = nr[first[:5]] - 1, 0
    lateral = skip[:, 0] >= 0
    lateral[::7] = False
    got = smalllp.region_rows([c.A for c in cs.cells], [c.b for c in cs.cells], first, second,
                              skip, lateral)
    want = _numpy_region_rows(cs, first, second, skip, lateral)
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype and g.shape == w.shape and g.tobytes() == w.tobytes()
        assert not g.flags.writeable
    z = np.zeros(0, np.int64)
    empty = smalllp.region_rows([], [], z, z, np.zeros((0, 2), np.int64), np.zeros(0, bool))
    assert [a.shape for a in empty] == [(0, 4), (0,), (1,), (0, 4), (0,)]


def _region_rows_bad_calls():
    from corral.geometry import smalllp

    A, b = np.vstack([np.eye(4), -np.eye(4)]), np.ones(8)
    one, sk = np.zeros(1, np.int64), np.array([[0, -1]], np.int64)
    lat = np.ones(1, bool)
    good = ([A], [b], one, one, sk, lat)

    def w(i, x):
        return tuple(x if j == i else a for j, a in enumerate(good))

    f = smalllp.region_rows
    return [
        (TypeError, f, w(0, (A,))), (ValueError, f, w(1, [b, b])),
        (TypeError, f, w(0, [A.astype(np.float32)])), (ValueError, f, w(0, [A[:, :3].copy()])),
        (ValueError, f, w(1, [b[:7]])), (TypeError, f, w(1, [None])),
        (ValueError, f, w(2, one + 1)), (ValueError, f, w(3, one - 1)),  # not a cell
        (ValueError, f, w(4, np.array([[8, -1]], np.int64))),  # not one of its rows
        (ValueError, f, w(4, np.array([[0, -2]], np.int64))),
        (ValueError, f, w(4, np.array([[-1, 0]], np.int64))),  # a lateral region's row
        (ValueError, f, w(4, np.zeros((1, 3), np.int64))),
        (ValueError, f, w(3, np.zeros(2, np.int64))),  # not one per region
        (TypeError, f, w(5, one)), (TypeError, f, w(2, one.astype(np.int32))),
        (TypeError, f, w(3, [0])),
        (ValueError, f, w(4, np.asfortranarray(np.zeros((2, 2), np.int64))[:1])),
    ], good


def test_region_rows_refuses_bad_input_without_leaking():
    """Wrong types, shapes, cells or rows raise TypeError/ValueError (the kernel indexes raw
    buffers), and 10^4 bad calls with good ones between them do not grow the memory."""
    from corral.geometry import smalllp

    from .conftest import assert_bounded_memory

    calls, good = _region_rows_bad_calls()
    for exc, fn, args in calls:
        with pytest.raises(exc):
            fn(*args)
    A, b, rows, N, off = smalllp.region_rows(*good)
    assert rows.tolist() == [0, 15] and N.tobytes() == good[0][0][0].tobytes() and off[0] == 1
    assert_bounded_memory(calls, lambda: smalllp.region_rows(*good))


def test_a_full_build_of_cells_of_any_layout_is_the_same_graph(small_cs):
    """``build_graph`` on cells whose arrays are Fortran-ordered or strided (the kernels and
    the rows' gather copy them): the same table as on the C-space's own cells."""
    cells = [SimpleNamespace(A=np.asfortranarray(c.A), b=np.repeat(c.b, 2)[::2],
                             vertices=np.asfortranarray(c.vertices), index=c.index,
                             slice=c.slice)
             for c in small_cs.cells]
    odd = SimpleNamespace(cells=cells, tol=small_cs.tol, slices=small_cs.slices)
    assert _state(_full_build(odd)) == _state(_full_build(small_cs))


def _wedge_pair(t, wedge_first, rng):
    """Two cells across the hyperplane ``y_0 = 0`` in a random rotated frame ``z = Q y``: a
    box ``[0, 1] x [-1, 1]^3`` on one side (``[-1, 0]``, mirrored) and a wedge on the other,
    ``0 <= ±y_0 <= t (1 + y_1)``, ``|y_1|, |y_2|, |y_3| <= 1``: a facet at the angle
    ``atan(t)`` to the exit hyperplane. The exit region is the cube ``|y_i| <= 1`` in the
    hyperplane (radius 1, centre 0), where the wedge is ``t`` thick along the normal.
    ``wedge_first``: the wedge is cell 0 (the u cell, left along -normal), else cell 1."""
    Q = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    s = np.hypot(1.0, t)
    # box coordinates: rows y . a <= b; the wedge on the side sg * y_0 >= 0
    sg = -1.0 if wedge_first else 1.0
    side = np.array([[0.0, 1, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, -1, 0],
                     [0, 0, 0, 1], [0, 0, 0, -1]])
    wedge_A = np.vstack([[-sg, 0, 0, 0], [sg / s, -t / s, 0, 0], side])
    wedge_b = np.concatenate([[0.0, t / s], np.ones(6)])
    box_A = np.vstack([[-sg, 0, 0, 0], [sg, 0, 0, 0], side])
    box_b = np.concatenate([[1.0, 0.0], np.ones(6)])
    cube = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T
    on = np.column_stack([np.zeros(8), cube])
    wedge_V = np.vstack([on, np.column_stack([sg * t * (1 + cube[:, 0]), cube])])
    box_V = np.vstack([on, np.column_stack([np.full(8, -sg), cube])])
    cells = []
    for A, b, V in ((wedge_A, wedge_b, wedge_V), (box_A, box_b, box_V))[::1 if wedge_first
                                                                          else -1]:
        cells.append(SimpleNamespace(A=np.ascontiguousarray(A @ Q.T), b=b,
                                     vertices=np.ascontiguousarray(V @ Q.T),
                                     index=len(cells), slice=0))
    return cells


@pytest.mark.parametrize("wedge_first", [True, False])
@pytest.mark.parametrize("room", [0.3, 1.5, 1.9, 2.1, 2.6, 10.0, 1e4])
@pytest.mark.parametrize("highs", [False, True])
def test_an_exit_centre_without_room_on_one_side_makes_no_edge(wedge_first, room, highs,
                                                               monkeypatch):
    """A wedge cell whose facet is at a tiny angle to the exit hyperplane: the region (radius
    1) is far thicker than ``min_radius``, yet at its centre the wedge is ``room × tol.feas``
    thick along the normal. The kernel, its HiGHS re-solves (``highs``: every region in the
    decision band), the full build and the oracle agree, and make the edge iff the room is
    more than ``EXIT_ROOM × tol.feas``, on either side of the hyperplane; a step of
    ``1.5 tol.feas`` across then lands in the other cell and outside the first."""
    if highs:
        monkeypatch.setattr(G, "LP_DECISION_GUARD_REL", 1e9)
        monkeypatch.setattr(G, "DECISION_BAND", 1e9)
    tol = DEFAULT_TOL
    rng = np.random.default_rng(int(room * 10) + 2 * wedge_first)
    cells = _wedge_pair(room * tol.feas, wedge_first, rng)
    sl = SimpleNamespace(lo=0.0, hi=0.5, mid=0.25)
    cs = SimpleNamespace(cells=cells, tol=tol, slices=[sl, sl])  # slice 1 empty
    new, ref = _lateral_both(cs, 0, [0, 1])
    assert new == ref
    assert len(new) == (room > G.EXIT_ROOM)
    assert _state(_full_build(cs)) == _state(_oracle_graph(cs)) == ref
    for u, v, reg in G.lateral_edges(cs, 0, [0, 1]):
        assert reg.radius > 0.99
        c4 = reg.center[[0, 1, 3, 4]]
        for step, inside, outside in ((1.5 * tol.feas, cells[v], cells[u]),
                                      (-1.5 * tol.feas, cells[u], cells[v])):
            z = c4 + step * reg.normal
            assert np.all(inside.A @ z <= inside.b + tol.feas)
            assert np.any(outside.A @ z > outside.b + tol.feas)
