"""The lazy, goal-directed build (corral.planning.lazy): the full graph restricted to the built
tasks, a valid route, a safe simulated run, and the same "no path" answer as a full build."""

from __future__ import annotations

import json

import numpy as np
import pytest

from corral import load_scenario, scenario_from_dict
from corral.cli import main
from corral.control import build_feedback, control_config
from corral.cspace import build_cspace
from corral.pipeline import plan_scenario
from corral.planning import build_graph, plan_route
from corral.planning.lazy import cell_correspondence, lazy_graph
from corral.planning.store import save_graph
from corral.sim import simulate
from corral.verify import check_trajectory

from .conftest import EXAMPLES, small_dict


def _random_scene(seed: int) -> dict:
    """A 14 x 9 m room with 6 random boxes; start and goal in opposite corners."""
    rng = np.random.default_rng(seed)
    obstacles = []
    for _ in range(6):
        x, y = rng.uniform([3.5, 0.5], [10.5, 8.0])
        w, h = rng.uniform(0.3, 1.6, size=2)
        obstacles.append([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    return small_dict(
        workspace={"boundary": [[0, 0], [14, 0], [14, 9], [0, 9]], "obstacles": obstacles,
                   "max_obstacles_per_district": 2},
        abstraction={"width": [1.0, 3.0], "height": [1.0, 3.0], "w_plus_h": [2.0, 4.0]},
        start={"x": 1.6, "y": 1.6, "theta_deg": 0, "width": 1.5, "height": 1.5},
        goal={"x": 12.4, "y": 7.4, "theta_deg": 0, "width": 1.5, "height": 1.5})


SCENES = {
    "paper": lambda: load_scenario(EXAMPLES / "paper.toml"),
    "doorway": lambda: load_scenario(EXAMPLES / "doorway.toml"),
    "small": lambda: scenario_from_dict(small_dict()),
    **{f"random{s}": (lambda s=s: scenario_from_dict(_random_scene(s))) for s in (1, 2, 3)},
}


@pytest.fixture(scope="module", params=sorted(SCENES))
def both(request):
    """(scenario, lazy graph, full graph) of one scene."""
    sc = SCENES[request.param]()
    lazy, stats = lazy_graph(sc)
    assert lazy is not None and stats.joined, request.param
    return sc, lazy, build_graph(build_cspace(sc, workers=1))


def _cell_map(lazy, full) -> dict[int, int]:
    """Lazy cell index -> full cell index."""
    return cell_correspondence(lazy.cspace, full.cspace)


def test_cells_are_the_full_builds_cells_of_the_built_tasks(both):
    _, lazy, full = both
    assert not lazy.cspace.complete and full.cspace.complete
    m = _cell_map(lazy, full)
    tasks = {(c.slice, c.district) for c in lazy.cspace.cells}
    # every cell of a built task is there, and only those
    assert sorted(m.values()) == [c.index for c in full.cspace.cells
                                  if (c.slice, c.district) in tasks]
    for i, j in m.items():
        a, b = lazy.cspace.cells[i], full.cspace.cells[j]
        assert np.array_equal(a.A, b.A) and np.array_equal(a.b, b.b)
        assert np.array_equal(a.vertices, b.vertices)
        assert a.center.tobytes() == b.center.tobytes() and a.radius == b.radius
    # numbered in (slice, district, piece) order, like a full build, each cell's index its
    # place (the search's cells, numbered in build order, are renumbered or kept)
    keys = [(c.slice, c.district) for c in lazy.cspace.cells]
    assert keys == sorted(keys)
    assert [c.index for c in lazy.cspace.cells] == list(range(len(lazy.cspace.cells)))


def test_edges_are_the_full_graphs_edges_among_built_cells(both):
    _, lazy, full = both
    tol = full.cspace.tol
    m = _cell_map(lazy, full)
    built = set(m.values())
    want = {(e.u, e.v, e.kind) for e in full.edges if e.u in built and e.v in built}
    got = {(min(m[e.u], m[e.v]), max(m[e.u], m[e.v]), e.kind) for e in lazy.edges}
    assert got == want
    for e in lazy.edges:
        f = full.edge(m[e.u], m[e.v])
        r, s = e.region, f.region
        # the same region, bit for bit: rows, hyperplane, θ range, Chebyshev centre and radius
        # (each region's LP is solved on its own, its pair oriented as in the full build)
        assert (r.kind, r.theta, r.offset, r.radius) == (s.kind, s.theta, s.offset, s.radius)
        for x, y in ((r.A, s.A), (r.b, s.b), (r.center, s.center)):
            assert x.tobytes() == y.tobytes()
        assert (r.normal is None) == (s.normal is None)
        if e.kind == "lateral":
            assert r.normal.tobytes() == s.normal.tobytes()
            # the normal points out of the edge's u cell, as in a full build
            u = lazy.cspace.cells[e.u]
            assert np.min(np.abs(u.A - r.normal).max(axis=1)) <= 1e-7
        assert s.contains(r.center, tol=tol)


def test_route_is_valid_and_its_run_is_safe(both):
    sc, lazy, full = both
    plan = plan_route(lazy, sc.start, sc.goal, sc.costs)
    plan.check()
    m = _cell_map(lazy, full)
    for a, b in zip(plan.route[:-1], plan.route[1:], strict=True):
        assert full.has_edge(m[a], m[b])
    fp = build_feedback(plan, control_config(sc))
    run = simulate(fp, sc.start.as_array(), cell=plan.start_cell)
    assert run.reached_goal
    rep = check_trajectory(sc, run.t, run.states)
    assert rep.ok, rep.violations[:3]


def test_builds_fewer_tasks_than_the_whole_map():
    sc = SCENES["paper"]()
    _, stats = lazy_graph(sc)
    assert stats.joined and stats.tasks_built < stats.tasks_total / 4
    assert len(stats.order) == len(set(stats.order)) == stats.tasks_built


def test_no_path_gives_the_full_builds_certificate():
    sc = load_scenario(EXAMPLES / "blocked.toml")
    lazy = plan_scenario(sc, lazy=True, workers=1)
    full = plan_scenario(sc, workers=1)
    assert lazy.plan is None and full.plan is None
    a, b = lazy.error.certificate, full.error.certificate
    assert (len(a.start_component), len(a.goal_component)) == (
        len(b.start_component), len(b.goal_component))
    assert lazy.cspace.complete and len(lazy.cspace.cells) == len(full.cspace.cells)


def test_uncovered_goal_falls_back_to_the_full_build():
    # a goal θ between slices that its shape cannot take (the paper's 20° slices exclude it)
    d = small_dict(goal={"x": 13.0, "y": 4.0, "theta_deg": 10, "width": 2.1, "height": 5.9})
    sc = scenario_from_dict(d)
    graph, stats = lazy_graph(sc)
    p = plan_scenario(sc, lazy=True, workers=1)
    if graph is None:
        assert not stats.joined and p.cspace.complete
    assert (p.plan is None) == (plan_scenario(sc, workers=1).plan is None)


def test_a_lazy_cspace_cannot_be_stored(tmp_path):
    graph, _ = lazy_graph(SCENES["doorway"]())
    with pytest.raises(ValueError, match="lazy"):
        save_graph(tmp_path / "c.npz", graph)
    assert not list(tmp_path.iterdir())


def test_cli_plan_lazy(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["-q", "plan", str(EXAMPLES / "doorway.toml"), "--lazy", "--out", str(out),
                 "--no-figures", "--coverage-samples", "0"]) == 0
    d = json.loads((out / "plan.json").read_text())
    assert d["status"] == "ok" and d["complete"] is False
    assert d["lazy"]["joined"] and d["lazy"]["tasks_built"] < d["lazy"]["tasks_total"]
    assert "lazy" in capsys.readouterr().out


def test_a_closed_start_component_stops_the_search_early():
    # the start sits in a walled 5 x 5 m pen in a 60 x 10 m hall with pillars (which split the
    # hall into many districts): its component closes after the pen's tasks and their
    # neighbours, long before the goal's side would
    pen = [[[3, 2.5], [8.5, 2.5], [8.5, 3], [3, 3]], [[3, 7.5], [8.5, 7.5], [8.5, 8], [3, 8]],
           [[3, 3], [3.5, 3], [3.5, 7.5], [3, 7.5]], [[8, 3], [8.5, 3], [8.5, 7.5], [8, 7.5]]]
    pillars = [[[x, 4.8], [x + 0.4, 4.8], [x + 0.4, 5.2], [x, 5.2]] for x in range(14, 58, 4)]
    d = small_dict(
        workspace={"boundary": [[0, 0], [60, 0], [60, 10], [0, 10]], "obstacles": pen + pillars,
                   "max_obstacles_per_district": 2},
        abstraction={"slice_deg": 30, "slice_offset_deg": -15, "width": [1.0, 3.0],
                     "height": [1.0, 3.0], "w_plus_h": [2.0, 4.0]},
        start={"x": 5.75, "y": 5.25, "theta_deg": 0, "width": 1.5, "height": 1.5},
        goal={"x": 57.0, "y": 2.0, "theta_deg": 0, "width": 1.5, "height": 1.5})
    sc = scenario_from_dict(d)
    graph, stats = lazy_graph(sc)
    assert graph is None and not stats.joined
    assert stats.tasks_built < stats.tasks_total / 2
    p = plan_scenario(sc, lazy=True, workers=1)  # falls back to the full build
    assert p.plan is None and p.cspace.complete
    # the closure was real: every cell of the full graph's start component lies in a task the
    # lazy search had built, and so do the cells next to it
    built = set(stats.order)
    comp = p.error.certificate.start_component
    assert comp and all((p.cspace.cells[c].slice, p.cspace.cells[c].district - 1) in built
                        for c in comp)
    nb = {n for c in comp for n in p.graph.neighbors[c]}
    assert nb <= set(comp)


def test_cli_run_lazy_then_check(tmp_path):
    out = tmp_path / "r"
    doorway = str(EXAMPLES / "doorway.toml")
    assert main(["-q", "run", doorway, "--lazy", "--out", str(out), "--no-figures",
                 "--animation", "none"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["violations"] == []
    assert json.loads((out / "plan.json").read_text())["complete"] is False
    assert main(["-q", "check", doorway, str(out)]) == 0


def test_lazy_build_is_deterministic():
    sc = SCENES["random2"]()
    (g1, s1), (g2, s2) = lazy_graph(sc), lazy_graph(sc)
    assert s1.order == s2.order
    assert [(e.u, e.v, e.kind) for e in g1.edges] == [(e.u, e.v, e.kind) for e in g2.edges]
    for e1, e2 in zip(g1.edges, g2.edges, strict=True):
        assert np.array_equal(e1.region.center, e2.region.center)


@pytest.mark.parametrize("name", ["random1", "paper"])
def test_a_ring_after_the_first_route_keeps_the_guarantees_and_never_costs_more(name):
    """``ring=1``: more tasks, still the full graph among the built cells (bit for bit), a
    route no dearer than the first one and no cheaper than the full build's."""
    sc = SCENES[name]()
    g0, s0 = lazy_graph(sc)
    g1, s1 = lazy_graph(sc, ring=1)
    assert g0 is not None and g1 is not None and s1.joined
    assert s1.order[:len(s0.order)] == s0.order and s1.tasks_built > s0.tasks_built
    full = build_graph(build_cspace(sc, workers=1))
    m = cell_correspondence(g1.cspace, full.cspace)
    # the second assembly's cells (the search's, kept or renumbered): each index its place,
    # the full build's arrays
    assert [c.index for c in g1.cspace.cells] == list(range(len(g1.cspace.cells)))
    for i, j in m.items():
        a, b = g1.cspace.cells[i], full.cspace.cells[j]
        assert a.A.tobytes() == b.A.tobytes() and a.vertices.tobytes() == b.vertices.tobytes()
    built = set(m.values())
    assert ({(min(m[e.u], m[e.v]), max(m[e.u], m[e.v])) for e in g1.edges}
            == {(e.u, e.v) for e in full.edges if e.u in built and e.v in built})
    for e in g1.edges:
        f = full.edge(m[e.u], m[e.v]).region
        assert e.region.center.tobytes() == f.center.tobytes() and e.region.radius == f.radius
    c0, c1 = (plan_route(g, sc.start, sc.goal, sc.costs).cost for g in (g0, g1))
    best = plan_route(full, sc.start, sc.goal, sc.costs).cost
    assert best - 1e-9 <= c1 <= c0 + 1e-9


@pytest.mark.parametrize("name", ["paper", "random1"])
def test_task_graph_weights_are_the_definitions(name):
    """task_graph (arrays) against its definition, task by task: the touching districts of a
    slice at their centroids' distance, the same district in the slices k ± 1 at reach × Δ;
    and the district adjacency is the per-district ``dwithin`` query of the polygons."""
    from shapely.strtree import STRtree

    from corral.cspace.build import build_inputs
    from corral.planning.lazy import _district_adjacency, task_graph

    inputs = build_inputs(SCENES[name]())
    polys = inputs.district_polygons
    tree = STRtree(polys)
    adj = _district_adjacency(inputs)
    assert adj == [sorted(int(j) for j in tree.query(p, predicate="dwithin",
                                                     distance=inputs.tol.feas) if j != i)
                   for i, p in enumerate(polys)]
    q, nd = len(inputs.slices), len(inputs.districts)
    M = task_graph(inputs, adj).tocsr()
    assert M.shape == (q * nd, q * nd) and M.nnz == q * sum(len(a) + 2 for a in adj)
    for k in range(q):
        sl = inputs.slices[k]
        turn = max(inputs.reach * (sl.hi - sl.lo), inputs.tol.feas)
        for di in range(nd):
            want = {k * nd + dj: max(float(np.hypot(*(np.array(polys[di].centroid.coords[0])
                                                      - polys[dj].centroid.coords[0]))),
                                     inputs.tol.feas) for dj in adj[di]}
            want |= {((k + 1) % q) * nd + di: turn, ((k - 1) % q) * nd + di: turn}
            row = M.getrow(k * nd + di)
            assert dict(zip(row.indices.tolist(), row.data.tolist(), strict=True)) == want


def test_stats_split_the_time_into_its_parts():
    _, stats = lazy_graph(SCENES["paper"]())
    parts = (stats.inputs_seconds, stats.decompose_seconds, stats.edges_seconds)
    assert all(p > 0 for p in parts) and sum(parts) <= stats.seconds



def test_the_turn_counts_from_the_candidates_slice():
    """On the paper scene start and goal lie in slice 0 and the corridor joins them without a
    turn: a candidate one slice off waits behind the slice-0 ones that come as close, so the
    search builds no task off slice 0 (it used to try the rotations next to the channel)."""
    sc = SCENES["paper"]()
    graph, stats = lazy_graph(sc)
    assert stats.joined and {k for k, _ in stats.order} == {0}
    full = build_graph(build_cspace(sc, workers=1))
    plan = plan_route(graph, sc.start, sc.goal, sc.costs)
    m = cell_correspondence(graph.cspace, full.cspace)
    assert all(full.has_edge(m[a], m[b]) for a, b in zip(plan.route[:-1], plan.route[1:],
                                                         strict=True))


def test_plan_route_end_cells_are_each_states_cells(both):
    """plan_route tests the start and the goal in one containment pass: each one's cells are
    still exactly ``cells_of_state`` of that state (lazy and full graphs; the start's and the
    goal's differ on these scenes, so a swap or a shared row would show)."""
    sc, lazy, full = both
    for g in (lazy, full):
        p = plan_route(g, sc.start, sc.goal, sc.costs)
        starts = g.cspace.cells_of_state(sc.start.as_array())
        goals = g.cspace.cells_of_state(sc.goal.as_array())
        assert starts and goals and set(starts) != set(goals)
        assert list(p.start_cells) == starts and list(p.goal_cells) == goals


@pytest.mark.parametrize("group", [False, True])
def test_a_fresh_lazy_plan_does_not_import_numpy_ma(group):
    """A lazy plan in a fresh process (with or without a group) never calls ``np.unique``,
    whose first call imports ``numpy.ma`` (~16 ms, the largest part of a fresh process's
    first plan): the plan's own unique values, and the group's candidate grids
    (``robots.constraints._grid_rows``), come from sets."""
    import subprocess
    import sys

    d = small_dict()
    if not group:
        del d["group"]
    code = ("import json, sys\n"
            "from corral import scenario_from_dict\n"
            "from corral.pipeline import plan_scenario\n"
            f"p = plan_scenario(scenario_from_dict(json.loads({json.dumps(json.dumps(d))})), "
            "lazy=True)\n"
            "assert p.plan is not None and p.lazy is not None\n"
            "print('numpy.ma' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
