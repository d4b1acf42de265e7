"""Hybrid simulation: planned cell sequence, exits through the exit region within the proved
time bound, θ wrapping, and exact-geometry safety on random scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from corral import scenario_from_dict
from corral.control import build_feedback, control_config
from corral.pipeline import plan_scenario
from corral.sim import simulate
from corral.verify import check_trajectory
from tests.conftest import small_dict
from tests.test_control import planned_or_none, scenes


@pytest.fixture(scope="module")
def small(small_feedback):
    return small_feedback


@pytest.mark.parametrize("blend", [False, True])
def test_run_visits_exactly_the_planned_cells(small, blend):
    scen, planned, fp = small
    r = simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell, blend=blend)
    assert r.reached_goal and r.stop_reason == "goal"
    assert r.cells_visited == planned.plan.route
    assert r.final_distance <= fp.config.goal_tolerance
    assert r.duration <= fp.route_time_bound(planned.plan.start_cell)
    assert np.all(np.diff(r.t) >= 0) and np.max(np.diff(r.t)) <= fp.config.sample_dt * (1 + 1e-9)
    rep = check_trajectory(scen, r.t, r.states)
    assert rep.ok, rep.violations[:3]
    assert rep.min_clearance >= scen.workspace.clearance
    if blend:
        assert r.max_velocity_jump == 0.0
        assert r.max_unblended_jump > 0
    else:
        assert r.max_velocity_jump == pytest.approx(r.max_unblended_jump)
        assert r.max_velocity_jump > 0


def test_blending_makes_velocity_continuous_in_time(small):
    """Sampled finely, the blended velocity changes by O(dt) between samples (continuous);
    the unblended one keeps its jumps whatever the sampling."""
    scen, planned, _ = small
    jumps = {}
    for blend in (False, True):
        cfg = control_config(scen, sample_dt=0.002, max_step=0.002, blend=blend)
        fp = build_feedback(planned.plan, cfg)
        r = simulate(fp, scen.start.as_array())
        U = r.velocities.copy()
        U[:, 2] *= cfg.theta_scale
        dU = np.linalg.norm(np.diff(U, axis=0), axis=1)  # transition rows included
        jumps[blend] = float(dU.max())
        assert r.cells_visited == planned.plan.route
    assert jumps[True] < 0.1 * jumps[False], jumps


def _exit_check(planned, fp, c, s0, rng_state=None):
    cs, g, plan = planned.cspace, planned.graph, planned.plan
    succ = int(plan.successor[c])
    bound = fp.exit_time_bound(c)
    r = simulate(fp, s0, cell=c, blend=False, max_transitions=1, max_time=bound)
    assert r.stop_reason == "max_transitions", (c, s0, r.stop_reason, bound)
    tr = r.transitions[0]
    assert tr.to_cell == succ and tr.t <= bound
    x = np.array(tr.state)
    e = g.edge(c, succ)
    sl = cs.slices[cs.cells[c].slice]
    if e.kind == "lateral":
        th = sl.lo + np.mod(x[2] - sl.lo, 2 * math.pi)
        assert e.region.contains(np.array([x[0], x[1], th, x[3], x[4]]), tol=cs.tol)
    else:
        assert np.all(e.region.A @ x[[0, 1, 3, 4]] <= e.region.b + cs.tol.feas)
    # it enters the successor: inside it, and the successor's field keeps it there
    assert succ in cs.cells_of_state(x)
    assert r.cells_visited == (c, succ)


def _random_states_in(planned, c, rng, n):
    cs = planned.cspace
    cell = cs.cells[c]
    sl = cs.slices[cell.slice]
    W = rng.dirichlet(np.full(len(cell.vertices), 0.5), size=n)
    Z4 = W @ cell.vertices
    th = rng.uniform(sl.lo, sl.hi, n)
    return np.column_stack([Z4[:, 0], Z4[:, 1], th, Z4[:, 2], Z4[:, 3]])


def test_every_cell_exits_through_its_region_in_time(small):
    _, planned, fp = small
    rng = np.random.default_rng(11)
    n_checked = 0
    for c, f in enumerate(fp.fields):
        if f is None or f.kind == "goal":
            continue
        for s0 in _random_states_in(planned, c, rng, 2):
            _exit_check(planned, fp, c, s0)
            n_checked += 1
    assert n_checked >= 2 * 100


@pytest.mark.slow
def test_every_cell_exits_many_starts(small):
    _, planned, fp = small
    rng = np.random.default_rng(12)
    for c, f in enumerate(fp.fields):
        if f is not None and f.kind == "exit":
            for s0 in _random_states_in(planned, c, rng, 12):
                _exit_check(planned, fp, c, s0)


def test_goal_cell_converges_within_bound(small):
    _, planned, fp = small
    rng = np.random.default_rng(13)
    for g in planned.plan.goal_cells:
        for s0 in _random_states_in(planned, g, rng, 5):
            r = simulate(fp, s0, cell=g, blend=False)
            assert r.reached_goal and r.duration <= fp.exit_time_bound(g)
            assert r.cells_visited == (g,)


def test_theta_wraps_across_the_slice_seam():
    """Start at θ = -25° (slice 17 of [-10° + 20° k], i.e. [330°, 350°]), goal at 0° (slice 0):
    the route crosses the wrap edge 17 -> 0; the reported θ stays continuous."""
    d = small_dict()
    d["start"].update(theta_deg=-25, x=3.0, y=3.0, width=2.5, height=2.5)
    scen = scenario_from_dict(d)
    planned = plan_scenario(scen)
    fp = build_feedback(planned.plan, control_config(scen))
    q = len(planned.cspace.slices)
    r = simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell)
    assert r.reached_goal and r.cells_visited == planned.plan.route
    slices = [planned.cspace.cells[c].slice for c in r.cells_visited]
    assert any({a, b} == {0, q - 1} for a, b in zip(slices[:-1], slices[1:], strict=False)), \
        slices
    assert np.max(np.abs(np.diff(r.states[:, 2]))) < 0.1
    assert abs(math.remainder(r.states[-1, 2] - scen.goal.theta, 2 * math.pi)) < 0.01
    assert check_trajectory(scen, r.t, r.states).ok


def test_random_starts_reach_the_goal_safely(small):
    scen, planned, fp = small
    rng = np.random.default_rng(14)
    done = 0
    while done < 6:
        s0 = rng.uniform([0, 0, -math.pi, 2.1, 2.1], [16, 9, math.pi, 5.9, 5.9])
        if fp.cell_of(s0) < 0:
            continue
        r = simulate(fp, s0)
        assert r.reached_goal
        c0 = fp.cell_of(s0)
        route = [c0]
        while planned.plan.successor[route[-1]] >= 0:
            route.append(int(planned.plan.successor[route[-1]]))
        assert r.cells_visited == tuple(route)
        assert check_trajectory(scen, r.t, r.states).ok
        done += 1


def _run_random_scene(d):
    p = planned_or_none(d)
    if p is None:
        return False
    scen = p.scenario
    fp = build_feedback(p.plan, control_config(scen))
    r = simulate(fp, scen.start.as_array(), cell=p.plan.start_cell)
    assert r.reached_goal and r.cells_visited == p.plan.route
    rep = check_trajectory(scen, r.t, r.states)
    assert rep.ok, [str(v) for v in rep.violations[:3]]
    assert rep.certified_min_clearance > 0
    return True


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_random_scenes_start_to_goal_without_violations(d):
    _run_random_scene(d)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_random_scenes_start_to_goal_many(d):
    _run_random_scene(d)


def test_a_run_stopped_between_samples_records_its_final_state(small_feedback, tmp_path):
    """--max-time off the sampling grid: the last sample is the state at max_time (it was the
    last grid sample before it), so the summary's final_distance is re-derivable."""

    from corral.cli import main
    from corral.verify import verify_run

    from .conftest import small_dict
    from .test_scenario_cli import write

    scen, planned, fp = small_feedback
    run = simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell, max_time=3.333)
    assert run.stop_reason == "max_time" and run.t[-1] == pytest.approx(3.333, abs=1e-12)
    assert np.all(np.diff(run.t) <= fp.config.sample_dt + 1e-12)
    out = tmp_path / "o"
    rc = main(["run", str(write(tmp_path, small_dict())), "--out", str(out), "--no-robots",
               "--max-time", "3.333", "--workers", "1"])
    assert rc == 1  # ended before the goal
    assert verify_run(scen, out).ok


#: Two scenes Hypothesis found (2026-12-16) with scenes() above: one triangle whose vertices sit
#: ~1e-8 m off a 30°-aligned equilateral triangle. Before the graph's opposite-rows margin
#: (tolerance.opposite_rows) went from 1e-7 to 1e-8, two cells 3e-8 m apart along
#: near-coincident C-obstacle facets were joined by an edge whose hyperplane was a facet of
#: one cell only: building the fields refused it (GeometryError: "exit hyperplane ... is not
#: a facet of the cell"), or the simulation left a cell into a neighbour that was not its
#: successor (ControlError). Both failed the same way at 359361c, before issue 15.
_NEAR_DEGENERATE = [
    [[7.0, 2.00000001], [5.499999991339746, 2.866025398784439],
     [5.500000008660254, 1.1339745912155617]],
    [[5.0, 3.00000001], [3.499999991339746, 3.866025398784439],
     [3.500000008660254, 2.1339745912155617]],
    # ~1e-5 m off (Hypothesis, 2026-12-16, a later session): a cell of the route a sliver
    # ~3e-5 m thick between near-parallel facets, so its blending window was a few µs; an
    # RK4 step of max_step across the window carried the entry velocity straight through the
    # sliver and over its exit hyperplane outside the exit region ("exit ... is outside the
    # exit region (controller bug)"). The simulator now takes at least sim.hybrid.BLEND_STEPS
    # steps per window.
    [[6.99999999995, 2.0000099999999996], [5.499991339770962, 2.8660204037411376],
     [5.500008660279037, 1.1339695962588632]],
]


@pytest.mark.parametrize("tri", _NEAR_DEGENERATE)
def test_near_degenerate_triangle_plans_and_runs(tri):
    from .conftest import near_degenerate_dict

    assert _run_random_scene(near_degenerate_dict(tri))
