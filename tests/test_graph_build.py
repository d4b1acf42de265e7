"""The cell graph build: vectorised per-slice tasks, any executor, bit-identical results.

The reference is a plain loop over the slices and over the candidate pairs (no padding, no
gathers), with the same vertex tests and the same LP blocks in the same order, so the same
Chebyshev centres to the last bit.
"""

from __future__ import annotations

import pickle
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from corral import scenario_from_dict
from corral.cspace import build_cspace
from corral.cspace import parallel as par
from corral.geometry.hpoly import chebyshev_balls
from corral.planning import build_graph
from corral.planning import graph as G

from .conftest import small_dict


@pytest.fixture(scope="module")
def small_cs():
    return build_cspace(scenario_from_dict(small_dict()), workers=1)


@pytest.fixture(scope="module")
def small_graph(small_cs):
    return build_graph(small_cs)


def _state(edges) -> list:
    """Everything of every edge, arrays as (dtype, shape, bytes)."""
    def arr(a):
        return None if a is None else (a.dtype.str, a.shape, a.tobytes())

    out = []
    for item in edges:
        u, v, r = (item.u, item.v, item.region) if isinstance(item, G.Edge) else item
        out.append((u, v, r.kind, arr(r.A), arr(r.b), arr(r.normal), r.offset, r.theta,
                    arr(r.center), r.radius))
    return out


# -- the reference: a plain loop ------------------------------------------------------------

def _ref_candidates(cs, ids):
    cells, L = cs.cells, cs.tol.length
    F = np.vstack([np.column_stack([cells[i].A, cells[i].b / L]) for i in ids])
    own = np.concatenate([np.full(len(cells[i].b), i) for i in ids])
    row = np.concatenate([np.arange(len(cells[i].b)) for i in ids])
    D = cKDTree(F).sparse_distance_matrix(cKDTree(-F), 1e-7, output_type="ndarray")
    found: dict[tuple[int, int], tuple[int, int]] = {}
    for p, q in sorted(zip(D["i"].tolist(), D["j"].tolist(), strict=True)):
        if own[p] < own[q]:
            found.setdefault((int(own[p]), int(own[q])), (int(row[p]), int(row[q])))
    return sorted((a, b, ra, rb) for (a, b), (ra, rb) in found.items())


def _ref_facet_separated(P, Q, ra, rb, tight, eps):
    n, off = P.A[ra], P.b[ra]
    on = np.abs(np.einsum("vd,d->v", P.vertices, n) - off) <= tight
    if not on.any():
        return True
    pn = np.sqrt(np.clip(1.0 - np.einsum("rd,d->r", Q.A, n) ** 2, 0.0, None))
    rows = [r for r in range(len(Q.b)) if r != rb and pn[r] > 1e-6]
    S = (np.einsum("vd,rd->vr", P.vertices[on], Q.A[rows]) - Q.b[rows]) / pn[rows]
    return bool(np.any(S.min(axis=0) >= -eps))


def _ref_separated(P, Q, eps):
    """A row of P with every vertex of Q on or beyond it (or the other way round)."""
    return any(bool(np.any((np.einsum("vd,rd->vr", Y.vertices, X.A) - X.b).min(axis=0) >= -eps))
               for X, Y in ((P, Q), (Q, P)))


def _ref_edges(cs):
    cells, tol, q = cs.cells, cs.tol, len(cs.slices)
    by = [[c.index for c in cells if c.slice == k] for k in range(q)]
    raw = []
    for k in range(q):
        sl = cs.slices[k]
        todo = []
        for a, b, ra, rb in _ref_candidates(cs, by[k]):
            P, Q = cells[a], cells[b]
            if (np.any(P.bbox[1] < Q.bbox[0] - tol.feas)
                    or np.any(Q.bbox[1] < P.bbox[0] - tol.feas)):
                continue
            if (_ref_facet_separated(P, Q, ra, rb, G._tight_tol(cs, P), tol.feas)
                    or _ref_facet_separated(Q, P, rb, ra, G._tight_tol(cs, Q), tol.feas)):
                continue
            A = np.vstack([np.delete(P.A, ra, axis=0), np.delete(Q.A, rb, axis=0)])
            bb = np.concatenate([np.delete(P.b, ra), np.delete(Q.b, rb)])
            todo.append((a, b, A, bb, P.A[ra], float(P.b[ra])))
        if todo:
            C, R = chebyshev_balls([(A, bb, n[None, :], [o]) for _, _, A, bb, n, o in todo])
            for (a, b, A, bb, n, o), c, r in zip(todo, C, R, strict=True):
                if r > tol.min_radius:
                    raw.append((a, b, G.ExitRegion(
                        "lateral", A, bb, n, o, (sl.lo, sl.hi),
                        np.array([c[0], c[1], sl.mid, c[2], c[3]]), float(r))))
        th = sl.hi
        todo = []
        for i in by[k]:
            for j in by[(k + 1) % q]:
                P, Q = cells[i], cells[j]
                if not np.all((P.bbox[0] < Q.bbox[1] - tol.min_radius)
                              & (Q.bbox[0] < P.bbox[1] - tol.min_radius)):
                    continue
                if not _ref_separated(P, Q, tol.feas):
                    todo.append((P, Q, np.vstack([P.A, Q.A]), np.concatenate([P.b, Q.b])))
        if todo:
            C, R = chebyshev_balls([(A, b) for _, _, A, b in todo])
            for (P, Q, A, b), c, r in zip(todo, C, R, strict=True):
                if r > tol.min_radius:
                    raw.append((min(P.index, Q.index), max(P.index, Q.index), G.ExitRegion(
                        "rotational", A, b, None, 0.0, (th, th),
                        np.array([c[0], c[1], th, c[2], c[3]]), float(r))))
    raw.sort(key=lambda t: (t[0], t[1]))
    return raw


def test_the_graph_is_bit_identical_to_a_plain_loop_over_slices_and_pairs(small_cs,
                                                                           small_graph):
    ref = _ref_edges(small_cs)
    assert len(ref) == len(small_graph.edges) > 0
    assert _state(small_graph.edges) == _state(ref)
    assert {e.kind for e in small_graph.edges} == {"lateral", "rotational"}


def test_exit_region_arrays_are_read_only(small_graph):
    for e in small_graph.edges:
        r = e.region
        arrays = [r.A, r.b, r.center] + ([r.normal] if r.normal is not None else [])
        assert not any(a.flags.writeable for a in arrays)


# -- executors -------------------------------------------------------------------------------

class _PicklingExecutor:
    """In this process, but like a pool: the shared data and every item and result go through
    pickle, and the tasks run in reverse order (results still returned in item order)."""

    description = "pickling test executor"

    def __init__(self):
        self.calls = 0

    def map(self, fn, shared, items, progress=None):
        shared = pickle.loads(pickle.dumps(shared))
        out = [None] * len(items)
        for i in reversed(range(len(items))):
            it = pickle.loads(pickle.dumps(items[i]))
            out[i] = pickle.loads(pickle.dumps(fn(shared, it)))
            self.calls += 1
        return out


def test_any_executor_gives_the_serial_graph(small_cs, small_graph):
    ex = _PicklingExecutor()
    g = build_graph(small_cs, executor=ex)
    assert ex.calls == 2 * len(small_cs.slices)
    assert _state(g.edges) == _state(small_graph.edges)
    assert [e.index for e in g.edges] == list(range(len(g.edges)))
    assert not any(e.region.A.flags.writeable or e.region.center.flags.writeable
                   for e in g.edges)  # read-only again after the trip through pickle


def test_a_real_pool_of_two_gives_the_serial_graph(small_cs, small_graph):
    g = build_graph(small_cs, workers=2)
    assert _state(g.edges) == _state(small_graph.edges)


def test_auto_stays_serial_on_a_small_graph(small_cs, small_graph, monkeypatch):
    class NoPool:
        def __init__(self, *a, **k):
            raise AssertionError("auto started a process pool for a small graph")

    monkeypatch.setattr(par, "ProcessExecutor", NoPool)
    g = build_graph(small_cs, workers="auto")
    assert _state(g.edges) == _state(small_graph.edges)


def test_bad_workers_are_refused(small_cs):
    from corral.errors import ScenarioError

    with pytest.raises(ScenarioError):
        build_graph(small_cs, workers=0)


# -- the per-slice helpers (also called by the lazy builder) ----------------------------------

def test_helpers_work_on_any_object_with_cells_tol_slices(small_cs, small_graph):
    """``lateral_edges``/``rotational_edges`` on a stand-in (as a lazy build passes): the
    same edges as the full graph; ``only_with`` keeps exactly the pairs touching the set."""
    part = SimpleNamespace(cells=list(small_cs.cells), tol=small_cs.tol,
                           slices=small_cs.slices)
    k, q = 1, len(small_cs.slices)
    ids = [c.index for c in small_cs.cells if c.slice == k]
    nxt = [c.index for c in small_cs.cells if c.slice == (k + 1) % q]
    full = {(e.u, e.v): e for e in small_graph.edges}
    lat = G.lateral_edges(part, k, ids)
    rot = G.rotational_edges(part, k, ids, nxt)
    assert lat and rot
    assert _state(lat) == _state([(u, v, full[(u, v)].region) for u, v, _ in lat])
    assert _state(rot) == _state([(u, v, full[(u, v)].region) for u, v, _ in rot])
    assert {(u, v) for u, v, _ in lat} == {(e.u, e.v) for e in small_graph.edges
                                           if e.kind == "lateral" and e.u in ids}
    some = set(ids[::3])
    sub = G.lateral_edges(part, k, ids, only_with=some)
    assert {(u, v) for u, v, _ in sub} == {(u, v) for u, v, _ in lat
                                           if u in some or v in some}
    assert G.lateral_edges(part, k, ids, only_with=set()) == []
    assert G.lateral_edges(part, k, []) == [] and G.rotational_edges(part, k, ids, []) == []


def test_padded_repeats_each_cells_last_row_and_vertex(small_cs):
    ids = [c.index for c in small_cs.cells if c.slice == 0][:7]
    A, b, V = G._padded(small_cs, ids)
    for t, i in enumerate(ids):
        c = small_cs.cells[i]
        n, m = len(c.b), len(c.vertices)
        assert np.array_equal(A[t, :n], c.A) and np.array_equal(b[t, :n], c.b)
        assert np.array_equal(V[t, :m], c.vertices)
        assert (A[t, n:] == c.A[-1]).all() and (V[t, m:] == c.vertices[-1]).all()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 50), st.integers(0, 6)), max_size=12))
def test_ragged_is_a_concatenation_of_ranges(runs):
    starts = np.array([s for s, _ in runs], np.intp)
    lengths = np.array([n for _, n in runs], np.intp)
    want = [x for s, n in runs for x in range(s, s + n)]
    assert G._ragged(starts, lengths).tolist() == want


def test_the_paper_graph_is_bit_identical_to_the_plain_loop(paper_planned):
    g = paper_planned.graph
    assert _state(g.edges) == _state(_ref_edges(g.cspace))
