"""``corral run SCENARIO --out DIR``: plan, control and simulate the abstraction.

Writes ``DIR/plan.json`` (as ``corral plan``, plus the controller's parameters),
``DIR/abstraction.csv`` (``t,x,y,theta,w,h,cell``), ``DIR/robots.csv`` (``t,robot,x,y``),
``DIR/summary.json``, the snapshot figure ``DIR/snapshots.png`` (the rectangle and its robots
along the route, the paper's Figs. 4 and 5) and the animation ``DIR/robots.gif`` (or
``robots.mp4`` with ``--animation mp4`` when ffmpeg is installed). Exit codes:
0 success, 2 bad input, 3 no path, 4 the run's own exact check found a violation (files are
still written, for inspection).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path
from typing import Any

from ..control import FeedbackPlan, build_feedback, control_config
from ..errors import ScenarioError, VerificationError
from ..pipeline import Planned, plan_summary
from ..scenario import CONTROLLERS
from ..sim import Run, simulate
from ..sim.output import write_abstraction_csv
from ..verify import DEFAULT_MAX_DT, CheckReport, check_trajectory
from .args import count, positive_number, seed
from .cmd_plan import add_build_options, explain_no_path_outputs, plan_from_args
from .common import atomic_outdir, load, options_of, progress_bar, write_json

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="plan, control and simulate the abstraction",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True, help="output folder")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--blend", dest="blend", action="store_true", default=None,
                   help="continuous u_A at cell transitions (default: [control] blend)")
    g.add_argument("--no-blend", dest="blend", action="store_false")
    p.add_argument("--speed", type=positive_number, default=None,
                   help="speed limit, m/s")
    p.add_argument("--max-time", type=positive_number, default=None,
                   help="stop after this many seconds (default: the proved bound)")
    p.add_argument("--controller", choices=CONTROLLERS,
                   default=None, help="robot controller (default: [group] controller)")
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of the robots' initial positions (numpy Generator; default 0)")
    p.add_argument("--no-robots", action="store_true",
                   help="simulate the abstraction only (no robots.csv, no figures)")
    p.add_argument("--no-figures", action="store_true",
                   help="write no snapshot figure and no animation")
    p.add_argument("--animation", choices=("gif", "mp4", "none"), default="gif",
                   help="animation format (default gif; mp4 needs ffmpeg, else a GIF is "
                        "written with a warning)")
    p.add_argument("--frames", type=count(1, 100_000), default=200, metavar="N",
                   help="at most N animation frames (default 200)")
    add_build_options(p)
    p.set_defaults(func=run)


def plan_json(planned: Planned, fp: FeedbackPlan) -> dict[str, Any]:
    """``plan.json``: the planner's summary plus the controller's parameters."""
    out = plan_summary(planned)
    out["control"] = fp.config.to_dict()
    out["fields"] = []
    for c in planned.plan.route if planned.plan is not None else ():
        f = fp.fields[c]
        assert f is not None  # every route cell is in the goal's component, so has a field
        out["fields"].append({"cell": c, "kind": f.kind, "edge_kind": f.edge_kind,
                              "eps": f.eps, "rho": f.rho, "r_exit": f.r_exit,
                              "exit_time_bound": fp.exit_time_bound(c)})
    return out


def build_summary(planned: Planned, fp: FeedbackPlan, run: Run, report: CheckReport, *,
                  max_time: float | None = None) -> dict[str, Any]:
    """``summary.json`` in one dict; add new entries here (e.g. the robots' numbers).

    Every entry is either re-derived by ``corral check`` from the run's files or listed by
    it as not re-checkable (:data:`corral.verify.SUMMARY_UNCHECKED`, docs/outputs.md).
    ``max_time`` is the simulation's time limit (s), ``check_max_dt`` the dense sub-step of
    the run's own exact check (s; ``corral check`` with the same ``--max-dt`` must find the
    same clearances).
    """
    return {
        "name": planned.scenario.name,
        "reached_goal": run.reached_goal,
        "stop_reason": run.stop_reason,
        "duration": run.duration,
        "min_clearance": report.min_clearance,
        "certified_min_clearance": report.certified_min_clearance,
        "required_clearance": planned.scenario.workspace.clearance,
        "violations": [v.to_dict() for v in report.violations],
        "cells_visited": list(run.cells_visited),
        "planned_route": list(planned.plan.route) if planned.plan is not None else [],
        "max_velocity_jump": run.max_velocity_jump,
        "max_velocity_jump_unblended": run.max_unblended_jump,
        "blend": run.blend,
        "transitions": [{"t": tr.t, "from": tr.from_cell, "to": tr.to_cell, "jump": tr.jump}
                        for tr in run.transitions],
        "final_distance": run.final_distance,
        "samples": len(run.t),
        "dense_samples": report.dense_samples,
        "steps": run.steps,
        "sim_seconds": run.wall_seconds,
        "plan_seconds": planned.seconds,
        "time_bound": fp.route_time_bound(planned.plan.start_cell)
        if planned.plan is not None else None,
        "max_time": max_time,
        "check_max_dt": report.extra.get("max_dt", DEFAULT_MAX_DT),
    }


def simulate_robots(scen, r: Run, args: argparse.Namespace):
    """The robots inside the simulated abstraction (METHOD.md 7)."""
    import dataclasses

    import numpy as np

    from ..robots import check_group_fits, group_requirement, simulate_group

    group = scen.group
    if args.controller is not None:
        group = dataclasses.replace(group, controller=args.controller)
    for problem in check_group_fits(scen.abstraction, group):
        log.warning("group: %s", problem)
    grid = group_requirement(group, abstraction=scen.abstraction).grid
    return simulate_group(r.t, r.states, group, rng=np.random.default_rng(args.seed), grid=grid,
                          rates=r.velocities)


def write_run_figures(scen, r: Run, grun, out: Path, args: argparse.Namespace) -> list[Path]:
    """``snapshots.png`` (Figs. 4 and 5) and the animation, with a progress bar."""
    from ..viz.robots import animate_run, plot_snapshots

    ws = scen.workspace
    obstacles = list(ws.obstacle_polygons)
    files = []
    arts = plot_snapshots(r.t, r.states, grun, obstacles, ws.boundary_polygon)
    fig = arts[0].figure
    fig.savefig(out / "snapshots.png", dpi=130)
    files.append(out / "snapshots.png")
    if args.animation != "none":
        update, close = progress_bar("render", enabled=not args.quiet)
        try:
            files.append(animate_run(r.t, r.states, grun, obstacles, ws.boundary_polygon,
                                     path=out / f"robots.{args.animation}",
                                     max_frames=args.frames, progress=update))
        finally:
            close()
    return files


def run(args: argparse.Namespace) -> int:
    if args.frames < 1:
        raise ScenarioError(f"--frames must be at least 1, got {args.frames}")
    scen = load(args.scenario)
    cfg = control_config(scen, blend=args.blend, speed=args.speed)
    planned = plan_from_args(scen, args)
    if planned.plan is None:
        assert planned.error is not None
        explanation = explain_no_path_outputs(planned, {})
        if explanation is not None:  # nothing is written: say why here (docs/explain.md)
            print(explanation.text, file=sys.stderr)
        raise planned.error
    fp = build_feedback(planned.plan, cfg)
    # the simulation's own default, recorded in summary.json
    max_time = (args.max_time if args.max_time is not None
                else fp.route_time_bound(planned.plan.start_cell) + cfg.sample_dt)
    r = simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell, max_time=max_time)
    report = check_trajectory(scen, r.t, r.states, max_dt=DEFAULT_MAX_DT)
    grun = None if args.no_robots else simulate_robots(scen, r, args)
    with atomic_outdir(args.out, command="run", scenario=scen, options=options_of(args)) as tmp:
        write_json(tmp / "plan.json", {**plan_json(planned, fp), "seed": args.seed})
        write_abstraction_csv(tmp / "abstraction.csv", r)
        summary = build_summary(planned, fp, r, report, max_time=max_time)
        summary["seed"] = args.seed
        if grun is not None:
            from ..robots import robots_summary, write_robots_csv

            write_robots_csv(tmp / "robots.csv", grun)
            summary.update(robots_summary(grun))  # with the controller's name
        write_json(tmp / "summary.json", summary)
        if grun is not None and not args.no_figures:
            write_run_figures(scen, r, grun, tmp, args)
    out = Path(args.out)
    robots = ""
    if grun is not None:
        dmin = grun.min_robot_distance
        dist = f", min robot distance {dmin:.3f} m" if math.isfinite(dmin) else ""
        robots = (f"; {grun.n_robots} robots ({grun.controller}) inside: "
                  f"{'yes' if grun.robots_inside else 'NO'}{dist}")
    print(f"corral run: {'reached the goal' if r.reached_goal else 'did NOT reach the goal'} "
          f"in {r.duration:.2f} s through {len(r.cells_visited)} cells; min clearance "
          f"{report.min_clearance:.4f} m; max |Δu| at transitions {r.max_velocity_jump:.3g} m/s"
          f"{robots}; wrote {out}/", file=sys.stderr)
    if not report.ok:
        raise VerificationError(f"{len(report.violations)} violation(s); first: "
                                f"{report.violations[0]}", list(report.violations))
    if grun is not None and not grun.robots_inside:
        raise VerificationError(f"robots leave the rectangle by up to {grun.max_robot_escape:.3g}"
                                " m (see robots.csv)", [])
    return 0 if r.reached_goal else 1
