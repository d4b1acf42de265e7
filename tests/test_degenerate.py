"""Degenerate geometry: handled correctly, or rejected with a clear message (docs/robustness.md).

Every handled case is planned and checked with the sampling checks of ``test_cspace``: the
cells tile the model's free set (a model-free state lies in exactly one cell of its slice, an
occupied one in none), and states in cells are truly free (exact clearance of the true
rectangle), plus the exit regions lie on both cells.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from corral import scenario_from_dict
from corral.control import build_feedback, control_config
from corral.errors import ScenarioError
from corral.geometry.polygon import clean_ring, convex_pieces
from corral.geometry.rect import clearance
from corral.pipeline import plan_scenario
from corral.sim import simulate
from corral.verify import check_trajectory

from .test_cspace import check_cells_truly_free, check_exit_regions, check_tiling
from .test_invariance import assert_corresponding, scale, translate

BASE: dict[str, Any] = {
    "name": "degenerate",
    "workspace": {"boundary": [[0, 0], [12, 0], [12, 8], [0, 8]], "obstacles": [],
                  "districts": "auto", "clearance": 0.05},
    "abstraction": {"slice_deg": 45, "slice_offset_deg": -22.5, "width": [0.5, 2.0],
                    "height": [0.5, 2.0], "w_plus_h": [1.0, 3.5]},
    "start": {"x": 1.5, "y": 1.5, "theta_deg": 0, "width": 1.0, "height": 1.0},
    "goal": {"x": 10.5, "y": 6.5, "theta_deg": 0, "width": 1.0, "height": 1.0},
}
RECT = [[4, 1], [5, 1], [5, 4], [4, 4]]


def scene(obstacles=None, boundary=None, **tables) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    if obstacles is not None:
        d["workspace"]["obstacles"] = obstacles
    if boundary is not None:
        d["workspace"]["boundary"] = boundary
    for k, v in tables.items():
        d[k].update(v)
    return d


def planned_and_checked(d, *, exits: bool = True, n: int = 1500):
    p = plan_scenario(scenario_from_dict(d))
    check_tiling(p, n=n)
    check_cells_truly_free(p, per_cell=8)
    if exits:
        check_exit_regions(p)
    return p


def check_exit_centres(p) -> None:
    """Exit-region centres lie in both cells (and, lateral, on a facet of each)."""
    cs = p.cspace
    for e in p.graph.edges:
        c4 = e.region.center[[0, 1, 3, 4]]
        P, Q = cs.cells[e.u], cs.cells[e.v]
        assert P.contains(c4, tol=cs.tol)[0] and Q.contains(c4, tol=cs.tol)[0]
        if e.kind == "lateral":
            assert np.min(np.abs(P.A @ c4 - P.b)) <= cs.tol.feas
            assert np.min(np.abs(Q.A @ c4 - Q.b)) <= cs.tol.feas


def pieces_union(sc) -> Polygon:
    return shapely.union_all([Polygon(p) for p in sc.workspace.convex_obstacles])


# ---- contact: obstacles touching each other and the boundary --------------------------------


def test_obstacles_touching_each_other():
    obs = [RECT,
           [[5, 2], [6, 2], [6, 5], [5, 5]],      # shares part of an edge with RECT
           [[6, 5], [7, 5], [7, 6], [6, 6]],      # shares only a vertex with the second
           [[7.5, 1], [8.5, 1], [8.5, 2], [7.5, 2]],
           [[7.5, 1], [8.5, 1], [8.5, 2], [7.5, 2]],  # the same obstacle twice
           [[8, 1.5], [9, 1.5], [9, 3], [8, 3]]]  # overlaps the two copies
    p = planned_and_checked(scene(obs))
    assert p.plan is not None
    sc = p.scenario
    blocked = shapely.union_all(sc.workspace.obstacle_polygons)
    assert pieces_union(sc).symmetric_difference(blocked).area <= 1e-9
    # the seam between touching obstacles is blocked: a thin rectangle straddling it collides
    seam = np.array([[5.0, 3.0, 0.0, 0.5, 0.5], [6.0, 5.0, 0.0, 0.5, 0.5]])
    assert np.all(clearance(seam, sc.workspace.blocked) == 0)
    assert not np.any(p.cspace.locate(seam) >= 0)


def test_obstacles_touching_and_crossing_the_boundary():
    obs = [[[4, 0], [5, 0], [5, 3], [4, 3]],      # stands on the bottom edge
           [[11, 0], [12, 0], [12, 1], [11, 1]],  # fills the bottom-right corner
           [[7, 3], [8, 3], [8, 8], [7, 8]],      # hangs from the top edge
           [[-1, 5], [2, 5], [2, 6], [-1, 6]],    # sticks out through the left edge
           [[0, -2], [4, -2], [4, 0], [0, 0]]]    # outside, sharing an edge: no piece
    p = planned_and_checked(scene(obs))
    assert p.plan is not None
    sc = p.scenario
    hull = sc.workspace.boundary_polygon
    inside = shapely.union_all([o.intersection(hull) for o in sc.workspace.obstacle_polygons])
    assert pieces_union(sc).symmetric_difference(inside).area <= 1e-9
    assert all(Polygon(q).area > 0 for q in sc.workspace.convex_obstacles)


def test_obstacle_outside_the_boundary_is_ignored(caplog):
    with caplog.at_level("WARNING", logger="corral.scenario"):
        p = plan_scenario(scenario_from_dict(scene([[[20, 20], [21, 20], [21, 21]]])))
    assert p.scenario.workspace.convex_obstacles == ()
    assert "workspace.obstacles[0]) lies outside the boundary" in caplog.text
    ref = plan_scenario(scenario_from_dict(scene()))
    assert p.cspace.cells_per_slice == ref.cspace.cells_per_slice


def test_nonconvex_boundary_with_collinear_and_touching_parts():
    # an L-shaped room; an obstacle fills the inner corner, touching both inner walls
    L = [[0, 0], [12, 0], [12, 4], [6, 4], [6, 8], [3, 8], [0, 8], [0, 4], [0, 2]]
    obs = [[[5, 3], [6, 3], [6, 4], [5, 4]]]
    p = planned_and_checked(scene(obs, boundary=L, goal={"x": 10.5, "y": 2.0}))
    assert p.plan is not None
    assert len(p.scenario.workspace.boundary) == 6  # (3, 8), (0, 4), (0, 2) were collinear


# ---- vertex lists: collinear, duplicate, closing vertices; orientation -------------------------


def test_collinear_duplicate_and_closing_vertices_are_cleaned():
    messy_obs = [[4, 1], [4.5, 1], [5, 1], [5, 1], [5, 1 + 1e-12], [5, 4], [4, 4], [4, 2.5],
                 [4, 1]]
    messy_bnd = [[0, 0], [6, 0], [12, 0], [12, 8], [12, 8], [6, 8], [0, 8], [0, 0]]
    a = plan_scenario(scenario_from_dict(scene([messy_obs], boundary=messy_bnd)))
    b = plan_scenario(scenario_from_dict(scene([RECT])))
    for got, want in [(a.scenario.workspace.obstacles[0], b.scenario.workspace.obstacles[0]),
                      (a.scenario.workspace.boundary, b.scenario.workspace.boundary)]:
        assert len(got) == 4 and Polygon(got).equals(Polygon(want))
    assert a.cspace.cells_per_slice == b.cspace.cells_per_slice
    assert a.plan.route == b.plan.route
    check_tiling(a, n=1000)


def test_cleaning_moves_no_vertex_by_more_than_feas():
    # a convex vertex 1e-7 off a long edge's chord is a real corner (1e-7 > feas): kept
    tol = scenario_from_dict(scene()).tol
    ring = np.array([[0, 0], [500, 1e-7], [1000, 0], [1000, 10], [0, 10]])
    assert len(clean_ring(ring, tol=tol)) == 5
    ring[1, 1] = 0.5 * tol.feas
    assert len(clean_ring(ring, tol=tol)) == 4


@pytest.mark.parametrize("which", ["obstacle", "boundary", "both"])
def test_clockwise_polygons_are_reoriented(which):
    cw_obs = [RECT[::-1]] if which in ("obstacle", "both") else [RECT]
    bnd = BASE["workspace"]["boundary"]
    cw_bnd = bnd[::-1] if which in ("boundary", "both") else bnd
    a = plan_scenario(scenario_from_dict(scene(cw_obs, boundary=cw_bnd)))
    b = plan_scenario(scenario_from_dict(scene([RECT])))
    for P in (a.scenario.workspace.boundary, *a.scenario.workspace.obstacles):
        assert Polygon(P).exterior.is_ccw
    assert a.cspace.cells_per_slice == b.cspace.cells_per_slice
    assert a.plan.route == b.plan.route


# ---- rejected with a message -----------------------------------------------------------------


@pytest.mark.parametrize("where, poly, message", [
    ("obstacle", [[4, 4], [6, 4], [8, 4]], "zero area: its vertices lie on one line"),
    ("obstacle", [[4, 4], [4, 4], [6, 4], [6, 4]], "at least 3 distinct"),
    ("obstacle", [[4, 4], [6, 6], [6, 4], [4, 6]], "invalid polygon: Self-intersection"),
    ("obstacle", [[6, 0], [6 + 1e-10, 0], [6 + 1e-10, 8], [6, 8]], "at least 3 distinct"),
    ("obstacle", [[4, 4], [8, 4], [6, 4 + 1e-10]], "zero area"),
    ("boundary", [[0, 0], [12, 0], [12, 8], [6, 8], [6, 10], [6, 8], [0, 8]],
     "invalid polygon: Self-intersection"),
    ("boundary", [[0, 0], [12, 0], [24, 0]], "zero area"),
    ("obstacle", [[4, 4], [5, 4], [float("nan"), 5]], "coordinates must be finite"),
])
def test_degenerate_polygons_are_rejected(where, poly, message):
    d = scene([poly]) if where == "obstacle" else scene(boundary=poly)
    with pytest.raises(ScenarioError, match=message) as exc:
        scenario_from_dict(d)
    key = "workspace.obstacles[0]" if where == "obstacle" else "workspace.boundary"
    assert exc.value.key == key


# ---- an exact fit: a corridor as wide as the smallest rectangle plus clearance -----------------


def corridor(width: float) -> list[list[list[float]]]:
    lo = 2.5
    return [[[4, 0], [8, 0], [8, lo], [4, lo]], [[4, lo + width], [8, lo + width], [8, 8],
                                                 [4, 8]]]


def test_corridor_exactly_as_wide_as_the_smallest_rectangle_plus_clearance():
    d = scene(corridor(0.5 + 2 * 0.05))  # h_min = 0.5, clearance 0.05 on both sides
    p = planned_and_checked(d)
    sc = p.scenario
    # the true free set through the corridor has no interior: only θ = 0 with h = h_min fits,
    # and it fits with exactly the clearance
    fit = np.array([[6.0, 2.5 + 0.3, 0.0, 0.5, 0.5], [6.0, 2.5 + 0.3, 0.0, 1.5, 0.5]])
    assert np.allclose(clearance(fit, sc.workspace.blocked), 0.05, atol=1e-12)
    worse = np.array([[6.0, 2.8, 0.0, 0.5, 0.5 + 1e-6], [6.0, 2.8, 1e-6, 0.5, 0.5]])
    assert np.all(clearance(worse, sc.workspace.blocked) < 0.05)
    # so no cell crosses it: no path, certified as disconnected (start and goal are in cells)
    assert p.plan is None
    cert = p.error.certificate
    assert cert.extra["reason"] == "disconnected" and cert.start_cells and cert.goal_cells
    assert not cert.start_component & cert.goal_component
    assert "no sequence of cells joins the start to the goal" in str(p.error)


def test_wider_corridor_is_passed():
    # 0.8 m: wide enough for the slice's over-approximating box of a 0.5 x 0.5 rectangle
    p = planned_and_checked(scene(corridor(0.8)))
    assert p.plan is not None
    xs = [p.cspace.cells[c].center[0] for c in p.plan.route]
    assert min(xs) < 4 and max(xs) > 8


# ---- slivers and zero-area pieces ------------------------------------------------------------


def test_sliver_wall_still_blocks():
    wall = [[6, 0], [6 + 1e-6, 0], [6 + 1e-6, 8], [6, 8]]  # 1 µm thick, across the room
    p = planned_and_checked(scene([wall]))
    assert p.plan is None and p.error.certificate.extra["reason"] == "disconnected"
    assert len(p.scenario.workspace.convex_obstacles) == 1


def test_sliver_triangle_obstacle():
    sliver = [[4, 4], [8, 4], [6, 4 + 1e-7]]  # 0.1 µm high
    p = planned_and_checked(scene([sliver]))
    assert p.plan is not None
    on_it = np.array([[6.0, 4.0, 0.0, 0.5, 0.5]])
    assert p.cspace.locate(on_it)[0] < 0


def test_sliver_cell_from_a_shallow_dent():
    # the top edge dips by 1 µm: the convex split gives a sliver piece, and the decomposition
    # may give sliver free cells above it (Chebyshev radius ~1e-6 m); the test_cspace exit
    # check bounds its step across the exit facet by the cells' thickness, so it holds here too
    dent = [[4, 1], [6, 1], [6, 4], [5, 4 - 1e-6], [4, 4]]
    d = scene([dent], start={"x": 5.0, "y": 6.0})
    p = planned_and_checked(d, exits=True)
    check_exit_centres(p)
    assert len(p.scenario.workspace.convex_obstacles) == 2
    cs = p.cspace
    assert all(c.radius > cs.tol.min_radius for c in cs.cells)
    # runs from every cell above the dent (and from every sliver cell) reach the goal,
    # checked exactly
    fp = build_feedback(p.plan, control_config(p.scenario))
    near = [c for c in cs.cells if c.radius < 1e-4 or (
        c.bbox[0][0] < 6 and c.bbox[1][0] > 4 and c.bbox[0][1] < 4.6 and c.bbox[1][1] > 4)]
    ran = 0
    for c in sorted(near, key=lambda c: c.radius)[:8]:  # the thinnest first
        if fp.fields[c.index] is None:
            continue
        s0 = np.r_[c.center[:2], cs.slices[c.slice].mid, c.center[2:]]
        r = simulate(fp, s0, cell=c.index)
        rep = check_trajectory(p.scenario, r.t, r.states)
        assert r.reached_goal and rep.ok, rep.violations[:1]
        ran += 1
    assert ran > 0


def test_dent_below_tolerance_gives_the_hull():
    tol = scenario_from_dict(scene()).tol
    dent = Polygon([[4, 1], [6, 1], [6, 4], [5, 4 - 0.5 * tol.feas], [4, 4]])
    pieces = convex_pieces(dent, tol=tol)
    assert len(pieces) == 1
    assert Polygon(pieces[0]).buffer(1e-12).contains(dent)  # never smaller than the obstacle


def test_zero_area_pieces_are_dropped():
    # an obstacle whose only overlap with the boundary is an edge or a point gives no piece
    obs = [[[0, -2], [4, -2], [4, 0], [0, 0]], [[12, 8], [13, 8], [13, 9]]]
    sc = scenario_from_dict(scene(obs))
    assert sc.workspace.convex_obstacles == ()
    assert convex_pieces(Polygon([[0, 0], [1, 0], [1, 1e-12]])) == []


# ---- far from the origin and in millimetres ----------------------------------------------------

OBST = [RECT, [[8, 4], [9.5, 3.5], [9, 6.5]]]


@pytest.fixture(scope="module")
def metres():
    return plan_scenario(scenario_from_dict(scene(OBST)))


def test_scene_at_map_coordinates_offset(metres):
    d = translate(scene(OBST), 5e5, 5e5)
    p = planned_and_checked(d, n=800)
    assert_corresponding(metres, p, "translate", (5e5, 5e5), samples=600)
    assert p.cspace.tol.feas >= 64 * np.finfo(float).eps * 5e5


def test_scene_at_utm_like_coordinates(metres):
    # northing ~5e6 m: doubles resolve ~1e-9 m there, so feas is floored at 64 ulps
    off = (4.4e5, 5.0e6)
    p = planned_and_checked(translate(scene(OBST), *off), n=800)
    assert p.cspace.tol.feas >= 64 * np.finfo(float).eps * 5.0e6
    assert p.cspace.cells_per_slice == metres.cspace.cells_per_slice
    assert len(p.plan.route) == len(metres.plan.route)


def test_scene_in_millimetres(metres):
    p = planned_and_checked(scale(scene(OBST), 1e3), n=800)
    assert_corresponding(metres, p, "scale", 1e3, samples=600)
    assert math.isclose(p.cspace.tol.feas, 1e3 * metres.cspace.tol.feas, rel_tol=1e-12)
    assert math.isclose(p.cspace.tol.min_radius, 1e3 * metres.cspace.tol.min_radius,
                        rel_tol=1e-12)


# ---- exact fits of the whole problem -----------------------------------------------------------


def test_room_exactly_as_large_as_the_rectangle_plus_clearance():
    from corral.errors import GeometryError

    d = scene(boundary=[[0, 0], [1.1, 0], [1.1, 1.1], [0, 1.1]],
              abstraction={"width": [1.0, 2.0], "height": [1.0, 2.0], "w_plus_h": [2.0, 3.5]},
              start={"x": 0.55, "y": 0.55, "width": 1.0, "height": 1.0},
              goal={"x": 0.55, "y": 0.55, "width": 1.0, "height": 1.0})
    sc = scenario_from_dict(d)  # the start fits with exactly the clearance: accepted
    with pytest.raises(GeometryError, match="the C-space has no cells"):
        plan_scenario(sc)


@pytest.mark.parametrize("key", ["width", "height"])
def test_shape_interval_of_zero_width_is_rejected(key):
    d = scene(abstraction={key: [1.0, 1.0]})
    with pytest.raises(ScenarioError, match="min equals max") as exc:
        scenario_from_dict(d)
    assert exc.value.key == f"abstraction.{key}"


# ---- generated contacts: obstacles snapped to a coarse grid touch each other and the walls ------


@st.composite
def snapped_scenes(draw) -> dict[str, Any]:
    obs = []
    for _ in range(draw(st.integers(1, 5))):
        x0 = draw(st.integers(0, 11)) / 2 + 2.0   # x in [2, 7.5]: away from start and goal
        y0 = draw(st.integers(0, 14)) / 2          # from the bottom wall up to y = 7
        w = draw(st.integers(1, 4)) / 2
        h = draw(st.integers(1, 4)) / 2
        y1 = min(y0 + h, 8.0)                      # clipped to the top wall: touches it
        kind = draw(st.sampled_from(["rect", "tri", "rect-cw"]))
        if kind == "tri":
            obs.append([[x0, y0], [x0 + w, y0], [x0, y1]])
        else:
            r = [[x0, y0], [x0 + w, y0], [x0 + w, y1], [x0, y1]]
            obs.append(r[::-1] if kind == "rect-cw" else r)
    return scene(obs, abstraction={"slice_deg": draw(st.sampled_from([45, 90])),
                                   "slice_offset_deg": 0})


@settings(max_examples=8, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(snapped_scenes())
def test_generated_contacts_tile_the_free_set(d):
    try:
        sc = scenario_from_dict(d)
    except ScenarioError:
        assume(False)
    p = plan_scenario(sc)
    check_tiling(p, n=500)
    check_cells_truly_free(p, per_cell=4)
    check_exit_centres(p)
