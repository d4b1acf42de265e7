"""Soak the lazy build: random scenes x random queries, each lazy answer checked against a full one.

Usage::

    python benchmarks/lazy_soak.py [--scenes S] [--queries Q] [--seed N]
                                   [--kind rooms|cluttered]

Scenes: ``rooms`` (default), benchmarks/soak.py's (a box room with 0-3 random rectangles and
triangles, 30° slices); ``cluttered``, benchmarks/build.py's 30 x 20 m room with 24 random
obstacles (seeds 1, 2, ...; ~3 s per full build). Per scene the full C-space and graph are
built once; then ``Q`` random queries (start and goal: free states lying in a cell) are
answered by :func:`corral.planning.lazy.lazy_graph` on the scene with that start and goal,
and checked:

* agreement: the lazy search joins start and goal exactly when the full graph has a route
  (the lazy search may only give up on a closed component, so a miss is a bug);
* the lazy route is a route of the full graph (cells matched by slice, district and rank);
* the lazy plan, simulated from the start (``build_feedback`` + ``simulate``), reaches the
  goal and passes ``check_trajectory`` (exact clearance, dense, certified between samples).

Printed: counts of each failure (all must be 0; exit status 1 otherwise), tasks built as a
fraction of all, lazy time against the scene's full build time (measured in the same process),
and the lazy route's cost over the full plan's optimum (unit costs).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from build import cluttered  # noqa: E402
from soak import _state, random_free_state, random_scene  # noqa: E402

from corral import ScenarioError, scenario_from_dict  # noqa: E402
from corral.control import build_feedback, control_config  # noqa: E402
from corral.cspace import build_cspace  # noqa: E402
from corral.cspace.rows import clear_row_cache  # noqa: E402
from corral.errors import NoPathError  # noqa: E402
from corral.planning import build_graph, plan_route  # noqa: E402
from corral.planning.lazy import cell_correspondence, lazy_graph  # noqa: E402
from corral.sim import simulate  # noqa: E402
from corral.verify import check_trajectory  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--queries", type=int, default=10, help="start/goal pairs per scene")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kind", choices=("rooms", "cluttered"), default="rooms")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    bad = {"disagree": 0, "not_full_route": 0, "unsafe": 0, "missed_goal": 0}
    frac, ratio, cost_ratio, lazy_s, full_s = [], [], [], [], []
    queries = no_route = scenes = 0
    t_start = time.perf_counter()
    while scenes < args.scenes:
        try:
            base = scenario_from_dict(random_scene(rng) if args.kind == "rooms"
                                      else cluttered(args.seed * 1000 + scenes + 1))
        except ScenarioError:
            continue
        scenes += 1
        clear_row_cache()
        t0 = time.perf_counter()
        full = build_graph(build_cspace(base, workers=1))
        t_full = time.perf_counter() - t0
        full_s.append(t_full)
        cs = full.cspace
        for _ in range(args.queries):
            s, g = random_free_state(base, rng), random_free_state(base, rng)
            if not cs.cells_of_state(s) or not cs.cells_of_state(g):
                continue  # free, but the slice over-approximation drops it
            sc = base.with_(start=_state(s), goal=_state(g))
            queries += 1
            try:
                ref = plan_route(full, sc.start, sc.goal, sc.costs)
            except NoPathError:
                ref = None
            clear_row_cache()
            t0 = time.perf_counter()
            lazy, stats = lazy_graph(sc)
            dt = time.perf_counter() - t0
            joined = lazy is not None and stats.joined
            if joined != (ref is not None):
                bad["disagree"] += 1
                print(f"scene {scenes}: lazy joined={joined}, full route={ref is not None} "
                      f"from {s.tolist()} to {g.tolist()}")
                continue
            if ref is None:
                no_route += 1
                continue
            lazy_s.append(dt)
            ratio.append(dt / t_full)
            frac.append(stats.tasks_built / stats.tasks_total)
            plan = plan_route(lazy, sc.start, sc.goal, sc.costs)
            cost_ratio.append(plan.cost / ref.cost if ref.cost > 0 else 1.0)
            m = cell_correspondence(lazy.cspace, full.cspace)
            if not all(full.has_edge(m[a], m[b])
                       for a, b in zip(plan.route[:-1], plan.route[1:], strict=True)):
                bad["not_full_route"] += 1
                print(f"scene {scenes}: lazy route is not a route of the full graph")
            run = simulate(build_feedback(plan, control_config(sc)), s, cell=plan.start_cell)
            rep = check_trajectory(sc, run.t, run.states)
            bad["unsafe"] += int(not rep.ok)
            bad["missed_goal"] += int(not run.reached_goal)
            if not rep.ok:
                print(f"scene {scenes}: {rep.violations[0]}")
        print(f"scene {scenes}: {len(cs.cells)} cells, full build {t_full:.2f} s; "
              f"{queries} queries so far ({time.perf_counter() - t_start:.0f} s)", flush=True)

    def q(xs, p):
        return float(np.percentile(xs, p)) if xs else float("nan")

    print()
    print("| quantity | value |")
    print("|---|---|")
    for label, v in [
        ("scenes / queries (no route)", f"{scenes} / {queries} ({no_route})"),
        ("lazy joined != full route exists", bad["disagree"]),
        ("lazy route not a route of the full graph", bad["not_full_route"]),
        ("lazy runs failing check_trajectory", bad["unsafe"]),
        ("lazy runs not reaching the goal", bad["missed_goal"]),
        ("tasks built / all (median, 90th pct)", f"{q(frac, 50):.3f}, {q(frac, 90):.3f}"),
        ("lazy s (median, 90th pct)", f"{q(lazy_s, 50):.4f}, {q(lazy_s, 90):.4f}"),
        ("full build + graph s (median)", f"{statistics.median(full_s):.3f}"),
        ("lazy / full time (median, 90th pct)", f"{q(ratio, 50):.3f}, {q(ratio, 90):.3f}"),
        ("lazy cost / optimal cost (median, 90th pct, max)",
         f"{q(cost_ratio, 50):.2f}, {q(cost_ratio, 90):.2f}, {max(cost_ratio, default=0):.2f}"),
        ("wall time, s", f"{time.perf_counter() - t_start:.0f}"),
    ]:
        print(f"| {label} | {v} |")
    return 1 if any(bad.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
