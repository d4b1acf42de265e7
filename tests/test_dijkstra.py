"""Dijkstra on scipy.sparse.csgraph against the hand-written heap it replaced
(tests/dijkstra_oracle.py): equal costs, the documented successor rule, the examples' routes
unchanged; SciPy's handling of explicit zeros; Plan.check's typed error, also under
``python -O``; and the single definitions of CONTROLLERS and the abstraction.csv header."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import tomllib
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from corral import load_scenario
from corral.errors import CorralError, PlanError
from corral.pipeline import plan_scenario
from corral.planning import dijkstra_to_goal, edge_costs
from corral.scenario import Costs

from .conftest import EXAMPLES, ROOT
from .dijkstra_oracle import oracle_dijkstra_to_goal


@dataclass(frozen=True)
class _Edge:
    index: int
    u: int
    v: int


@dataclass(frozen=True)
class _Graph:
    """What dijkstra_to_goal reads of a CellGraph: ``num_cells`` and ``edges``."""

    num_cells: int
    edges: tuple[_Edge, ...]


def _same(a, b) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def _check_rule(g: _Graph, goals, w, dist, succ, sedge) -> None:
    """The documented rule, checked without the oracle: a goal has no successor; every other
    reachable cell's successor edge joins it to its successor, is tight (exact float
    equality), and leads along strictly earlier cells to a goal; when no zero-cost tie
    reaches the cell, the successor is the lowest-index tight neighbour."""
    goals = set(goals)
    tight_from: dict[int, list[int]] = {}
    ties: set[int] = set()
    for e in g.edges:
        for a, b in ((e.u, e.v), (e.v, e.u)):
            if a != b and np.isfinite(dist[a]) and dist[a] + w[e.index] == dist[b]:
                tight_from.setdefault(b, []).append(a)
                if dist[a] == dist[b]:
                    ties.add(b)
    for c in range(g.num_cells):
        if c in goals or not np.isfinite(dist[c]):
            assert succ[c] == -1 and sedge[c] == -1
            continue
        s, e = int(succ[c]), g.edges[int(sedge[c])]
        assert {e.u, e.v} == {c, s}
        assert dist[s] + w[e.index] == dist[c]
        if c not in ties:
            assert s == min(tight_from[c])
        seen = {c}
        while s not in goals:  # no cycle: every route ends in a goal
            assert s not in seen
            seen.add(s)
            s = int(succ[s])


@st.composite
def graphs(draw):
    """Random graphs with ties and zero weights: unit-like weights from {0, 1, 2} or metric
    ones (floats, with zeros and sums they cannot change), parallel edges and self-loops."""
    n = draw(st.integers(1, 25))
    m = draw(st.integers(0, 3 * n))
    pairs = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)),
                          min_size=m, max_size=m))
    edges = tuple(_Edge(i, min(a, b), max(a, b)) for i, (a, b) in enumerate(pairs))
    if draw(st.booleans()):
        w = draw(st.lists(st.sampled_from([0.0, 1.0, 2.0]), min_size=m, max_size=m))
    else:
        w = draw(st.lists(st.one_of(st.just(0.0), st.just(1e-17), st.just(0.1), st.just(0.2),
                                    st.floats(0, 10, allow_nan=False)),
                          min_size=m, max_size=m))
    goals = draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=3))
    return _Graph(n, edges), goals, np.asarray(w, dtype=float)


@settings(max_examples=300, deadline=None)
@given(graphs())
def test_csgraph_dijkstra_matches_the_oracle(case):
    """Costs, successors and successor edges equal the hand-written heap's, exactly."""
    g, goals, w = case
    new = dijkstra_to_goal(g, goals, w)
    _same(new, oracle_dijkstra_to_goal(g, goals, w))
    _check_rule(g, goals, w, *new)


def test_zero_cost_ties_follow_the_heap_order():
    """Cells joined only by zero-cost edges: the successor is the neighbour the heap keyed
    (cost, cell) settles first, not merely the lowest index (which here would make a cycle)."""
    # goal 4 -0- 1 -0- 3 -0- 0 -0- 2 ; 3 -0- 2 as well: 2's lowest-index tight neighbour is 0,
    # but 3 is settled before 0, and 0 before 2, so both pick the one settled earlier
    e = [(1, 4), (1, 3), (0, 3), (0, 2), (2, 3)]
    g = _Graph(5, tuple(_Edge(i, a, b) for i, (a, b) in enumerate(e)))
    w = np.zeros(len(e))
    dist, succ, sedge = dijkstra_to_goal(g, [4], w)
    _same((dist, succ, sedge), oracle_dijkstra_to_goal(g, [4], w))
    assert dist.tolist() == [0.0] * 5
    assert succ.tolist() == [3, 4, 0, 1, -1]


def test_parallel_edges_first_tight_one():
    """Of parallel edges whose sums are equal (1e-17 vanishes next to 0.2), the successor edge
    is the first in ``graph.edges``, not the cheapest (found by the property test)."""
    g = _Graph(3, (_Edge(0, 0, 1), _Edge(1, 1, 2), _Edge(2, 1, 2), _Edge(3, 2, 2)))
    w = np.array([0.2, 1e-17, 0.0, 0.0])
    dist, succ, sedge = dijkstra_to_goal(g, [0], w)
    _same((dist, succ, sedge), oracle_dijkstra_to_goal(g, [0], w))
    assert dist.tolist() == [0.0, 0.2, 0.2] and sedge.tolist() == [-1, 0, 1]


def test_scipy_keeps_explicit_zeros_of_sparse_input():
    """The old docstring's reason for a hand-written Dijkstra (SciPy drops explicit zeros)
    does not hold for the installed SciPy: a zero-weight CSR entry is an edge."""
    import scipy
    from scipy.sparse import csr_array
    from scipy.sparse.csgraph import dijkstra

    M = csr_array((np.array([0.0, 0.0, 3.0]), (np.array([0, 1, 0]), np.array([1, 2, 2]))),
                  shape=(3, 3))
    assert M.nnz == 3, scipy.__version__
    d = dijkstra(M, directed=False, indices=[0, 2], min_only=True)
    assert d.tolist() == [0.0, 0.0, 0.0]
    d = dijkstra(M, directed=False, indices=[2], min_only=True)
    assert d.tolist() == [0.0, 0.0, 0.0]
    # through dijkstra_to_goal: a chain of zero edges reaches the goal at cost 0
    g = _Graph(4, (_Edge(0, 0, 1), _Edge(1, 1, 2), _Edge(2, 2, 3)))
    dist, succ, _ = dijkstra_to_goal(g, [0], np.array([0.0, 0.0, 1.0]))
    assert dist.tolist() == [0.0, 0.0, 0.0, 1.0] and succ.tolist() == [-1, 0, 1, 2]


def test_no_goal_and_no_edges():
    g = _Graph(3, ())
    _same(dijkstra_to_goal(g, [], np.zeros(0)), oracle_dijkstra_to_goal(g, [], np.zeros(0)))
    dist, succ, _ = dijkstra_to_goal(g, [1], np.zeros(0))
    assert dist.tolist() == [np.inf, 0.0, np.inf] and succ.tolist() == [-1, -1, -1]


EXAMPLE_GRAPHS = ["doorway.toml", "paper.toml", "room_32_32_4.toml",
                  pytest.param("paper_voronoi.toml", marks=pytest.mark.slow)]


@pytest.fixture(scope="module", params=EXAMPLE_GRAPHS)
def example(request):
    return plan_scenario(load_scenario(EXAMPLES / request.param))


def test_examples_routes_unchanged(example):
    """Every example's whole feedback plan (costs, successors, successor edges: hence the
    route and its cost) equals the old Dijkstra's, under unit and metric costs."""
    plan, graph = example.plan, example.graph
    assert plan is not None
    goals = list(plan.goal_cells)
    _same((plan.cost_to_go, plan.successor, plan.successor_edge),
          oracle_dijkstra_to_goal(graph, goals, plan.weights))
    for costs in (Costs(kind="metric"), Costs(lateral=1.0, rotation=2.0),
                  Costs(lateral=1.0, rotation=0.0)):
        w = edge_costs(graph, costs)
        new = dijkstra_to_goal(graph, goals, w)
        _same(new, oracle_dijkstra_to_goal(graph, goals, w))
        _check_rule(graph, goals, w, *new)


def test_plan_check_raises_plan_error(small_planned):
    plan = small_planned.plan
    plan.check()
    assert issubclass(PlanError, CorralError) and PlanError.exit_code == 6
    with pytest.raises(PlanError, match="cost-to-go"):
        replace(plan, cost_to_go=plan.cost_to_go + 1.0).check()
    other = next(c for c in range(plan.graph.num_cells) if c not in plan.start_cells
                 and np.isfinite(plan.cost_to_go[c]))
    with pytest.raises(PlanError, match="start cell"):
        replace(plan, start_cell=other).check()


def test_plan_check_runs_under_python_O():
    """Plan.check is no ``assert``: under ``python -O`` a broken route still raises."""
    code = textwrap.dedent("""
        import sys, types
        import numpy as np
        from corral.errors import PlanError
        from corral.planning import CellGraph, Edge, Plan
        from corral.scenario import Costs, State
        assert False  # skipped under -O
        g = CellGraph(types.SimpleNamespace(cells=[0, 1, 2]),
                      (Edge(0, 0, 1, "lateral", None), Edge(1, 1, 2, "lateral", None)))
        s = State(0.0, 0.0, 0.0, 1.0, 1.0)
        plan = Plan(graph=g, costs=Costs(), start=s, goal=s, start_cells=(0,), goal_cells=(2,),
                    cost_to_go=np.array([5.0, 1.0, 0.0]), successor=np.array([1, 2, -1]),
                    successor_edge=np.array([0, 1, -1]), weights=np.array([1.0, 1.0]),
                    start_cell=0)
        try:
            plan.check()
        except PlanError as exc:
            print("PlanError", sys.flags.optimize, exc)
    """)
    r = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("PlanError 1 route cost 2.0 != cost-to-go 5.0"), r.stdout


def test_single_definitions():
    """CONTROLLERS and the abstraction.csv header are defined once and imported elsewhere;
    networkx, never imported, is no dependency."""
    import corral.robots.controllers as rc
    import corral.scenario as sc
    import corral.sim.output as so
    import corral.verify as vf
    from corral.cli import build_parser

    assert rc.CONTROLLERS is sc.CONTROLLERS
    assert vf.CSV_HEADER is so.CSV_HEADER
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    ctrl = next(a for a in run._actions if "--controller" in a.option_strings)
    assert ctrl.choices is sc.CONTROLLERS
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert not [d for d in deps if d.startswith("networkx")]
    for p in (ROOT / "src").rglob("*.py"):
        assert "import networkx" not in p.read_text() and "from networkx" not in p.read_text()
