"""``corral check SCENARIO DIR``: re-verify a run folder with exact geometry.

When the folder has ``robots.csv``, every robot disc is re-checked against the true
rectangle and the summary's robot numbers must match the rows; overlapping discs are reported
as a warning (the method guarantees containment, not spacing).

Exit codes: 0 all checks pass, 2 missing or garbled files, 4 violations (each printed with its
time, state and the obstacle or boundary involved).
"""

from __future__ import annotations

import argparse
import sys

from ..errors import VerificationError
from ..verify import verify_run
from .common import load


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="re-verify a run folder with exact geometry",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("run_dir", metavar="DIR", help="folder written by `corral run`")
    p.add_argument("--max-dt", type=float, default=0.01,
                   help="longest interpolation sub-step, s (default 0.01)")
    p.add_argument("--figure", default=None, metavar="FILE",
                   help="also write a figure (.png, .pdf, .svg) of where and when each "
                        "violation happened, or of the minimum-clearance moment")
    p.set_defaults(func=check)


def check(args: argparse.Namespace) -> int:
    scen = load(args.scenario)
    rep = verify_run(scen, args.run_dir, max_dt=args.max_dt)
    if getattr(args, "figure", None):
        from ..viz.check import write_check_figure

        write_check_figure(scen, args.run_dir, rep, args.figure, max_dt=args.max_dt)
        print(f"corral check: wrote {args.figure}", file=sys.stderr)
    if not rep.ok:
        for v in rep.violations:
            print(f"violation: {v}", file=sys.stderr)
        raise VerificationError(f"{len(rep.violations)} violation(s) in {args.run_dir}",
                                list(rep.violations))
    robots = rep.extra.get("robots")
    for w in robots["warnings"] if robots is not None else ():
        print(f"warning: {w}", file=sys.stderr)
    extra = ""
    if robots is not None:
        dmin = robots["min_robot_distance"]
        extra = (f"; {robots['robots']} robots inside at every sample, min robot distance "
                 f"{'n/a' if dmin is None else f'{dmin:.4f} m'}")
    print(f"corral check: ok: {rep.samples} samples ({rep.dense_samples} dense), min clearance "
          f"{rep.min_clearance:.6f} m, certified >= {rep.certified_min_clearance:.6f} m{extra}")
    return 0
