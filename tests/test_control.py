"""The abstraction's feedback fields (METHOD.md 6), checked against the C-space and graph data
directly (facets, exit regions), not against the controller's own bookkeeping."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from corral import ScenarioError, scenario_from_dict
from corral.control import ControlConfig, build_feedback, control_config
from corral.errors import ControlError, NoPathError
from corral.pipeline import plan_scenario
from corral.tolerance import vertex_on_facet
from tests.conftest import control_dict, near_degenerate_dict


@pytest.fixture(scope="module")
def small(small_feedback):
    return small_feedback


def _dirichlet_points(V: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    W = rng.dirichlet(np.full(len(V), 0.5), size=n)
    return W @ V


def _facets(planned, c: int, rng: np.random.Generator, n: int):
    """Yield (label, states (n, 5), outward rate (n,) as a function of velocities) for every
    facet of the 5-D cell P x [lo, hi] of cell c, from the C-space data alone."""
    cs = planned.cspace
    cell = cs.cells[c]
    sl = cs.slices[cell.slice]
    V = cell.vertices
    # a vertex lies on a facet as the decomposition keeps facets (tolerance.vertex_on_facet:
    # within max(feas, REL_FEAS max(1, |b|))); a vertex of a near-degenerate corner (a triangle
    # ~5e-10 m off an aligned one) can sit 2.5e-9 m off a facet it defines, beyond feas alone
    tight = np.abs(V @ cell.A.T - cell.b) <= vertex_on_facet(cell.b, cs.tol)
    for j in range(len(cell.b)):
        F = V[tight[:, j]]
        assert len(F) >= 4, f"cell {c} row {j}: a facet of a 4-D polytope has >= 4 vertices"
        Z4 = _dirichlet_points(F, n, rng)
        th = rng.uniform(sl.lo, sl.hi, n)
        S = np.column_stack([Z4[:, 0], Z4[:, 1], th, Z4[:, 2], Z4[:, 3]])
        a = cell.A[j]
        yield ("row", j), S, (lambda U, a=a: U[:, [0, 1, 3, 4]] @ a)
    Z4 = _dirichlet_points(V, n, rng)
    for side, th, sgn in (("lo", sl.lo, -1.0), ("hi", sl.hi, 1.0)):
        S = np.column_stack([Z4[:, 0], Z4[:, 1], np.full(n, th), Z4[:, 2], Z4[:, 3]])
        yield ("theta", side), S, (lambda U, sgn=sgn: sgn * U[:, 2])


def _exit_label(planned, c: int):
    """The exit facet of cell c from the plan and the graph: ("row", j) or ("theta", side)."""
    cs, g, plan = planned.cspace, planned.graph, planned.plan
    s = int(plan.successor[c])
    e = g.edge(c, s)
    cell = cs.cells[c]
    if e.kind == "lateral":
        n = e.region.normal if c == e.u else -e.region.normal
        off = e.region.offset if c == e.u else -e.region.offset
        j = int(np.argmin(np.linalg.norm(cell.A - n, axis=1) + np.abs(cell.b - off)))
        assert np.allclose(cell.A[j], n, atol=cs.tol.match * 10)
        return ("row", j), e
    q = len(cs.slices)
    up = cs.cells[s].slice == (cell.slice + 1) % q
    return ("theta", "hi" if up else "lo"), e


def check_cell_field(planned, fp, c: int, rng, n: int = 12) -> None:
    cs, plan = planned.cspace, planned.plan
    goal = plan.successor[c] < 0
    label_exit, edge = (None, None) if goal else _exit_label(planned, c)
    for label, S, rate in _facets(planned, c, rng, n):
        U = fp.cell_velocity(c, S)
        r = rate(U)
        if goal:
            assert np.all(r <= 0), f"goal cell {c} facet {label}: outward field {r.max()}"
            continue
        if label != label_exit:
            assert np.all(r < 0), (f"cell {c} facet {label}: field not strictly inward "
                                   f"(max rate {r.max():.3g})")
            continue
        # on the exit facet the field may point out only inside the exit region
        out = r > 0
        for s in S[out]:
            if edge.kind == "lateral":
                assert edge.region.contains(s, tol=cs.tol), f"cell {c}: leaves outside E at {s}"
            else:
                z4 = s[[0, 1, 3, 4]]
                assert np.all(edge.region.A @ z4 <= edge.region.b + cs.tol.feas), (
                    f"cell {c}: rotates out outside P ∩ P' at {s}")
    # the exit region's centre is a way out: the field points out of the cell there
    if not goal:
        f = fp.fields[c]
        e = fp.from_z(f.e[None, :])
        U = fp.cell_velocity(c, e)
        lab = label_exit
        if lab[0] == "row":
            assert float(U[0, [0, 1, 3, 4]] @ cs.cells[c].A[lab[1]]) > 0
        else:
            assert (U[0, 2] > 0) == (lab[1] == "hi") and U[0, 2] != 0


def check_no_equilibrium(planned, fp, c: int, rng, n: int = 64) -> None:
    """|V| is bounded below on the cell (outside the goal): |u| > 0 at interior samples,
    with the lower bound max(|t|, εσ(|t|/ρ)) of the unlimited field."""
    cs = planned.cspace
    cell = cs.cells[c]
    sl = cs.slices[cell.slice]
    Z4 = _dirichlet_points(cell.vertices, n, rng)
    S = np.column_stack([Z4[:, 0], Z4[:, 1], rng.uniform(sl.lo, sl.hi, n), Z4[:, 2], Z4[:, 3]])
    U = fp.cell_velocity(c, S)
    U[:, 2] *= fp.theta_scale
    speed = np.linalg.norm(U, axis=1)
    f = fp.fields[c]
    if f.kind == "goal":
        g = f.e
        Z = fp.to_z(c, S)
        assert np.all((speed > 0) | np.all(Z == g, axis=1))
        return
    s = np.linspace(0, 0.5, 2001)
    lower = np.min(np.maximum(s * f.rho, f.eps * np.cos(np.pi * s)))
    k = fp.config.gain
    lower_u = min(fp.config.speed, k * lower) if fp.config.limit == "norm" else min(
        fp.config.speed, k * lower / math.sqrt(5))
    assert np.all(speed >= lower_u * (1 - 1e-9)), (c, speed.min(), lower_u)


# --------------------------------------------------------------------------------------------


def test_config_defaults_and_overrides():
    scen = scenario_from_dict(control_dict(speed=0.3, limit="axis", blend=False))
    cfg = control_config(scen)
    assert (cfg.speed, cfg.limit, cfg.blend) == (0.3, "axis", False)
    assert cfg.theta_scale == scen.costs.theta_scale
    assert control_config(scen, blend=True, speed=None).blend is True
    assert ControlConfig().speed_bound == ControlConfig().speed


@pytest.mark.parametrize("bad,key", [({"speed": -1}, "control.speed"),
                                     ({"limit": "box"}, "control.limit"),
                                     ({"blend": 1}, "control.blend"),
                                     ({"rho_fraction": 1.0}, "control.rho_fraction"),
                                     ({"sped": 1.0}, "control.sped")])
def test_config_errors_name_the_key(bad, key):
    with pytest.raises(ScenarioError) as ei:  # refused at load (every command), not only here
        control_config(scenario_from_dict(control_dict(**bad)))
    assert ei.value.key == key


def test_fields_cover_the_goal_component(small):
    _, planned, fp = small
    plan = planned.plan
    for c, f in enumerate(fp.fields):
        assert (f is not None) == bool(np.isfinite(plan.cost_to_go[c]))
        if f is None:
            continue
        assert f.successor == plan.successor[c]
        if f.kind == "exit":
            assert 0 < f.rho < f.r_exit and f.eps > 0


def test_every_cell_nonexit_facets_strictly_inward(small):
    _, planned, fp = small
    rng = np.random.default_rng(1)
    for c, f in enumerate(fp.fields):
        if f is not None:
            check_cell_field(planned, fp, c, rng)


def test_no_equilibrium_outside_the_goal(small):
    _, planned, fp = small
    rng = np.random.default_rng(2)
    for c, f in enumerate(fp.fields):
        if f is not None:
            check_no_equilibrium(planned, fp, c, rng)


def test_point_location_least_cost_then_index(small):
    _, planned, fp = small
    cs, plan = planned.cspace, planned.plan
    rng = np.random.default_rng(3)
    # exit-region centres lie in two cells; random states mostly in one
    pts = [e.region.center for e in planned.graph.edges]
    lo = np.array([0, 0, -np.pi, 2.1, 2.1])
    hi = np.array([16, 9, np.pi, 5.9, 5.9])
    pts += list(rng.uniform(lo, hi, (300, 5)))
    S = np.array(pts)
    got = fp.locate(S)
    for s, g in zip(S, got, strict=True):
        cand = [c for c in cs.cells_of_state(s) if np.isfinite(plan.cost_to_go[c])]
        want = min(cand, key=lambda c: (plan.cost_to_go[c], c)) if cand else -1
        assert g == want
    assert fp.cell_of(planned.scenario.start.as_array()) == plan.start_cell


def test_velocity_batch_matches_single_and_outside_is_nan(small):
    _, planned, fp = small
    rng = np.random.default_rng(4)
    S = rng.uniform([0, 0, -4, 2.1, 2.1], [16, 9, 4, 5.9, 5.9], (400, 5))
    U = fp.velocity_batch(S)
    cells = fp.locate(S)
    assert np.array_equal(np.isnan(U).any(axis=1), cells < 0)
    for i in np.flatnonzero(cells >= 0)[:40]:
        np.testing.assert_allclose(fp.velocity(S[i]), U[i], rtol=1e-12, atol=1e-15)
    i = int(np.flatnonzero(cells < 0)[0])
    with pytest.raises(ControlError):
        fp.velocity(S[i])
    # the speed limit holds (norm: in the scaled metric)
    V = U[cells >= 0].copy()
    V[:, 2] *= fp.theta_scale
    assert np.all(np.linalg.norm(V, axis=1) <= fp.config.speed * (1 + 1e-12))


def test_axis_limit_bounds_every_component():
    scen = scenario_from_dict(control_dict(limit="axis", speed=0.2))
    planned = plan_scenario(scen)
    fp = build_feedback(planned.plan, control_config(scen))
    rng = np.random.default_rng(5)
    S = rng.uniform([0, 0, -4, 2.1, 2.1], [16, 9, 4, 5.9, 5.9], (500, 5))
    U = fp.velocity_batch(S)
    U = U[~np.isnan(U).any(axis=1)]
    U[:, 2] *= fp.theta_scale
    assert len(U) > 0 and np.all(np.abs(U) <= 0.2 * (1 + 1e-12))
    assert np.any(np.isclose(np.abs(U).max(axis=1), 0.2))


def test_batch_query_is_fast(small):
    _, _, fp = small
    rng = np.random.default_rng(6)
    S = rng.uniform([0, 0, -4, 2.1, 2.1], [16, 9, 4, 5.9, 5.9], (20000, 5))
    fp.velocity_batch(S[:10])
    t0 = time.perf_counter()
    fp.velocity_batch(S)
    dt = time.perf_counter() - t0
    assert dt < 5.0, f"{dt:.2f} s for 20000 queries"  # ~0.1 s measured; generous for CI


# --------------------------------------------------------------------------------------------
# random scenes: rectangles and triangles in a box


@st.composite
def scenes(draw):
    W = draw(st.floats(11, 16))
    H = draw(st.floats(7, 10))
    obstacles = []
    for _ in range(draw(st.integers(0, 3))):
        x = draw(st.floats(3.5, W - 3.5))
        y = draw(st.floats(0.5, H - 0.5))
        if draw(st.booleans()):
            a, b = draw(st.floats(0.2, 1.2)), draw(st.floats(0.2, 1.5))
            obstacles.append([[x, y], [x + a, y], [x + a, y + b], [x, y + b]])
        else:
            r = draw(st.floats(0.3, 1.0))
            phi = draw(st.floats(0, 2 * math.pi))
            obstacles.append([[x + r * math.cos(phi + k * 2 * math.pi / 3),
                               y + r * math.sin(phi + k * 2 * math.pi / 3)] for k in range(3)])
    th0 = draw(st.sampled_from([0, 10, -20, 170]))
    return {
        "name": "random",
        "workspace": {"boundary": [[0, 0], [W, 0], [W, H], [0, H]], "obstacles": obstacles,
                      "clearance": 0.05},
        "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [1.5, 3.0],
                        "height": [1.5, 3.0], "w_plus_h": [3.0, 5.5]},
        "start": {"x": 1.8, "y": 1.8, "theta_deg": th0, "width": 2.0, "height": 2.0},
        "goal": {"x": W - 1.8, "y": H - 1.8, "theta_deg": 0, "width": 2.0, "height": 2.0},
    }


def planned_or_none(d):
    """Plan a random scene; None when the scene is invalid (start/goal blocked) or unsolvable."""
    try:
        scen = scenario_from_dict(d)
    except ScenarioError:
        return None
    p = plan_scenario(scen)
    if p.plan is None:
        assert isinstance(p.error, NoPathError)
        return None
    return p


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_random_scenes_fields_inward_and_no_equilibria(d):
    p = planned_or_none(d)
    if p is None:
        return
    fp = build_feedback(p.plan, control_config(p.scenario))
    rng = np.random.default_rng(7)
    for c, f in enumerate(fp.fields):
        if f is not None:
            check_cell_field(p, fp, c, rng, n=6)
            check_no_equilibrium(p, fp, c, rng, n=16)


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_random_scenes_fields_many(d):
    test_random_scenes_fields_inward_and_no_equilibria.hypothesis.inner_test(d)


#: Two scenes Hypothesis found (2026-12-16, 300 examples of the test above): a triangle
#: ~5e-10 and ~1e-9 m off an aligned equilateral one. In the first, an exit centre lay within
#: feas of a near-parallel facet of its cell that the normal's ray does not approach, so
#: ``build_feedback`` refused the plan ("exit centre lies on another facet"); the graph's
#: room test (``planning.graph.EXIT_ROOM``) now counts the centre's slack in every row. In
#: both, a vertex of a near-degenerate corner sits 2.5e-9 m off a facet it defines, which the
#: facet sampling above counts as on it by the decomposition's own rule (REL_FEAS).
_HYPOTHESIS_SCENES = [
    near_degenerate_dict([[4.5, 3.0000000005], [3.7499999995669873, 3.433012701642219],
                          [3.7500000004330127, 2.566987297857781]], boundary_x=12.0, goal_x=10.2),
    near_degenerate_dict([[5.0, 1.000000001], [3.4999999991339745, 1.8660254032844388],
                          [3.500000000866025, 0.13397459571556158]]),
]


@pytest.mark.parametrize("d", _HYPOTHESIS_SCENES)
def test_near_degenerate_scenes_fields_inward_and_runs_safe(d):
    from .test_sim import _run_random_scene

    test_random_scenes_fields_inward_and_no_equilibria.hypothesis.inner_test(d)
    assert _run_random_scene(d)
