"""The graph and the feedback plan: routes re-checked, Bellman optimality of the cost-to-go,
no-path certificates, and the paper example's two routes."""

from __future__ import annotations

import numpy as np
import pytest

from corral import NoPathError, scenario_from_dict
from corral.pipeline import plan_scenario, plan_summary
from corral.planning import edge_costs, plan_route
from corral.scenario import Costs

from .conftest import small_dict


def check_feedback_plan(plan):
    """Every reachable non-goal cell's successor is adjacent and achieves its cost-to-go;
    no edge gives a shorter cost (Bellman); the route is valid."""
    g = plan.graph
    d = plan.cost_to_go
    w = plan.weights
    goal = set(plan.goal_cells)
    for c in range(g.num_cells):
        if c in goal:
            assert d[c] == 0 and plan.successor[c] == -1
        elif np.isfinite(d[c]):
            s = int(plan.successor[c])
            assert g.has_edge(c, s)
            e = g.edge(c, s)
            assert e.index == plan.successor_edge[c]
            assert d[c] == pytest.approx(w[e.index] + d[s])
        else:
            assert plan.successor[c] == -1
    for e in g.edges:
        if np.isfinite(d[e.u]) or np.isfinite(d[e.v]):
            assert d[e.u] <= d[e.v] + w[e.index] + 1e-12
            assert d[e.v] <= d[e.u] + w[e.index] + 1e-12
    plan.check()


def test_small_plan_is_a_valid_feedback_plan(small_planned):
    check_feedback_plan(small_planned.plan)


def test_paper_plan_is_a_valid_feedback_plan(paper_planned):
    check_feedback_plan(paper_planned.plan)


def test_paper_rotation_cost_changes_route(paper_planned):
    """rotation = 1: the short route rotates through the channel (districts 4, 5);
    rotation = 2: the longer corridor route with no rotation through more districts."""
    p1 = paper_planned.plan
    p2 = plan_route(paper_planned.graph, p1.start, p1.goal, Costs(lateral=1.0, rotation=2.0))
    check_feedback_plan(p2)
    rot1 = sum(e.kind == "rotational" for e in p1.route_edges)
    rot2 = sum(e.kind == "rotational" for e in p2.route_edges)
    d1 = {paper_planned.cspace.cells[c].district for c in p1.route}
    d2 = {paper_planned.cspace.cells[c].district for c in p2.route}
    assert rot1 >= 2 and {4, 5} <= d1
    assert rot2 == 0 and {1, 2, 6} <= d2 and not d2 & {4, 5}
    assert len(d2) > len(d1)
    # slices visited by the short route include the channel's slice [30°, 50°]
    slices = {paper_planned.cspace.cells[c].slice for c in p1.route}
    assert 2 in slices
    # the start is in district 3 and the goal in district 7, as in the paper
    cells = paper_planned.cspace.cells
    assert cells[p1.route[0]].district == 3 and cells[p1.route[-1]].district == 7


def test_paper_example_file_with_cost2_matches(tmp_path):
    from corral import load_scenario

    from .conftest import EXAMPLES

    a = load_scenario(EXAMPLES / "paper.toml")
    b = load_scenario(EXAMPLES / "paper_rotation_cost2.toml")
    assert a.cspace_hash == b.cspace_hash  # same C-space, only the costs differ
    assert b.costs.rotation == 2.0 and a.costs.rotation == 1.0


def test_no_path_certificate_components_disjoint():
    d = small_dict()
    d["workspace"]["obstacles"].append([[7, 0], [7.4, 0], [7.4, 9], [7, 9]])
    p = plan_scenario(scenario_from_dict(d))
    assert p.plan is None
    cert = p.error.certificate
    assert cert.check()
    assert set(cert.start_cells) <= cert.start_component
    assert set(cert.goal_cells) <= cert.goal_component
    # the certificate is backed by the graph: no edge leaves the start component
    for e in p.graph.edges:
        assert (e.u in cert.start_component) == (e.v in cert.start_component)
    with pytest.raises(NoPathError):
        plan_route(p.graph, p.scenario.start, p.scenario.goal, p.scenario.costs)


def test_metric_costs_give_valid_plan(small_planned):
    p = plan_route(small_planned.graph, small_planned.plan.start, small_planned.plan.goal,
                   Costs(kind="metric", lateral=1.0, rotation=1.0, theta_scale=2.0))
    check_feedback_plan(p)
    w = edge_costs(small_planned.graph, p.costs)
    assert np.all(w > 0)


def test_plan_is_deterministic():
    a = plan_summary(plan_scenario(scenario_from_dict(small_dict())))
    b = plan_summary(plan_scenario(scenario_from_dict(small_dict())))
    for k in ("build_seconds", "plan_seconds"):  # timing fields
        a.pop(k)
        b.pop(k)
    assert a == b


def test_graph_edges_sorted_and_unique(small_planned):
    pairs = [(e.u, e.v) for e in small_planned.graph.edges]
    assert pairs == sorted(pairs) and len(set(pairs)) == len(pairs)
    assert all(u < v for u, v in pairs)


def test_plan_summary_counts_edge_kinds_without_making_edges(paper_planned):
    """plan.json's lateral/rotational counts are those of the edges' kinds, read off the
    table's array: summarising makes an Edge object for the route's edges only (a city map
    has 84,173 edges)."""
    from corral.pipeline import plan_summary
    from corral.planning.graph import EdgeTable

    E = paper_planned.graph.edges
    assert isinstance(E, EdgeTable)
    made = sum(e is not None for e in E._made)
    s = plan_summary(paper_planned)
    after = sum(e is not None for e in E._made)
    assert after - made <= len(paper_planned.plan.route) < len(E) // 10
    kinds = [e.kind for e in E]
    assert s["lateral_edges"] == kinds.count("lateral") > 0
    assert s["rotational_edges"] == kinds.count("rotational") > 0
    assert s["lateral_edges"] + s["rotational_edges"] == s["edges"] == len(E)
