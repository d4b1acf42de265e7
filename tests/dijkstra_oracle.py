"""The hand-written Dijkstra that ``corral.planning.plan.dijkstra_to_goal`` replaced, kept as
the test oracle of the SciPy version (tests/test_dijkstra.py, benchmarks/dijkstra.py).

A binary heap of ``(cost, cell, from)`` entries on plain lists, moved here unchanged from
src/corral/planning/plan.py (its docstring's claim that SciPy drops explicit zeros is not
true of SciPy >= 1.11: tests/test_dijkstra.py checks zero-cost edges).
"""

from __future__ import annotations

import heapq

import numpy as np
from numpy.typing import NDArray

__all__ = ["oracle_dijkstra_to_goal"]


def oracle_dijkstra_to_goal(graph, goal_cells: list[int],
                            weights: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                   NDArray[np.intp],
                                                                   NDArray[np.intp]]:
    """Multi-source Dijkstra from ``goal_cells`` over the undirected cell graph.

    ``graph`` needs ``num_cells`` and ``edges`` (objects with ``u``, ``v``, ``index``).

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
    A cell's successor is the lowest-index neighbour, among those settled before it, that
    achieves its cost-to-go (an equal-cost relaxation replaces the successor only by a lower
    index).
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
