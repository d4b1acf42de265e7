"""The first query's fast paths of ``plan_route`` against the paths they stand in for, bit for
bit: the small graph's heap Dijkstra (``plan._heap_dijkstra``) against SciPy's Dijkstra with
the NumPy successor rule (and the oracle), and the containment test without a table
(``table.containing_cells``) against ``table.containing`` on the C-space's table."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import corral.planning.plan as plan_mod
from corral.cspace import build_cspace
from corral.planning import build_graph, dijkstra_to_goal, edge_costs, plan_route
from corral.planning.lazy import lazy_graph
from corral.scenario import Costs, load_scenario
from corral.table import cell_table, containing, containing_cells

from .conftest import EXAMPLES
from .dijkstra_oracle import oracle_dijkstra_to_goal
from .test_dijkstra import _check_rule, _Edge, _Graph, _same, graphs
from .test_table import TOL_ANGLE, TOL_FEAS, _boxes, _case, _slices


def _both_paths(g, goals, w, monkeypatch):
    """dijkstra_to_goal by the heap (small graph) and by SciPy (threshold lowered to -1)."""
    heap = dijkstra_to_goal(g, goals, w)
    with monkeypatch.context() as m:
        m.setattr(plan_mod, "HEAP_MAX_EDGES", -1)
        scipy = dijkstra_to_goal(g, goals, w)
    return heap, scipy


def test_small_graphs_take_the_heap(monkeypatch):
    """The threshold decides the path (so the comparisons below compare two paths)."""
    calls = []
    real = plan_mod._heap_dijkstra
    monkeypatch.setattr(plan_mod, "_heap_dijkstra", lambda *a: calls.append(1) or real(*a))
    g = _Graph(3, (_Edge(0, 0, 1), _Edge(1, 1, 2)))
    dijkstra_to_goal(g, [0], np.array([1.0, 1.0]))
    assert calls == [1]
    monkeypatch.setattr(plan_mod, "HEAP_MAX_EDGES", 1)
    dijkstra_to_goal(g, [0], np.array([1.0, 1.0]))
    assert calls == [1]


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(graphs())
def test_heap_equals_scipy_on_hostile_graphs(monkeypatch, case):
    """Zero-cost edges, ties, parallel edges, self-loops, several goals: costs, successors
    and successor edges identical on both paths (and the oracle's); the rule holds."""
    g, goals, w = case
    heap, scipy = _both_paths(g, goals, w, monkeypatch)
    _same(heap, scipy)
    _same(heap, oracle_dijkstra_to_goal(g, goals, w))
    _check_rule(g, goals, w, *heap)


@pytest.mark.parametrize("name, kind", [("paper", "unit"), ("room_32_32_4", "metric"),
                                        ("doorway", "unit")])
def test_heap_equals_scipy_on_example_graphs(name, kind, monkeypatch):
    """Full and lazy graphs of the examples, unit and metric costs (the heap path is forced
    on graphs above the threshold too)."""
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    full = build_graph(build_cspace(sc, workers=1))
    lazy, _ = lazy_graph(sc)
    costs = Costs(kind=kind, lateral=1.0, rotation=2.0, theta_scale=0.5)
    for g in (full, lazy):
        w = edge_costs(g, costs)
        goals = g.cspace.cells_of_state(sc.goal.as_array())
        with monkeypatch.context() as m:
            m.setattr(plan_mod, "HEAP_MAX_EDGES", 10**9)
            heap = dijkstra_to_goal(g, goals, w)
        with monkeypatch.context() as m:
            m.setattr(plan_mod, "HEAP_MAX_EDGES", -1)
            scipy = dijkstra_to_goal(g, goals, w)
        _same(heap, scipy)


@pytest.mark.parametrize("q, uniform", [(4, True), (3, False), (8, True)])
def test_containing_cells_equals_the_table(q, uniform):
    """Hand-made boxes sharing facets, states on facets, tolerance edges, slice borders and
    NaN: the same mask as ``containing`` on the table."""
    lo, hi = _slices(q, uniform)
    cells = _boxes(q)
    tab = cell_table(cells, lo, hi, tol_feas=TOL_FEAS, tol_angle=TOL_ANGLE)

    @settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(_case(q, uniform), st.booleans())
    def check(case, nan):
        _, states = case
        S = np.array(states, float)
        if nan:
            S[0, len(S) % 5] = math.nan
        got = containing_cells(cells, lo, hi, S, tol_feas=TOL_FEAS, tol_angle=TOL_ANGLE)
        assert np.array_equal(got, containing(tab, S))

    check()


@pytest.mark.parametrize("name", ["paper", "doorway", "room_32_32_4"])
def test_containing_cells_equals_the_table_on_a_build(name):
    """Every cell's vertices and centre (states on facets and corners), at θ on each slice's
    borders and middle: the same mask without and with the C-space's table; and plan_route
    gives the same plan whether the table was made before or not."""
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    cs = build_cspace(sc, workers=1)
    rng = np.random.default_rng(5)
    S = []
    for c in cs.cells[::3]:
        sl = cs.slices[c.slice]
        for z in list(c.vertices[:4]) + [c.center]:
            th = float(rng.choice([sl.lo, sl.hi, sl.mid, sl.lo + 2 * math.pi]))
            S.append([z[0], z[1], th, z[2], z[3]])
    S = np.array(S)
    lo, hi = [s.lo for s in cs.slices], [s.hi for s in cs.slices]
    got = containing_cells(cs.cells, lo, hi, S, tol_feas=cs.tol.feas, tol_angle=cs.tol.angle)
    assert got.any(axis=1).all()
    assert np.array_equal(got, containing(cs.table, S))
    g1 = build_graph(build_cspace(sc, workers=1))  # its table not made yet
    assert "table" not in g1.cspace.__dict__
    p1 = plan_route(g1, sc.start, sc.goal, sc.costs)
    assert "table" not in g1.cspace.__dict__
    g1.cspace.table  # noqa: B018 - made now: plan_route takes the table's path
    p2 = plan_route(g1, sc.start, sc.goal, sc.costs)
    assert p1.start_cells == p2.start_cells and p1.goal_cells == p2.goal_cells
    _same((p1.cost_to_go, p1.successor, p1.successor_edge),
          (p2.cost_to_go, p2.successor, p2.successor_edge))


def _edge_costs_per_edge(graph, costs):
    """The metric edge costs as computed before, one norm of two fresh means per edge."""
    from corral.planning.graph import edge_arrays

    u, v, lateral = edge_arrays(graph)
    out = np.empty(len(u))
    cells = graph.cspace.cells
    dth = graph.cspace.abstraction.slice_width
    for i, (a, b, lat) in enumerate(zip(u.tolist(), v.tolist(), lateral.tolist(), strict=True)):
        d = np.linalg.norm(cells[a].vertices.mean(axis=0) - cells[b].vertices.mean(axis=0))
        out[i] = costs.lateral * d
        if not lat:
            out[i] += costs.rotation * costs.theta_scale * dth
    return out


@pytest.mark.parametrize("name", ["room_32_32_4", "paper", "doorway"])
def test_metric_edge_costs_equal_the_per_edge_formula(name):
    """Each cell's mean once and the differences at once: the same costs, bit for bit, as a
    norm per edge of two fresh means (full and lazy graphs, odd weights)."""
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    full = build_graph(build_cspace(sc, workers=1))
    lazy, _ = lazy_graph(sc)
    for costs in (Costs(kind="metric"), Costs(kind="metric", lateral=0.7, rotation=3.3,
                                             theta_scale=0.37)):
        for g in (full, lazy):
            assert edge_costs(g, costs).tobytes() == _edge_costs_per_edge(g, costs).tobytes()


@pytest.mark.parametrize("name, lazy", [("paper", True), ("paper", False), ("doorway", True),
                                        ("room_32_32_4", True)])
def test_cells_holding_equals_the_table(name, lazy):
    """``cspace.build.cells_holding`` (the rows of the tasks' flat arrays, per slice) against
    ``containing`` on the C-space's table: every third cell's vertices and centre at θ on its
    slice's borders and middle, a NaN state and states outside every slice's cells; the same
    mask bit for bit, on a lazy C-space and a full one."""
    from corral.cspace.build import _FLATS, cells_holding

    sc = load_scenario(EXAMPLES / f"{name}.toml")
    cs = lazy_graph(sc)[0].cspace if lazy else build_cspace(sc, workers=1)
    assert cs in _FLATS  # the flat path is the one tested
    rng = np.random.default_rng(7)
    S = []
    for c in cs.cells[::3]:
        sl = cs.slices[c.slice]
        for z in list(c.vertices[:4]) + [c.center]:
            th = float(rng.choice([sl.lo, sl.hi, sl.mid, sl.lo - 2 * math.pi]))
            S.append([z[0], z[1], th, z[2], z[3]])
    S.append([math.nan, 0.0, 0.0, 1.0, 1.0])
    S.append([-1e3, -1e3, 0.5, 1.0, 1.0])
    S = np.array(S)
    got = cells_holding(cs, S)
    assert got.any(axis=1).sum() >= len(S) - 2
    assert np.array_equal(got, containing(cs.table, S))
    assert np.array_equal(got, containing_cells(cs.cells, [s.lo for s in cs.slices],
                                                [s.hi for s in cs.slices], S,
                                                tol_feas=cs.tol.feas, tol_angle=cs.tol.angle))


def test_cells_holding_with_a_slice_in_several_runs():
    """A C-space whose tasks come in an interleaved order (a slice's cells in several runs
    of indices): ``cells_holding`` equals ``containing`` on its table, bit for bit."""
    from corral.cspace.build import (
        _FLATS,
        build_inputs,
        cells_holding,
        cspace_from_tasks,
        task_pieces,
    )

    sc = load_scenario(EXAMPLES / "paper.toml")
    inputs = build_inputs(sc)
    rng = np.random.default_rng(11)
    tasks = [inputs.tasks[i] for i in rng.permutation(len(inputs.tasks))[:40]]
    cs = cspace_from_tasks(sc, inputs, [(t, task_pieces(inputs, *t)) for t in tasks],
                           seconds=0.0, complete=False)
    assert cs in _FLATS
    ks = [c.slice for c in cs.cells]
    assert any(ks[i] != ks[i + 1] and ks[i] in ks[i + 1:] for i in range(len(ks) - 1))
    S = []
    for c in cs.cells[::2]:
        sl = cs.slices[c.slice]
        for z in list(c.vertices[:3]) + [c.center]:
            S.append([z[0], z[1], float(rng.choice([sl.lo, sl.mid, sl.hi])), z[2], z[3]])
    S = np.array(S)
    got = cells_holding(cs, S)
    assert got.any(axis=1).all()
    assert np.array_equal(got, containing(cs.table, S))
