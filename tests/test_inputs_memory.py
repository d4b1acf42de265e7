"""Data in memory, as robotics users hold it (issue 14, part 6): shapely polygons and NumPy arrays
for the workspace, ``[x, y, θ, w, h]`` states (θ in rad), an occupancy-grid object passed on to
the maps layer, ``Plan.waypoints()``, and the exact state validity test as a public function."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import MultiPolygon, Polygon, box

import corral
from corral import ScenarioError, State, scenario_from_dict
from corral.geometry.rect import clearance, rectangles, state_validity_checker

from .conftest import small_dict

HOLE_RING = [[7.0, 6.0], [7.0, 8.0], [9.0, 8.0], [9.0, 6.0]]


def arrays(d: dict) -> dict:
    """``d`` with every polygon a NumPy array and start/goal as [x, y, θ rad, w, h] arrays."""
    out = copy.deepcopy(d)
    ws = out["workspace"]
    ws["boundary"] = np.array(ws["boundary"], dtype=float)
    ws["obstacles"] = [np.array(o, dtype=float) for o in ws["obstacles"]]
    for which in ("start", "goal"):
        s = out[which]
        out[which] = np.array([s["x"], s["y"], math.radians(s.get("theta_deg", 0.0)),
                               s["width"], s["height"]])
    return out


def test_numpy_arrays_and_state_arrays_give_the_same_scenario():
    ref = scenario_from_dict(small_dict())
    sc = scenario_from_dict(arrays(small_dict()))
    assert sc.cspace_hash == ref.cspace_hash
    assert sc.start == ref.start and sc.goal == ref.goal
    # an (n, k, 2) array of obstacles, tuples and State objects for the states
    d = arrays(small_dict())
    d["workspace"]["obstacles"] = np.stack(d["workspace"]["obstacles"])
    d["start"] = tuple(float(v) for v in d["start"])
    d["goal"] = State(*d["goal"].tolist())
    assert scenario_from_dict(d).cspace_hash == ref.cspace_hash


def test_state_array_theta_is_in_radians():
    d = small_dict()
    d["start"]["theta_deg"] = 5.0
    ref = scenario_from_dict(d)
    d2 = small_dict()
    d2["start"] = [2.5, 2.5, math.radians(5.0), 3.3, 3.8]
    assert scenario_from_dict(d2).start == ref.start
    d2["start"] = [2.5, 2.5, 5.0, 3.3, 3.8]  # 5 rad, not 5 degrees
    assert scenario_from_dict(d2).start.theta == 5.0 != ref.start.theta


def test_numpy_scalars_are_numbers():
    d = small_dict()
    d["workspace"]["clearance"] = np.float64(0.05)
    d["group"]["robots"] = np.int64(4)
    d["abstraction"]["slice_deg"] = np.int32(20)
    d["start"]["x"] = np.float32(2.5)
    sc = scenario_from_dict(d)
    assert sc.group.robots == 4 and type(sc.group.robots) is int
    assert sc.workspace.clearance == 0.05 and sc.abstraction.slice_deg == 20.0


@pytest.mark.parametrize("bad,key", [
    ([1.0, 2.0, 0.0, 3.0], "start"),
    (np.zeros((2, 5)), "start"),
    ([2.5, 2.5, 0.0, -3.3, 3.8], "start[3]"),
    ([2.5, "y", 0.0, 3.3, 3.8], "start[1]"),
    ([2.5, 2.5, float("nan"), 3.3, 3.8], "start[2]"),
    ([1000.0, 2.5, 0.0, 3.3, 3.8], "start[0]"),
])
def test_bad_state_arrays_name_the_element(bad, key):
    d = small_dict()
    d["start"] = bad
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    assert ei.value.key == key, str(ei.value)


def test_shapely_boundary_with_holes_makes_them_obstacles():
    d = small_dict()
    d["workspace"]["boundary"] = Polygon(d["workspace"]["boundary"], holes=[HOLE_RING])
    sc = scenario_from_dict(d)
    ref_d = small_dict()
    ref_d["workspace"]["obstacles"].insert(0, HOLE_RING)
    ref = scenario_from_dict(ref_d)
    assert sc.cspace_hash == ref.cspace_hash
    assert sc.workspace.free.area == pytest.approx(16 * 9 - 0.3 * 4.9 - 6 - 4)


def test_multipolygon_boundary_is_refused_clearly():
    d = small_dict()
    d["workspace"]["boundary"] = MultiPolygon([box(0, 0, 16, 9), box(20, 0, 30, 9)])
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    assert ei.value.key == "workspace.boundary" and "one polygon" in ei.value.message
    d["workspace"]["boundary"] = shapely.LineString([(0, 0), (1, 1)])
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    assert "LineString" in ei.value.message


def test_shapely_obstacles_keep_their_holes():
    """A ring-shaped obstacle (a square with a square hole) as a shapely Polygon, next to a
    MultiPolygon: the hole stays free space and the parts are separate obstacles."""
    ring = Polygon(box(6.5, 0.5, 9.5, 3.5).exterior.coords, holes=[box(7, 1, 9, 3).exterior.coords])
    pieces = MultiPolygon([box(12, 7.5, 13, 8.5), box(14, 7.5, 15, 8.5)])
    d = small_dict()
    d["workspace"]["obstacles"] = [np.array(d["workspace"]["obstacles"][0]), ring, pieces]
    sc = scenario_from_dict(d)
    ws = sc.workspace
    assert len(ws.obstacles) == 4
    assert [len(h) for h in ws.obstacle_holes] == [0, 1, 0, 0]
    assert ws.obstacle_polygons[1].area == pytest.approx(9 - 4)
    assert ws.free.contains(shapely.Point(8, 2))  # inside the hole: free
    assert not ws.free.contains(shapely.Point(6.7, 2))  # in the ring: blocked
    # the whole obstacle set as one MultiPolygon
    d["workspace"]["obstacles"] = pieces
    assert len(scenario_from_dict(d).workspace.obstacles) == 2


def test_invalid_shapely_geometry_names_the_part():
    bow = Polygon([(6, 1), (8, 3), (8, 1), (6, 3)])  # self-intersecting
    d = small_dict()
    d["workspace"]["obstacles"] = [bow]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    assert ei.value.key == "workspace.obstacles[0]" and "Self-intersection" in ei.value.message
    d["workspace"]["obstacles"] = np.zeros((3, 2))  # one polygon, not a list of them
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    assert ei.value.key == "workspace.obstacles" and "(n, k, 2)" in ei.value.message


def test_districts_as_shapely_polygons():
    d = small_dict()
    d["workspace"]["districts"] = [box(0, 0, 8, 9), np.array([[8, 0], [16, 0], [16, 9], [8, 9]])]
    sc = scenario_from_dict(d)
    assert sc.workspace.districts is not None and len(sc.workspace.districts) == 2


def test_a_non_string_map_reaches_the_maps_layer_unchanged(monkeypatch):
    import corral.maps

    seen = {}
    msg = {"info": object(), "data": object()}

    def fake(table, base_dir, **kw):
        seen["map"] = table["map"]
        return np.array([[0.0, 0], [16, 0], [16, 9], [0, 9]]), [], []

    monkeypatch.setattr(corral.maps, "load_map_workspace", fake)
    d = small_dict()
    ws = d["workspace"]
    del ws["boundary"]
    ws["map"] = msg
    sc = scenario_from_dict(d)
    assert seen["map"] is msg and sc.raw["workspace"]["map"] is msg


# --------------------------------------------------------------------------------------------
# the validity test, and the plan's waypoints


def independent_valid(sc, s) -> bool | None:
    """Exact test written out with shapely predicates (None: within 1e-6 of a threshold)."""
    ws, ab = sc.workspace, sc.abstraction
    if not ab.shape_ok(s[3], s[4], tol=sc.tol):
        return False
    R = rectangles(np.asarray(s)[None, :])[0]
    B = ws.boundary_polygon
    if not B.contains(R):
        return False if not B.buffer(1e-6).contains(R) else None
    gaps = [B.exterior.distance(R)] + [o.distance(R) for o in ws.obstacle_polygons]
    if any(o.intersection(R).area > 1e-9 for o in ws.obstacle_polygons):
        return False
    g = min(gaps)
    if abs(g - ws.clearance) < 1e-6:
        return None
    return g >= ws.clearance


def test_state_validity_checker_is_the_exact_test():
    sc = scenario_from_dict(small_dict())
    ok = corral.state_validity_checker(sc)
    assert ok is not None and corral.state_validity_checker is state_validity_checker
    rng = np.random.default_rng(7)
    S = rng.uniform([-1, -1, -math.pi, 2.0, 2.0], [17, 10, math.pi, 4.0, 4.0], (600, 5))
    batch = ok(S)
    assert batch.shape == (600,) and batch.dtype == bool
    agree = 0
    for s, b in zip(S, batch, strict=True):
        want = independent_valid(sc, s)
        if want is None:
            continue
        assert b == want, s
        assert ok(*s) == b and ok(s) == b and ok(list(s)) == b
        agree += 1
    assert agree > 500 and 20 < batch.sum() < 580  # both answers occur
    assert ok(sc.start.as_array()) and ok(*sc.goal.as_array())


def test_state_validity_checker_refuses_what_plain_clearance_misses():
    """Far outside the boundary the blocked region's frame ends, so the distance is positive;
    with clearance 0 an overlap has distance 0 like a touch. Both must be invalid."""
    sc = scenario_from_dict(small_dict())
    ok = state_validity_checker(sc)
    far = np.array([1000.0, 2.5, 0.0, 3.3, 3.8])
    assert clearance(far[None, :], sc.workspace.blocked)[0] > sc.workspace.clearance
    assert not ok(far)
    d = small_dict()
    d["workspace"]["clearance"] = 0.0
    sc0 = scenario_from_dict(d)
    ok0 = state_validity_checker(sc0)
    overlap = np.array([5.6, 2.5, 0.0, 3.3, 3.8])
    touch = np.array([5.5 - 1.65, 2.5, 0.0, 3.3, 3.8])
    assert clearance(overlap[None, :], sc0.workspace.blocked)[0] == 0.0
    assert not ok0(overlap) and ok0(touch)
    assert not ok0([8.0, 4.5, 0.0, 6.5, 2.5])  # width beyond the shape rows
    # the loader applies the same test to the start
    d["start"].update(x=5.6)
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    assert ei.value.key == "start.x"


def test_waypoints_follow_the_route_and_stay_valid(small_planned):
    from corral.pipeline import plan_summary

    plan, sc = small_planned.plan, small_planned.scenario
    W = plan.waypoints()
    assert W.shape == (len(plan.route) + 1, 5) and W.dtype == np.float64
    np.testing.assert_array_equal(W[0], sc.start.as_array())
    np.testing.assert_array_equal(W[-1], sc.goal.as_array())
    path = plan_summary(small_planned)["path"]
    for i, step in enumerate(path[:-1]):
        c = np.array(step["exit_center"])
        np.testing.assert_allclose(W[i + 1][[0, 1, 3, 4]], c[[0, 1, 3, 4]], rtol=0, atol=1e-12)
        assert math.isclose(math.remainder(W[i + 1][2] - c[2], 2 * math.pi), 0, abs_tol=1e-12)
    assert np.all(np.abs(np.diff(W[:, 2])) < math.pi)
    # consecutive waypoints share a route cell: every point between them is a valid state
    ok = state_validity_checker(sc)
    t = np.linspace(0.0, 1.0, 41)[:, None]
    for a, b in zip(W[:-1], W[1:], strict=True):
        assert ok(a + t * (b - a)).all()


def test_the_data_in_memory_example_of_docs_scenario_md_runs():
    import re

    from .conftest import ROOT

    text = (ROOT / "docs" / "scenario.md").read_text()
    section = text.split("## Data in memory", 1)[1]
    code = re.findall(r"```python\n(.*?)```", section, flags=re.S)[0]
    scope: dict = {}
    exec(compile(code, "docs/scenario.md", "exec"), scope)  # the documented example, as written
    assert scope["W"].shape[1] == 5 and scope["ok"](scope["W"]).all()
    assert len(scope["scen"].workspace.obstacles) == 3  # two given, one from the boundary's hole
