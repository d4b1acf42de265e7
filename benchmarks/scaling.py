"""Robot-simulation cost against group size N (issue 4: independence from N, measured).

Runs :func:`corral.robots.simulate_group` for N = 9, 100, 1000, 10000 (by default) on a
synthetic abstraction trajectory — a rectangle translating, rotating and changing shape, sampled
every 0.05 s — with the ``formation`` and ``voronoi`` controllers, and prints the cost per
control update (one update of all N robots) as a table, normalised by N and by N log N. A PNG
plot goes to ``--out`` (default ``out/scaling.png``; ``out/`` is gitignored).

The robot radius shrinks with N (r = 0.4 w_min / n_c) so that every group fits its grid: the
geometry changes, the work per robot does not.

Planning is measured too: the scenario (default ``examples/paper.toml``) is planned once per N
with its group replaced by N robots of that radius (build + graph + Dijkstra, best of
``--plan-repeat``), and the table shows that the plan time is flat in N and the plan (cost,
route) the same: the planner works on the rectangle only.

Usage::

    python benchmarks/scaling.py [--sizes 9 100 1000 10000] [--samples 41] [--repeat 3]
                                 [--scenario examples/paper.toml] [--plan-repeat 2]
                                 [--out out/scaling.png]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from corral import load_scenario
from corral.pipeline import plan_scenario
from corral.robots import grid_shape, simulate_group
from corral.scenario import Group
from corral.tolerance import DEFAULT_TOL


def trajectory(samples: int, dt: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """A 10 x 8 m rectangle moving at 1 m/s, turning at 0.5 rad/s and breathing by ±15 %."""
    t = np.arange(samples) * dt
    w = 10.0 * (1.0 - 0.15 * np.sin(1.3 * t))
    h = 8.0 * (1.0 - 0.15 * np.sin(0.9 * t + 1.0))
    S = np.column_stack([t, 0.3 * np.sin(t), 0.5 * t, w, h])
    return t, S


def measure(n: int, controller: str, t: np.ndarray, S: np.ndarray, repeat: int) -> dict:
    nc, nr = grid_shape(n)
    wmin = float(min(S[:, 3].min(), S[:, 4].min()))
    radius = 0.4 * wmin / max(nc, nr)
    group = Group(n, radius, controller)
    best = math.inf
    run = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        run = simulate_group(t, S, group, rng=np.random.default_rng(0), init="jittered",
                             gain=10.0, tol=DEFAULT_TOL)
        best = min(best, time.perf_counter() - t0)
    assert run is not None
    per_step = best / run.substeps
    return {
        "N": n, "controller": controller, "per_step_s": per_step,
        "per_robot_us": per_step / n * 1e6, "per_nlogn_ns": per_step / (n * math.log(n)) * 1e9,
        "inside": run.robots_inside, "escape": run.max_robot_escape,
        "min_dist_over_2r": run.min_robot_distance / (2 * radius),
        "margin": run.time_scale_margin, "steps": run.substeps,
    }


def plan_time(scenario_path: Path, n: int, radius: float,
              repeat: int) -> tuple[float, float, tuple]:
    """Best-of-``repeat`` wall time (s) of planning ``scenario_path`` with an N-robot group."""
    base = load_scenario(scenario_path)
    scen = dataclasses.replace(base, group=dataclasses.replace(base.group, robots=n,
                                                               radius=radius))
    best = math.inf
    plan = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        planned = plan_scenario(scen)
        best = min(best, time.perf_counter() - t0)
        plan = planned.plan
    assert plan is not None, "the benchmark scenario must have a path"
    return best, plan.cost, tuple(plan.route)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[9, 100, 1000, 10000])
    ap.add_argument("--samples", type=int, default=41, help="trajectory samples (0.05 s apart)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--controllers", nargs="+", default=["formation", "voronoi"])
    ap.add_argument("--scenario", type=Path, default=Path("examples/paper.toml"),
                    help="scenario planned once per N (default examples/paper.toml)")
    ap.add_argument("--plan-repeat", type=int, default=2, help="best of this many plans per N")
    ap.add_argument("--out", type=Path, default=Path("out/scaling.png"))
    args = ap.parse_args(argv)

    t, S = trajectory(args.samples)
    rows = [measure(n, c, t, S, args.repeat) for c in args.controllers for n in args.sizes]

    plans = {}
    for n in args.sizes:
        nc, _ = grid_shape(n)
        plans[n] = plan_time(args.scenario, n, 0.15 * 3 / nc, args.plan_repeat)
    print(f"planning {args.scenario} with N robots (build + graph + Dijkstra):")
    print(f"{'N':>6} {'plan s':>8} {'/ plan s at N=' + str(args.sizes[0]):>16} {'cost':>6} "
          f"{'same route':>10}")
    n0 = args.sizes[0]
    for n in args.sizes:
        sec, cost, route = plans[n]
        print(f"{n:>6} {sec:>8.2f} {sec / plans[n0][0]:>16.2f} {cost:>6g} "
              f"{str(route == plans[n0][2]):>10}")
    print()

    head = (f"{'controller':<10} {'N':>6} {'ms/step':>10} {'us/robot':>9} {'ns/(NlnN)':>10} "
            f"{'inside':>6} {'escape m':>9} {'dmin/2r':>8} {'margin':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['controller']:<10} {r['N']:>6} {r['per_step_s'] * 1e3:>10.3f} "
              f"{r['per_robot_us']:>9.2f} {r['per_nlogn_ns']:>10.1f} {str(r['inside']):>6} "
              f"{r['escape']:>9.2g} {r['min_dist_over_2r']:>8.3f} {r['margin']:>7.1f}")
    print(f"({args.samples} samples, {rows[0]['steps']} control updates per run, gain 10/s; "
          "planning never sees N)")

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.4, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(1, 2)
    N = np.array(args.sizes, float)
    ax2.semilogx(N, [plans[n][0] for n in args.sizes], "o-", color="tab:green")
    ax2.set_ylim(bottom=0)
    ax2.set_xlabel("robots N")
    ax2.set_ylabel("plan time (s)")
    ax2.set_title(f"planning {args.scenario.name}: flat in N")
    for c in args.controllers:
        sel = [r for r in rows if r["controller"] == c]
        N = np.array([r["N"] for r in sel], float)
        y = np.array([r["per_step_s"] for r in sel])
        ax.loglog(N, y * 1e3, "o-", label=c)
        ref = y[-1] * (N * np.log(N)) / (N[-1] * np.log(N[-1]))
        ax.loglog(N, ref * 1e3, ":", color="0.5")
    ax.plot([], [], ":", color="0.5", label="∝ N log N")
    ax.set_xlabel("robots N")
    ax.set_ylabel("cost per control update (ms)")
    ax.set_title("robot simulation cost vs N")
    ax.legend()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"plot: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
