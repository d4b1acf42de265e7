"""``corral show SCENARIO --out DIR``: a quick picture of the scene before any planning."""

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
    from ..viz.scene import new_axes, plot_workspace

    sc = load(args.scenario)
    ws = sc.workspace
    districts = scenario_districts(sc)
    with atomic_outdir(args.out) as tmp:
        ax = new_axes()
        plot_workspace(sc, districts, ax, convex_pieces=True,
                       title=f"{sc.name}: {len(ws.obstacles)} obstacles → "
                             f"{len(ws.convex_obstacles)} convex pieces, "
                             f"{len(districts)} districts")
        ax.figure.savefig(tmp / "scene.png", dpi=120)
    print(f"show: wrote {args.out}/scene.png")
    return 0
