"""``corral show SCENARIO --out DIR``: a quick picture of the scene before any planning.

Also prints the shape rows the group needs (``corral.robots.group_requirement``: grid or
coverage case, spacing 2 r) and warns when the scenario's rows allow a shape too small for it.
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
    """The group's minimum shape rows, and what in the scenario's rows violates them."""
    from ..robots import check_group_fits, group_requirement

    g = sc.group
    req = group_requirement(g, abstraction=sc.abstraction)
    grid = f", grid {req.grid[0]} x {req.grid[1]}" if req.grid else ""
    lines = [f"group: {g.robots} robots, radius {g.radius:g} m, {g.controller}{grid}, spacing "
             f"{req.d_min:g} m needs w >= {req.width_min:.4g}, h >= {req.height_min:.4g}, "
             f"w + h >= {req.w_plus_h_min:.4g}"
             + (f", inner area >= {req.inner_area_min:.4g} m²" if req.inner_area_min else "")]
    lines += [f"warning: {p}" for p in check_group_fits(sc.abstraction, g, tol=sc.tol)]
    return lines
