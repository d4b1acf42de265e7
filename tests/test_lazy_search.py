"""The lazy search's bookkeeping against the computations it replaced, bit for bit: the
task-graph distances settled on demand (``lazy._TaskDistance``) against SciPy's Dijkstra on
``task_graph``; the queue's lazily computed tie-break (``lazy._TieKey``) against the float;
the lazy graph's EdgeTable against regions made edge by edge from the graph's functions."""

from __future__ import annotations

import heapq
import random

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from corral.cspace import build_cspace
from corral.cspace.build import build_inputs
from corral.cspace.rows import clear_row_cache
from corral.planning import build_graph
from corral.planning import lazy as lz
from corral.scenario import load_scenario

from .conftest import EXAMPLES


@pytest.mark.parametrize("name", ["paper", "room_32_32_4", "doorway"])
def test_task_distances_equal_scipy(name):
    """Every task's distance from one and from several source tasks (asked in a random
    order, so the on-demand Dijkstra stops at many different places)."""
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    inputs = build_inputs(sc)
    adj = lz._district_adjacency(inputs)
    M = lz.task_graph(inputs, adj)
    nd, q = len(inputs.districts), len(inputs.slices)
    src, dst, w_lat, w_rot = lz._task_weights(inputs, adj)
    lateral = [[] for _ in range(nd)]
    for a, b, w in zip(src.tolist(), dst.tolist(), w_lat.tolist(), strict=True):
        lateral[a].append((b, w))
    rng = random.Random(3)
    for sources in ([0], [q * nd - 1], rng.sample(range(q * nd), 3)):
        want = dijkstra(M, indices=sources, min_only=True)
        dist = lz._TaskDistance(q, nd, lateral, w_rot.tolist(), sources)
        order = list(range(q * nd))
        rng.shuffle(order)
        got = {x: dist(x) for x in order}
        assert [got[x] for x in range(q * nd)] == want.tolist()


def test_tie_key_orders_as_the_float():
    """Heap entries (rank, h, f, k, di) with many equal h (and equal f): the pop order with
    lazily computed keys is the order with the floats themselves."""
    rng = np.random.default_rng(0)

    class _S:
        calls = 0

        def __init__(self, f):
            self.f = f

        def __call__(self, t):
            _S.calls += 1
            return self.f[t]

    for _ in range(50):
        n = int(rng.integers(2, 40))
        tasks = [(int(rng.integers(0, 5)), int(rng.integers(0, 9))) for _ in range(n)]
        tasks = list(dict.fromkeys(tasks))
        f = {t: float(rng.choice([1.0, 2.0, np.inf, rng.random()])) for t in tasks}
        h = {t: float(rng.choice([0.5, 1.5, rng.random()])) for t in tasks}
        s = _S(f)
        a = [(1, h[t], f[t], *t) for t in tasks]
        b = [(1, h[t], lz._TieKey(s, t), *t) for t in tasks]
        heapq.heapify(a)
        heapq.heapify(b)
        assert [heapq.heappop(a)[3:] for _ in tasks] == [heapq.heappop(b)[3:] for _ in tasks]


@pytest.mark.parametrize("name", ["paper", "room_32_32_4"])
def test_lazy_edge_table_equals_the_full_graphs_regions(name):
    """Every edge of a lazy graph (an EdgeTable assembled from the tasks' flat arrays, with
    flipped lateral regions where the ends swap) has the full graph's region, bit for bit."""
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    lazy, _ = lz.lazy_graph(sc)
    full = build_graph(build_cspace(sc, workers=1))
    m = lz.cell_correspondence(lazy.cspace, full.cspace)
    assert len(lazy.edges)
    for e in lazy.edges:
        a, b = m[e.u], m[e.v]
        f = full.edge(a, b)
        assert e.kind == f.kind and (f.u, f.v) == (min(a, b), max(a, b))
        flip = (a > b) and e.kind == "lateral"  # the full edge's u is the lazy edge's v
        r, s = e.region, f.region
        for x, y in ((r.A, s.A), (r.b, s.b), (r.center, s.center)):
            assert x.tobytes() == y.tobytes()
        assert r.radius == s.radius and r.theta == s.theta
        if e.kind == "lateral":
            sign = -1.0 if flip else 1.0
            assert (sign * r.normal).tobytes() == s.normal.tobytes()
            assert sign * r.offset == s.offset
        else:
            assert r.normal is None and s.normal is None


@pytest.mark.parametrize("name", ["paper", "doorway", "room_32_32_4"])
@pytest.mark.parametrize("always_filter", [True, False])
def test_mean_filter_gives_the_exact_least_distance(name, always_filter, monkeypatch):
    """Every task of a full build, random subsets of its cells, targets at cell means (ties
    at distance 0), on vertices, nearby and far away: the filtered least equals the least of
    the per-cell NumPy means, bit for bit (the filter forced on every subset, or not)."""
    if always_filter:
        monkeypatch.setattr(lz, "MEAN_FILTER_MIN", 0)
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    inputs = build_inputs(sc)
    rng = np.random.default_rng(7)
    part = lz._Partial(inputs.slices, inputs.tol)
    checked = 0
    for k, di in inputs.tasks:
        new = lz._build_task(part, inputs, k, di)
        if not new:
            continue
        mb = lz._MeanBounds(part, part.pieces[(k, di)], new)
        means = [part.cells[i].vertices[:, :2].mean(axis=0) for i in new]
        for _ in range(6):
            ids = sorted(rng.choice(new, size=int(rng.integers(1, len(new) + 1)),
                                    replace=False).tolist())
            c = part.cells[int(rng.choice(ids))]
            target = rng.choice([0, 1, 2, 3])
            T = [means[ids[0] - new[0]], c.vertices[0, :2],
                 c.vertices[0, :2] + rng.normal(size=2), rng.normal(size=2) * 1e4][target]
            T = np.array([T[0], T[1], 0.3, 1.0, 1.0])
            want = min(float(np.hypot(*(means[i - new[0]] - T[:2]))) for i in ids)
            assert mb.least_distance(ids, T) == want
            checked += 1
    assert checked > 20


def test_static_memo_is_per_inputs_and_answers_as_cold():
    """A second search on the same inputs object reuses their query-independent part and
    builds the same tasks, cells and edges as a first one; the memo lets the inputs go."""
    import gc

    sc = load_scenario(EXAMPLES / "paper.toml")
    inputs = build_inputs(sc)
    g1, s1 = lz.lazy_graph(sc, inputs=inputs)
    st = lz._STATIC[inputs]
    g2, s2 = lz.lazy_graph(sc, inputs=inputs)
    assert lz._STATIC[inputs] is st
    clear_row_cache()  # build_inputs' own memo forgets ``inputs``: the next are fresh
    g3, s3 = lz.lazy_graph(sc)  # fresh inputs: made again
    assert lz._STATIC.get(inputs) is st and len(lz._STATIC) >= 2
    for g, s in ((g2, s2), (g3, s3)):
        assert s.order == s1.order and len(g.edges) == len(g1.edges)
        assert all(a.A.tobytes() == b.A.tobytes() for a, b in zip(g.cspace.cells,
                                                                 g1.cspace.cells, strict=True))
        assert all(e.region.center.tobytes() == f.region.center.tobytes()
                   for e, f in zip(g.edges, g1.edges, strict=True))
    n = len(lz._STATIC)
    del inputs, st, g1, g2
    gc.collect()
    assert len(lz._STATIC) < n


@pytest.mark.parametrize("name", ["paper", "room_32_32_4"])
def test_a_lazy_plan_leaves_no_reference_cycle(name):
    """A search's queue keys must not refer back to the search: a cycle keeps every built
    cell alive until the cyclic collector runs (and its runs cost milliseconds)."""
    import gc

    from corral.pipeline import plan_scenario

    sc = load_scenario(EXAMPLES / f"{name}.toml")
    plan_scenario(sc, lazy=True)
    gc.collect()
    gc.disable()
    try:
        p = plan_scenario(sc, lazy=True)
        assert p.plan is not None
        del p
        assert gc.collect() == 0
    finally:
        gc.enable()


def test_union_all_is_union_pair_by_pair():
    """``_UnionFind.union_all`` (written inline) against :meth:`union` pair by pair on random
    pairs with start and goal marks between batches: the same parents, sides, members and
    joined cells, in the same order."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 40))
        a, b = lz._UnionFind(), lz._UnionFind()
        for uf in (a, b):
            uf.add(n)
        for _ in range(int(rng.integers(1, 6))):
            for _ in range(int(rng.integers(0, 3))):
                c, bit = int(rng.integers(0, n)), int(rng.choice([1, 2]))
                a.mark(c, bit)
                b.mark(c, bit)
            m = int(rng.integers(0, 2 * n))
            us, vs = rng.integers(0, n, m).tolist(), rng.integers(0, n, m).tolist()
            a.union_all(us, vs)
            for u, v in zip(us, vs, strict=True):
                b.union(u, v)
            assert a.take_joined() == b.take_joined()
            assert [a.find(i) for i in range(n)] == [b.find(i) for i in range(n)]
            assert a.side == b.side and a.members == b.members
