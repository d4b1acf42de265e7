"""H-polytopes ``{z : A z <= b}`` as plain functions on arrays, and the :class:`Polytope` value.

This is the bottom layer of corral: it imports nothing from the rest of the package except the
tolerance object and the errors. Linear programmes are solved with HiGHS through its own Python
binding ``highspy`` (the small LPs here cost ~0.15 ms each that way, against ~2.4 ms through
``scipy.optimize.linprog``, whose input checking dominates), with SciPy's ``linprog`` as the
fallback; vertices are enumerated with Qhull (``scipy.spatial.HalfspaceIntersection``).
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import highspy
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import GeometryError
from ..tolerance import DEFAULT_TOL, Tolerance

__all__ = [
    "Polytope",
    "normalize_rows",
    "chebyshev_ball",
    "chebyshev_ball_in_hyperplane",
    "chebyshev_balls",
    "chebyshev_balls_stacked",
    "contains",
    "vertices",
    "readonly",
    "lp_counts",
    "count_lps",
]

FloatArray = NDArray[np.float64]


def readonly(x: ArrayLike, dtype: type = np.float64) -> NDArray:
    """Return a C-contiguous copy of ``x`` that cannot be written to."""
    a: NDArray = np.array(x, dtype=dtype, copy=True, order="C")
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
    Aub = np.hstack([A, norms[:, None]])
    x, status = _highs_ball(Aub, b, Aeq, beq, radius_cap)
    if status == "failed":
        x, status = _linprog_ball(Aub, b, Aeq, beq, radius_cap)
    if status == "infeasible":
        return None, -np.inf
    if status == "unbounded":  # only possible without a cap
        raise GeometryError("unbounded polytope: give radius_cap or add bounding rows")
    assert x is not None  # "optimal": both solvers return their point with that status
    return x[:d].copy(), float(x[d])


#: How many linear programmes were solved, by solver ("highs", "linprog"); read by the
#: benchmarks (``lp_counts()``), per process.
_LP_COUNTS: Counter = Counter()
#: Grid (relative to ``max(1, max |coordinate|)``, dimensionless) on which the vertices
#: Qhull reports are rounded to merge duplicates of a degenerate vertex and to order them
#: independently of the last bits. Numerical: a fraction of the coordinates' magnitude.
VERTEX_MERGE_REL = 1e-10
_LOCAL = threading.local()
_INF = highspy.kHighsInf
_MS = highspy.HighsModelStatus


def count_lps(kind: str, n: int) -> None:
    """Add ``n`` to the count of ``kind`` in :func:`lp_counts` (for compiled callers that
    solve their LPs with :mod:`corral.geometry.smalllp` directly)."""
    _LP_COUNTS[kind] += n


def lp_counts(reset: bool = False) -> dict[str, int]:
    """Number of LPs solved in this process so far, by solver; ``reset`` zeroes the counts."""
    out = dict(_LP_COUNTS)
    if reset:
        _LP_COUNTS.clear()
    return out


def _highs():
    """This thread's HiGHS instance (one per thread: a Highs object is not thread-safe).

    ``highspy._Highs`` (exported in ``highspy.__all__``) is the plain binding; the ``Highs``
    subclass prints a banner on stdout when constructed and installs callbacks we do not use.
    """
    h = getattr(_LOCAL, "highs", None)
    if h is None:
        h = highspy._Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("threads", 1)
        _LOCAL.highs = h
    return h


def _highs_ball(Aub: FloatArray, b: FloatArray, Aeq: FloatArray | None, beq: FloatArray | None,
                radius_cap: float | None) -> tuple[FloatArray | None, str]:
    """Maximise the last variable of ``{Aub x <= b, Aeq x = beq, x[-1] in [0, cap]}`` in HiGHS.

    Presolve is off first (for LPs this small it costs more than the solve); HiGHS' dual
    simplex can end with an undecided status on nearly degenerate inputs, so presolve and
    then the interior-point solver are tried before reporting ``"failed"``.
    """
    m, n = Aub.shape
    if Aeq is not None:
        M = np.vstack([Aub, Aeq])
        lo = np.concatenate([np.full(m, -_INF), beq])
        up = np.concatenate([b, beq])
    else:
        M, lo, up = Aub, np.full(m, -_INF), np.asarray(b, float)
    M = np.ascontiguousarray(M, dtype=float)
    rows = M.shape[0]
    cost = np.zeros(n)
    cost[-1] = -1.0
    clo = np.full(n, -_INF)
    clo[-1] = 0.0
    cup = np.full(n, _INF)
    cup[-1] = _INF if radius_cap is None else float(radius_cap)
    start = np.arange(0, rows * n + 1, n, dtype=np.int32)
    index = np.tile(np.arange(n, dtype=np.int32), rows)
    h = _highs()
    for opts in ({"presolve": "off", "solver": "simplex"}, {"presolve": "on", "solver": "simplex"},
                 {"presolve": "on", "solver": "ipm"}):
        for k, v in opts.items():
            h.setOptionValue(k, v)
        h.passModel(n, rows, rows * n, int(highspy.MatrixFormat.kRowwise), 1, 0.0, cost, clo, cup,
                    lo, up, start, index, M.ravel(), np.zeros(n, np.int32))
        h.run()
        _LP_COUNTS["highs"] += 1
        st = h.getModelStatus()
        if st == _MS.kOptimal:
            return np.array(h.getSolution().col_value, float), "optimal"
        if st == _MS.kInfeasible:
            return None, "infeasible"
        if st == _MS.kUnbounded:
            return None, "unbounded"
    return None, "failed"


def _linprog_ball(Aub: FloatArray, b: FloatArray, Aeq: FloatArray | None,
                  beq: FloatArray | None,
                  radius_cap: float | None) -> tuple[FloatArray | None, str]:
    """The same LP through ``scipy.optimize.linprog`` (the fallback of :func:`_highs_ball`).

    Imported here, not at module level: ``scipy.optimize`` takes ~0.5 s to import and is
    rarely needed.
    """
    from scipy.optimize import linprog

    n = Aub.shape[1]
    c = np.zeros(n)
    c[-1] = -1.0
    bounds = [(None, None)] * (n - 1) + [(0.0, radius_cap)]
    for method, opts in (("highs", {}), ("highs-ipm", {}), ("highs-ds", {"presolve": False})):
        res = linprog(c, A_ub=Aub, b_ub=b, A_eq=Aeq, b_eq=beq, bounds=bounds, method=method,
                      options=opts)
        _LP_COUNTS["linprog"] += 1
        if res.status in (0, 2, 3):
            break
    if res.status == 2:
        return None, "infeasible"
    if res.status == 3:
        return None, "unbounded"
    if res.status != 0:
        raise GeometryError(f"linear programme failed: {res.message}")
    return res.x, "optimal"


def chebyshev_balls(
    blocks: Sequence[tuple[ArrayLike, ArrayLike]
                     | tuple[ArrayLike, ArrayLike, ArrayLike | None, ArrayLike | None]],
    *,
    radius_cap: float | None = None,
    chunk: int = 48,
    decide_at: Sequence[float] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Chebyshev balls of many small polytopes, ``chunk`` of them per HiGHS solve.

    With ``decide_at`` (the radii, m, at which the caller will decide, e.g.
    ``(tol.min_radius,)``), the blocks are first solved by the compiled small-LP kernel
    (:mod:`corral.geometry.smalllp`); a block goes to HiGHS as before when the kernel could
    not certify its answer, or when its radius lies within :data:`LP_DECISION_GUARD_REL`
    (× ``max(1, max |b|)``) of 0 or of a ``decide_at`` value, so every decision ``r > t`` and
    every emptiness is HiGHS's own wherever the two solvers could disagree.

    The LPs are independent, so a block-diagonal LP that maximises the sum of the radii has
    every block at its own optimum. The radius is a free variable there (an empty block then
    has a negative optimum instead of making the whole LP infeasible). One solve per chunk
    saves the per-call set-up of HiGHS; when a chunk does not end optimal (a block empty for a
    reason the radius cannot absorb, e.g. a row parallel to an equality), its blocks are solved
    one by one with :func:`chebyshev_ball`.

    Parameters
    ----------
    blocks : sequence of (A, b) or (A, b, A_eq, b_eq)
        As for :func:`chebyshev_ball`; all in the same dimension d.
    radius_cap : float, optional
    chunk : int
        Blocks per solve.

    Returns
    -------
    centers : (n, d) ndarray
        NaN rows for empty blocks.
    radii : (n,) ndarray
        ``-inf`` for empty blocks; about 0 for lower-dimensional ones. The same decisions as
        :func:`chebyshev_ball` block by block (the centre may differ where it is not unique).
    """
    n = len(blocks)
    if n == 0:
        return np.zeros((0, 0)), np.zeros(0)
    d = np.atleast_2d(np.asarray(blocks[0][0], float)).shape[1]
    centers = np.full((n, d), np.nan)
    radii = np.full(n, -np.inf)
    todo: Sequence[int] = range(n)
    if decide_at is not None and radius_cap is None:
        todo = _kernel_balls(blocks, d, tuple(decide_at), centers, radii)
    for lo in range(0, len(todo), chunk):
        ids = todo[lo:lo + chunk]
        _highs_balls([blocks[i] for i in ids], ids, d, radius_cap, centers, radii)
    return centers, radii


#: Half-width of the band (× ``max(1, max |b|)``, dimensionless) around 0 and around each
#: ``decide_at`` radius in which :func:`chebyshev_balls` does not take the small-LP kernel's
#: radius but asks HiGHS, so a decision never depends on which solver ran. Far wider than the
#: kernel's certificate (1e-10) and HiGHS' accuracy on these LPs (~1e-12-1e-9).
LP_DECISION_GUARD_REL = 1e-7


def _kernel_balls(blocks, d: int, decide_at: tuple[float, ...], centers: FloatArray,
                  radii: FloatArray) -> list[int]:
    """Solve ``blocks`` with the small-LP kernel into ``centers``/``radii``; return the
    indices of the blocks left to HiGHS (not certified, or near a decision radius)."""
    mats, rhs, sizes = [], [], []
    for blk in blocks:
        A = np.asarray(blk[0], float)
        b = np.asarray(blk[1], float)
        A_eq = blk[2] if len(blk) > 2 else None
        if A_eq is not None:
            E = np.atleast_2d(np.asarray(A_eq, float))
            beq = np.atleast_1d(np.asarray(blk[3], float))
            Z = np.zeros((len(E), 1))
            mats.append(np.vstack([np.hstack([A, _projected_norms(A, E)[:, None]]),
                                   np.hstack([E, Z]), np.hstack([-E, Z])]))
            rhs.append(np.concatenate([b, beq, -beq]))
        else:
            mats.append(np.hstack([A, np.linalg.norm(A, axis=1)[:, None]]))
            rhs.append(b)
        sizes.append(len(rhs[-1]))
    starts = np.concatenate([[0], np.cumsum(sizes)])
    return _kernel_stacked(np.vstack(mats), np.concatenate(rhs), starts, decide_at, centers,
                           radii)


def _kernel_stacked(M: FloatArray, bb: FloatArray, starts: NDArray[np.intp],
                    decide_at: tuple[float, ...], centers: FloatArray,
                    radii: FloatArray) -> list[int]:
    """The kernel part of :func:`_kernel_balls` on stacked rows ``[A, norms]``."""
    from .smalllp import solve_max_last

    d = M.shape[1] - 1
    X, ok = solve_max_last(M, bb, starts)
    _LP_COUNTS["smalllp"] += len(X)
    scale = np.maximum(1.0, np.maximum.reduceat(np.abs(bb), starts[:-1]))
    r = X[:, d]
    near = np.zeros(len(X), bool)
    for t in (0.0, *decide_at):
        near |= np.abs(r - t) <= LP_DECISION_GUARD_REL * scale
    good = ok & ~near
    use = good & (r >= 0.0)
    centers[use] = X[use, :d]
    radii[use] = r[use]
    left = np.flatnonzero(~good)
    _LP_COUNTS["smalllp_to_highs"] += len(left)
    return [int(i) for i in left]


def chebyshev_balls_stacked(M: FloatArray, b: FloatArray, starts: NDArray[np.intp], *,
                            decide_at: Sequence[float], chunk: int = 48
                            ) -> tuple[FloatArray, FloatArray]:
    """:func:`chebyshev_balls` with ``decide_at`` for blocks given as stacked LP rows.

    Parameters
    ----------
    M : (N, d + 1) ndarray
        The rows ``[A, ||a_i||]`` of all blocks (no equality rows), stacked.
    b : (N,) ndarray
    starts : (k + 1,) int ndarray
        Block i is rows ``starts[i]:starts[i + 1]``.
    decide_at, chunk
        As for :func:`chebyshev_balls` (the same rule: the blocks the kernel cannot certify,
        or whose radius is near 0 or a ``decide_at`` value, are solved by HiGHS).

    Returns
    -------
    centers : (k, d) ndarray, radii : (k,) ndarray
        As for :func:`chebyshev_balls`.
    """
    k = len(starts) - 1
    d = M.shape[1] - 1
    centers = np.full((k, d), np.nan)
    radii = np.full(k, -np.inf)
    if k == 0:
        return centers, radii
    todo = _kernel_stacked(M, b, starts, tuple(decide_at), centers, radii)
    for lo in range(0, len(todo), chunk):
        ids = todo[lo:lo + chunk]
        part = [(M[starts[i]:starts[i + 1], :d], b[starts[i]:starts[i + 1]]) for i in ids]
        _highs_balls(part, ids, d, None, centers, radii)
    return centers, radii


def _highs_balls(part, ids: Sequence[int], d: int, radius_cap: float | None,
                 centers: FloatArray, radii: FloatArray) -> None:
    """One batched HiGHS solve of ``part`` (blocks ``ids``) into ``centers``/``radii``;
    block by block when the batch does not end optimal."""
    X = _highs_batch(part, d, radius_cap)
    if X is None:
        for i, blk in zip(ids, part, strict=True):
            A, b = blk[0], blk[1]
            A_eq, b_eq = (blk[2], blk[3]) if len(blk) > 2 else (None, None)
            c, r = chebyshev_ball(A, b, A_eq=A_eq, b_eq=b_eq, radius_cap=radius_cap)
            if c is not None:
                centers[i], radii[i] = c, r
        return
    for j, i in enumerate(ids):
        r = X[j, d]
        if r >= 0.0:
            centers[i], radii[i] = X[j, :d], r


def _projected_norms(A: FloatArray, E: FloatArray) -> FloatArray:
    """Norms of the rows of A projected onto the null space of E (the affine set's directions).

    One equality row (the graph's hyperplanes) needs no factorisation: ``a - (a.e / e.e) e``.
    """
    if len(E) == 1:
        e = E[0]
        return np.linalg.norm(A - np.outer(A @ e / float(e @ e), e), axis=1)
    Q, _ = np.linalg.qr(E.T)
    return np.linalg.norm(A - (A @ Q) @ Q.T, axis=1)


def _highs_batch(part, d: int, radius_cap: float | None) -> FloatArray | None:
    """Solve the block-diagonal Chebyshev LP of ``part``; (k, d + 1) solutions or None."""
    mats, ubs, lbs = [], [], []
    for blk in part:
        A = np.asarray(blk[0], float)
        b = np.asarray(blk[1], float)
        A_eq = blk[2] if len(blk) > 2 else None
        if A_eq is not None:
            E = np.atleast_2d(np.asarray(A_eq, float))
            norms = _projected_norms(A, E)
            beq = np.atleast_1d(np.asarray(blk[3], float))
            mats.append(np.vstack([np.hstack([A, norms[:, None]]),
                                   np.hstack([E, np.zeros((len(E), 1))])]))
            ubs.append(np.concatenate([b, beq]))
            lbs.append(np.concatenate([np.full(len(b), -_INF), beq]))
        else:
            mats.append(np.hstack([A, np.linalg.norm(A, axis=1)[:, None]]))
            ubs.append(b)
            lbs.append(np.full(len(b), -_INF))
    k = len(part)
    nc = d + 1
    rows = np.array([len(M) for M in mats])
    M = np.vstack(mats)
    nrow = len(M)
    # rows of block i use columns i*nc .. i*nc + nc - 1: a dense block-diagonal in CSR form
    col0 = np.repeat(np.arange(k) * nc, rows)
    index = (col0[:, None] + np.arange(nc)[None, :]).astype(np.int32).ravel()
    start = np.arange(0, nrow * nc + 1, nc, dtype=np.int32)
    cost = np.zeros(k * nc)
    cost[d::nc] = -1.0
    clo = np.full(k * nc, -_INF)
    cup = np.full(k * nc, _INF)
    if radius_cap is not None:
        cup[d::nc] = float(radius_cap)
    h = _highs()
    h.setOptionValue("presolve", "off")
    h.setOptionValue("solver", "simplex")
    h.passModel(k * nc, nrow, nrow * nc, int(highspy.MatrixFormat.kRowwise), 1, 0.0, cost, clo,
                cup, np.concatenate(lbs), np.concatenate(ubs), start, index,
                np.ascontiguousarray(M).ravel(), np.zeros(k * nc, np.int32))
    h.run()
    _LP_COUNTS["highs_batch"] += 1
    _LP_COUNTS["highs_batch_blocks"] += k
    if h.getModelStatus() != _MS.kOptimal:
        return None
    return np.array(h.getSolution().col_value, float).reshape(k, nc)


def chebyshev_ball_in_hyperplane(
    A: ArrayLike, b: ArrayLike, a: ArrayLike, beta: float
) -> tuple[FloatArray | None, float]:
    """Largest ball of ``{A z <= b, a . z = beta}`` measured inside the hyperplane.

    A thin wrapper of :func:`chebyshev_ball`; see there.
    """
    return chebyshev_ball(A, b, A_eq=np.atleast_2d(a), b_eq=[beta])


def contains(
    A: ArrayLike, b: ArrayLike, Z: ArrayLike, *, tol: Tolerance = DEFAULT_TOL
) -> NDArray[np.bool_] | bool:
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


def vertices(A: ArrayLike, b: ArrayLike, interior: ArrayLike, *,
             method: str = "qhull") -> FloatArray:
    """Vertices of the bounded, full-dimensional polytope ``{A z <= b}``.

    Parameters
    ----------
    A, b : array_like
        For ``method="bases"``, unit-normal rows.
    interior : (d,) array_like
        A point strictly inside (e.g. the Chebyshev centre).
    method : {"qhull", "bases"}
        ``"qhull"``: Qhull's halfspace intersection (its vertices' last bits depend on
        ``interior``). ``"bases"``: the compiled search over feasible bases
        (:func:`corral.geometry.smalllp.enumerate_vertices`); each vertex solves its d rows
        exactly, and of the bases of a degenerate vertex the one with the lowest row
        indices gives it, so the vertices are a function of the rows alone (the same for
        any interior point). Qhull when the search gives up.

    Returns
    -------
    (k, d) ndarray
        The vertices, duplicates removed, in a deterministic (lexicographic) order.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    if method == "bases":
        from .smalllp import merged_vertices

        V = merged_vertices(A, b, np.asarray(interior, dtype=float), VERTEX_MERGE_REL)
        if V is not None:
            return V
    return _merge_vertices(_qhull_vertices(A, b, interior))


def _qhull_vertices(A: FloatArray, b: FloatArray, interior: ArrayLike) -> FloatArray:
    """Qhull's vertices of ``{A z <= b}`` (finite rows only, duplicates not merged)."""
    # Imported here, not at module level: ``scipy.spatial`` takes ~0.3 s to import and most
    # callers (every CLI command, the C-space build on the C kernels) never reach Qhull.
    from scipy.spatial import HalfspaceIntersection, QhullError

    hs = np.hstack([A, -b[:, None]])
    try:
        hi = HalfspaceIntersection(hs, np.asarray(interior, dtype=float))
    except QhullError as exc:  # pragma: no cover - reported, not expected
        raise GeometryError(f"vertex enumeration failed: {exc}") from exc
    V = hi.intersections
    return V[np.all(np.isfinite(V), axis=1)]


def _merge_vertices(V: FloatArray) -> FloatArray:
    """Merge the copies of each vertex and sort them (see :func:`vertices`)."""
    if len(V) == 0:
        return V
    # Qhull reports one intersection per facet of the dual hull; a degenerate vertex (more
    # than d facets through it) appears several times: merge them. The order is the
    # lexicographic order of the rounded coordinates, so it does not depend on the last bits
    # (which depend on the interior point). The basis search does the same, compiled
    # (corral.geometry.smalllp.merged_vertices).
    scale = max(1.0, float(np.max(np.abs(V))))
    key = np.round(V / (scale * VERTEX_MERGE_REL)).astype(np.int64)
    order = np.lexsort(key.T[::-1])
    key, V = key[order], V[order]
    first = np.ones(len(V), bool)
    first[1:] = np.any(key[1:] != key[:-1], axis=1)
    return V[first]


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
        from scipy.spatial import ConvexHull  # here, not at module level: see _qhull_vertices

        return float(ConvexHull(self.vertices).volume)

    def contains(self, Z: ArrayLike, *, tol: Tolerance = DEFAULT_TOL
                 ) -> NDArray[np.bool_] | bool:
        """Membership of points ``Z`` (n, d) or one point (d,); see :func:`contains`."""
        return contains(self.A, self.b, Z, tol=tol)

    def intersect(self, other: Polytope) -> Polytope:
        """The intersection, as the stacked rows (no redundancy removal)."""
        return Polytope(np.vstack([self.A, other.A]), np.concatenate([self.b, other.b]),
                        normalize=False)

    def __repr__(self) -> str:
        return f"Polytope(dim={self.dim}, rows={self.A.shape[0]})"
