"""Feedback plan over every cell: Dijkstra from the goal cells (METHOD.md section 5).

The plan gives every cell in the goal's component a cost-to-go and one successor; cells outside
it have infinite cost. ``route`` follows successors from the start. When the start cannot reach
the goal, :class:`~corral.errors.NoPathError` carries the certificate (start and goal
components, disjoint: Theorem 4.6).
"""

from __future__ import annotations

import heapq
import math
import weakref
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..cspace.build import cells_holding
from ..errors import NoPathCertificate, NoPathError, PlanError
from ..geometry.angles import unwrap
from ..geometry.hpoly import readonly
from ..scenario import Costs, State
from ..table import containing
from .graph import CellGraph, Edge, EdgeTable

__all__ = ["Plan", "edge_costs", "plan_route", "dijkstra_to_goal"]

FloatArray = NDArray[np.float64]

#: Graphs of at most this many edges are planned by :func:`_heap_dijkstra` (plain Python
#: lists), larger ones by SciPy's Dijkstra and the NumPy successor rule: below it, SciPy's
#: fixed cost (~0.11 ms: a CSR matrix, the validation, the successor arrays) exceeds the
#: heap's (~0.35 us per edge; 2026-12-16: 144 edges 0.06 against 0.13 ms, 1164 edges 0.49
#: against 0.26 ms).
HEAP_MAX_EDGES = 400

#: Relative and absolute slack (dimensionless, cost units) when a route's summed edge
#: weights are compared with the stored cost-to-go: the same sum, up to rounding.
COST_RTOL = 1e-12


def _vertex_mean(cell) -> FloatArray:
    """The mean of a cell's vertices: unique, and it moves with the scene under translations,
    rotations and scalings (a Chebyshev centre is an LP optimum that need not be unique, so
    the solver's choice does not follow a rotated scene)."""
    return cell.vertices.mean(axis=0)


def edge_costs(graph: CellGraph, costs: Costs) -> FloatArray:
    """The cost of every edge under ``costs``.

    ``kind="unit"``: ``lateral`` per lateral edge, ``rotation`` per rotational edge (the
    paper's). ``kind="metric"``: ``lateral`` × |c_u − c_v| in (x, y, w, h) with c the cells'
    vertex means, plus, for rotational edges, ``rotation × theta_scale × Δθ``. Vertex means
    (not Chebyshev or exit centres, LP optima that need not be unique) make the metric
    costs follow a translated, rotated or scaled scene (tests/test_invariance.py).
    """
    u, v, lateral = _field(graph, "u"), _field(graph, "v"), _field(graph, "lateral")
    if costs.kind == "unit":
        return np.where(lateral, float(costs.lateral), float(costs.rotation))
    cells = graph.cspace.cells
    dth = graph.cspace.abstraction.slice_width
    if len(u) == 0:
        return np.empty(0)
    # Each cell's mean once (the same call on the same array: the same bits as one per edge
    # end; a city map's 84 173 edges made 168 346 of them, most of a metric plan's time),
    # the differences at once (elementwise), and per edge the norm as np.linalg.norm
    # computes it for a vector, sqrt(d.dot(d)): the dot stays one call per edge, since a
    # batched product may sum in another order.
    used = np.unique(np.concatenate([u, v]))
    M = np.zeros((len(cells), 4))
    for i in used.tolist():
        M[i] = _vertex_mean(cells[i])
    D = M[u] - M[v]
    sq = np.array([d.dot(d) for d in D])
    out = costs.lateral * np.sqrt(sq)
    rot = ~np.asarray(lateral, bool)
    out[rot] += costs.rotation * costs.theta_scale * dth
    return out


#: :func:`_topology` of a graph, kept while the graph lives: reading the edges' arrays off
#: the Edge objects is most of a Dijkstra's time (~1.5 ms of ~2.5 ms on
#: examples/room_32_32_4.toml), and a graph's edges never change (frozen dataclasses).
_TOPOLOGY: weakref.WeakKeyDictionary[CellGraph, tuple[NDArray[np.intp], NDArray[np.intp],
                                                       NDArray[np.intp]]] = (
    weakref.WeakKeyDictionary())


def _topology(graph: CellGraph) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """``(a, b, index)``: the edges' cells ``a < b`` and indices in ``graph.edges`` order,
    self-loops left out (they change no path)."""
    try:
        return _TOPOLOGY[graph]
    except (KeyError, TypeError):  # TypeError: a graph-like object that is not weak-referable
        pass
    u, v, idx = _ends(graph)
    keep = u != v
    a, b, idx = np.minimum(u, v)[keep], np.maximum(u, v)[keep], idx[keep]
    out = (readonly(a, dtype=np.intp), readonly(b, dtype=np.intp),
           readonly(idx, dtype=np.intp))
    try:
        _TOPOLOGY[graph] = out
    except TypeError:
        pass
    return out


#: The edges' fields of a graph whose edges are objects (a loaded or hand-made graph), read
#: once and kept while the graph lives (:func:`_field`): edge_costs and _topology both need
#: ``u`` and ``v``, and on a city map's 84 173 Edge objects each pass costs ~0.03 s.
_FIELDS: weakref.WeakKeyDictionary[CellGraph, dict[str, NDArray]] = weakref.WeakKeyDictionary()


def _field(graph: CellGraph, name: str) -> NDArray:
    """The edges' ``u``, ``v``, ``index`` (intp) or ``lateral`` (bool) in ``graph.edges``
    order: a table's arrays (its indices are its positions), or read off the edge objects
    once (anything with those fields; ``lateral`` from ``kind``: the values of
    :func:`~corral.planning.graph.edge_arrays`)."""
    E = graph.edges
    if isinstance(E, EdgeTable):
        return np.arange(len(E), dtype=np.intp) if name == "index" else getattr(E, name)
    try:
        memo = _FIELDS.setdefault(graph, {})
    except TypeError:  # not weak-referable
        memo = {}
    out = memo.get(name)
    if out is None:
        m = len(E)
        if name == "lateral":
            out = np.fromiter((e.kind == "lateral" for e in E), bool, m)
        else:
            out = np.fromiter((getattr(e, name) for e in E), np.intp, m)
        out.setflags(write=False)
        memo[name] = out
    return out


def _ends(graph: CellGraph) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """The edges' ``u``, ``v`` and ``index`` in ``graph.edges`` order (:func:`_field`)."""
    return _field(graph, "u"), _field(graph, "v"), _field(graph, "index")


def _cost_matrix(n: int, a: NDArray[np.intp], b: NDArray[np.intp], w: FloatArray,
                 simple: bool) -> Any:
    """The CSR matrix of both directions of the edges ``a - b`` (``a < b``), of parallel
    edges the cheapest (a CSR matrix would add them up). Explicit zeros stay entries."""
    from scipy.sparse import csr_array

    if not simple:
        order = np.lexsort((w, b, a))
        a, b, w = a[order], b[order], w[order]
        first = np.ones(len(a), bool)
        first[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1])
        a, b, w = a[first], b[first], w[first]
    return csr_array((np.concatenate([w, w]), (np.concatenate([a, b]), np.concatenate([b, a]))),
                     shape=(n, n))


def _settle_rank(n: int, cells: NDArray[np.intp], src: NDArray[np.intp], dst: NDArray[np.intp],
                 ready: NDArray[np.bool_]) -> NDArray[np.intp]:
    """The order in which a heap keyed ``(cost, cell)`` settles ``cells`` among those of the
    same cost, which the zero-cost ties ``src -> dst`` join (each tie within one cost).

    A cell is ready from the start when ``ready[cell]`` (a goal, or reached by a tight edge
    from a lower cost), else once the ``src`` of a tie to it is settled; the lowest-index ready
    cell is settled next. Cells of different costs share one heap here: they never make each
    other ready, so the order within each cost is the heap's. Returns ``rank`` (n,), -1 off
    ``cells``; compare ranks of cells of equal cost only."""
    rank = np.full(n, -1, np.intp)
    out: dict[int, list[int]] = {}
    for s, d in zip(src.tolist(), dst.tolist(), strict=True):
        out.setdefault(s, []).append(d)
    heap = [int(c) for c in cells if ready[c]]
    heapq.heapify(heap)
    k = 0
    while heap:
        c = heapq.heappop(heap)
        if rank[c] >= 0:
            continue
        rank[c] = k
        k += 1
        for d in out.get(c, ()):
            if rank[d] < 0:
                heapq.heappush(heap, d)
    return rank


def dijkstra_to_goal(graph: CellGraph, goal_cells: list[int],
                     weights: FloatArray) -> tuple[FloatArray, NDArray[np.intp],
                                                   NDArray[np.intp]]:
    """Multi-source Dijkstra from ``goal_cells`` over the undirected cell graph.

    Parameters
    ----------
    graph : CellGraph
    goal_cells : list of int
    weights : (n_edges,) ndarray
        Edge costs (``>= 0``; zero-cost edges are edges), indexed by ``Edge.index``.

    Returns
    -------
    cost_to_go : (n,) ndarray
        ``inf`` for cells that cannot reach a goal cell.
    successor : (n,) int ndarray
        Next cell towards the goal; -1 for goal cells and unreachable cells.
    successor_edge : (n,) int ndarray
        Index of the edge to the successor; -1 where there is none.

    Notes
    -----
    A graph of at most :data:`HEAP_MAX_EDGES` edges is searched by :func:`_heap_dijkstra`
    instead, with the same results bit for bit (below). The costs are
    :func:`scipy.sparse.csgraph.dijkstra`'s (``min_only=True`` from all goal
    cells at once, on a CSR matrix holding both directions of every edge: SciPy keeps the
    explicit zeros of sparse input as edges, tests/test_dijkstra.py checks it). They are
    exactly those of a hand-written heap Dijkstra (tests/dijkstra_oracle.py): both compute, in
    floating point, the least ``cost_to_go[u] + w(u, v)`` over the neighbours ``u``.

    The successor is derived from the costs, not from SciPy's predecessors (whose choice
    among equal-cost neighbours is SciPy's): call an edge *tight* towards ``v`` when
    ``cost_to_go[u] + w(u, v) == cost_to_go[v]`` exactly. The successor of a non-goal cell
    ``v`` is the **lowest-index** ``u`` over the tight edges towards ``v`` from cells settled
    before ``v``, the order of a heap keyed ``(cost, cell)``: every ``u`` of lower cost, and,
    along zero-cost ties (``cost_to_go[u] == cost_to_go[v]``, a zero edge or one too small
    to change the sum), the ``u`` that this heap order settles first among the cells of that
    cost (:func:`_settle_rank`). This is the choice of the hand-written heap on ``(cost,
    cell, from)`` entries that this function replaced, so routes did not change
    (tests/test_dijkstra.py checks it on random graphs and on every example). Successors
    follow strictly earlier-settled cells, so they never form a cycle. Of parallel edges
    to the successor, the successor edge is the first tight one in ``graph.edges``.
    """
    n = graph.num_cells
    dist = np.full(n, np.inf)
    succ = np.full(n, -1, np.intp)
    sedge = np.full(n, -1, np.intp)
    # np.unique's values (ascending, each once) from a set: np.unique imports numpy.ma on
    # its first call (~16 ms of a fresh process's first plan)
    goals = np.array(sorted({int(c) for c in goal_cells}), np.intp)
    if n == 0 or goals.size == 0:
        return dist, succ, sedge
    a, b, idx = _topology(graph)
    w = np.asarray(weights, dtype=float)[idx]
    if len(a) <= HEAP_MAX_EDGES:
        return _heap_dijkstra(n, a, b, idx, w, goals)
    if len(a):
        # imported here: a small graph (the heap above) never needs SciPy (0.2 s to import)
        from scipy.sparse.csgraph import dijkstra

        # no two edges join the same pair (else the matrix keeps the cheapest of them)
        simple = len(np.unique(a * max(n, 1) + b)) == len(a)
        M = _cost_matrix(n, a, b, w, simple)
        dist = np.asarray(dijkstra(M, directed=True, indices=goals, min_only=True), float)
    # both directions of every edge, parallel ones too: arc i runs src[i] -> dst[i], from the
    # goal side; pos is the edge's place in graph.edges
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    ww = np.concatenate([w, w])
    ei = np.concatenate([idx, idx])
    pos = np.tile(np.arange(len(a)), 2)
    dist[goals] = 0.0
    is_goal = np.zeros(n, bool)
    is_goal[goals] = True
    tight = np.isfinite(dist[src]) & ~is_goal[dst] & (dist[src] + ww == dist[dst])
    src, dst, ei, pos = src[tight], dst[tight], ei[tight], pos[tight]
    lower = dist[src] < dist[dst]
    if not lower.all():  # zero-cost ties: which of two equal-cost cells is settled first
        tie = ~lower
        cells = np.unique(np.concatenate([src[tie], dst[tie]]))
        ready = is_goal.copy()
        ready[dst[lower]] = True
        rank = _settle_rank(n, cells, src[tie], dst[tie], ready)
        keep = lower | (rank[src] < rank[dst])
        src, dst, ei, pos = src[keep], dst[keep], ei[keep], pos[keep]
    order = np.lexsort((pos, src, dst))
    src, dst, ei = src[order], dst[order], ei[order]
    first = np.ones(len(dst), bool)
    first[1:] = dst[1:] != dst[:-1]
    succ[dst[first]] = src[first]
    sedge[dst[first]] = ei[first]
    return dist, succ, sedge


def _heap_dijkstra(n: int, a: NDArray[np.intp], b: NDArray[np.intp], idx: NDArray[np.intp],
                   w: FloatArray, goals: NDArray[np.intp]
                   ) -> tuple[FloatArray, NDArray[np.intp], NDArray[np.intp]]:
    """:func:`dijkstra_to_goal` on a small graph: a binary heap of ``(cost, cell, from)``
    entries on plain lists (the hand-written Dijkstra that the SciPy version replaced,
    tests/dijkstra_oracle.py), hand-written because SciPy's fixed costs per call exceed the
    whole search up to :data:`HEAP_MAX_EDGES` edges.

    The same results bit for bit: the costs are those of any Dijkstra (each is the least
    rounded sum ``cost_to_go[u] + w`` over the neighbours, as SciPy's), and the successor
    rule is the one :func:`dijkstra_to_goal` derives from the costs (an equal-cost
    relaxation replaces the successor only by a lower index, among cells not yet settled;
    of parallel edges the first tight one; tests/test_dijkstra.py compares both paths on
    random graphs with zero-cost edges and ties). ``a``, ``b``, ``idx``, ``w``: the edges
    of :func:`_topology` (in ``graph.edges`` order, self-loops left out) and their costs."""
    adj: list[list[tuple[int, int, float]]] = [[] for _ in range(n)]
    for x, y, e, c in zip(a.tolist(), b.tolist(), idx.tolist(), w.tolist(), strict=True):
        adj[x].append((y, e, c))
        adj[y].append((x, e, c))
    inf = math.inf
    dist = [inf] * n
    succ = [-1] * n
    sedge = [-1] * n
    done = [False] * n
    heap: list[tuple[float, int, int]] = []
    for g in goals.tolist():  # ascending, unique
        dist[g] = 0.0
        heap.append((0.0, g, -1))
    heapq.heapify(heap)
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        d, u, _ = pop(heap)
        if done[u]:
            continue
        done[u] = True
        for v, e, c in adj[u]:
            nd = d + c
            dv = dist[v]
            if nd < dv or (nd == dv and not done[v] and u < succ[v]):
                dist[v] = nd
                succ[v] = u
                sedge[v] = e
                push(heap, (nd, v, u))
    return (np.array(dist, float), np.array(succ, np.intp), np.array(sedge, np.intp))


@dataclass(frozen=True, eq=False)
class Plan:
    """A feedback plan over the cell graph and the route it gives from the start.

    Attributes
    ----------
    graph : CellGraph
    costs : Costs
    start, goal : State
    start_cells, goal_cells : tuple of int
        Cells containing the start / goal state.
    cost_to_go : (n,) ndarray
    successor : (n,) int ndarray
    successor_edge : (n,) int ndarray
    weights : (n_edges,) ndarray
        Edge costs used.
    start_cell : int
        The start cell taken (least cost-to-go among ``start_cells``).
    """

    graph: CellGraph
    costs: Costs
    start: State
    goal: State
    start_cells: tuple[int, ...]
    goal_cells: tuple[int, ...]
    cost_to_go: FloatArray
    successor: NDArray[np.intp]
    successor_edge: NDArray[np.intp]
    weights: FloatArray
    start_cell: int

    @cached_property
    def route(self) -> tuple[int, ...]:
        """Cells from the start cell to a goal cell."""
        out = [self.start_cell]
        while self.successor[out[-1]] >= 0:
            out.append(int(self.successor[out[-1]]))
            if len(out) > self.graph.num_cells:  # pragma: no cover - a cycle is a bug
                raise RuntimeError("successor cycle")
        return tuple(out)

    @cached_property
    def route_edges(self) -> tuple[Edge, ...]:
        return tuple(self.graph.edges[self.successor_edge[c]] for c in self.route[:-1])

    @property
    def cost(self) -> float:
        return float(self.cost_to_go[self.start_cell])

    def waypoints(self) -> FloatArray:
        """The route as states: the start, the centre of each exit region along the route (the
        ``exit_center`` of ``plan.json``'s path), the goal.

        Consecutive waypoints lie in a common cell of the route (an exit region is the shared
        part of two neighbouring cells), so the straight segment between them stays in that
        convex cell: safe for every θ of its slice. θ is unwrapped (shifted by multiples of
        2π) so that consecutive rows differ by less than π.

        Returns
        -------
        (k, 5) ndarray
            Rows ``(x, y, θ, w, h)``: m, rad, m; ``k = len(route) + 1``.
        """
        rows = [self.start.as_array()]
        rows += [np.asarray(e.region.center, dtype=float) for e in self.route_edges]
        rows.append(self.goal.as_array())
        W = np.array(rows, dtype=float)
        W[:, 2] = unwrap(W[:, 2])
        return W

    def check(self) -> None:
        """Re-check the route: consecutive cells adjacent, cost equals the sum of edge costs,
        ends in a goal cell, starts in a start cell.

        Raises
        ------
        PlanError
            When one of these fails (a bug: exit code 6). Plain ``if`` tests, not
            ``assert``: the check runs under ``python -O`` too.
        """
        r = self.route
        if r[0] not in self.start_cells:
            raise PlanError(f"route does not start in a start cell: it starts in cell {r[0]}, "
                            f"the start is in {list(self.start_cells)}")
        if r[-1] not in self.goal_cells:
            raise PlanError(f"route does not end in a goal cell: it ends in cell {r[-1]}, "
                            f"the goal is in {list(self.goal_cells)}")
        total = 0.0
        for a, b in zip(r[:-1], r[1:], strict=True):
            if not self.graph.has_edge(a, b):
                raise PlanError(f"route cells {a} and {b} are not adjacent")
            total += self.weights[self.graph.edge(a, b).index]
        if not math.isclose(total, self.cost, rel_tol=COST_RTOL, abs_tol=COST_RTOL):
            raise PlanError(f"route cost {total} != cost-to-go {self.cost}")


def _certificate(graph: CellGraph, start_cells: list[int], goal_cells: list[int],
                 **extra) -> NoPathCertificate:
    lab = graph.components

    def comp(cs: list[int]) -> frozenset[int]:
        labels = {int(lab[c]) for c in cs}
        return frozenset(int(i) for i in np.flatnonzero(np.isin(lab, list(labels))))

    return NoPathCertificate(tuple(start_cells), tuple(goal_cells), comp(start_cells),
                             comp(goal_cells), extra)


def plan_route(graph: CellGraph, start: State, goal: State, costs: Costs) -> Plan:
    """Feedback plan to ``goal`` over every cell and the route from ``start``.

    Raises
    ------
    NoPathError
        When the start or goal is in no cell, or the start cannot reach the goal.
    """
    cs = graph.cspace
    # Both states in one containment test (rows are independent, so each row is what
    # ``cs.cells_of_state`` gives): one pass over the slices' rows instead of two.
    S = np.stack([start.as_array(), goal.as_array()])
    if "table" in cs.__dict__:  # made already (cached_property)
        held = containing(cs.table, S)
    else:  # the same test without making the table (a first query, e.g. a lazy plan)
        held = cells_holding(cs, S)
    start_cells = np.flatnonzero(held[0]).tolist()
    goal_cells = np.flatnonzero(held[1]).tolist()
    if not goal_cells or not start_cells:
        which = "goal" if not goal_cells else "start"
        raise NoPathError(
            f"the {which} state is free but lies in no cell: the θ-slice over-approximation "
            f"excludes it; try a smaller slice_deg, or a slice_offset_deg that puts its θ "
            f"mid-slice", _certificate(graph, start_cells, goal_cells, reason=f"{which}_uncovered"))
    w = edge_costs(graph, costs)
    dist, succ, sedge = dijkstra_to_goal(graph, goal_cells, w)
    best = min(start_cells, key=lambda c: (dist[c], c))
    if not np.isfinite(dist[best]):
        raise NoPathError("no sequence of cells joins the start to the goal",
                          _certificate(graph, start_cells, goal_cells, reason="disconnected"))
    return Plan(graph=graph, costs=costs, start=start, goal=goal, start_cells=tuple(start_cells),
                goal_cells=tuple(goal_cells), cost_to_go=readonly(dist),
                successor=readonly(succ, dtype=np.intp), successor_edge=readonly(sedge, np.intp),
                weights=readonly(w), start_cell=int(best))
