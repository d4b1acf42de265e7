"""The true rectangle of the abstraction and exact clearance against polygons.

A state is ``(x, y, theta, w, h)``: centre in m, orientation in rad (counter-clockwise from the
world x-axis), full width along the body x-axis and full height along the body y-axis in m.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

__all__ = ["rectangle_corners", "rectangles", "blocked_region", "clearance"]

FloatArray = NDArray[np.float64]

_UNIT = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) / 2.0


def rectangle_corners(states: ArrayLike) -> FloatArray:
    """Corners of the true rectangles, counter-clockwise.

    Parameters
    ----------
    states : (n, 5) or (5,) array_like
        ``(x, y, theta, w, h)``; theta in rad, lengths in m.

    Returns
    -------
    (n, 4, 2) or (4, 2) ndarray, world frame, m.
    """
    S = np.asarray(states, dtype=float)
    single = S.ndim == 1
    S = np.atleast_2d(S)
    c, s = np.cos(S[:, 2]), np.sin(S[:, 2])
    local = _UNIT[None, :, :] * S[:, None, 3:5]  # (n, 4, 2)
    X = S[:, None, 0] + c[:, None] * local[..., 0] - s[:, None] * local[..., 1]
    Y = S[:, None, 1] + s[:, None] * local[..., 0] + c[:, None] * local[..., 1]
    out = np.stack([X, Y], axis=-1)
    return out[0] if single else out


def rectangles(states: ArrayLike) -> NDArray[np.object_]:
    """Shapely polygons of the true rectangles (vectorised)."""
    C = np.atleast_3d(rectangle_corners(np.atleast_2d(states)))
    return shapely.polygons(C)


def blocked_region(boundary: Polygon, obstacles: list[Polygon]) -> BaseGeometry:
    """Everything a rectangle must keep away from: the obstacles and the outside of the boundary.

    The outside is represented by a frame around the boundary, wide enough that no rectangle
    fully outside the boundary can miss it.
    """
    minx, miny, maxx, maxy = boundary.bounds
    pad = 10.0 * max(maxx - minx, maxy - miny)
    frame = shapely.box(minx - pad, miny - pad, maxx + pad, maxy + pad).difference(boundary)
    geom = shapely.union_all([frame, *obstacles])
    shapely.prepare(geom)
    return geom


def clearance(states: ArrayLike, blocked: BaseGeometry) -> FloatArray:
    """Exact distance (m) from each true rectangle to ``blocked``; 0 when they meet.

    Parameters
    ----------
    states : (n, 5) array_like
    blocked : shapely geometry
        From :func:`blocked_region`.

    Returns
    -------
    (n,) ndarray
    """
    R = rectangles(states)
    return np.asarray(shapely.distance(R, blocked), dtype=float)
