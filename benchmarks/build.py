"""Build time and cell counts of the C-space, graph and plan, printed as a table.

    python benchmarks/build.py [--repeat 3]

Scenes: examples/paper.toml and a harder generated one (a 30 x 20 m room with 24 obstacles,
automatic districts). Times are medians over --repeat runs in this one process; peak memory
is the process's maximum resident set size after all runs.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from corral import load_scenario, scenario_from_dict
from corral.cspace import build_cspace
from corral.planning import build_graph, plan_route

ROOT = Path(__file__).resolve().parents[1]


def cluttered(seed: int = 7) -> dict:
    """30 x 20 m, 24 rectangles and triangles placed away from start and goal."""
    rng = np.random.default_rng(seed)
    obs = []
    while len(obs) < 24:
        x, y = rng.uniform([3, 1], [26, 17])
        a, b = rng.uniform(0.4, 2.0, 2)
        if rng.random() < 0.5:
            obs.append([[x, y], [x + a, y], [x + a, y + b], [x, y + b]])
        else:
            obs.append([[x, y], [x + a, y + 0.2 * b], [x + 0.4 * a, y + b]])
    return {
        "name": "cluttered",
        "workspace": {"boundary": [[0, 0], [30, 0], [30, 20], [0, 20]], "obstacles": obs,
                      "districts": "auto", "clearance": 0.05},
        "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [0.6, 2.5],
                        "height": [0.6, 2.5], "w_plus_h": [1.2, 4.0]},
        "start": {"x": 1.2, "y": 1.2, "theta_deg": 0, "width": 0.8, "height": 0.8},
        "goal": {"x": 28.8, "y": 18.8, "theta_deg": 0, "width": 0.8, "height": 0.8},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    scenes = [("paper", load_scenario(ROOT / "examples" / "paper.toml"))]
    try:
        scenes.append(("cluttered", scenario_from_dict(cluttered())))
    except Exception as exc:  # noqa: BLE001 - report and go on with the others
        print(f"cluttered scene rejected: {exc}", file=sys.stderr)
    rows = []
    for name, sc in scenes:
        tb, tg, tp = [], [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            cs = build_cspace(sc)
            t1 = time.perf_counter()
            g = build_graph(cs)
            t2 = time.perf_counter()
            try:
                plan_route(g, sc.start, sc.goal, sc.costs)
                ok = "ok"
            except Exception:  # noqa: BLE001
                ok = "no_path"
            t3 = time.perf_counter()
            tb.append(t1 - t0)
            tg.append(t2 - t1)
            tp.append(t3 - t2)
        rows.append((name, len(cs.slices), len(cs.districts), len(cs.obstacles), len(cs.cells),
                     len(g.edges), statistics.median(tb), statistics.median(tg),
                     statistics.median(tp), ok))
    hdr = ("scene", "slices", "districts", "obst", "cells", "edges", "cspace_s", "graph_s",
           "plan_s", "status")
    print(" | ".join(hdr))
    print(" | ".join("---" for _ in hdr))
    for r in rows:
        print(" | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS {rss:.0f} MiB; median of {args.repeat} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
