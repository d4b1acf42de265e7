"""Fewer obstacle pieces, faster C-space: one square per blocked cell vs merged rectangles.

Runs side by side in one process on a small grid map (the top-left 16 x 16 cells of the Moving AI
map room-32-32-4 when ../shared/data is present, else a generated map of 3 x 3 rooms with one-cell
doors) and prints, for each way of turning cells into obstacles: pieces, blocked cells, districts
(auto), C-space cells and build seconds, and the build time relative to the naive cover.

    /work/venv/bin/python benchmarks/map_pieces.py [--repeat N]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from corral.cspace import build_cspace
from corral.maps import OccupancyGrid, cell_rectangles, grid_rectangles, read_grid
from corral.maps import rectangle_polygons as polys
from corral.scenario import scenario_from_dict

ROOM = Path(__file__).resolve().parents[2] / "shared" / "data" / "room-32-32-4.map"


def small_grid() -> tuple[OccupancyGrid, str]:
    if ROOM.exists():
        g = read_grid(ROOM)
        top_left = np.ascontiguousarray(g.blocked[16:, :16])  # bottom-up rows: top half
        return OccupancyGrid(top_left, 1.0, np.zeros(3)), "room-32-32-4, top-left 16 x 16"
    B = np.zeros((16, 16), bool)
    B[::4, :] = True
    B[:, ::4] = True
    B[2::4, ::4] = False  # doors in vertical walls
    B[::4, 2::4] = False  # doors in horizontal walls
    return OccupancyGrid(np.flipud(B), 1.0, np.zeros(3)), "generated 16 x 16 rooms"


def free_center(grid: OccupancyGrid) -> tuple[float, float]:
    i, j = np.argwhere(~grid.blocked)[0]
    c = grid.cell_center(i, j)[0]
    return float(c[0]), float(c[1])


def scenario(grid: OccupancyGrid, rects: np.ndarray):
    x, y = free_center(grid)
    state = {"x": x, "y": y, "width": 0.5, "height": 0.5}
    return scenario_from_dict({
        "workspace": {"boundary": grid.boundary().tolist(),
                      "obstacles": [p.tolist() for p in polys(grid, rects)],
                      "clearance": 0.02},
        "abstraction": {"slice_deg": 90.0, "slice_offset_deg": -45.0,
                        "width": [0.3, 0.9], "height": [0.3, 0.9]},
        "start": state, "goal": state,
    })


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="best of N builds per method")
    args = ap.parse_args()
    grid, what = small_grid()
    methods = {
        "one square per cell": cell_rectangles(grid.blocked),
        "rectangles (partition)": grid_rectangles(grid.blocked, overlap=False),
        "rectangles (cover)": grid_rectangles(grid.blocked, overlap=True),
    }
    print(f"map: {what}; {int(grid.blocked.sum())} blocked cells; 4 slices of 90 deg")
    print(f"{'method':<24} {'pieces':>6} {'cells':>6} {'districts':>9} {'C-cells':>8} "
          f"{'build s':>8} {'vs naive':>8}")
    base = None
    for name, rects in methods.items():
        s = scenario(grid, rects)
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            cs = build_cspace(s)
            best = min(best, time.perf_counter() - t0)
        base = best if base is None else base
        print(f"{name:<24} {len(rects):>6} {int(grid.blocked.sum()):>6} {len(cs.districts):>9} "
              f"{len(cs.cells):>8} {best:>8.2f} {best / base:>8.2f}")


if __name__ == "__main__":
    main()
