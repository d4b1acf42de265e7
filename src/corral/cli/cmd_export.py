"""``corral export SCENARIO --out policy.json|policy.npz``: write the portable feedback policy.

Plans the scenario (or reuses ``--cspace FILE`` from ``corral build``), builds the feedback
fields (as ``corral run``) and writes them with the cells (H-representation), exit regions,
successors, field parameters and the scenario hash (schema in docs/policy.md). The file is
written atomically. Read it with ``corral.load_policy(path)``; ``.velocity(state)`` gives the
in-memory plan's answer.
Exit codes: 0 success, 2 bad input, 3 no path.
"""

from __future__ import annotations

import argparse
import logging
import sys

from ..control import build_feedback, control_config, policy_from_feedback
from ..policy import SCHEMA_VERSION, check_output_path, export_policy, policy_format
from .args import positive_number
from .cmd_plan import add_build_options, plan_from_args
from .common import load

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write the feedback policy to a portable file",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True, help="policy file: *.json or *.npz")
    p.add_argument("--format", choices=("json", "npz"), default=None,
                   help="file format (default: from the --out suffix)")
    p.add_argument("--speed", type=positive_number, default=None,
                   help="speed limit, m/s (default: [control] speed)")
    add_build_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    policy_format(args.out, args.format)  # a wrong suffix fails before planning
    check_output_path(args.out)  # and so does a folder in the way
    scen = load(args.scenario)
    cfg = control_config(scen, speed=args.speed)
    planned = plan_from_args(scen, args)
    if planned.plan is None:
        assert planned.error is not None
        raise planned.error
    fp = build_feedback(planned.plan, cfg)
    pol = policy_from_feedback(fp, name=scen.name)
    path = export_policy(pol, args.out, format=args.format)
    n = int((pol.field_kind != 0).sum())
    print(f"corral export: wrote {path} (schema {SCHEMA_VERSION}, {pol.num_cells} cells, "
          f"{n} with a field, {path.stat().st_size / 1024:.0f} KiB, scenario hash "
          f"{pol.scenario_hash[:12]})"
          + ("; --lazy: only the cells of the slices and districts its route needed"
             if not planned.cspace.complete else ""), file=sys.stderr)
    return 0
