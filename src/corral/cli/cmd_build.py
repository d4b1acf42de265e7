"""``corral build SCENARIO --out cspace.npz``: build the C-space and its graph once, to reuse.

The C-space and the cell graph depend only on the workspace and the abstraction; the file
(format in :mod:`corral.planning.store`) records the scenario's ``cspace_hash``, and
``corral plan/run --cspace FILE`` answers another start, goal or costs with Dijkstra alone.
The file is refused (exit 2) when it was built for another workspace or abstraction, by
another format version, or is damaged. ``--workers N`` means N processes in all (this one and
a pool of N - 1); the file is written uncompressed unless ``--compress`` is given.
"""

from __future__ import annotations

import argparse
import logging
import time

from ..cspace import build_cspace
from ..cspace.parallel import make_executor
from ..pipeline import planning_scenario
from ..planning import build_graph
from ..planning.store import check_output_path, save_graph
from .args import add_build_options
from .common import load, progress_bar

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("build", help="build the C-space and graph once; save them for --cspace",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file (its start, goal and costs are unused)")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="output file, e.g. cspace.npz (replaced atomically)")
    p.add_argument("--compress", action="store_true",
                   help="deflate the file (zlib level 1): ~8x smaller, ~0.4 s longer on a city "
                        "map (benchmarks/data/berlin_81x65.toml: 9.7 MB instead of 78 MB); "
                        "either kind is read by --cspace")
    add_build_options(p, reuse=False)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_output_path(args.out)  # before the build: a folder in the way is exit 2 at once
    # with the group's rows, as corral plan/run plan (corral.pipeline.planning_scenario)
    scenario = planning_scenario(load(args.scenario))[0]
    executor = make_executor(args.workers, args.dask)
    t0 = time.perf_counter()
    update, close = progress_bar("C-space", enabled=not args.quiet)
    try:
        cs = build_cspace(scenario, progress=update, executor=executor)
    finally:
        close()
    graph = build_graph(cs, executor=executor)
    path = save_graph(args.out, graph, compress=args.compress)
    print(f"build: {len(cs.cells)} cells, {len(graph.edges)} edges "
          f"(C-space {cs.build_seconds:.2f} s on {executor.description}, graph "
          f"{graph.build_seconds:.2f} s; {time.perf_counter() - t0:.2f} s in all); "
          f"cspace_hash {cs.cspace_hash[:12]}…; wrote {path}")
    return 0
