"""Dijkstra of the feedback plan: the hand-written heap (tests/dijkstra_oracle.py) against
scipy.sparse.csgraph (corral.planning.dijkstra_to_goal), side by side in one run.

Usage::

    python benchmarks/dijkstra.py [SCENARIO] [--grid N] [--repeats R]

Plans the scenario (default examples/room_32_32_4.toml) once, then times both functions on its
cell graph and goal cells (unit costs, as planned, and metric costs), and on a generated
N × N grid graph (default N = 300: 90,000 cells, ~180,000 edges; weights from {1, 2} with
a tenth zero, so ties and zero-cost edges abound; then the same grid without zeros).
Prints the median wall time of R repeats (ms) and checks that both return identical costs,
successors and successor edges. "new ms" is a repeated call on the same graph (its edge
arrays cached); "new cold" a first call on a fresh graph object, which reads the arrays
off the Edge objects. Timings are noisy on a shared machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.dijkstra_oracle import oracle_dijkstra_to_goal  # noqa: E402

from corral import load_scenario  # noqa: E402
from corral.pipeline import plan_scenario  # noqa: E402
from corral.planning import dijkstra_to_goal, edge_costs  # noqa: E402
from corral.scenario import Costs  # noqa: E402


@dataclass(frozen=True)
class GridEdge:
    index: int
    u: int
    v: int


@dataclass(frozen=True, eq=False)
class GridGraph:
    num_cells: int
    edges: tuple[GridEdge, ...]


def grid_graph(n: int, rng: np.random.Generator, zeros: float) -> tuple[GridGraph, np.ndarray]:
    """An n × n 4-connected grid and its edge weights (1 or 2, a fraction ``zeros`` 0)."""
    ids = np.arange(n * n).reshape(n, n)
    u = np.concatenate([ids[:, :-1].ravel(), ids[:-1, :].ravel()])
    v = np.concatenate([ids[:, 1:].ravel(), ids[1:, :].ravel()])
    edges = tuple(GridEdge(i, int(a), int(b)) for i, (a, b) in enumerate(zip(u, v, strict=True)))
    w = rng.choice([1.0, 2.0], len(u))
    w[rng.random(len(u)) < zeros] = 0.0
    return GridGraph(n * n, edges), w


def median_ms(fn, repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(out)


def compare(label: str, graph, goals: list[int], w: np.ndarray, repeats: int) -> None:
    old = oracle_dijkstra_to_goal(graph, goals, w)
    new = dijkstra_to_goal(graph, goals, w)
    same = all(np.array_equal(a, b) for a, b in zip(old, new, strict=True))
    t_old = median_ms(lambda: oracle_dijkstra_to_goal(graph, goals, w), repeats)
    t_new = median_ms(lambda: dijkstra_to_goal(graph, goals, w), repeats)
    t_cold = median_ms(lambda: dijkstra_to_goal(replace(graph), goals, w), repeats)
    print(f"{label:<34} {graph.num_cells:>7} {len(graph.edges):>7} {t_old:>9.2f} "
          f"{t_new:>9.2f} {t_cold:>9.2f} {t_old / t_new:>7.1f}x  "
          f"{'identical' if same else 'DIFFERENT'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "examples/room_32_32_4.toml"))
    ap.add_argument("--grid", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()

    planned = plan_scenario(load_scenario(args.scenario))
    if planned.plan is None:
        raise SystemExit(f"{args.scenario}: no path")
    graph, goals = planned.graph, list(planned.plan.goal_cells)
    print(f"{'graph':<34} {'cells':>7} {'edges':>7} {'old ms':>9} {'new ms':>9} "
          f"{'new cold':>9} {'speed-up':>8}  result")
    name = Path(args.scenario).name
    compare(f"{name} (as planned)", graph, goals, planned.plan.weights, args.repeats)
    compare(f"{name} (metric costs)", graph, goals,
            edge_costs(graph, Costs(kind="metric")), args.repeats)
    for zeros, what in ((0.1, "ties, zeros"), (0.0, "ties, no zeros")):
        g, w = grid_graph(args.grid, np.random.default_rng(0), zeros)
        compare(f"grid {args.grid}x{args.grid} ({what})", g, [0, g.num_cells // 2],
                w, max(1, args.repeats // 3))


if __name__ == "__main__":
    main()
