"""Golden maps committed in tests/data: obstacles must land exactly where they are in the world.

``golden.pgm`` (plain-text PGM, 10 x 7 pixels, row 0 = top) with ``golden.yaml``
(resolution 0.5 m, origin ``[-2, 1, 0]``). Pixel values are those of ``map_saver`` (0 occupied,
254 free, 205 unknown) plus a light grey 230 (free), a dark grey 100 (unknown) and 204 (exactly
``p = 0.2``)::

    row 0  #.........      # = 0, . = 254, t = 204, g = 230, ? = 205, d = 100
    row 1  ........t.
    row 2  ...###....
    row 3  ...#...g..
    row 4  ...#....?.
    row 5  ........d.
    row 6  .....#....

The map is asymmetric (a lone cell in the top-left corner, an L, cells on the right), so flipped
rows, mirrored columns or swapped axes move obstacles and fail the position checks below; the
world boxes are written out by hand, not computed by the code under test.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from PIL import Image
from shapely.geometry import Point, Polygon, box

from corral import load_scenario
from corral.maps import OccupancyGrid, cell_rectangles, load_map_workspace, read_grid
from corral.maps import rectangle_polygons as rect_polys
from corral.pipeline import plan_scenario

from .test_cspace import check_cells_truly_free, check_tiling

DATA = Path(__file__).resolve().parent / "data"

# world boxes (x0, y0, x1, y1), m, of the blocked cells with the default thresholds
#   cell (row r, column c) covers x in [-2 + 0.5 c, -1.5 + 0.5 c], y in [4 - 0.5 r, 4.5 - 0.5 r]
A = box(-2.0, 4.0, -1.5, 4.5)   # row 0, column 0: the top-left corner
T = box(2.0, 3.5, 2.5, 4.0)     # row 1, column 8: value 204
B = box(-0.5, 3.0, 1.0, 3.5)    # row 2, columns 3-5
C = box(-0.5, 2.0, 0.0, 3.0)    # rows 3-4, column 3
U = box(2.0, 2.0, 2.5, 2.5)     # row 4, column 8: 205 (map_saver's unknown)
D = box(2.0, 1.5, 2.5, 2.0)     # row 5, column 8: 100 (dark grey, unknown)
E = box(0.5, 1.0, 1.0, 1.5)     # row 6, column 5: the bottom row
G = box(1.5, 2.5, 2.0, 3.0)     # row 3, column 7: 230, light grey, free
BOUNDARY = box(-2.0, 1.0, 3.0, 4.5)
DEFAULT = shapely.union_all([A, T, B, C, U, D, E])


def union_of(polys) -> shapely.Geometry:
    return shapely.union_all([Polygon(p) for p in polys])


def same_region(got, want) -> bool:
    return got.symmetric_difference(want).area <= 1e-9


def cells_region(grid: OccupancyGrid) -> shapely.Geometry:
    return union_of(rect_polys(grid, cell_rectangles(grid.blocked)))


def test_golden_ros_map_positions():
    boundary, obs, _ = load_map_workspace({"map": "golden.yaml"}, DATA)
    assert same_region(Polygon(boundary), BOUNDARY)
    got = union_of(obs)
    assert same_region(got, DEFAULT)
    assert got.area == pytest.approx(10 * 0.25)
    # the lone corner cell is at the top-left, not the bottom-left or the top-right
    assert got.contains(Point(-1.75, 4.25))
    assert not got.intersects(Point(-1.75, 1.25)) and not got.intersects(Point(2.75, 4.25))
    assert not got.intersects(G.centroid)


@pytest.mark.parametrize("mutation", ["flip rows", "mirror columns", "swap axes"])
def test_flipped_or_swapped_grids_fail_the_golden_check(mutation):
    g = read_grid(DATA / "golden.yaml")
    Bm = {"flip rows": np.flipud, "mirror columns": np.fliplr,
          "swap axes": lambda b: np.ascontiguousarray(b.T)}[mutation](np.asarray(g.blocked))
    wrong = OccupancyGrid(blocked=Bm, resolution=g.resolution, origin=g.origin)
    assert same_region(cells_region(g), DEFAULT)
    assert not same_region(cells_region(wrong), DEFAULT)


def test_negated_image_gives_the_same_grid():
    g = read_grid(DATA / "golden.yaml")
    n = read_grid(DATA / "golden_negated.yaml")
    np.testing.assert_array_equal(n.blocked, g.blocked)
    assert Image.open(DATA / "golden_negated.pgm").getpixel((0, 0)) == 255  # 255 - 0


def test_origin_yaw_rotates_about_the_lower_left_corner():
    boundary, obs, _ = load_map_workspace({"map": "golden_yaw.yaml"}, DATA)
    # yaw = +90°: map (u, v) -> world (-2 - v, 1 + u); the map is 5 m along u, 3.5 m along v
    assert same_region(Polygon(boundary), box(-5.5, 1.0, -2.0, 6.0))
    got = union_of(obs).buffer(1e-9)  # cos(π/2) = 6e-17: corners are off by rounding
    assert got.contains(box(-5.5, 1.0, -5.0, 1.5))   # A: map u [0, 0.5], v [3, 3.5]
    assert got.contains(box(-2.5, 3.5, -2.0, 4.0))   # E: map u [2.5, 3], v [0, 0.5]
    want = shapely.affinity.rotate(DEFAULT, 90.0, origin=(-2.0, 1.0))
    assert same_region(union_of(obs), want)


def test_thresholds_and_scale_mode():
    # free_thresh 0.2, mode scale: 205 (p = 0.196) is now free; 204 (p = 0.2 exactly) is not,
    # since a cell is free only when p < free_thresh; 100 (p = 0.61) stays unknown
    boundary, obs, _ = load_map_workspace({"map": "golden_thresh.yaml"}, DATA)
    assert same_region(union_of(obs), DEFAULT.difference(U))
    assert union_of(obs).contains(T) and union_of(obs).contains(D)


def test_movingai_golden_map_matches_the_ros_map():
    m = read_grid(DATA / "golden.map", resolution=0.5, origin=[-2.0, 1.0])
    g = read_grid(DATA / "golden.yaml")
    np.testing.assert_array_equal(m.blocked, g.blocked)
    assert same_region(cells_region(m), DEFAULT)


def _write_png(tmp_path: Path, pixels: np.ndarray, mode: str, name: str) -> Path:
    Image.fromarray(pixels.astype(np.uint8)).save(tmp_path / f"{name}.png")
    (tmp_path / f"{name}.yaml").write_text(
        f"image: {name}.png\nresolution: 1.0\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        f"occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: {mode}\n")
    return tmp_path / f"{name}.yaml"


def test_alpha_channel_as_map_server_reads_it(tmp_path):
    # RGBA: opaque grey 200, transparent white, opaque white
    P = np.array([[[200, 200, 200, 255], [255, 255, 255, 0], [255, 255, 255, 255]]])
    # trinary averages alpha in: (600 + 255) / 4 = 213.75 -> p = 0.162 < 0.196: free;
    # (765 + 0) / 4 = 191.25 -> p = 0.25: unknown
    g = read_grid(_write_png(tmp_path, P, "trinary", "t"))
    np.testing.assert_array_equal(g.blocked, [[False, True, False]])
    # scale excludes alpha (grey 200: p = 0.216, not free) and a non-opaque pixel is unknown
    g = read_grid(_write_png(tmp_path, P, "scale", "s"))
    np.testing.assert_array_equal(g.blocked, [[True, True, False]])
    # grey + alpha counts as RGBA with R = G = B
    LA = np.array([[[200, 255], [255, 0], [255, 255]]])
    g = read_grid(_write_png(tmp_path, LA, "trinary", "la"))
    np.testing.assert_array_equal(g.blocked, [[False, True, False]])


def test_golden_scenario_plans():
    sc = load_scenario(DATA / "golden.toml")
    assert same_region(shapely.union_all(sc.workspace.obstacle_polygons), DEFAULT)
    p = plan_scenario(sc)
    assert p.plan is not None
    check_tiling(p, n=800)
    check_cells_truly_free(p, per_cell=5)
    # the route passes below the L (x in [-0.5, 0], y < 2) : start left of it, goal right
    xs = [p.cspace.cells[c].center[0] for c in p.plan.route]
    assert xs[0] < -0.5 and xs[-1] > 0.0
    assert math.isclose(sc.workspace.length_scale, 5.0)
