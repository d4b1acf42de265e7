"""H-polytopes ``{z : A z <= b}`` as plain functions on arrays, and the :class:`Polytope` value.

This is the bottom layer of corral: it imports nothing from the rest of the package except the
tolerance object and the errors. Linear programmes are solved with SciPy's HiGHS; vertices are
enumerated with Qhull (``scipy.spatial.HalfspaceIntersection``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from ..errors import GeometryError
from ..tolerance import DEFAULT_TOL, Tolerance

__all__ = [
    "Polytope",
    "normalize_rows",
    "chebyshev_ball",
    "chebyshev_ball_in_hyperplane",
    "contains",
    "vertices",
    "readonly",
]

FloatArray = NDArray[np.float64]


def readonly(x: ArrayLike, dtype: type = np.float64) -> NDArray:
    """Return a C-contiguous copy of ``x`` that cannot be written to."""
    a = np.array(x, dtype=dtype, copy=True, order="C")
    a.setflags(write=False)
    return a


def normalize_rows(
    A: ArrayLike, b: ArrayLike, *, tol: Tolerance = DEFAULT_TOL
) -> tuple[FloatArray, FloatArray]:
    """Scale each row of ``A z <= b`` to a unit normal; drop rows with a zero normal.

    Parameters
    ----------
    A : (m, d) array_like
    b : (m,) array_like
    tol : Tolerance

    Returns
    -------
    A, b : ndarray
        Rows with ``||a_i|| = 1``.

    Raises
    ------
    GeometryError
        When a zero row has ``b_i < 0`` (the set is empty for a reason no geometry explains).
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    n = np.linalg.norm(A, axis=1)
    zero = n <= tol.match
    if np.any(b[zero] < -tol.feas):
        raise GeometryError("a constraint 0 <= b with b < 0 makes the polytope empty")
    keep = ~zero
    return A[keep] / n[keep, None], b[keep] / n[keep]


def chebyshev_ball(
    A: ArrayLike,
    b: ArrayLike,
    *,
    A_eq: ArrayLike | None = None,
    b_eq: ArrayLike | None = None,
    radius_cap: float | None = None,
) -> tuple[FloatArray | None, float]:
    """Largest ball inside ``{A z <= b}`` (optionally inside the affine set ``A_eq z = b_eq``).

    Parameters
    ----------
    A : (m, d) array_like
        Rows need not be normalised.
    b : (m,) array_like
    A_eq, b_eq : array_like, optional
        Equality constraints; the ball is then measured inside that affine set, so each
        inequality's normal is projected onto it first.
    radius_cap : float, optional
        Upper bound on the radius, to keep unbounded sets finite.

    Returns
    -------
    center : (d,) ndarray or None
        ``None`` when the set is empty.
    radius : float
        ``-inf`` when empty; may be 0 for lower-dimensional sets.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    m, d = A.shape
    if A_eq is not None:
        E = np.atleast_2d(np.asarray(A_eq, dtype=float))
        # project the normals onto the affine set's direction space
        Q, _ = np.linalg.qr(E.T)
        proj = A - (A @ Q) @ Q.T
        norms = np.linalg.norm(proj, axis=1)
        beq = np.atleast_1d(np.asarray(b_eq, dtype=float))
        Aeq = np.hstack([E, np.zeros((E.shape[0], 1))])
    else:
        norms = np.linalg.norm(A, axis=1)
        Aeq = None
        beq = None
    c = np.zeros(d + 1)
    c[-1] = -1.0
    Aub = np.hstack([A, norms[:, None]])
    bounds = [(None, None)] * d + [(0.0, radius_cap)]
    # HiGHS' default (dual simplex with presolve) can end with "model status unknown" on
    # nearly degenerate inputs; the interior-point solver and presolve-free simplex are tried
    # before giving up.
    for method, opts in (("highs", {}), ("highs-ipm", {}), ("highs-ds", {"presolve": False})):
        res = linprog(c, A_ub=Aub, b_ub=b, A_eq=Aeq, b_eq=beq, bounds=bounds, method=method,
                      options=opts)
        if res.status in (0, 2, 3):
            break
    if res.status == 2:  # infeasible
        return None, -np.inf
    if res.status == 3:  # unbounded: only possible without a cap
        raise GeometryError("unbounded polytope: give radius_cap or add bounding rows")
    if res.status != 0:
        raise GeometryError(f"linear programme failed: {res.message}")
    return res.x[:d].copy(), float(res.x[d])


def chebyshev_ball_in_hyperplane(
    A: ArrayLike, b: ArrayLike, a: ArrayLike, beta: float
) -> tuple[FloatArray | None, float]:
    """Largest ball of ``{A z <= b, a . z = beta}`` measured inside the hyperplane.

    A thin wrapper of :func:`chebyshev_ball`; see there.
    """
    return chebyshev_ball(A, b, A_eq=np.atleast_2d(a), b_eq=[beta])


def contains(
    A: ArrayLike, b: ArrayLike, Z: ArrayLike, *, tol: Tolerance = DEFAULT_TOL
) -> NDArray[np.bool_]:
    """Which points of ``Z`` satisfy ``A z <= b + tol.feas`` (rows assumed unit-normal).

    Parameters
    ----------
    A : (m, d) array_like
    b : (m,) array_like
    Z : (n, d) or (d,) array_like

    Returns
    -------
    (n,) bool ndarray, or a bool for a single point.
    """
    Z = np.asarray(Z, dtype=float)
    single = Z.ndim == 1
    Z2 = np.atleast_2d(Z)
    ok = np.all(Z2 @ np.asarray(A, float).T <= np.asarray(b, float) + tol.feas, axis=1)
    return bool(ok[0]) if single else ok


def vertices(A: ArrayLike, b: ArrayLike, interior: ArrayLike) -> FloatArray:
    """Vertices of the bounded, full-dimensional polytope ``{A z <= b}``.

    Parameters
    ----------
    A, b : array_like
    interior : (d,) array_like
        A point strictly inside (e.g. the Chebyshev centre).

    Returns
    -------
    (k, d) ndarray
        The vertices, duplicates removed, in a deterministic (lexicographic) order.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    hs = np.hstack([A, -b[:, None]])
    try:
        hi = HalfspaceIntersection(hs, np.asarray(interior, dtype=float))
    except QhullError as exc:  # pragma: no cover - reported, not expected
        raise GeometryError(f"vertex enumeration failed: {exc}") from exc
    V = hi.intersections
    V = V[np.all(np.isfinite(V), axis=1)]
    # Qhull reports one intersection per facet of the dual hull; a degenerate vertex (more
    # than d facets through it) appears several times: merge them.
    scale = max(1.0, float(np.max(np.abs(V)))) if len(V) else 1.0
    key = np.round(V / (scale * 1e-10)).astype(np.int64)
    _, idx = np.unique(key, axis=0, return_index=True)
    V = V[np.sort(idx)]
    order = np.lexsort(V.T[::-1])
    return V[order]


@dataclass(frozen=True, eq=False)
class Polytope:
    """A bounded H-polytope ``{z in R^d : A z <= b}`` with unit-normal rows.

    Immutable: ``A`` and ``b`` are read-only arrays; derived data (Chebyshev ball, vertices,
    bounding box) are computed once, on first use.

    Parameters
    ----------
    A : (m, d) array_like
    b : (m,) array_like
    normalize : bool
        Scale rows to unit normals (default True).
    """

    A: FloatArray
    b: FloatArray

    def __init__(self, A: ArrayLike, b: ArrayLike, *, normalize: bool = True):
        A = np.atleast_2d(np.asarray(A, dtype=float))
        b = np.atleast_1d(np.asarray(b, dtype=float))
        if A.shape[0] != b.shape[0]:
            raise ValueError(f"A has {A.shape[0]} rows but b has {b.shape[0]}")
        if normalize:
            A, b = normalize_rows(A, b)
        object.__setattr__(self, "A", readonly(A))
        object.__setattr__(self, "b", readonly(b))

    @property
    def dim(self) -> int:
        """Ambient dimension d."""
        return int(self.A.shape[1])

    @cached_property
    def _ball(self) -> tuple[FloatArray | None, float]:
        c, r = chebyshev_ball(self.A, self.b)
        return (None if c is None else readonly(c)), r

    @property
    def center(self) -> FloatArray | None:
        """Chebyshev centre (``None`` when empty)."""
        return self._ball[0]

    @property
    def radius(self) -> float:
        """Chebyshev radius (``-inf`` when empty)."""
        return self._ball[1]

    def is_full_dim(self, tol: Tolerance = DEFAULT_TOL) -> bool:
        """True when the polytope contains a ball of radius ``tol.min_radius``."""
        return self.radius > tol.min_radius

    @cached_property
    def vertices(self) -> FloatArray:
        """Vertices (k, d), lexicographic order; requires a full-dimensional polytope."""
        if self.center is None or self.radius <= 0:
            raise GeometryError("vertices of an empty or lower-dimensional polytope")
        return readonly(vertices(self.A, self.b, self.center))

    @cached_property
    def bbox(self) -> FloatArray:
        """Axis-aligned bounding box, shape (2, d): ``[lower, upper]``."""
        V = self.vertices
        return readonly(np.vstack([V.min(axis=0), V.max(axis=0)]))

    @cached_property
    def volume(self) -> float:
        """d-dimensional volume (Qhull)."""
        return float(ConvexHull(self.vertices).volume)

    def contains(self, Z: ArrayLike, *, tol: Tolerance = DEFAULT_TOL) -> NDArray[np.bool_]:
        """Membership of points ``Z`` (n, d) or one point (d,); see :func:`contains`."""
        return contains(self.A, self.b, Z, tol=tol)

    def intersect(self, other: Polytope) -> Polytope:
        """The intersection, as the stacked rows (no redundancy removal)."""
        return Polytope(np.vstack([self.A, other.A]), np.concatenate([self.b, other.b]),
                        normalize=False)

    def __repr__(self) -> str:
        return f"Polytope(dim={self.dim}, rows={self.A.shape[0]})"
