"""Feedback plan over every cell: Dijkstra from the goal cells (METHOD.md section 5).

The plan gives every cell in the goal's component a cost-to-go and one successor; cells outside
it have infinite cost. ``route`` follows successors from the start. When the start cannot reach
the goal, :class:`~corral.errors.NoPathError` carries the certificate (start and goal
components, disjoint: Theorem 4.6).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from ..errors import NoPathCertificate, NoPathError
from ..geometry.hpoly import readonly
from ..scenario import Costs, State
from .graph import CellGraph, Edge

__all__ = ["Plan", "edge_costs", "plan_route", "dijkstra_to_goal"]

FloatArray = NDArray[np.float64]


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
    out = np.empty(len(graph.edges))
    cells = graph.cspace.cells
    dth = graph.cspace.abstraction.slice_width
    for e in graph.edges:
        if costs.kind == "unit":
            out[e.index] = costs.lateral if e.kind == "lateral" else costs.rotation
            continue
        d = np.linalg.norm(_vertex_mean(cells[e.u]) - _vertex_mean(cells[e.v]))
        out[e.index] = costs.lateral * d
        if e.kind == "rotational":
            out[e.index] += costs.rotation * costs.theta_scale * dth
    return out


def dijkstra_to_goal(graph: CellGraph, goal_cells: list[int],
                     weights: FloatArray) -> tuple[FloatArray, NDArray[np.intp],
                                                   NDArray[np.intp]]:
    """Multi-source Dijkstra from ``goal_cells`` over the undirected cell graph.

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
    Ties are broken by the lower cell index, so the result is deterministic. A binary heap on
    plain lists: graphs here have at most ~10^5 edges, and this keeps zero-cost edges exact
    (SciPy's sparse Dijkstra drops explicit zeros).
    """
    n = graph.num_cells
    adj: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    for e in graph.edges:
        adj[e.u].append((e.v, e.index))
        adj[e.v].append((e.u, e.index))
    dist = np.full(n, np.inf)
    succ = np.full(n, -1, np.intp)
    sedge = np.full(n, -1, np.intp)
    heap: list[tuple[float, int, int]] = []
    for g in sorted(set(goal_cells)):
        dist[g] = 0.0
        heap.append((0.0, g, -1))
    heapq.heapify(heap)
    done = np.zeros(n, bool)
    while heap:
        d, u, _ = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        for v, ei in adj[u]:
            nd = d + weights[ei]
            if nd < dist[v] or (nd == dist[v] and not done[v] and u < succ[v]):
                dist[v] = nd
                succ[v] = u
                sedge[v] = ei
                heapq.heappush(heap, (nd, v, u))
    return dist, succ, sedge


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
        W[:, 2] = np.unwrap(W[:, 2])
        return W

    def check(self) -> None:
        """Re-check the route: consecutive cells adjacent, cost equals the sum of edge costs,
        ends in a goal cell, starts in a start cell. Raises AssertionError otherwise."""
        r = self.route
        assert r[0] in self.start_cells, "route does not start in a start cell"
        assert r[-1] in self.goal_cells, "route does not end in a goal cell"
        total = 0.0
        for a, b in zip(r[:-1], r[1:], strict=True):
            assert self.graph.has_edge(a, b), f"cells {a} and {b} are not adjacent"
            total += self.weights[self.graph.edge(a, b).index]
        assert math.isclose(total, self.cost, rel_tol=1e-12, abs_tol=1e-12), (
            f"route cost {total} != cost-to-go {self.cost}")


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
    start_cells = cs.cells_of_state(start.as_array())
    goal_cells = cs.cells_of_state(goal.as_array())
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
