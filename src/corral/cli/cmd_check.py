"""``corral check SCENARIO DIR``: re-verify a run folder with exact geometry.

When the folder has ``robots.csv``, every robot disc is re-checked against the true
rectangle and the summary's robot numbers must match the rows; overlapping discs are reported
as a warning (the method guarantees containment, not spacing).

The folder must carry a complete ``manifest.json`` that matches its files (no file stale,
added or missing), and every claim of ``summary.json`` and ``plan.json`` that the files can
re-derive is re-derived (the list, and the claims no file can give, in docs/outputs.md).

Exit codes: 0 all checks pass, 2 missing, garbled, too big or mismatching files (manifest
missing, incomplete or not matching) and bad options (``--max-dt`` not a finite number > 0),
4 violations (each printed with its time, state and the obstacle or boundary involved).
"""

from __future__ import annotations

import argparse
import sys

from ..errors import VerificationError
from ..verify import DEFAULT_MAX_DT, verify_run
from .args import positive_number
from .common import load


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="re-verify a run folder with exact geometry",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("run_dir", metavar="DIR", help="folder written by `corral run`")
    p.add_argument("--max-dt", type=positive_number, default=DEFAULT_MAX_DT,
                   help=f"longest interpolation sub-step, s (finite, > 0; default "
                        f"{DEFAULT_MAX_DT:g}, the run's own check: then the summary's "
                        "clearances must be equal)")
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
    for w in [*rep.extra.get("warnings", ()), *(robots["warnings"] if robots else ())]:
        print(f"warning: {w}", file=sys.stderr)
    if rep.extra.get("unknown"):
        print(f"note: claims corral does not write, not checked: "
              f"{', '.join(rep.extra['unknown'])}", file=sys.stderr)
    if rep.extra.get("unchecked"):
        print(f"note: {len(rep.extra.get('checked', ()))} claims re-derived from the files; "
              f"not re-derivable (not trusted either): {', '.join(rep.extra['unchecked'])}",
              file=sys.stderr)
    extra = ""
    if robots is not None:
        dmin = robots["min_robot_distance"]
        extra = (f"; {robots['robots']} robots inside at every sample, min robot distance "
                 f"{'n/a' if dmin is None else f'{dmin:.4f} m'}")
    print(f"corral check: ok: {rep.samples} samples ({rep.dense_samples} dense), min clearance "
          f"{rep.min_clearance:.6f} m, certified >= {rep.certified_min_clearance:.6f} m{extra}")
    return 0
