"""``corral certify SCENARIO FILE``: prove a policy or C-space file safe for the scenario.

FILE is a policy (``.npz`` or ``.json`` from ``corral export``) or a C-space (``.npz`` from
``corral build``). The C-obstacles are derived again from the scenario, and every cell and exit
region is checked against them with exact geometry (LPs whose answers are proved by their dual
bounds or their witness points), independently of the file's own hash, checksum and counts;
some states per cell are also checked with the true rectangle. What is checked and why it is
exact: docs/certify.md.

Exit codes: 0 every cell and exit region is safe (one line on stdout); 4 not certified (the
first unsafe cell and how many, on stderr; ``-v`` logs every violation); 2 an unreadable file
or scenario.
"""

from __future__ import annotations

import argparse
import logging

from ..certify import DEFAULT_SAMPLES, certify_file, raise_if_unsafe
from ..pipeline import planning_scenario
from .args import count, seed
from .common import load

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("certify", help="prove a policy or C-space file safe for a scenario "
                                       "(exact geometry; exit 4 names the first unsafe cell)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file (its workspace, clearance and "
                                    "abstraction define safe)")
    p.add_argument("file", help="policy .npz/.json (corral export) or C-space .npz "
                                "(corral build)")
    p.add_argument("--samples", type=count(0, 10_000), default=DEFAULT_SAMPLES, metavar="K",
                   help="states per cell checked with the true rectangle (0 skips; default "
                        f"{DEFAULT_SAMPLES})")
    p.add_argument("--seed", type=seed, default=0, help="seed of the sampling (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # with the group's rows, as corral plan/run/export plan (pipeline.planning_scenario)
    scenario = planning_scenario(load(args.scenario))[0]
    report = certify_file(scenario, args.file, samples=args.samples, seed=args.seed)
    raise_if_unsafe(report)
    print(f"corral certify: {report.summary()}")
    return 0
