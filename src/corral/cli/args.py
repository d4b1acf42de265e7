"""Argument types of the sub-commands: numbers checked where argparse reads them, so a bad
option is a usage error (exit 2) naming the option, never a traceback later."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["count", "seed", "positive_seconds", "positive_number", "add_build_options"]


def count(lo: int, hi: int) -> Callable[[str], int]:
    """An integer in ``[lo, hi]``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text[:40]!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be between {lo:,} and {hi:,}, got {v:,}"
                                             if abs(v) < 10**30 else f"must be between {lo:,} "
                                             f"and {hi:,}")
        return v
    parse.__name__ = "integer"
    return parse


#: A ``numpy.random.Generator`` seed: a non-negative integer below 2**63.
seed = count(0, 2**63 - 1)
seed.__name__ = "seed"


def positive_number(text: str) -> float:
    """A finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text[:40]}")
    return v


positive_number.__name__ = "number"
positive_seconds = positive_number


def add_build_options(p: argparse.ArgumentParser, *, reuse: bool = True) -> None:
    """``--workers``, ``--dask`` and (``reuse``) ``--cspace``: how the C-space is had.

    Here, not in ``cmd_plan`` (which re-exports it): ``corral build`` registers these options
    without importing the planning jobs (corral.jobs, the policy, the controllers)."""
    p.add_argument("--workers", default="auto", metavar="N|auto",
                   help="C-space build: 1 serial; N > 1 N processes in all (this one and a "
                        "local pool of N - 1); 'auto' (default) serial, switching to all CPUs "
                        "when the build proves long")
    p.add_argument("--dask", default=None, metavar="tcp://HOST:PORT",
                   help="build the C-space on this Dask scheduler (needs corral[dask] and corral "
                        "on the workers); overrides --workers")
    if reuse:
        p.add_argument("--cspace", default=None, metavar="FILE",
                       help="use the C-space and graph stored by `corral build` (same workspace "
                            "and abstraction; start, goal and costs may differ): Dijkstra only, "
                            "after the file is re-certified against the scenario")
        p.add_argument("--no-certify", action="store_true",
                       help="with --cspace: trust the file's digest instead of re-certifying "
                            "its cells and exit regions (saves ~0.5-1 s on the paper example; "
                            "only for files you built yourself; docs/certify.md)")
        p.add_argument("--lazy", action="store_true",
                       help="build only the slices and districts a first route needs (fast; "
                            "exact, but the route need not be the cheapest and the feedback "
                            "plan covers the built cells only); ignored with --cspace")
