"""A compiled kernel for many small dense linear programmes (the Chebyshev-ball LPs).

Every LP of the C-space build has the form ``maximise x[-1] subject to M x <= b`` with
n = 5 variables (z in R^4 and the radius) and 10-60 rows. HiGHS solves one in ~0.1-0.3 ms,
most of it set-up; this kernel, compiled with numba (``cache=True``: compiled once per machine,
then loaded from ``__pycache__``), solves one in a few microseconds.

Method: the dual ``minimise b . y subject to M^T y = c, y >= 0`` (n equations, m unknowns) by
a dense two-phase tableau simplex (Dantzig's rule with the lowest index on ties, Bland's rule
after :data:`BLAND_AFTER` iterations so that degenerate steps cannot cycle). At the end the n
basic rows of the dual are tight in the primal; the primal point solves those n equations.

Every answer is **certified** before it is returned: the primal point must satisfy every row
to :data:`CERT_FEAS_REL` and the dual multipliers must be non-negative and reproduce ``c``, with
a duality gap below :data:`CERT_GAP_REL` (relative to ``max(1, max |b|)``). A block that fails
any of these (or that ends undecided) is reported as not certified, and the caller solves it
with HiGHS instead (:func:`corral.geometry.hpoly.chebyshev_balls`), as it did before the
kernel. An empty polytope needs no certificate here: the radius is a free variable, so every
block is feasible and an empty one has a negative optimum (certified like any other).

API (stable, for the cell and the graph builds):

* :func:`solve_max_last` -- ``(X, ok) = solve_max_last(M, b, starts)``: block i has rows
  ``starts[i]:starts[i+1]`` of ``M`` (N, n) and ``b`` (N,); ``X[i]`` maximises the last
  variable; ``ok[i]`` says whether it was certified.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["solve_max_last", "BLAND_AFTER", "MAX_ITER", "CERT_FEAS_REL", "CERT_GAP_REL"]

FloatArray = NDArray[np.float64]

#: Iterations per phase after which Dantzig's rule gives way to Bland's (no cycling).
BLAND_AFTER = 60
#: Iterations per phase after which a block is given up (not certified: HiGHS solves it).
MAX_ITER = 2000
#: Pivot elements and reduced costs smaller than this (relative to the column's or the cost
#: vector's magnitude) count as zero. Numerical, for doubles.
PIVOT_EPS = 1e-11
#: Largest row violation of a certified primal point, × max(1, max |b|) (numerical; HiGHS'
#: own primal feasibility tolerance is 1e-7).
CERT_FEAS_REL = 1e-10
#: Largest duality gap and dual residual of a certified answer, × max(1, max |b|).
CERT_GAP_REL = 1e-10


@njit(cache=True, nogil=True)
def _solve_block(M, b, X, lo, hi):  # pragma: no cover - compiled
    """Solve one block (rows lo:hi); write the point into X; return True when certified."""
    m = hi - lo
    n = M.shape[1]
    if m < n:
        return False
    scale = 1.0
    for i in range(lo, hi):
        if abs(b[i]) > scale:
            scale = abs(b[i])
    # tableau of the dual in standard form: n rows (equations M^T y = e_n), columns
    # 0..m-1 the y's, m..m+n-1 the artificials, m+n the right-hand side
    W = m + n + 1
    T = np.zeros((n, W))
    for j in range(n):
        for i in range(m):
            T[j, i] = M[lo + i, j]
        T[j, m + j] = 1.0
    T[n - 1, W - 1] = 1.0  # c = e_n >= 0, so the artificials start feasible
    basis = np.empty(n, np.int64)
    for j in range(n):
        basis[j] = m + j
    cost = np.zeros(m + n)
    for phase in range(2):
        if phase == 0:
            for i in range(m):
                cost[i] = 0.0
            for j in range(n):
                cost[m + j] = 1.0
        else:
            # drive artificials still basic (at level 0) out of the basis
            for r in range(n):
                if basis[r] >= m:
                    best = -1
                    bv = 0.0
                    for i in range(m):
                        v = abs(T[r, i])
                        if v > bv + PIVOT_EPS:
                            bv = v
                            best = i
                    if best < 0:
                        return False  # M^T rank deficient: unbounded primal direction
                    piv = T[r, best]
                    for k in range(W):
                        T[r, k] /= piv
                    for q in range(n):
                        if q != r and T[q, best] != 0.0:
                            f = T[q, best]
                            for k in range(W):
                                T[q, k] -= f * T[r, k]
                    basis[r] = best
            for i in range(m):
                cost[i] = b[lo + i]
            for j in range(n):
                cost[m + j] = 0.0
        ncols = m + n if phase == 0 else m  # phase 2: artificials never re-enter
        cmax = 1.0
        for i in range(ncols):
            if abs(cost[i]) > cmax:
                cmax = abs(cost[i])
        it = 0
        while True:
            # reduced costs d_k = cost_k - cost_B . T[:, k]
            enter = -1
            dbest = -PIVOT_EPS * cmax
            for k in range(ncols):
                isb = False
                for r in range(n):
                    if basis[r] == k:
                        isb = True
                        break
                if isb:
                    continue
                d = cost[k]
                for r in range(n):
                    d -= cost[basis[r]] * T[r, k]
                if it >= BLAND_AFTER:
                    if d < -PIVOT_EPS * cmax:
                        enter = k
                        break
                elif d < dbest:
                    dbest = d
                    enter = k
            if enter < 0:
                break
            # ratio test (lowest basis index on ties: Bland-compatible)
            leave = -1
            best = np.inf
            for r in range(n):
                a = T[r, enter]
                if a > PIVOT_EPS:
                    t = T[r, W - 1] / a
                    if t < best - 1e-15 or (t <= best + 1e-15 and leave >= 0
                                            and basis[r] < basis[leave]):
                        best = t
                        leave = r
            if leave < 0:
                return False  # dual unbounded: cannot happen with a free radius
            piv = T[leave, enter]
            for k in range(W):
                T[leave, k] /= piv
            for q in range(n):
                if q != leave and T[q, enter] != 0.0:
                    f = T[q, enter]
                    for k in range(W):
                        T[q, k] -= f * T[leave, k]
            basis[leave] = enter
            it += 1
            if it > MAX_ITER:
                return False
        if phase == 0:
            infeas = 0.0
            for r in range(n):
                if basis[r] >= m:
                    infeas += T[r, W - 1]
            if infeas > CERT_GAP_REL:
                return False  # dual infeasible: primal unbounded
    # primal point: the n basic rows are tight, M_B x = b_B (Gaussian elimination, partial
    # pivoting)
    B = np.empty((n, n + 1))
    for r in range(n):
        for j in range(n):
            B[r, j] = M[lo + basis[r], j]
        B[r, n] = b[lo + basis[r]]
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(B[r, c]) > abs(B[p, c]):
                p = r
        if abs(B[p, c]) <= PIVOT_EPS:
            return False
        if p != c:
            for k in range(n + 1):
                tmp = B[c, k]
                B[c, k] = B[p, k]
                B[p, k] = tmp
        for r in range(c + 1, n):
            f = B[r, c] / B[c, c]
            for k in range(c, n + 1):
                B[r, k] -= f * B[c, k]
    x = np.empty(n)
    for c in range(n - 1, -1, -1):
        s = B[c, n]
        for k in range(c + 1, n):
            s -= B[c, k] * x[k]
        x[c] = s / B[c, c]
    # certificate: primal feasibility, dual feasibility (y >= 0, M^T y = e_n), zero gap
    feas = CERT_FEAS_REL * scale
    for i in range(lo, hi):
        s = -b[i]
        for j in range(n):
            s += M[i, j] * x[j]
        if s > feas:
            return False
    dual_val = 0.0
    res = np.zeros(n)
    for r in range(n):
        y = T[r, W - 1]
        if y < -feas:
            return False
        i = lo + basis[r]
        dual_val += y * b[i]
        for j in range(n):
            res[j] += y * M[i, j]
    res[n - 1] -= 1.0
    for j in range(n):
        if abs(res[j]) > CERT_GAP_REL * scale:
            return False
    if abs(dual_val - x[n - 1]) > CERT_GAP_REL * scale:
        return False
    for j in range(n):
        X[j] = x[j]
    return True


@njit(cache=True, nogil=True)
def _solve_blocks(M, b, starts, X, ok):  # pragma: no cover - compiled
    for i in range(len(starts) - 1):
        ok[i] = _solve_block(M, b, X[i], starts[i], starts[i + 1])


def solve_max_last(M: FloatArray, b: FloatArray, starts: NDArray[np.intp]
                   ) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Maximise the last variable of each block ``{M[s:e] x <= b[s:e]}``, x free.

    Parameters
    ----------
    M : (N, n) ndarray
        Rows of all blocks, stacked (for the Chebyshev LP: ``[A, ||a_i||]``).
    b : (N,) ndarray
    starts : (k + 1,) int ndarray
        Block i is rows ``starts[i]:starts[i + 1]``.

    Returns
    -------
    X : (k, n) ndarray
        The certified optimal points (NaN rows where ``ok`` is False).
    ok : (k,) bool ndarray
        Certified (see the module docstring); False blocks need another solver.
    """
    M = np.ascontiguousarray(M, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    st = np.ascontiguousarray(starts, dtype=np.int64)
    k = len(st) - 1
    X = np.full((k, M.shape[1]), np.nan)
    ok = np.zeros(k, np.bool_)
    if k > 0:
        _solve_blocks(M, b, st, X, ok)
    X[~ok] = np.nan
    return X, ok
