"""Smoothness of u_A along the executed run, with and without blending (METHOD.md 6).

Usage: python benchmarks/smoothness.py [SCENARIO]   (default: examples/paper.toml if present,
else the small test scenario). Prints a table: the largest jump |u(t+) - u(t-)| at cell
transitions (scaled metric, m/s), the largest change of the sampled velocity between
consecutive samples at dt = 0.002 s (a jump shows up there whatever the sampling; a continuous
u gives O(dt)), the run's duration and whether it followed the planned cells. Also times the
batch velocity query.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from corral import load_scenario, scenario_from_dict
from corral.control import build_feedback, control_config
from corral.pipeline import plan_scenario
from corral.sim import simulate
from corral.verify import check_trajectory

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str]) -> int:
    if argv:
        scen = load_scenario(argv[0])
    elif (ROOT / "examples" / "paper.toml").exists():
        scen = load_scenario(ROOT / "examples" / "paper.toml")
    else:
        from tests.test_control import small_dict

        scen = scenario_from_dict(small_dict())
    t0 = time.perf_counter()
    planned = plan_scenario(scen)
    if planned.plan is None:
        print(f"no path: {planned.error}")
        return 3
    print(f"scenario {scen.name}: {len(planned.cspace.cells)} cells, route of "
          f"{len(planned.plan.route)} cells, planned in {time.perf_counter() - t0:.2f} s")
    rows = []
    for blend in (False, True):
        cfg = control_config(scen, blend=blend, sample_dt=0.002, max_step=0.002)
        fp = build_feedback(planned.plan, cfg)
        r = simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell)
        U = r.velocities.copy()
        U[:, 2] *= cfg.theta_scale
        dU = np.linalg.norm(np.diff(U, axis=0), axis=1)
        rep = check_trajectory(scen, r.t, r.states)
        rows.append((("on" if blend else "off"), r.max_velocity_jump, float(dU.max()),
                     r.duration, r.cells_visited == planned.plan.route, r.reached_goal,
                     len(rep.violations), rep.min_clearance))
    print()
    print(f"{'blend':>5} | {'max jump at transitions':>23} | {'max |du| per 2 ms':>17} | "
          f"{'duration s':>10} | {'planned cells':>13} | {'goal':>5} | {'violations':>10} | "
          f"{'min clearance m':>15}")
    print("-" * 120)
    for b, j, d, dur, ok, goal, nv, mc in rows:
        print(f"{b:>5} | {j:>23.3e} | {d:>17.3e} | {dur:>10.2f} | {ok!s:>13} | {goal!s:>5} | "
              f"{nv:>10d} | {mc:>15.4f}")
    print("(velocities in the scaled metric (x, y, theta_scale*theta, w, h), m/s)")
    # query speed
    fp = build_feedback(planned.plan, control_config(scen))
    rng = np.random.default_rng(0)
    ws = scen.workspace.boundary_polygon.bounds
    ab = scen.abstraction
    S = rng.uniform([ws[0], ws[1], -np.pi, ab.width[0], ab.height[0]],
                    [ws[2], ws[3], np.pi, ab.width[1], ab.height[1]], (100_000, 5))
    fp.velocity_batch(S[:10])
    t0 = time.perf_counter()
    U = fp.velocity_batch(S)
    dt = time.perf_counter() - t0
    n_in = int((~np.isnan(U).any(axis=1)).sum())
    t1 = time.perf_counter()
    for s in S[:2000]:
        fp.cell_of(s)
    dt1 = (time.perf_counter() - t1) / 2000
    print(f"\nvelocity_batch: {len(S)} states ({n_in} in the goal component) in {dt:.3f} s "
          f"= {dt / len(S) * 1e6:.2f} us/state; single cell_of: {dt1 * 1e6:.0f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
