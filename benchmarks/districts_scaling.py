"""Automatic districts scale: build work grows about linearly with the map's area.

Generated square maps of side L m (default 25, 50, 100) with one convex obstacle (a 0.6-1.5 m
rectangle, every other one rotated) per 4 x 4 m lattice cell, jittered; the same density at every
size. For each map: obstacle pieces, districts (``districts = "auto"``), the largest number of
obstacles relevant to one district, C-space cells, and the seconds of the district split and of
the full C-space build, with the build time per 100 m^2.

    /work/venv/bin/python benchmarks/districts_scaling.py [--sizes 25 50 100] [--max-obstacles 8]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from shapely.geometry import Polygon

from corral.cspace import build_cspace
from corral.cspace.build import box_reach
from corral.cspace.districts import auto_districts
from corral.cspace.slices import make_slices
from corral.scenario import scenario_from_dict

PITCH = 4.0  # m between obstacle lattice points


def generated_obstacles(side: float, seed: int = 0) -> list[np.ndarray]:
    """One jittered, sometimes rotated rectangle per PITCH x PITCH cell of [0, side]^2 (m)."""
    rng = np.random.default_rng(seed)
    n = int(side // PITCH)
    out = []
    for i in range(n):
        for j in range(n):
            c = np.array([(i + 0.5) * PITCH, (j + 0.5) * PITCH]) + rng.uniform(-0.5, 0.5, 2)
            w, h = rng.uniform(0.6, 1.5, 2)
            a = rng.uniform(0, np.pi) if (i + j) % 2 else 0.0
            R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
            out.append(corners @ R.T + c)
    return out


def scenario(side: float, max_obstacles: int):
    state = {"x": 0.4, "y": 0.4, "width": 0.5, "height": 0.5}
    return scenario_from_dict({
        "workspace": {"boundary": [[0, 0], [side, 0], [side, side], [0, side]],
                      "obstacles": [o.tolist() for o in generated_obstacles(side)],
                      "clearance": 0.02, "max_obstacles_per_district": max_obstacles},
        "abstraction": {"slice_deg": 90.0, "slice_offset_deg": -45.0,
                        "width": [0.3, 0.9], "height": [0.3, 0.9]},
        "start": state, "goal": state,
    })


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[25.0, 50.0, 100.0])
    ap.add_argument("--max-obstacles", type=int, default=8)
    args = ap.parse_args()
    print(f"{'side m':>6} {'pieces':>6} {'districts':>9} {'max obs/d':>9} {'C-cells':>8} "
          f"{'split s':>8} {'build s':>8} {'s/100m2':>8}")
    for side in args.sizes:
        s = scenario(side, args.max_obstacles)
        ws, tol = s.workspace, s.tol
        reach = box_reach(s.abstraction, make_slices(s.abstraction, tol=tol)) + ws.clearance
        t0 = time.perf_counter()
        auto_districts(Polygon(ws.boundary), ws.convex_obstacles, reach,
                       ws.max_obstacles_per_district, tol=tol)
        split_s = time.perf_counter() - t0
        cs = build_cspace(s)
        rel = cs.stats["relevant_per_district"]
        print(f"{side:>6.0f} {len(cs.obstacles):>6} {len(cs.districts):>9} {max(rel):>9} "
              f"{len(cs.cells):>8} {split_s:>8.2f} {cs.build_seconds:>8.1f} "
              f"{100.0 * cs.build_seconds / side**2:>8.3f}", flush=True)


if __name__ == "__main__":
    main()
