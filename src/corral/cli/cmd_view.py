"""``corral view SCENARIO DIR``: write ``DIR/view.html``, a self-contained page of the plan and
the run in DIR.

DIR is a folder written by ``corral plan --out DIR`` or ``corral run --out DIR``. The plan is
rebuilt from SCENARIO (``--lazy`` is used by itself when DIR's plan.json says its build was
lazy; ``--cspace FILE`` reuses a ``corral build`` file) and must be the plan in DIR
(same C-space hash, cells and route). A run (``abstraction.csv``) is re-verified as by
``corral check`` and its violations are marked in the page; the page is written either way.
It needs no network: open it by double-click (docs/view.md). DIR must be a complete corral
folder (its manifest.json matches its files); the page is added to that manifest, so that
``corral check DIR`` still accepts the folder.

Exit codes: 0 written, 2 missing or garbled files, a scenario or plan.json that does not match,
a bad --out; 5 the page could not be written (nothing half-written is left).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from ..errors import RunFileError
from ..verify import DEFAULT_MAX_DT
from .cmd_plan import add_build_options, plan_from_args
from .common import load

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="write DIR/view.html: the plan and the run in a browser",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("run_dir", metavar="DIR", help="folder written by `corral plan` or "
                                                  "`corral run`")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="the page to write (default DIR/view.html)")
    p.add_argument("--max-dt", type=float, default=DEFAULT_MAX_DT,
                   help="longest interpolation sub-step of the re-verification, s "
                        f"(default {DEFAULT_MAX_DT})")
    add_build_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..viz.view import read_plan_json, view_payload, write_view_in_folder

    d = Path(args.run_dir)
    if not d.is_dir():
        raise RunFileError("folder not found", source=str(d))
    out = Path(args.out) if args.out is not None else d / "view.html"
    if out.exists() and out.is_dir():
        raise RunFileError("is a folder, expected the page's file name", source=str(out),
                           key="--out")
    if not out.parent.is_dir():
        raise RunFileError("folder not found", source=str(out.parent), key="--out")
    pj = read_plan_json(d)
    scen = load(args.scenario)
    if pj.get("complete") is False and args.cspace is None and not args.lazy:
        log.info("%s: a lazy build; rebuilding lazily", d / "plan.json")
        args.lazy = True
    planned = plan_from_args(scen, args)
    doc = view_payload(planned, d, max_dt=args.max_dt)
    # in DIR the page is added to DIR's manifest; an OSError (disk full ...) is the CLI's
    # exit 5, and nothing is left
    write_view_in_folder(doc, d, out)
    size = out.stat().st_size
    run_doc = doc["run"]
    what = "plan only" if run_doc is None else (
        f"run of {run_doc['samples']} samples, "
        + ("check ok" if run_doc["check"]["ok"]
           else f"{len(run_doc['violations'])} violation(s) marked"))
    print(f"corral view: wrote {out} ({size / 1024:.0f} KiB; {len(planned.cspace.cells)} cells, "
          f"{what})", file=sys.stderr)
    return 0
