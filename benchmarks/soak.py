"""Soak test: random scenes x random starts, every run checked with exact geometry.

Usage: python benchmarks/soak.py [--scenes N] [--starts M] [--seed S] [--no-blend]

Scenes: a box workspace with 0-3 random rectangles and triangles (as in the tests). Starts:
uniform random states (x, y, θ, w, h) that are free by the required clearance; those in the
goal's component of the cell graph are simulated to the goal. Prints a table: runs,
violations (must be 0), goal-reached rate among starts in the goal component, time per run.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from corral import ScenarioError, scenario_from_dict
from corral.control import build_feedback, control_config
from corral.errors import ControlError
from corral.geometry.rect import clearance
from corral.pipeline import plan_scenario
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
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--starts", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-blend", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = []
    tot = {"runs": 0, "viol": 0, "in_comp": 0, "reached": 0, "errors": 0, "sim_s": 0.0,
           "chk_s": 0.0}
    for k in range(args.scenes):
        try:
            scen = scenario_from_dict(random_scene(rng))
        except ScenarioError:
            rows.append((k, "invalid", 0, 0, 0, 0, 0.0))
            continue
        t0 = time.perf_counter()
        p = plan_scenario(scen)
        plan_s = time.perf_counter() - t0
        if p.plan is None:
            rows.append((k, "no path", 0, 0, 0, 0, plan_s))
            continue
        fp = build_feedback(p.plan, control_config(scen, blend=not args.no_blend))
        ab = scen.abstraction
        bounds = scen.workspace.boundary_polygon.bounds
        lo, hi = bounds[:2], bounds[2:]
        runs = viol = in_comp = reached = 0
        drawn = 0
        while drawn < args.starts:
            s0 = rng.uniform([lo[0], lo[1], -math.pi, ab.width[0], ab.height[0]],
                             [hi[0], hi[1], math.pi, ab.width[1], ab.height[1]])
            if not ab.shape_ok(s0[3], s0[4], tol=scen.tol):
                continue
            if clearance(s0[None, :], scen.workspace.blocked)[0] < scen.workspace.clearance:
                continue
            drawn += 1
            if fp.cell_of(s0) < 0:
                continue
            in_comp += 1
            t1 = time.perf_counter()
            try:
                r = simulate(fp, s0)
            except ControlError as exc:
                tot["errors"] += 1
                print(f"scene {k}: controller error from {s0.tolist()}: {exc}")
                continue
            t2 = time.perf_counter()
            rep = check_trajectory(scen, r.t, r.states)
            tot["chk_s"] += time.perf_counter() - t2
            tot["sim_s"] += t2 - t1
            runs += 1
            viol += len(rep.violations)
            reached += int(r.reached_goal)
            if rep.violations:
                print(f"scene {k}: {rep.violations[0]}")
        rows.append((k, "ok", drawn, in_comp, runs, viol, plan_s, reached))
        tot["runs"] += runs
        tot["viol"] += viol
        tot["in_comp"] += in_comp
        tot["reached"] += reached
    print(f"{'scene':>5} | {'status':>8} | {'starts':>6} | {'in goal comp':>12} | {'runs':>4} | "
          f"{'violations':>10} | {'reached':>7} | {'plan s':>6}")
    print("-" * 80)
    for r in rows:
        k, st, drawn, inc, runs, viol, ps = r[:7]
        reached = r[7] if len(r) > 7 else 0
        print(f"{k:>5} | {st:>8} | {drawn:>6} | {inc:>12} | {runs:>4} | {viol:>10} | "
              f"{reached:>7} | {ps:>6.2f}")
    n = max(tot["runs"], 1)
    print("-" * 80)
    print(f"runs {tot['runs']}, violations {tot['viol']}, controller errors {tot['errors']}, "
          f"goal reached {tot['reached']}/{tot['in_comp']} "
          f"({100.0 * tot['reached'] / max(tot['in_comp'], 1):.1f}%) of starts in the goal "
          f"component; per run: simulate {tot['sim_s'] / n:.3f} s, exact check "
          f"{tot['chk_s'] / n:.3f} s")
    return 0 if tot["viol"] == 0 and tot["errors"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
