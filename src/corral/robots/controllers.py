"""Robot-level control laws in the abstraction's normalised local frame.

All laws act on normalised coordinates ``ζ`` (``ℓ = A ζ``, ``A = (w/2 − r, h/2 − r)``, see
:mod:`corral.robots.frame`); the inner box is ``[-1, 1]²`` in these coordinates.

- :func:`formation_targets`: the flexible ``n_c × n_r`` grid (targets ``ξ_j``, fixed in ζ, so
  in ℓ they scale with the shape ``s``);
- :func:`voronoi_centroids`: centroids of the Voronoi cells of the robots clipped to the inner
  box (Euclidean, in ℓ), by mirroring the sites across the four walls (one Qhull call);
- :func:`navigation_field`: the descent direction of a Rimon-Koditschek navigation function on
  the inner box with the box itself as the obstacle;
- :func:`safe_step`: the buffered-cell safety filter that keeps discs apart by construction
  (any law's proposed step is projected into the robot's buffered cell in the spacing
  coordinates ``η = σ ζ``, :func:`spacing_scale`), and :func:`jittered_grid`, a spaced start.

NumPy only at import: SciPy (Qhull, the k-d tree) is imported by :func:`voronoi_centroids`,
:func:`spacing_ratio` and :func:`safe_step` when they first run, and :data:`CONTROLLERS` (from
:mod:`corral.scenario`, shapely) on first use.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..tolerance import Tolerance
from .frame import RobotError

if TYPE_CHECKING:
    from scipy.spatial import Delaunay

    from ..scenario import CONTROLLERS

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
    "spacing_scale",
    "spacing_ratio",
    "jittered_grid",
    "safe_step",
    "SPACING_MARGIN",
    "STEP_CAP",
]

FloatArray = NDArray[np.float64]


def __getattr__(name: str) -> Any:
    if name == "CONTROLLERS":  # corral.scenario's, imported on first use (shapely)
        from ..scenario import CONTROLLERS

        return CONTROLLERS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    from scipy.spatial import Delaunay, QhullError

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
    from scipy.spatial import Delaunay, QhullError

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


# --------------------------------------------------------------------------------------------
# spacing by construction: buffered cells in the spacing coordinates (METHOD.md 7)

#: Relative margin μ of the buffered-cell halfplanes (dimensionless, spacing units): a pair
#: at spacing ``d ≥ 1 + μ`` may close in to ``1 + μ``, not to 1, so that rounding in the steps
#: (~1e-16 relative) never takes it below 1. Numerical, not geometric (like
#: :data:`corral.tolerance.REL_FEAS`).
SPACING_MARGIN = 1e-9
#: The halfplanes are shrunk by this much (relative to ``max(1, max |η|)``) and a candidate
#: point is accepted within it: accepted points satisfy the unshrunk rows despite rounding.
PROJECTION_SLACK = 1e-12
#: Largest move of one robot in one :func:`safe_step`, in spacing units (``2r`` at the
#: smallest shape): pairs farther apart than ``1 + 2 STEP_CAP`` cannot meet within a step, so
#: only pairs closer than that get a halfplane (a k-d tree query, ``O(N log N)``).
STEP_CAP = 0.25
#: Halfplanes per robot in :func:`safe_step` (its nearest neighbours within
#: ``1 + 2·STEP_CAP``). At spacing ≥ 1 at most 14 robots fit within 1.5 of one robot (discs of
#: radius ½ in a disc of radius 2, packing density ≤ π/√12), so the cap only binds for robots
#: that are already too close, and bounds the memory (``O(N · MAX_NEIGHBOURS³)``).
MAX_NEIGHBOURS = 24


def spacing_scale(half_min: ArrayLike, radius: float) -> FloatArray:
    """The spacing coordinates' scale ``σ = A_min / (2 r)`` (1/normalised length).

    With ``η = σ ζ`` (per axis), ``‖η_i − η_j‖ ≥ 1`` means ``‖A_min (ζ_i − ζ_j)‖ ≥ 2 r``: discs
    of radius ``r`` apart in the rectangle of the smallest allowed shape, hence in every
    allowed shape, whose inner half-extents are ``A ≥ A_min`` per axis
    (``‖A Δζ‖ ≥ ‖A_min Δζ‖``).

    Parameters
    ----------
    half_min : (2,) array_like
        ``A_min = (w_min/2 − r, h_min/2 − r)``, m, both > 0: the smallest inner half-extents of
        the shapes the robots will see.
    radius : float
        Robot radius r, m.
    """
    Am = np.asarray(half_min, dtype=float).reshape(2)
    if not (np.all(Am > 0) and np.all(np.isfinite(Am))):
        raise RobotError(f"the smallest inner box is empty (half-extents {Am.tolist()})")
    if not radius > 0:
        raise RobotError(f"radius must be positive, got {radius!r}")
    return Am / (2.0 * float(radius))


def spacing_ratio(zeta: ArrayLike, scale: ArrayLike) -> float:
    """Smallest ``‖σ (ζ_i − ζ_j)‖`` over the pairs (``inf`` for one robot): ≥ 1 means the
    discs are apart at every shape with ``A ≥ A_min`` (a k-d tree, ``O(N log N)``)."""
    E = np.asarray(zeta, dtype=float) * np.asarray(scale, dtype=float)
    if E.shape[0] < 2:
        return math.inf
    from scipy.spatial import cKDTree

    d, _ = cKDTree(E).query(E, k=2)
    return float(d[:, 1].min())


def jittered_grid(n: int, grid: tuple[int, int], spread: float | tuple[float, float],
                  scale: ArrayLike, rng: np.random.Generator) -> FloatArray:
    """Random normalised start positions ``ζ₀`` (``(n, 2)``) at spacing ≥ 1 in ``η = σ ζ``.

    Robot j is uniform in the box ``ξ_j + [−j_x, j_x] × [−j_y, j_y]`` around its grid point
    (:func:`formation_targets`), ``j = (p − 1/σ)/2`` per axis with ``p`` the grid's normalised
    pitch (2 for a single column or row): robots of different columns are at least ``1/σ_x``
    apart in ``ζ_x``, of different rows ``1/σ_y`` in ``ζ_y``, so ``‖σ Δζ‖ ≥ 1``. When the grid
    rows do not hold at ``A_min`` (``p < 1/σ``) the jitter is 0 and the robots sit on the grid
    (:func:`spacing_ratio` then says by how much they are too close).
    """
    lam = np.broadcast_to(np.asarray(spread, dtype=float), (2,))
    sig = np.asarray(scale, dtype=float).reshape(2)
    k = np.asarray(grid, dtype=float)
    pitch = np.where(k > 1, 2.0 * lam / np.where(k > 1, k - 1, 1.0), 2.0)
    jit = np.clip((pitch - 1.0 / sig) / 2.0, 0.0, None)
    z = formation_targets(n, grid, spread) + rng.uniform(-1.0, 1.0, size=(n, 2)) * jit
    return np.clip(z, -1.0, 1.0)


def safe_step(zeta: ArrayLike, proposed: ArrayLike, scale: ArrayLike) -> FloatArray:
    """Move robots from ``zeta`` toward ``proposed`` without any two discs meeting.

    The buffered-cell safety filter (docs/robots.md, "Spacing"). In the spacing coordinates
    ``η = σ ζ`` (:func:`spacing_scale`) every pair ``(i, j)`` closer than ``1 + 2·STEP_CAP``
    gets the halfplanes ``(y − η_i)·u ≤ e/2`` for robot i and ``(y − η_j)·(−u) ≤ e/2`` for
    robot j, with ``u = (η_j − η_i)/d``, ``d = ‖η_j − η_i‖`` and
    ``e = max(d − 1 − μ, 0)`` (μ = :data:`SPACING_MARGIN`); each robot's cell is the
    intersection of its halfplanes with the box ``|ζ| ≤ 1``. Robot i moves to the point of
    its cell nearest to its proposal (exact Euclidean projection in η: the nearest feasible
    point among the proposal, its projections on the cell's lines and the lines' pairwise
    intersections), then at most ``STEP_CAP`` from where it was (a robot whose cell is empty
    after the shrink by :data:`PROJECTION_SLACK` stays put).

    Guarantee: the new positions satisfy ``‖η'_i − η'_j‖ ≥ min(d_ij, 1 + μ)`` for the pairs
    with a halfplane (``(η'_j − η'_i)·u ≥ d − e``) and ``≥ d_ij − 2·STEP_CAP ≥ 1`` for the
    others; every robot stays in ``[-1, 1]²``. So spacing ≥ 1 is invariant (and a pair that
    starts closer never gets closer along its line). The rows the group needs make a spaced
    start exist (:func:`jittered_grid`); see docs/robots.md for the proof.

    Parameters
    ----------
    zeta : (N, 2) array_like
        Current normalised positions, in ``[-1, 1]²``.
    proposed : (N, 2) array_like
        Where each robot's law wants it (any law: a Lloyd step, a navigation step, a target).
    scale : (2,) array_like
        ``σ`` of :func:`spacing_scale`.

    Returns
    -------
    (N, 2) ndarray
        New normalised positions.
    """
    Z = np.asarray(zeta, dtype=float)
    Pz = np.asarray(proposed, dtype=float)
    if Z.ndim != 2 or Z.shape[1] != 2 or Pz.shape != Z.shape:
        raise RobotError(f"zeta and proposed must have the same shape (N, 2), got {Z.shape} "
                         f"and {Pz.shape}")
    if not (np.all(np.isfinite(Z)) and np.all(np.isfinite(Pz))):
        raise RobotError("zeta and proposed must be finite")
    sig = np.asarray(scale, dtype=float).reshape(2)
    n = Z.shape[0]
    E, T = Z * sig, np.clip(Pz, -1.0, 1.0) * sig
    shrink = PROJECTION_SLACK * max(1.0, float(np.max(np.abs(E))) if n else 1.0,
                                    float(np.max(sig)))
    # box rows: ±η_x ≤ σ_x, ±η_y ≤ σ_y
    box_n = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    box_g = np.array([sig[0], sig[0], sig[1], sig[1]]) - shrink
    # each robot's neighbours closer than 1 + 2 STEP_CAP (at most MAX_NEIGHBOURS of them)
    kq = min(n, MAX_NEIGHBOURS + 1)
    if n >= 2:
        from scipy.spatial import cKDTree

        d, nb = cKDTree(E).query(E, k=kq, distance_upper_bound=1.0 + 2.0 * STEP_CAP)
        d, nb = d[:, 1:], nb[:, 1:]
        m = int(np.max(np.sum(nb < n, axis=1)))  # drop the columns no robot uses
        d, nb = d[:, :m], nb[:, :m]
    else:
        d, nb = np.zeros((n, 0)), np.zeros((n, 0), dtype=np.intp)
    real = np.concatenate([np.ones((n, 4), dtype=bool), nb < n], axis=1)
    safe_nb = np.where(nb < n, nb, np.arange(n)[:, None])
    D = E[safe_nb] - E[:, None, :]
    dd = np.where(nb < n, d, 1.0)
    # coincident robots (already overlapping) separate along x
    U = np.where((dd > 0)[..., None], D / np.where(dd > 0, dd, 1.0)[..., None], [1.0, 0.0])
    U = np.where((nb < n)[..., None], U, 0.0)
    half_e = np.maximum(dd - 1.0 - SPACING_MARGIN, 0.0) / 2.0
    rhs = np.einsum("nkd,nd->nk", U, E) + half_e - shrink
    rhs = np.where(nb < n, rhs, 1.0)  # padding: 0·y ≤ 1, always true
    G = np.concatenate([np.broadcast_to(box_n, (n, 4, 2)), U], axis=1)
    g = np.concatenate([np.broadcast_to(box_g, (n, 4)), rhs], axis=1)
    out = _project(T, G, g, real, shrink)
    stay = ~np.all(np.isfinite(out), axis=1)
    out[stay] = E[stay]
    # at most STEP_CAP from the current position (the cell is convex and holds η_i)
    mv = out - E
    ln = np.hypot(mv[:, 0], mv[:, 1])
    f = np.where(ln > STEP_CAP, STEP_CAP / np.where(ln > 0, ln, 1.0), 1.0)
    res = (E + mv * f[:, None]) / sig
    return np.clip(res, -1.0, 1.0)


def _project(T: FloatArray, G: FloatArray, g: FloatArray, real: NDArray[np.bool_],
             slack: float) -> FloatArray:
    """Per robot, the point of ``{y : G y ≤ g}`` nearest to ``T`` (``(n, 2)``; NaN where no
    candidate is feasible within ``slack``). Candidates: ``T``, its projections on the rows'
    lines, the pairwise intersections of the lines (the nearest point of a convex polygon is
    one of them)."""
    n, K = g.shape
    out = np.array(T, dtype=float)
    viol = np.einsum("nkd,nd->nk", G, T) - g
    bad = np.flatnonzero(np.any(viol > slack, axis=1))  # only these need the candidates
    if bad.size == 0:
        return out
    T, G, g, real, viol = T[bad], G[bad], g[bad], real[bad], viol[bad]
    n = bad.size
    on_line = T[:, None, :] - viol[..., None] * G  # unit normals (padding: G = 0, no move)
    ka, kb = np.triu_indices(K, 1)
    Ga, Gb = G[:, ka], G[:, kb]
    det = Ga[..., 0] * Gb[..., 1] - Ga[..., 1] * Gb[..., 0]
    ok = real[:, ka] & real[:, kb] & (np.abs(det) > slack)
    sd = np.where(ok, det, 1.0)
    ga, gb = g[:, ka], g[:, kb]
    vx = (ga * Gb[..., 1] - gb * Ga[..., 1]) / sd
    vy = (Ga[..., 0] * gb - Gb[..., 0] * ga) / sd
    verts = np.stack([vx, vy], axis=-1)
    cand = np.concatenate([T[:, None, :], on_line, verts], axis=1)
    valid = np.concatenate([np.ones((n, 1), bool), real, ok], axis=1)
    feas = np.all(np.einsum("nkd,ncd->nck", G, cand) <= g[:, None, :] + slack, axis=2) & valid
    dist = np.sum((cand - T[:, None, :]) ** 2, axis=2)
    dist = np.where(feas, dist, np.inf)
    best = np.argmin(dist, axis=1)
    sel = cand[np.arange(n), best]
    sel[~np.isfinite(dist[np.arange(n), best])] = np.nan
    out[bad] = sel
    return out
