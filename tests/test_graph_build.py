"""The cell graph build: one compiled kernel call per slice and kind, any executor,
bit-identical results.

The reference is a plain loop over the slices and over the candidate pairs (no gathers, no
sweep, no R-tree), each pair's LP solved alone: the kernel solves every region as its own
block, so the build gives the same Chebyshev centres to the last bit. The former NumPy path
(tests/graph_oracle.py, the kernels' oracle) is checked here too: its candidates against a
kd-tree, its balls against HiGHS.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from corral import scenario_from_dict
from corral.cspace import build_cspace
from corral.cspace import parallel as par
from corral.geometry.hpoly import chebyshev_ball, chebyshev_balls
from corral.planning import build_graph
from corral.planning import graph as G
from corral.table import ranges
from corral.tolerance import DEFAULT_TOL, opposite_rows

from . import graph_oracle as O
from .conftest import small_dict

#: the rows' feasibility slack the graph passes (tol.feas of a unit-scale scene)
FEAS = DEFAULT_TOL.feas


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


def _ref_ball(A, b, n=None, o=None):
    """One region's ball, solved alone (a batch of one)."""
    if n is None:
        C, R = O._exit_balls(A, b, np.array([len(b)]), feas=FEAS)
    else:
        C, R = O._exit_balls(A, b, np.array([len(b)]), n[None, :], np.array([o]), feas=FEAS)
    return C[0], float(R[0])


def _ref_edges(cs):
    cells, tol, q = cs.cells, cs.tol, len(cs.slices)
    by = [[c.index for c in cells if c.slice == k] for k in range(q)]
    raw = []
    for k in range(q):
        sl = cs.slices[k]
        for a, b, ra, rb in _ref_candidates(cs, by[k]):
            P, Q = cells[a], cells[b]
            if (np.any(P.bbox[1] < Q.bbox[0] - tol.feas)
                    or np.any(Q.bbox[1] < P.bbox[0] - tol.feas)):
                continue
            A = np.vstack([np.delete(P.A, ra, axis=0), np.delete(Q.A, rb, axis=0)])
            bb = np.concatenate([np.delete(P.b, ra), np.delete(Q.b, rb)])
            c, r = _ref_ball(A, bb, P.A[ra], float(P.b[ra]))
            if r > tol.min_radius:
                raw.append((a, b, G.ExitRegion(
                    "lateral", A, bb, P.A[ra], float(P.b[ra]), (sl.lo, sl.hi),
                    np.array([c[0], c[1], sl.mid, c[2], c[3]]), r)))
        th = sl.hi
        for i in by[k]:
            for j in by[(k + 1) % q]:
                P, Q = cells[i], cells[j]
                if not np.all((P.bbox[0] < Q.bbox[1] - tol.min_radius)
                              & (Q.bbox[0] < P.bbox[1] - tol.min_radius)):
                    continue
                A, b = np.vstack([P.A, Q.A]), np.concatenate([P.b, Q.b])
                c, r = _ref_ball(A, b)
                if r > tol.min_radius:
                    raw.append((min(P.index, Q.index), max(P.index, Q.index), G.ExitRegion(
                        "rotational", A, b, None, 0.0, (th, th),
                        np.array([c[0], c[1], th, c[2], c[3]]), r)))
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


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 50), st.integers(0, 6)), max_size=12))
def test_ragged_is_a_concatenation_of_ranges(runs):
    starts = np.array([s for s, _ in runs], np.intp)
    lengths = np.array([n for _, n in runs], np.intp)
    want = [x for s, n in runs for x in range(s, s + n)]
    assert ranges(starts, lengths).tolist() == want


def test_the_paper_graph_is_bit_identical_to_the_plain_loop(paper_planned):
    g = paper_planned.graph
    assert _state(g.edges) == _state(_ref_edges(g.cspace))


# -- the LP kernel, the box pairs, the edge table ---------------------------------------------

def _candidate_blocks(cs):
    """Every LP the build solves (lateral candidates after the box test, rotational box
    pairs), as (rows, rhs, rlen, normals, offsets) per kind, from the build's own gathers."""
    out = []
    q = len(cs.slices)
    for k in range(q):
        ids = [c.index for c in cs.cells if c.slice == k]
        nxt = [c.index for c in cs.cells if c.slice == (k + 1) % q]
        st = O._stack(cs, ids)
        C4 = O._lateral_candidates(cs, ids, st)
        pos = {i: t for t, i in enumerate(ids)}
        ia = np.array([pos[a] for a in C4[:, 0]], np.intp)
        ib = np.array([pos[b] for b in C4[:, 1]], np.intp)
        A, b, rlen = O._pair_rows(st, ia, ib, C4[:, 2], C4[:, 3])
        out.append((A, b, rlen, st.A[st.off[ia] + C4[:, 2]], st.b[st.off[ia] + C4[:, 2]]))
        pi, pj = O._box_pairs(*O._bboxes(cs, ids), *O._bboxes(cs, nxt), cs.tol.min_radius)
        A, b, rlen = O._pair_rows(O._stack(cs, ids + nxt), pi, pj + len(ids))
        out.append((A, b, rlen, None, None))
    return out


def _highs(A, b, rlen, N, off):
    starts = np.concatenate([[0], np.cumsum(rlen)])
    blocks = [(A[s:e], b[s:e]) if N is None else (A[s:e], b[s:e], N[t][None, :], [off[t]])
              for t, (s, e) in enumerate(zip(starts[:-1], starts[1:], strict=True))]
    return chebyshev_balls(blocks)


@pytest.mark.parametrize("which", ["small", "paper"])
def test_the_kernel_decides_every_candidate_as_highs_does(which, small_cs, paper_planned):
    """The kernel decides every candidate pair (no vertex tests before it): the same edges as
    HiGHS would give, and the same radii up to HiGHS' tolerance, on all candidates."""
    cs = small_cs if which == "small" else paper_planned.graph.cspace
    tol = cs.tol
    n_no = 0
    for A, b, rlen, N, off in _candidate_blocks(cs):
        if not len(rlen):
            continue
        _, R = O._exit_balls(A, b, rlen, N, off, feas=FEAS)
        _, Rh = _highs(A, b, rlen, N, off)
        assert np.array_equal(R > tol.min_radius, Rh > tol.min_radius)
        yes = Rh > tol.min_radius
        assert np.allclose(R[yes], Rh[yes], rtol=1e-7, atol=1e-7)
        n_no += int((~yes).sum())
    assert n_no > 0  # some candidates are not edges: the decision is exercised both ways


@pytest.mark.parametrize("which", ["small", "paper"])
def test_lateral_candidates_are_the_kd_tree_pairs_of_touching_cells(which, small_cs,
                                                                   paper_planned):
    """Boxes first, then opposite rows per pair: the pairs (and first rows) of a kd-tree over
    all the slice's rows, kept when the two cells' boxes touch."""
    cs = small_cs if which == "small" else paper_planned.graph.cspace
    tol = cs.tol
    for k in range(len(cs.slices)):
        ids = [c.index for c in cs.cells if c.slice == k]
        want = [(a, b, ra, rb) for a, b, ra, rb in _ref_candidates(cs, ids)
                if not (np.any(cs.cells[a].bbox[1] < cs.cells[b].bbox[0] - tol.feas)
                        or np.any(cs.cells[b].bbox[1] < cs.cells[a].bbox[0] - tol.feas))]
        assert [tuple(r) for r in O._lateral_candidates(cs, ids).tolist()] == want


def test_a_regions_ball_does_not_depend_on_the_others_solved_with_it(small_cs):
    """Bit for bit: all regions at once, in reverse order, one by one."""
    A, b, rlen, N, off = next(x for x in _candidate_blocks(small_cs) if len(x[2]) > 3)
    C, R = O._exit_balls(A, b, rlen, N, off, feas=FEAS)
    starts = np.concatenate([[0], np.cumsum(rlen)])
    rev = np.arange(len(rlen))[::-1]
    src = ranges(starts[rev], rlen[rev])
    Cr, Rr = O._exit_balls(A[src], b[src], rlen[rev], N[rev], off[rev], feas=FEAS)
    assert np.array_equal(Cr[::-1], C, equal_nan=True) and np.array_equal(Rr[::-1], R)
    for t in range(len(rlen)):
        s, e = starts[t], starts[t + 1]
        c1, r1 = O._exit_balls(A[s:e], b[s:e], rlen[t:t + 1], N[t:t + 1], off[t:t + 1], feas=FEAS)
        assert np.array_equal(c1[0], C[t], equal_nan=True) and r1[0] == R[t]


def test_blocks_the_kernel_cannot_certify_go_to_highs_alone(small_cs, monkeypatch):
    """An uncertified block is solved by HiGHS on its own: the same decision and radius."""
    import corral.geometry.smalllp as smalllp

    real = smalllp.exit_balls

    def half_certified(A, b, starts, N, off, params, X, ok, worst):
        real(A, b, starts, N, off, params, X, ok, worst)
        odd = np.arange(len(ok)) % 2 == 1
        ok[odd], X[odd], worst[odd] = False, np.nan, np.nan

    tol = small_cs.tol
    for A, b, rlen, N, off in _candidate_blocks(small_cs)[:4]:
        if not len(rlen):
            continue
        C, R = O._exit_balls(A, b, rlen, N, off, feas=FEAS)
        monkeypatch.setattr(smalllp, "exit_balls", half_certified)
        C2, R2 = O._exit_balls(A, b, rlen, N, off, feas=FEAS)
        monkeypatch.undo()
        odd = np.arange(len(R)) % 2 == 1
        assert np.array_equal(C2[~odd], C[~odd], equal_nan=True)
        assert np.array_equal(R2 > tol.min_radius, R > tol.min_radius)
        ok = R > tol.min_radius
        assert np.allclose(R2[ok], R[ok], rtol=1e-7, atol=1e-7)
        starts = np.concatenate([[0], np.cumsum(rlen)])
        for t in np.flatnonzero(odd & ok)[:3]:
            s, e = starts[t], starts[t + 1]
            args = {} if N is None else {"A_eq": N[t][None, :], "b_eq": [off[t]]}
            c, r = chebyshev_ball(A[s:e], b[s:e], **args)
            assert np.array_equal(C2[t], c) and R2[t] == r


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 40), st.integers(1, 40))
def test_box_pairs_with_the_rtree_are_the_all_pairs_answer(seed, na, nb):
    rng = np.random.default_rng(seed)

    def boxes(n):
        lo = rng.uniform(0, 5, (n, 4)).round(1)  # on a grid: touching boxes are common
        return lo, lo + rng.uniform(0, 2, (n, 4)).round(1)

    a, b = boxes(na), boxes(nb)
    for touching in (False, True):
        want = O._box_pairs(*a, *b, 0.05, touching=touching)
        old = O.ALL_PAIRS_MAX
        try:
            O.ALL_PAIRS_MAX = 0
            got = O._box_pairs(*a, *b, 0.05, touching=touching)
        finally:
            O.ALL_PAIRS_MAX = old
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        if touching:  # the lateral test: nowhere apart by more than the margin
            brute = [(i, j) for i in range(na) for j in range(nb)
                     if not (np.any(a[1][i] < b[0][j] - 0.05)
                             or np.any(b[1][j] < a[0][i] - 0.05))]
        else:  # the rotational test: overlapping by more than the margin everywhere
            brute = [(i, j) for i in range(na) for j in range(nb)
                     if np.all((a[0][i] < b[1][j] - 0.05) & (b[0][j] < a[1][i] - 0.05))]
        assert list(zip(want[0].tolist(), want[1].tolist(), strict=True)) == brute


def test_the_edge_table_acts_as_a_tuple_of_edges(small_graph):
    E = small_graph.edges
    assert isinstance(E, G.EdgeTable)
    m = len(E)
    assert m == len(list(E)) > 0
    assert E[0] is E[0] and E[-1] is E[m - 1] and E[1:4] == (E[1], E[2], E[3])
    with pytest.raises(IndexError):
        E[m]
    assert [e.index for e in E] == list(range(m))
    assert all((e.kind == "lateral") == bool(E.lateral[e.index]) for e in E)
    back = pickle.loads(pickle.dumps(E))
    assert _state(back) == _state(E)
    # look-ups: the same answers as a dict of the pairs, for edges and non-edges
    pairs = {(e.u, e.v): e.index for e in E}
    n = small_graph.num_cells
    rng = np.random.default_rng(0)
    for a, b in [*pairs, *map(tuple, rng.integers(0, n, (300, 2)).tolist())]:
        want = pairs.get((min(a, b), max(a, b)))
        assert small_graph.has_edge(a, b) == (want is not None)
        if want is not None:
            assert small_graph.edge(a, b) is E[want] and small_graph.edge(b, a) is E[want]
        else:
            with pytest.raises(KeyError):
                small_graph.edge(a, b)
    nb: list[list[int]] = [[] for _ in range(n)]
    for e in E:
        nb[e.u].append(e.v)
        nb[e.v].append(e.u)
    assert small_graph.neighbors == tuple(tuple(sorted(x)) for x in nb)


def test_a_graph_of_edge_objects_answers_as_the_table(small_cs, small_graph):
    """A tuple of Edge objects (what a lazy build or a loaded file holds) gives the same
    look-ups, neighbours and components as the table."""
    g2 = G.CellGraph(cspace=small_cs, edges=tuple(small_graph.edges))
    assert g2.neighbors == small_graph.neighbors
    assert np.array_equal(g2.components, small_graph.components)
    for e in list(small_graph.edges)[::7]:
        assert g2.edge(e.v, e.u) is e and g2.has_edge(e.u, e.v)
    for a, b in zip(*[np.array(G.edge_arrays(g)[:2]) for g in (g2, small_graph)], strict=True):
        assert np.array_equal(a, b)


def test_facets_a_gap_apart_are_no_edge():
    """Hypothesis found it (tests/test_sim.py): an obstacle with coordinates perturbed by 5e-10
    leaves two cells whose facets are 1.75e-9 m apart (> tol.feas = 1.15e-9): they pass the
    opposite-rows test, but their region has no common point, and the feedback plan refused the
    exit centre (GeometryError; the code before this session did too). Every edge's centre now
    lies in both cells and on the exit hyperplane within tol.feas, and the plan builds."""
    from corral.control import build_feedback, control_config
    from corral.pipeline import plan_scenario

    d = {"name": "gap",
         "workspace": {"boundary": [[0, 0], [11.5, 0], [11.5, 9.0], [0, 9.0]],
                       "obstacles": [[[8.5, 1.0000000005], [7.749999999566987, 1.4330127016422194],
                                      [7.750000000433013, 0.5669872978577808]]],
                       "clearance": 0.05},
         "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [1.5, 3.0],
                         "height": [1.5, 3.0], "w_plus_h": [3.0, 5.5]},
         "start": {"x": 1.8, "y": 1.8, "theta_deg": 0, "width": 2.0, "height": 2.0},
         "goal": {"x": 9.7, "y": 7.2, "theta_deg": 0, "width": 2.0, "height": 2.0}}
    sc = scenario_from_dict(d)
    p = plan_scenario(sc, workers=1)
    assert p.plan is not None
    cs, tol = p.cspace, sc.tol
    for e in p.plan.graph.edges:
        c4 = e.region.center[[0, 1, 3, 4]]
        for c in (e.u, e.v):
            assert np.max(cs.cells[c].A @ c4 - cs.cells[c].b) <= tol.feas, (e.index, c)
    build_feedback(p.plan, control_config(sc), tol=tol)  # raised GeometryError before


def test_the_stored_arrays_of_an_edge_table_are_those_of_its_edges(paper_planned):
    """``store._arrays`` reads an EdgeTable's flat arrays directly: the same names, dtypes,
    shapes and bytes as the per-edge loop over the same edges as a tuple (a rotational edge
    included, whose normal is NaN and offset 0)."""
    from corral.planning import store
    from corral.planning.graph import CellGraph

    g = paper_planned.graph
    assert isinstance(g.edges, G.EdgeTable) and not g.edges.lateral.all()
    fast = store._arrays(g)
    slow = store._arrays(CellGraph(g.cspace, tuple(g.edges), g.build_seconds))
    assert fast.keys() == slow.keys()
    for k in slow:
        assert (fast[k].dtype, fast[k].shape) == (slow[k].dtype, slow[k].shape), k
        assert fast[k].tobytes() == slow[k].tobytes(), k
    assert store._digest(fast) == store._digest(slow)


CITY = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / "berlin_81x65.toml"


def test_the_city_benchmark_map_reads_as_issue_15s_65_by_81_grid():
    """benchmarks/data's city map (a derivation of Moving AI's Berlin_1_256, README there)
    is a 65 x 81 grid through corral's own reader, and its scenario loads onto it."""
    from corral import load_scenario
    from corral.maps import read_movingai

    grid = read_movingai(CITY.with_suffix(".map"))
    assert grid.shape == (65, 81)
    assert 0.2 < grid.blocked.mean() < 0.5  # a street map, neither empty nor solid
    sc = load_scenario(CITY)
    lo, hi = np.min(sc.workspace.boundary, axis=0), np.max(sc.workspace.boundary, axis=0)
    assert np.allclose(hi - lo, [81.0, 65.0])


@pytest.mark.slow
def test_the_city_graph_with_two_processes_is_the_serial_graph():
    """On the city map (18 596 cells, 84 173 edges): 2 processes (this one and a pool of
    one) give the serial build's edges, bit for bit."""
    from corral import load_scenario

    cs = build_cspace(load_scenario(CITY), workers=1)
    ref, two = build_graph(cs).edges, build_graph(cs, workers=2).edges
    assert len(ref) > 80_000
    for name in ("u", "v", "lateral", "rows", "A", "b", "normal", "offset", "theta",
                 "center", "radius"):
        assert getattr(ref, name).tobytes() == getattr(two, name).tobytes(), name


def test_the_serial_build_is_the_task_by_task_build_through_pickle(paper_planned):
    """A serial build runs the same tasks (one kernel call per slice and kind) as a pool; the
    tasks through pickle, in reverse order, give the same table, bit for bit, on the paper's
    scene (18 slices, lateral and rotational edges in every one)."""
    cs = paper_planned.graph.cspace
    serial = build_graph(cs).edges
    ex = _PicklingExecutor()
    by_task = build_graph(cs, executor=ex).edges
    assert ex.calls == 2 * len(cs.slices) and len(serial) > 1000
    for name in ("u", "v", "lateral", "rows", "A", "b", "normal", "offset", "theta",
                 "center", "radius"):
        a, b = getattr(serial, name), getattr(by_task, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name


@pytest.mark.parametrize("scene", ["paper", "small"])
def test_opposite_rows_by_the_rows_join_are_those_of_every_pairs_rows(scene, paper_planned,
                                                                      small_cs):
    """The two ways of the oracle's ``_lateral_pairs`` (tests/graph_oracle.py) to find a
    touching pair's first opposite rows (the sort-and-search join of the slice's rows; all
    rows of every pair) agree, slice by slice, and find most pairs' rows."""
    cs = paper_planned.graph.cspace if scene == "paper" else small_cs
    tol = cs.tol
    found = 0
    for k in range(len(cs.slices)):
        ids = [c.index for c in cs.cells if c.slice == k]
        st_ = O._stack(cs, ids)
        lo, hi = O._bboxes(cs, ids)
        ia, ib = O._box_pairs(lo, hi, lo, hi, tol.feas, touching=True)
        ia, ib = ia[ia < ib], ib[ia < ib]  # ids ascend with the position
        F5 = np.column_stack([st_.A, st_.b / tol.length])
        S = F5 @ O._PROJECTION
        order = np.argsort(S, kind="stable")
        margin = opposite_rows(tol)
        first = np.searchsorted(S[order], -S - 2.0 * margin, "left")
        cnt = np.searchsorted(S[order], -S + 2.0 * margin, "right") - first
        by_rows = O._opposite_by_rows(st_, F5, order, first, cnt, ia, ib, margin)
        by_pairs = np.concatenate(O._opposite_by_pairs(st_, F5, S, ia, ib,
                                                       int(st_.nrows.max()), margin))
        assert np.array_equal(by_rows, by_pairs)
        # each hit is a pair's rows opposite within the margin, from a touching pair
        a, b, ra, rb = by_rows.T
        d = F5[st_.off[a] + ra] + F5[st_.off[b] + rb]
        assert np.all(np.einsum("pd,pd->p", d, d) <= margin ** 2)
        found += len(by_rows)
    assert found > 0.5 * sum(1 for c in cs.cells)
