"""Geometry core: H-polytopes and 2-D polygon helpers, plain functions on arrays."""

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
