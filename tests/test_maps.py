"""Occupancy grids and polygon files as workspace sources (corral.maps)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from PIL import Image
from shapely.geometry import Point, Polygon, box

from corral.errors import MapError, ScenarioError
from corral.maps import (
    OccupancyGrid,
    cell_rectangles,
    grid_rectangles,
    load_map_workspace,
    load_obstacles_file,
    read_grid,
    rectangle_polygons,
)
from corral.scenario import load_scenario, scenario_from_dict
from corral.tolerance import DEFAULT_TOL

REPO = Path(__file__).resolve().parents[1]
ROOM_MAP = Path(__file__).resolve().parents[2] / "shared" / "data" / "room-32-32-4.map"
needs_room = pytest.mark.skipif(not ROOM_MAP.exists(), reason="shared data room-32-32-4.map absent")

# A small asymmetric golden map, top row first (as in the files): 4 rows x 5 columns.
# Blocked: the top-left cell, and two cells in the second row from the bottom, columns 2-3.
GOLDEN = ["@....",
          ".....",
          "..@@.",
          "....."]


def golden_boxes(res: float, ox: float, oy: float) -> shapely.Geometry:
    """Where GOLDEN's blocked cells must land (y up, row 0 = top)."""
    return shapely.union_all([
        box(ox + 0 * res, oy + 3 * res, ox + 1 * res, oy + 4 * res),
        box(ox + 2 * res, oy + 1 * res, ox + 4 * res, oy + 2 * res),
    ])


def write_movingai(path: Path, rows: list[str]) -> Path:
    path.write_text(f"type octile\nheight {len(rows)}\nwidth {len(rows[0])}\nmap\n"
                    + "\n".join(rows) + "\n")
    return path


def write_ros(folder: Path, pixels: np.ndarray, *, name: str = "m", suffix: str = ".pgm",
              resolution: float = 0.5, origin=(0.0, 0.0, 0.0), negate: int = 0,
              occupied: float = 0.65, free: float = 0.196, mode: str | None = None) -> Path:
    Image.fromarray(np.asarray(pixels, np.uint8)).save(folder / f"{name}{suffix}")
    lines = [f"image: {name}{suffix}", f"resolution: {resolution}",
             f"origin: [{origin[0]}, {origin[1]}, {origin[2]}]", f"negate: {negate}",
             f"occupied_thresh: {occupied}", f"free_thresh: {free}"]
    if mode is not None:
        lines.append(f"mode: {mode}")
    y = folder / f"{name}.yaml"
    y.write_text("\n".join(lines) + "\n")
    return y


def golden_pixels(blocked_value: int = 0, free_value: int = 255) -> np.ndarray:
    P = np.full((4, 5), free_value, np.uint8)
    for r, row in enumerate(GOLDEN):
        for c, ch in enumerate(row):
            if ch == "@":
                P[r, c] = blocked_value
    return P


def union_of(polys) -> shapely.Geometry:
    return shapely.union_all([Polygon(p) for p in polys])


def assert_same_region(got: shapely.Geometry, want: shapely.Geometry) -> None:
    assert got.symmetric_difference(want).area == pytest.approx(0.0, abs=1e-9)
    assert got.area == pytest.approx(want.area, rel=1e-12)


def cell_union(grid: OccupancyGrid) -> shapely.Geometry:
    return union_of(rectangle_polygons(grid, cell_rectangles(grid.blocked)))


# ------------------------------------------------------------------------------ rectangles


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("overlap", [False, True])
def test_rectangles_cover_exactly_the_blocked_cells(seed, overlap):
    rng = np.random.default_rng(seed)
    B = rng.random((23, 31)) < 0.45
    R = grid_rectangles(B, overlap=overlap)
    count = np.zeros(B.shape, int)
    for c0, r0, c1, r1 in R:
        assert 0 <= c0 < c1 <= B.shape[1] and 0 <= r0 < r1 <= B.shape[0]
        count[r0:r1, c0:c1] += 1
    np.testing.assert_array_equal(count > 0, B)
    if not overlap:
        assert count.max() == 1  # a partition
    assert len(R) < B.sum()  # merging did something


def test_rectangles_are_few_on_simple_shapes():
    B = np.zeros((10, 12), bool)
    B[2:7, 3:9] = True  # one block
    assert len(grid_rectangles(B)) == 1
    B[:, 0] = True  # plus a full-height wall
    B[9, :] = True  # plus a full-width wall crossing it
    assert len(grid_rectangles(B, overlap=False)) == 3
    assert len(grid_rectangles(B, overlap=True)) == 3
    P = grid_rectangles(np.pad(np.ones((3, 3), bool), 1) ^ np.pad(np.ones((1, 1), bool), 2))
    assert len(P) == 4  # a ring


def test_rectangles_deterministic_and_empty():
    rng = np.random.default_rng(5)
    B = rng.random((15, 15)) < 0.5
    np.testing.assert_array_equal(grid_rectangles(B), grid_rectangles(B.copy()))
    assert grid_rectangles(np.zeros((4, 4), bool)).shape == (0, 4)


# ------------------------------------------------------------------------------ Moving AI


@pytest.mark.parametrize("res,origin", [(1.0, None), (0.5, [10.0, -2.0])])
def test_movingai_golden_orientation(tmp_path, res, origin):
    f = write_movingai(tmp_path / "golden.map", GOLDEN)
    table = {"map": "golden.map"}
    if origin is not None:
        table.update(resolution=res, origin=origin)
    ox, oy = origin or (0.0, 0.0)
    boundary, obs, holes = load_map_workspace(table, tmp_path, tol=DEFAULT_TOL)
    assert f.exists() and len(holes) == len(obs)
    assert_same_region(Polygon(boundary), box(ox, oy, ox + 5 * res, oy + 4 * res))
    assert_same_region(union_of(obs), golden_boxes(res, ox, oy))
    # flipped rows would put the lone cell at the bottom-left instead
    assert not union_of(obs).contains(Point(ox + 0.5 * res, oy + 0.5 * res))


def test_movingai_terrain_and_yaw(tmp_path):
    write_movingai(tmp_path / "t.map", ["G.T", "@SW", ".O."])
    g = read_grid(tmp_path / "t.map", origin=[1.0, 2.0, math.pi / 2])
    # bottom-up rows: bottom ". O .", middle "@ S W", top "G . T"
    np.testing.assert_array_equal(g.blocked, [[0, 1, 0], [1, 1, 1], [0, 0, 1]])
    # yaw 90°: map +x points along world +y; cell (row 0, col 2) centre -> (1 - 0.5, 2 + 2.5)
    np.testing.assert_allclose(g.cell_center(0, 2), [[0.5, 4.5]])


@needs_room
def test_room_map_from_shared_data():
    g = read_grid(ROOM_MAP)
    assert g.shape == (32, 32)
    rows = ROOM_MAP.read_text().splitlines()[4:]
    n_blocked = sum(ch not in ".G" for r in rows for ch in r)
    assert int(g.blocked.sum()) == n_blocked
    # file row 0 (top) is "@@@.@..": world y in [31, 32]
    assert g.blocked[31, 0] and not g.blocked[31, 3]
    # file row 31 (bottom) is "@...@..": column 1 free at the bottom, blocked at the top
    assert rows[0][1] == "@" and rows[31][1] == "."
    assert g.blocked[31, 1] and not g.blocked[0, 1]
    boundary, obs, _ = load_map_workspace({"map": str(ROOM_MAP)}, REPO, tol=DEFAULT_TOL)
    U = union_of(obs)
    assert U.contains(Point(0.5, 31.5)) and not U.contains(Point(3.5, 31.5))
    assert U.contains(Point(1.5, 31.5)) and not U.contains(Point(1.5, 0.5))
    assert_same_region(U, cell_union(g))
    assert len(obs) < n_blocked / 3  # merged into few rectangles


# ------------------------------------------------------------------------------ ROS


@pytest.mark.parametrize("suffix", [".pgm", ".png"])
def test_ros_golden_orientation(tmp_path, suffix):
    y = write_ros(tmp_path, golden_pixels(), suffix=suffix, resolution=0.25,
                  origin=(-1.0, 3.0, 0.0))
    boundary, obs, _ = load_map_workspace({"map": y.name}, tmp_path, tol=DEFAULT_TOL)
    assert_same_region(Polygon(boundary), box(-1.0, 3.0, -1.0 + 5 * 0.25, 3.0 + 4 * 0.25))
    assert_same_region(union_of(obs), golden_boxes(0.25, -1.0, 3.0))


def test_ros_negate_and_unknown(tmp_path):
    # unknown grey (205) is an obstacle
    P = golden_pixels()
    P[3, 4] = 205
    g = read_grid(write_ros(tmp_path, P, name="u"))
    assert g.blocked[0, 4] and int(g.blocked.sum()) == 4
    # negate: white is occupied, black free
    g = read_grid(write_ros(tmp_path, golden_pixels(255, 0), name="n", negate=1))
    assert_same_region(cell_union(g), golden_boxes(0.5, 0.0, 0.0))
    # without negate the same image is the complement
    g2 = read_grid(write_ros(tmp_path, golden_pixels(255, 0), name="n2", negate=0))
    np.testing.assert_array_equal(g2.blocked, ~g.blocked)


def test_ros_thresholds_and_modes(tmp_path):
    P = np.array([[0, 150, 255]], np.uint8)  # occ = 1, 0.41, 0
    g = read_grid(write_ros(tmp_path, P, name="a", free=0.196))
    np.testing.assert_array_equal(g.blocked, [[True, True, False]])
    g = read_grid(write_ros(tmp_path, P, name="b", free=0.5, occupied=0.9))
    np.testing.assert_array_equal(g.blocked, [[True, False, False]])
    g = read_grid(write_ros(tmp_path, P, name="c", free=0.5, occupied=0.9, mode="scale"))
    np.testing.assert_array_equal(g.blocked, [[True, False, False]])
    R = np.array([[0, 100, 255, 10]], np.uint8)  # raw: percent occupancy, 255 unknown
    g = read_grid(write_ros(tmp_path, R, name="r", mode="raw", free=0.2))
    np.testing.assert_array_equal(g.blocked, [[False, True, True, False]])


def test_ros_rgb_and_yaw(tmp_path):
    P = np.stack([golden_pixels()] * 3, axis=2)
    y = write_ros(tmp_path, P, name="rgb", suffix=".png", resolution=1.0,
                  origin=(2.0, 1.0, math.pi / 2))
    boundary, obs, _ = load_map_workspace({"map": y.name}, tmp_path, tol=DEFAULT_TOL)
    # rotating the map frame by +90° about the origin: (u, v) -> (2 - v, 1 + u)
    want = shapely.affinity.rotate(golden_boxes(1.0, 0.0, 0.0), 90, origin=(0, 0))
    want = shapely.affinity.translate(want, 2.0, 1.0)
    assert_same_region(union_of(obs), want)
    assert_same_region(Polygon(boundary), shapely.Polygon([(2, 1), (2, 6), (-2, 6), (-2, 1)]))


@pytest.mark.parametrize("seed", [3, 4])
def test_round_trip_both_formats(tmp_path, seed):
    rng = np.random.default_rng(seed)
    B = rng.random((13, 17)) < 0.3  # top row first
    write_movingai(tmp_path / "r.map", ["".join("@" if b else "." for b in row) for row in B])
    y = write_ros(tmp_path, np.where(B, 0, 255), name="r", resolution=0.1, origin=(0, 0, 0))
    want = shapely.union_all([box(c, B.shape[0] - 1 - r, c + 1, B.shape[0] - r)
                              for r, c in zip(*np.nonzero(B), strict=True)])
    _, obs, _ = load_map_workspace({"map": "r.map"}, tmp_path, tol=DEFAULT_TOL)
    assert_same_region(union_of(obs), want)
    assert union_of(obs).area == pytest.approx(B.sum())
    _, obs, _ = load_map_workspace({"map": y.name}, tmp_path, tol=DEFAULT_TOL)
    assert_same_region(shapely.affinity.scale(union_of(obs), 10, 10, origin=(0, 0)), want)


# ------------------------------------------------------------------------------ polygon files


SQUARE_WITH_HOLE = {
    "type": "Polygon",
    "coordinates": [[[2, 2], [8, 2], [8, 8], [2, 8], [2, 2]],
                    [[4, 4], [4, 6], [6, 6], [6, 4], [4, 4]]],
}
L_SHAPE = {"type": "Polygon",
           "coordinates": [[[0, 0], [1, 0], [1, 0.5], [0.5, 0.5], [0.5, 1], [0, 1], [0, 0]]]}


def scenario_dict(**ws):
    return {
        "workspace": {"boundary": [[0, 0], [10, 0], [10, 10], [0, 10]], **ws},
        "abstraction": {"slice_deg": 90, "width": [0.2, 0.5], "height": [0.2, 0.5]},
        "start": {"x": 5, "y": 5, "width": 0.3, "height": 0.3},  # inside the hole
        "goal": {"x": 9, "y": 9, "width": 0.3, "height": 0.3},
    }


@pytest.mark.parametrize("wrap", ["collection", "feature", "geometry"])
def test_geojson_with_holes(tmp_path, wrap):
    if wrap == "collection":
        doc = {"type": "FeatureCollection", "features": [
            {"type": "Feature", "properties": {}, "geometry": SQUARE_WITH_HOLE},
            {"type": "Feature", "properties": {}, "geometry": {
                "type": "MultiPolygon", "coordinates": [
                    [[[8.5, 0.5], [9.5, 0.5], [9.5, 1.5], [8.5, 0.5]]],
                    [L_SHAPE["coordinates"][0]]]}}]}
    elif wrap == "feature":
        doc = {"type": "Feature", "properties": {}, "geometry": SQUARE_WITH_HOLE}
    else:
        doc = SQUARE_WITH_HOLE
    (tmp_path / "o.geojson").write_text(json.dumps(doc))
    s = scenario_from_dict(scenario_dict(obstacles_file="o.geojson"), base_dir=tmp_path)
    ws = s.workspace
    assert len(ws.obstacles) == (3 if wrap == "collection" else 1)
    assert len(ws.obstacle_holes[0]) == 1
    assert ws.obstacle_polygons[0].area == pytest.approx(36 - 4)
    # the convex pieces cover the obstacles exactly, hole excluded
    assert_same_region(union_of(ws.convex_obstacles), shapely.union_all(ws.obstacle_polygons))
    assert not union_of(ws.convex_obstacles).contains(Point(5, 5))


def test_wkt_files(tmp_path):
    one = shapely.Polygon(SQUARE_WITH_HOLE["coordinates"][0], [SQUARE_WITH_HOLE["coordinates"][1]])
    (tmp_path / "a.wkt").write_text(one.wkt)
    ext, holes = load_obstacles_file(tmp_path / "a.wkt", key="k", tol=DEFAULT_TOL)
    assert len(ext) == 1 and len(holes[0]) == 1
    lines = "# two polygons\n" + one.wkt + "\n" + shapely.box(0, 0, 1, 1).wkt + "\n"
    (tmp_path / "b.wkt").write_text(lines)
    ext, holes = load_obstacles_file(tmp_path / "b.wkt", key="k", tol=DEFAULT_TOL)
    assert len(ext) == 2 and holes[1] == ()
    for e in ext:  # counter-clockwise
        assert shapely.Polygon(e).exterior.is_ccw


# ------------------------------------------------------------------------------ bad input


def raises_map_error(fn, *words: str) -> MapError:
    with pytest.raises(MapError) as info:
        fn()
    msg = str(info.value)
    for w in words:
        assert w in msg, msg
    assert isinstance(info.value, ScenarioError)
    return info.value


def test_bad_grid_files(tmp_path):
    load = lambda name: load_map_workspace({"map": name}, tmp_path, tol=DEFAULT_TOL)  # noqa: E731
    (tmp_path / "noimg.yaml").write_text("image: missing.pgm\nresolution: 0.1\n"
                                         "origin: [0, 0, 0]\nnegate: 0\n")
    raises_map_error(lambda: load("noimg.yaml"), "missing.pgm", "not found", "noimg.yaml")
    (tmp_path / "bad.yaml").write_text("image: [unclosed\n  : :\n")
    raises_map_error(lambda: load("bad.yaml"), "not valid YAML", "bad.yaml")
    (tmp_path / "nores.yaml").write_text("image: x.pgm\n")
    raises_map_error(lambda: load("nores.yaml"), "resolution")
    (tmp_path / "hdr.map").write_text("type octile\nheigth 2\nwidth 2\nmap\n..\n..\n")
    raises_map_error(lambda: load("hdr.map"), "line 2", "header", "hdr.map")
    (tmp_path / "empty.map").write_text("type octile\nheight 0\nwidth 0\nmap\n")
    raises_map_error(lambda: load("empty.map"), "empty map")
    (tmp_path / "blank.map").write_text("")
    raises_map_error(lambda: load("blank.map"), "no `map` line")
    (tmp_path / "short.map").write_text("type octile\nheight 3\nwidth 2\nmap\n..\n..\n")
    raises_map_error(lambda: load("short.map"), "height 3", "2 map rows")
    (tmp_path / "ragged.map").write_text("type octile\nheight 2\nwidth 3\nmap\n...\n..\n")
    raises_map_error(lambda: load("ragged.map"), "row 1", "width 3")
    (tmp_path / "full.map").write_text("type octile\nheight 1\nwidth 2\nmap\n@T\n")
    raises_map_error(lambda: load("full.map"), "every cell")
    (tmp_path / "m.txt").write_text("")
    raises_map_error(lambda: load("m.txt"), "unknown map file type", ".txt")
    raises_map_error(lambda: load("nowhere.map"), "not found")
    (tmp_path / "x.pgm").write_bytes(b"not an image")
    (tmp_path / "garbage.yaml").write_text("image: x.pgm\nresolution: 0.1\n")
    raises_map_error(lambda: load("garbage.yaml"), "cannot read image")
    write_ros(tmp_path, golden_pixels(), name="ok")
    e = raises_map_error(lambda: load_map_workspace({"map": "ok.yaml", "resolution": 2},
                                                    tmp_path, tol=DEFAULT_TOL), "YAML")
    assert e.key == "workspace.resolution"
    (tmp_path / "g.map").write_text("type octile\nheight 1\nwidth 2\nmap\n@.\n")
    e = raises_map_error(lambda: load_map_workspace({"map": "g.map", "resolution": -1},
                                                    tmp_path, tol=DEFAULT_TOL), "> 0")
    assert e.key == "workspace.resolution"


def test_bad_polygon_files(tmp_path):
    load = lambda name: load_obstacles_file(tmp_path / name, key="workspace.obstacles_file",  # noqa: E731
                                            tol=DEFAULT_TOL)
    bowtie = {"type": "Polygon", "coordinates": [[[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]]]}
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": L_SHAPE, "properties": {}},
        {"type": "Feature", "geometry": bowtie, "properties": {}}]}
    (tmp_path / "bow.geojson").write_text(json.dumps(doc))
    e = raises_map_error(lambda: load("bow.geojson"), "feature 1", "invalid", "bow.geojson")
    assert e.key == "workspace.obstacles_file"
    doc["features"][1]["geometry"] = {"type": "Point", "coordinates": [0, 0]}
    (tmp_path / "pt.geojson").write_text(json.dumps(doc))
    raises_map_error(lambda: load("pt.geojson"), "feature 1", "Point")
    (tmp_path / "broken.geojson").write_text("{not json")
    raises_map_error(lambda: load("broken.geojson"), "not valid JSON")
    (tmp_path / "bad.wkt").write_text(shapely.box(0, 0, 1, 1).wkt + "\nPOLYGON ((0 0, 1\n")
    raises_map_error(lambda: load("bad.wkt"), "line 2", "WKT")
    (tmp_path / "o.shp").write_text("")
    raises_map_error(lambda: load("o.shp"), "unknown polygon file type")
    raises_map_error(lambda: load("missing.wkt"), "not found")


def test_errors_through_load_scenario(tmp_path):
    (tmp_path / "s.toml").write_text(
        '[workspace]\nmap = "nowhere.map"\n[abstraction]\nslice_deg = 90\nwidth = [0.2, 0.5]\n'
        'height = [0.2, 0.5]\n[start]\nx = 1\ny = 1\nwidth = 0.3\nheight = 0.3\n'
        '[goal]\nx = 1\ny = 1\nwidth = 0.3\nheight = 0.3\n')
    with pytest.raises(MapError) as info:
        load_scenario(tmp_path / "s.toml")
    assert "nowhere.map" in str(info.value) and info.value.key == "workspace.map"


@needs_room
def test_room_example_loads():
    s = load_scenario(REPO / "examples" / "room_32_32_4.toml")
    ws = s.workspace
    assert_same_region(ws.boundary_polygon, box(0, 0, 32, 32))
    blocked = shapely.union_all(ws.obstacle_polygons)
    assert blocked.area == pytest.approx(sum(ch not in ".G" for ch in
                                             "".join(ROOM_MAP.read_text().splitlines()[4:])))
    # start in the top-left room, goal in the bottom-right room
    assert s.start.x < 4 and s.start.y > 28 and s.goal.x > 28 and s.goal.y < 4


@needs_room
@pytest.mark.slow
def test_room_example_plans():
    from corral.pipeline import plan_scenario, plan_summary

    s = load_scenario(REPO / "examples" / "room_32_32_4.toml")
    p = plan_scenario(s)
    assert plan_summary(p)["status"] == "ok"
