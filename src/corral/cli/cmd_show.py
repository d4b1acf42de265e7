"""``corral show SCENARIO --out DIR``: a quick picture of the scene before any planning.

Also prints the group's grid, the shape rows it needs (spacing 2 r at every shape,
``corral.robots.group_layout``) and the rows the planner will use: the scenario's intersected
with the group's, saying when they were tightened.
"""

from __future__ import annotations

import argparse

from .common import atomic_outdir, load


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("show", help="draw workspace, converted obstacles, districts, start, goal",
                       description=__doc__)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..cspace.build import scenario_districts
    from ..viz.scene import figure_of, new_axes, plot_workspace

    sc = load(args.scenario)
    ws = sc.workspace
    districts = scenario_districts(sc)
    with atomic_outdir(args.out, command="show", scenario=sc) as tmp:
        ax = new_axes()
        plot_workspace(sc, districts, ax, convex_pieces=True,
                       title=f"{sc.name}: {len(ws.obstacles)} obstacles → "
                             f"{len(ws.convex_obstacles)} convex pieces, "
                             f"{len(districts)} districts")
        figure_of(ax).savefig(tmp / "scene.png", dpi=120)
    print(f"show: wrote {args.out}/scene.png")
    for line in group_rows_report(sc):
        print(line)
    return 0


def group_rows_report(sc) -> list[str]:
    """The group's grid and the shape rows the planner will use (the scenario's intersected
    with the group's, :func:`corral.pipeline.planning_scenario`), and whether they were
    tightened."""
    from ..pipeline import planning_scenario

    _, layout = planning_scenario(sc)
    if layout is None:
        return ["group: no [group] table: the abstraction is planned alone (the default group's "
                "rows are not added)"]
    req = layout.requirement
    point = (f" (controlled point ε ahead: r + ε = {layout.radius:g} m)"
             if layout.radius != sc.group.radius else "")
    return [f"group: {sc.group.robots} robots, radius {sc.group.radius:g} m{point}, "
            f"{layout.controller}, grid {layout.grid[0]} x {layout.grid[1]}: spacing "
            f"{req.d_min:g} m at every shape needs w >= {req.width_min:.4g}, "
            f"h >= {req.height_min:.4g}",
            ("rows: the group's rows tightened the scenario's (" + layout.added_text()
             + "); planning with " if layout.tightened else "rows: planning with the "
             "scenario's own rows, ") + layout.rows_text()]
