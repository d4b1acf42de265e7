"""``corral run SCENARIO --out DIR``: plan, control and simulate the abstraction.

Writes ``DIR/plan.json`` (as ``corral plan``, plus the controller's parameters),
``DIR/abstraction.csv`` (``t,x,y,theta,w,h,cell``), ``DIR/robots.csv`` (``t,robot,x,y``),
``DIR/summary.json``, the snapshot figure ``DIR/snapshots.png`` (the rectangle and its robots
along the route, the paper's Figs. 4 and 5) and the animation ``DIR/robots.gif`` (or
``robots.mp4`` with ``--animation mp4`` when ffmpeg is installed). With ``--kinematics
holonomic|unicycle`` the robots are run in closed loop by ``corral.runtime.GroupController``
on simulated robots (``--pose-noise``, ``--command-delay``, ``--seed``; docs/runtime.md):
``abstraction.csv`` is then the controller's rectangle at every tick and ``robots.csv`` has a
``heading`` column for unicycles. Exit codes:
0 success, 2 bad input, 3 no path, 4 the run's own exact check found a violation (files are
still written, for inspection).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys
from pathlib import Path

from .. import jobs
from ..control import control_config
from ..errors import ControlError, ScenarioError, VerificationError
from ..jobs import RunResult
from ..scenario import CONTROLLERS, KINEMATICS
from ..sim import Run
from ..sim.output import write_abstraction_csv
from .args import count, positive_number, seed
from .cmd_plan import add_build_options, plan_result_from_args
from .common import atomic_outdir, load, options_of, progress_bar, write_json

log = logging.getLogger(__name__)
#: Closed loop: the simulation's time limit as a multiple of the open-loop one (the rectangle
#: waits while robots lag).
CLOSED_LOOP_TIME = 3.0
#: Largest --command-delay, control periods.
MAX_DELAY_TICKS = 1000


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
    r = p.add_argument_group("closed loop (docs/runtime.md)")
    r.add_argument("--kinematics", choices=KINEMATICS, default=None,
                   help="run corral.runtime.GroupController in closed loop on simulated "
                        "robots of this model (replaces [group] kinematics; robots.csv gets "
                        "a heading column for unicycles)")
    r.add_argument("--pose-noise", type=nonneg_number, default=0.0, metavar="M",
                   help="closed loop: measured positions off by up to M metres (uniform in a "
                        "disc; the controller is told the bound); default 0")
    r.add_argument("--command-delay", type=count(0, MAX_DELAY_TICKS), default=0,
                   metavar="TICKS", help="closed loop: commands reach the robots TICKS "
                                         "control periods late; default 0")
    add_build_options(p)
    p.set_defaults(func=run)


def nonneg_number(text: str) -> float:
    """A finite number >= 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text[:40]}")
    return v


nonneg_number.__name__ = "number"


def write_run_files(result: RunResult, folder: Path) -> list[Path]:
    """``plan.json``, ``abstraction.csv``, ``summary.json`` and (with robots) ``robots.csv`` of
    a :func:`corral.jobs.run` result, into ``folder`` (the command's atomic output folder)."""
    files = [folder / "plan.json", folder / "abstraction.csv"]
    write_json(files[0], result.plan_json)
    write_abstraction_csv(files[1], result.run)
    if result.robots is not None:
        from ..robots import write_robots_csv

        files.append(write_robots_csv(folder / "robots.csv", result.robots))
    write_json(folder / "summary.json", result.summary)
    files.append(folder / "summary.json")
    return files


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
    closed = getattr(args, "kinematics", None) is not None
    if not closed and (args.pose_noise > 0 or args.command_delay > 0):
        raise ScenarioError("--pose-noise and --command-delay are options of the closed loop: "
                            "give --kinematics holonomic or unicycle")
    if closed and args.no_robots:
        raise ScenarioError("--no-robots and --kinematics contradict: the closed loop runs robots")
    scen = load(args.scenario)
    if closed:
        from ..runtime import with_group

        if args.kinematics != scen.group.kinematics:
            # the plan's rows (radius r + ε for unicycles) and its speed depend on the
            # kinematics, and `corral check` judges the run against the file: one source
            raise ScenarioError(
                f"{args.scenario}: --kinematics {args.kinematics} contradicts [group] kinematics "
                f"= {scen.group.kinematics!r}; set kinematics = {args.kinematics!r} in [group] "
                "(the plan's rows and speed depend on it; e.g. examples/paper_unicycle.toml)",
                key="group.kinematics")
        changes: dict[str, object] = {"kinematics": args.kinematics}
        if args.controller is not None:
            changes["controller"] = args.controller
        scen = with_group(scen, **changes)
    control_config(scen, blend=args.blend, speed=args.speed)  # a bad [control]: before planning
    planned = plan_result_from_args(scen, args)
    if not planned.ok:
        assert planned.error is not None
        if planned.explanation is not None:  # nothing is written: say why here (docs/explain.md)
            print(planned.explanation.text, file=sys.stderr)
        raise planned.error
    result = jobs.run(planned, controller=args.controller, seed=args.seed,
                      robots=not args.no_robots and not closed, blend=args.blend,
                      speed=args.speed, max_time=args.max_time)
    held = None
    if closed:
        result, held = closed_loop(result, args)
    r, grun, report = result.run, result.robots, result.report
    with atomic_outdir(args.out, command="run", scenario=scen, options=options_of(args)) as tmp:
        write_run_files(result, tmp)
        if grun is not None and not args.no_figures:
            write_run_figures(scen, r, grun, tmp, args)
    out = Path(args.out)
    robots = ""
    if grun is not None:
        dmin = grun.min_robot_distance
        dist = f", min robot distance {dmin:.3f} m" if math.isfinite(dmin) else ""
        robots = (f"; {grun.n_robots} robots ({grun.controller}) inside: "
                  f"{'yes' if grun.robots_inside else 'NO'}{dist}")
    if held is not None:
        robots += (f"; closed loop ({args.kinematics}, pose noise {args.pose_noise:g} m, "
                   f"command delay {args.command_delay}): the rectangle waited {held} ticks")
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
    if grun is not None and not grun.robots_apart:
        raise VerificationError(f"robot discs overlap: min centre distance "
                                f"{grun.min_robot_distance:.4g} m < 2r = {2 * grun.radius:.4g} m"
                                " (see robots.csv)", [])
    return 0 if r.reached_goal else 1


def closed_loop(result: RunResult, args: argparse.Namespace) -> tuple[RunResult, int]:
    """``result`` with its abstraction and robots replaced by the closed loop of
    :class:`corral.runtime.GroupController` on simulated robots (``--kinematics``,
    ``--pose-noise``, ``--command-delay``, ``--seed``), checked like any run, and the number
    of ticks the rectangle waited for its robots."""
    from ..robots import robots_summary
    from ..runtime import GroupController, run_closed_loop, run_outputs
    from ..verify import DEFAULT_MAX_DT, check_trajectory

    scen = result.planned.scenario
    fp = result.feedback
    cfg = fp.config
    try:
        ctrl = GroupController.from_scenario(scen, fp.to_policy(), dt=cfg.sample_dt,
                                             pose_error=args.pose_noise,
                                             command_delay=args.command_delay)
    except ControlError as exc:  # the options do not fit this scenario: bad input (exit 2)
        raise ScenarioError(f"--pose-noise {args.pose_noise:g} m, --command-delay "
                            f"{args.command_delay}: {exc}") from None
    limit = args.max_time if args.max_time is not None else CLOSED_LOOP_TIME * result.max_time
    cl = run_closed_loop(ctrl, dt=cfg.sample_dt, max_time=limit, pose_noise=args.pose_noise,
                         command_delay=args.command_delay, seed=args.seed)
    r, grun = run_outputs(cl, ctrl, blend=cfg.blend)
    report = check_trajectory(scen, r.t, r.states, max_dt=DEFAULT_MAX_DT)
    summary = jobs.build_summary(result.planned, fp, r, report, max_time=limit)
    summary["seed"] = result.seed
    summary.update(robots_summary(grun))
    return dataclasses.replace(result, run=r, robots=grun, report=report, summary=summary,
                               max_time=limit), cl.held
