"""C-space construction: θ-slices, C-obstacle rows, districts and convex cells."""

from .build import Cell, CSpace, box_reach, build_cspace
from .rows import cobstacle_rows, district_rows, shape_rows4, workspace_rows
from .slices import Slice, make_slices, wrap_angle

__all__ = [
    "Cell",
    "CSpace",
    "Slice",
    "box_reach",
    "build_cspace",
    "cobstacle_rows",
    "district_rows",
    "make_slices",
    "shape_rows4",
    "workspace_rows",
    "wrap_angle",
]
