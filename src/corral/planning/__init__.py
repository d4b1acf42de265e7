"""Cell graph with exit regions, and the Dijkstra feedback plan."""

from .graph import CellGraph, Edge, ExitRegion, build_graph
from .plan import Plan, dijkstra_to_goal, edge_costs, plan_route

__all__ = ["CellGraph", "Edge", "ExitRegion", "Plan", "build_graph", "dijkstra_to_goal",
           "edge_costs", "plan_route"]
