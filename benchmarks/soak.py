"""Soak test: generated scenes x goals x starts, every run checked with exact geometry.

Usage::

    python benchmarks/soak.py [--runs R] [--goals G] [--starts M] [--seed S] [--no-blend]
                              [--robots N] [--robot-every K] [--speed V]

Scenes: a box workspace (11-16 m x 7-10 m) with 0-3 random rectangles and triangles. Per scene
the C-space and the cell graph are built **once**; then ``G`` random goals (free states lying
in a cell) each get a feedback plan (:func:`corral.planning.plan_route` on the same graph,
:func:`corral.control.build_feedback`), and ``M`` random starts (free by the required
clearance) per goal are simulated when they lie in the goal's component. Scenes are generated
until ``R`` runs are done.

Every run is checked the way ``corral check`` does it: :func:`corral.verify.check_trajectory`
(exact clearance of the true rectangle on a dense resampling, shape rows, sample gaps), and the
robots (``N`` discs, formation controller) are simulated inside the abstraction and re-checked
by :func:`corral.robots.verify_robots` (containment of every disc in the true rectangle) on
every ``K``-th run. Exit status 0 only when there is no violation and no controller error.

The simulation uses ``--speed`` (m/s, default 2; the scenario default is 0.5) and an
integration step of 0.025 s: a run is then a few hundred RK4 steps. Both only rescale time;
the sampling period stays at ``sample_dt = 0.05 s`` (the checker's largest sample gap).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from corral import ScenarioError, scenario_from_dict
from corral.control import build_feedback, control_config
from corral.cspace import build_cspace
from corral.errors import ControlError, NoPathError
from corral.geometry.rect import clearance
from corral.planning import build_graph, plan_route
from corral.robots import robots_rows, simulate_group, verify_robots
from corral.scenario import State
from corral.sim import simulate
from corral.verify import check_trajectory


def random_scene(rng: np.random.Generator) -> dict:
    W, H = rng.uniform(11, 16), rng.uniform(7, 10)
    obstacles = []
    for _ in range(rng.integers(0, 4)):
        x, y = rng.uniform(3.5, W - 3.5), rng.uniform(0.5, H - 0.5)
        if rng.random() < 0.5:
            a, b = rng.uniform(0.2, 1.2), rng.uniform(0.2, 1.5)
            obstacles.append([[x, y], [x + a, y], [x + a, y + b], [x, y + b]])
        else:
            r, phi = rng.uniform(0.3, 1.0), rng.uniform(0, 2 * math.pi)
            obstacles.append([[x + r * math.cos(phi + k * 2 * math.pi / 3),
                               y + r * math.sin(phi + k * 2 * math.pi / 3)] for k in range(3)])
    return {
        "name": "soak",
        "workspace": {"boundary": [[0, 0], [W, 0], [W, H], [0, H]], "obstacles": obstacles,
                      "clearance": 0.05},
        "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [1.5, 3.0],
                        "height": [1.5, 3.0], "w_plus_h": [3.0, 5.5]},
        "start": {"x": 1.8, "y": 1.8, "theta_deg": 0, "width": 2.0, "height": 2.0},
        "goal": {"x": W - 1.8, "y": H - 1.8, "theta_deg": 0, "width": 2.0, "height": 2.0},
        "group": {"robots": 4, "radius": 0.15, "controller": "formation"},
    }


def random_free_state(scen, rng: np.random.Generator, *, max_tries: int = 10_000) -> np.ndarray:
    """A uniform random state (x, y, θ, w, h) whose true rectangle keeps the clearance."""
    ab = scen.abstraction
    x0, y0, x1, y1 = scen.workspace.boundary_polygon.bounds
    for _ in range(max_tries):
        s = rng.uniform([x0, y0, -math.pi, ab.width[0], ab.height[0]],
                        [x1, y1, math.pi, ab.width[1], ab.height[1]])
        if not ab.shape_ok(s[3], s[4], tol=scen.tol):
            continue
        if clearance(s[None, :], scen.workspace.blocked)[0] >= scen.workspace.clearance:
            return s
    raise RuntimeError("no free state found")


def _state(s: np.ndarray) -> State:
    return State(*(float(v) for v in s))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200, help="stop after this many runs")
    ap.add_argument("--goals", type=int, default=10, help="goals per scene")
    ap.add_argument("--starts", type=int, default=10, help="starts drawn per goal")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-blend", action="store_true")
    ap.add_argument("--robots", type=int, default=4, help="robots per group (0: none)")
    ap.add_argument("--robot-every", type=int, default=1,
                    help="simulate and verify the robots on every K-th run")
    ap.add_argument("--speed", type=float, default=2.0, help="m/s, abstraction speed limit")
    ap.add_argument("--quiet", action="store_true", help="no per-scene lines")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    tot = {"scenes": 0, "invalid": 0, "goals": 0, "goals_uncovered": 0, "runs": 0, "viol": 0,
           "robot_runs": 0, "robot_viol": 0, "drawn": 0, "in_comp": 0, "reached": 0,
           "errors": 0, "plan_s": 0.0, "fb_s": 0.0, "sim_s": 0.0, "chk_s": 0.0, "rob_s": 0.0}
    t_start = time.perf_counter()
    k = -1
    while tot["runs"] < args.runs:
        k += 1
        try:
            scen = scenario_from_dict(random_scene(rng))
        except ScenarioError:
            tot["invalid"] += 1
            continue
        tot["scenes"] += 1
        if args.robots > 0:
            scen = scen.with_(group=dataclasses.replace(scen.group, robots=args.robots))
        cfg = dataclasses.replace(control_config(scen, blend=not args.no_blend),
                                  speed=args.speed, max_step=0.025)
        t0 = time.perf_counter()
        graph = build_graph(build_cspace(scen))
        tot["plan_s"] += time.perf_counter() - t0
        cs = graph.cspace
        srun = sviol = 0
        for _ in range(args.goals):
            if tot["runs"] >= args.runs:
                break
            g = random_free_state(scen, rng)
            if not cs.cells_of_state(g):
                tot["goals_uncovered"] += 1  # free, but the slice over-approximation drops it
                continue
            t0 = time.perf_counter()
            try:
                plan = plan_route(graph, _state(g), _state(g), scen.costs)
            except NoPathError:  # pragma: no cover - the goal is in a cell
                continue
            fp = build_feedback(plan, cfg)
            tot["fb_s"] += time.perf_counter() - t0
            tot["goals"] += 1
            sg = scen.with_(goal=_state(g))
            for _ in range(args.starts):
                if tot["runs"] >= args.runs:
                    break
                s0 = random_free_state(scen, rng)
                tot["drawn"] += 1
                if fp.cell_of(s0) < 0:
                    continue
                tot["in_comp"] += 1
                t1 = time.perf_counter()
                try:
                    r = simulate(fp, s0)
                except ControlError as exc:
                    tot["errors"] += 1
                    print(f"scene {k}: controller error from {s0.tolist()} to {g.tolist()}: "
                          f"{exc}")
                    continue
                t2 = time.perf_counter()
                rep = check_trajectory(sg, r.t, r.states)
                t3 = time.perf_counter()
                tot["sim_s"] += t2 - t1
                tot["chk_s"] += t3 - t2
                tot["runs"] += 1
                srun += 1
                tot["reached"] += int(r.reached_goal)
                if rep.violations:
                    sviol += len(rep.violations)
                    tot["viol"] += len(rep.violations)
                    print(f"scene {k}: start {s0.tolist()} goal {g.tolist()}: "
                          f"{rep.violations[0]}")
                if args.robots > 0 and tot["runs"] % args.robot_every == 0:
                    grun = simulate_group(r.t, r.states, sg.group, rng=rng, rates=r.velocities,
                                          tol=sg.tol)
                    bad = verify_robots(grun.t, grun.states, robots_rows(grun), sg.group.radius,
                                        tol=sg.tol)
                    tot["rob_s"] += time.perf_counter() - t3
                    tot["robot_runs"] += 1
                    if bad:
                        tot["robot_viol"] += len(bad)
                        print(f"scene {k}: robots: {bad[0]}")
        if not args.quiet:
            print(f"scene {k}: {len(cs.cells)} cells, runs {srun}, violations {sviol}; "
                  f"total runs {tot['runs']} ({time.perf_counter() - t_start:.0f} s)", flush=True)
    wall = time.perf_counter() - t_start
    n = max(tot["runs"], 1)
    print()
    print("| quantity | value |")
    print("|---|---|")
    for label, v in [
        ("scenes (valid / invalid drawn)", f"{tot['scenes']} / {tot['invalid']}"),
        ("goals planned (uncovered goals skipped)", f"{tot['goals']} ({tot['goals_uncovered']})"),
        ("starts drawn / in the goal's component", f"{tot['drawn']} / {tot['in_comp']}"),
        ("runs (simulated and exactly checked)", f"{tot['runs']}"),
        ("safety violations (check_trajectory)", f"{tot['viol']}"),
        ("robot runs / containment violations (verify_robots)",
         f"{tot['robot_runs']} / {tot['robot_viol']}"),
        ("controller errors", f"{tot['errors']}"),
        ("goal reached", f"{tot['reached']}/{tot['runs']} "
                         f"({100.0 * tot['reached'] / n:.2f}%)"),
        ("wall time, s", f"{wall:.0f}"),
        ("per scene: C-space + graph, s", f"{tot['plan_s'] / max(tot['scenes'], 1):.2f}"),
        ("per goal: plan + feedback, s", f"{tot['fb_s'] / max(tot['goals'], 1):.3f}"),
        ("per run: simulate / check / robots, s",
         f"{tot['sim_s'] / n:.3f} / {tot['chk_s'] / n:.3f} / "
         f"{tot['rob_s'] / max(tot['robot_runs'], 1):.3f}"),
    ]:
        print(f"| {label} | {v} |")
    ok = tot["viol"] == 0 and tot["robot_viol"] == 0 and tot["errors"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
