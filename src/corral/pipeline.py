"""The planning pipeline in one call: scenario → C-space → graph → plan, and plan.json."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .cspace import CSpace, build_cspace
from .cspace.parallel import Executor
from .cspace.rows import on_clear
from .errors import NoPathError, ScenarioError
from .planning import CellGraph, Plan, build_graph, plan_route
from .planning.graph import edge_arrays
from .robots.constraints import GroupLayout, describes_group, group_layout
from .robots.frame import RobotError
from .scenario import Scenario
from .table import remember

if TYPE_CHECKING:  # pragma: no cover
    from .planning.lazy import LazyStats

__all__ = ["Planned", "plan_scenario", "plan_summary", "planning_scenario"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Planned:
    """Everything planning produced. ``plan`` is ``None`` when there is no path (then
    ``error`` holds the :class:`NoPathError` with its certificate).

    ``cspace_file`` is the stored C-space the graph was loaded from (``None``: built here);
    ``seconds`` is the wall time of :func:`plan_scenario` (build or load, and Dijkstra);
    ``lazy`` what a lazy build did (``None``: not asked for).

    ``scenario`` is the scenario as planned: the given one with the group's rows added when
    they cut its shape polygon (:func:`planning_scenario`; ``layout.tightened``), so its
    ``abstraction`` and ``cspace_hash`` are those of the C-space; ``user`` is the scenario as
    given; ``layout`` the group's grid and rows (:class:`~corral.robots.GroupLayout`)."""

    scenario: Scenario
    cspace: CSpace
    graph: CellGraph
    plan: Plan | None
    error: NoPathError | None
    seconds: float
    cspace_file: str | None = None
    lazy: LazyStats | None = None
    user: Scenario | None = None
    layout: GroupLayout | None = None


#: :func:`_group_layout`'s memo: the layouts of the last few (abstraction, group, controller,
#: tolerance) keys, least recently made first; emptied by
#: :func:`corral.cspace.rows.clear_row_cache`.
_LAYOUTS: dict[tuple, GroupLayout] = {}
_LAYOUTS_MAX = 8
on_clear(_LAYOUTS.clear)


def _group_layout(scenario: Scenario, controller: str | None) -> GroupLayout:
    """:func:`~corral.robots.constraints.group_layout` of the scenario's abstraction, group
    and tolerance, memoised on them (frozen dataclasses, equal by value): it does not depend
    on the start, the goal or the costs, and was ~90 us of every plan of a group scenario
    (a lazy plan on examples/doorway.toml is ~0.6 ms). The layout is a frozen object, shared
    by the plans of equal keys whose abstraction is the same object (the layout's ``user``;
    copies of a scenario with another start or goal share it), so that an equal abstraction
    with other bits (-0.0 for 0.0) gets its own. Not memoised when a key is unhashable or
    the layout raises."""
    key = (scenario.abstraction, scenario.group, controller, scenario.tol)
    try:
        hit = _LAYOUTS.get(key)
    except TypeError:  # an unhashable field (a hand-made scenario)
        return group_layout(scenario.abstraction, scenario.group, controller, tol=scenario.tol)
    if hit is None or hit.user is not scenario.abstraction:
        hit = group_layout(scenario.abstraction, scenario.group, controller, tol=scenario.tol)
        remember(_LAYOUTS, key, hit, _LAYOUTS_MAX)
    return hit


def planning_scenario(scenario: Scenario, controller: str | None = None
                      ) -> tuple[Scenario, GroupLayout | None]:
    """The scenario the planner must use, and the group's layout.

    The scenario's shape rows intersected with the rows its group needs for ``controller``
    (default ``[group] controller``) and layout (:func:`corral.robots.group_layout`: a grid
    that fits every allowed shape, else the rows it needs added), so that the robots' spacing
    holds at every shape a plan can use (docs/robots.md, "Spacing"). The scenario itself when
    the group fits (same ``cspace_hash``); otherwise a copy with the tightened abstraction
    (another ``cspace_hash``: a C-space file of ``corral build`` is built with the same rows).
    A scenario loaded without a ``[group]`` table describes no robots: it is planned alone, and
    the layout is ``None`` (:func:`corral.robots.constraints.describes_group`).

    Raises
    ------
    ScenarioError
        The group keeps its spacing in no shape the rows allow (names ``group.robots``).
    """
    if not describes_group(scenario.raw):
        return scenario, None
    try:
        layout = _group_layout(scenario, controller)
    except RobotError as exc:
        raise ScenarioError(str(exc), key="group.robots", source=scenario.source) from None
    if not layout.tightened:
        return scenario, layout
    log.info("group: %s", layout.describe())
    return scenario.with_(abstraction=layout.abstraction), layout


def plan_scenario(scenario: Scenario, *, progress: Callable[[int, int], None] | None = None,
                  cspace: CSpace | None = None, graph: CellGraph | None = None,
                  cspace_file: str | Path | None = None, workers: int | str = "auto",
                  executor: Executor | None = None, lazy: bool = False,
                  certify: bool = True, controller: str | None = None) -> Planned:
    """Build (or reuse) the C-space and the graph, and plan; never raises NoPathError.

    The planner uses the scenario's shape rows intersected with the group's
    (:func:`planning_scenario`).

    Parameters
    ----------
    scenario : Scenario
    progress : callable(done, total), optional
        Progress of the C-space build.
    cspace : CSpace, optional
        A C-space already built for this scenario's workspace and abstraction.
    graph : CellGraph, optional
        A graph already built (then only Dijkstra runs).
    cspace_file : path, optional
        A file written by ``corral build`` / :func:`corral.planning.store.save_graph`; checked
        against the scenario (hash, format version) and used as ``graph``.
    certify : bool
        Re-certify ``cspace_file`` against the scenario's geometry (default; docs/certify.md:
        ~0.5-1 s on the paper example, ~3 s on examples/room_32_32_4.toml): a forged file is
        refused with a :class:`~corral.errors.CertificationError` (exit 4). False trusts the
        file's digest, which only catches damage.
    workers, executor
        How the C-space is built when it is: see :func:`corral.cspace.build_cspace`.
    lazy : bool
        Build only the (slice, district) tasks a first route needs
        (:func:`corral.planning.lazy.lazy_graph`): exact cells and edges, a valid route, but
        not the cheapest one for sure, and a feedback plan over the built cells only
        (``cspace.complete`` is False). When the lazy search finds no route, everything is
        built, so a "no path" answer carries the whole graph's certificate. Ignored when a
        C-space, graph or file is given.
    controller : str, optional
        The robots' controller, whose rows the planner adds (default ``[group] controller``).

    Raises
    ------
    ScenarioError
        A given C-space, graph or file that was built for another workspace or abstraction.
    """
    t0 = time.perf_counter()
    user = scenario
    scenario, layout = planning_scenario(user, controller)
    source = None
    if cspace_file is not None:
        # Imported on use, not at module level (as lazy_graph below): certify and the lazy
        # planner load scipy.sparse/scipy.optimize, which a plain build never needs.
        from .certify import load_graph

        graph = load_graph(cspace_file, scenario, certify=certify)
        source = str(cspace_file)
    given = graph.cspace if graph is not None else cspace
    if given is not None and given.cspace_hash and given.cspace_hash != scenario.cspace_hash:
        raise ScenarioError("the given C-space was built for another workspace or abstraction "
                            "(cspace_hash differs)", source=scenario.source)
    stats = None
    if graph is None and cspace is None and lazy:
        from .planning.lazy import lazy_graph

        graph, stats = lazy_graph(scenario)
        if graph is None:
            log.info("lazy build found no route (%d of %d tasks built): building the whole "
                     "C-space", stats.tasks_built, stats.tasks_total)
    if graph is None:
        cs = cspace if cspace is not None else build_cspace(
            scenario, progress=progress, workers=workers, executor=executor)
        graph = build_graph(cs, workers=workers, executor=executor)
    try:
        plan = plan_route(graph, scenario.start, scenario.goal, scenario.costs)
        err = None
    except NoPathError as exc:
        plan, err = None, exc
    return Planned(scenario, graph.cspace, graph, plan, err, time.perf_counter() - t0, source,
                   stats, user, layout)


def plan_summary(p: Planned) -> dict[str, Any]:
    """The content of ``plan.json`` (see docs/outputs.md)."""
    cs, g = p.cspace, p.graph
    # from the edges' kind array: iterating an EdgeTable would make an Edge object per edge
    n_lateral = int(np.count_nonzero(edge_arrays(g)[2]))
    out: dict[str, Any] = {
        "name": p.scenario.name,
        "status": "ok" if p.plan is not None else "no_path",
        "cells": len(cs.cells),
        "cells_per_slice": list(cs.cells_per_slice),
        "edges": len(g.edges),
        "lateral_edges": n_lateral,
        "rotational_edges": len(g.edges) - n_lateral,
        "slices": len(cs.slices),
        "districts": len(cs.districts),
        "obstacle_pieces": len(cs.obstacles),
        "build_seconds": cs.build_seconds + g.build_seconds,
        "cspace_hash": cs.cspace_hash,
        "cspace_file": p.cspace_file,
        "plan_seconds": p.seconds,
        "complete": cs.complete,
    }
    if p.layout is not None:
        out["group"] = p.layout.to_dict()
    if p.lazy is not None:
        out["lazy"] = {"tasks_built": p.lazy.tasks_built, "tasks_total": p.lazy.tasks_total,
                       "joined": p.lazy.joined, "seconds": p.lazy.seconds}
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
