"""Robot-level control laws in the abstraction's normalised local frame.

All laws act on normalised coordinates ``ζ`` (``ℓ = A ζ``, ``A = (w/2 − r, h/2 − r)``, see
:mod:`corral.robots.frame`); the inner box is ``[-1, 1]²`` in these coordinates.

- :func:`formation_targets`: the flexible ``n_c × n_r`` grid (targets ``ξ_j``, fixed in ζ, so
  in ℓ they scale with the shape ``s``);
- :func:`voronoi_centroids`: centroids of the Voronoi cells of the robots clipped to the inner
  box (Euclidean, in ℓ), by mirroring the sites across the four walls (one Qhull call);
- :func:`navigation_field`: the descent direction of a Rimon-Koditschek navigation function on
  the inner box with the box itself as the obstacle.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import Delaunay, QhullError

from ..scenario import CONTROLLERS
from ..tolerance import Tolerance
from .frame import RobotError

__all__ = [
    "CONTROLLERS",
    "grid_shape",
    "grid_cells",
    "default_spread",
    "formation_targets",
    "voronoi_centroids",
    "navigation_kappa",
    "navigation_value",
    "navigation_field",
]

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# the flexible grid


def grid_shape(n: int, aspect: float = 1.0) -> tuple[int, int]:
    """Columns and rows ``(n_c, n_r)`` of the grid for ``n`` robots.

    ``n_c = ceil(sqrt(n · aspect))``, ``n_r = ceil(n / n_c)``: the smallest near-``aspect``
    grid with ``n_c · n_r ≥ n`` (9 robots → 3 × 3, 1000 → 32 × 32).

    Parameters
    ----------
    n : int
        Number of robots, ≥ 1.
    aspect : float
        Desired ``n_c / n_r`` (use the inner box's width/height ratio for long shapes).
    """
    if n < 1:
        raise RobotError(f"need at least one robot, got {n}")
    if not aspect > 0:
        raise RobotError(f"aspect must be positive, got {aspect!r}")
    nc = max(1, min(n, math.ceil(math.sqrt(n * aspect))))
    return nc, math.ceil(n / nc)


def grid_cells(n: int, grid: tuple[int, int]) -> NDArray[np.int64]:
    """``(n, 2)`` integer (column, row) cell of each robot, row-major from the bottom row;
    a partial top row is centred."""
    nc, nr = grid
    if nc < 1 or nr < 1 or nc * nr < n:
        raise RobotError(f"a {nc} x {nr} grid cannot hold {n} robots")
    j = np.arange(n)
    row, col = j // nc, j % nc
    last = n - (nr - 1) * nc  # robots on the top row (1..nc), when it is partial
    if 0 < last < nc:
        top = row == nr - 1
        col = np.where(top, col + (nc - last) // 2, col)
    # rows that are entirely empty (n small for the grid) are not used: shift down
    used_rows = math.ceil(n / nc)
    row = row + (nr - used_rows) // 2
    return np.column_stack([col, row]).astype(np.int64)


def default_spread(controller: str, grid: tuple[int, int]) -> tuple[float, float]:
    """Spread ``λ`` of the grid over the inner box, per axis.

    ``formation``: ``λ = 1``, the grid spans the inner box (outer robots' discs touch the true
    rectangle at equilibrium); then METHOD.md's row ``w ≥ (n_c − 1)·d_min + 2r`` is exact.
    ``navigation``: ``λ = (n − 1)/n``, targets at the centres of an ``n_c × n_r`` tiling of the
    inner box, strictly inside it (a navigation function needs an interior goal).
    """
    if controller == "navigation":
        # a tuple of a 2-item generator: mypy types it tuple[float, ...]
        return tuple((k - 1) / k if k > 1 else 1.0 for k in grid)  # type: ignore[return-value]
    return 1.0, 1.0


def formation_targets(n: int, grid: tuple[int, int],
                      spread: float | tuple[float, float] = 1.0) -> FloatArray:
    """Normalised targets ``ξ_j`` (``(n, 2)``, in ``[-λ, λ]²``) of the flexible grid.

    Column ``i`` of ``n_c`` sits at ``ξ_x = λ_x (−1 + 2 i / (n_c − 1))`` (0 when ``n_c = 1``),
    likewise rows. In the local frame the target is ``g_j(s) = A(s) ξ_j``: the grid stretches
    with the shape, its x-pitch is ``λ_x (w − 2r) / (n_c − 1)``.

    Parameters
    ----------
    n : int
    grid : (int, int)
        ``(n_c, n_r)``.
    spread : float or (float, float)
        ``λ`` in ``(0, 1]`` per axis.
    """
    lam = np.broadcast_to(np.asarray(spread, dtype=float), (2,))
    if np.any(lam <= 0) or np.any(lam > 1):
        raise RobotError(f"spread must be in (0, 1], got {spread!r}")
    cells = grid_cells(n, grid).astype(float)
    k = np.asarray(grid, dtype=float)
    denom = np.where(k > 1, k - 1, 1.0)
    xi = np.where(k > 1, -1.0 + 2.0 * cells / denom, 0.0)
    return xi * lam


# --------------------------------------------------------------------------------------------
# Voronoi coverage


_MIRROR = np.array([[-1.0, 1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, -1.0]])
_SIGN = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def _circumcentres(pts: FloatArray, simp: NDArray[np.intp]) -> FloatArray:
    """Circumcentres of the triangles ``pts[simp]`` (``(m, 3)`` indices), ``(m, 2)``."""
    A, B, C = pts[simp[:, 0]], pts[simp[:, 1]], pts[simp[:, 2]]
    B = B - A
    C = C - A
    d = 2.0 * (B[:, 0] * C[:, 1] - B[:, 1] * C[:, 0])
    b2 = np.sum(B**2, axis=1)
    c2 = np.sum(C**2, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (C[:, 1] * b2 - B[:, 1] * c2) / d
        uy = (B[:, 0] * c2 - C[:, 0] * b2) / d
    return A + np.column_stack([ux, uy])


def _delaunay(pts: FloatArray) -> Delaunay:
    try:
        return Delaunay(pts)
    except QhullError as exc:  # pragma: no cover - degenerate inputs only
        raise RobotError(f"Delaunay triangulation failed: {exc}") from exc


def _walls_reached(P: FloatArray, a: float, b: float) -> NDArray[np.bool_]:
    """``(N, 4)``: does site i's unclipped Voronoi cell (sites only) reach beyond wall
    x = a, x = -a, y = b, y = -b? Hull sites (unbounded cells) reach all four."""
    n = P.shape[0]
    if n < 4:
        return np.ones((n, 4), dtype=bool)
    try:
        tri = Delaunay(P)
    except QhullError:  # collinear sites: be conservative
        return np.ones((n, 4), dtype=bool)
    cc = _circumcentres(P, tri.simplices)
    idx = tri.simplices.ravel()
    hi = np.full((n, 2), -np.inf)
    lo = np.full((n, 2), np.inf)
    np.maximum.at(hi, idx, np.repeat(cc, 3, axis=0))
    np.minimum.at(lo, idx, np.repeat(cc, 3, axis=0))
    out = np.column_stack([hi[:, 0] >= a, lo[:, 0] <= -a, hi[:, 1] >= b, lo[:, 1] <= -b])
    out[np.unique(tri.convex_hull)] = True
    out |= ~np.isfinite(np.column_stack([hi, lo]))  # degenerate triangles: conservative
    return out


def voronoi_centroids(sites: ArrayLike, half: ArrayLike, *,
                      tol: Tolerance) -> tuple[FloatArray, FloatArray]:
    """Centroids and areas of the Voronoi cells of ``sites`` clipped to the box ``|x| ≤ a``,
    ``|y| ≤ b``.

    Sites are mirrored across the walls; in the Voronoi diagram of sites and mirrors the cell
    of a site is exactly its cell clipped to the box (a mirror's bisector with its original is
    the wall, and no mirror is closer to a point of the box than its original). Only sites
    whose unclipped cell reaches beyond a wall need their mirror across it (a mirror ``q'``
    can bound another cell only at wall points of ``q``'s own cell), so a first Delaunay
    triangulation of the sites selects ``O(√N)`` mirrors and a second one of sites + mirrors
    gives the cells. Centroids are accumulated over the triangles (site, Voronoi edge) with
    ``numpy.bincount``: no per-robot Python loop. Cost: two 2-D Qhull calls, ``O(N log N)``.

    Parameters
    ----------
    sites : (N, 2) array_like
        Robot positions in the local frame, m, inside the box.
    half : (2,) array_like
        ``(a, b)``, m, both > 0.
    tol : Tolerance
        Sites are clamped ``tol.min_radius`` inside the walls so that no site coincides with
        its mirror.

    Returns
    -------
    centroids : (N, 2) ndarray
        Local frame, m; inside the box. A site whose cell is empty (a duplicate site) keeps its
        own position.
    areas : (N,) ndarray
        Cell areas, m².
    """
    P = np.asarray(sites, dtype=float)
    a, b = (float(v) for v in np.asarray(half, dtype=float))
    if not (a > 0 and b > 0):
        raise RobotError(f"the inner box is empty (half-extents {a!r}, {b!r})")
    n = P.shape[0]
    ma, mb = min(tol.min_radius, a / 2), min(tol.min_radius, b / 2)
    P = np.column_stack([np.clip(P[:, 0], -a + ma, a - ma), np.clip(P[:, 1], -b + mb, b - mb)])
    need = _walls_reached(P, a, b)
    walls = np.array([a, a, b, b])
    mirrors = [P[need[:, w]] * _MIRROR[w] + 2.0 * walls[w] * _SIGN[w] for w in range(4)]
    pts = np.concatenate([P, *mirrors])
    tri = _delaunay(pts)
    simp = tri.simplices
    cc = _circumcentres(pts, simp)
    area = np.zeros(n)
    moment = np.zeros((n, 2))
    T = np.arange(simp.shape[0])
    for m in range(3):  # the edge of each triangle opposite its vertex m
        nb = tri.neighbors[:, m]
        keep = nb > T  # each Voronoi edge once; hull edges (nb = -1) belong to mirrors only
        c1, c2 = cc[T[keep]], cc[nb[keep]]
        for i in (simp[keep, (m + 1) % 3], simp[keep, (m + 2) % 3]):
            own = i < n
            s = P[i[own]]
            e1, e2 = c1[own] - s, c2[own] - s
            tri_a = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
            cen = (s + c1[own] + c2[own]) / 3.0
            area += np.bincount(i[own], weights=tri_a, minlength=n)
            moment[:, 0] += np.bincount(i[own], weights=tri_a * cen[:, 0], minlength=n)
            moment[:, 1] += np.bincount(i[own], weights=tri_a * cen[:, 1], minlength=n)
    ok = area > 0
    C = P.copy()
    C[ok] = moment[ok] / area[ok, None]
    # centroids of convex cells inside the box are inside it; clamp rounding only
    C[:, 0] = np.clip(C[:, 0], -a, a)
    C[:, 1] = np.clip(C[:, 1], -b, b)
    return C, area


# --------------------------------------------------------------------------------------------
# navigation functions


def _beta(z: FloatArray) -> FloatArray:
    """Obstacle function of the box ``[-1, 1]²``: the product of its four slack terms."""
    return (1.0 - z[..., 0] ** 2) * (1.0 - z[..., 1] ** 2)


def navigation_kappa(xi: ArrayLike, factor: float = 1.5) -> FloatArray:
    """Exponent ``κ_j`` that makes ``φ_j`` a navigation function on the box.

    Critical points of ``φ = γ / (γ^κ + β)^{1/κ}`` other than the goal satisfy
    ``κ β ∇γ = γ ∇β``. Where ``β(ζ) ≤ β(ξ)`` there are none (the superlevel sets of the
    log-concave ``β`` are convex and contain ξ, so ``∇β`` cannot point along ``ζ − ξ``). Where
    ``β(ζ) > β(ξ)`` a critical point has ``‖ζ − ξ‖ = 2κβ/‖∇β‖ > κ β(ξ)/√2`` (``‖∇β‖ ≤ 2√2``),
    which exceeds the box's diameter ``2√2`` once ``κ > 4 / β(ξ)``. Returns
    ``factor · 4 / β(ξ_j)``.

    Parameters
    ----------
    xi : (N, 2) array_like
        Normalised goals, strictly inside ``(-1, 1)²``.
    factor : float
        Safety factor > 1.
    """
    X = np.asarray(xi, dtype=float)
    bx = _beta(X)
    if np.any(bx <= 0):
        raise RobotError("navigation goals must lie strictly inside the inner box")
    if not factor > 1:
        raise RobotError(f"kappa factor must exceed 1, got {factor!r}")
    return factor * 4.0 / bx


def navigation_value(zeta: ArrayLike, xi: ArrayLike, kappa: ArrayLike) -> FloatArray:
    """``φ = γ / (γ^κ + β)^{1/κ}`` with ``γ = ‖ζ − ξ‖²`` (computed in logs; 1 on the walls).

    Returns ``(N,)`` values in ``[0, 1]``.
    """
    Z = np.asarray(zeta, dtype=float)
    X = np.asarray(xi, dtype=float)
    k = np.asarray(kappa, dtype=float)
    g = np.sum((Z - X) ** 2, axis=-1)
    b = np.clip(_beta(Z), 0.0, None)
    with np.errstate(divide="ignore"):
        lg, lb = np.log(g), np.log(b)
        lphi = lg - np.logaddexp(k * lg, lb) / k
    return np.where(g > 0, np.exp(lphi), 0.0)


def navigation_field(zeta: ArrayLike, xi: ArrayLike, kappa: ArrayLike) -> FloatArray:
    """Descent direction of ``φ`` in ζ, scaled so that it is ``≈ −(ζ − ξ)`` near the goal.

    ``∇φ = (γ^κ + β)^{−1−1/κ} (β ∇γ − (γ/κ) ∇β)``; the positive first factor only changes the
    speed along the flow lines, so the field used is
    ``F = −(β ∇γ − (γ/κ) ∇β) / (2 β(ξ))``, free of the overflow-prone ``γ^κ``. Along ``F``
    ``φ`` strictly decreases everywhere except at the goal, and ``φ = 1`` on the walls: the
    open box is invariant.

    Returns ``(N, 2)``, per unit gain (1/s · normalised length).
    """
    Z = np.asarray(zeta, dtype=float)
    X = np.asarray(xi, dtype=float)
    k = np.asarray(kappa, dtype=float)[..., None]
    d = Z - X
    g = np.sum(d**2, axis=-1)[..., None]
    b = _beta(Z)[..., None]
    grad_b = np.stack([-2.0 * Z[..., 0] * (1.0 - Z[..., 1] ** 2),
                       -2.0 * Z[..., 1] * (1.0 - Z[..., 0] ** 2)], axis=-1)
    return -(b * 2.0 * d - (g / k) * grad_b) / (2.0 * _beta(X)[..., None])
