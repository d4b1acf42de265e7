"""The planning pipeline in one call: scenario → C-space → graph → plan, and plan.json."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .cspace import CSpace, build_cspace
from .errors import NoPathError
from .planning import CellGraph, Plan, build_graph, plan_route
from .scenario import Scenario

__all__ = ["Planned", "plan_scenario", "plan_summary"]


@dataclass(frozen=True, eq=False)
class Planned:
    """Everything planning produced. ``plan`` is ``None`` when there is no path (then
    ``error`` holds the :class:`NoPathError` with its certificate)."""

    scenario: Scenario
    cspace: CSpace
    graph: CellGraph
    plan: Plan | None
    error: NoPathError | None
    seconds: float


def plan_scenario(scenario: Scenario, *, progress: Callable[[int, int], None] | None = None,
                  cspace: CSpace | None = None) -> Planned:
    """Build (or reuse) the C-space, build the graph and plan; never raises NoPathError."""
    t0 = time.perf_counter()
    cs = cspace if cspace is not None else build_cspace(scenario, progress=progress)
    graph = build_graph(cs)
    try:
        plan = plan_route(graph, scenario.start, scenario.goal, scenario.costs)
        err = None
    except NoPathError as exc:
        plan, err = None, exc
    return Planned(scenario, cs, graph, plan, err, time.perf_counter() - t0)


def plan_summary(p: Planned) -> dict[str, Any]:
    """The content of ``plan.json`` (see docs/outputs.md)."""
    cs, g = p.cspace, p.graph
    out: dict[str, Any] = {
        "name": p.scenario.name,
        "status": "ok" if p.plan is not None else "no_path",
        "cells": len(cs.cells),
        "cells_per_slice": list(cs.cells_per_slice),
        "edges": len(g.edges),
        "lateral_edges": sum(e.kind == "lateral" for e in g.edges),
        "rotational_edges": sum(e.kind == "rotational" for e in g.edges),
        "slices": len(cs.slices),
        "districts": len(cs.districts),
        "obstacle_pieces": len(cs.obstacles),
        "build_seconds": cs.build_seconds + g.build_seconds,
        "cspace_hash": cs.cspace_hash,
    }
    if p.plan is None:
        cert = p.error.certificate if p.error is not None else None
        out.update({"cost": None, "path": [], "message": str(p.error)})
        if cert is not None:
            out["certificate"] = {
                "start_cells": list(cert.start_cells), "goal_cells": list(cert.goal_cells),
                "start_component_size": len(cert.start_component),
                "goal_component_size": len(cert.goal_component),
                "reason": cert.extra.get("reason"),
            }
        return out
    plan = p.plan
    path = []
    for i, c in enumerate(plan.route):
        cell = cs.cells[c]
        exit_center = (plan.route_edges[i].region.center.tolist()
                       if i < len(plan.route_edges) else None)
        path.append({"cell": c, "slice": cell.slice, "district": cell.district,
                     "exit_center": exit_center})
    out.update({
        "cost": plan.cost,
        "start_cell": plan.start_cell,
        "goal_cells": list(plan.goal_cells),
        "path": path,
        "rotations": sum(e.kind == "rotational" for e in plan.route_edges),
        "districts_visited": list(dict.fromkeys(cs.cells[c].district for c in plan.route)),
        "reachable_cells": int(np.isfinite(plan.cost_to_go).sum()),
    })
    return out
