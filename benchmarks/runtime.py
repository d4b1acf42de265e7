"""The closed-loop runtime in numbers (issue 12 item 5): step() cost, spacing, lag, goal time.

Usage::

    python benchmarks/runtime.py [--sizes 9,100,1000] [--ticks 200] [--scenario FILE]
                                 [--no-behaviour] [--model irsim|corral]

1. ``GroupController.step`` cost per tick for N robots (default N = 9, 100, 1000), holonomic
   and unicycle, on the scenario (default examples/paper.toml) with the group resized: N
   robots of radius ``min(0.15, 0.75 / √N)`` m (so that the formation fits the shape rows),
   planned with those rows and the control speed the robots can follow
   (``control_config``). The robots are corral's ideal model (holonomic integrators, exact
   unicycle arcs), so only ``step()`` is timed: ``time.perf_counter`` around each call over
   ``--ticks`` ticks from the start (a quarter of them for N ≥ 1000). Goal: ≤ 1 ms per tick
   at N = 100 (median).
2. Behaviour, the scenario's own group (9 robots of 0.15 m) to the goal, holonomic and
   unicycle (``[group] kinematics`` replaced; max_speed/max_turn_rate as in
   examples/paper_unicycle.toml), and the unicycles once more under the holonomic group's
   policy (``[control] speed`` not tightened to what they can follow: only the runtime's own
   slowing keeps them inside), in IR-SIM (examples/irsim_bridge.py; ``--model corral``
   or no IR-SIM installed: :func:`corral.runtime.run_closed_loop`): goal time and its ratio
   to the holonomic run, minimum centre distance / 2r, maximum lag, held ticks, largest
   escape from the rectangle. The lag of a robot is the distance from its controlled point
   (``p + ε (cos φ, sin φ)``) to its formation target in the current rectangle.

Prints two tables. Timings are noisy on a shared machine; compare rows of one run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import corral
from corral.control import build_feedback, control_config
from corral.robots.unicycle import integrate_unicycle
from corral.runtime import GroupController, run_closed_loop, with_group

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))

#: Robot radius for N robots, m: the paper's 0.15 m for N ≤ 25, smaller for more robots.
RADIUS_AT_ONE = 0.75
#: Unicycle limits of the behaviour runs (as examples/paper_unicycle.toml).
UNICYCLE_LIMITS = {"max_speed": 0.5, "max_turn_rate": 2.0}
#: The step() goal at N = 100, s.
GOAL_SECONDS = 1e-3
DT = 0.05


def radius_for(n: int) -> float:
    return min(0.15, RADIUS_AT_ONE / math.sqrt(n))


def controller(scenario: Any, *, policy_scenario: Any | None = None,
               **kw: Any) -> GroupController:
    """Plan ``scenario`` and build its runtime; the policy is ``policy_scenario``'s (default
    ``scenario``: the control speed its robots can follow, ``control_config``)."""
    pol_sc = scenario if policy_scenario is None else policy_scenario
    res = corral.plan(pol_sc, workers=1, explain=False, raise_on_no_path=True)
    fp = build_feedback(res.planned.plan, control_config(pol_sc))
    return GroupController.from_scenario(scenario, fp.to_policy(), dt=DT, **kw)


def time_steps(ctrl: GroupController, ticks: int) -> np.ndarray:
    """Seconds of each ``ctrl.step`` over ``ticks`` ticks, robots following exactly."""
    P = ctrl.initial_poses()
    uni = ctrl.config.unicycle
    out = np.empty(ticks)
    for k in range(ticks):
        t0 = time.perf_counter()
        U = ctrl.step(P, DT)
        out[k] = time.perf_counter() - t0
        if uni:
            P = integrate_unicycle(P, U, DT)
        else:
            P = P.copy()
            P[:, 0:2] += DT * U
    return out


def step_table(scenario: Any, sizes: list[int], ticks: int) -> str:
    import irsim_bridge as ib

    rows = []
    for n in sizes:
        for kin in ("holonomic", "unicycle"):
            limits = UNICYCLE_LIMITS if kin == "unicycle" else {}
            sc = with_group(scenario, robots=n, radius=radius_for(n), kinematics=kin, **limits)
            ctrl = controller(sc)
            k = ticks if n < 1000 else max(ticks // 4, 10)
            s = time_steps(ctrl, k) * 1e3
            med = float(np.median(s))
            goal = ("yes" if med <= GOAL_SECONDS * 1e3 else "NO") if n == 100 else ""
            rows.append([n, kin, f"{sc.group.radius:.4f}", k, f"{med:.3f}",
                         f"{np.percentile(s, 90):.3f}", f"{s.max():.2f}",
                         f"{1e3 * med / n:.2f}", goal])
    return ib.format_table(rows, ["N", "kinematics", "r m", "ticks", "median ms", "p90 ms",
                                  "max ms", "µs/robot", "≤ 1 ms"])


def lag(ctrl: GroupController, rects: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(K, N) distance (m) of each robot's controlled point from its formation target in the
    tick's rectangle (NaN when the law has no fixed targets: voronoi)."""
    c = ctrl.config
    if c.targets is None:
        return np.full(poses.shape[:2], np.nan)
    S = np.asarray(rects, dtype=float)
    half = np.maximum(S[:, 3:5] / 2.0 - c.control_radius, 0.0)  # (K, 2)
    loc = half[:, None, :] * c.targets[None, :, :]  # (K, N, 2)
    ct, st = np.cos(S[:, 2])[:, None], np.sin(S[:, 2])[:, None]
    tx = S[:, None, 0] + ct * loc[..., 0] - st * loc[..., 1]
    ty = S[:, None, 1] + st * loc[..., 0] + ct * loc[..., 1]
    phi = poses[..., 2]
    qx = poses[..., 0] + c.lookahead * np.cos(phi)
    qy = poses[..., 1] + c.lookahead * np.sin(phi)
    return np.hypot(qx - tx, qy - ty)


def behaviour(scenario: Any, kin: str, model: str, *, tight: bool = True) -> dict[str, Any]:
    """One run to the goal. ``tight=False``: the unicycles get the holonomic group's policy
    (the ``[control] speed`` untightened), so only the runtime's own slowing protects them."""
    limits = UNICYCLE_LIMITS if kin == "unicycle" else {}
    sc = with_group(scenario, kinematics=kin, **limits)
    ctrl = controller(sc, policy_scenario=None if tight else
                      with_group(scenario, kinematics="holonomic"))
    r = sc.group.radius
    t0 = time.perf_counter()
    if model == "irsim":
        import irsim_bridge as ib

        world = ib.IrsimWorld(sc, ctrl.initial_poses(), kinematics=kin, radius=r,
                              max_speed=float(ctrl.config.max_speed),
                              max_turn_rate=(float(ctrl.config.max_turn_rate)
                                             if kin == "unicycle" else 0.0), dt=DT)
        try:
            rec = ib.closed_loop(ctrl, world, max_time=3600.0)
        finally:
            world.close()
        chk = ib.check_record(sc, rec, r, tol=sc.tol)
        rects, poses, goal = rec.rects, rec.poses, rec.goal_time
        coll, escape, spacing = chk.irsim_collisions, chk.max_escape, chk.min_spacing
    else:
        run = run_closed_loop(ctrl, dt=DT, max_time=3600.0)
        rects, poses = run.states, run.poses
        goal = float(run.t[-1]) if run.reached_goal else None
        coll = None
        escape = float(run.escape().max())
        spacing = float(run.min_distance().min())
    wall = time.perf_counter() - t0
    L = lag(ctrl, rects, poses)
    return {"kinematics": kin, "goal": goal, "spacing": spacing / (2 * r),
            "lag_max": float(np.nanmax(L)), "lag_p95": float(np.nanpercentile(L, 95)),
            "held": ctrl.held, "ticks": ctrl.ticks, "escape": escape, "collisions": coll,
            "speed": float(ctrl.policy.speed), "wall": wall}


def behaviour_table(scenario: Any, model: str) -> str:
    import irsim_bridge as ib

    res = [behaviour(scenario, "holonomic", model), behaviour(scenario, "unicycle", model),
           behaviour(scenario, "unicycle", model, tight=False)]
    names = ["holonomic", "unicycle", "unicycle, speed untightened"]
    base = res[0]["goal"]
    rows = []
    for name, b in zip(names, res, strict=True):
        ratio = (f"{b['goal'] / base:.2f}" if b["goal"] is not None and base else "-")
        rows.append([name, f"{b['speed']:.4g}",
                     "-" if b["goal"] is None else f"{b['goal']:.2f}", ratio,
                     f"{b['spacing']:.3f}", f"{b['lag_max']:.3g}", f"{b['lag_p95']:.3g}",
                     f"{b['held']}/{b['ticks']}", f"{b['escape']:+.4f}",
                     "-" if b["collisions"] is None else b["collisions"], f"{b['wall']:.1f}"])
    return ib.format_table(rows, ["robots", "policy speed m/s", "goal s", "× holonomic",
                                  "min dist/2r", "max lag m", "p95 lag m", "held/ticks",
                                  "max escape m", "IR-SIM coll.", "wall s"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "examples" / "paper.toml")
    ap.add_argument("--sizes", default="9,100,1000", help="comma-separated N (default 9,100,1000)")
    ap.add_argument("--ticks", type=int, default=200, help="timed ticks per size (default 200)")
    ap.add_argument("--no-behaviour", action="store_true", help="step() timings only")
    ap.add_argument("--model", choices=("irsim", "corral"),
                    help="robot model of the behaviour runs (default: irsim when installed)")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    if not sizes or min(sizes) < 1 or args.ticks < 1:
        ap.error("--sizes needs positive integers, --ticks a positive number")
    scenario = corral.load_scenario(args.scenario)
    model = args.model
    if model is None:
        try:
            import irsim_bridge as ib

            ib.import_irsim()
            model = "irsim"
        except ModuleNotFoundError:
            model = "corral"
    print(f"step() per tick, {scenario.name}, dt = {DT} s")
    print(step_table(scenario, sizes, args.ticks))
    if not args.no_behaviour:
        print(f"\nbehaviour to the goal, {scenario.group.robots} robots of "
              f"{scenario.group.radius} m, model: {model}")
        print(behaviour_table(scenario, model))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
