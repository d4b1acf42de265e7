"""Geometry core: H-polytopes and 2-D polygon helpers, plain functions on arrays.

The names below come from :mod:`corral.geometry.hpoly` on first use, so that importing
:mod:`corral.geometry.angles` (NumPy only, used by :mod:`corral.policy` on a robot) does not
pull in SciPy and HiGHS.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .hpoly import (
        Polytope,
        chebyshev_ball,
        chebyshev_ball_in_hyperplane,
        contains,
        normalize_rows,
        readonly,
        vertices,
    )

__all__ = [
    "Polytope",
    "chebyshev_ball",
    "chebyshev_ball_in_hyperplane",
    "contains",
    "normalize_rows",
    "readonly",
    "vertices",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from . import hpoly

        return getattr(hpoly, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
