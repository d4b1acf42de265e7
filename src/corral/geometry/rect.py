"""The true rectangle of the abstraction and exact clearance against polygons.

A state is ``(x, y, theta, w, h)``: centre in m, orientation in rad (counter-clockwise from the
world x-axis), full width along the body x-axis and full height along the body y-axis in m.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

if TYPE_CHECKING:  # pragma: no cover
    from ..tolerance import Tolerance

__all__ = ["rectangle_corners", "rectangles", "blocked_region", "clearance", "penetrates",
           "state_validity_checker"]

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
    # an (n, 4, 2) array of rings gives an array of n polygons; the stubs cannot see the rank
    return cast("NDArray[np.object_]", shapely.polygons(C))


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


def penetrates(states: ArrayLike, blocked: BaseGeometry, depth: float) -> NDArray[np.bool_]:
    """Whether each true rectangle reaches more than ``depth`` (m) into ``blocked``.

    :func:`clearance` is 0 both for a rectangle that touches ``blocked`` and for one that
    overlaps it; this tells them apart: the rectangle shrunk by ``depth`` on every side
    (sides of at least ``depth``) is tested for intersection.

    Parameters
    ----------
    states : (n, 5) array_like
    blocked : shapely geometry
    depth : float
        Tolerated penetration, m (a tolerance's ``feas``).

    Returns
    -------
    (n,) bool ndarray
    """
    S = np.array(np.atleast_2d(states), dtype=float)
    S[:, 3:5] = np.maximum(S[:, 3:5] - 2.0 * depth, depth)
    return np.asarray(shapely.intersects(rectangles(S), blocked), dtype=bool)


class SceneLike(Protocol):
    """What :func:`state_validity_checker` reads of a :class:`corral.scenario.Scenario`
    (``workspace.blocked``, ``.boundary_polygon``, ``.clearance``; ``abstraction.shape_rows()``;
    ``tol``): named structurally, since the scenario layer sits above geometry."""

    @property
    def workspace(self) -> Any: ...

    @property
    def abstraction(self) -> Any: ...

    @property
    def tol(self) -> Tolerance: ...


def state_validity_checker(scenario: SceneLike, *, tol: Tolerance | None = None
                           ) -> Callable[..., Any]:
    """The exact validity test of a state, as a function (e.g. for OMPL's
    ``SpaceInformation.setStateValidityChecker``).

    A state ``(x, y, theta, w, h)`` is valid when its shape satisfies the scenario's shape
    constraints (``Abstraction.shape_rows``), its centre is inside the workspace boundary, and
    its **true** rectangle (not a slice's over-approximation) is at least the workspace
    clearance from every obstacle and from the boundary (exact distance, :func:`clearance`; with
    clearance 0 it may touch but not overlap, :func:`penetrates`): the test corral applies to
    the start and the goal, with the same tolerance ``tol.feas``.

    Parameters
    ----------
    scenario : Scenario
    tol : Tolerance, optional
        Default ``scenario.tol``.

    Returns
    -------
    callable
        ``ok(x, y, theta, w, h) -> bool``; ``ok(state) -> bool`` for a ``(5,)`` sequence;
        ``ok(states) -> (n,) bool ndarray`` for an ``(n, 5)`` array. θ in rad, lengths in m.

    Examples
    --------
    >>> ok = state_validity_checker(scenario)              # doctest: +SKIP
    >>> si.setStateValidityChecker(ob.StateValidityCheckerFn(
    ...     lambda s: ok(s[0], s[1], s[2], s[3], s[4])))  # doctest: +SKIP
    """
    ws, ab = scenario.workspace, scenario.abstraction
    tol = scenario.tol if tol is None else tol
    blocked, boundary = ws.blocked, ws.boundary_polygon
    shapely.prepare(boundary)
    H, K = ab.shape_rows()
    need = ws.clearance - tol.feas

    def valid(S: NDArray[np.float64]) -> NDArray[np.bool_]:
        ok = np.all(np.isfinite(S), axis=1)
        ok &= np.all(S[:, 3:5] @ H.T <= K + tol.feas, axis=1)
        ok[ok] = shapely.intersects_xy(boundary, S[ok, 0], S[ok, 1])
        if ok.any():
            ok[ok] = clearance(S[ok], blocked) >= need
        if need <= 0 and ok.any():
            ok[ok] = ~penetrates(S[ok], blocked, tol.feas)
        return ok

    def check(*state: Any) -> Any:
        S = np.asarray(state if len(state) == 5 else state[0], dtype=float)
        if S.ndim == 1:
            if S.shape != (5,):
                raise ValueError(f"expected (x, y, theta, w, h), got shape {S.shape}")
            return bool(valid(S[None, :])[0])
        if S.ndim != 2 or S.shape[1] != 5:
            raise ValueError(f"expected an (n, 5) array of states, got shape {S.shape}")
        return valid(S)

    return check
