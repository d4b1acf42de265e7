"""``corral plan SCENARIO --out DIR``: build the C-space, the graph and the feedback plan."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from .. import jobs
from ..control import control_config
from ..cspace.parallel import make_executor
from ..jobs import PlanResult
from ..limits import DEFAULT_LIMITS
from ..pipeline import Planned
from ..scenario import Scenario
from .args import add_build_options, count, seed
from .common import atomic_outdir, load, options_of, progress_bar, write_json

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="build the C-space and plan; write plan.json and figures",
                       description=__doc__)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True,
                   help="output folder (created, or an earlier corral folder replaced whole)")
    add_plan_options(p)
    p.set_defaults(func=run)


def plan_result_from_args(scenario: Scenario, args: argparse.Namespace, *,
                          coverage_samples: int = 0, seed: int = 0,
                          explain: bool = True) -> PlanResult:
    """:func:`corral.jobs.plan` with the options of :func:`add_build_options` and a progress
    bar."""
    cspace_file = getattr(args, "cspace", None)
    executor = make_executor(args.workers, args.dask)
    update, close = progress_bar("C-space", enabled=not args.quiet and cspace_file is None)
    try:
        return jobs.plan(scenario, progress=update, cspace_file=cspace_file, executor=executor,
                         lazy=getattr(args, "lazy", False),
                         certify=not getattr(args, "no_certify", False),
                         coverage_samples=coverage_samples, seed=seed, explain=explain,
                         controller=getattr(args, "controller", None))
    finally:
        close()


def plan_from_args(scenario: Scenario, args: argparse.Namespace) -> Planned:
    """:func:`corral.pipeline.plan_scenario` with the options of :func:`add_build_options` and
    a progress bar."""
    return plan_result_from_args(scenario, args, explain=False).planned


def add_plan_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that plans."""
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of the coverage sampling (numpy Generator; default 0)")
    p.add_argument("--coverage-samples", type=count(0, DEFAULT_LIMITS.max_coverage_samples),
                   default=2000, metavar="N",
                   help="truly-free states sampled to measure coverage (0: skip; default 2000)")
    p.add_argument("--no-figures", action="store_true", help="write plan.json only")
    add_build_options(p)


def plan_with_outputs(args: argparse.Namespace, out: Path,
                      scenario: Scenario | None = None) -> tuple[Planned, dict]:
    """Load (unless given), plan, write plan.json and figures into ``out``; return the result
    and summary."""
    scenario = load(args.scenario) if scenario is None else scenario
    result = plan_result_from_args(scenario, args, coverage_samples=args.coverage_samples,
                                   seed=args.seed)
    write_json(out / "plan.json", result.plan_json)
    if not args.no_figures:
        write_plan_figures(result.planned, out)
        if result.explanation is not None:
            write_explanation_figure(result.explanation, result.planned, out)
    return result.planned, result.plan_json


def write_plan_figures(planned: Planned, out: Path) -> list[Path]:
    """Figs. 2a, 3a, 3b and the route, as PNG files in ``out``."""
    from ..viz.scene import (
        figure_of,
        new_axes,
        plot_cobstacles,
        plot_route,
        plot_slice_overlay,
        plot_workspace,
    )

    sc, cs = planned.scenario, planned.cspace
    k = cs.slices_of(sc.start.theta)[-1]
    w, h = sc.start.w, sc.start.h
    files = []
    for name, draw in [
        ("workspace.png", lambda ax: plot_workspace(sc, cs.districts, ax)),
        ("cobstacles.png", lambda ax: plot_cobstacles(cs, sc, k, w, h, ax)),
        ("slices_overlay.png", lambda ax: plot_slice_overlay(cs, sc, k, w, h, ax)),
        ("route.png", lambda ax: plot_route(planned, ax)),
    ]:
        ax = new_axes()
        draw(ax)
        figure_of(ax).savefig(out / name, dpi=120)
        files.append(out / name)
    return files


def write_explanation_figure(explanation, planned: Planned, out: Path) -> Path:
    """``no_path.png``: why there is no path."""
    from ..viz.explain import plot_explanation
    from ..viz.scene import figure_of, new_axes

    ax = new_axes()
    plot_explanation(explanation, planned, ax)
    figure_of(ax).savefig(out / "no_path.png", dpi=120)
    return out / "no_path.png"


def run(args: argparse.Namespace) -> int:
    scenario = load(args.scenario)
    control_config(scenario)  # says when the group's speed limits tighten [control] speed
    with atomic_outdir(args.out, command="plan", scenario=scenario,
                       options=options_of(args)) as tmp:
        planned, summary = plan_with_outputs(args, tmp, scenario)
    log.info("wrote %s", args.out)
    if planned.layout is not None:
        print(f"group: {planned.layout.describe()}")
    if planned.plan is None:
        assert planned.error is not None
        if "explanation" in summary:
            print(summary["explanation"]["text"])
        raise planned.error
    lazy = summary.get("lazy")
    print(f"plan: {summary['cells']} cells, {summary['edges']} edges, route of "
          f"{len(summary['path'])} cells, cost {summary['cost']:g}, "
          + (f"built in {summary['build_seconds']:.2f} s" if planned.cspace_file is None
             else f"C-space and graph from {planned.cspace_file}")
          + (f" (lazy: {lazy['tasks_built']} of {lazy['tasks_total']} slice-district tasks; "
             "the route need not be the cheapest)" if lazy and not summary["complete"]
             else "")
          + f", planned in {planned.seconds:.3f} s; wrote {args.out}")
    return 0
