"""Argument types of the sub-commands: numbers checked where argparse reads them, so a bad
option is a usage error (exit 2) naming the option, never a traceback later."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["count", "seed", "positive_seconds", "positive_number"]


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
